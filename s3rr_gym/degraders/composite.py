"""A composite degrader: several degraders whose level datasets are pooled.

The S3RR paper concludes that no single degradation fits every domain; a composite
lets one fit learn from several at once. Each trajectory keeps its own η and its
source (the child degrader that made it); one reference reward scores them all, so
their returns are comparable. Children whose shared step is the same (the fine-tuned
S3RR degraders and ``noise`` all start from one base AIRL run) train it once, so
``CompositeDegrader(["weight_sparsity", "noise"])`` costs weight_sparsity's AIRL runs
plus noise's rollouts.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

from imitation.data.types import Trajectory

from s3rr_gym.degraders.base import DegradationContext, DegradationOutput, Degrader, LevelResult, LevelSpec
from s3rr_gym.degraders.multi_run import ReferenceFn, pick_reference
from s3rr_gym.degraders.registry import resolve
from s3rr_gym.errors import ConfigError, UnknownDegraderError
from s3rr_gym.phase1.airl import ReferenceReward

CompositeReference = Union[int, ReferenceReward, ReferenceFn]
"""The index of the child whose reference reward scores everything, a fixed
:class:`~s3rr_gym.phase1.airl.ReferenceReward`, or ``fn(level_results) -> ReferenceReward``."""


class CompositeDegrader(Degrader):
    """Pools the levels of several degraders into one degradation dataset.

    The composite's levels are its children's levels, in order; each level's
    :class:`LevelSpec` keeps the child's η and wraps the child's params as
    ``{"child": i, "source": name, "spec": child_params}``, so a level is still a plain,
    JSON-able unit of work. Each level result's ``stats["source"]`` names the child
    (``"name"``, or ``"name[i]"`` when two children share a name).

    Args:
        degraders: the children: :class:`Degrader` instances or registered names.
        reference: which reward scores every trajectory: by default the first child's
            own reference reward (e.g. its η = 0 AIRL run's g(s)); an int picks another
            child; a :class:`~s3rr_gym.phase1.airl.ReferenceReward` or a callable
            ``fn(level_results)`` (all children's results) overrides it.

    Example:
        >>> comp = CompositeDegrader(["noise", "demo_reduction"])
        >>> comp.sources
        ('noise', 'demo_reduction')
    """

    name = "composite"
    description = "several degraders whose level datasets are pooled (each trajectory keeps its eta and source)"

    def __init__(self, degraders: Sequence[Union[str, Degrader]], *, reference: CompositeReference = 0):
        if isinstance(degraders, (str, Degrader)):
            raise ConfigError("CompositeDegrader takes a list of degraders, got a single one")
        children: List[Degrader] = []
        for d in degraders:
            if isinstance(d, (list, tuple)):
                raise UnknownDegraderError("nested lists of degraders are not supported; flatten the list")
            children.append(resolve(d))
        if not children:
            raise ConfigError("CompositeDegrader needs at least one degrader")
        self._children: Tuple[Degrader, ...] = tuple(children)
        names = [c.name or type(c).__name__ for c in children]
        self._sources = tuple(n if names.count(n) == 1 else f"{n}[{i}]" for i, n in enumerate(names))
        if isinstance(reference, bool) or not (
            isinstance(reference, (int, ReferenceReward)) or callable(reference)
        ):
            raise ConfigError(
                f"reference must be a child index, a ReferenceReward or a callable, got {reference!r}"
            )
        if isinstance(reference, int) and not 0 <= reference < len(children):
            raise ConfigError(
                f"reference={reference} is not a child index; valid: 0..{len(children) - 1}"
            )
        self._reference = reference

    @property
    def children(self) -> Tuple[Degrader, ...]:
        """The child degraders, in order."""
        return self._children

    @property
    def sources(self) -> Tuple[str, ...]:
        """The source label of each child's trajectories."""
        return self._sources

    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        return [
            LevelSpec(eta=s.eta, params={"child": i, "source": self._sources[i], "spec": dict(s.params)})
            for i, child in enumerate(self._children)
            for s in child.levels(demos)
        ]

    def prepare(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> Tuple[Any, ...]:
        """Each child's shared step, a step two children share (the same
        :meth:`~s3rr_gym.degraders.base.Degrader.shared_step_key`, e.g. the fine-tuned S3RR
        degraders' base run and noise's run) computed once."""
        done: Dict[str, Any] = {}
        out = []
        for child in self._children:
            key = child.shared_step_key() if child.has_shared_step else None
            if key is not None and key in done:
                out.append(done[key])
                continue
            value = child.prepare(demos, ctx)
            if key is not None:
                done[key] = value
            out.append(value)
        return tuple(out)

    def airl_cost(self, demos: Sequence[Trajectory], ctx: DegradationContext) -> Optional[float]:
        costs = [child.airl_cost(demos, ctx) for child in self._children]
        if any(c is None for c in costs):
            return None
        keys = [c.shared_step_key() for c in self._children if c.has_shared_step and c.shared_step_key()]
        shared_once = len(keys) - len(set(keys))  # a base AIRL run trained once, not per child
        return float(sum(costs)) - float(shared_once)

    def _child_spec(self, spec: LevelSpec) -> Tuple[int, LevelSpec]:
        i = int(spec.params["child"])
        if not 0 <= i < len(self._children):
            raise ConfigError(f"level {spec} names child {i}, but the composite has {len(self._children)}")
        return i, LevelSpec(eta=spec.eta, params=dict(spec.params["spec"]))

    def run_level(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, shared: Any
    ) -> LevelResult:
        i, child_spec = self._child_spec(spec)
        result = self._children[i].run_level(child_spec, demos, ctx, shared[i])
        source = self._sources[i]
        subs = tuple(dataclasses.replace(r, stats={**dict(r.stats or {}), "source": source}) for r in result.sublevels)
        return dataclasses.replace(result, spec=spec, stats={**dict(result.stats or {}), "source": source},
                                   sublevels=subs)

    def reference_reward(
        self, results: Sequence[LevelResult], shared: Any
    ) -> Tuple[ReferenceReward, str]:
        def child_reference() -> Tuple[ReferenceReward, str]:
            i = int(self._reference)
            own = []
            for r in results:
                j, child_spec = self._child_spec(r.spec)
                if j == i:
                    own.append(dataclasses.replace(r, spec=child_spec))
            ref, source = self._children[i].reference_reward(own, shared[i])
            return ref, f"{self._sources[i]}: {source}"

        if isinstance(self._reference, int):
            return child_reference()
        return pick_reference(self._reference, results, child_reference)

    def order_levels(
        self, levels: Sequence[LevelResult], reference: ReferenceReward,
        means: Optional[Sequence[float]] = None,
    ) -> Tuple[Tuple[LevelResult, ...], Dict[str, Any]]:
        """Each child orders its own levels (e.g. a crossed S3RR child's ``cross_order``),
        scored by the composite's one reference reward over all its levels; the record is
        per child source. A composite nested in another keeps its children's η (the
        outer one renames their sources)."""
        by_source = {source: child for child, source in zip(self._children, self._sources)}
        levels = tuple(levels)
        # scored once over every level, as the pooled dataset pads early-ended episodes
        all_means = DegradationOutput(levels, reference, "").reference_return_means()
        groups: List[Tuple[Any, List[LevelResult], List[float]]] = []  # runs of one child's levels, in order
        for lv, m in zip(levels, all_means):
            src = (lv.stats or {}).get("source")
            if groups and groups[-1][0] == src:
                groups[-1][1].append(lv)
                groups[-1][2].append(m)
            else:
                groups.append((src, [lv], [m]))
        out: List[LevelResult] = []
        info: Dict[str, Any] = {}
        for src, group, means in groups:
            child = by_source.get(src)
            if child is None:
                out.extend(group)
                continue
            ordered, rec = child.order_levels(group, reference, means)  # may leave some out ("own")
            out.extend(ordered)
            if rec:
                info[src] = rec
        return tuple(out), info

    def config(self) -> Dict[str, Any]:
        return self._config(lambda c: c.config())

    def fingerprint_config(self) -> Dict[str, Any]:
        return self._config(lambda c: c.fingerprint_config())

    def _config(self, child_config: Any) -> Dict[str, Any]:
        ref = self._reference if isinstance(self._reference, int) else f"custom ({type(self._reference).__name__})"
        return {
            "children": [
                {"name": c.name, "source": s, "config": child_config(c)} for c, s in zip(self._children, self._sources)
            ],
            "reference": ref,
        }
