"""The corpus run: record the plan's missing samples in parallel worker processes, then
redo the corpus-level steps (``collect.plan.finishing``), with a progress bar and a closing summary.

Workers are "spawn" processes, each holding one PyBullet client at a time (one
``record_sample`` after another) and, with features, its own VGG16-fc6 model (torch
limited to one thread per worker). Every sample depends only on its job (seeded), and the
corpus-level steps read the samples in sample order, so the corpus is the same whatever
the number of workers or the order in which samples finish.

With ``--engine ray`` the same ``record_job`` runs as one Ray task per sample
(``record_job_ray``, through ``collect.ray_engine``) on a local or a real cluster; the
workers write into the corpus folder (storage every node sees, checked at the start) and
return the result record; everything else (lock, resume, finishing steps, summary) is this
module's, on the driver.

Jobs are submitted in sample-folder order (action, then number), and with visual features
this process adds each finished sample's fc6 to the corpus PCA's covariance while the others
record (``vision_feed``): the vision step then has only the rest of the PCA to do.

Resuming: a sample counts as done when its folder exists (folders appear by an atomic
rename, complete); leftover temporary folders and files of a killed run are removed, the
missing samples are recorded and the corpus-level steps redone. Killing the run at any
moment and starting the same command again gives the same corpus as one uninterrupted run.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import resource
import signal
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from collect import atomic
from collect.errors import EmilFormatError
from collect.layout import CORPUS_MANIFEST, RUN_LOCK, list_sample_dirs, sample_dir, state_path, timing_path
from collect.plan.corpus_plan import CorpusPlan, PlanError, write_settings
from collect.plan.finishing import finish_corpus
from collect.plan.vision_feed import FC6Feed, folder_key
from collect.plan.vision_step import FC6Loader
from collect.ray_engine import TaskLost, check_shared_folder, cluster, cluster_cpus, run_tasks
from collect.sample.sample_manifest import read_manifest
from collect.sample.settings import SampleJob, SampleSettings, variation
from collect.sample.writer import write_recording
from collect.worker_life import die_with_parent

# --------------------------------------------------------------------------------------
# Worker side
# --------------------------------------------------------------------------------------

_WORKER: dict = {}


def _init_worker(features: bool, vgg_weights: str, precision: str) -> None:
    import torch  # in the workers only: the driver never runs torch

    torch.set_num_threads(1)
    if features:
        _WORKER["model"] = FC6Loader(vgg_weights, precision)()


def _init_local_worker(*init_args) -> None:
    """A local pool's worker: ends with the driver (a driver killed alone leaves no worker
    writing into the corpus), then as ``_init_worker``."""
    die_with_parent()
    _init_worker(*init_args)


NO_SPACE = (errno.ENOSPC, errno.EDQUOT)  # a full disk, or a full quota


def record_job(corpus: str, job: SampleJob, settings: SampleSettings) -> dict:
    """Record and write one sample (runs in a worker); returns its result record."""
    # here, not at the top: only the workers simulate (the driver never loads PyBullet)
    from nico_sim.recording import RecordingSettings, record_sample
    from nico_sim.render.cameras import CameraSettings

    t0 = time.perf_counter()
    result: dict = {"id": job.sample_id, "job": job}
    try:
        cam = CameraSettings(width=settings.width, height=settings.height, renderer=settings.renderer)
        rec = record_sample(job.object_name, job.action, job.seed,
                            RecordingSettings(camera=cam, teacher=settings.teacher_camera, audio=True),
                            variation=variation(job, settings))
        t1 = time.perf_counter()
        model = _WORKER.get("model")
        write_recording(corpus, job, rec, settings, fc6_model=model)
        out = rec.episode.outcome
        result.update(ok=True, success=bool(out.success), reason=out.reason, n_frames=int(rec.episode.n_frames),
                      max_current=float(rec.episode.current.max()),
                      seconds={**rec.seconds, "write_and_features": time.perf_counter() - t1})
    except Exception as exc:  # noqa: BLE001 - a failed sample is reported, the run goes on
        result.update(ok=False, error=f"{type(exc).__name__}: {exc}", trace=traceback.format_exc(limit=4))
        if isinstance(exc, OSError) and exc.errno in NO_SPACE:  # the run stops: every sample would fail
            result["no_space"] = str(exc.filename or exc.filename2 or corpus)
    result["wall_s"] = time.perf_counter() - t0
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return result


def record_job_ray(corpus: str, job: SampleJob, settings: SampleSettings, init_args: tuple) -> dict:
    """``record_job`` as a Ray task: a Ray worker process is reused across tasks, so it is
    set up (as ``_init_worker``) on its first sample of a run's settings."""
    if _WORKER.get("init") != init_args:
        _WORKER.clear()
        _init_worker(*init_args)
        _WORKER["init"] = init_args
    return record_job(corpus, job, settings)


# --------------------------------------------------------------------------------------
# Main side
# --------------------------------------------------------------------------------------

@dataclass
class Summary:
    """What a run did."""

    planned: int
    already_present: int
    recorded: int = 0
    failures: list[tuple[str, str]] = field(default_factory=list)      # (sample id, error)
    retried: list[str] = field(default_factory=list)  # sample ids recorded again after a worker died
    not_achieved: list[tuple[str, str]] = field(default_factory=list)  # (sample id, outcome reason)
    high_current: list[tuple[str, float]] = field(default_factory=list)
    wall_s: float = 0.0
    sample_wall_s: float = 0.0
    peak_rss_mb: float = 0.0
    corpus_samples: int = 0

    @property
    def samples_per_minute(self) -> float:
        return 60.0 * self.recorded / self.sample_wall_s if self.sample_wall_s > 0 else 0.0

    def lines(self) -> list[str]:
        out = [f"samples: {self.planned} planned, {self.already_present} already present, "
               f"{self.recorded} recorded now, {len(self.failures)} failed; corpus holds {self.corpus_samples}",
               f"wall time: {self.wall_s:.1f} s ({self.sample_wall_s:.1f} s recording, "
               f"{self.samples_per_minute:.2f} samples/min)"
               + (f"; peak memory per worker {self.peak_rss_mb:.0f} MB" if self.recorded else "")]
        if self.retried:
            out.append(f"a worker process died: {len(self.retried)} sample(s) in flight were recorded "
                       f"again in a fresh pool: {', '.join(self.retried)}")
        for sid, err in self.failures:
            out.append(f"  FAILED {sid}: {err}")
        if self.not_achieved:
            out.append(f"action not achieved in {len(self.not_achieved)} sample(s) (still valid samples):")
            out.extend(f"  {sid}: {reason}" for sid, reason in self.not_achieved)
        if self.high_current:
            out.append(f"current above 1000 mA in {len(self.high_current)} sample(s) (verify reports them):")
            out.extend(f"  {sid}: max {c:.0f}" for sid, c in self.high_current)
        return out


def _is_done(corpus: Path, job: SampleJob) -> bool:
    d = sample_dir(corpus, job.action, job.sample_number)
    if not d.is_dir():
        return False
    try:
        m = read_manifest(d)
    except EmilFormatError:
        return False
    return m.get("object_name") == job.object_name and int(m.get("trial", -1)) == job.trial


def clean_leftovers(corpus: Path) -> list[Path]:
    """Remove what a killed run leaves: the temporary files and folders of dead writers
    (``atomic.stale_temps``), anywhere in the corpus."""
    return atomic.remove_stale_temps(corpus)


def _save_timing(corpus: Path, result: dict) -> None:
    job = result["job"]
    path = timing_path(corpus, job.action, job.sample_number)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {k: result[k] for k in ("seconds", "wall_s", "peak_rss_mb", "n_frames") if k in result}
    atomic.write_text(path, json.dumps(doc) + "\n")


def _progress(total: int, initial: int, quiet: bool):
    return tqdm(total=total, initial=initial, unit="sample", dynamic_ncols=True, disable=quiet,
                file=sys.stderr, desc="recording", smoothing=0.1)


def record_samples(plan: CorpusPlan, jobs: list[SampleJob], summary: Summary, quiet: bool = False,
                   ray=None, on_done: Callable[[SampleJob], None] | None = None) -> None:
    """Record `jobs` (submitted in the order given) with plan.workers spawn processes, or as
    Ray tasks on the connected cluster ``ray`` (the database is written by the finishing
    steps, from the complete folders); ``on_done`` is called with each job whose sample
    folder is complete."""
    if not jobs:
        return
    t0 = time.perf_counter()
    bar = _progress(summary.planned, summary.already_present, quiet)
    try:
        if ray is None:
            _record_local(plan, jobs, summary, bar, on_done)
        else:
            _record_ray(ray, plan, jobs, summary, bar, on_done)
    finally:
        bar.close()
    summary.sample_wall_s = time.perf_counter() - t0


WORKER_DEATH_RETRIES = 1  # a sample in flight when a worker died is recorded again this often


def _record_local(plan: CorpusPlan, jobs: list[SampleJob], summary: Summary, bar, on_done=None) -> None:
    """Record ``jobs`` in a pool of spawn workers. A worker that dies (killed, out of memory,
    a crash) breaks the pool and every sample in flight with it (which one it was writing
    is not known): those are queued again in a fresh pool, each up to
    ``WORKER_DEATH_RETRIES`` times, then reported as not recorded; the others go on."""
    corpus = plan.out
    settings = plan.sample_settings()
    workers = max(1, min(plan.workers, len(jobs)))
    queue = list(jobs)
    attempts: dict[str, int] = {}
    while queue:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                   initializer=_init_local_worker, initargs=_init_args(plan))
        try:
            lost = _drain(pool, queue, corpus, settings, workers, summary, bar, on_done)
        except BaseException:  # Ctrl-C or an error here: stop the workers now, not after their samples
            workers_now = list((pool._processes or {}).values())  # (private: public only from 3.14)
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in workers_now:  # what each was writing is a temporary folder, removed by the next run
                proc.terminate()
            raise
        pool.shutdown(wait=True)
        if lost is None:
            return
        jobs_lost, reason = lost
        retry = []
        for job in jobs_lost:
            attempts[job.sample_id] = attempts.get(job.sample_id, 0) + 1
            if attempts[job.sample_id] <= WORKER_DEATH_RETRIES:
                retry.append(job)
            else:
                summary.failures.append((job.sample_id, f"not recorded: a worker process died ({reason}) "
                                                        f"{attempts[job.sample_id]} times while it was in flight; "
                                                        f"run the same command again to resume"))
        summary.retried.extend(j.sample_id for j in retry)
        queue[:0] = retry  # first again, in their order


def _drain(pool: ProcessPoolExecutor, queue: list[SampleJob], corpus: Path, settings: SampleSettings,
           workers: int, summary: Summary, bar, on_done) -> tuple[list[SampleJob], str] | None:
    """Feed ``queue`` to ``pool`` (at most 2 jobs per worker queued, so memory stays bounded
    and the order steady) until it is empty; None, or the jobs in flight when a worker died
    (taken off ``queue``) and why."""
    running: dict = {}
    while queue or running:
        while queue and len(running) < 2 * workers:
            job = queue.pop(0)
            with _sigint_held():  # submit starts the workers
                running[pool.submit(record_job, str(corpus), job, settings)] = job
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        for fut in sorted(done, key=lambda f: running[f].sample_id):
            try:
                res = fut.result()
            except BrokenProcessPool as exc:  # a worker died: every future of the pool fails with it
                finished = []
                for other in list(running):
                    if other.done() and other.exception() is None:
                        finished.append(other)
                for other in finished:  # results that arrived before the pool broke still count
                    _finished(corpus, other.result(), summary, bar, on_done)
                    running.pop(other)
                return [running[f] for f in sorted(running, key=lambda f: running[f].sample_id)], str(exc)
            running.pop(fut)
            _finished(corpus, res, summary, bar, on_done)
    return None


@contextmanager
def _sigint_held():
    """SIGINT held back in this thread while it starts worker processes: they inherit the
    mask, so Ctrl-C, which reaches the whole process group, interrupts only this process,
    which then stops the workers (the same as ``kill -INT`` of this process alone); a SIGINT
    that arrives meanwhile is delivered here when the block ends."""
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def _record_ray(ray, plan: CorpusPlan, jobs: list[SampleJob], summary: Summary, bar, on_done=None) -> None:
    """One Ray task per sample (1 CPU each, 2 per cluster CPU in flight); a worker that dies
    costs its sample a retry, a sample's own error is its result (reported once)."""
    corpus, settings, init_args = str(plan.out), plan.sample_settings(), _init_args(plan)
    for job, res in run_tasks(ray, record_job_ray, jobs, lambda j: (corpus, j, settings, init_args),
                              num_cpus=1, window=2 * cluster_cpus(ray)):
        if isinstance(res, TaskLost):
            res = {"id": job.sample_id, "job": job, "ok": False,
                   "error": f"not recorded: {res}; run the same command again to resume"}
        _finished(plan.out, res, summary, bar, on_done)


def _init_args(plan: CorpusPlan) -> tuple:
    return (plan.features, plan.vgg_weights, plan.vgg_precision)


def _finished(corpus: Path, res: dict, summary: Summary, bar, on_done=None) -> None:
    _handle(corpus, res, summary)
    bar.update(1)
    if res.get("ok"):
        bar.set_postfix_str(f"{res['id']} {res.get('wall_s', 0):.0f}s", refresh=False)
        if on_done is not None:
            on_done(res["job"])


def _handle(corpus: Path, res: dict, summary: Summary) -> None:
    job = res["job"]
    summary.peak_rss_mb = max(summary.peak_rss_mb, res.get("peak_rss_mb", 0.0))
    if not res.get("ok"):
        if res.get("no_space"):  # the sample left nothing (atomic folder); the others would fail alike
            raise OSError(errno.ENOSPC, f"{os.strerror(errno.ENOSPC)} (sample {job.sample_id})", res["no_space"])
        summary.failures.append((job.sample_id, res["error"]))
        return
    _save_timing(corpus, res)
    summary.recorded += 1
    if not res["success"]:
        summary.not_achieved.append((job.sample_id, res["reason"]))
    if res["max_current"] > 1000.0:
        summary.high_current.append((job.sample_id, res["max_current"]))


def _vision_feed(plan: CorpusPlan, pending: list[SampleJob]) -> FC6Feed | None:
    """With visual features and samples to record: the feed that accumulates the corpus
    PCA's covariance here while they record (the folders already complete are added when the
    first new one is)."""
    vision = plan.vision()
    if vision is None or not pending:
        return None
    todo = {folder_key(j.action, j.sample_number) for j in pending}
    present = {folder_key(d.parent.name, int(d.name)) for d in list_sample_dirs(plan.out)} - todo
    return FC6Feed(plan.out, vision, present | todo, ready=present)


def run_corpus(plan: CorpusPlan, quiet: bool = False, engine: str = "local",
               ray_address: str | None = None, on_locked: Callable[[], None] | None = None) -> Summary:
    """Record what is missing (in local processes, or with ``engine`` "ray" as Ray tasks on
    the cluster at ``ray_address``, default a local one of plan.workers CPUs), then finish
    the corpus here; returns the summary. ``on_locked`` is called once the corpus is this
    run's (its lock held), before any work."""
    t0 = time.perf_counter()
    corpus = plan.out
    corpus.mkdir(parents=True, exist_ok=True)
    lock = _lock(corpus)
    try:
        if on_locked is not None:
            on_locked()
        if engine != "ray":
            return _run_locked(plan, quiet, t0)
        with cluster(ray_address, plan.workers) as ray:
            check_shared_folder(ray, state_path(corpus))
            return _run_locked(plan, quiet, t0, ray)
    finally:
        lock.close()


def _lock(corpus: Path):
    """Hold <corpus>/.collect/run.lock for the run (one run per corpus at a time)."""
    state_path(corpus).mkdir(parents=True, exist_ok=True)
    fh = open(state_path(corpus, RUN_LOCK), "a")  # not "w": a refused run changes nothing
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise PlanError(f"--out {corpus}: another collect run is writing this corpus") from None
    return fh


def _run_locked(plan: CorpusPlan, quiet: bool, t0: float, ray=None) -> Summary:
    corpus = plan.out
    write_settings(plan)
    (corpus / CORPUS_MANIFEST).unlink(missing_ok=True)  # rewritten when the corpus is complete
    clean_leftovers(corpus)
    jobs = plan.jobs()
    # in sample-folder order (action, then number): the order the vision step adds them in
    pending = sorted((j for j in jobs if not _is_done(corpus, j)), key=lambda j: folder_key(j.action, j.sample_number))
    summary = Summary(planned=len(jobs), already_present=len(jobs) - len(pending))
    feed = _vision_feed(plan, pending)
    on_done = (lambda job: feed.offer(job.action, job.sample_number)) if feed is not None else None
    record_samples(plan, pending, summary, quiet, ray, on_done)
    clean_leftovers(corpus)  # of workers that died mid-sample and were retried
    finish_corpus(plan, quiet, missing=[sid for sid, _ in summary.failures], feed=feed)
    summary.corpus_samples = len(list_sample_dirs(corpus))
    summary.wall_s = time.perf_counter() - t0
    return summary
