"""The four EMIL actions: key-pose scripts (``actions.toml``) and their trajectories."""
from .plan import ACTIONS, ActionScript, ObjectFrame, Trajectory, UnknownActionError, action_script, plan

__all__ = ["ACTIONS", "ActionScript", "ObjectFrame", "Trajectory", "UnknownActionError", "action_script", "plan"]
