"""One complete EMIL-like recording in memory: motors, touch, both eyes, teacher view, audio.

``record_sample(object_name, action, seed, settings)`` opens the headless world (one per
process), plays the episode and, at each 30 Hz reading, renders the left and right eye
(the right one with the object's ground-truth box) and, if asked, the teacher camera;
every physics step feeds the ears. It returns arrays only: writing files is the collect
layer's job. The microphones start when the object is put down, ``audio_lead_s`` before
the first camera frame, as EMIL's recorder started audio before vision.
"""
from __future__ import annotations

import math
import time
from contextlib import ExitStack
from dataclasses import dataclass, field, replace

import numpy as np

from .episode import EpisodeRecord, run_episode
from .hearing import Ears
from .objects.builder import BuiltObject
from .render.backdrop import TableBackdrop
from .render.cameras import CameraSettings, EyeCameras, TeacherCamera, backdrop_allowed
from .render.clip import Clip
from .render.eyes import EYES
from .render.ground_truth import Box
from .render.room import BuiltRoom, build_room
from .render.table_textures import apply_table_texture
from .variation import SceneVariation, add_mic_noise
from .world import World


@dataclass(frozen=True)
class RecordingSettings:
    """What to record and how."""

    camera: CameraSettings = field(default_factory=CameraSettings)
    teacher: bool = True  # render the caregiver's view too
    audio: bool = True
    # draw the table once per camera and lay it under each frame (same pixels, half the
    # shading; TinyRenderer without shadows only, elsewhere off): nico_sim.render.backdrop
    table_backdrop: bool = True


@dataclass
class Recording:
    """Everything one sample recorded, in memory."""

    episode: EpisodeRecord
    left: np.ndarray  # [N, H, W, 3] uint8 RGB
    right: np.ndarray
    teacher: np.ndarray | None
    boxes: list[Box]  # right eye, one per frame
    audio: np.ndarray | None  # float32 [n, 2], 48 kHz
    audio_lead_s: float
    camera_record: dict
    table_crops: dict[str, tuple[int, int, int, int]]
    seconds: dict[str, float]  # wall time by stage: render (cameras), box (ground truth), audio, physics (the rest)
    variation: dict = field(default_factory=dict)  # the varied knobs' values (SceneVariation.as_record)


def varied_camera(camera: CameraSettings, variation: SceneVariation) -> CameraSettings:
    """The camera settings with the variation's lamp (unchanged when it varies none)."""
    return camera if variation.light is None else replace(camera, light=variation.light)


def vary_scene(world: World, variation: SceneVariation) -> BuiltRoom | None:
    """Put the variation's head pose (held by the head motors: the logged positions show it),
    table texture and room into a fresh world, before any camera or backdrop draws it; returns
    the room made (None without one)."""
    if variation.head_offset_deg is not None:
        goal = world.robot.head_goal_towards(world.marked_spot)
        world.robot.reset({m: goal[m] + math.radians(d) for m, d in zip(("head_z", "head_y"),
                                                                          variation.head_offset_deg)})
    if variation.table_texture is not None:
        apply_table_texture(world.bc, world.table, variation.table_texture)
    return build_room(world.bc, variation.room) if variation.room is not None else None


def record_sample(object_name: str, action: str, seed: int, settings: RecordingSettings | None = None,
                  variation: SceneVariation | None = None) -> Recording:
    """Record ``action`` on ``object_name`` with the given trial seed, in the scene as
    ``variation`` (``nico_sim.variation``) varies it; None: the unvaried scene."""
    settings = settings or RecordingSettings()
    variation = variation or SceneVariation()
    settings = replace(settings, camera=varied_camera(settings.camera, variation))
    t_start = time.perf_counter()
    with World(seed=0, renderer=settings.camera.renderer) as world, ExitStack() as stack:
        room = vary_scene(world, variation)
        backdrop = None
        if settings.table_backdrop and backdrop_allowed(settings.camera):
            backdrop = stack.enter_context(TableBackdrop(world.bc, world.table, variation.table_texture, room))
        eyes = EyeCameras(world.bc, world.robot, settings.camera, world.marked_spot, backdrop)
        teacher = TeacherCamera(world.bc, settings.camera, backdrop=backdrop) if settings.teacher else None
        shape = (settings.camera.height, settings.camera.width)
        left, right, teach = Clip(*shape), Clip(*shape), Clip(*shape)
        boxes = []
        state: dict = {}
        render_s = [0.0]
        box_s = [0.0]
        audio_s = [0.0]

        def on_object(obj: BuiltObject) -> None:
            state["obj"] = obj
            if settings.audio:
                state["ears"] = Ears(world, obj, seed)

        def on_step(torque, speed) -> None:
            if "ears" in state:
                t = time.perf_counter()
                state["ears"].step(torque, speed)
                audio_s[0] += time.perf_counter() - t

        def on_frame(_k: int) -> None:
            t = time.perf_counter()
            eyes.render("left", out=left.next_slot())
            rf = eyes.render("right", out=right.next_slot())
            if teacher is not None:
                teacher.render(out=teach.next_slot())
            t_box = time.perf_counter()
            boxes.append(eyes.object_box(rf, state["obj"].body))
            render_s[0] += t_box - t
            box_s[0] += time.perf_counter() - t_box

        episode = run_episode(world, object_name, action, seed, on_object=on_object, on_step=on_step,
                              on_frame=on_frame, variation=variation)
        crops = {eye: eyes.settings.table_crop_rect(eye) for eye in EYES}
        camera_record = eyes.record()
    audio = None
    if "ears" in state:
        t = time.perf_counter()
        audio = state["ears"].render()
        if variation.noise_seed is not None:
            audio = add_mic_noise(audio, variation.mic_dbfs, variation.noise_seed)
        audio_s[0] += time.perf_counter() - t
    total = time.perf_counter() - t_start
    seconds = {"render": render_s[0], "box": box_s[0], "audio": audio_s[0],
               "physics": total - render_s[0] - box_s[0] - audio_s[0]}
    return Recording(
        episode, left.frames(), right.frames(), teach.frames() if len(teach) else None, boxes, audio,
        episode.lead_s, camera_record, crops, seconds, variation.as_record(),
    )
