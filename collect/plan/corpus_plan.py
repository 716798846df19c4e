"""The corpus plan: which samples a corpus holds, how they are numbered and seeded, the
settings they are recorded with, and the checks on bad input made before any work starts.

Numbering: a sample's number depends only on (object, action, trial), never on the
order in which samples finish: with the full catalog's object index o (0..29, catalog
order), the action index a (push, pull, lift, scoot) and the trial t (1-based),
``number = (t - 1) * 120 + o * 4 + a``. A corpus restricted to some objects or actions, or
grown by more trials later, keeps the numbers of the samples it shares with another.

Seeds: a sample's episode seed is ``derive_seed(corpus_seed, object, action, trial)`` cut
to 32 bits; the teacher data of sample ``<action>/<number>`` derives its seeds from the
corpus seed and that id (see ``packing``).

Settings that change what a sample holds (seed, resolution, renderer, teacher camera,
png frames, feature settings) are stored in ``<corpus>/.collect/settings.json`` when a run
starts; a later run into the same folder must use the same ones (it may choose more or
other objects, actions and trials: the corpus then grows).
"""
from __future__ import annotations

import json
import os
import re
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

from collect import atomic
from collect.language import ACTIONS, VocabularyError, check_catalog
from collect.layout import DB_FILE, SETTINGS_FILE, STATE_DIR, db_path, list_sample_dirs, state_path
from collect.sample.preprocess import derive_seed
from collect.sample.settings import SampleJob, SampleSettings
from collect.vision.vgg_features import (
    DEFAULT_INPUT_SIZE,
    PRECISIONS,
    VisionWeightsError,
    check_weights,
    resolve_vgg_precision,
    resolve_weights,
    weights_description,
)
from collect.vision.views import VIEWS, VisionSettings
from nico_sim.objects import object_names
from nico_sim.render.eyes import check_image_size
from nico_sim.render.renderers import RENDERERS
from nico_sim.variation import VariationError, check_knobs, check_ranges, check_scene_variants

DEFAULT_TRIALS = 2
DEFAULT_SEED = 0
DEFAULT_RESOLUTION = (192, 144)
DEFAULT_VGG_SIZE = DEFAULT_INPUT_SIZE  # 64 px: see the README on what each size costs
DEFAULT_VGG_VIEW = "object"
DEFAULT_VGG_PRECISION = "fp32"
DEFAULT_WORKERS = os.cpu_count() or 1  # all cores
PACKED_SM_KEYS = ("sm", "sm_smooth3", "sm_smooth5", "sm_smooth7", "sm_smooth9")
# Settings that must agree between runs into one corpus folder.
SAMPLE_SETTINGS = ("seed", "width", "height", "renderer", "teacher_camera", "png_frames",
                   "features", "vgg_weights", "vgg_size", "vgg_view", "vgg_precision", "packed_sm",
                   "teacher_data", "vary", "vary_ranges", "scene_variants")
# The settings of the visual features: `collect features` may change them on a recorded corpus.
VISION_SETTINGS = ("features", "vgg_weights", "vgg_size", "vgg_view", "vgg_precision")


class PlanError(ValueError):
    """Bad input for a corpus run; the message is one line naming the value and what is allowed."""


@dataclass(frozen=True)
class CorpusPlan:
    """Everything a corpus run needs to know (see ``python -m collect run --help``)."""

    out: Path
    objects: tuple[str, ...]
    actions: tuple[str, ...]
    trials: int = DEFAULT_TRIALS
    seed: int = DEFAULT_SEED
    workers: int = DEFAULT_WORKERS
    width: int = DEFAULT_RESOLUTION[0]
    height: int = DEFAULT_RESOLUTION[1]
    renderer: str = "tiny"
    teacher_data: bool = True
    teacher_camera: bool = True
    features: bool = True
    vgg_weights: str = "auto"
    vgg_size: int = DEFAULT_VGG_SIZE
    vgg_view: str = DEFAULT_VGG_VIEW
    vgg_precision: str = DEFAULT_VGG_PRECISION  # make_plan stores it resolved (fp32 or bf16)
    png_frames: bool = False
    plots: bool = False
    packed_sm: str = "sm"
    vary: tuple[str, ...] = ()  # scene knobs varied per sample (nico_sim.variation.KNOBS order)
    vary_ranges: dict | None = field(default=None, hash=False)  # the varied knobs' ranges, else None
    scene_variants: tuple[str, ...] = ()  # trial t in variant t-1 modulo their number
    vocabulary: tuple[str, ...] = field(default=(), compare=False)

    def jobs(self) -> list[SampleJob]:
        """The samples of the plan, ordered by sample number."""
        all_objects = object_names()
        all_actions = _all_actions()
        out = []
        for trial in range(1, self.trials + 1):
            for obj in self.objects:
                for action in self.actions:
                    out.append(SampleJob(sample_number(obj, action, trial, all_objects, all_actions),
                                         obj, action, trial, sample_seed(self.seed, obj, action, trial)))
        return sorted(out, key=lambda j: j.sample_number)

    def settings_record(self) -> dict:
        """The settings stored in the corpus (and compared when a run resumes)."""
        doc = {k: v for k, v in asdict(self).items() if k not in ("out", "workers", "plots", "vocabulary")}
        doc["objects"] = list(self.objects)
        doc["actions"] = list(self.actions)
        if self.vary:
            doc["vary"] = list(self.vary)
        else:  # an unvaried corpus's settings are what they were before variation existed
            del doc["vary"], doc["vary_ranges"]
        if self.scene_variants:
            doc["scene_variants"] = list(self.scene_variants)
        else:
            del doc["scene_variants"]
        return doc

    def vision(self) -> VisionSettings | None:
        """The visual features' settings; None without features."""
        return vision_settings(self.settings_record())

    def sample_settings(self) -> SampleSettings:
        """The frozen settings every worker records and writes its samples with."""
        return SampleSettings(corpus_seed=self.seed, width=self.width, height=self.height, renderer=self.renderer,
                              teacher_camera=self.teacher_camera, png_frames=self.png_frames, vision=self.vision(),
                              vary=self.vary, vary_ranges=self.vary_ranges, scene_variants=self.scene_variants)


def vision_settings(settings: dict) -> VisionSettings | None:
    """The VisionSettings of a stored settings record (None when it has no features)."""
    if not settings.get("features"):
        return None
    return VisionSettings(weights_description(settings["vgg_weights"]),
                          settings.get("vgg_view", "full"), int(settings["vgg_size"]),
                          resolve_vgg_precision(settings.get("vgg_precision", "fp32")))


def _all_actions() -> tuple[str, ...]:
    return ACTIONS


def sample_number(object_name: str, action: str, trial: int, all_objects: tuple[str, ...],
                  all_actions: tuple[str, ...]) -> int:
    """The sample number of (object, action, trial) in the full catalog's grid."""
    if trial < 1:
        raise PlanError(f"trial {trial}: trials are numbered from 1")
    per_trial = len(all_objects) * len(all_actions)
    return (trial - 1) * per_trial + all_objects.index(object_name) * len(all_actions) + \
        all_actions.index(action)


def sample_seed(corpus_seed: int, object_name: str, action: str, trial: int) -> int:
    """The episode seed of one sample (32 bits)."""
    return derive_seed(int(corpus_seed), "episode", object_name, action, int(trial)) % (1 << 32)


# --------------------------------------------------------------------------------------
# Parsing and validation of user input
# --------------------------------------------------------------------------------------

def parse_objects(text: str) -> tuple[str, ...]:
    """'all' or comma-separated catalog names -> names in catalog order."""
    names = object_names()
    if text.strip() == "all":
        return tuple(names)
    asked = [t.strip() for t in text.split(",") if t.strip()]
    if not asked:
        raise PlanError(f"--objects {text!r}: give 'all' or comma-separated names of: {', '.join(names)}")
    unknown = [a for a in asked if a not in names]
    if unknown:
        raise PlanError(f"unknown object {unknown[0]!r}: allowed are 'all' or {', '.join(names)}")
    return tuple(n for n in names if n in asked)


def parse_actions(text: str) -> tuple[str, ...]:
    """Comma-separated actions (or 'all') -> actions in canonical order."""
    actions = _all_actions()
    if text.strip() == "all":
        return actions
    asked = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [a for a in asked if a not in actions]
    if unknown or not asked:
        bad = unknown[0] if unknown else text
        raise PlanError(f"unknown action {bad!r}: allowed are 'all' or {', '.join(actions)}")
    return tuple(a for a in actions if a in asked)


_RES_RE = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def parse_resolution(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H), both even integers in [16, 2048] (``nico_sim.render.eyes.check_image_size``)."""
    m = _RES_RE.match(text)
    if not m:
        raise PlanError(f"--resolution {text!r}: expected WIDTHxHEIGHT, e.g. 192x144")
    w, h = int(m.group(1)), int(m.group(2))
    for name, v in (("width", w), ("height", h)):
        try:
            check_image_size(name, v)
        except ValueError as exc:
            raise PlanError(f"--resolution {text!r}: {exc}") from None
    return w, h


def is_corpus(path: Path) -> bool:
    """Whether a folder holds a corpus written by this tool (or EMIL's db)."""
    return state_path(path, SETTINGS_FILE).is_file() or db_path(path).is_file()


def check_corpus_dir(corpus: Path | str) -> Path:
    """A corpus to read (verify, info, features) must be a folder holding one: its settings,
    its sample database or sample folders. PlanError (one line) otherwise."""
    corpus = Path(corpus)
    if not corpus.exists():
        raise PlanError(f"corpus folder {corpus} does not exist")
    if not corpus.is_dir():
        raise PlanError(f"{corpus} is not a folder")
    if not (is_corpus(corpus) or list_sample_dirs(corpus)):
        what = "is empty" if not any(corpus.iterdir()) else "holds no corpus"
        raise PlanError(f"{corpus} {what}: no {STATE_DIR}/{SETTINGS_FILE}, {DB_FILE} or "
                        f"<action>/<number>/ sample folders")
    return corpus


def check_output_dir(out: Path) -> None:
    """The output folder must be new, empty or a corpus, and writable (a probe file is
    written and removed)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise PlanError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not is_corpus(out):
        raise PlanError(f"--out {out}: folder holds files but no corpus (no {STATE_DIR}/{SETTINGS_FILE} "
                        f"or {DB_FILE}); choose a new or empty folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise PlanError(f"--out {out}: not writable ({exc.strerror or exc})") from None


def check_vgg_weights(weights: str) -> None:
    """--vgg-weights must be usable (``vision_features.check_weights``; 'imagenet' is
    downloaded here, before any work); PlanError otherwise."""
    try:
        check_weights(weights)
    except VisionWeightsError as exc:
        raise PlanError(f"--vgg-weights {weights!r}: {exc}") from None


def read_settings(out: Path) -> dict | None:
    path = state_path(out, SETTINGS_FILE)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as exc:
        raise PlanError(f"{path}: unreadable corpus settings ({exc}); choose a new folder") from None


def check_resume(plan: CorpusPlan, vision_change: bool = False) -> None:
    """A run into an existing corpus must use the settings it was made with (except the
    visual features' settings with ``vision_change``: `collect features`)."""
    old = read_settings(plan.out)
    if old is None:
        return
    new = plan.settings_record()
    for key in SAMPLE_SETTINGS:
        if vision_change and key in VISION_SETTINGS:
            continue
        if (key in old or key in new) and old.get(key) != new.get(key):
            raise PlanError(f"--out {plan.out}: corpus was made with {key}={old.get(key)!r}, this run asks "
                            f"for {new.get(key)!r}; use the same settings or a new folder")


def write_settings(plan: CorpusPlan) -> None:
    """Store the plan's settings (the union of objects/actions/trials with earlier runs')."""
    doc = plan.settings_record()
    old = read_settings(plan.out) or {}
    doc["objects"] = sorted(set(old.get("objects", [])) | set(doc["objects"]))
    doc["actions"] = sorted(set(old.get("actions", [])) | set(doc["actions"]))
    doc["trials"] = max(int(old.get("trials", 0)), doc["trials"])
    path = state_path(plan.out, SETTINGS_FILE)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, json.dumps(doc, indent=1) + "\n")


DEFAULT_RESOLUTION_TEXT = f"{DEFAULT_RESOLUTION[0]}x{DEFAULT_RESOLUTION[1]}"


def parse_vary(vary: str | None, config: str | None) -> tuple[tuple[str, ...], dict | None]:
    """``--vary KNOB[,KNOB...]`` and ``--vary-config FILE.toml`` (tables named by knob, keys
    its ranges): the knobs in canonical order and their ranges (None when nothing varies);
    PlanError naming an unknown knob, a bad file, a range out of its limits or one for a
    knob not varied."""
    names = [k.strip() for k in (vary or "").split(",") if k.strip()]
    given = None
    if config is not None:
        try:
            given = tomllib.loads(Path(config).read_text("utf-8"))
        except OSError as exc:
            raise PlanError(f"--vary-config {config}: cannot read it ({exc.strerror})") from None
        except tomllib.TOMLDecodeError as exc:
            raise PlanError(f"--vary-config {config}: not TOML ({exc})") from None
        if not names:
            raise PlanError(f"--vary-config {config} without --vary: name the knobs to vary")
    try:
        knobs = check_knobs(names)
        extra = sorted(set(given or {}) - set(knobs))
        if extra:
            raise PlanError(f"--vary-config {config}: ranges for {', '.join(extra)}, which --vary does not name")
        ranges = check_ranges(given) if knobs else None
    except VariationError as exc:
        raise PlanError(str(exc)) from None
    # the varied knobs' ranges only: a knob added to the code later leaves the settings as they were
    return knobs, ({k: v for k, v in ranges.items() if k in knobs} if knobs else None)


def make_plan(out: str | Path, objects: str = "all", actions: str = "all", trials: int = CorpusPlan.trials,
              seed: int = CorpusPlan.seed, workers: int | None = None, resolution: str = DEFAULT_RESOLUTION_TEXT,
              renderer: str = CorpusPlan.renderer, teacher: bool = CorpusPlan.teacher_data,
              teacher_camera: bool | None = None, features: bool = CorpusPlan.features,
              vgg_weights: str = CorpusPlan.vgg_weights, vgg_size: int = CorpusPlan.vgg_size,
              vgg_view: str = CorpusPlan.vgg_view, vgg_precision: str = CorpusPlan.vgg_precision,
              png_frames: bool = CorpusPlan.png_frames, plots: bool = CorpusPlan.plots,
              packed_sm: str = CorpusPlan.packed_sm, vary: str = "", vary_config: str | None = None,
              vary_ranges: dict | None = None, scene_variants: str = "",
              vision_change: bool = False) -> CorpusPlan:
    """Validate every input (catalog vocabulary included) and build the plan; PlanError on
    the first bad value. The defaults are CorpusPlan's (the CLI shows the same ones; a
    ``workers`` of None means all cores). Nothing is written except a removed probe file in
    `out` (and, for --vgg-weights imagenet, the downloaded weights in the torch hub cache).
    ``vary``, ``vary_config``: the scene knobs and a TOML file of their ranges (``vary_ranges``:
    the ranges as a dict instead). ``vision_change``: the plan may change an existing
    corpus's visual-feature settings."""
    obj = parse_objects(objects)
    act = parse_actions(actions)
    try:
        vocab = check_catalog(obj, act)
    except (VocabularyError, ValueError) as exc:
        raise PlanError(str(exc).splitlines()[0]) from None
    if isinstance(trials, bool) or int(trials) < 1:
        raise PlanError(f"--trials {trials}: must be an integer >= 1")
    n_workers = DEFAULT_WORKERS if workers is None else int(workers)
    if n_workers < 1:
        raise PlanError(f"--workers {workers}: must be an integer >= 1")
    width, height = parse_resolution(resolution)
    if renderer not in RENDERERS:
        raise PlanError(f"--renderer {renderer!r}: allowed are {', '.join(RENDERERS)}")
    if vgg_size < 32:
        raise PlanError(f"--vgg-size {vgg_size}: must be an integer >= 32 (VGG16's five poolings)")
    if vgg_view not in VIEWS:
        raise PlanError(f"--vgg-view {vgg_view!r}: allowed are {', '.join(VIEWS)}")
    try:
        precision = resolve_vgg_precision(vgg_precision)
    except VisionWeightsError:
        raise PlanError(f"--vgg-precision {vgg_precision!r}: allowed are auto, "
                        f"{', '.join(PRECISIONS)}") from None
    if packed_sm not in PACKED_SM_KEYS:
        raise PlanError(f"--packed-sm {packed_sm!r}: allowed are {', '.join(PACKED_SM_KEYS)}")
    knobs, ranges = parse_vary(vary, vary_config)
    if knobs and vary_ranges is not None:  # a corpus's stored ranges (collect features)
        ranges = {k: v for k, v in check_ranges(vary_ranges).items() if k in knobs}
    try:
        variants = check_scene_variants([v.strip() for v in (scene_variants or "").split(",") if v.strip()], knobs)
    except VariationError as exc:
        raise PlanError(str(exc)) from None
    if variants and not vision_change:  # each (object, action) is recorded --trials times in every variant
        trials = int(trials) * len(variants)
    if features:
        check_vgg_weights(vgg_weights)
        vgg_weights = resolve_weights(vgg_weights)
    plan = CorpusPlan(
        out=Path(out), objects=obj, actions=act, trials=int(trials), seed=int(seed), workers=n_workers,
        width=width, height=height, renderer=renderer, teacher_data=bool(teacher),
        teacher_camera=bool(teacher if teacher_camera is None else teacher_camera), features=bool(features),
        vgg_weights=vgg_weights if features else "none", vgg_size=int(vgg_size) if features else 0,
        vgg_view=vgg_view if features else "none", vgg_precision=precision if features else "none",
        png_frames=bool(png_frames), plots=bool(plots), packed_sm=packed_sm, vary=knobs, vary_ranges=ranges,
        scene_variants=variants, vocabulary=tuple(vocab))
    check_output_dir(plan.out)
    check_resume(plan, vision_change)
    return plan
