"""What a corpus holds and how it is recorded: the plan, the settings workers receive, the run
and the finishing steps."""
