"""Scene variation (`collect run --vary`): each knob changes what it should and nothing else,
values come from the seed, are recorded, and bad knobs or ranges are one error line."""
from __future__ import annotations

import json
import math
import sqlite3

import numpy as np
import pytest

from collect import layout
from collect.corpus.verify import verify_corpus
from nico_sim.motors import EMIL_MOTORS, MOTORS, MX64
from nico_sim.recording import RecordingSettings, record_sample
from nico_sim.render.cameras import CameraSettings
from nico_sim.variation import (
    DEFAULT_RANGES,
    KNOBS,
    MX64_TICK_DEG,
    SCENE_VARIANTS,
    SR_TICK_DEG,
    VariationError,
    check_ranges,
    draw_variation,
    kelvin_rgb,
    tinted,
)

OBJECT, ACTION, SEED = "big_yellow die", "push", 20
HEAD = [EMIL_MOTORS.index("head_z"), EMIL_MOTORS.index("head_y")]
ARM = [i for i in range(len(EMIL_MOTORS)) if i not in HEAD]


# ---------------------------------------------------------------------------------------
# drawing
# ---------------------------------------------------------------------------------------

def test_the_same_seed_draws_the_same_values_and_another_seed_others():
    a, b, c = (draw_variation(KNOBS, s) for s in (7, 7, 8))
    assert a == b and a != c
    assert a.placement != c.placement and a.light != c.light and a.head_offset_deg != c.head_offset_deg


def test_a_knob_added_leaves_the_other_knobs_values_as_they_were():
    alone = draw_variation(["lighting"], 3)
    together = draw_variation(["placement", "lighting", "noise"], 3)
    assert together.light == alone.light and together.placement is not None


def test_drawn_values_stay_in_their_ranges():
    ranges = check_ranges({"placement": {"dx_m": [-0.01, 0.02], "dy_m": [-0.03, 0.0]},
                           "lighting": {"kelvin": [3000, 4000]}})
    for seed in range(50):
        v = draw_variation(["placement", "lighting", "camera"], seed, ranges)
        dx, dy, yaw = v.placement
        assert -0.01 <= dx <= 0.02 and -0.03 <= dy <= 0.0 and abs(yaw) <= math.pi
        assert 3000 <= v.light.kelvin <= 4000 and 0.2 <= v.light.diffuse <= 0.5
        assert math.isclose(np.linalg.norm(v.light.direction), 1.0, abs_tol=1e-5) and v.light.direction[2] > 0
        assert all(abs(d) <= 4.0 for d in v.head_offset_deg)


@pytest.mark.parametrize("name, free", [("blue ball", True), ("yellow apple", True), ("white cube", True),
                                        ("red car", False), ("pink tissues", False), ("small banana", False),
                                        ("big_yellow die", False)])
def test_a_long_toy_lies_front_first_and_a_round_or_square_one_any_way(name, free):
    """The open hand spans a long toy's width, not its length: its yaw stays within
    long_yaw_deg; a round one, or a square one whose corners fit the open hand, takes a full
    turn (the big die turned 45 degrees is 7.8 cm across, wider than the hand closes on)."""
    yaws = np.array([math.degrees(draw_variation(["placement"], s, object_name=name).placement[2])
                     for s in range(200)])
    if free:
        assert np.ptp(yaws) > 300
    else:
        assert np.abs(yaws).max() <= DEFAULT_RANGES["placement"]["long_yaw_deg"] + 1e-9
        assert np.ptp(yaws) > DEFAULT_RANGES["placement"]["long_yaw_deg"]  # drawn, not fixed


def test_warmer_light_is_redder():
    warm, neutral = kelvin_rgb(2700), kelvin_rgb(6500)
    assert neutral == (1.0, 1.0, 1.0)
    assert warm[0] == 1.0 and warm[2] < warm[1] < 1.0


@pytest.mark.parametrize("ranges, part", [
    ({"colour": {}}, "unknown knob 'colour'"),
    ({"placement": {"radius": 1}}, "placement.radius: unknown range"),
    ({"placement": {"dx_m": [-0.5, 0.0]}}, "placement.dx_m = [-0.5, 0.0]"),
    ({"placement": {"dy_m": 0.02}}, "placement.dy_m = 0.02: must be [low, high]"),
    ({"lighting": {"kelvin": [6000, 3000]}}, "lighting.kelvin"),
    ({"lighting": {"kelvin": 4000}}, "[low, high]"),
    ({"room": {"far_wall_m": [1.0, 2.0]}}, "room.far_wall_m = [1.0, 2.0]"),
    ({"room": {"sill_m": 0.3}}, "room.sill_m"),
    ({"distractors": {"count": [1, 5]}}, "distractors.count = [1, 5]"),
    ({"distractors": {"count": [1, 1.5]}}, "whole numbers"),
])
def test_a_range_out_of_its_limits_is_refused_by_name(ranges, part):
    with pytest.raises(VariationError, match=part.replace("[", r"\[").replace(".", r"\.")):
        check_ranges(ranges)


# ---------------------------------------------------------------------------------------
# each knob in a recording
# ---------------------------------------------------------------------------------------

SETTINGS = RecordingSettings(camera=CameraSettings(width=48, height=36), teacher=False, audio=True)


@pytest.fixture(scope="module")
def base():
    return record_sample(OBJECT, ACTION, SEED, SETTINGS)


def _varied(knob: str):
    return record_sample(OBJECT, ACTION, SEED, SETTINGS, variation=draw_variation([knob], 11))


def test_lighting_changes_the_pixels_and_nothing_else(base):
    rec = _varied("lighting")
    assert not np.array_equal(rec.right, base.right) and not np.array_equal(rec.left, base.left)
    assert np.array_equal(rec.episode.position_deg, base.episode.position_deg)
    assert np.array_equal(rec.episode.current, base.episode.current)
    assert np.array_equal(rec.audio, base.audio)
    assert rec.variation["lighting"]["kelvin"] == draw_variation(["lighting"], 11).light.kelvin
    assert rec.camera_record["light"]["lightColor"] == list(draw_variation(["lighting"], 11).light.color)


def test_placement_moves_the_object_and_the_arms_path(base):
    v = draw_variation(["placement"], 11)
    rec = _varied("placement")
    moved = rec.episode.object_position[0, :2] - base.episode.object_position[0, :2]
    assert np.linalg.norm(moved) > 0.01  # the drawn offset is centimetres, the unvaried one millimetres
    assert rec.episode.placement.yaw == v.placement[2]
    assert not np.array_equal(rec.episode.position_deg[:, ARM], base.episode.position_deg[:, ARM])
    assert rec.boxes[0] != base.boxes[0]  # the ground-truth box moves with it


def test_camera_turns_the_head_which_the_logged_head_positions_show(base):
    v = draw_variation(["camera"], 11)
    rec = _varied("camera")
    logged = rec.episode.position_deg[0, HEAD] - base.episode.position_deg[0, HEAD]
    scale = np.array([MOTORS[EMIL_MOTORS[i]].sign * MOTORS[EMIL_MOTORS[i]].scale for i in HEAD])
    assert np.allclose(logged, scale * np.array(v.head_offset_deg), atol=0.05)
    assert not np.array_equal(rec.right, base.right)
    assert np.array_equal(rec.episode.position_deg[:, ARM], base.episode.position_deg[:, ARM])


def test_noise_changes_the_streams_by_its_level_and_not_the_video(base):
    v = draw_variation(["noise"], 11)
    rec = _varied("noise")
    assert np.array_equal(rec.right, base.right)
    jitter = rec.episode.position_deg - base.episode.position_deg
    tick = np.array([MX64_TICK_DEG if MOTORS[m].servo == MX64 else SR_TICK_DEG for m in EMIL_MOTORS])
    assert np.any(jitter != 0) and np.all(np.abs(jitter) <= tick[None, :] + 1e-9)
    assert np.array_equal(rec.episode.current, base.episode.current)
    residual = (rec.audio - base.audio).astype(np.float64)
    rms_dbfs = 20 * np.log10(np.sqrt(np.mean(residual ** 2)))
    assert abs(rms_dbfs - v.mic_dbfs) < 0.5


# ---------------------------------------------------------------------------------------
# through collect run
# ---------------------------------------------------------------------------------------

TINY_VARIED = ["--objects", OBJECT, "--actions", ACTION, "--trials", "1", "--resolution", "48x36",
               "--vgg-weights", "random", "--vgg-size", "32", "--workers", "1", "--quiet"]


def test_a_varied_corpus_records_its_values_and_verifies(tmp_path, capsys):
    from collect.cli import main

    out = tmp_path / "corpus"
    assert main(["run", "--out", str(out), *TINY_VARIED, "--vary", "lighting,placement"]) == 0
    assert verify_corpus(out)[0] == []
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    assert "scene variation per sample: placement (dx_m [-0.01, 0.02]" in capsys.readouterr().out
    manifest = json.loads((out / ACTION / str(SEED) / layout.MANIFEST_FILE).read_text())
    drawn = manifest["variation"]
    assert set(drawn) == {"placement", "lighting"}
    assert manifest["placement"]["yaw"] == pytest.approx(math.radians(drawn["placement"]["yaw_deg"]))
    settings = json.loads(layout.state_path(out, layout.SETTINGS_FILE).read_text())
    assert settings["vary"] == ["placement", "lighting"]
    assert settings["vary_ranges"]["placement"]["dy_m"] == [-0.025, 0.025]
    assert sorted(settings["vary_ranges"]) == ["lighting", "placement"]  # only the varied knobs'
    # the visual features redone with other settings keep the variation settings
    assert main(["features", str(out), "--vgg-weights", "random", "--vgg-size", "40", "--quiet"]) == 0
    with sqlite3.connect(out / layout.DB_FILE) as conn:
        (column,) = conn.execute("SELECT variation FROM sample").fetchone()
    assert json.loads(column) == drawn
    # the same corpus again without --vary is another corpus: refused
    assert main(["run", "--out", str(out), *TINY_VARIED]) == 2


@pytest.mark.parametrize("extra, part", [
    (["--vary", "colour"], "unknown --vary knob 'colour'"),
    (["--vary-config", "CONFIG"], "without --vary"),
    (["--vary", "placement", "--vary-config", "CONFIG"], "placement.dx_m = [-0.5, 0.0]"),
    (["--vary", "lighting", "--vary-config", "CONFIG"], "ranges for placement, which --vary does not name"),
])
def test_bad_variation_input_is_one_error_line_and_writes_nothing(tmp_path, cli_error, extra, part):
    config = tmp_path / "ranges.toml"
    config.write_text("[placement]\ndx_m = [-0.5, 0.0]\n")
    out = tmp_path / "corpus"
    line = cli_error(["run", "--out", str(out), *TINY_VARIED, *[str(config) if a == "CONFIG" else a for a in extra]])
    assert part in line
    assert not out.exists() or not any(out.iterdir())


# ---------------------------------------------------------------------------------------
# scene variants (CALVIN-style) and the variant hold-out
# ---------------------------------------------------------------------------------------

def test_scene_variants_record_one_trial_each_and_pack_their_names(tmp_path, capsys):
    from collect.cli import main
    from collect.packed import load_packed

    out = tmp_path / "corpus"
    assert main(["run", "--out", str(out), *TINY_VARIED, "--scene-variant", "A,B"]) == 0
    assert verify_corpus(out)[0] == []
    manifests = {d.name: json.loads((d / layout.MANIFEST_FILE).read_text()) for d in layout.list_sample_dirs(out)}
    by_trial = {m["trial"]: m for m in manifests.values()}
    assert sorted(by_trial) == [1, 2]  # --trials 1 in each of 2 variants
    assert by_trial[1]["variation"] == {"scene_variant": "A"}
    b = by_trial[2]["variation"]
    assert b["scene_variant"] == "B"
    assert b["placement_shift"] == dict(zip(("dx_m", "dy_m"), SCENE_VARIANTS["B"].placement_shift))
    assert by_trial[2]["camera"]["light"]["lightColor"] == list(SCENE_VARIANTS["B"].light.color)
    packed = load_packed(out)
    trial_of = {f"{m['action']}/{m['sample_number']}": m["trial"] for m in manifests.values()}
    assert [{1: "A", 2: "B"}[trial_of[s]] for s in packed.sample_id] == packed.scene_variant.tolist()
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    assert "scene variants: A, B" in capsys.readouterr().out


@pytest.mark.parametrize("extra, part", [
    (["--scene-variant", "E"], "unknown --scene-variant 'E'"),
    (["--scene-variant", "A,A"], "a variant named twice"),
    (["--scene-variant", "A,B", "--vary", "lighting"], "the variants fix"),
])
def test_bad_scene_variants_are_one_error_line(tmp_path, cli_error, extra, part):
    out = tmp_path / "corpus"
    assert part in cli_error(["run", "--out", str(out), *TINY_VARIED, *extra])
    assert not out.exists() or not any(out.iterdir())


def _variant_corpus(tmp_path):
    from collect.corpus.synthetic import make_synthetic_corpus
    from collect.layout import packed_path
    from collect.packed import load_packed, write_packed

    corpus = make_synthetic_corpus(tmp_path / "synth", 48, 0, max_len=40)
    packed = load_packed(corpus)
    packed.scene_variant = np.array(["ABCD"[i % 4] for i in range(packed.n_pairs)])
    write_packed(packed_path(corpus, False), packed)
    return corpus, packed


def test_the_variant_holdout_tests_on_one_variant_and_trains_on_the_others(tmp_path):
    from model.splits import SplitKeys, make_holdout_split

    _, packed = _variant_corpus(tmp_path)
    keys = SplitKeys.of(packed)
    splits = [make_holdout_split(keys, "variant:D", seed) for seed in (0, 1)]
    for s in splits:
        assert set(packed.scene_variant[s.test]) == {"D"} and len(s.test) == int((packed.scene_variant == "D").sum())
        assert "D" not in set(packed.scene_variant[s.train]) | set(packed.scene_variant[s.val])
        outside = len(s.train) + len(s.val)
        assert len(s.val) == round(outside / 7)  # 12.5 % of the whole is 1/7 of the 87.5 % outside test
        assert set(s.train).isdisjoint(s.val)
    assert not np.array_equal(splits[0].val, splits[1].val)  # the seed draws validation, test stays


def test_model_train_with_the_variant_holdout_records_it(tmp_path):
    from model.cli import main as model_main

    corpus, packed = _variant_corpus(tmp_path)
    run = tmp_path / "run"
    assert model_main(["train", "--corpus", str(corpus), "--splits", "2", "--epochs", "2", "--holdout", "variant:C",
                       "--out", str(run), "--no-progress", "--threads", "1"]) == 0
    results = json.loads((run / "results.json").read_text())
    assert results["holdout"] == "variant:C"
    for s in json.loads((run / "splits.json").read_text()):
        assert set(packed.scene_variant[s["test"]]) == {"C"}


def test_the_variant_holdout_on_a_corpus_without_variants_is_one_error_line(tmp_path, capsys):
    from collect.corpus.synthetic import make_synthetic_corpus
    from model.cli import main as model_main

    corpus = make_synthetic_corpus(tmp_path / "plain", 20, 0, max_len=30)
    assert model_main(["train", "--corpus", str(corpus), "--splits", "1", "--epochs", "1", "--holdout", "variant:D",
                       "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no scene variants" in err[0]


def test_texture_changes_the_table_and_the_objects_shade_not_motors_or_audio(base):
    from nico_sim.objects.catalog import object_spec

    v = draw_variation(["texture"], 11)
    rec = _varied("texture")
    assert not np.array_equal(rec.right, base.right)
    assert np.array_equal(rec.episode.position_deg, base.episode.position_deg)
    assert np.array_equal(rec.audio, base.audio)
    assert rec.variation["texture"]["table"] == v.table_texture
    # the shade stays within its colour name: hue within the range, the colour's order of channels kept
    import colorsys
    base_rgb = object_spec(OBJECT).color
    shade = tinted(base_rgb, v.object_tint)
    dh = (colorsys.rgb_to_hsv(*shade)[0] - colorsys.rgb_to_hsv(*base_rgb)[0] + 0.5) % 1.0 - 0.5
    assert abs(dh * 360.0) <= 6.0 + 1e-6 and shade != tuple(base_rgb)


def test_each_table_texture_is_its_own_image():
    from nico_sim.render.table_textures import TABLE_TEXTURES, table_texture_image

    images = [table_texture_image(t) for t in TABLE_TEXTURES]
    assert all(img.shape == (256, 256, 3) and img.dtype == np.uint8 for img in images)
    assert len({img.tobytes() for img in images}) == len(TABLE_TEXTURES)
    assert np.array_equal(images[0], table_texture_image(TABLE_TEXTURES[0]))  # deterministic


# ---------------------------------------------------------------------------------------
# room and distractors
# ---------------------------------------------------------------------------------------

WITH_TEACHER = RecordingSettings(camera=CameraSettings(width=48, height=36), teacher=True, audio=True)


@pytest.fixture(scope="module")
def base_teacher():
    return record_sample(OBJECT, ACTION, SEED, WITH_TEACHER)


def _same_streams(rec, base) -> None:
    assert np.array_equal(rec.episode.position_deg, base.episode.position_deg)
    assert np.array_equal(rec.episode.current, base.episode.current)
    assert np.array_equal(rec.audio, base.audio)
    assert rec.boxes == base.boxes  # the ground truth is the object's, where it was


def test_room_changes_the_eye_and_teacher_views_not_motors_currents_or_audio(base_teacher):
    v = draw_variation(["room"], 11)
    rec = record_sample(OBJECT, ACTION, SEED, WITH_TEACHER, variation=v)
    for view in ("left", "right", "teacher"):
        changed = (getattr(rec, view) != getattr(base_teacher, view)).any(axis=-1).mean()
        assert changed > 0.05, f"{view}: {changed:.1%} of the pixels changed"
    _same_streams(rec, base_teacher)
    assert rec.variation == {"room": v.room.as_record()}
    assert draw_variation(["room"], 11).room == v.room != draw_variation(["room"], 12).room


def test_a_room_laid_under_with_the_table_equals_drawing_it_each_frame():
    from nico_sim.kinematics import ARM_JOINTS
    from nico_sim.recording import vary_scene
    from nico_sim.render.backdrop import TableBackdrop
    from nico_sim.render.cameras import EyeCameras, TeacherCamera
    from nico_sim.world import World

    def frames(with_backdrop: bool, knobs=("room", "texture")) -> list[np.ndarray]:
        v = draw_variation(knobs, 5)
        with World(seed=0) as w:
            room = vary_scene(w, v)
            bd = TableBackdrop(w.bc, w.table, v.table_texture, room) if with_backdrop else None
            eyes = EyeCameras(w.bc, w.robot, SETTINGS.camera, w.marked_spot, bd)
            teacher = TeacherCamera(w.bc, SETTINGS.camera, backdrop=bd)
            out = []
            home = dict(zip(ARM_JOINTS, w.robot.joint_angles(ARM_JOINTS)))
            for lift in (0.0, -0.5):  # the arm in front of the table and the room, then raised
                w.robot.reset({"r_shoulder_y": float(home["r_shoulder_y"]) + lift})
                for f in (eyes.render("left", segmentation=True), eyes.render("right"), teacher.render(segmentation=True)):
                    out += [f.rgb.copy(), f.seg.copy()]
            if bd is not None:
                assert bd.laid == 6 and bd.redrawn == 0
                scene_alone = EyeCameras(w.bc, w.robot, SETTINGS.camera, w.marked_spot).render("left").seg
                assert set(room.bodies).isdisjoint(np.unique(scene_alone))  # the room is drawn from the backdrop
                assert set(room.bodies) & set(np.unique(out[1]))
                bd.close()
            return out

    drawn, laid = frames(False), frames(True)
    assert not np.array_equal(drawn[4], frames(False, ("texture",))[4])  # the room shows to the teacher
    for i, (a, b) in enumerate(zip(drawn, laid)):
        assert np.array_equal(a, b), f"image {i} differs in {int((a != b).sum())} values"


def test_a_rooms_walls_stand_beyond_the_arm_and_collide_with_nothing():
    from nico_sim import urdf_builder as ub
    from nico_sim.render.room import Room, build_room, check_room
    from nico_sim.world import World

    rooms = [draw_variation(["room"], s, check_ranges({"room": {"back_wall_m": [0.5, 0.5], "side_wall_m": [1.0, 1.0]}})).room
             for s in range(20)]
    assert len({r.wall for r in rooms}) > 1 and len({r.floor for r in rooms}) > 1
    for r in rooms:
        check_room(r)  # the nearest walls the limits allow
        assert abs(r.window_y_m) + r.window_width_m / 2 <= r.side_wall_m
    with World(seed=0) as w:
        built = build_room(w.bc, rooms[0])
        assert all(w.bc.getCollisionShapeData(b, -1) == () for b in built.bodies)
    with pytest.raises(ValueError, match="arm's reach"):
        check_room(Room("sage", "oak", 2.0, ub.ARM_REACH - 0.01, 1.5, 0.0, 1.0, 0.3))


def _distractor_episode(object_name: str, action: str, seed: int, variation):
    """An episode with the variation's distractors; each physics step, which distractor the
    robot or the object touched; returns (episode, distractor bodies, poses put down, touched)."""
    from nico_sim.episode import run_episode
    from nico_sim.world import World

    with World(seed=0) as w:
        seen: dict = {"touched": set()}

        def on_object(obj):
            seen["obj"] = obj.body
            seen["bodies"] = list(range(obj.body + 1, w.bc.getNumBodies()))
            seen["poses"] = [w.bc.getBasePositionAndOrientation(b)[0][:2] for b in seen["bodies"]]

        def on_step(_torque, _speed):
            for b in seen["bodies"]:
                for other in (w.robot_id, seen["obj"]):
                    if w.bc.getContactPoints(bodyA=other, bodyB=b):
                        seen["touched"].add((other, b))

        episode = run_episode(w, object_name, action, seed, on_object=on_object, on_step=on_step, variation=variation)
    return episode, seen["bodies"], seen["poses"], seen["touched"]


@pytest.mark.parametrize("object_name, action, seed", [
    (OBJECT, ACTION, 0),  # a duck on the far edge, straight beyond the push
    ("large_red ball", "scoot", 3),  # the ball that rolled the farthest in the default corpus
])
def test_distractors_are_other_objects_the_arm_and_the_object_never_touch(object_name, action, seed):
    v = draw_variation(["distractors"], seed, object_name=object_name)
    episode, bodies, poses, touched = _distractor_episode(object_name, action, seed, v)
    assert len(bodies) == len(v.distractors) >= 1
    assert all(d.name != object_name for d in v.distractors)
    assert np.allclose(poses, [(d.x, d.y) for d in v.distractors])  # the extra bodies are the distractors
    assert touched == set()
    assert episode.object_name == object_name


def test_distractors_appear_in_the_views_leave_the_streams_and_are_recorded(base_teacher):
    v = draw_variation(["distractors"], 0, object_name=OBJECT)  # a duck on the far edge, which the eyes see
    rec = record_sample(OBJECT, ACTION, SEED, WITH_TEACHER, variation=v)
    for view in ("left", "right", "teacher"):
        assert not np.array_equal(getattr(rec, view)[0], getattr(base_teacher, view)[0]), view
    _same_streams(rec, base_teacher)
    assert rec.variation == {"distractors": [d.as_record() for d in v.distractors]}
    assert rec.episode.object_name == OBJECT


def test_drawn_distractors_keep_out_of_the_arms_reach_and_the_objects_zone():
    from nico_sim import urdf_builder as ub
    from nico_sim.distractors import SHOULDER_XY, footprint_radius, object_zone
    from nico_sim.objects import object_names, object_spec

    (tx, ty), (sx, sy) = ub.TABLE_CENTER_XY, ub.TABLE_TOP_SIZE[:2]
    counts = set()
    for name in object_names():
        (x0, x1), (y0, y1) = object_zone(name, 0.08)
        assert x0 < ub.MARKED_SPOT_XY[0] - 0.08 and x1 > ub.MARKED_SPOT_XY[0] + 0.08 + 0.05  # it holds a push
        for seed in range(4):
            drawn = draw_variation(["distractors"], seed, object_name=name).distractors
            counts.add(len(drawn))
            assert name not in {d.name for d in drawn} and len({d.name for d in drawn}) == len(drawn)
            for d in drawn:
                r = footprint_radius(object_spec(d.name))
                assert abs(d.x - tx) + r <= sx / 2 and abs(d.y - ty) + r <= sy / 2  # on the table
                assert math.hypot(d.x - SHOULDER_XY[0], d.y - SHOULDER_XY[1]) - r > ub.ARM_REACH
                assert d.x - r > x1 or d.y - r > y1  # beyond the object's zone (far edge or left side)
    assert counts == {1, 2}


def test_a_distractors_footprint_holds_its_body():
    from nico_sim.distractors import footprint_radius
    from nico_sim.objects import object_names, object_spec
    from nico_sim.objects.builder import build
    from nico_sim.world import World

    with World(seed=0) as w:
        for name in object_names():
            spec = object_spec(name)
            obj = build(w.bc, spec, (0.0, 1.0, 1.0), 0.0)
            corners = [w.bc.getAABB(obj.body, link) for link in obj.links]
            reach = max(math.hypot(x, y - 1.0) for lo, hi in corners for x in (lo[0], hi[0]) for y in (lo[1], hi[1]))
            if spec.shape == "sphere":
                reach /= math.sqrt(2.0)  # a box's corner lies outside the ball
            assert reach <= footprint_radius(spec) + 1e-6, name


def test_room_and_distractors_keep_the_other_knobs_values_and_follow_the_seed():
    both = draw_variation(["lighting", "room", "distractors"], 3, object_name=OBJECT)
    assert both.light == draw_variation(["lighting"], 3).light
    assert both.room == draw_variation(["room"], 3).room
    assert both.distractors == draw_variation(["distractors"], 3, object_name=OBJECT).distractors
    assert draw_variation(["distractors"], 4, object_name=OBJECT).distractors != both.distractors


def test_a_corpus_with_a_room_and_distractors_labels_only_its_object(tmp_path, capsys):
    from collect.cli import main
    from collect.language import label_words

    out = tmp_path / "corpus"
    assert main(["run", "--out", str(out), *TINY_VARIED, "--no-teacher", "--vary", "room,distractors"]) == 0
    assert verify_corpus(out)[0] == []
    manifest = json.loads((out / ACTION / str(SEED) / layout.MANIFEST_FILE).read_text())
    assert set(manifest["variation"]) == {"room", "distractors"}
    assert OBJECT not in {d["name"] for d in manifest["variation"]["distractors"]}
    assert manifest["words"] == list(label_words(ACTION, OBJECT)) and manifest["object_name"] == OBJECT
    with sqlite3.connect(out / layout.DB_FILE) as conn:
        assert conn.execute("SELECT object_name FROM sample").fetchall() == [(OBJECT,)]
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "room (far_wall_m [1.6, 2.4]" in shown and "distractors (count [1.0, 2.0]" in shown
