"""The 30 EMIL objects: catalog facts, orderings, placement, physics that tells them apart."""
from __future__ import annotations

import math

import numpy as np
import pytest

from nico_sim.objects import UnknownObjectError, catalog, object_spec, spawn
from nico_sim.objects.builder import contact_stiffness
from nico_sim.objects.catalog import EMIL_OBJECT_NAMES, HAND_FIT, validate
from nico_sim.objects.textures import texture_image
from nico_sim.world import World


def test_exactly_30_unique_emil_objects_with_every_property_plausible():
    specs = catalog()
    assert len(specs) == 30
    assert len(set(specs)) == 30
    assert set(specs) <= set(EMIL_OBJECT_NAMES)
    for s in specs.values():
        validate(s)  # raises on any property outside its plausible range
        assert s.description and s.material and s.noun
        assert 0.01 <= s.size <= 0.15


def test_orderings_the_names_promise():
    m = {n: s.mass for n, s in catalog().items()}
    assert m["heavy_green apple"] >= 2 * m["light_green apple"]
    assert m["heavy tomato"] >= 2 * m["light tomato"]
    assert m["heavy banana"] >= 2 * max(m["small banana"], m["plush banana"])
    big, med, small = (object_spec(f"{k}_yellow die").size for k in ("big", "medium", "small"))
    assert big >= 1.2 * med and med >= 1.2 * small  # visible steps
    assert object_spec("large_red ball").size >= 1.3 * object_spec("small_red ball").size
    soft = [s for s in catalog().values() if s.characteristic == "plush" or s.category == "sponge"]
    assert len(soft) >= 6
    for s in soft:
        assert s.softness >= 0.7 and s.mass <= 0.04, s.name
        assert contact_stiffness(s) is not None
    for s in catalog().values():
        if s.category == "die":
            assert s.softness == 0.0 and contact_stiffness(s) is None
        if s.rolls:
            assert s.rolling_friction <= 0.02


@pytest.mark.parametrize("name", list(catalog()))
def test_each_object_spawns_settles_and_stays_put(name):
    with World(seed=0) as w:
        obj = spawn(w, name, seed=5)  # includes 0.5 s of settling
        bc = w.bc
        lin, ang = bc.getBaseVelocity(obj.body)
        assert np.linalg.norm(lin) < 0.01 and np.linalg.norm(ang) < 0.2
        p0 = np.array(bc.getBasePositionAndOrientation(obj.body)[0])
        assert bc.getContactPoints(obj.body, w.table)  # resting on the table
        assert not bc.getClosestPoints(obj.body, w.robot.body, 0.01)  # clear of the resting hand
        worst = 0.0
        for _ in range(8):
            w.step(60)
            p = np.array(bc.getBasePositionAndOrientation(obj.body)[0])
            worst = max(worst, float(np.linalg.norm(p - p0)))
        assert worst < 0.005
        # the part the hand grasps lies on the mark (within the placement's variation)
        yaw = bc.getEulerFromQuaternion(bc.getBasePositionAndOrientation(obj.body)[1])[2]
        grasped = p0[:2] - obj.spec.grasp_setback * np.array([np.cos(yaw), np.sin(yaw)])
        assert np.linalg.norm(grasped - w.marked_spot[:2]) < 0.025


def test_same_seed_same_placement_different_seed_different():
    def pose(seed):
        with World(seed=0) as w:
            o = spawn(w, "red car", seed=seed, settle=False)
            p, q = w.bc.getBasePositionAndOrientation(o.body)
            return np.array(p + q)

    a, b, c = pose(11), pose(11), pose(12)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert 0.0005 < np.linalg.norm(a[:2] - c[:2]) < 0.04


def test_unknown_object_lists_the_valid_names():
    with pytest.raises(UnknownObjectError) as e:
        object_spec("green banana")
    msg = str(e.value)
    assert "'green banana'" in msg and "'heavy banana'" in msg and "'yellow seal'" in msg


def _push(name: str, velocity) -> float:
    """Give the object a push (an initial velocity) and return how far it went in 1.5 s."""
    with World(seed=0) as w:
        o = spawn(w, name, seed=0)
        p0 = np.array(w.bc.getBasePositionAndOrientation(o.body)[0])
        w.bc.resetBaseVelocity(o.body, linearVelocity=velocity)
        w.step(360)
        return float(np.linalg.norm(np.array(w.bc.getBasePositionAndOrientation(o.body)[0]) - p0))


def test_a_pushed_ball_rolls_farther_than_a_pushed_die_of_similar_mass():
    ball, die = object_spec("large_red ball"), object_spec("medium_yellow die")
    assert abs(ball.mass - die.mass) / die.mass < 0.2
    assert _push(ball.name, (0.25, 0, 0)) > 5 * _push(die.name, (0.25, 0, 0))


def test_a_car_rolls_forward_more_easily_than_sideways():
    def travel(direction):
        with World(seed=0) as w:
            o = spawn(w, "blue car", seed=0)
            bc = w.bc
            p0, q = bc.getBasePositionAndOrientation(o.body)
            R = np.array(bc.getMatrixFromQuaternion(q)).reshape(3, 3)
            force = 0.12 * (R[:, 0] if direction == "forward" else R[:, 1])
            for _ in range(120):
                pos = bc.getBasePositionAndOrientation(o.body)[0]
                bc.applyExternalForce(o.body, -1, force.tolist(), pos, bc.WORLD_FRAME)
                w.step()
            wheel_turn = abs(bc.getJointState(o.body, 0)[0])
            return float(np.linalg.norm(np.array(bc.getBasePositionAndOrientation(o.body)[0]) - np.array(p0))), wheel_turn

    fwd, turn = travel("forward")
    side, _ = travel("side")
    assert fwd > 3 * side
    assert turn > 1.0  # the wheels really turned (rad)


def test_textures_are_deterministic_and_distinct():
    a = texture_image(object_spec("big_yellow die"))
    assert np.array_equal(a, texture_image(object_spec("big_yellow die")))
    assert not np.array_equal(a, texture_image(object_spec("yellow sponge")))
    dark = (a.sum(axis=2) < 150).mean()
    assert 0.05 < dark < 0.4  # the die's dots


@pytest.mark.parametrize("name", ["red car", "green sponge", "blue_plush ball", "purple duck"])
def test_the_objects_colour_shows_in_a_rendered_frame(name):
    spec = object_spec(name)
    with World(seed=0) as w:
        o = spawn(w, name, seed=0)
        bc = w.bc
        target = w.marked_spot + np.array([0, 0, 0.02])
        view = bc.computeViewMatrix(target + np.array([-0.12, 0.0, 0.16]), target, [1, 0, 0])
        proj = bc.computeProjectionMatrixFOV(50, 1.0, 0.01, 2.0)
        _, _, rgb, _, seg = bc.getCameraImage(96, 96, view, proj, renderer=bc.ER_TINY_RENDERER)
        rgb = np.asarray(rgb, np.uint8).reshape(96, 96, 4)[..., :3].astype(float)
        mask = (np.asarray(seg).reshape(96, 96) & ((1 << 24) - 1)) == o.body
        assert mask.sum() > 200
        mean = rgb[mask].mean(axis=0)
        want = np.asarray(spec.color) * 255
        # the object's own colour dominates its pixels (lighting scales it)
        assert np.corrcoef(mean, want)[0, 1] > 0.8 or np.abs(mean / mean.max() - want / want.max()).max() < 0.25


def test_a_toy_that_turns_freely_fits_the_open_hand_at_every_yaw():
    """A toy the placement may turn any way must fit between the open fingers and the thumb
    however it lies: a square box across its corners too (the big die does not: it lies
    front first like the long toys)."""
    free = [s for s in catalog().values() if s.turns_freely]
    assert {"white cube", "small_yellow die", "blue ball"} <= {s.name for s in free}
    assert "big_yellow die" not in {s.name for s in free}
    for s in free:
        hx, hy, _ = s.half_extents
        for deg in range(0, 91, 5):
            a = math.radians(deg)
            across = 2 * (hx * abs(math.sin(a)) + hy * abs(math.cos(a))) if s.shape == "box" else 2 * hy
            assert across <= HAND_FIT + 1e-9, (s.name, deg, across)
