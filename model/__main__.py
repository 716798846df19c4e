"""``python -m model`` and the ``nico-model`` console command."""
from __future__ import annotations

import sys

from model.cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
