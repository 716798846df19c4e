"""What one sample is and how it is recorded: ``SampleJob`` (its address, trial and episode
seed) and ``SampleSettings`` (the corpus's recording settings), both frozen and typed, built
by the plan (``CorpusPlan.jobs``, ``CorpusPlan.sample_settings``) and handed as they are to
every worker and to the sample writer."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from collect.vision.views import VisionSettings


@dataclass(frozen=True)
class SampleJob:
    """One sample to record: its address, trial and episode seed."""

    sample_number: int
    object_name: str
    action: str
    trial: int
    seed: int

    @property
    def sample_id(self) -> str:
        return f"{self.action}/{self.sample_number}"


@dataclass(frozen=True)
class SampleSettings:
    """The settings every sample of a corpus is recorded and written with.

    ``corpus_seed``: the corpus's seed (meta.json records it); ``width``, ``height`` and
    ``renderer``: the eye cameras'; ``teacher_camera``: whether the caregiver's view is
    recorded; ``png_frames``: raw PNG frames beside the videos; ``vision``: the visual
    features' settings of the fc6 cache (None without visual features); ``vary`` and
    ``vary_ranges``: the scene variation (``variation`` draws a sample's values).
    """

    corpus_seed: int
    width: int
    height: int
    renderer: str
    teacher_camera: bool
    png_frames: bool = False
    vision: VisionSettings | None = None
    vary: tuple[str, ...] = ()  # the scene knobs varied per sample (nico_sim.variation)
    vary_ranges: dict | None = field(default=None, hash=False)  # their ranges (None: the defaults)
    scene_variants: tuple[str, ...] = ()  # CALVIN-style fixed scenes, one per trial in turn


def variation_seed(job: SampleJob) -> int:
    """The seed of a sample's scene variation, derived from its episode seed."""
    return int(np.random.SeedSequence([job.seed, 0x76617279]).generate_state(1)[0])  # "vary"


def scene_variant(job: SampleJob, settings: SampleSettings) -> str | None:
    """The scene variant a sample is recorded in: trial t in variant t-1 modulo their number."""
    if not settings.scene_variants:
        return None
    return settings.scene_variants[(job.trial - 1) % len(settings.scene_variants)]


def variation(job: SampleJob, settings: SampleSettings):
    """The sample's scene variation (a nico_sim SceneVariation: its scene variant's fixed
    values, then the knobs drawn from its seed); None when the scene is not varied."""
    if not settings.vary and not settings.scene_variants:
        return None
    from nico_sim.variation import SCENE_VARIANTS, SceneVariation, draw_variation

    base = SCENE_VARIANTS[scene_variant(job, settings)] if settings.scene_variants else SceneVariation()
    if settings.vary:
        base = base.merged(draw_variation(settings.vary, variation_seed(job), settings.vary_ranges, job.object_name))
    return base
