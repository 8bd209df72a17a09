"""S3RR's reduction of demonstrations: one AIRL run per level on fewer demos."""

from __future__ import annotations

from typing import Any, Dict, List, Sequence, Tuple

import numpy as np
from imitation.data.types import Trajectory

from s3rr_gym.degraders.base import DegradationContext, LevelSpec
from s3rr_gym.degraders.multi_run import MultiRunDegrader, ReferenceOption
from s3rr_gym.errors import ConfigError

#: The paper's schedule: 1, 3, 6, 10 demos → η = 1.0, 0.78, 0.44, 0.0.
DEFAULT_DEMO_COUNTS = (1, 3, 6, 10)


class DemoReductionDegrader(MultiRunDegrader):
    """One AIRL run per level, each on a subset of the demos.

    A level trained on n demos has η = (N − n) / (N − 1), N the largest count of the
    schedule (the paper: 1, 3, 6, 10 demos → η = 1.0, 0.78, 0.44, 0.0). The subsets are
    nested (the first n demos of one random permutation), so a smaller subset never
    holds a demo a larger one lacks; the permutation depends only on ``subset_seed``
    and the number of demos, and each level's demo indices are recorded in its
    :class:`LevelSpec` (``params["demo_indices"]``). With more demos than N, the
    η = 0 level uses N of them; pass a schedule ending at ``len(demos)`` to use all.

    Args:
        counts: the demo counts of the levels (distinct positive ints, at least two).
        subset_seed: seeds the permutation that picks the subsets.
        reference: which reward scores all levels (default: the η = 0 run's g(s);
            see :class:`~s3rr_gym.degraders.multi_run.MultiRunDegrader`).

    Raises:
        ConfigError: a bad schedule, or (from :meth:`levels`) fewer demos than the
            schedule needs.

    Example:
        >>> deg = DemoReductionDegrader(counts=(1, 2, 4))
        >>> [(s.params["n_demos"], round(s.eta, 2)) for s in deg.levels([None] * 4)]
        [(4, 0.0), (2, 0.67), (1, 1.0)]
    """

    name = "demo_reduction"
    description = "S3RR: one AIRL run per level on 1, 3, 6, 10 demos (eta = (N - n) / (N - 1))"

    def __init__(
        self,
        *,
        counts: Sequence[int] = DEFAULT_DEMO_COUNTS,
        subset_seed: int = 0,
        reference: ReferenceOption = "lowest_eta",
    ):
        super().__init__(reference=reference)
        try:
            values = tuple(counts)
        except TypeError as exc:
            raise ConfigError(f"counts must be a sequence of positive ints, got {counts!r}") from exc
        if not values or any(not isinstance(c, (int, np.integer)) or isinstance(c, bool) or c < 1 for c in values):
            raise ConfigError(f"counts must be positive ints, got {counts!r}")
        values = tuple(int(c) for c in values)
        if len(values) < 2 or len(set(values)) != len(values):
            raise ConfigError(f"counts must hold at least 2 distinct demo counts, got {counts!r}")
        if not isinstance(subset_seed, (int, np.integer)) or isinstance(subset_seed, bool):
            raise ConfigError(f"subset_seed must be an int, got {subset_seed!r}")
        self._counts = tuple(sorted(values, reverse=True))
        self._subset_seed = int(subset_seed)

    @property
    def counts(self) -> Tuple[int, ...]:
        """The demo counts, largest (η = 0) first."""
        return self._counts

    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        n_given = len(demos)
        top = self._counts[0]
        if n_given < top:
            raise ConfigError(
                f"demo_reduction's schedule {sorted(self._counts)} needs {top} demos but "
                f"{n_given} were given; pass more demos or a schedule with at most "
                f"{n_given} demos, e.g. DemoReductionDegrader(counts=...)"
            )
        perm = np.random.default_rng(self._subset_seed).permutation(n_given)
        return [
            LevelSpec(
                eta=(top - c) / (top - 1),
                params={"index": i, "n_demos": c, "demo_indices": sorted(int(j) for j in perm[:c])},
            )
            for i, c in enumerate(self._counts)
        ]

    def level_airl(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext
    ) -> Tuple[Sequence[Trajectory], Dict[str, Any]]:
        indices = [int(j) for j in spec.params["demo_indices"]]
        if any(j < 0 or j >= len(demos) for j in indices):
            raise ConfigError(
                f"level eta={spec.eta:g} uses demo indices {indices}, but only {len(demos)} demos were given"
            )
        return [demos[j] for j in indices], {}

    def config(self) -> Dict[str, Any]:
        return {"counts": sorted(self._counts), "subset_seed": self._subset_seed, **self._reference_config()}
