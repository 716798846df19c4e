"""Success table of the four actions on all 30 objects over several seeds (parallel).

    .venv/bin/python scripts/action_success.py [--seeds 1,2,3] [--workers 2] [--objects all] [--vary KNOB,...]

Prints one line per failing episode with the reason, then a table: objects x actions,
successes out of seeds, and the overall rate. ``--vary``: each episode is the sample that
``collect run --vary KNOBS --seed CORPUS_SEED`` records for (object, action, trial), trial
taking each value of ``--seeds``: the same episode seed and the same drawn scene (every
episode its own values), e.g. ``--vary placement`` for the success rate over the full
placement range; a failure's line then shows its placement.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import time


def _one(job):
    from nico_sim.episode import run_episode
    from nico_sim.recording import vary_scene
    from nico_sim.variation import draw_variation
    from nico_sim.world import World

    name, action, seed, knobs, corpus_seed = job
    variation = None
    if knobs:  # the corpus's sample (object, action, trial = seed) and its drawn scene
        from collect.plan.corpus_plan import sample_seed
        from collect.sample.settings import SampleJob, variation_seed

        seed = sample_seed(corpus_seed, name, action, seed)
        variation = draw_variation(knobs, variation_seed(SampleJob(0, name, action, 1, seed)), object_name=name)
    with World(seed=0) as w:
        if variation is not None:
            vary_scene(w, variation)
        rec = run_episode(w, name, action, seed, variation=variation)
    o = rec.outcome
    reason = o.reason
    if not o.success and variation is not None and variation.placement is not None:
        p = variation.as_record().get("placement", {})
        reason += f" [placement dx {100 * p.get('dx_m', 0):+.1f} cm, dy {100 * p.get('dy_m', 0):+.1f} cm, " \
                  f"yaw {p.get('yaw_deg', 0):+.0f} deg]"
    return name, action, seed, o.success, reason, rec.n_frames, float(rec.current[:, :8].max())


def main() -> int:
    from nico_sim.actions import ACTIONS
    from nico_sim.objects import object_names

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--objects", default="all")
    ap.add_argument("--vary", default="", help="scene knobs to vary per episode (nico_sim.variation.KNOBS)")
    ap.add_argument("--corpus-seed", type=int, default=0, help="with --vary: the corpus seed of the samples")
    args = ap.parse_args()
    knobs = tuple(k for k in args.vary.split(",") if k)
    seeds = [int(s) for s in args.seeds.split(",")]
    names = object_names() if args.objects == "all" else tuple(args.objects.split(","))
    jobs = [(n, a, s, knobs, args.corpus_seed) for n in names for a in ACTIONS for s in seeds]
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.workers) as pool:
        results = pool.map(_one, jobs, chunksize=1)
    ok = {}
    frames = []
    over = [(n_, a_, s_, c) for n_, a_, s_, _, _, _, c in results if c > 1000.0]
    for name, action, seed, success, reason, n, cmax in results:
        ok[(name, action)] = ok.get((name, action), 0) + int(success)
        frames.append(n)
        if not success:
            print(f"FAIL {name:20s} {action:6s} seed {seed}: {reason}")
    print(f"\n| object | {' | '.join(ACTIONS)} |\n|---|{'---|' * len(ACTIONS)}")
    for name in names:
        print(f"| {name} | " + " | ".join(f"{ok[(name, a)]}/{len(seeds)}" for a in ACTIONS) + " |")
    total = sum(ok.values())
    per_action = {a: sum(ok[(n, a)] for n in names) for a in ACTIONS}
    print("| **all** | " + " | ".join(f"{per_action[a]}/{len(names) * len(seeds)}" for a in ACTIONS) + " |")
    for name, action, seed, cmax in over:
        print(f"CURRENT {name} {action} seed {seed}: arm current peaked at {cmax:.0f} mA (EMIL's limit 1000)")
    print(f"\n{total}/{len(jobs)} episodes achieved their action ({100 * total / len(jobs):.1f} %); "
          f"frames per episode {min(frames)}..{max(frames)}; wall {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
