"""MFCC alignment, sensorimotor normalisation and smoothing, teacher noise."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from collect.sample import features_file, motor_columns, sim_clock, synced_csv, wav_file
from collect.sample import preprocess as pp

SR = 48000


def burst_audio(duration_s: float, at_s: float, seed: int = 0) -> np.ndarray:
    """Quiet noise with a 20 ms loud burst centred at `at_s` (stereo)."""
    rng = np.random.default_rng(seed)
    audio = rng.normal(0, 1e-4, (int(duration_s * SR), 2)).astype(np.float32)
    c, half = int(at_s * SR), int(0.010 * SR)
    audio[c - half:c + half] += rng.normal(0, 0.5, (2 * half, 2)).astype(np.float32)
    return audio


# --- MFCC ------------------------------------------------------------------------------

def test_mfcc_parameters_at_48k_follow_the_paper():
    assert pp.mfcc_params(48000) == (1600, 2880, 4096)  # 33 ms step, 60 ms window
    assert pp.mfcc_params(44100) == (1470, 2646, 4096)
    with pytest.raises(ValueError, match="16000"):
        pp.mfcc_params(16000)


@pytest.mark.parametrize("offset_s, frame", [(0.0, 5), (0.4, 5), (0.4, 17), (1.237, 30)])
def test_mfcc_frame_k_hears_the_sound_at_camera_frame_k(offset_s, frame):
    audio = burst_audio(offset_s + 2.0, offset_s + frame / 30)
    mfcc = pp.mfcc_frames(audio, SR, 45, offset_s)
    assert mfcc.shape == (45, 13) and mfcc.dtype == np.float32
    assert int(np.argmax(mfcc[:, 0])) == frame


def test_mfcc_matches_librosa_centred_frames_when_audio_starts_with_video():
    import librosa

    n = 20
    y = np.random.default_rng(1).normal(0, 0.1, (n - 1) * 1600).astype(np.float32)
    ref = librosa.feature.mfcc(y=y, sr=SR, n_mfcc=13, n_fft=4096, hop_length=1600,
                               win_length=2880, center=True, pad_mode="constant").T
    assert ref.shape[0] == n
    ours = pp.mfcc_frames(np.stack([y, y], axis=1), SR, n, 0.0)
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-3)


def test_mfcc_uses_the_mono_mix():
    rng = np.random.default_rng(2)
    left, right = rng.normal(0, 0.1, (2, SR)).astype(np.float32)
    stereo = pp.mfcc_frames(np.stack([left, right], 1), SR, 10, 0.1)
    mono = pp.mfcc_frames(((left + right) / 2)[:, None].repeat(2, 1), SR, 10, 0.1)
    np.testing.assert_allclose(stereo, mono, atol=1e-4)
    assert not np.allclose(stereo, pp.mfcc_frames(np.stack([left, left], 1), SR, 10, 0.1))


def test_mfcc_treats_audio_outside_the_wav_as_silence():
    audio = burst_audio(0.5, 0.25)
    mfcc = pp.mfcc_frames(audio, SR, 40, 0.0)  # 40 frames = 1.33 s > 0.5 s of audio
    assert mfcc.shape == (40, 13) and np.isfinite(mfcc).all()
    assert mfcc[-1, 0] < mfcc[7, 0]
    with pytest.raises(ValueError, match="n_frames"):
        pp.mfcc_frames(audio, SR, 0, 0.0)


# --- sensorimotor ----------------------------------------------------------------------

def test_sensorimotor_is_8_normalised_positions_then_8_currents():
    rng = np.random.default_rng(0)
    pos, cur = rng.uniform(-90, 90, (6, 10)), rng.uniform(0, 900, (6, 10))
    sm = pp.sensorimotor_from_arrays(pos, cur)
    assert sm.shape == (6, 16) and sm.dtype == np.float32
    np.testing.assert_allclose(sm[:, :8], motor_columns.normalise_positions(pos[:, :8], motor_columns.ARM_MOTORS), atol=1e-6)
    np.testing.assert_allclose(sm[:, 8:], motor_columns.normalise_currents(cur[:, :8], motor_columns.ARM_MOTORS), atol=1e-6)
    pos2 = pos.copy()
    pos2[:, 8:] += 40  # head motors do not enter the stream
    np.testing.assert_array_equal(pp.sensorimotor_from_arrays(pos2, cur), sm)
    np.testing.assert_array_equal(pp.sensorimotor_from_arrays(pos[:, :8], cur[:, :8]), sm)
    with pytest.raises(ValueError, match=r"\[T, 10\]"):
        pp.sensorimotor_from_arrays(pos[:, :9], cur[:, :9])


def test_smoothing_keeps_length_averages_centred_and_repeats_edges():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(20, 4))
    for p in pp.SMOOTH_POINTS:
        y = pp.smooth(x, p)
        h = p // 2
        padded = np.concatenate([np.repeat(x[:1], h, 0), x, np.repeat(x[-1:], h, 0)])
        expected = np.stack([padded[i:i + p].mean(0) for i in range(20)])
        assert y.shape == x.shape
        np.testing.assert_allclose(y, expected, atol=1e-6)
    np.testing.assert_allclose(pp.smooth(np.ones((5, 2)), 9), 1.0)
    np.testing.assert_allclose(pp.smooth(x, 1), x, atol=1e-6)
    with pytest.raises(ValueError, match="odd"):
        pp.smooth(x, 4)


def test_smoothed_streams_reduce_noise():
    x = np.random.default_rng(4).normal(size=(500, 16))
    streams = pp.smoothed_streams(x)
    assert list(streams) == ["sm_smooth3", "sm_smooth5", "sm_smooth7", "sm_smooth9"]
    stds = [streams[k].std() for k in streams]
    assert stds == sorted(stds, reverse=True) and stds[0] < x.std()


# --- per-sample features ---------------------------------------------------------------

def test_sample_features_have_one_row_per_right_camera_frame(tmp_path):
    n, off = 40, 0.3
    t = np.arange(n)[:, None] / 30
    right = synced_csv.SyncedData(20 * np.sin(t + np.arange(10)), 300 + 0 * t + np.arange(10),
                          sim_clock.frame_isotimes(off, n), [""] * n, np.zeros(n), np.zeros((n, 3)))
    synced_csv.write_camera_csvs(tmp_path, "right", right)
    audio = burst_audio(off + n / 30 + 0.2, off + 11 / 30)
    wav_file.write_wav(tmp_path, audio, sim_clock.isotime(0.0))
    feats = pp.sample_features(tmp_path)
    assert set(feats) == set(features_file.REQUIRED_FEATURE_KEYS)
    assert {v.shape[0] for v in feats.values()} == {n}
    assert int(np.argmax(feats["mfcc"][:, 0])) == 11
    features_file.check_features(feats)
    in_memory = pp.stream_features(audio, SR, right, off)
    np.testing.assert_allclose(feats["sm"], in_memory["sm"], atol=1e-6)


# --- teacher noise ---------------------------------------------------------------------

def test_perception_noise_is_seeded_gaussian_with_sigma_0_01():
    x = np.zeros((400, 50), np.float32)
    a = pp.add_perception_noise(x, seed=7)
    assert a.dtype == np.float32 and not np.shares_memory(a, x) and not x.any()
    assert abs(a.std() - 0.01) < 0.0005 and abs(a.mean()) < 0.0005
    np.testing.assert_array_equal(a, pp.add_perception_noise(x, seed=7))
    assert not np.array_equal(a, pp.add_perception_noise(x, seed=8))
    assert pp.add_perception_noise(x, sigma=0.1, seed=7).std() > 0.09


def test_named_streams_get_independent_noise():
    au, vi = np.zeros((30, 13)), np.zeros((30, 19))
    both = pp.add_perception_noise({"au": au, "vi": vi}, seed=1)
    alone = pp.add_perception_noise({"au": au}, seed=1)
    np.testing.assert_array_equal(both["au"], alone["au"])
    assert not np.allclose(both["au"][:, :13], both["vi"][:, :13])


def test_noise_spares_padding_when_lengths_are_given():
    x = np.zeros((3, 10, 4), np.float32)
    y = pp.add_perception_noise(x, seed=0, lengths=np.array([10, 4, 0]))
    assert (y[0] != 0).all() and (y[1, :4] != 0).all()
    assert not y[1, 4:].any() and not y[2].any()
    with pytest.raises(ValueError, match="lengths"):
        pp.add_perception_noise(x[0], seed=0, lengths=np.array([3]))
    with pytest.raises(ValueError, match="sigma"):
        pp.add_perception_noise(x, sigma=-1.0)


def test_derived_seeds_are_stable_across_processes():
    parts = (3, "teacher", "lift/12", 5)
    code = "from collect.sample.preprocess import derive_seed; print(derive_seed(3, 'teacher', 'lift/12', 5))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONHASHSEED": "123", "PATH": ""})
    assert int(out.stdout) == pp.derive_seed(*parts)
    assert 0 <= pp.derive_seed(*parts) < 2 ** 63
    assert pp.derive_seed(3, "teacher", "lift/12", 6) != pp.derive_seed(*parts)
    assert pp.derive_seed(1, 23) != pp.derive_seed(12, 3) and pp.derive_seed("1") != pp.derive_seed(1)


def test_teacher_streams_keep_the_original_first_and_noise_the_rest():
    streams = {"au": np.zeros((20, 13), np.float32), "sm": np.full((20, 16), 0.5, np.float32)}
    pairs = pp.teacher_streams(streams, n=12, seed=3)
    assert len(pairs) == 12
    np.testing.assert_array_equal(pairs[0]["sm"], streams["sm"])
    noisy = [p["au"] for p in pairs[1:]]
    assert all(abs(x.std() - 0.01) < 0.003 for x in noisy)
    assert len({x.tobytes() for x in noisy}) == 11  # every pair distinct
    again = pp.teacher_streams(streams, n=12, seed=3)
    assert all(np.array_equal(a["au"], b["au"]) for a, b in zip(pairs, again))
    assert not np.array_equal(pp.teacher_streams(streams, n=2, seed=4)[1]["au"], pairs[1]["au"])
