"""Ray as an engine: the same per-item functions as the local process pools, run as Ray tasks
(``python -m collect run --engine ray``, ``python -m model table1|table2 --engine ray``).

Ray is an optional extra (``pip install -e '.[ray]'``) and is imported only here, only when
asked for. Without ``address`` a local cluster of ``num_cpus`` CPUs is started, bound to
127.0.0.1, and shut down afterwards; with one (``auto`` or ``HOST:6379``) the running
cluster is joined and left running. Every node imports the project from its own install,
so it must be installed (the same version) on every node.

Workers get the driver's OpenMP thread count (its OMP_NUM_THREADS, else its core count), not
Ray's default of one thread per task CPU: the MFCCs' float32 rounding depends on the BLAS
thread count, and with it the corpus would differ from a local run's.

A task declares the CPUs it needs; a worker process that dies (killed, out of memory, a
node lost) costs its task a retry (``max_retries``); an exception inside a task is its own
result, never retried (``retry_exceptions=False``), so the caller reports it once.
"""
from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

ENGINES: tuple[str, ...] = ("local", "ray")
RAY_MISSING = "--engine ray needs Ray, an optional extra: pip install -e '.[ray]'"
MAX_RETRIES = 3  # worker deaths a task survives
CONNECT_TIMEOUT_S = 5.0  # an address whose port does not answer within this is unreachable


class RayUnavailable(RuntimeError):
    """Ray is not installed, or the cluster cannot be reached."""


class TaskLost(RuntimeError):
    """A task whose worker died on every try (or whose node was lost)."""


def _ray():
    try:
        import ray  # the ray extra: RayUnavailable without it
    except ImportError:
        raise RayUnavailable(RAY_MISSING) from None
    return ray


def check_available() -> None:
    """Raise RayUnavailable when Ray is not installed (checked before any work starts)."""
    _ray()


def engine_error(engine: str, address: str | None) -> str | None:
    """What is wrong with ``--engine`` / ``--ray-address`` (one line), or None when they can run."""
    if address and engine != "ray":
        return "--ray-address needs --engine ray"
    if engine == "ray":
        try:
            check_available()
            if address:
                check_reachable(address)
        except RayUnavailable as exc:
            return str(exc)
    return None


def check_reachable(address: str) -> None:
    """Raise RayUnavailable at once when ``address`` (``HOST:PORT`` or ``ray://HOST:PORT``)
    does not accept a TCP connection within CONNECT_TIMEOUT_S; ``ray.init`` itself would
    retry for minutes. ``auto`` is left to Ray (it finds a local cluster or says none runs)."""
    text = address.removeprefix("ray://")
    if text == "auto":
        return
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise RayUnavailable(f"--ray-address {address}: expected HOST:PORT, ray://HOST:PORT or auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise RayUnavailable(f"--ray-address {address}: nothing answers there "
                             f"({exc.strerror or type(exc).__name__})") from None


@contextmanager
def cluster(address: str | None, num_cpus: int) -> Iterator[object]:
    """The ray module, connected: to ``address``, or to a fresh local cluster of ``num_cpus``
    CPUs on 127.0.0.1 (stopped on exit). An already initialised Ray is used as it is."""
    ray = _ray()
    if ray.is_initialized():
        yield ray
        return
    if address:
        check_reachable(address)
    env = {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS") or str(os.cpu_count() or 1)}
    options = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        if address:
            ray.init(address=address, runtime_env={"env_vars": env}, **options)
        else:
            root = str(Path(__file__).resolve().parent.parent)  # this checkout, for local workers
            env["PYTHONPATH"] = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
            ray.init(num_cpus=num_cpus, _node_ip_address="127.0.0.1", runtime_env={"env_vars": env},
                     **options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise RayUnavailable(f"--ray-address {address}: cannot connect ({exc})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def cluster_cpus(ray) -> int:
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def run_tasks(ray, fn: Callable, items: Iterable, args: Callable[[object], tuple], num_cpus: float,
              window: int) -> Iterator[tuple[object, object]]:
    """Run ``fn(*args(item))`` as one Ray task per item, at most ``window`` in flight; yield
    ``(item, result)`` as tasks finish, where result is a TaskLost for a task whose worker
    died more than MAX_RETRIES times. An exception raised by ``fn`` propagates (with its
    own type) from this generator."""
    remote = ray.remote(num_cpus=num_cpus, max_retries=MAX_RETRIES, retry_exceptions=False)(fn)
    queue = list(items)
    running: dict = {}
    try:
        while queue or running:
            while queue and len(running) < window:
                item = queue.pop(0)
                running[remote.remote(*args(item))] = item
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                item = running.pop(ref)
                try:
                    yield item, ray.get(ref)
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                        ray.exceptions.TaskUnschedulableError) as exc:
                    yield item, TaskLost(f"a Ray worker died on each of {MAX_RETRIES + 1} tries "
                                         f"({type(exc).__name__})")
                except ray.exceptions.RayTaskError as exc:
                    raise exc.as_instanceof_cause() from None
    finally:
        for ref in running:
            ray.cancel(ref, force=True)


def _probe_write(folder: str, name: str) -> str:
    """On one node: write and read back a probe file in ``folder``; returns '' or the error."""
    path = Path(folder) / name
    try:
        path.write_text(name)
        return ""
    except OSError as exc:
        return f"{type(exc).__name__}: {exc}"


def check_shared_folder(ray, folder: Path) -> None:
    """Every alive node must be able to write ``folder`` and the driver must see what it wrote
    (the corpus lives on storage every node sees); raises RayUnavailable naming the node."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy  # the ray extra

    probe = ray.remote(num_cpus=0, max_retries=0)(_probe_write)
    folder.mkdir(parents=True, exist_ok=True)
    checks = []
    for node in ray.nodes():
        if not node.get("Alive"):
            continue
        name = f".probe-{node['NodeID'][:12]}"
        strategy = NodeAffinitySchedulingStrategy(node["NodeID"], soft=False)
        checks.append((node, name, probe.options(scheduling_strategy=strategy).remote(str(folder), name)))
    for node, name, ref in checks:
        error = ray.get(ref)
        seen = (folder / name).is_file()
        (folder / name).unlink(missing_ok=True)
        if error or not seen:
            why = error or "the driver does not see the file it wrote"
            raise RayUnavailable(f"node {node.get('NodeManagerAddress')} cannot write {folder} ({why}): "
                                 f"the corpus folder must be on storage every node sees, at the same path")
