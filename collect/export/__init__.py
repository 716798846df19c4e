"""A corpus shown or handed on: Rerun recordings, a Hugging Face dataset, overview plots."""
