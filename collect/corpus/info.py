"""What a corpus holds: sample counts per action and object, durations, outcomes, the
settings and software version it was made with, and its packed training sets."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from collect import layout
from collect.corpus import sample_db
from collect.errors import EmilFormatError
from collect.layout import CORPUS_MANIFEST, packed_path
from collect.plan.corpus_plan import check_corpus_dir, read_settings
from collect.sample import sample_manifest, sim_clock


def _folder_size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _recording_time(timings: list[dict]) -> dict | None:
    """What recording the timed samples cost: each sample's wall time in its worker (the
    episode, rendering, audio, writing and its fc6 features), summed and spread, the stages'
    shares, and the largest worker's peak memory; None when no sample was timed."""
    walls = [float(t["wall_s"]) for t in timings if "wall_s" in t]
    if not walls:
        return None
    stages: Counter = Counter()
    for t in timings:
        stages.update({k: float(v) for k, v in (t.get("seconds") or {}).items()})
    total = sum(stages.values())
    return {"samples": len(walls), "worker_hours": sum(walls) / 3600.0, "mean_s": float(np.mean(walls)),
            "p10_s": float(np.percentile(walls, 10)), "p90_s": float(np.percentile(walls, 90)),
            "stage_share": {k: v / total for k, v in sorted(stages.items(), key=lambda kv: -kv[1])} if total else {},
            "peak_rss_mb": max((float(t.get("peak_rss_mb", 0.0)) for t in timings), default=0.0)}


def corpus_info(corpus: Path | str) -> dict:
    """A plain-data description of the corpus (see ``format_info``)."""
    corpus = check_corpus_dir(corpus)
    settings = read_settings(corpus)
    manifest_path = corpus / CORPUS_MANIFEST
    manifest = json.loads(manifest_path.read_text("utf-8")) if manifest_path.is_file() else None
    per_action, per_object, success = Counter(), Counter(), Counter()
    frames = []
    prints = Counter()
    timings = []
    for d in layout.list_sample_dirs(corpus):
        try:
            m = sample_manifest.read_manifest(d)
        except EmilFormatError:
            continue
        per_action[m["action"]] += 1
        per_object[m["object_name"]] += 1
        if (m.get("outcome") or {}).get("success"):
            success[m["action"]] += 1
        frames.append(int(m.get("n_frames", 0)))
        prints[m.get("code_fingerprint", "unknown")] += 1
        timing = layout.timing_path(corpus, m["action"], m["sample_number"])
        if timing.is_file():
            timings.append(json.loads(timing.read_text("utf-8")))
    packed = {}
    for variant, teacher in (("original", False), ("teacher", True)):
        path = packed_path(corpus, teacher)
        if path.is_file():
            with np.load(path, allow_pickle=False) as z:
                packed[variant] = {"pairs": int(z["lengths"].shape[0]),
                                   "streams": {k: list(z[k].shape) for k in ("au", "sm", "vi") if k in z.files},
                                   "max_phonemes": int(z["phonemes"].shape[1]),
                                   "vocabulary": int(z["vocabulary"].shape[0])}
    return {
        "corpus": str(corpus), "complete": manifest is not None,
        "software_version": (manifest or {}).get("software_version"),
        "settings": settings or (manifest or {}).get("settings"),
        "vision_weights": (manifest or {}).get("vision_weights"),
        "db_rows": sample_db.count_samples(corpus), "samples": sum(per_action.values()),
        "per_action": dict(sorted(per_action.items())), "per_object": dict(sorted(per_object.items())),
        "achieved": dict(sorted(success.items())),
        "frames": {"min": min(frames, default=0), "max": max(frames, default=0),
                   "mean": (sum(frames) / len(frames)) if frames else 0.0, "total": sum(frames)},
        "vocabulary_size": len((manifest or {}).get("vocabulary", [])),
        "packed": packed, "size_mb": _folder_size(corpus) / 1e6,
        "missing_samples": (manifest or {}).get("missing_samples", []),
        "code_fingerprints": dict(prints),
        "recording": _recording_time(timings),
    }


def format_info(info: dict) -> str:
    """Human-readable lines of ``corpus_info``."""
    s = info.get("settings") or {}
    fr = info["frames"]
    lines = [
        f"corpus {info['corpus']}: {info['samples']} samples ({info['db_rows']} in the db), "
        f"{'complete' if info['complete'] else 'INCOMPLETE (no manifest.json: run again to finish)'}, "
        f"{info['size_mb']:.1f} MB",
        f"software version: {info.get('software_version') or 'unknown'}, code fingerprint "
        + (", ".join(f"{k} ({n} samples)" for k, n in info.get("code_fingerprints", {}).items()) or "-")
        + (" (MIXED: samples were recorded by different code)" if len(info.get("code_fingerprints", {})) > 1 else ""),
    ]
    if s:
        lines.append(f"settings: seed {s.get('seed')}, {s.get('width')}x{s.get('height')} {s.get('renderer')}, "
                     f"trials {s.get('trials')}, teacher data {s.get('teacher_data')}, teacher camera "
                     f"{s.get('teacher_camera')}, features {s.get('features')} (VGG {s.get('vgg_view', 'full')} view, "
                     f"{s.get('vgg_size')} px, {s.get('vgg_precision', 'fp32')}, weights {s.get('vgg_weights')}), packed sensorimotor stream "
                     f"{s.get('packed_sm')!r}, png frames {s.get('png_frames')}")
        if s.get("scene_variants"):
            lines.append(f"scene variants: {', '.join(s['scene_variants'])} (trial t in the t-th variant in turn; "
                         "nico_sim.variation.SCENE_VARIANTS)")
        if s.get("vary"):
            lines.append("scene variation per sample: " + ", ".join(
                f"{k} ({', '.join(f'{n} {v}' for n, v in s['vary_ranges'][k].items())})" for k in s["vary"]))
    if info.get("vision_weights"):
        lines.append(f"vision features: VGG16 fc6 -> PCA 19, weights {info['vision_weights']}")
    lines.append(f"durations: {fr['min']}..{fr['max']} frames (mean {fr['mean']:.0f}, "
                 f"{fr['min'] / sim_clock.FPS:.1f}..{fr['max'] / sim_clock.FPS:.1f} s), total {fr['total'] / sim_clock.FPS / 60:.1f} min")
    lines.append("per action: " + ", ".join(
        f"{a} {n} (achieved {info['achieved'].get(a, 0)})" for a, n in info["per_action"].items()))
    lines.append(f"per object ({len(info['per_object'])}): " + ", ".join(
        f"{o} {n}" for o, n in info["per_object"].items()))
    rec = info.get("recording")
    if rec:
        shares = ", ".join(f"{k.replace('_', ' ')} {100 * v:.0f} %" for k, v in rec["stage_share"].items())
        lines.append(f"recording time: {rec['samples']} samples timed, {rec['worker_hours']:.2f} worker-hours "
                     f"(a sample {rec['mean_s']:.1f} s on average in its worker, p10-p90 {rec['p10_s']:.1f}-"
                     f"{rec['p90_s']:.1f} s, as loaded as the machine was; {shares}), peak memory "
                     f"{rec['peak_rss_mb']:.0f} MB a worker")
    if info.get("missing_samples"):
        lines.append(f"MISSING (failed in the last run; run again to retry): {', '.join(info['missing_samples'])}")
    if info["vocabulary_size"]:
        lines.append(f"vocabulary: {info['vocabulary_size']} words")
    for variant, p in info["packed"].items():
        streams = ", ".join(f"{k} {v}" for k, v in p["streams"].items())
        lines.append(f"packed/{variant}.npz: {p['pairs']} pairs, {streams}, up to {p['max_phonemes']} phonemes")
    return "\n".join(lines)
