"""Physically driven contact audio for the NICO simulation: 48 kHz stereo microphone signal.

Pure synthesis from plain data (no PyBullet here). The simulation describes each physics step
(dt = 1/240 s, 200 audio samples at 48 kHz) with an :class:`AudioStep`; the synthesizer records
the steps and renders the episode::

    synth = AudioSynthesizer(sample_rate=48000, physics_dt=1/240, seed=episode_seed)
    for each physics step:
        synth.step(AudioStep(
            motor_current=cur,        # (10,) |current| / its maximum, in [0, 1], MOTOR_NAMES order
            motor_speed=vel,          # (10,) output-shaft angular speed, rad/s (sign ignored)
            motor_positions=pos,      # (10, 3) world position of each motor, m
            left_ear=l, right_ear=r,  # (3,) world positions of the two head microphones, m
            contacts=(Contact(
                position=p,                        # (3,) world contact point, m
                object_material=MATERIALS["plastic_hard"].scaled(0.03),  # moving body
                other_material=MATERIALS["wood"],                        # what it touches
                normal_force=fn,                   # N
                slip_speed=vs,                     # m/s, tangential relative speed at the point
                rolling_speed=vr,                  # m/s, 0 unless rolling (balls, car wheels)
                normal_impulse=fn * dt,            # N*s over the step (None: normal_force * dt)
                is_new=pair_not_in_contact_last_step,
                contact_id=(bodyA, linkA, bodyB, linkB)),  # stable per body pair, optional
                ...),
        ))
    audio = synth.render()                    # float32 (n_steps * 200, 2), left/right, in [-1, 1]
    servo_only = synth.render(sources=("servo",), limit=False)   # one source, for analysis

Give one Contact per touching body pair and step (sum the forces of PyBullet's manifold points,
force-weighted mean position). An impact sounds when a contact is new (``is_new``, or its
``contact_id`` was absent in the previous step) or when a persisting contact's impulse jumps
(``J > JUMP_RATIO * J_prev + MIN_IMPULSE``); contacts that slip or roll feed the scrape and
rolling noise.

Sources (``SOURCES``): ``servo`` (gear whine + brush noise per motor: pitch follows speed, level
follows current; silent when still), ``impact`` (modal synthesis of both bodies' materials and
size, amplitude ~ impulse ** 0.8), ``scrape`` (octave-band noise shaped by roughness and slip
speed, level ~ sqrt(normal force * slip speed)), ``roll`` (low rumble following rolling speed),
``floor`` (room + microphone noise, ``NOISE_FLOOR_DBFS`` = -60 dBFS RMS per channel).
Each source is placed binaurally from its position relative to the two ears (1/r with a 5 cm
near-field clamp, fractional-delay time difference, frequency-dependent head shadow; see
:mod:`.spatial`). Levels leave headroom; the output passes a soft limiter (:mod:`.limiter`, knee
at -2 dBFS), so no sample ever leaves [-1, 1]. Same steps and seed give identical samples.

Typical levels with the microphones about 0.36 m from the source: noise floor -60 dBFS RMS;
an MX-64 arm motor at 1 rad/s and half current about -40 dBFS RMS; a 3 cm die hitting the
table with 0.01 N*s about -17 dBFS peak; a toy apple pressed with 4 N and dragged at 0.05 m/s
about -41 dBFS RMS (0.5 N: -50 dBFS). Source parameters are module constants
(``servo.SERVO_VOICES``, ``impact.IMPACT_LEVEL``, ``friction.SCRAPE_LEVEL``, ...).
"""

from .impact import ImpactEvent
from .inputs import MOTOR_NAMES, N_MOTORS, AudioStep, Contact
from .limiter import LIMIT_THRESHOLD, soft_limit
from .materials import MATERIALS, AcousticMaterial, get_material
from .noise import NOISE_FLOOR_DBFS
from .servo import SERVO_VOICES, ServoVoice
from .spatial import REFERENCE_DISTANCE_M, SPEED_OF_SOUND
from .synthesizer import SOURCES, AudioSynthesizer

__all__ = [
    "AcousticMaterial",
    "AudioStep",
    "AudioSynthesizer",
    "Contact",
    "ImpactEvent",
    "LIMIT_THRESHOLD",
    "MATERIALS",
    "MOTOR_NAMES",
    "N_MOTORS",
    "NOISE_FLOOR_DBFS",
    "REFERENCE_DISTANCE_M",
    "SERVO_VOICES",
    "SOURCES",
    "SPEED_OF_SOUND",
    "ServoVoice",
    "get_material",
    "soft_limit",
]
