"""Which visual features carry the object: VGG16 views, input sizes, weights and precisions
compared with the corpus probe, at the cost each adds to `make collect`.

For every setting, fc6 of every ``--stride``-th right-eye frame of every sample, a PCA to 19
dims fitted on those frames, each sample's time-pooled vi (mean and std over its frames)
and the linear probe of ``model.probe`` (object properties on held-out actions, the action
on held-out objects). The fc6 cost per frame (decode + crop + resize + VGG) is measured on
one thread. With ``--precision-check`` it also prints how far bf16 moves fc6 and vi from
fp32, beside the frame-to-frame change of the same features.

    .venv/bin/python scripts/vision_probe.py CORPUS [--settings object:64,full:64,...]
        [--stride 6] [--weights random] [--precision bf16] [--precision-check]
"""
from __future__ import annotations

import argparse
import dataclasses
import time
import warnings

import numpy as np
import torch

from collect import layout
from collect.sample import sample_manifest
from collect.vision.vgg_features import fc6_features, fit_pca, load_fc6_model
from collect.vision.views import view_batches


@dataclasses.dataclass
class Labels:
    action: np.ndarray
    object_name: np.ndarray
    object_color: np.ndarray
    object_shape: np.ndarray


def sample_labels(dirs) -> Labels:
    ms = [sample_manifest.read_manifest(d) for d in dirs]
    col = lambda f: np.array([f(m) for m in ms])
    return Labels(col(lambda m: m["action"]), col(lambda m: m["object_name"]),
                  col(lambda m: m["object"].get("color_word") or "none"),
                  col(lambda m: m["object"]["category"]))


def strided_fc6(model, d, view: str, size: int, stride: int) -> np.ndarray:
    frames = np.concatenate(list(view_batches(d, view, size, 64)))[::stride]
    return fc6_features(model, frames, size)


def probe_vi(feats: list[np.ndarray], labels: Labels) -> dict[str, float]:
    from model.probe import grouped_folds, probe_features

    pca = fit_pca(np.concatenate(feats), 19)
    pooled = np.stack([np.concatenate([v.mean(0), v.std(0)]) for v in (pca.transform(f) for f in feats)])
    out = {}
    for name, y in (("object", labels.object_name), ("colour", labels.object_color),
                    ("category", labels.object_shape), ("action", labels.action)):
        folds = grouped_folds(labels.action, labels.object_name, name)
        acc, chance = probe_features(pooled, y, folds)
        out[name], out[name + "_chance"] = acc, chance
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("corpus")
    ap.add_argument("--settings", default="full:64,table:64,object:64,object:112")
    ap.add_argument("--stride", type=int, default=6)
    ap.add_argument("--weights", default="random")
    ap.add_argument("--precision", default="bf16")
    ap.add_argument("--precision-check", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    dirs = layout.list_sample_dirs(args.corpus)
    labels = sample_labels(dirs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = load_fc6_model(args.weights, 0, args.precision)[0]
    print(f"{len(dirs)} samples of {args.corpus}, every {args.stride}th frame, weights {args.weights}, "
          f"{args.precision}")
    print("| view | px | object | colour | category | action | fc6 ms/frame |")
    print("|---|---|---|---|---|---|---|")
    for item in args.settings.split(","):
        view, size = item.split(":")
        t = time.perf_counter()
        feats = [strided_fc6(model, d, view, int(size), args.stride) for d in dirs]
        ms = 1000 * (time.perf_counter() - t) / sum(len(f) for f in feats)
        r = probe_vi(feats, labels)
        cells = [f"{100 * r[k]:.1f} ({100 * r[k + '_chance']:.0f})" for k in ("object", "colour", "category", "action")]
        print(f"| {view} | {size} | " + " | ".join(cells) + f" | {ms:.1f} |", flush=True)
    if args.precision_check:
        precision_check(args, dirs, labels)


def precision_check(args, dirs, labels) -> None:
    """bf16 against fp32 on the first setting (every 4th stride): fc6, vi and the probe."""
    view, size = args.settings.split(",")[0].split(":")
    stride = 4 * args.stride
    feats = {}
    for precision in ("fp32", "bf16"):
        model = load_fc6_model(args.weights, 0, precision)[0]
        feats[precision] = [strided_fc6(model, d, view, int(size), stride) for d in dirs]
    a, b = np.concatenate(feats["fp32"]), np.concatenate(feats["bf16"])
    step = np.concatenate([f[1:] - f[:-1] for f in feats["fp32"]])
    rel = float(np.linalg.norm(b - a) / np.linalg.norm(a))
    print(f"fc6 ({view} {size} px): bf16 vs fp32 relative change {rel:.4f}; frame-to-frame change "
          f"{float(np.linalg.norm(step) / np.linalg.norm(a)):.4f} (frames {stride} apart)")
    pca = fit_pca(a, 19)
    va, vb = pca.transform(a), pca.transform(b)
    vstep = np.concatenate([np.diff(pca.transform(f), axis=0) for f in feats["fp32"]])
    print(f"vi: bf16 vs fp32 rms change {float(np.sqrt(((vb - va) ** 2).mean())):.4f}, frame-to-frame rms "
          f"{float(np.sqrt((vstep ** 2).mean())):.4f}, vi rms {float(np.sqrt((va ** 2).mean())):.4f}")
    for precision, f in feats.items():
        r = probe_vi(f, labels)
        print(f"probe of {precision} vi: " + ", ".join(f"{k} {100 * r[k]:.1f}" for k in
                                                      ("object", "colour", "category", "action")))


if __name__ == "__main__":
    main()
