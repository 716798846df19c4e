"""Benchmark of ``collect run --engine ray`` against the local process pool, in the same run
(prints figures, no assertions).

Records the same corpus twice into temporary folders, with the local pool of --workers
processes and with Ray tasks on a local cluster of --workers CPUs (127.0.0.1), and prints
the samples per minute of each (recording time only; the finishing steps are the same code
on the driver) and their ratio (issue #14's target: ray >= 0.9x local). Then the per-task
overhead in milliseconds: the mean round trip of --tasks no-op Ray tasks on the warm cluster,
against the same through a warm local process pool.

    .venv/bin/python bench/bench_distributed.py [--objects 'big_yellow die,blue_plush ball']
        [--actions push,pull] [--resolution 64x48] [--workers 2] [--tasks 200]
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from collect.plan.corpus_plan import make_plan
from collect.plan.runner import run_corpus
from collect.ray_engine import cluster


def _noop(x: int) -> int:
    return x


def _record(out: Path, args, engine: str) -> float:
    plan = make_plan(out, objects=args.objects, actions=args.actions, trials=1, workers=args.workers,
                     resolution=args.resolution, teacher_camera=False, vgg_weights="random", vgg_size=32)
    summary = run_corpus(plan, quiet=True, engine=engine)
    assert not summary.failures, summary.failures
    return summary.samples_per_minute


def _overhead_ms(submit_all, n: int) -> float:
    submit_all(min(n, 20))  # warm the workers
    t0 = time.perf_counter()
    submit_all(n)
    return 1000.0 * (time.perf_counter() - t0) / n


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="big_yellow die,blue_plush ball")
    p.add_argument("--actions", default="push,pull")
    p.add_argument("--resolution", default="64x48")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--tasks", type=int, default=200)
    args = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-distributed-"))
    try:
        local = _record(tmp / "local", args, "local")
        with cluster(None, args.workers) as ray:
            on_ray = _record(tmp / "ray", args, "ray")
            remote = ray.remote(num_cpus=1)(_noop)
            ray_ms = _overhead_ms(lambda n: ray.get([remote.remote(i) for i in range(n)]), args.tasks)
        with ProcessPoolExecutor(args.workers, mp_context=get_context("spawn")) as pool:
            pool_ms = _overhead_ms(lambda n: [f.result() for f in [pool.submit(_noop, i) for i in range(n)]],
                                   args.tasks)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"samples/min with {args.workers} workers: local pool {local:.2f}, ray {on_ray:.2f} "
          f"(ray/local {on_ray / local:.2f}x; target >= 0.9x)")
    print(f"per-task overhead over {args.tasks} no-op tasks: ray {ray_ms:.2f} ms, local pool {pool_ms:.2f} ms")


if __name__ == "__main__":
    main()
