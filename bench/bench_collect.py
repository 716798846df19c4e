"""Benchmark of the corpus command, per sample at the default settings (prints figures, no
assertions).

For each sample: seconds in physics (+IK, episode), rendering (both eyes + teacher), the
ground-truth box, audio synthesis (from record_sample), MFCC and sensorimotor
preprocessing, VGG16 fc6 (at --vgg-size), and writing the sample folder; the ratio of the
whole except VGG to a render-only loop of the same frames (both eyes, plus teacher, in a
fresh World without physics) measured in the same run; peak memory of this process (one
worker does the same work). Then a projection of the default `make collect` (240 samples)
on --cores. Per-process set-up (URDF parse, home pose, canonical grasp) is warmed up
first, as a worker pays it once for all its samples. ``--profile`` adds a cProfile of the
first sample's recording, grouped into the stages of issue #12 (cProfile's overhead
inflates the Python-heavy stages; compare profiles with profiles only).

    .venv/bin/python bench/bench_collect.py [--samples 1] [--repeats 1] [--resolution 192x144] [--vgg-size 64]
                                            [--cores 2] [--profile]
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import resource
import shutil
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import torch
from cpu_info import numpy_simd, onednn_conv_impl, print_header, torch_paths

from collect import layout
from collect.plan.corpus_plan import make_plan
from collect.sample import wav_file
from collect.sample.preprocess import mfcc_frames, sensorimotor_stream, smoothed_streams
from collect.sample.writer import synced_rows, write_recording
from collect.vision import vgg_fused
from collect.vision.vgg_features import fc6_features, load_fc6_model
from collect.vision.views import dedupe_share, sample_fc6
from nico_sim.actions import ObjectFrame
from nico_sim.actions import plan as plan_action
from nico_sim.kinematics import ARM_JOINTS
from nico_sim.recording import RecordingSettings, record_sample
from nico_sim.render.backdrop import TableBackdrop
from nico_sim.render.cameras import CameraSettings, EyeCameras, TeacherCamera
from nico_sim.world import World

CASES = [("big_yellow die", "push"), ("blue_plush ball", "lift"), ("red car", "scoot"), ("yellow duck", "pull")]
# issue #12's stages of a recording: (name, functions whose cumulative time it is)
PROFILE_STAGES = (
    ("getCameraImage", ("cameras.py", "render_frame")),
    ("physics steps", ("world.py", "step")),
    ("IK planning", ("plan.py", "plan"), ("robot.py", "home_pose")),
    ("hearing + synthesis", ("hearing.py", "step"), ("hearing.py", "render")),
    ("  of it contacts", ("hearing.py", "_contacts")),
    ("ground-truth box", ("cameras.py", "object_box")),
    ("motor reads", ("robot.py", "read")),
    ("touch", ("touch.py", "update")),
)


def warm_up() -> None:
    """Pay the per-process set-up a worker pays once: URDF parse, home pose, canonical grasp."""
    with World(seed=0) as world:
        spot = world.marked_spot
        box = ObjectFrame(spot + (-0.02, -0.02, 0.0), spot + (0.02, 0.02, 0.04), float(spot[2]))
        plan_action("push", box, world.robot.joint_angles(ARM_JOINTS), seed=0)


def profile_stages(stats: pstats.Stats) -> dict[str, float]:
    """Cumulative seconds of each of PROFILE_STAGES in a profile (a name found twice in a file,
    as a method calling the module function, counts once: the larger)."""
    out = {}
    for name, *funcs in PROFILE_STAGES:
        out[name] = sum(max((ct for (path, _line, fn), (_cc, _nc, _tt, ct, _callers) in stats.stats.items()
                             if path.endswith(f) and fn == g), default=0.0) for f, g in funcs)
    return out


def render_only(settings: CameraSettings, n_frames: int, teacher: bool, backdrop: bool = True) -> float:
    """Seconds to render n_frames of both eyes (+ teacher) in a fresh World, no physics;
    ``backdrop``: the table drawn once and laid under each frame, as record_sample does."""
    with World(seed=0, renderer=settings.renderer) as world, ExitStack() as stack:
        bd = stack.enter_context(TableBackdrop(world.bc, world.table)) if backdrop else None
        eyes = EyeCameras(world.bc, world.robot, settings, world.marked_spot, bd)
        cam = TeacherCamera(world.bc, settings, backdrop=bd) if teacher else None
        t = time.perf_counter()
        for _ in range(n_frames):
            eyes.render("left")
            eyes.render("right")
            if cam is not None:
                cam.render()
        return time.perf_counter() - t


def bare_vgg_ms(size: int, precision: str, batch: int = 32, channels_last: bool = True, repeats: int = 3) -> float:
    """ms per frame of a bare torchvision VGG16 up to fc6 + ReLU on random input (the floor)."""
    from torchvision.models import vgg16

    net = vgg16(weights=None)
    head = torch.nn.Sequential(net.features, net.avgpool, torch.nn.Flatten(), net.classifier[0], net.classifier[1]).eval()
    x = torch.randn(batch, 3, size, size)
    if channels_last:
        head, x = head.to(memory_format=torch.channels_last), x.contiguous(memory_format=torch.channels_last)
    if precision == "bf16":
        head, x = head.to(torch.bfloat16), x.to(torch.bfloat16)
    best = float("inf")
    with torch.inference_mode():
        head(x)
        for _ in range(repeats):
            t = time.perf_counter()
            head(x)
            best = min(best, time.perf_counter() - t)
    return 1000 * best / batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=1)
    ap.add_argument("--resolution", default="192x144")
    ap.add_argument("--vgg-size", type=int, default=64)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--corpus-samples", type=int, default=240)
    ap.add_argument("--repeats", type=int, default=1, help="record each sample this often, report the least times")
    ap.add_argument("--profile", action="store_true", help="cProfile the first sample's recording by stage")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as in a worker
    tmp = Path(tempfile.mkdtemp(prefix="bench-collect-"))
    try:
        plan = make_plan(tmp / "corpus", objects=",".join(sorted({o for o, _ in CASES})), resolution=args.resolution,
                         vgg_weights="random", vgg_size=args.vgg_size, workers=1)
        settings = plan.sample_settings()
        jobs = {(j.object_name, j.action): j for j in plan.jobs() if j.trial == 1}
        cam = CameraSettings(width=plan.width, height=plan.height, renderer=plan.renderer)
        t = time.perf_counter()
        model = load_fc6_model("random", seed=0, precision=plan.vgg_precision)[0]
        product = "ATen's (BLAS)" if plan.vgg_precision == "fp32" else "oneDNN's packed linear"
        print_header({"torch": torch_paths(),
                      "VGG16 fc6": f"{plan.vgg_precision}, {args.vgg_size} px, {plan.vgg_view} view, "
                                   f"{'fused oneDNN conv+ReLU' if vgg_fused.available() else 'eager'} "
                                   f"({onednn_conv_impl(plan.vgg_precision)}), fc6 product {product}, "
                                   f"runs of identical crops computed once",
                      "renderer": f"{plan.renderer} at {plan.width}x{plan.height}",
                      "MFCC / preprocessing (NumPy SIMD)": numpy_simd()})
        t_model = time.perf_counter() - t  # a worker's model set-up (torch already imported)
        # warm up librosa and torch so the first sample's figures carry no import/JIT cost
        mfcc_frames(np.zeros((48000, 2), np.float32), wav_file.WAV_SAMPLE_RATE, 10, 0.1)
        fc6_features(model, np.zeros((2, 48, 64, 3), np.uint8), args.vgg_size)
        warm_up()
        rows = []
        profile = None
        for obj, action in CASES[:args.samples]:
            job = jobs[(obj, action)]
            rec_settings = RecordingSettings(camera=cam, teacher=True, audio=True)
            if args.profile and profile is None:
                prof = cProfile.Profile()
                prof.enable()
                record_sample(obj, action, job.seed, rec_settings)
                prof.disable()
                profile = (f"{action} {obj}", profile_stages(pstats.Stats(prof)), pstats.Stats(prof).total_tt)
            reps = []
            for r in range(args.repeats):  # the machine is shared: each figure is the least of its repeats
                rec = record_sample(obj, action, job.seed, rec_settings)
                n = rec.episode.n_frames
                data = synced_rows(rec, 0.5)
                t = time.perf_counter()
                mfcc_frames(rec.audio, wav_file.WAV_SAMPLE_RATE, n, rec.audio_lead_s)
                t_mfcc = time.perf_counter() - t
                t = time.perf_counter()
                smoothed_streams(sensorimotor_stream(data))
                t_sm = time.perf_counter() - t
                t = time.perf_counter()
                # files + features.npz (MFCC, sm again)
                write_recording(plan.out / f"repeat{r}", job, rec, settings, fc6_model=None)
                t_write = max(0.0, time.perf_counter() - t - t_mfcc - t_sm)  # the files alone
                t_floor = render_only(cam, n, teacher=True)
                t_full = render_only(cam, n, teacher=True, backdrop=False)
                s = rec.seconds
                box = s.get("box", 0.0)  # older recordings counted the box in "render"
                whole = s["physics"] + s["render"] + box + s["audio"] + t_mfcc + t_sm + t_write
                reps.append(dict(physics=s["physics"], render=s["render"], box=box, audio=s["audio"], mfcc=t_mfcc,
                                 sm=t_sm, write=t_write, whole=whole, floor=t_floor, full=t_full))
            folder = layout.sample_dir(plan.out / f"repeat{args.repeats - 1}", job.action, job.sample_number)
            vgg = {}
            # production (dedupe) and every frame, alternating which goes first: the written folder's view
            for dedupe in ((True, False) if len(rows) % 2 == 0 else (False, True)):
                t = time.perf_counter()
                vgg[dedupe] = sample_fc6(model, folder, plan.vision(), dedupe=dedupe)
                vgg[f"t{dedupe}"] = time.perf_counter() - t
            same = vgg[True].tobytes() == vgg[False].tobytes()
            _frames, computed = dedupe_share(folder, plan.vision())
            rows.append(dict(sample=f"{action} {obj}", frames=n, vgg=vgg["tTrue"], vgg_all=vgg["tFalse"],
                             computed=computed, same=same, **{k: min(x[k] for x in reps) for k in reps[0]}))
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    cols = ("frames", "physics", "render", "box", "audio", "mfcc", "sm", "vgg", "write", "whole", "floor", "full")
    print(f"per sample at {args.resolution} (tiny renderer, teacher camera on), VGG input {args.vgg_size} px, "
          f"1 torch thread; seconds, least of {args.repeats} repeat(s) each (whole = all but VGG; "
          f"floor = render-only loop of the same frames, the table laid under each frame as recording does; "
          f"full = the same loop drawing the table in every frame)")
    print(f"{'sample':28s} " + " ".join(f"{c:>8s}" for c in cols) + "   ratio")
    for r in rows:
        print(f"{r['sample']:28s} " + " ".join(f"{r[c]:8.2f}" if c != "frames" else f"{r[c]:8d}" for c in cols)
              + f"   {r['whole'] / r['floor']:5.2f}x")
    mean = {c: float(np.mean([r[c] for r in rows])) for c in cols}
    for r in rows:
        print(f"VGG of {r['sample']}: {r['vgg']:.2f} s computing {r['computed']} of {r['frames']} frames' fc6 "
              f"(runs of identical crops once; {1 - r['computed'] / r['frames']:.1%} saved) against {r['vgg_all']:.2f} s "
              f"for every frame ({r['vgg'] / r['vgg_all']:.2f}x); cached fc6 bytes identical: {r['same']}")
    print(f"all but VGG over the render-only floor, all samples: {sum(r['whole'] for r in rows) / sum(r['floor'] for r in rows):.2f}x")
    if profile is not None:
        name, stages, total = profile
        print(f"cProfile of recording {name} (a separate run; {total:.1f} s under the profiler):")
        for stage, sec in stages.items():
            print(f"  {stage:22s} {sec:6.2f} s")
    per_frame_vgg = sum(r["vgg"] for r in rows) / sum(r["frames"] for r in rows)
    bare = bare_vgg_ms(args.vgg_size, plan.vgg_precision)
    before = bare_vgg_ms(args.vgg_size, "fp32", batch=16, channels_last=False)
    print(f"VGG16 fc6 ({plan.vgg_view} view, {args.vgg_size} px, {plan.vgg_precision}, batches of 32, with decoding and "
          f"cropping): {1000 * per_frame_vgg:.1f} ms per frame = {1000 * per_frame_vgg / bare:.2f}x a bare torchvision "
          f"VGG16-fc6 forward of the same batch and precision ({bare:.1f} ms); the old way (fp32, contiguous, "
          f"batches of 16): {before:.1f} ms per frame bare")
    print(f"worker set-up: the VGG16 fc6 model (random weights, {plan.vgg_precision}) built in {t_model:.2f} s")
    print(f"peak memory of this process (= one worker): {peak:.0f} MB")
    per_sample = mean["whole"] + mean["vgg"]
    total = args.corpus_samples * per_sample / args.cores
    print(f"projection: {args.corpus_samples} samples x {per_sample:.1f} s (mean of {len(rows)}) / {args.cores} cores "
          f"= {total / 60:.0f} min for `make collect` (plus the corpus-level steps: fc6 covariance over ~150k frames and packing 2880 pairs, a few minutes; "
          f"assumes the sampled episodes' lengths are typical)")


if __name__ == "__main__":
    main()
