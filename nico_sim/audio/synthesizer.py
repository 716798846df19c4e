"""The contact-audio synthesizer: records physics steps, renders the stereo microphone signal."""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np

from .friction import ContactTrack, render_bus, roll_bands, scrape_bands
from .impact import JUMP_RATIO, MIN_IMPULSE, ImpactEvent, render_impacts
from .inputs import MOTOR_NAMES, N_MOTORS, AudioStep
from .limiter import soft_limit
from .noise import NOISE_FLOOR_DBFS, noise_floor
from .servo import SERVO_VOICES, ServoVoice, render_servos

__all__ = ["SOURCES", "AudioSynthesizer"]

#: Names of the sound sources :meth:`AudioSynthesizer.render` can mix.
SOURCES: tuple[str, ...] = ("servo", "impact", "scrape", "roll", "floor")

# rng stream keys: every source draws from its own stream so that rendering a subset of the
# sources gives exactly the components of the full mix
_KEY_SERVO, _KEY_SCRAPE, _KEY_ROLL, _KEY_FLOOR = 1, 4, 5, 6


class AudioSynthesizer:
    """Physically driven contact audio, 2 channels (left, right microphone).

    Feed one :class:`~nico_sim.audio.inputs.AudioStep` per physics step with :meth:`step`, then
    :meth:`render` the episode; rendering is a pure function of the recorded steps and ``seed``.

    Args:
        sample_rate: audio samples per second.
        physics_dt: physics step, s; ``sample_rate * physics_dt`` must be a whole number.
        seed: non-negative integer; same seed and steps give the same samples bit for bit.
        servo_voices: voice of each motor name (default ``servo.SERVO_VOICES``).
        noise_floor_dbfs: RMS of the room and microphone noise floor per channel, dBFS.
    """

    def __init__(
        self,
        sample_rate: int = 48000,
        physics_dt: float = 1.0 / 240.0,
        seed: int = 0,
        servo_voices: Mapping[str, ServoVoice] | None = None,
        noise_floor_dbfs: float = NOISE_FLOOR_DBFS,
    ) -> None:
        if not isinstance(sample_rate, int) or isinstance(sample_rate, bool) or sample_rate < 8000:
            raise ValueError(f"sample_rate={sample_rate!r}; must be an integer >= 8000 Hz")
        if not (isinstance(physics_dt, (int, float)) and 0.0 < physics_dt <= 0.1):
            raise ValueError(f"physics_dt={physics_dt!r}; must be in (0, 0.1] s")
        spp = sample_rate * physics_dt
        if abs(spp - round(spp)) > 1e-6:
            raise ValueError(
                f"sample_rate * physics_dt = {spp!r} samples; must be a whole number of samples"
            )
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"seed={seed!r}; must be a non-negative integer")
        voices = dict(SERVO_VOICES if servo_voices is None else servo_voices)
        missing = [name for name in MOTOR_NAMES if name not in voices]
        if missing:
            raise ValueError(f"servo_voices lacks motor {missing[0]!r}; needs all of MOTOR_NAMES")
        if not math.isfinite(noise_floor_dbfs):
            raise ValueError(f"noise_floor_dbfs={noise_floor_dbfs!r}; must be finite")
        self.sample_rate = sample_rate
        self.physics_dt = float(physics_dt)
        self.samples_per_step = int(round(spp))
        self.seed = seed
        self.voices: tuple[ServoVoice, ...] = tuple(voices[name] for name in MOTOR_NAMES)
        self.noise_floor_dbfs = float(noise_floor_dbfs)
        self._response_cache: dict = {}
        self.reset()

    # -- recording ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget all recorded steps (start a new episode with the same settings)."""
        self._current: list[np.ndarray] = []
        self._speed: list[np.ndarray] = []
        self._motor_pos: list[np.ndarray] = []
        self._left: list[np.ndarray] = []
        self._right: list[np.ndarray] = []
        self._contact_rows: list[tuple] = []
        self._contact_pos: list[np.ndarray] = []
        self._impacts: list[ImpactEvent] = []
        self._last_impulse: dict = {}

    def step(self, audio_step: AudioStep) -> None:
        """Record one physics step; impacts are detected here (onsets and impulse jumps)."""
        if not isinstance(audio_step, AudioStep):
            raise TypeError(f"step() takes an AudioStep, got {type(audio_step).__name__}")
        k = len(self._current)
        self._current.append(audio_step.motor_current)
        self._speed.append(audio_step.motor_speed)
        self._motor_pos.append(audio_step.motor_positions)
        self._left.append(audio_step.left_ear)
        self._right.append(audio_step.right_ear)
        impulses: dict = {}
        for c in audio_step.contacts:
            impulse = c.normal_impulse if c.normal_impulse is not None else (
                c.normal_force * self.physics_dt
            )
            onset = 0.0
            if c.contact_id is not None:
                impulses[c.contact_id] = impulse
                previous = self._last_impulse.get(c.contact_id)
                if c.is_new or previous is None:
                    onset = impulse
                elif impulse > JUMP_RATIO * previous + MIN_IMPULSE:
                    onset = impulse - previous
            elif c.is_new:
                onset = impulse
            if onset >= MIN_IMPULSE:
                self._impacts.append(
                    ImpactEvent(k, tuple(c.position.tolist()), onset, c.object_material,
                                c.other_material)
                )
            if c.slip_speed > 0.0 or c.rolling_speed > 0.0:
                a, b = c.object_material, c.other_material
                self._contact_rows.append(
                    (k, c.normal_force, c.slip_speed, c.rolling_speed,
                     0.5 * (a.roughness + b.roughness), min(a.hardness, b.hardness))
                )
                self._contact_pos.append(c.position)
        self._last_impulse = impulses

    @property
    def n_steps(self) -> int:
        """Physics steps recorded so far."""
        return len(self._current)

    @property
    def n_samples(self) -> int:
        """Length of :meth:`render`'s output."""
        return self.n_steps * self.samples_per_step

    @property
    def impacts(self) -> tuple[ImpactEvent, ...]:
        """Impacts detected so far."""
        return tuple(self._impacts)

    # -- rendering ---------------------------------------------------------------------------
    def render(self, sources: Iterable[str] | None = None, limit: bool = True) -> np.ndarray:
        """The episode's microphone signal, float32 ``(n_samples, 2)`` (left, right); within
        [-1, 1] when ``limit`` is on.

        Args:
            sources: subset of ``SOURCES`` to mix (default all); each source's signal is the same
                as its share of the full mix.
            limit: apply the output soft limiter (``limiter.soft_limit``); without it the sum
                of the sources is returned as is.
        """
        if sources is None:
            chosen = SOURCES
        elif isinstance(sources, str):
            chosen = (sources,)
        else:
            chosen = tuple(sources)
        unknown = [s for s in chosen if s not in SOURCES]
        if unknown:
            raise ValueError(f"unknown audio source {unknown[0]!r}; allowed: {', '.join(SOURCES)}")
        n_steps, spp, sr = self.n_steps, self.samples_per_step, self.sample_rate
        out = np.zeros((2, n_steps * spp), dtype=np.float32)
        if n_steps == 0:
            return out.T.copy()
        left = np.stack(self._left)
        right = np.stack(self._right)
        if "servo" in chosen:
            rngs = tuple(np.random.default_rng([self.seed, _KEY_SERVO, m]) for m in range(N_MOTORS))
            render_servos(out, self.voices, np.stack(self._current), np.stack(self._speed),
                          np.stack(self._motor_pos), left, right, spp, sr, rngs)
        if "impact" in chosen:
            render_impacts(out, self._impacts, left, right, spp, sr, self.seed,
                           self._response_cache)
        if "scrape" in chosen or "roll" in chosen:
            track = self._contact_track()
            for name, key, bands in (("scrape", _KEY_SCRAPE, scrape_bands),
                                     ("roll", _KEY_ROLL, roll_bands)):
                if name in chosen:
                    rng = np.random.default_rng([self.seed, key])
                    render_bus(out, track, bands(track), n_steps, left, right, spp, sr, rng)
        if "floor" in chosen:
            rng = np.random.default_rng([self.seed, _KEY_FLOOR])
            out += noise_floor(rng, out.shape[1], sr, self.noise_floor_dbfs)
        stereo = out.T
        return soft_limit(stereo) if limit else np.ascontiguousarray(stereo)

    def _contact_track(self) -> ContactTrack:
        if not self._contact_rows:
            empty = np.zeros(0)
            return ContactTrack(empty.astype(np.int64), np.zeros((0, 3)), empty, empty, empty,
                                empty, empty)
        rows = np.array(self._contact_rows, dtype=np.float64)
        return ContactTrack(
            step=rows[:, 0].astype(np.int64),
            position=np.stack(self._contact_pos),
            normal_force=rows[:, 1],
            slip_speed=rows[:, 2],
            rolling_speed=rows[:, 3],
            roughness=rows[:, 4],
            hardness=rows[:, 5],
        )
