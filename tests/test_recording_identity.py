"""A recorded sample is pinned byte for byte: same seed, same rows, audio, boxes and frames.

Speed-ups of the recording path (contacts, boxes, IK, motor reads, frame buffers) must not
change a sample. This records one short episode at a low resolution and compares it with
the reference ``tests/data/recording_identity.npz``. Arrays
are stored as they are (motors, touch, object track, boxes, trajectory); audio and frames
as digests (per frame, so a failure names the first frame that differs).

A change that is *meant* to alter samples (or a new platform whose floating point differs)
regenerates the reference: ``python tests/test_recording_identity.py --write``.
"""
from __future__ import annotations

import hashlib
import sys

import numpy as np
from cpu_class import pin

from nico_sim.recording import Recording, RecordingSettings, record_sample
from nico_sim.render.cameras import CameraSettings

REFERENCE = pin("recording_identity", ".npz")  # one pin per class of CPU (tests/cpu_class.py)
OBJECT, ACTION, SEED = "big_yellow die", "push", 4192620549  # a 17.5 s sample of the default corpus
SETTINGS = RecordingSettings(camera=CameraSettings(width=48, height=36), teacher=True, audio=True)
EPISODE_ARRAYS = ("time", "position_deg", "current", "touch_time", "touch_count", "touch", "object_position", "phase")


def _digests(data: bytes | np.ndarray) -> np.ndarray:
    """8-byte blake2b digest of each item (each frame of a clip), uint8 [N, 8]."""
    return np.array([np.frombuffer(hashlib.blake2b(np.ascontiguousarray(x).tobytes(), digest_size=8).digest(),
                                   np.uint8) for x in data])


def snapshot(rec: Recording) -> dict[str, np.ndarray]:
    """What the test pins of a recording, as named arrays."""
    ep = rec.episode
    out = {k: getattr(ep, k) for k in EPISODE_ARRAYS}
    out["waypoints"] = np.concatenate([s.waypoints for s in ep.trajectory.segments])
    out["segments"] = np.array([(s.t0, s.t_move, s.t_end, s.ik_error) for s in ep.trajectory.segments])
    out["boxes"] = np.array([(*b.rect, b.visible_pixels, b.silhouette_pixels, b.hidden_pixels, *b.full_box,
                              b.occluded, b.truncated, b.out_of_view) for b in rec.boxes], np.int32)
    out["box_centers"] = np.array([b.center if b.center is not None else (np.nan, np.nan) for b in rec.boxes])
    out["audio"] = _digests([rec.audio])
    for clip in ("left", "right", "teacher"):
        out[f"{clip}_frames"] = _digests(getattr(rec, clip))
    return out


def _record() -> dict[str, np.ndarray]:
    return snapshot(record_sample(OBJECT, ACTION, SEED, SETTINGS))


def test_a_recorded_sample_is_byte_identical_to_the_reference():
    ref = np.load(REFERENCE)
    got = _record()
    assert sorted(got) == sorted(ref.files)
    for key in ref.files:
        want, have = ref[key], got[key]
        assert have.shape == want.shape and have.dtype == want.dtype, f"{key}: {have.shape} {have.dtype}, reference {want.shape} {want.dtype}"
        if have.tobytes() != want.tobytes():
            rows = [i for i in range(len(want)) if have[i].tobytes() != want[i].tobytes()]
            raise AssertionError(f"{key} differs from the reference in {len(rows)} of {len(want)} rows, first at row {rows[0]}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_recording_identity.py --write   (regenerates the reference)")
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(REFERENCE, **_record())
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size // 1024} KB)")
