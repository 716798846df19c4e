"""The error every reader of the corpus layout raises for a missing or malformed file."""
from __future__ import annotations


class EmilFormatError(ValueError):
    """A file of the corpus layout is missing or malformed (the message names the file)."""
