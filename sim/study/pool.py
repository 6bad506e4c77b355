"""Many headless runs at once: the worker that runs one point and the engines that spread points
over the machine's cores (a process pool) or a Ray cluster. `blindgrasp sweep` and `blindgrasp
limits` both run on it.

A point is a scenario given as its TOML table (the dict a scenario file parses to), so that what a
worker runs is exactly what `DIR/points/<id>/scenario.toml` holds. Every worker keeps one warm
backend per name (built and compiled once per process, reset by each run), so a point pays for its
own simulation only. A point that diverges or raises comes back as a row with its status; only
Ctrl+C ends a study early.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import math
import os
import signal
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from blindgrasp.control.errors import ConfigError

STATUSES = ("ok", "diverged", "error")
RAY_POINTS_PER_TASK = 4  # Ray's advice: tasks of ~10 ms do not pay for their scheduling; a point is ~0.5 s


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(sig: int = signal.SIGKILL) -> None:
    """In a child process: the kernel sends it `sig` when its parent dies (Linux; no-op elsewhere),
    so that a killed study leaves no worker blocked on a pipe forever."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)


@dataclass(frozen=True)
class Task:
    key: str  # the caller's name for it (the point id and backend)
    backend: str  # "mujoco" or "paper"
    data: dict  # the scenario's TOML table
    src: str  # where it came from, for error messages


@dataclass
class Outcome:
    key: str
    status: str  # one of STATUSES
    summary: dict | None  # the run's summary.json (None when it raised)
    error: str  # "" when ok; the divergence or the exception otherwise


_WARM: dict = {}  # this process's backends, by name


def warm_backend(name: str):
    """This process's backend of that name, built (and its kernels compiled) on first use."""
    if name not in _WARM:
        from blindgrasp.sim.backends import make_backend

        _WARM[name] = make_backend(name)
    return _WARM[name]


def run_task(task: Task) -> Outcome:
    """One headless run of the task's scenario from its initial posture (sim.run.run_scenario)."""
    from blindgrasp.control import Terms
    from blindgrasp.sim.backends.checks import StopReason
    from blindgrasp.sim.run import run_scenario
    from blindgrasp.sim.scenario import parse_scenario

    try:
        scenario = parse_scenario(task.data, task.src)
        if scenario.terms is None:  # a warm backend must not keep the previous point's terms
            scenario = dataclasses.replace(scenario, terms=Terms())
        result = run_scenario(scenario, warm_backend(task.backend))
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # a point that raises is a row of the study, not its end
        _WARM.pop(task.backend, None)  # its state is unknown: the next point builds a fresh one
        return Outcome(task.key, "error", None, f"{type(exc).__name__}: {exc}")
    if result.interrupted:
        raise KeyboardInterrupt  # Ctrl+C inside the run: the point is in flight, not done
    if result.stop is StopReason.DIVERGED:
        _WARM.pop(task.backend, None)
        return Outcome(task.key, "diverged", result.summary, result.error)
    return Outcome(task.key, "ok", result.summary, "")


def run_batch(tasks: list[Task]) -> list[Outcome]:
    return [run_task(t) for t in tasks]


def _worker_init(warm: tuple[str, ...] = ()) -> None:
    """Pool workers leave Ctrl+C and SIGTERM to the parent, which stops the study, keeps what finished
    and kills them; and they die with it if it is killed outright (no orphan blocked on a pipe). A
    worker not forked from a warm parent builds its backends here, once (from numba's cache)."""

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent()
    for name in warm:
        warm_backend(name)


def start_method() -> str:
    """How the pool starts its workers: "fork" while this process runs one thread (the command line:
    a forked worker starts warm, its backends compiled here), else "forkserver" (a fork of a process
    with other threads, such as a web app's simulation, drawing and viser threads, copies their
    locks in whatever state they are: a worker could hang on one that was held)."""
    return "fork" if threading.active_count() == 1 else "forkserver"


WORKER_MB = 150  # a worker at its peak [MB]: 65 measured (MuJoCo, after a 6 s run; paper 12), +0.77 per simulated s


def available_mb() -> float:
    """Memory this process may still use [MB]: the machine's MemAvailable, and the cgroup's limit if lower."""
    limits = []
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                limits.append(int(line.split()[1]) / 1024)
    with contextlib.suppress(OSError, ValueError):
        cap = open("/sys/fs/cgroup/memory.max").read().strip()
        if cap != "max":
            limits.append((int(cap) - int(open("/sys/fs/cgroup/memory.current").read())) / 2**20)
    return min(limits) if limits else math.inf


def cap_workers(requested: int, tasks: int) -> tuple[int, str]:
    """min(requested, tasks, what memory allows at WORKER_MB each), and a note when that is fewer."""
    by_memory = max(1, int(available_mb() // WORKER_MB))
    workers = max(1, min(requested, tasks, by_memory))
    if workers == requested:
        return workers, ""
    why = f"{tasks} runs" if workers == tasks else f"{available_mb():.0f} MB free at {WORKER_MB} MB a worker"
    return workers, f"--workers {requested} capped to {workers} ({why})"


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class Engine:
    """Runs tasks and yields their outcomes as they finish (in any order).

    workers == 1: in this process. workers > 1: a pool of processes; from a process of one thread
    they are forked, the backends the tasks name built and compiled here first, so every worker
    starts warm (fork copies them); from one with other threads (start_method) they are started by
    a fork server, and each builds its backends once.
    ray_address: an existing Ray cluster ("auto" or host:port), points batched per task."""

    def __init__(self, workers: int | None = None, ray_address: str | None = None) -> None:
        workers = default_workers() if workers is None else workers
        if not 1 <= workers <= 1024:
            raise ConfigError(f"--workers {workers}: expected 1 to 1024")
        self.workers, self.ray_address = workers, ray_address
        # The pool, kept across run() calls (a bisection runs round after round), and what it has warm.
        self._executor, self._warm, self._executor_workers = None, set(), 0
        self.start_method: str | None = None  # how the pool's workers were started, once it has some

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
            self._warm = set()

    def cap(self, runs: int) -> str:
        """No more worker processes than `runs` (the most a study runs at once) and memory allow; a note
        when that is fewer than asked (a Ray cluster schedules its own)."""
        if self.ray_address or self.workers == 1:
            return ""
        self.workers, note = cap_workers(self.workers, runs)
        return note

    def kill(self) -> None:
        """End the pool's workers at once (they ignore SIGTERM and SIGINT, so SIGKILL), then the pool."""
        if self._executor is not None:
            for process in list((self._executor._processes or {}).values()):
                with contextlib.suppress(OSError):
                    process.kill()
            self.close()

    @property
    def description(self) -> str:
        if self.ray_address:
            return f"Ray cluster at {self.ray_address}"
        return "this process" if self.workers == 1 else f"{self.workers} worker processes"

    def run(self, tasks: Iterable[Task]) -> Iterator[Outcome]:
        tasks = list(tasks)
        if not tasks:
            return iter(())
        if self.ray_address:
            return self._ray(tasks)
        if self.workers == 1:
            return (run_task(t) for t in tasks)
        return self._pool(tasks)

    def _pool(self, tasks: list[Task]) -> Iterator[Outcome]:
        """The tasks on the pool. A worker that dies (a crash, the out-of-memory killer) breaks
        the pool and every task in it; those run again in a fresh pool, and if that breaks too,
        each alone in a pool of its own: the ones that still kill their worker are error rows."""
        broken = yield from self._on_pool(tasks, self.workers)
        if broken:
            broken = yield from self._on_pool(broken, self.workers)
        for task in broken:
            again = yield from self._on_pool([task], 1)
            for t in again:
                yield Outcome(t.key, "error", None, "its worker process died (a crash or out of memory)")

    def _on_pool(self, tasks: list[Task], workers: int):
        """Yield the outcomes of tasks run on a (re)made pool; return the tasks it lost."""
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        executor = self._executor_for(tasks, workers)
        by_future = {executor.submit(run_task, t): t for t in tasks}
        pending, lost = set(by_future), []
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    try:
                        outcome = future.result()
                    except BrokenProcessPool:
                        lost.append(by_future[future])
                        continue
                    yield outcome
        except BaseException:  # Ctrl+C, SIGTERM, or the caller stopped early: the points in flight end now
            self.kill()
            raise
        finally:  # drop what has not started
            for future in pending:
                future.cancel()
        if lost:
            self.close()
        return sorted(lost, key=tasks.index)

    def _executor_for(self, tasks: list[Task], workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        names = {t.backend for t in tasks}
        if self._executor is None or not names <= self._warm or self._executor_workers != workers:
            names |= self._warm
            self.close()
            self._warm = names
            method = start_method()
            if method == "fork":
                for name in sorted(self._warm):
                    warm_backend(name)  # compiled once, here; the forked workers inherit it
            context = multiprocessing.get_context(method)
            warm = () if method == "fork" else tuple(sorted(self._warm))
            self._executor = ProcessPoolExecutor(workers, context, initializer=_worker_init, initargs=(warm,))
            self.start_method = method
            self._executor_workers = workers
        return self._executor

    def connect(self) -> None:
        """Join the Ray cluster now (a study checks this before it writes anything); no-op otherwise."""
        if not self.ray_address:
            return
        try:
            import ray
        except ImportError:
            raise ConfigError("--ray needs Ray: pip install 'blindgrasp[ray]'") from None
        if ray.is_initialized() and self.ray_address not in ("auto", ray.get_runtime_context().gcs_address):
            ray.shutdown()  # joined to another cluster earlier in this process
        if not ray.is_initialized():
            _check_reachable(self.ray_address)
            try:
                ray.init(
                    address=self.ray_address, include_dashboard=False, log_to_driver=False, configure_logging=False
                )
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise ConfigError(f"--ray {self.ray_address}: cannot join the cluster ({exc})") from None

    def _ray(self, tasks: list[Task]) -> Iterator[Outcome]:
        import ray

        self.connect()
        remote = ray.remote(num_cpus=1, max_retries=0)(run_batch)
        size = max(1, min(RAY_POINTS_PER_TASK, len(tasks) // max(1, 2 * _ray_cpus(ray))))
        batches = [tasks[i : i + size] for i in range(0, len(tasks), size)]
        batch_of = {}
        for batch in batches:
            batch_of[remote.remote(batch)] = batch
        pending = list(batch_of)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                try:
                    outcomes = ray.get(done[0])
                except ray.exceptions.RayError as exc:  # the task itself failed (a dead worker, a lost node)
                    why = f"the Ray task failed: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                    outcomes = [Outcome(t.key, "error", None, why) for t in batch_of[done[0]]]
                yield from outcomes
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)


def _check_reachable(address: str) -> None:
    """A host:port must answer before ray.init, which otherwise retries for minutes."""
    import socket

    if address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--ray {address}: expected host:port (the head's GCS address) or auto")
    try:
        socket.create_connection((host, int(port)), timeout=3.0).close()
    except OSError as exc:
        raise ConfigError(
            f"--ray {address}: no Ray cluster answers there ({exc.strerror or exc}); start one "
            "with `ray start --head`, or give its address"
        ) from None


def _ray_cpus(ray) -> int:
    return int(ray.cluster_resources().get("CPU", 1))
