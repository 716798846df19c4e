"""The error raised for bad model, protocol or command-line input."""
from __future__ import annotations


class ModelError(ValueError):
    """Unusable configuration or input; the message is one line naming the bad value."""
