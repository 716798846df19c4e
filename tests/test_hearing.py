"""Audio driven by the real physics: what the ears hear when the robot is still, and when
objects drop on the table (through nico_sim.hearing, the glue from PyBullet to the synthesizer)."""
from __future__ import annotations

import numpy as np

from nico_sim.audio import NOISE_FLOOR_DBFS, get_material
from nico_sim.hearing import Ears, _force_weighted
from nico_sim.objects import object_spec, spawn
from nico_sim.world import World

SR = 48000


def _listen(name: str, drop_height: float, steps: int = 240):
    """Put the object ``drop_height`` above its resting place, let it fall, and listen."""
    with World(seed=0) as w:
        obj = spawn(w, name, seed=0)
        pos, orn = w.bc.getBasePositionAndOrientation(obj.body)
        w.bc.resetBasePositionAndOrientation(obj.body, (pos[0], pos[1], pos[2] + drop_height), orn)
        ears = Ears(w, obj, seed=3)
        for _ in range(steps):
            w.step()
            _, v, tau = w.robot.read()
            ears.step(tau, v)
        return ears.synth.render(sources=("impact",), limit=False), ears.render(), ears


def _rms_dbfs(x: np.ndarray) -> float:
    return float(20 * np.log10(np.sqrt(np.mean(x.astype(np.float64) ** 2)) + 1e-12))


def test_still_robot_with_nothing_moving_is_the_noise_floor_only():
    with World(seed=0) as w:
        obj = spawn(w, "big_yellow die", seed=0, settle=False)
        ears = Ears(w, obj, seed=1)  # listening from the moment the die is put down
        for _ in range(240 * 3):
            w.step()
            _, v, tau = w.robot.read()
            ears.step(tau, 0.0 * v)  # servos holding still
        mix = ears.render()
        floor = ears.synth.render(sources=("floor",), limit=False)
    quiet = slice(SR, 3 * SR)  # after the placement's knock has died away
    assert abs(_rms_dbfs(mix[quiet, 0]) - NOISE_FLOOR_DBFS) < 1.0  # -60 dBFS RMS per channel
    assert np.allclose(mix[quiet], floor[quiet], atol=1e-6)
    assert _rms_dbfs(mix[: SR // 4, 0]) > NOISE_FLOOR_DBFS + 6  # the placement itself was heard


def test_a_dropped_die_rings_at_its_first_mode_and_a_plush_ball_is_quieter_and_duller():
    die_impact, die_mix, die_ears = _listen("medium_yellow die", 0.05)
    plush_impact, _, _ = _listen("blue_plush ball", 0.05)
    assert np.abs(die_mix).max() <= 1.0
    onset = int(np.argmax(np.abs(die_impact[:, 0]) > 0.05 * np.abs(die_impact[:, 0]).max()))
    window = die_impact[onset : onset + 4096, 0].astype(np.float64)
    spectrum = np.abs(np.fft.rfft(window * np.hanning(len(window))))
    freqs = np.fft.rfftfreq(len(window), 1 / SR)
    mode = get_material(object_spec("medium_yellow die").material).scaled(object_spec("medium_yellow die").size)
    f1 = mode.mode_frequencies_hz[0]
    band = (freqs > 300)  # above the table's own low modes
    peak = freqs[band][np.argmax(spectrum[band])]
    assert abs(peak - f1) / f1 < 0.1, (peak, f1)
    assert np.abs(plush_impact).max() < 0.3 * np.abs(die_impact).max()

    def centroid(x):
        s = np.abs(np.fft.rfft(x[:, 0].astype(np.float64)))
        f = np.fft.rfftfreq(len(x), 1 / SR)
        return float((s * f).sum() / s.sum())

    assert centroid(plush_impact) < 0.5 * centroid(die_impact)


def test_the_force_weighted_contact_point_is_numpys_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        n = int(rng.integers(1, 12))  # under 8 points on floats, 8 and more through numpy
        f = rng.random(n) * 10.0 ** rng.integers(-12, 4, n) * (rng.random() > 0.1)
        pos = rng.normal(0, 1, (n, 3)) * 10.0 ** rng.integers(-3, 3, (n, 1))
        pos[rng.random((n, 3)) < 0.05] = -0.0
        points = [(0,) * 6 + (tuple(pos[i].tolist()),) + (0, 0, float(f[i])) for i in range(n)]
        total = float(f.sum())
        want = (f[:, None] * pos).sum(axis=0) / total if total > 1e-9 else pos.mean(axis=0)
        got_total, got = _force_weighted(points)
        assert np.array([got_total, *got]).tobytes() == np.array([total, *want]).tobytes()
