"""The four actions on representative objects: they do what their names say, the motors and
touch feel the object, the stream tells the actions apart, and it is reproducible."""
from __future__ import annotations

import numpy as np
import pytest

from nico_sim.actions import ACTIONS, UnknownActionError, action_script
from nico_sim.episode import run_episode
from nico_sim.motors import MODEL_MOTORS, MOTOR_DEG_LIMITS, MOTORS, MX64
from nico_sim.world import World

REPRESENTATIVE = ("medium_yellow die", "blue_plush ball")
SEEDS = (1, 2, 3)
_cache: dict = {}


def episode(name: str, action: str, seed: int):
    key = (name, action, seed)
    if key not in _cache:
        with World(seed=0) as w:
            _cache[key] = run_episode(w, name, action, seed)
    return _cache[key]


@pytest.mark.parametrize("name", REPRESENTATIVE)
@pytest.mark.parametrize("action", ACTIONS)
def test_each_action_moves_the_object_the_right_way(name, action):
    rec = episode(name, action, 1)
    dx, dy, dz = rec.outcome.displacement
    if action == "push":
        assert dx >= 0.02  # away from the robot
    elif action == "pull":
        assert dx <= -0.02  # towards it
    elif action == "lift":
        assert rec.outcome.max_rise >= 0.05 and not rec.outcome.dropped
        assert abs(dz) < 0.01  # and put back down
    else:
        assert abs(dy) >= 0.03 and abs(dy) > abs(dx)  # sideways
    assert rec.outcome.success, rec.outcome.reason
    assert 15.0 <= rec.time[-1] <= 25.5 and rec.n_frames <= 770  # EMIL's episode lengths


def _hold_current(rec) -> tuple[float, float]:
    hold = rec.phase == rec.phases.index("hold")
    return float(rec.current[hold, 1].mean()), float(rec.current[hold, 3].mean())  # shoulder_y, elbow_y


def test_holding_the_heavy_apple_draws_clearly_more_current_than_the_light_one():
    heavy = [_hold_current(episode("heavy_green apple", "lift", s)) for s in (1, 2)]
    light = [_hold_current(episode("light_green apple", "lift", s)) for s in (1, 2)]
    for (hs, he), (ls, le) in zip(heavy, light):
        # margin: the 0.075 kg difference held about 0.37 m out costs about 0.27 N m at the
        # shoulder, about 185 mA through the MX-64's 1.46 N m/A; require at least 100 mA and 15 %
        assert hs - ls >= 100.0 and hs >= 1.15 * ls, (hs, ls)
        assert he > le, (he, le)


def _closure_after_grip(rec) -> float:
    """Mean index and thumb motor position at the end of the grip (motor degrees: -160 open)."""
    end = np.flatnonzero(rec.phase == rec.phases.index("grip"))[-1]
    return float(rec.position_deg[end, 6:8].mean())


def test_soft_objects_let_the_fingers_close_further_than_a_hard_die():
    # the yellow sponge is 6.0 cm across, wider than the big die's 5.5 cm, yet the fingers
    # squeeze into it: by at least 30 motor degrees (of the -160..160 open..closed range)
    for seed in (1, 2):
        die = _closure_after_grip(episode("big_yellow die", "lift", seed))
        sponge = _closure_after_grip(episode("yellow sponge", "lift", seed))
        assert sponge > die + 30.0, (seed, sponge, die)


def _features(rec) -> np.ndarray:
    """Time-pooled 16-dim sensorimotor stream: mean and spread of each normalised channel in
    each quarter of the episode."""
    pos = np.stack([(rec.position_deg[:, i] - MOTOR_DEG_LIMITS[m][0]) / np.subtract(*MOTOR_DEG_LIMITS[m][::-1])
                    for i, m in enumerate(MODEL_MOTORS)], axis=1)
    cur = np.stack([rec.current[:, i] / (1000.0 if MOTORS[m].servo == MX64 else 280.0)
                    for i, m in enumerate(MODEL_MOTORS)], axis=1)
    sm = np.hstack([pos, cur])
    parts = np.array_split(sm, 4)
    return np.concatenate([np.concatenate([p.mean(axis=0), p.std(axis=0)]) for p in parts])


def test_the_four_actions_are_separable_from_the_sensorimotor_stream_alone():
    train = [(a, _features(episode(n, a, s))) for n in REPRESENTATIVE for a in ACTIONS for s in SEEDS[:2]]
    test = [(a, _features(episode(n, a, s))) for n in REPRESENTATIVE for a in ACTIONS for s in SEEDS[2:]]
    X = np.array([f for _, f in train])
    mu, sd = X.mean(axis=0), X.std(axis=0) + 1e-6
    centroids = {a: np.mean([(f - mu) / sd for b, f in train if b == a], axis=0) for a in ACTIONS}
    hits = [min(ACTIONS, key=lambda c: np.linalg.norm((f - mu) / sd - centroids[c])) == a for a, f in test]
    assert np.mean(hits) >= 0.95


def test_readings_stay_inside_emils_integrity_limits():
    for rec in list(_cache.values()) or [episode("medium_yellow die", "push", 1)]:
        assert rec.current.min() >= -10.0 and rec.current.max() <= 1000.0, (rec.object_name, rec.action)
        assert np.abs(rec.position_deg).max() <= 180.0
        assert np.abs(np.diff(rec.position_deg[:, :8], axis=0)).max() <= 10.0
        assert rec.n_frames >= 100


# episodes of the default corpus that once broke EMIL's rules: the hand bumping the pulled
# car on its way home (3286 mA), the forearm pushing the large ball in the scoot retreat
# (4160 mA), the thumb slipping round the heavy tomato (12.9 degrees in one row)
ONCE_BROKEN = (("green car", "pull", 1340225757), ("large_red ball", "scoot", 143671276),
               ("heavy tomato", "lift", 1991782716))


@pytest.mark.parametrize("name,action,seed", ONCE_BROKEN)
def test_contacts_after_the_action_stay_inside_emils_current_and_step_limits(name, action, seed):
    rec = episode(name, action, seed)
    arm = rec.current[:, :6]
    assert arm.max() <= 1000.0, f"peak arm current {arm.max():.0f} mA"
    assert np.abs(np.diff(rec.position_deg[:, :8], axis=0)).max() <= 10.0
    assert rec.outcome.success, rec.outcome.reason


def test_touch_sensor_feels_the_grasp_and_counts_its_samples():
    rec = episode("medium_yellow die", "lift", 1)
    hold = rec.phase == rec.phases.index("hold")
    start = rec.phase == 0
    force_hold = np.linalg.norm(rec.touch[hold], axis=1).mean()
    force_idle = np.linalg.norm(rec.touch[start], axis=1).mean()
    assert force_hold > 200.0 > 30.0 > force_idle  # counts of 1 mN: a grip of newtons vs the sensor noise
    assert np.all(np.diff(rec.touch_count) >= 3)  # 100 Hz sensor, 30 Hz rows


def test_same_seed_same_readings_bit_for_bit():
    a = episode("medium_yellow die", "scoot", 1)
    with World(seed=0) as w:
        b = run_episode(w, "medium_yellow die", "scoot", 1)
    for field in ("position_deg", "current", "touch", "touch_count", "object_position"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    with World(seed=0) as w:
        c = run_episode(w, "medium_yellow die", "scoot", 2)
    assert not np.array_equal(a.current[: min(a.n_frames, c.n_frames)], c.current[: min(a.n_frames, c.n_frames)])


def test_key_poses_are_readable_data_and_unknown_actions_are_one_clear_error():
    for a in ACTIONS:
        script = action_script(a)
        assert script.description and len(script.poses) >= 4
        assert any(p.hand for p in script.poses)
    with pytest.raises(UnknownActionError, match="'wave'.*push, pull, lift, scoot"):
        action_script("wave")


def _plan_at(name: str, action: str, dx: float):
    from nico_sim.actions import plan
    from nico_sim.episode import object_frame
    from nico_sim.objects.spawn import Placement, spawn
    from nico_sim.robot import ARM_JOINTS

    with World(seed=0) as w:
        obj = spawn(w, name, 0, settle=False, placement=Placement(dx, 0.0, 0.0))
        frame = object_frame(w, obj)
        home = w.robot.joint_angles(ARM_JOINTS)
    return frame, {s.phase: s for s in plan(action, frame, home, 1).segments}


def test_an_object_put_nearer_than_the_human_zone_is_reached_over_its_top():
    """Nearer the robot than the zone the human puts objects in, the sweep from home would
    cross a tall object: the reach passes above it and the approach keeps its distance
    from the spot; inside the zone the script's poses hold unchanged."""
    from nico_sim.actions.plan import REACH_CLEARANCE

    at_spot, spot_plan = _plan_at("big_yellow die", "pull", 0.0)
    near, near_plan = _plan_at("big_yellow die", "pull", -0.035)
    assert at_spot.nearness == 0.0 and near.nearness > 0.01
    assert spot_plan["reach"].target[2] < at_spot.hi[2] + REACH_CLEARANCE  # the script's height
    assert near_plan["reach"].target[2] >= near.hi[2] + REACH_CLEARANCE  # over the top
    # the same seed jitters both plans alike: the approach comes in by the nearness exactly
    setback = {k: p["enclose"].target[0] - p["approach"].target[0]
               for k, p in (("spot", spot_plan), ("near", near_plan))}
    assert setback["near"] == pytest.approx(setback["spot"] - near.nearness, abs=1e-9)


@pytest.mark.parametrize("name, action, dx", [("big_yellow die", "pull", -0.01), ("small_yellow die", "push", 0.02)])
def test_the_actions_succeed_at_the_ends_of_the_default_placement_range(name, action, dx):
    """The default `placement` range ends where the arm still does the action: a wide die
    pulled from the near end, a small one pushed from the far end."""
    from nico_sim.variation import DEFAULT_RANGES, SceneVariation

    assert dx in DEFAULT_RANGES["placement"]["dx_m"]
    with World(seed=0) as w:
        rec = run_episode(w, name, action, 1, variation=SceneVariation(placement=(dx, 0.0, 0.0)))
    assert rec.outcome.success, rec.outcome.reason


def test_a_banana_is_grasped_across_its_tube_below_its_top():
    """A banana curves sideways, so its tube under the hand lies off its bounding box's
    middle: the grasp point is centred across the tube there, and low enough that the
    fingers close below the tube's top rather than over it."""
    from nico_sim.actions.plan import GRASP_HEIGHT

    frame, _ = _plan_at("heavy banana", "lift", 0.0)
    point = frame.anchor("grasp")
    under = [(lo, hi) for lo, hi in frame.parts if lo[0] <= point[0] <= hi[0]]
    assert under, "no part of the banana under the grasp point"
    tube_middle = (min(lo[1] for lo, _ in under) + max(hi[1] for _, hi in under)) / 2
    assert point[1] == pytest.approx(tube_middle, abs=1e-4)
    assert abs(point[1] - frame.center[1]) > 0.002  # the box's middle is off the tube
    top = frame.hi[2] - frame.table_z
    assert point[2] - frame.table_z < min(top, GRASP_HEIGHT[0])


def test_the_small_banana_is_lifted_and_the_seal_let_go():
    """Taken across its tube and below its top, the small banana comes up in every trial
    (taken by its box's middle at the other toys' height it slipped out in two of three);
    the plush seal, put down, leaves the opened hand (it was carried off in one of three)."""
    outcomes = {(name, seed): episode(name, "lift", seed).outcome
                for name in ("small banana", "yellow seal") for seed in SEEDS}
    failed = {k: o.reason for k, o in outcomes.items() if not o.success}
    assert not failed, failed
