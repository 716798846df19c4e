"""Every path of a corpus: the names of its files and folders, defined here once.

A corpus ``<corpus>/``::

    <action>/<sample_number>/          one sample (sample_dir; list_sample_dirs)
        <isotime>.wav                  stereo 48 kHz 16-bit PCM, starts before the video (wav_name)
        {left,right}_cam_synced_data.csv, ..._norm.csv     one row per frame (synced_csv_name)
        {left,right}_cam_vision_{full,table}.mp4           the eye videos (video_name)
        teacher_cam_vision_full.mp4    the caregiver's view (TEACHER_VIDEO)
        right_cam_boxes.csv            the object's ground-truth box per right-eye frame (BOXES_FILE)
        camera1/, camera2/             raw PNG frames with --png-frames (PNG_FOLDERS)
        features.npz                   the preprocessed streams (FEATURES_FILE)
        meta.json                      the sample's metadata (META_FILE)
        manifest.json                  the metadata and every file's sha256 (MANIFEST_FILE)
    multimodal_experiment.db           the sample table (DB_FILE)
    vision_pca.npz                     the corpus's PCA of VGG16 fc6 (VISION_PCA_FILE)
    packed/{original,teacher}.npz      the training sets (packed_path)
    manifest.json                      the corpus manifest, written last (CORPUS_MANIFEST)
    plots/                             overview figures with --plots (PLOTS_DIR)
    .collect/                          the tool's state (STATE_DIR): settings.json, run.lock,
                                       timings/, vision.json, fc6/<settings key>/<action>-<n>.npy

Temporary files and folders are named by ``collect.atomic`` (``.tmp-<pid>-<name>``).
"""
from __future__ import annotations

from pathlib import Path

from collect.sample.sim_clock import parse_isotime
from nico_sim.render.eyes import EYES

VIDEO_VIEWS: tuple[str, ...] = ("full", "table")

DB_FILE = "multimodal_experiment.db"
MANIFEST_FILE = "manifest.json"
CORPUS_MANIFEST = MANIFEST_FILE
FEATURES_FILE = "features.npz"
META_FILE = "meta.json"
BOXES_FILE = "right_cam_boxes.csv"
TEACHER_VIDEO = "teacher_cam_vision_full.mp4"
PNG_FOLDERS: dict[str, str] = {"left": "camera1", "right": "camera2"}
VISION_PCA_FILE = "vision_pca.npz"
PACKED_DIR = "packed"
PACKED_FILES: dict[bool, str] = {False: "original.npz", True: "teacher.npz"}  # teacher? -> name
PLOTS_DIR = "plots"
STATE_DIR = ".collect"
SETTINGS_FILE = "settings.json"
RUN_LOCK = "run.lock"
TIMINGS_DIR = "timings"
VISION_STATE = "vision.json"
FC6_DIR = "fc6"


def _check_camera(camera: str) -> None:
    if camera not in EYES:
        raise ValueError(f"unknown camera {camera!r}: allowed are {', '.join(EYES)}")


def synced_csv_name(camera: str, norm: bool = False) -> str:
    """`left_cam_synced_data.csv`, or its `_norm.csv` twin."""
    _check_camera(camera)
    return f"{camera}_cam_synced_data{'_norm' if norm else ''}.csv"


def video_name(camera: str, view: str = "full") -> str:
    """`{left,right}_cam_vision_{full,table}.mp4`."""
    _check_camera(camera)
    if view not in VIDEO_VIEWS:
        raise ValueError(f"unknown video view {view!r}: allowed are {', '.join(VIDEO_VIEWS)}")
    return f"{camera}_cam_vision_{view}.mp4"


def wav_name(start_isotime: str) -> str:
    """`<isotime>.wav`: the wav is named by the stamp of its first sample."""
    parse_isotime(start_isotime)
    return f"{start_isotime}.wav"


def sample_dir(corpus: Path | str, action: str, sample_number: int) -> Path:
    if sample_number < 0:
        raise ValueError(f"sample number must be >= 0, got {sample_number}")
    return Path(corpus) / action / str(int(sample_number))


def list_sample_dirs(corpus: Path | str) -> list[Path]:
    """Complete sample folders `<corpus>/<action>/<number>/`, by action then number
    ([] for a corpus folder that does not exist yet)."""
    corpus = Path(corpus)
    if not corpus.is_dir():
        return []
    out = []
    for action_dir in sorted(p for p in corpus.iterdir() if p.is_dir() and not p.name.startswith(".")):
        numbered = [p for p in action_dir.iterdir() if p.is_dir() and p.name.isdigit()]
        out.extend(sorted(numbered, key=lambda p: int(p.name)))
    return out


def db_path(corpus: Path | str) -> Path:
    return Path(corpus) / DB_FILE


def packed_path(corpus: Path | str, teacher: bool = False) -> Path:
    """Where the original (or teacher) packed set of a corpus lives."""
    return Path(corpus) / PACKED_DIR / PACKED_FILES[bool(teacher)]


def state_path(corpus: Path | str, *parts: str) -> Path:
    """``<corpus>/.collect/<parts...>``."""
    return Path(corpus).joinpath(STATE_DIR, *parts)


def fc6_cache_path(corpus: Path | str, vision, action: str, sample_number: int) -> Path:
    """Where the fc6 features of one sample computed with ``vision`` (VisionSettings) live."""
    return state_path(corpus, FC6_DIR, vision.key, f"{action}-{int(sample_number)}.npy")


def timing_path(corpus: Path | str, action: str, sample_number: int) -> Path:
    """The wall-time record of one sample's recording."""
    return state_path(corpus, TIMINGS_DIR, f"{action}-{int(sample_number)}.json")
