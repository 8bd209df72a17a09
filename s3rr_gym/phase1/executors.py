"""Running a degrader's units of work: in-process, in worker processes, or on Ray.

Phase 1 of a fit is split into units of work (see :mod:`s3rr_gym.phase1.serialize`; the
driver :func:`s3rr_gym.phase1.degradation.run_degradation` hands them to an executor): the
degrader's shared step ``prepare()`` when it has one (``noise``: its single AIRL run),
then one unit per level. Every unit gets plain inputs (the degrader, the demos, the
env id and kwargs, the configs, the seed, the level's spec and the packed output of
``prepare``) and returns its output packed as plain data. The parent rebuilds the
outputs **in level order**, so the dataset order never depends on which level
finished first, and every unit seeds the global RNGs from the fit's seed and its own
index before it runs, so nothing depends on execution order or on the caller's RNG
state. Each unit runs with ``torch_threads`` torch threads (default 1) whatever the
executor; with the same seed, ``n_jobs=1``, ``n_jobs=N`` and Ray give the same result.

Executors:

* ``"serial"`` (default for ``n_jobs=1``): one unit after the other, in this process.
* ``"process"`` (default for ``n_jobs > 1``): a ``ProcessPoolExecutor`` with the
  ``spawn`` start method. Spawned workers import the main module of your program, so
  a script that calls ``fit(..., n_jobs > 1)`` must do so under
  ``if __name__ == "__main__":`` (a fit started while a worker imports the script is
  refused with :class:`~s3rr_gym.errors.ParallelExecutionError`). Custom degraders
  and custom Gymnasium envs must be importable in the workers: define them in a
  module, not in a notebook, and register envs in that module (or use Gymnasium's
  ``"my_module:MyEnv-v0"`` ids). A worker ends by itself within a moment when the
  fit's process dies (e.g. ``kill -9``), even in the middle of a level.
* ``"ray"`` (``pip install 's3rr-gym[ray]'``): each unit is a Ray task
  (``num_cpus=torch_threads``), scheduled by Ray on a local Ray (started and shut down
  by the fit when none is running) or on the cluster at ``ray_address``. The cluster's
  workers need ``s3rr-gym`` installed. Progress lines of the tasks come back through
  Ray's log forwarding.

Progress: the parent reports ``<degrader>: levels`` done / total, and forwards the
running units' own progress (AIRL rounds) labelled ``level i/n: ...``, also from
worker processes (through a queue).
"""

from __future__ import annotations

import abc
import dataclasses
import multiprocessing
import os
import queue as queue_module
import random
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch as th
from imitation.data.types import Trajectory

from s3rr_gym._util import ProgressFn, preserved_global_rng, torch_threads
from s3rr_gym.errors import ConfigError, MissingDependencyError, ParallelExecutionError
from s3rr_gym.phase1.levels import DegradationContext, LevelResult, LevelSpec, LevelWork
from s3rr_gym.phase1.serialize import Packed, pack, unpack

#: Salts of the global-RNG seed of each kind of unit (distinct from the degraders' own salts).
_GLOBAL_SEED_SALT = {"prepare": 7_919, "level": 7_907}

EXECUTORS = ("serial", "process", "ray")


@dataclass(frozen=True)
class UnitTask:
    """One unit of work: the shared step or one level.

    Attributes:
        key: ``"prepare"`` or ``"level-007"`` (the checkpoint folder name).
        kind: ``"prepare"`` or ``"level"``.
        index: the level's position in ``levels()`` (0 for ``prepare``).
        label: a readable name for progress and errors.
        spec: the level's spec (``None`` for ``prepare``).
    """

    key: str
    kind: str
    index: int
    label: str
    spec: Optional[LevelSpec] = None


@dataclass(frozen=True)
class Job:
    """What every unit of one fit shares (plain and picklable).

    ``ctx`` carries no progress callable; ``shared`` is the packed ``prepare()`` output.
    """

    degrader: LevelWork
    demos: Tuple[Trajectory, ...]
    ctx: DegradationContext
    shared: Optional[Packed]
    torch_threads: Optional[int]


def _seed_globals(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    th.manual_seed(seed)


def run_unit(job: Job, task: UnitTask, progress: Optional[ProgressFn] = None) -> Packed:
    """Run one unit and return its packed output (the same code in every executor)."""
    started = time.perf_counter()
    with torch_threads(job.torch_threads), preserved_global_rng():
        shared = unpack(job.shared) if job.shared is not None else None
        _seed_globals(job.ctx.level_seed(task.index, salt=_GLOBAL_SEED_SALT[task.kind]))
        ctx = dataclasses.replace(job.ctx, progress=progress)
        if task.kind == "prepare":
            out = job.degrader.prepare(list(job.demos), ctx)
        else:
            out = job.degrader.run_level(task.spec, list(job.demos), ctx, shared)
            if not isinstance(out, LevelResult):
                raise ConfigError(
                    f"{type(job.degrader).__name__}.run_level must return a LevelResult, got "
                    f"{type(out).__name__} for {task.label}"
                )
            subs = out.sublevels
            bad = (not isinstance(subs, tuple) or
                   any(not isinstance(r, LevelResult) or not isinstance(r.spec, LevelSpec) or r.sublevels for r in subs))
            if bad:
                raise ConfigError(
                    f"{type(job.degrader).__name__}.run_level returned sublevels that are not a tuple of "
                    f"LevelResult with a LevelSpec and no sublevels of their own for {task.label}: {subs!r:.80}"
                )
        packed = pack(out, what=f"{task.label} output")
    return dataclasses.replace(packed, tree={"output": packed.tree, "wall_s": time.perf_counter() - started})


def _add_note(exc: BaseException, note: str) -> None:
    if hasattr(exc, "add_note"):  # Python >= 3.11
        exc.add_note(note)


# --------------------------------------------------------------------------------------
# Executors.

OnResult = Callable[[UnitTask, Packed], None]
OnProgress = Callable[[UnitTask, str, int, int], None]


class Executor(abc.ABC):
    """Runs units of work; a context manager that holds its workers while open."""

    name: str = ""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    @abc.abstractmethod
    def map(self, job: Job, tasks: Sequence[UnitTask], on_result: OnResult, on_progress: OnProgress) -> None:
        """Run ``tasks``, calling ``on_result`` in this process as each one finishes.

        When a unit fails, units not yet started are cancelled, running ones are
        waited for (their results still reach ``on_result``, e.g. a checkpoint), and
        the first error is raised.
        """

    def describe(self) -> Dict[str, Any]:
        """Plain settings for the diagnostics."""
        return {"executor": self.name}


class SerialExecutor(Executor):
    """One unit after the other, in this process.

    Example:
        >>> SerialExecutor(torch_threads=1).describe()
        {'executor': 'serial', 'n_jobs': 1, 'torch_threads': 1}
    """

    name = "serial"

    def __init__(self, *, torch_threads: Optional[int] = 1):
        self.torch_threads = torch_threads

    def map(self, job: Job, tasks: Sequence[UnitTask], on_result: OnResult, on_progress: OnProgress) -> None:
        for task in tasks:
            packed = run_unit(job, task, lambda label, d, t, task=task: on_progress(task, label, d, t))
            on_result(task, packed)

    def describe(self) -> Dict[str, Any]:
        return {"executor": self.name, "n_jobs": 1, "torch_threads": self.torch_threads}


_WORKER_QUEUE: Any = None


#: Exit status of a worker that ends because its parent died (EX_SOFTWARE).
PARENT_DIED_EXIT_CODE = 70


def _exit_when_parent_dies() -> None:
    """End this worker as soon as the process that started it is gone.

    A worker busy with a level only notices a dead parent when it next talks to the
    pool, i.e. after the level (minutes of AIRL), so a killed fit would leave its
    workers computing for nothing. ``multiprocessing.parent_process()`` holds a
    sentinel (on POSIX the read end of a pipe the parent keeps open, on Windows the
    parent's process handle) that becomes ready when the parent exits; a daemon thread
    waits on it and ends the process at once (``os._exit``: nothing of a half-done
    level is worth flushing; finished levels are already in the checkpoint).
    """
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        parent.join()
        os._exit(PARENT_DIED_EXIT_CODE)

    threading.Thread(target=watch, name="s3rr-gym-parent-watch", daemon=True).start()


def _worker_init(progress_queue: Any, torch_threads: Optional[int]) -> None:
    global _WORKER_QUEUE
    _exit_when_parent_dies()
    _WORKER_QUEUE = progress_queue
    if torch_threads is not None:
        th.set_num_threads(int(torch_threads))


def _worker_progress(key: str, label: str, done: int, total: int) -> None:
    if _WORKER_QUEUE is not None:
        _WORKER_QUEUE.put((key, label, int(done), int(total)))


def _worker_ready() -> int:
    return os.getpid()


def _worker_run(job: Job, task: UnitTask) -> Packed:
    return run_unit(job, task, lambda label, d, t: _worker_progress(task.key, label, d, t))


def _started_while_importing_main() -> bool:
    """True while a ``spawn`` worker imports the main script (its bootstrapping phase).

    ``multiprocessing`` itself refuses to start processes then, with a generic
    RuntimeError; it tells that phase by ``current_process()._inheriting``, which has
    no public equivalent, so it is read here (read only) to give a clearer message.
    """
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


_GUARD_HELP = (
    "Worker processes are started with 'spawn': each one imports the main script, so a "
    "script that calls fit(..., n_jobs > 1) must do so under `if __name__ == \"__main__\":`. "
    "Custom degraders and envs must be importable (defined in a module, not in a notebook)."
)


def _refuse_while_importing_main() -> None:
    if _started_while_importing_main():
        raise ParallelExecutionError(
            "a parallel fit was set up inside a worker process while it imported the main "
            "script: the script starts the fit at import time. " + _GUARD_HELP
        )


class ProcessExecutor(Executor):
    """Levels in parallel worker processes (``ProcessPoolExecutor``, ``spawn``).

    Args:
        n_jobs: worker processes (``-1``: one per available core).
        torch_threads: torch threads per unit (``None``: torch's default, which
            oversubscribes the cores when several workers run).

    Example:
        >>> ProcessExecutor(n_jobs=2).describe()["n_jobs"]
        2
    """

    name = "process"

    def __init__(self, n_jobs: int = 2, *, torch_threads: Optional[int] = 1):
        _refuse_while_importing_main()
        self.n_jobs = _resolve_n_jobs(n_jobs)
        self.torch_threads = torch_threads
        self._pool: Optional[ProcessPoolExecutor] = None
        self._queue: Any = None

    def __enter__(self) -> "ProcessExecutor":
        _refuse_while_importing_main()
        return self

    def _ensure_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            context = multiprocessing.get_context("spawn")
            self._queue = context.Queue()
            self._pool = ProcessPoolExecutor(
                max_workers=self.n_jobs, mp_context=context,
                initializer=_worker_init, initargs=(self._queue, self.torch_threads),
            )
            # Workers are spawned on demand; start them all now so their imports overlap
            # with the first unit (e.g. a shared AIRL run) instead of following it.
            for _ in range(self.n_jobs):
                self._pool.submit(_worker_ready)
        return self._pool

    def _drain(self, by_key: Mapping[str, UnitTask], on_progress: OnProgress) -> None:
        while True:
            try:
                key, label, done, total = self._queue.get_nowait()
            except queue_module.Empty:
                return
            if key in by_key:
                on_progress(by_key[key], label, done, total)

    def map(self, job: Job, tasks: Sequence[UnitTask], on_result: OnResult, on_progress: OnProgress) -> None:
        if not tasks:
            return
        pool = self._ensure_pool()
        by_key = {t.key: t for t in tasks}
        futures = {}
        for task in tasks:
            futures[pool.submit(_worker_run, job, task)] = task
        pending = set(futures)
        first_error: Optional[BaseException] = None
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                self._drain(by_key, on_progress)
                for fut in sorted(done, key=lambda f: futures[f].index):
                    task = futures[fut]
                    if fut.cancelled():
                        continue
                    try:
                        packed = fut.result()
                    except BrokenProcessPool as exc:
                        raise ParallelExecutionError(
                            f"a worker process died while running {task.label} ({exc}). "
                            + _GUARD_HELP
                            + " Otherwise the worker may have run out of memory or been killed."
                        ) from exc
                    except Exception as exc:
                        if first_error is None:
                            _add_note(exc, f"raised by {task.label} in a worker process")
                            first_error = exc
                            for other in pending:
                                other.cancel()  # not yet started ones; running ones finish
                        continue
                    on_result(task, packed)
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
        finally:
            if self._queue is not None:
                self._drain(by_key, on_progress)
        if first_error is not None:
            raise first_error

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._queue is not None:
            self._queue.close()
            self._queue.join_thread()
            self._queue = None

    def describe(self) -> Dict[str, Any]:
        return {"executor": self.name, "n_jobs": self.n_jobs, "torch_threads": self.torch_threads, "start_method": "spawn"}


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise MissingDependencyError(
            "executor='ray' needs Ray, which is not installed; install the extra with "
            "`pip install 's3rr-gym[ray]'` (or `pip install 'ray>=2.9'`)"
        ) from exc
    return ray


class _LinePrinter:
    """Plain progress lines on stderr (every 10 % of a label), for Ray tasks."""

    def __init__(self, prefix: str):
        self.prefix = prefix
        self._step: Dict[str, int] = {}

    def __call__(self, label: str, done: int, total: int) -> None:
        total = max(int(total), 1)
        step = 10 * int(done) // total
        if step == self._step.get(label) and done < total:
            return
        self._step[label] = step
        sys.stderr.write(f"{self.prefix}{label}: {done}/{total} ({100 * int(done) // total}%)\n")
        sys.stderr.flush()


def _ray_run_unit(job: Job, task: UnitTask) -> Packed:
    return run_unit(job, task, _LinePrinter(f"[{task.label}] "))


class RayExecutor(Executor):
    """Each unit a Ray task; Ray schedules them (``num_cpus=torch_threads`` each).

    Uses the Ray the process is already connected to; otherwise ``ray.init(address)``
    (``None``: a new local Ray, or the cluster in ``RAY_ADDRESS``; ``"auto"``: the
    running local cluster; ``"ray://host:10001"``: Ray Client), and a Ray started here
    is shut down when the fit ends. Every level is submitted at once.

    Args:
        address: passed to ``ray.init`` when Ray is not initialised yet.
        torch_threads: torch threads (and Ray CPUs) per unit.
        init_kwargs: more ``ray.init`` arguments (e.g. ``num_cpus``, ``runtime_env``).

    Raises:
        MissingDependencyError: Ray is not installed (``pip install 's3rr-gym[ray]'``).

    Example:
        >>> S3RRRewardLearner(executor="ray", ray_address="auto").fit(demos, "HalfCheetah-v4")  # doctest: +SKIP
    """

    name = "ray"

    def __init__(
        self,
        address: Optional[str] = None,
        *,
        torch_threads: Optional[int] = 1,
        init_kwargs: Optional[Mapping[str, Any]] = None,
    ):
        _import_ray()
        self.address = address
        self.torch_threads = torch_threads
        self.init_kwargs = dict(init_kwargs or {})
        self._started = False

    def __enter__(self) -> "RayExecutor":
        ray = _import_ray()
        if not ray.is_initialized():
            ray.init(address=self.address, **self.init_kwargs)
            self._started = True
        return self

    def map(self, job: Job, tasks: Sequence[UnitTask], on_result: OnResult, on_progress: OnProgress) -> None:
        if not tasks:
            return
        ray = _import_ray()
        remote = ray.remote(num_cpus=self.torch_threads or 1)(_ray_run_unit)
        job_ref = ray.put(job)
        refs = {remote.remote(job_ref, task): task for task in tasks}
        first_error: Optional[BaseException] = None
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                task = refs.pop(ref)
                try:
                    packed = ray.get(ref)
                except Exception as exc:
                    if first_error is None:
                        _add_note(exc, f"raised by {task.label} in a Ray task")
                        first_error = exc
                        for other in refs:
                            ray.cancel(other)
                    continue
                on_result(task, packed)
        if first_error is not None:
            raise first_error

    def __exit__(self, *exc: object) -> None:
        if self._started:
            _import_ray().shutdown()
            self._started = False

    def describe(self) -> Dict[str, Any]:
        return {"executor": self.name, "address": self.address, "torch_threads": self.torch_threads}


def _available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _resolve_n_jobs(n_jobs: Any) -> int:
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or (n_jobs < 1 and n_jobs != -1):
        raise ConfigError(f"n_jobs must be a positive int or -1 (one per core), got {n_jobs!r}")
    return _available_cores() if n_jobs == -1 else int(n_jobs)


def make_executor(
    executor: Union[str, Executor, None] = None,
    *,
    n_jobs: int = 1,
    torch_threads: Optional[int] = 1,
    ray_address: Optional[str] = None,
) -> Executor:
    """The executor for a learner's options.

    Args:
        executor: ``"serial"``, ``"process"``, ``"ray"``, an :class:`Executor`, or
            ``None`` (``"process"`` when ``n_jobs != 1``, else ``"serial"``).
        n_jobs: worker processes of ``"process"`` (``-1``: one per core).
        torch_threads: torch threads of each unit (``None``: torch's default).
        ray_address: the Ray cluster of ``"ray"``.

    Raises:
        ConfigError: an unknown executor or inconsistent options.
        MissingDependencyError: ``"ray"`` without Ray installed.

    Example:
        >>> make_executor(n_jobs=2).name
        'process'
    """
    n = _resolve_n_jobs(n_jobs)
    if torch_threads is not None and (
        isinstance(torch_threads, bool) or not isinstance(torch_threads, (int, np.integer)) or torch_threads < 1
    ):
        raise ConfigError(f"torch_threads must be a positive int or None, got {torch_threads!r}")
    if isinstance(executor, Executor):
        return executor
    if executor is None:
        executor = "process" if n_jobs != 1 else "serial"
    if executor not in EXECUTORS:
        raise ConfigError(f"executor must be one of {', '.join(map(repr, EXECUTORS))} or an Executor, got {executor!r}")
    if ray_address is not None and executor != "ray":
        raise ConfigError(f"ray_address={ray_address!r} needs executor='ray', got executor={executor!r}")
    if executor == "serial":
        if n_jobs != 1:
            raise ConfigError(f"executor='serial' runs one level at a time; n_jobs={n_jobs!r} needs executor='process'")
        return SerialExecutor(torch_threads=torch_threads)
    if executor == "process":
        return ProcessExecutor(n, torch_threads=torch_threads)
    return RayExecutor(ray_address, torch_threads=torch_threads)
