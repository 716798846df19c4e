"""Contact-audio synthesizer: pure synthesis from plain-data physics steps (no pybullet)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from nico_sim.audio import (
    LIMIT_THRESHOLD,
    MATERIALS,
    MOTOR_NAMES,
    NOISE_FLOOR_DBFS,
    SOURCES,
    SPEED_OF_SOUND,
    AudioStep,
    AudioSynthesizer,
    Contact,
    soft_limit,
)
from nico_sim.audio.servo import CURRENT_FLOOR, SERVO_VOICES

SR = 48000
SPP = 200
LEFT_EAR = np.array([0.0, 0.06, 1.0])
RIGHT_EAR = np.array([0.0, -0.06, 1.0])
FRONT = np.array([0.3, 0.0, 0.8])  # on the median plane, in front of and below the head
WOOD = MATERIALS["wood"]
DIE = MATERIALS["plastic_hard"].scaled(0.03)
PLUSH = MATERIALS["plush"].scaled(0.08)
APPLE = MATERIALS["fruit_wax"].scaled(0.07)
BALL = MATERIALS["rubber"].scaled(0.07)


def record(
    n_steps: int,
    current=0.3,
    speed=0.0,
    contacts=None,
    seed: int = 0,
    motor_positions=None,
) -> AudioSynthesizer:
    """A synthesizer fed ``n_steps`` steps; ``current``/``speed`` scalar or (10,);
    ``contacts(k)`` gives step k's contacts."""
    synth = AudioSynthesizer(sample_rate=SR, physics_dt=1.0 / 240.0, seed=seed)
    cur = np.broadcast_to(np.asarray(current, dtype=float), (10,))
    spd = np.broadcast_to(np.asarray(speed, dtype=float), (10,))
    pos = np.tile(FRONT, (10, 1)) if motor_positions is None else motor_positions
    for k in range(n_steps):
        synth.step(AudioStep(cur, spd, pos, LEFT_EAR, RIGHT_EAR,
                             tuple(contacts(k)) if contacts else ()))
    return synth


def one_motor(index: int, value: float, rest: float = 0.0) -> np.ndarray:
    arr = np.full(10, rest)
    arr[index] = value
    return arr


def db(x: np.ndarray) -> float:
    return float(20.0 * np.log10(np.sqrt(np.mean(np.asarray(x, dtype=np.float64) ** 2))))


def spectrum(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f, p = scipy.signal.welch(x, fs=SR, nperseg=min(8192, len(x)))
    return f, p


def centroid(x: np.ndarray) -> float:
    f, p = spectrum(x)
    return float(np.sum(f * p) / np.sum(p))


def onset(x: np.ndarray, rel: float = 1e-3) -> int:
    return int(np.argmax(np.abs(x) > rel * np.max(np.abs(x))))


def impact_at(step: int, material, impulse: float, position=FRONT):
    def contacts(k):
        if k == step:
            return [Contact(position, material, WOOD, normal_impulse=impulse, is_new=True)]
        return []

    return contacts


# -- noise floor ---------------------------------------------------------------------------
def test_still_robot_without_contacts_is_the_noise_floor_only():
    synth = record(480, current=0.4, speed=0.0)  # holding still under load, nothing touching
    audio = synth.render()
    assert audio.shape == (480 * SPP, 2) and audio.dtype == np.float32
    for ch in (0, 1):
        assert abs(db(audio[:, ch]) - NOISE_FLOOR_DBFS) < 0.5
    for source in ("servo", "impact", "scrape", "roll"):
        assert not np.any(synth.render(sources=(source,), limit=False))
    np.testing.assert_array_equal(audio, synth.render(sources=("floor",)))


def test_noise_floor_level_follows_its_setting():
    synth = AudioSynthesizer(seed=1, noise_floor_dbfs=-70.0)
    for _ in range(240):
        synth.step(AudioStep(np.zeros(10), np.zeros(10), np.tile(FRONT, (10, 1)),
                             LEFT_EAR, RIGHT_EAR))
    assert abs(db(synth.render()[:, 0]) + 70.0) < 0.5


# -- servo noise ---------------------------------------------------------------------------
ELBOW = MOTOR_NAMES.index("r_elbow_y")


def _mesh_hz(speed: float) -> float:
    voice = SERVO_VOICES["r_elbow_y"]
    mesh_multiple = max(voice.partials, key=lambda p: p[1])[0]
    return mesh_multiple * voice.gear_ratio * speed / (2.0 * np.pi)


def test_faster_motor_whines_higher():
    peaks, centroids = [], []
    for speed in (0.5, 1.5):
        synth = record(480, current=one_motor(ELBOW, 0.5), speed=one_motor(ELBOW, speed))
        servo = synth.render(sources=("servo",), limit=False)[SPP * 24:, 0]
        f, p = spectrum(servo)
        peaks.append(float(f[np.argmax(p)]))
        centroids.append(centroid(servo))
        # the strongest line is the gear mesh, proportional to the output speed
        assert abs(peaks[-1] - _mesh_hz(speed)) < 0.03 * _mesh_hz(speed) + 6.0
    assert peaks[1] > 2.5 * peaks[0]
    assert centroids[1] > centroids[0]


def test_higher_current_makes_the_servo_louder():
    rms = []
    for current in (0.2, 0.9):
        synth = record(480, current=one_motor(ELBOW, current), speed=one_motor(ELBOW, 1.0))
        rms.append(db(synth.render(sources=("servo",), limit=False)[:, 0]))
    expected = 20 * np.log10((CURRENT_FLOOR + 0.9) / (CURRENT_FLOOR + 0.2))
    assert rms[1] - rms[0] == pytest.approx(expected, abs=0.2)
    assert rms[1] > rms[0] + 3.0


def test_only_moving_motors_sound():
    synth = record(240, current=0.5, speed=one_motor(ELBOW, 1.0))
    servo = synth.render(sources=("servo",), limit=False)[:, 0]
    assert db(servo) > NOISE_FLOOR_DBFS + 15.0
    silent = record(240, current=0.5, speed=0.003)  # below the still-speed dead zone
    assert not np.any(silent.render(sources=("servo",), limit=False))


# -- impacts -------------------------------------------------------------------------------
def _impact_window(material, impulse=0.01):
    synth = record(240, contacts=impact_at(24, material, impulse))
    assert len(synth.impacts) == 1
    y = synth.render(sources=("impact",), limit=False)[:, 0]
    start = onset(y)
    assert 24 * SPP <= start < 26 * SPP  # sounds at the step it happened
    return y[start:start + int(0.06 * SR)]


def test_die_on_table_peaks_near_its_first_mode():
    window = _impact_window(DIE)
    freqs = np.fft.rfftfreq(window.size, 1.0 / SR)
    mag = np.abs(np.fft.rfft(window * np.hanning(window.size)))
    peak = freqs[np.argmax(mag)]
    assert abs(peak - DIE.mode_frequencies_hz[0]) < 0.03 * DIE.mode_frequencies_hz[0]


def test_soft_object_impact_is_quieter_and_duller():
    die, plush = _impact_window(DIE), _impact_window(PLUSH)
    assert db(plush) < db(die) - 6.0
    assert np.max(np.abs(plush)) < 0.25 * np.max(np.abs(die))
    assert centroid(plush) < 0.5 * centroid(die)


def test_impact_amplitude_grows_with_impulse():
    soft = _impact_window(DIE, impulse=0.005)
    hard = _impact_window(DIE, impulse=0.02)
    assert db(hard) > db(soft) + 6.0


def test_smaller_object_rings_higher():
    small, large = MATERIALS["plastic_hard"].scaled(0.02), MATERIALS["plastic_hard"].scaled(0.05)
    assert small.mode_frequencies_hz[0] == pytest.approx(2.5 * large.mode_frequencies_hz[0])
    assert centroid(_impact_window(small)) > centroid(_impact_window(large))


def test_impacts_come_from_onsets_and_impulse_jumps_only():
    resting = 0.2 * 9.81 / 240.0  # an apple resting on the table

    def contacts(k):
        impulse = resting * (6.0 if k == 100 else 1.0)  # something presses on it once
        return [Contact(FRONT, APPLE, WOOD, normal_impulse=impulse, is_new=(k == 0),
                        contact_id=7)]

    synth = record(200, contacts=contacts)
    assert [e.step for e in synth.impacts] == [0, 100]
    assert synth.impacts[1].impulse == pytest.approx(5.0 * resting)


# -- friction and rolling ------------------------------------------------------------------
def _scrape(normal_force: float, slip: float = 0.05, material=APPLE) -> np.ndarray:
    synth = record(240, contacts=lambda k: [
        Contact(FRONT, material, WOOD, normal_force=normal_force, slip_speed=slip, contact_id=1)
    ])
    return synth.render(sources=("scrape",), limit=False)[SPP:, 0]


def test_heavy_object_scrapes_louder_than_light():
    light, heavy = _scrape(0.5), _scrape(4.0)
    energy_ratio = np.sum(heavy.astype(float) ** 2) / np.sum(light.astype(float) ** 2)
    assert energy_ratio > 4.0
    assert energy_ratio == pytest.approx(8.0, rel=0.1)  # power follows normal force * slip


def test_faster_scrape_is_brighter():
    assert centroid(_scrape(1.0, slip=0.2)) > 1.5 * centroid(_scrape(1.0, slip=0.02))


def test_rolling_rumble_is_low_and_grows_with_speed():
    def rolling(speed):
        synth = record(240, contacts=lambda k: [
            Contact(FRONT, BALL, WOOD, normal_force=0.6, rolling_speed=speed, contact_id=1)
        ])
        return synth.render(sources=("roll",), limit=False)[SPP:, 0]

    slow, fast = rolling(0.05), rolling(0.3)
    assert db(fast) > db(slow) + 6.0
    f, p = spectrum(fast)
    assert np.sum(p[f < 2000.0]) > 0.9 * np.sum(p)


# -- stereo --------------------------------------------------------------------------------
RIGHT_SIDE = np.array([0.15, -0.45, 0.9])


def _expected_lag_samples(position) -> float:
    return (np.linalg.norm(position - LEFT_EAR) - np.linalg.norm(position - RIGHT_EAR)) * (
        SR / SPEED_OF_SOUND
    )


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_source_on_one_side_is_louder_and_earlier_in_that_ear(side):
    position = RIGHT_SIDE * np.array([1.0, side, 1.0])
    near, far = (1, 0) if side > 0 else (0, 1)
    expected = abs(_expected_lag_samples(position))
    # broadband scrape noise: cross-correlation lag
    synth = record(240, contacts=lambda k: [
        Contact(position, APPLE, WOOD, normal_force=2.0, slip_speed=0.1, contact_id=1)
    ])
    scrape = synth.render(sources=("scrape",), limit=False)[SPP:]
    assert db(scrape[:, near]) > db(scrape[:, far]) + 3.0
    corr = scipy.signal.correlate(scrape[:, far], scrape[:, near], mode="full")
    lags = scipy.signal.correlation_lags(len(scrape), len(scrape), mode="full")
    lag = lags[np.argmax(corr)]  # > 0: the far ear hears it later
    assert lag > 0 and abs(lag - expected) <= 1.0
    # impact: earlier onset and louder in the near ear
    synth = record(240, contacts=impact_at(24, DIE, 0.01, position))
    hit = synth.render(sources=("impact",), limit=False)
    assert onset(hit[:, near]) < onset(hit[:, far])
    assert abs(onset(hit[:, far]) - onset(hit[:, near]) - expected) <= 1.5
    assert db(hit[:, near]) > db(hit[:, far]) + 3.0
    # servo: a motor on that side is louder in the near ear
    motors = np.tile(position, (10, 1))
    synth = record(240, current=0.5, speed=one_motor(ELBOW, 1.0), motor_positions=motors)
    servo = synth.render(sources=("servo",), limit=False)
    assert db(servo[:, near]) > db(servo[:, far]) + 3.0


def test_closer_source_is_louder():
    near = record(240, contacts=impact_at(24, DIE, 0.01, np.array([0.2, 0.0, 0.9])))
    far = record(240, contacts=impact_at(24, DIE, 0.01, np.array([0.8, 0.0, 0.9])))
    near_db = db(near.render(sources=("impact",))[:, 0])
    assert near_db > db(far.render(sources=("impact",))[:, 0]) + 6.0


# -- determinism, mixing, limits -------------------------------------------------------------
def _busy(seed: int) -> AudioSynthesizer:
    def contacts(k):
        out = [Contact(FRONT, APPLE, WOOD, normal_force=2.0, slip_speed=0.05 * (k > 60),
                       is_new=(k == 0), contact_id=1)]
        if k in (30, 150):
            out.append(Contact(FRONT, DIE, WOOD, normal_impulse=0.01, is_new=True))
        if k > 100:
            out.append(Contact(FRONT, BALL, WOOD, normal_force=0.5, rolling_speed=0.2,
                               contact_id=2))
        return out

    speed = np.linspace(0.0, 1.5, 10)
    return record(240, current=0.5, speed=speed, contacts=contacts, seed=seed)


def test_same_seed_same_samples_and_different_seed_different_noise():
    a, b, c = _busy(3).render(), _busy(3).render(), _busy(4).render()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    floor_a = _busy(3).render(sources=("floor",))[:, 0]
    floor_c = _busy(4).render(sources=("floor",))[:, 0]
    assert abs(np.corrcoef(floor_a, floor_c)[0, 1]) < 0.05


def test_rendering_is_repeatable_and_sources_sum_to_the_mix():
    synth = _busy(5)
    mix = synth.render(limit=False)
    np.testing.assert_array_equal(mix, synth.render(limit=False))
    parts = sum(synth.render(sources=(s,), limit=False).astype(np.float64) for s in SOURCES)
    np.testing.assert_allclose(parts, mix, atol=1e-6)
    for source in SOURCES:  # the busy scene exercises every source
        assert np.any(synth.render(sources=(source,), limit=False))


def test_violent_input_never_clips():
    def contacts(k):
        return [Contact(FRONT + 0.01 * i, DIE, WOOD, normal_impulse=2.0, is_new=True,
                        normal_force=400.0, slip_speed=2.0, rolling_speed=3.0)
                for i in range(6)]

    synth = record(240, current=1.0, speed=20.0, contacts=contacts)
    raw = synth.render(limit=False)
    assert np.max(np.abs(raw)) > 1.0  # the input really is violent
    audio = synth.render()
    assert np.all(np.isfinite(audio)) and np.max(np.abs(audio)) <= 1.0


def test_soft_limiter_is_transparent_below_threshold_and_bounded():
    x = np.linspace(-50.0, 50.0, 100001, dtype=np.float32)
    y = soft_limit(x)
    quiet = np.abs(x) <= LIMIT_THRESHOLD
    np.testing.assert_array_equal(y[quiet], x[quiet])
    assert np.max(np.abs(y)) <= 1.0 and np.all(np.diff(y) >= 0.0)


# -- bad input -----------------------------------------------------------------------------
def test_bad_inputs_raise_clear_errors():
    pos = np.tile(FRONT, (10, 1))
    with pytest.raises(ValueError, match=r"motor_current\[3\] \(r_elbow_y\) = 1.5 outside"):
        AudioStep(one_motor(3, 1.5), np.zeros(10), pos, LEFT_EAR, RIGHT_EAR)
    with pytest.raises(ValueError, match="motor_speed has shape"):
        AudioStep(np.zeros(10), np.zeros(9), pos, LEFT_EAR, RIGHT_EAR)
    with pytest.raises(ValueError, match="non-finite"):
        AudioStep(np.zeros(10), np.full(10, np.nan), pos, LEFT_EAR, RIGHT_EAR)
    with pytest.raises(ValueError, match="slip_speed=-1.0"):
        Contact(FRONT, APPLE, WOOD, slip_speed=-1.0)
    with pytest.raises(ValueError, match="whole number of samples"):
        AudioSynthesizer(sample_rate=44100, physics_dt=1.0 / 240.0)
    with pytest.raises(ValueError, match="seed=-1"):
        AudioSynthesizer(seed=-1)
    with pytest.raises(ValueError, match="unknown audio source 'music'"):
        record(2).render(sources=("music",))
    with pytest.raises(ValueError, match="size_m=0"):
        WOOD.scaled(0)
    with pytest.raises(ValueError, match="hardness=1.5 outside"):
        type(WOOD)("x", (1.0, 2.0, 3.0), (1.0, 1.0, 1.0), (1.0, 1.0, 1.0), 0.5, 1.5)
