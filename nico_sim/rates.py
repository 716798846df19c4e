"""The simulation's fixed rates: physics steps of 1/240 s; camera frames, and EMIL's synced CSV
rows with them, at 30 per second (every 8th physics step)."""
from __future__ import annotations

TIME_STEP = 1.0 / 240.0  # s per physics step
FPS = 30.0  # camera frames (and synced CSV rows) per second
STEPS_PER_FRAME = round(1.0 / (FPS * TIME_STEP))  # 8
