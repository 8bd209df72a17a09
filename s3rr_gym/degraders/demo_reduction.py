"""S3RR's reduction of demonstrations: one AIRL run per level on fewer demos (whole
demos, the paper's schedule) or on fewer demo transitions."""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from imitation.data.types import Trajectory, TrajectoryWithRew

from s3rr_gym.degraders.base import DegradationContext, LevelSpec
from s3rr_gym.degraders.multi_run import MultiRunDegrader, ReferenceOption, distinct_positive_ints
from s3rr_gym.errors import ConfigError

#: The paper's schedule: 1, 3, 6, 10 demos → η = 1.0, 0.78, 0.44, 0.0.
DEFAULT_DEMO_COUNTS = (1, 3, 6, 10)
PAPER_DEMO_COUNTS = DEFAULT_DEMO_COUNTS
#: The default schedule: every demo transition, then these many (those below the
#: demos' total). Measured on HalfCheetah-v4 (the standard profile's demos, seed 0;
#: ``benchmarks/results/calibrate/halfcheetah_standard_demos.json``): whole demos do not degrade the fast AIRL round (the paper's 1, 3, 6, 10
#: demos return alike), a few dozen transitions do.
DEFAULT_TRANSITIONS = (300, 100, 30, 10)


def _prefix(traj: Trajectory, n: int) -> Trajectory:
    """The first ``n`` transitions of ``traj`` (not terminal unless it is ``traj`` whole)."""
    if n >= len(traj):
        return traj
    rews = getattr(traj, "rews", None)
    common = dict(obs=traj.obs[: n + 1], acts=traj.acts[:n], infos=None if traj.infos is None else traj.infos[:n],
                  terminal=False)
    if rews is not None:
        return TrajectoryWithRew(rews=rews[:n], **common)
    return Trajectory(**common)


class DemoReductionDegrader(MultiRunDegrader):
    """One AIRL run per level, each on a subset of the demos: fewer demo transitions
    (the default) or fewer whole demos (the paper's schedule, ``counts=(1, 3, 6, 10)``).

    By default the η = 0 level trains on every demo transition given, the others on
    :data:`DEFAULT_TRANSITIONS` transitions (those below the demos' total). With
    ``counts=``, a level trained on n demos has η = (N − n) / (N − 1), N the largest count of the
    schedule (the paper: 1, 3, 6, 10 demos → η = 1.0, 0.78, 0.44, 0.0). The subsets are
    nested (the first n demos of one random permutation), so a smaller subset never
    holds a demo a larger one lacks; the permutation depends only on ``subset_seed``
    and the number of demos, and each level's demo indices are recorded in its
    :class:`LevelSpec` (``params["demo_indices"]``). With more demos than N, the
    η = 0 level uses N of them; pass a schedule ending at ``len(demos)`` to use all.

    Counting *transitions* (the default, or ``transitions=`` for a schedule of your own):
    a level of n transitions trains on the first demos of the same permutation, whole while they
    fit, then the first transitions of the next one (so a level below one demo's length
    sees a prefix of one demo). η is log-spaced, η = (ln N − ln n) / (ln N − ln n_min),
    N the largest count: data efficiency goes with the log of the data. A strong AIRL
    round imitates from one demo as well as from ten (the standard profile: 587 vs 480
    true return on HalfCheetah-v4), so whole demos may not degrade at all; a few dozen
    transitions do.

    Args:
        counts: the demo counts of the levels (distinct positive ints, at least two),
            or None for a transition schedule.
        transitions: the transition counts of the levels (distinct positive ints, at
            least two), or None: every transition, then :data:`DEFAULT_TRANSITIONS`
            (unless ``counts`` is given).
        subset_seed: seeds the permutation that picks the subsets.
        reference, random_level, procedure, finetune_timesteps, cross_noise, cross_order: the settings every S3RR
            degrader shares,
            documented once in :class:`~s3rr_gym.degraders.multi_run.MultiRunDegrader`
            (defaults: g(s) of the η = 0 run scores every level, a uniform-random level at
            η = 1, levels that continue one base AIRL run under their degradation, and
            each level's policy also played ε-greedy at ε = 0.3, 0.55, 0.9 as sublevels,
            ``cross_noise=True``, placed by g where g agrees with their construction:
            ``cross_order="auto"``; ``cross_noise=False`` is the paper's levels alone).

    Raises:
        ConfigError: a bad schedule, both ``counts`` and ``transitions``, or (from
            :meth:`levels`) fewer demos or transitions than the schedule needs.

    Example:
        >>> deg = DemoReductionDegrader(counts=(1, 2, 4), random_level=False)
        >>> [(s.params["n_demos"], round(s.eta, 2)) for s in deg.levels([None] * 4)]
        [(4, 0.0), (2, 0.67), (1, 1.0)]
        >>> from imitation.data.types import Trajectory
        >>> demo = Trajectory(obs=np.zeros((1001, 3)), acts=np.zeros((1000, 1)), infos=None, terminal=False)
        >>> [s.params.get("transitions", "random") for s in DemoReductionDegrader().levels([demo] * 2)]
        [2000, 300, 100, 30, 10, 'random']
    """

    name = "demo_reduction"
    description = ("S3RR: fewer demo transitions (all, 300, 100, 30, 10), each level continuing one base AIRL "
                   "run, each also played epsilon-greedy at 3 epsilons (the paper's 1, 3, 6, 10 demos, a fresh run each: counts=..., "
                   "procedure='scratch', cross_noise=False)")

    def __init__(
        self,
        *,
        counts: Optional[Sequence[int]] = None,
        transitions: Optional[Sequence[int]] = None,
        subset_seed: int = 0,
        reference: ReferenceOption = "lowest_eta",
        random_level: bool = True,
        procedure: str = "finetune",
        finetune_timesteps: Optional[int] = None,
        cross_noise: Any = True,
        cross_order: str = "auto",
    ):
        super().__init__(reference=reference, random_level=random_level, procedure=procedure,
                         finetune_timesteps=finetune_timesteps, cross_noise=cross_noise,
                         cross_order=cross_order)
        if counts is not None and transitions is not None:
            raise ConfigError("give demo_reduction either counts (whole demos) or transitions, not both")
        self._default_transitions = counts is None and transitions is None
        self._counts = distinct_positive_ints("counts", DEFAULT_DEMO_COUNTS if counts is None else counts,
                                              "demo counts")
        if not isinstance(subset_seed, (int, np.integer)) or isinstance(subset_seed, bool):
            raise ConfigError(f"subset_seed must be an int, got {subset_seed!r}")
        self._subset_seed = int(subset_seed)
        self._transitions: Optional[Tuple[int, ...]] = (
            None if transitions is None else distinct_positive_ints("transitions", transitions, "counts"))

    @property
    def counts(self) -> Tuple[int, ...]:
        """The demo counts, largest (η = 0) first."""
        return self._counts

    @property
    def transitions(self) -> Optional[Tuple[int, ...]]:
        """The transition counts given, largest (η = 0) first; None for whole demos
        and for the default schedule (every transition, then :data:`DEFAULT_TRANSITIONS`)."""
        return self._transitions

    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        return self.with_random_level(self._schedule(demos))

    def _schedule(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        if self._default_transitions:
            total = sum(len(d) for d in demos)
            schedule = (total,) + tuple(n for n in DEFAULT_TRANSITIONS if n < total)
            if len(schedule) < 2:
                raise ConfigError(
                    f"demo_reduction's default schedule needs more than {DEFAULT_TRANSITIONS[-1]} demo "
                    f"transitions, but the {len(demos)} demos hold {total}; pass more demos or "
                    "DemoReductionDegrader(transitions=...)"
                )
            return self._transition_levels(demos, schedule)
        if self._transitions is not None:
            return self._transition_levels(demos, self._transitions)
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

    def _transition_levels(self, demos: Sequence[Trajectory], schedule: Tuple[int, ...]) -> List[LevelSpec]:
        lengths = [len(d) for d in demos]
        top, bottom = schedule[0], schedule[-1]
        if sum(lengths) < top:
            raise ConfigError(
                f"demo_reduction's transition schedule {sorted(schedule)} needs {top} demo transitions "
                f"but the {len(demos)} demos hold {sum(lengths)}; pass more demos or a schedule with at most "
                f"{sum(lengths)}, e.g. DemoReductionDegrader(transitions=...)"
            )
        perm = [int(j) for j in np.random.default_rng(self._subset_seed).permutation(len(demos))]
        specs = []
        for i, n in enumerate(schedule):
            used, lens, left = [], [], n
            for j in perm:
                if left <= 0:
                    break
                take = min(left, lengths[j])
                used.append(j)
                lens.append(take)
                left -= take
            eta = (math.log(top) - math.log(n)) / (math.log(top) - math.log(bottom))
            specs.append(LevelSpec(eta=min(1.0, max(0.0, eta)), params={
                "index": i, "transitions": n, "demo_indices": used, "lengths": lens}))
        return specs

    def level_airl(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext
    ) -> Tuple[Sequence[Trajectory], Dict[str, Any]]:
        indices = [int(j) for j in spec.params["demo_indices"]]
        if any(j < 0 or j >= len(demos) for j in indices):
            raise ConfigError(
                f"level eta={spec.eta:g} uses demo indices {indices}, but only {len(demos)} demos were given"
            )
        if "lengths" in spec.params:
            return [_prefix(demos[j], int(n)) for j, n in zip(indices, spec.params["lengths"])], {}
        return [demos[j] for j in indices], {}

    def config(self) -> Dict[str, Any]:
        out: Dict[str, Any] = {"counts": sorted(self._counts), "subset_seed": self._subset_seed}
        if self._default_transitions:
            out = {"transitions": ["all", *sorted(DEFAULT_TRANSITIONS, reverse=True)], "subset_seed": self._subset_seed}
        elif self._transitions is not None:
            out = {"transitions": sorted(self._transitions), "subset_seed": self._subset_seed}
        return {**out, **self._multi_run_config()}
