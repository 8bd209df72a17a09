"""The phase-1 driver: a degrader's units of work, run on an executor, checkpointed.

:func:`run_degradation` is what :meth:`s3rr_gym.degraders.Degrader.degrade` runs:

1. the degrader's levels (:meth:`~s3rr_gym.phase1.levels.LevelWork.levels`);
2. when it has one, its shared step (``prepare()``, e.g. the single AIRL run of
   ``noise``) as a unit of its own, reused from the checkpoint when stored there;
3. every level not in the checkpoint, as units on the executor
   (:mod:`s3rr_gym.phase1.executors`); each finished unit is written to the
   checkpoint (:mod:`s3rr_gym.phase1.checkpoint`) as soon as it arrives;
4. the outputs unpacked **in level order** (:mod:`s3rr_gym.phase1.serialize`) and the
   degrader's reference reward picked;
5. the degrader's ``order_levels(levels, reference)`` (when it has one): the η phases 2-3
   see, which may hand the η out again or leave sublevels out (the S3RR degraders'
   ``cross_order``), recorded in ``run_info["level_order"]``; all into a
   :class:`~s3rr_gym.phase1.levels.DegradationOutput`.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Dict, List, Mapping, MutableMapping, Optional, Sequence, Union

from imitation.data.types import Trajectory

from s3rr_gym._util import ProgressFn, preserved_global_rng
from s3rr_gym.errors import ArtifactError, ConfigError
from s3rr_gym.phase1.airl import AIRLRun
from s3rr_gym.phase1.checkpoint import Checkpoint, fit_arguments
from s3rr_gym.phase1.executors import Executor, Job, SerialExecutor, UnitTask
from s3rr_gym.phase1.levels import (
    DegradationContext,
    DegradationOutput,
    LevelResult,
    LevelSpec,
    LevelWork,
    flatten_levels,
)
from s3rr_gym.phase1.serialize import Packed, unpack


def run_degradation(
    degrader: LevelWork,
    demos: Sequence[Trajectory],
    ctx: DegradationContext,
    *,
    executor: Optional[Executor] = None,
    checkpoint_dir: Union[str, os.PathLike, None] = None,
    shared_cache: Optional[MutableMapping[str, Packed]] = None,
) -> DegradationOutput:
    """Phase 1 as units of work: ``prepare()`` (if the degrader has one), then every
    level, on ``executor``, reusing and writing ``checkpoint_dir`` when given.

    ``shared_cache`` lets several degraders of one fit share a shared step: a degrader
    whose ``shared_step_key()`` names one (e.g. ``"airl:all-demos"``, the base AIRL run
    that noise and the fine-tune procedure both train) takes it from the cache when an
    earlier degrader of the same demos and context put it there (``degrader="auto"``
    passes one cache to all its candidates); ``run_info["shared_from_cache"]`` says so.

    Returns:
        A :class:`~s3rr_gym.phase1.levels.DegradationOutput` whose levels are in
        ``levels()`` order, each level's sublevels right after it
        (:func:`~s3rr_gym.phase1.levels.flatten_levels`), at the η the degrader's
        ``order_levels`` gave them (some sublevels may be left out); its ``run_info``
        says which units ran and which were reused, and ``level_order`` what
        ``order_levels`` did.

    Raises:
        CheckpointMismatchError: ``checkpoint_dir`` belongs to other arguments.
        SerializationError: a unit returned something that cannot be made plain.
        ParallelExecutionError: a worker process died or was misused.
    """
    executor = executor or SerialExecutor()
    demos = tuple(demos)
    name = degrader.name or type(degrader).__name__
    specs = check_level_specs(degrader.levels(list(demos)), name)
    n = len(specs)
    progress: Optional[ProgressFn] = ctx.progress
    checkpoint = Checkpoint(checkpoint_dir, fit_arguments(degrader, demos, ctx, specs)) if checkpoint_dir else None
    plain_ctx = dataclasses.replace(ctx, progress=None)
    ran: List[str] = []
    reused: List[str] = []
    wall: Dict[str, float] = {}

    def report(task: UnitTask, label: str, done: int, total: int) -> None:
        if progress is not None:
            prefix = "shared step" if task.kind == "prepare" else f"level {task.index + 1}/{n}"
            progress(f"{prefix}: {label}", done, total)

    def stored(key: str) -> Optional[Packed]:
        packed = checkpoint.load(key) if checkpoint is not None else None
        if packed is not None:
            reused.append(key)
            wall[key] = float(packed.tree.get("wall_s", float("nan")))
        return packed

    def finished(task: UnitTask, packed: Packed) -> None:
        if task.kind == "level":  # before it is checkpointed: a relabelled level is never stored
            node = packed.tree.get("output") if isinstance(packed.tree, dict) else None
            spec = node.get("spec") if isinstance(node, dict) and node.get("$type") == "level_result" else None
            if not isinstance(spec, dict) or spec.get("eta") != task.spec.eta:
                check_level_result(unpack(_inner(packed)), task.spec, task.index, f"degrader {name!r}'s run_level")
        if checkpoint is not None:
            checkpoint.save(task.key, packed, {"label": task.label, "wall_s": packed.tree.get("wall_s")})
        ran.append(task.key)
        wall[task.key] = float(packed.tree.get("wall_s", float("nan")))

    threads = getattr(executor, "torch_threads", 1)
    shared_packed: Optional[Packed] = None
    levels_packed: Dict[int, Packed] = {}
    key_fn = getattr(degrader, "shared_step_key", None)
    cache_key = key_fn() if (shared_cache is not None and degrader.has_shared_step and key_fn is not None) else None
    from_cache = False
    with executor:
        if degrader.has_shared_step:
            prep = UnitTask("prepare", "prepare", 0, f"{name} shared step (prepare)")
            shared_packed = stored(prep.key)
            if shared_packed is None and cache_key is not None and cache_key in shared_cache:
                shared_packed = shared_cache[cache_key]
                from_cache = True
                if checkpoint is not None:
                    checkpoint.save(prep.key, shared_packed, {"label": prep.label, "wall_s": 0.0})
            if shared_packed is None:
                box: List[Packed] = []

                def got_shared(task: UnitTask, packed: Packed) -> None:
                    finished(task, packed)
                    box.append(packed)

                executor.map(Job(degrader, demos, plain_ctx, None, threads), [prep], got_shared, report)
                shared_packed = box[0]
            if cache_key is not None:
                shared_cache.setdefault(cache_key, shared_packed)
            if progress is not None:
                progress(f"{name}: shared step", 1, 1)
        shared_input = None if shared_packed is None else _inner(shared_packed)
        tasks = []
        for i, spec in enumerate(specs):
            task = UnitTask(f"level-{i:03d}", "level", i, f"{name} level {i + 1}/{n} (eta={spec.eta:g})", spec)
            packed = stored(task.key)
            if packed is None:
                tasks.append(task)
            else:
                levels_packed[i] = packed
        if progress is not None:
            progress(f"{name}: levels", len(levels_packed), n)

        def got_level(task: UnitTask, packed: Packed) -> None:
            finished(task, packed)
            levels_packed[task.index] = packed
            if progress is not None:
                progress(f"{name}: levels", len(levels_packed), n)

        job = Job(degrader, demos, plain_ctx, shared_input, threads)
        executor.map(job, tasks, got_level, report)

    with preserved_global_rng():
        shared = unpack(shared_input) if shared_input is not None else None
        results = [unpack(_inner(levels_packed[i])) for i in range(n)]
    for i, (spec, result) in enumerate(zip(specs, results)):
        key = f"level-{i:03d}"
        where = (f"the stored unit {checkpoint.unit_path(key)}" if key in reused and checkpoint is not None
                 else f"degrader {name!r}'s run_level")
        check_level_result(result, spec, i, where, ArtifactError if key in reused else ConfigError)
    levels = flatten_levels(results)
    check_distinct_etas(levels, name)
    ref, source = degrader.reference_reward(results, shared)
    order = getattr(degrader, "order_levels", None)  # a LevelWork without it keeps its levels' eta
    order_info: Dict[str, Any] = {}
    if order is not None:
        levels, order_info = order(levels, ref)
        levels = tuple(levels)
        check_distinct_etas(levels, name)
    shared_stats = dict(shared.stats) if isinstance(shared, AIRLRun) else {}
    run_info = {
        **executor.describe(),
        "units": (["prepare"] if shared_input is not None else []) + [f"level-{i:03d}" for i in range(n)],
        "ran": sorted(ran),
        "reused": sorted(reused),
        "unit_wall_s": dict(sorted(wall.items())),
        "checkpoint_dir": None if checkpoint is None else str(checkpoint.path),
        "shared_from_cache": from_cache,
    }
    if order_info:
        run_info["level_order"] = dict(order_info)
    return DegradationOutput(levels, ref, source, shared_stats, run_info=run_info)


def check_level_specs(specs: Any, name: str) -> List[LevelSpec]:
    """``levels()``'s answer as a list of :class:`LevelSpec` with distinct η (per child
    of a composite, whose ``params["child"]`` tells them apart).

    Raises:
        ConfigError: not a non-empty list of LevelSpec, or two levels with one η (the
            curve and the regression would merge them silently).
    """
    if isinstance(specs, (str, bytes)) or not isinstance(specs, (list, tuple)):
        raise ConfigError(f"degrader {name!r}: levels() must return a list of LevelSpec, got {type(specs).__name__}")
    specs = list(specs)
    bad = [i for i, s in enumerate(specs) if not isinstance(s, LevelSpec)]
    if not specs or bad:
        raise ConfigError(f"degrader {name!r}: levels() must return a non-empty list of LevelSpec"
                          + (f"; item {bad[0]} is a {type(specs[bad[0]]).__name__}" if bad else ", got none"))
    seen: Dict[Any, int] = {}
    for i, spec in enumerate(specs):
        # a composite's children may share an eta (their trajectories pool at it); within one
        # degrader two levels with one eta would be merged by the curve and the regression silently
        key = (spec.eta, repr(spec.params.get("child")) if isinstance(spec.params, dict) else None)
        if key in seen:
            raise ConfigError(f"degrader {name!r}: levels {seen[key]} and {i} have the same eta {spec.eta:g}; "
                              "each level needs its own eta")
        seen[key] = i
    return specs


def check_distinct_etas(levels: Sequence[LevelResult], name: str) -> None:
    """After the sublevels are listed beside their levels: no two levels of one source (a
    degrader, or one child of a composite) may share an η (to 9 decimals), or the curve and
    the regression would merge them silently.

    Raises:
        ConfigError: two such levels; the message names both.
    """
    seen: Dict[Any, str] = {}
    for lv in levels:
        src = (lv.stats or {}).get("source") if isinstance(lv.stats, Mapping) else None
        key = (round(lv.spec.eta, 9), src)
        what = f"eta={lv.spec.eta:g} (params {dict(lv.spec.params)})"
        if key in seen:
            raise ConfigError(f"degrader {name!r}: levels {seen[key]} and {what} have the same eta; "
                              "each level, sublevels included, needs its own eta")
        seen[key] = what


def check_level_result(result: Any, spec: LevelSpec, index: int, where: str, error: type = ConfigError) -> None:
    """A level's result must be a :class:`LevelResult` of its own spec (η and params).

    Raises:
        ConfigError: (or ``error``, :class:`ArtifactError` for a stored unit) another
            type, or a result relabelled with another η / params.
    """
    if not isinstance(result, LevelResult):
        raise error(f"{where} returned a {type(result).__name__} for level {index}, not a LevelResult")
    if not isinstance(result.spec, LevelSpec) or result.spec.eta != spec.eta or dict(result.spec.params) != dict(spec.params):
        got = getattr(result.spec, "eta", result.spec)
        raise error(f"{where}: level {index}'s result carries eta {got!r}, but its LevelSpec says "
                          f"eta={spec.eta:g} (params {dict(spec.params)}); return LevelResult(spec=spec, ...) "
                          "with the spec run_level was given")


def _inner(packed: Packed) -> Packed:
    """A unit's output without the wrapper ``run_unit`` adds (output + wall time)."""
    return dataclasses.replace(packed, tree=packed.tree["output"])
