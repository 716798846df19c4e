"""Synthetic in-memory recordings (no simulation) written by the production sample writer,
``collect.sample.writer.write_recording``: the tests build their samples the way a corpus
run does."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from collect.sample.settings import SampleJob, SampleSettings
from collect.sample.writer import write_recording


@dataclass
class FakeOutcome:
    success: bool = False
    reason: str = "moved +0.4 cm away from the robot"

    def as_dict(self):
        return {"success": self.success, "reason": self.reason}


def fake_recording(n: int = 120, w: int = 32, h: int = 24, seed: int = 0, lead: float = 0.5,
                   audio_extra_s: float = 0.2, teacher: bool = True):
    """A recording of ``n`` frames: smooth positions, random currents within EMIL's ranges,
    touch after 1 s, random frames, audio from ``lead`` s before the first frame to
    ``audio_extra_s`` after the last."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    pos = np.tile(np.linspace(-20, 20, 10), (n, 1)) + np.sin(t)[:, None]
    episode = SimpleNamespace(
        n_frames=n, time=t, position_deg=pos, current=rng.uniform(0, 200, (n, 10)),
        touch_time=np.where(t > 1, t - 0.01, 0.0), touch_count=(t > 1).astype(int) * np.arange(n),
        touch=rng.uniform(0, 5, (n, 3)), outcome=FakeOutcome(), placement={"dx": 0.0, "dy": 0.0, "yaw": 0.0},
        phases=["reach", "push", "back"])
    frames = lambda: rng.integers(0, 255, (n, h, w, 3), dtype=np.uint8)
    box = SimpleNamespace(x0=3, y0=4, x1=9, y1=10, visible_pixels=30, occluded=False, truncated=False,
                          out_of_view=False)
    audio = (0.1 * rng.standard_normal((int((n / 30 + lead + audio_extra_s) * 48000), 2))).astype(np.float32)
    return SimpleNamespace(episode=episode, left=frames(), right=frames(), teacher=frames() if teacher else None,
                           boxes=[box] * n, audio=audio, audio_lead_s=lead, camera_record={"width": w, "height": h},
                           table_crops={"left": (2, 2, 20, 16), "right": (4, 2, 22, 16)}, seconds={})


SETTINGS = SampleSettings(corpus_seed=0, width=32, height=24, renderer="tiny", teacher_camera=True)


def write_fake_sample(corpus: Path | str, number: int = 0, action: str = "lift",
                      object_name: str = "heavy_green apple", trial: int = 1,
                      settings: SampleSettings = SETTINGS, **recording) -> Path:
    """Write sample ``number`` of a fake recording (keyword arguments: `fake_recording`'s)
    into ``corpus`` with the production writer; returns its folder."""
    job = SampleJob(number, object_name, action, trial, seed=number)
    rec = fake_recording(**{"seed": number, **recording})
    return write_recording(corpus, job, rec, settings)
