"""Shared machinery of the degraders that train one AIRL run per level.

``demo_reduction``, ``model_capacity`` and ``weight_sparsity`` differ only in what they
change in a level's AIRL run (the demos it sees, its network sizes, its optimiser).
:class:`MultiRunDegrader` runs such a level (AIRL, then stochastic rollouts of its
policy) and picks the reference reward that scores every level.
"""

from __future__ import annotations

from typing import Any, Callable, Dict, List, Mapping, Sequence, Tuple, Union

import numpy as np
from imitation.data.types import Trajectory

from s3rr_gym.degraders.base import DegradationContext, Degrader, LevelResult, LevelSpec
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.airl import AIRLRun, ReferenceReward

ReferenceFn = Callable[[Sequence[LevelResult]], Union[ReferenceReward, Tuple[ReferenceReward, str]]]
ReferenceOption = Union[str, ReferenceReward, ReferenceFn]
"""``"lowest_eta"``, a fixed :class:`~s3rr_gym.phase1.airl.ReferenceReward`, or a callable
``fn(level_results) -> ReferenceReward | (ReferenceReward, description)``."""

#: Salt of the AIRL seed (the noise degrader's single AIRL run uses the same salt).
_AIRL_SALT = 1


def check_reference(reference: Any) -> ReferenceOption:
    """Validate a ``reference=`` option of a degrader."""
    if isinstance(reference, str):
        if reference != "lowest_eta":
            raise ConfigError(
                f"reference must be 'lowest_eta', a ReferenceReward or a callable, got {reference!r}"
            )
        return reference
    if isinstance(reference, ReferenceReward) or callable(reference):
        return reference
    raise ConfigError(
        f"reference must be 'lowest_eta', a ReferenceReward or a callable, got "
        f"{type(reference).__name__}"
    )


def pick_reference(
    reference: ReferenceOption, results: Sequence[LevelResult], default: Callable[[], Tuple[ReferenceReward, str]]
) -> Tuple[ReferenceReward, str]:
    """Apply a ``reference=`` option; ``default()`` is the ``"lowest_eta"`` choice."""
    if isinstance(reference, str):
        return default()
    if isinstance(reference, ReferenceReward):
        return reference, "given ReferenceReward"
    out = reference(results)
    if isinstance(out, tuple):
        ref, source = out
    else:
        ref, source = out, f"callable {getattr(reference, '__name__', type(reference).__name__)}"
    if not isinstance(ref, ReferenceReward):
        raise ConfigError(
            f"the reference callable must return a ReferenceReward, got {type(ref).__name__}"
        )
    return ref, str(source)


def rank_etas(n: int) -> List[float]:
    """η = i / (n − 1) for i = 0 … n − 1 (the paper's equally spaced levels)."""
    return [i / (n - 1) for i in range(n)]


class MultiRunDegrader(Degrader):
    """Base of the degraders that train one AIRL run per level.

    A subclass implements :meth:`levels` (each spec's params hold an ``"index"``) and
    :meth:`level_airl`, which says how the level's AIRL run differs from the default.
    Every level's AIRL run starts from the same seed, so the levels differ by their
    degradation only (common random numbers); the rollouts of level ``index`` use
    ``ctx.level_seed(index)``.

    Reference reward: by default the state-only g(s) of the lowest-η level's AIRL run
    scores every level, so returns are comparable across levels (docs/design.md, Phase 1).

    Args:
        reference: ``"lowest_eta"`` (default), a fixed
            :class:`~s3rr_gym.phase1.airl.ReferenceReward`, or a callable
            ``fn(level_results) -> ReferenceReward`` (or ``(reward, description)``).

    Example:
        >>> from s3rr_gym.degraders import get
        >>> deg = get("model_capacity", reference="lowest_eta")
        >>> isinstance(deg, MultiRunDegrader)
        True
    """

    def __init__(self, *, reference: ReferenceOption = "lowest_eta"):
        self._reference = check_reference(reference)

    def level_airl(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext
    ) -> Tuple[Sequence[Trajectory], Dict[str, Any]]:
        """The demos of this level's AIRL run and extra ``train_airl`` keyword arguments."""
        return demos, {}

    def level_stats(self, spec: LevelSpec, run: AIRLRun) -> Dict[str, Any]:
        """Extra plain statistics of a finished level (e.g. the actor's sparsity)."""
        return {}

    def run_level(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, shared: Any
    ) -> LevelResult:
        index = int(spec.params["index"])
        level_demos, kwargs = self.level_airl(spec, demos, ctx)
        airl_seed = ctx.level_seed(0, salt=_AIRL_SALT)
        run = self.train_airl(
            level_demos, ctx, f"{self.name}: AIRL eta={spec.eta:g}", seed=airl_seed, **kwargs
        )
        rollout_seed = ctx.level_seed(index)
        trajs = self.rollouts(run, ctx, rollout_seed)
        stats: Dict[str, Any] = {
            "true_return_mean": float(np.mean([float(np.sum(t.rews)) for t in trajs])),
            "airl_seed": airl_seed,
            "rollout_seed": rollout_seed,
        }
        stats.update(self.level_stats(spec, run))
        return LevelResult(spec, trajs, run, stats)

    def reference_reward(
        self, results: Sequence[LevelResult], shared: Any
    ) -> Tuple[ReferenceReward, str]:
        return pick_reference(
            self._reference, results, lambda: Degrader.reference_reward(self, results, shared)
        )

    def _reference_config(self) -> Mapping[str, Any]:
        if isinstance(self._reference, str):
            return {"reference": self._reference}
        return {"reference": f"custom ({type(self._reference).__name__})"}
