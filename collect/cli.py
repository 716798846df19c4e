"""Command line of the corpus collector (``python -m collect``, ``nico-collect``).

    run       record a corpus (EMIL v1 size by default: 30 objects x 4 actions x 2 trials)
    features  (re)compute a recorded corpus's visual features with other settings
    verify    check a corpus against EMIL's integrity rules and ours; exit 1 listing failures
    info      what a corpus holds and how it was made
    view      a Rerun recording of one sample (needs the viz extra)
    export    the corpus as a Hugging Face datasets dataset or a LeRobot v3.0 dataset (needs the hf extra)

Exit codes: 0 done (verify: every rule passes); 1 the work ran but failed (run: a sample
failed, or the disk filled up: one `error:` line naming the path; verify: a rule failed, each
failure listed); 2 bad input, one `error:` line on stderr before any work starts; 130
interrupted (run, features: run the same command again).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path
from typing import Callable

from collect.corpus.info import corpus_info, format_info
from collect.corpus.verify import verify_corpus
from collect.errors import EmilFormatError
from collect.export.hugging_face import ExportError, export_hf
from collect.export.lerobot import check_lerobot_export, export_lerobot
from collect.export.rerun_view import record_sample
from collect.extras import MissingExtra
from collect.language import ACTIONS
from collect.plan.corpus_plan import (
    DEFAULT_RESOLUTION_TEXT,
    PACKED_SM_KEYS,
    CorpusPlan,
    PlanError,
    check_corpus_dir,
    make_plan,
    read_settings,
)
from collect.plan.runner import NO_SPACE, run_corpus
from collect.ray_engine import ENGINES, RayUnavailable, engine_error
from collect.sample import reader
from collect.vision.vgg_features import PRECISIONS, imagenet_cache_path
from collect.vision.views import VIEWS
from nico_sim.render.renderers import RENDERERS
from nico_sim.variation import KNOBS, SCENE_VARIANTS

PRESETS = {
    # a few samples at low resolution for CI and smoke tests (about 1-2 minutes on 2 cores)
    "small": {"objects": "big_yellow die,blue_plush ball", "actions": "push,lift", "trials": 1,
              "resolution": "96x72", "vgg_size": 32},
}


def _error(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line and exit code 2, as for every bad input
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


def _run(args: argparse.Namespace) -> int:
    preset = PRESETS.get(args.preset, {}) if args.preset else {}
    pick = lambda name, default: getattr(args, name) if getattr(args, name) is not None else \
        preset.get(name, default)
    try:
        plan = make_plan(
            args.out, objects=pick("objects", "all"), actions=pick("actions", "all"),
            trials=pick("trials", CorpusPlan.trials), seed=args.seed, workers=args.workers,
            resolution=pick("resolution", DEFAULT_RESOLUTION_TEXT), renderer=args.renderer,
            teacher=args.teacher, teacher_camera=args.teacher_camera, features=args.features,
            vgg_weights=args.vgg_weights, vgg_size=pick("vgg_size", CorpusPlan.vgg_size),
            vgg_view=args.vgg_view, vgg_precision=args.vgg_precision, png_frames=args.png_frames,
            plots=args.plots, packed_sm=args.packed_sm, vary=args.vary, vary_config=args.vary_config,
            scene_variants=args.scene_variant)
    except PlanError as exc:
        return _error(str(exc))
    return _execute(plan, args)


def _features(args: argparse.Namespace) -> int:
    """Re-derive the visual features of a recorded corpus with the settings given."""
    out = Path(args.corpus)
    try:
        check_corpus_dir(out)
        s = read_settings(out)
        if s is None:
            raise PlanError(f"{out}: not a corpus of `collect run` (no .collect/settings.json)")
        plan = make_plan(
            out, objects=",".join(s["objects"]), actions=",".join(s["actions"]), trials=s["trials"],
            seed=s["seed"], workers=args.workers, resolution=f"{s['width']}x{s['height']}",
            renderer=s["renderer"], teacher=s["teacher_data"], teacher_camera=s["teacher_camera"],
            features=True, vgg_weights=args.vgg_weights, vgg_size=args.vgg_size, vgg_view=args.vgg_view,
            vgg_precision=args.vgg_precision, png_frames=s["png_frames"], packed_sm=s["packed_sm"],
            vary=",".join(s.get("vary", [])), vary_ranges=s.get("vary_ranges"),
            scene_variants=",".join(s.get("scene_variants", [])), vision_change=True)
    except PlanError as exc:
        return _error(str(exc))
    return _execute(plan, args)


def _execute(plan, args: argparse.Namespace) -> int:
    if plan.features and args.vgg_weights == "auto" and plan.vgg_weights == "random":
        print("warning: ImageNet VGG16 weights are not cached; visual features use random VGG16 weights "
              f"(seed 0), recorded in the manifest; for the real ones run with --vgg-weights imagenet where "
              f"the network allows (it downloads them), or put torchvision's file at {imagenet_cache_path()}",
              file=sys.stderr)
    engine, address = getattr(args, "engine", "local"), getattr(args, "ray_address", None)
    problem = engine_error(engine, address)
    if problem:
        return _error(problem)
    n = len(plan.jobs())

    def header() -> None:  # once the corpus is this run's: a refused run prints only its error line
        if plan.features:
            print(f"visual features: VGG16 fc6 of the {plan.vgg_view} view at {plan.vgg_size} px in "
                  f"{plan.vgg_precision}, PCA to 19 dims", file=sys.stderr)
        print(f"corpus {plan.out}: {n} samples ({len(plan.objects)} objects x {len(plan.actions)} actions x "
              f"{plan.trials} trials) at {plan.width}x{plan.height} ({plan.renderer}), "
              + (f"Ray tasks on {address}" if address else f"{plan.workers} workers")
              + (" (Ray)" if engine == "ray" and not address else ""), file=sys.stderr)

    summary, code = _to_the_end(lambda: run_corpus(plan, quiet=args.quiet, engine=engine, ray_address=address,
                                                   on_locked=header), "corpus", plan.out)
    if code is not None:
        return code
    for line in summary.lines():
        print(line)
    return 1 if summary.failures else 0


def _to_the_end(work: Callable[[], object], what: str, out: Path) -> tuple[object, int | None]:
    """``work()``'s result and None, or None and the exit code after the one line that says
    why it stopped: bad input 2, interrupted 130, a full disk or quota 1."""
    try:
        return work(), None
    except (PlanError, RayUnavailable) as exc:
        return None, _error(str(exc))
    except KeyboardInterrupt:
        print(f"interrupted: run the same command again to finish the {what}", file=sys.stderr)
        return None, 130
    except OSError as exc:
        if exc.errno not in NO_SPACE:
            raise
        print(f"error: {exc.filename or out}: {exc.strerror}: free some space and run the same command "
              "again (the complete samples are kept; nothing half-written is)", file=sys.stderr)
        return None, 1


def _verify(args: argparse.Namespace) -> int:
    try:
        failures, n = verify_corpus(args.corpus, decode_videos=not args.fast)
    except PlanError as exc:
        return _error(str(exc))
    for f in failures:
        print(f)
    by_sample = {f.sample for f in failures if f.sample}
    if failures:
        print(f"{len(failures)} failure(s) in {len(by_sample)} of {n} samples"
              f"{' and the corpus' if any(not f.sample for f in failures) else ''}", file=sys.stderr)
        return 1
    print(f"ok: {n} samples pass every rule")
    return 0


def _info(args: argparse.Namespace) -> int:

    try:
        info = corpus_info(args.corpus)
    except PlanError as exc:
        return _error(str(exc))
    print(json.dumps(info, indent=1) if args.json else format_info(info))
    return 0


def _vision_options(p: argparse.ArgumentParser, size_default: int | None) -> None:
    p.add_argument("--vgg-weights", default=CorpusPlan.vgg_weights,
                   help="auto (imagenet if cached, else random with a warning; never downloads), imagenet "
                        "(downloaded into the torch hub cache if missing), random, or a state-dict file "
                        "(default %(default)s)")
    p.add_argument("--vgg-size", type=int, default=size_default,
                   help=f"VGG16 input size in px, >= 32 (default {CorpusPlan.vgg_size})")
    p.add_argument("--vgg-view", default=CorpusPlan.vgg_view, choices=VIEWS,
                   help="what VGG16 sees of the right eye: full frame, EMIL's table crop, or a square that "
                        "follows the object's ground-truth box (simulator knowledge; default %(default)s)")
    p.add_argument("--vgg-precision", default=CorpusPlan.vgg_precision, choices=("auto", *PRECISIONS),
                   help="auto: bf16 where the CPU has AMX/AVX512-BF16, else fp32 (default %(default)s)")


def _view(args: argparse.Namespace) -> int:

    sample = Path(args.sample)
    if not sample.is_dir():
        return _error(f"sample folder {sample} does not exist")
    if args.out is not None and Path(args.out).is_dir():
        return _error(f"--out {args.out} is a folder: give a file name such as push_20.rrd")
    if args.spawn and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return _error("--spawn needs a display (DISPLAY is not set): write a file with --out and open it "
                      "with `rerun FILE.rrd` where there is one")
    try:
        reader.read_sample(sample)
    except EmilFormatError as exc:
        return _error(f"{sample} is not a sample folder: {exc}")
    try:
        out = record_sample(sample, args.out, spawn=args.spawn)
    except MissingExtra as exc:
        return _error(f"the viewer needs {exc}")
    except (EmilFormatError, ValueError) as exc:
        return _error(f"{sample}: {exc}")
    if out is not None:
        print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB): open it with `rerun {out}`")
    return 0


def _export(args: argparse.Namespace) -> int:
    try:
        check_lerobot_export(args.corpus, args.out, args.format)  # every format's checks
        export = export_lerobot if args.format == "lerobot" else export_hf
        summary = export(args.corpus, args.out, progress=None if args.quiet else
                         (lambda msg: print(f"export {msg}", file=sys.stderr)))
    except ExportError as exc:
        return _error(str(exc))
    except MissingExtra as exc:
        return _error(f"the export needs {exc}")
    except EmilFormatError as exc:
        return _error(f"{args.corpus}: {exc}")
    print(summary.line())
    return 0


def _import_emil(args: argparse.Namespace) -> int:
    """Bring a folder of NICO's real recorder into a project corpus (``collect.emil_import``)."""
    from collect.emil_import.importer import import_emil, plan_import

    try:
        plan = plan_import(args.src, args.out, vgg_weights=args.vgg_weights, vgg_size=args.vgg_size,
                           vgg_view=args.vgg_view, vgg_precision=args.vgg_precision, workers=args.workers)
    except PlanError as exc:
        return _error(str(exc))
    if args.vgg_weights == "auto" and plan.corpus.vgg_weights == "random":
        print("warning: ImageNet VGG16 weights are not cached; visual features use random VGG16 weights "
              f"(seed 0); put torchvision's file at {imagenet_cache_path()} or use --vgg-weights imagenet",
              file=sys.stderr)
    summary, code = _to_the_end(lambda: import_emil(plan, quiet=args.quiet), "import", plan.out)
    if code is not None:
        return code
    for line in summary.lines():
        print(line)
    return 1 if summary.skipped or not summary.corpus_samples else 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m collect", description=__doc__,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="record a corpus (resumable: run the same command again after a kill)")
    run.add_argument("--out", required=True, help="corpus folder (new, empty, or a corpus to finish or grow)")
    run.add_argument("--preset", choices=sorted(PRESETS), help="small: 2 objects x push,lift x 1 trial at "
                     "96x72, VGG input 32 px (explicit options override it)")
    run.add_argument("--objects", help="'all' (default) or comma-separated catalog names")
    run.add_argument("--actions", help=f"'all' (default) or comma-separated: {','.join(ACTIONS)}")
    run.add_argument("--trials", type=int, help=f"trials per (object, action), >= 1 (default {CorpusPlan.trials})")
    run.add_argument("--seed", type=int, default=CorpusPlan.seed, help="corpus seed (default %(default)s)")
    run.add_argument("--workers", type=int, help="worker processes, >= 1 (default: all cores)")
    run.add_argument("--resolution", help=f"eye camera WIDTHxHEIGHT, even (default {DEFAULT_RESOLUTION_TEXT})")
    run.add_argument("--renderer", default=CorpusPlan.renderer, help=f"{' or '.join(RENDERERS)} (default %(default)s)")
    run.add_argument("--teacher", action=argparse.BooleanOptionalAction, default=CorpusPlan.teacher_data,
                     help="teacher data: packed/teacher.npz with 12 synonym/noise pairs per sample (default on); "
                          "--no-teacher also skips the teacher camera unless --teacher-camera is given")
    run.add_argument("--teacher-camera", action=argparse.BooleanOptionalAction, default=None,
                     help="render the caregiver's camera into teacher_cam_vision_full.mp4 (default: as --teacher)")
    run.add_argument("--features", action=argparse.BooleanOptionalAction, default=CorpusPlan.features,
                     help="VGG16 fc6 -> PCA 19 visual features 'vi' (default on)")
    _vision_options(run, size_default=None)
    run.add_argument("--packed-sm", default=CorpusPlan.packed_sm, help="sensorimotor stream of the packed sets: "
                     f"{', '.join(PACKED_SM_KEYS)} (default %(default)s)")
    run.add_argument("--vary", default="", metavar="KNOB[,KNOB...]",
                     help=f"vary the scene per sample, each value drawn from the sample's seed and recorded in its "
                          f"manifest: {', '.join(KNOBS)} (default: none, the fixed scene)")
    run.add_argument("--vary-config", metavar="FILE.toml", help="ranges of the varied knobs: a table per knob "
                     "(docs/collect.md lists the keys, defaults and limits)")
    run.add_argument("--scene-variant", default="", metavar="V[,V...]",
                     help=f"CALVIN-style fixed scenes ({', '.join(SCENE_VARIANTS)}; A is the unvaried one): every "
                          "(object, action) is recorded --trials times in each, trial t in the t-th variant in turn")
    run.add_argument("--png-frames", action="store_true", help="also write raw camera1/ camera2/ PNG frames")
    run.add_argument("--plots", action="store_true", help="write overview figures into <out>/plots/")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--engine", choices=ENGINES, default="local",
                     help="local: --workers processes here (default); ray: one Ray task per sample "
                          "(pip install -e '.[ray]'), on a local cluster of --workers CPUs or at --ray-address")
    run.add_argument("--ray-address", help="a running Ray cluster (auto, or HOST:PORT of its head); the corpus "
                     "folder must be on storage every node sees, at the same path")
    run.set_defaults(func=_run)
    feat = sub.add_parser("features", help="(re)compute the visual features of a recorded corpus with other "
                          "settings (fc6 cached per setting; PCA, vi, packed sets and manifest redone)")
    feat.add_argument("corpus")
    _vision_options(feat, size_default=CorpusPlan.vgg_size)
    feat.add_argument("--workers", type=int, help="worker processes for fc6 (default: all cores)")
    feat.add_argument("--quiet", action="store_true", help="no progress bar")
    feat.set_defaults(func=_features)
    ver = sub.add_parser("verify", help="check every sample and the corpus; exit 1 listing each failure")
    ver.add_argument("corpus")
    ver.add_argument("--fast", action="store_true", help="count video frames from the container, not by decoding")
    ver.set_defaults(func=_verify)
    info = sub.add_parser("info", help="what a corpus holds")
    info.add_argument("corpus")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(func=_info)
    view = sub.add_parser("view", help="a Rerun recording (.rrd) of one sample (pip install -e '.[viz]')")
    view.add_argument("sample", help="a sample folder DIR/<action>/<number>")
    where = view.add_mutually_exclusive_group()
    where.add_argument("--out", help="the .rrd file to write (default: <action>_<number>.rrd in this folder)")
    where.add_argument("--spawn", action="store_true", help="open the Rerun viewer instead (needs a display)")
    view.set_defaults(func=_view)
    export = sub.add_parser("export", help="the corpus as a Hugging Face datasets dataset or a LeRobot v3.0 "
                            "dataset (pip install -e '.[hf]')")
    export.add_argument("corpus", help="a corpus folder (DIR of python -m collect run)")
    export.add_argument("--format", default="hf", help="hf (default): Arrow shards for datasets.load_from_disk, "
                        "Parquet shards and a dataset card, one row per sample; lerobot: a LeRobot v3.0 dataset "
                        "(meta/, data/, videos/, experimental audio/), one episode per sample, one row per frame")
    export.add_argument("--out", required=True, help="a new (or empty) folder")
    export.add_argument("--quiet", action="store_true", help="no progress lines")
    export.set_defaults(func=_export)
    emil = sub.add_parser("import-emil", help="a folder of NICO's real multimodal recorder (EMIL) as a corpus "
                          "(resumable; samples failing EMIL's rules are listed and left out)")
    emil.add_argument("src", help="the recorder's folder: multimodal_experiment.db and <action>/<number>/ folders")
    emil.add_argument("--out", required=True, help="corpus folder (new, empty, or an earlier import of SRC)")
    _vision_options(emil, size_default=CorpusPlan.vgg_size)
    emil.set_defaults(vgg_view="table")  # real data have no ground-truth boxes: table or full
    emil.add_argument("--workers", type=int, help="worker processes for fc6 (default: all cores)")
    emil.add_argument("--quiet", action="store_true", help="no progress lines")
    emil.set_defaults(func=_import_emil)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    warnings.filterwarnings("ignore", message=".*ImageNet VGG16 weights not cached.*")
    try:
        return args.func(args)
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
