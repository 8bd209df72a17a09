"""S3RR's weight sparsity: one AIRL run per level with an L1 penalty on the actor.

The penalty λ‖φ‖₁ covers the actor's weight matrices: the ``nn.Linear`` weights of
SB3's ``policy.mlp_extractor.policy_net`` (the pi MLP) and of ``policy.action_net``
(the layer that outputs the Gaussian mean). Not penalised: biases, the state-independent
``log_std``, the critic (``mlp_extractor.value_net``, ``value_net``) and the features
extractor (a parameter-free running normaliser shared by actor and critic).

How the penalty enters: SB3 builds one optimiser over all policy parameters from
``policy_kwargs["optimizer_class"]`` (the public hook). :class:`L1Adam` is that
optimiser: Adam, plus the penalty on the parameters it is pointed at after the
policy is built (``train_airl``'s ``learner_hook``; the optimiser cannot tell actor
from critic parameters by itself, SB3 passes it a flat list).

Two ways to apply it (``penalty=``):

* ``"proximal"`` (default): after Adam's step, soft-threshold each actor weight,
  φ ← sign(φ)·max(|φ| − lr·λ, 0) — the proximal step of lr·λ‖φ‖₁, decoupled from
  Adam's normalisation like AdamW's weight decay. docs/design.md (section 5) says why: with the
  plain subgradient, Adam divides λ·sign(φ) by its own running scale, so once the
  penalty's sign outweighs PPO's small policy gradients every λ of the paper's range
  drove almost all of the actor's weights to zero (no levels left).
* ``"subgradient"``: λ·sign(φ) is added to the gradient before Adam's step (what the
  paper's wording suggests; kept for comparison).
"""

from __future__ import annotations

from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch as th
from imitation.data.types import Trajectory
from torch import nn

from s3rr_gym.degraders.base import DegradationContext, LevelSpec
from s3rr_gym.degraders.multi_run import MultiRunDegrader, ReferenceOption, rank_etas
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.airl import AIRLRun

#: The default schedule of ``procedure="finetune"``.
FINETUNE_LAMBDAS = (1.2, 1.0, 0.9, 0.6, 0.0)
#: λ schedules by name, most degraded (η = 1) first.
SCHEDULES: Dict[str, Tuple[float, ...]] = {
    # The proximal step shrinks every actor weight by lr·λ per PPO optimiser step, so a
    # schedule is tied to the number of optimiser steps of a run. Calibrated on the stock
    # round (8 × 1024-step rounds, batch 64; docs/design.md section 5): the largest λ
    # zeroes the actor, the smallest barely touches it, about geometric in between.
    "calibrated_stock": (0.3, 0.1, 0.03, 0.01, 0.003),
    # The default fast round (16 × 256-step rounds, batch 256, 5 epochs). Measured on
    # HalfCheetah-v4 (the standard profile's demos, seed 0; benchmarks/results/calibrate/halfcheetah_standard_demos.json):
    # λ up to 0.5 returns what λ = 0 does, 0.9 and above zeroes every actor weight.
    # The schedule spans that step.
    "calibrated": (0.9, 0.8, 0.7, 0.6, 0.5),
    # The stock schedule × 5 (about the same total shrinkage as "calibrated_stock" for the
    # fast round's fewer optimiser steps): it degrades only its top level there (above).
    "calibrated_x5": (1.5, 0.5, 0.15, 0.05, 0.015),
    # The paper's schedule (tuned for its TRPO policy, not for Adam).
    "paper": (100.0, 10.0, 1.0, 0.1, 0.01),
    # procedure="finetune" (levels continue the base run under the penalty): λ = 0 keeps
    # the base policy's skill, and the proximal shrink of lr·λ a step overtakes Adam's
    # step (at most about lr) near λ = 1, where the actor collapses to its biases;
    # measured in benchmarks/results/calibrate/finetune_levels.md.
    "finetune": FINETUNE_LAMBDAS,
}
PENALTIES = ("proximal", "subgradient")
#: A weight with |w| below this counts as zero in the sparsity statistic.
DEFAULT_SPARSITY_THRESHOLD = 1e-3


class L1Adam(th.optim.Adam):
    """Adam with an L1 penalty λ‖φ‖₁ on a chosen subset of its parameters.

    The subset is set with :meth:`set_l1_params` after construction (SB3 builds the
    optimiser with every policy parameter); :meth:`step` refuses to run before that,
    so a penalty can never silently be skipped.

    Args:
        params: all parameters (as for ``torch.optim.Adam``).
        lr: Adam's learning rate; the proximal threshold is the group's current
            ``lr`` times ``l1`` (SB3's schedule updates ``lr`` in place).
        l1: the penalty weight λ ≥ 0.
        penalty: ``"proximal"`` (soft-threshold after the step) or ``"subgradient"``
            (add λ·sign(φ) to the gradient before it).
        **adam_kwargs: passed to ``torch.optim.Adam`` (e.g. ``eps``).

    Example:
        >>> w = nn.Parameter(th.tensor([0.5, -0.5, 1e-5]))
        >>> opt = L1Adam([w], lr=0.1, l1=1.0)
        >>> opt.set_l1_params([w])
        >>> w.grad = th.zeros(3); opt.step()
        >>> [round(v, 3) for v in w.tolist()]
        [0.4, -0.4, 0.0]
    """

    def __init__(
        self, params: Iterable[Any], lr: float = 1e-3, *, l1: float = 0.0, penalty: str = "proximal",
        **adam_kwargs: Any,
    ):
        if not isinstance(l1, (int, float)) or isinstance(l1, bool) or not l1 >= 0:
            raise ConfigError(f"l1 must be a number >= 0, got {l1!r}")
        if penalty not in PENALTIES:
            raise ConfigError(f"penalty must be one of {PENALTIES}, got {penalty!r}")
        super().__init__(params, lr=lr, **adam_kwargs)
        self.l1 = float(l1)
        self.penalty = penalty
        self._l1: Optional[List[Tuple[nn.Parameter, Dict[str, Any]]]] = None

    def set_l1_params(self, params: Iterable[nn.Parameter]) -> None:
        """Penalise exactly ``params`` (each must be optimised by this optimiser)."""
        group_of = {id(p): g for g in self.param_groups for p in g["params"]}
        chosen = list(params)
        missing = [tuple(p.shape) for p in chosen if id(p) not in group_of]
        if missing:
            raise ConfigError(f"L1 parameters of shapes {missing} are not optimised by this optimiser")
        self._l1 = [(p, group_of[id(p)]) for p in chosen]

    @th.no_grad()
    def step(self, closure: Optional[Callable[[], float]] = None):  # type: ignore[override]
        if self._l1 is None:
            raise RuntimeError("L1Adam.step() before set_l1_params(): the penalised parameters are unknown")
        loss = None
        if closure is not None:
            with th.enable_grad():
                loss = closure()
        if self.penalty == "subgradient" and self.l1 > 0:
            for p, _ in self._l1:
                if p.grad is None:
                    p.grad = th.zeros_like(p)
                p.grad.add_(th.sign(p), alpha=self.l1)
        super().step()
        if self.penalty == "proximal" and self.l1 > 0:
            for p, group in self._l1:
                threshold = float(group["lr"]) * self.l1
                p.copy_(th.sign(p) * th.clamp(p.abs() - threshold, min=0.0))
        return loss


def actor_weights(policy: nn.Module) -> List[nn.Parameter]:
    """The actor's weight matrices of an SB3 ``ActorCriticPolicy``: the ``nn.Linear``
    weights of ``mlp_extractor.policy_net`` and of ``action_net`` (no biases)."""
    for attr in ("mlp_extractor", "action_net"):
        if not hasattr(policy, attr):
            raise ConfigError(
                f"weight_sparsity needs an SB3 ActorCriticPolicy (with {attr!r}), got {type(policy).__name__}"
            )
    modules = [*policy.mlp_extractor.policy_net.modules(), *policy.action_net.modules()]
    return [m.weight for m in modules if isinstance(m, nn.Linear)]


def actor_sparsity(policy: nn.Module, threshold: float = DEFAULT_SPARSITY_THRESHOLD) -> Dict[str, float]:
    """Fraction of the actor's weights with |w| < ``threshold``, their count and L1 norm."""
    with th.no_grad():
        flat = th.cat([w.detach().reshape(-1) for w in actor_weights(policy)])
        return {
            "actor_sparsity": float((flat.abs() < threshold).double().mean()),
            "actor_weights": int(flat.numel()),
            "actor_l1_norm": float(flat.abs().sum()),
        }


class WeightSparsityDegrader(MultiRunDegrader):
    """One AIRL run per level with an L1 penalty λ‖φ‖₁ on the PPO actor's weights.

    Levels are ranked by λ: the largest λ is η = 1, the smallest η = 0, equally
    spaced in between (the paper's λ = 100, 10, 1, 0.1, 0.01 → η = 1.0 … 0.0). Each
    level's stats record the actor's final sparsity (fraction of weights with
    |w| < ``sparsity_threshold``). See the module docstring for which weights are
    penalised and how.

    The default schedule, ``"calibrated"`` = λ 0.9, 0.8, 0.7, 0.6, 0.5, is measured with
    the proximal step under SB3's Adam and the default fast AIRL round on HalfCheetah-v4
    (``benchmarks/results/calibrate/halfcheetah_standard_demos.json``): below its smallest λ the penalty does not change the return, at its
    largest it zeroes the actor (see :data:`SCHEDULES`). ``"calibrated_stock"`` is the stock round's
    measurement (docs/design.md), ``"calibrated_x5"`` that one scaled to the fast round's
    optimiser steps (the previous default: only its top level degraded), and
    ``lambdas="paper"`` the paper's.

    Args:
        lambdas: a schedule name (``"calibrated"``, ``"finetune"``, ``"calibrated_x5"``,
            ``"calibrated_stock"``, ``"paper"``) or at least two distinct λ ≥ 0; default
            ``None``: ``"finetune"`` with ``procedure="finetune"``, else ``"calibrated"``.
        penalty: ``"proximal"`` (default) or ``"subgradient"``.
        sparsity_threshold: |w| below this counts as zero in the level stats.
        reference, random_level, procedure, finetune_timesteps, cross_noise, cross_order, shared_discriminator,
            disc_updates: the settings every S3RR degrader shares,
            documented once in :class:`~s3rr_gym.degraders.multi_run.MultiRunDegrader`
            (defaults: g(s) of the η = 0 run scores every level, a uniform-random level at
            η = 1, levels that continue one base AIRL run under their degradation, and
            each level's policy also played ε-greedy at ε = 0.3, 0.55, 0.9 as sublevels,
            ``cross_noise=True``, placed by g where g agrees with their construction:
            ``cross_order="auto"``; ``cross_noise=False`` is the paper's levels alone).

    Example:
        >>> deg = WeightSparsityDegrader(lambdas="paper", random_level=False)
        >>> [(s.params["l1"], s.eta) for s in deg.levels([])][:2]
        [(100.0, 1.0), (10.0, 0.75)]
    """

    name = "weight_sparsity"
    description = ("S3RR: an L1 penalty on the actor (proximal step under Adam), each level continuing one base "
                   "AIRL run, each also played epsilon-greedy at 3 epsilons (the paper's fresh run per level: "
                   "procedure='scratch', cross_noise=False)")

    def __init__(
        self,
        *,
        lambdas: Union[str, Sequence[float], None] = None,
        penalty: str = "proximal",
        sparsity_threshold: float = DEFAULT_SPARSITY_THRESHOLD,
        reference: ReferenceOption = "lowest_eta",
        shared_discriminator: bool = False,
        disc_updates: str = "split",
        random_level: bool = True,
        procedure: str = "finetune",
        finetune_timesteps: Optional[int] = None,
        cross_noise: Any = True,
        cross_order: str = "auto",
    ):
        super().__init__(reference=reference, shared_discriminator=shared_discriminator, disc_updates=disc_updates,
                         random_level=random_level, procedure=procedure,
                         finetune_timesteps=finetune_timesteps, cross_noise=cross_noise,
                         cross_order=cross_order)
        if lambdas is None:  # each procedure's own calibrated schedule
            lambdas = "finetune" if procedure == "finetune" else "calibrated"
        if isinstance(lambdas, str):
            if lambdas not in SCHEDULES:
                raise ConfigError(f"unknown lambda schedule {lambdas!r}; choose one of {sorted(SCHEDULES)}")
            self._schedule_name: Optional[str] = lambdas
            values = SCHEDULES[lambdas]
        else:
            self._schedule_name = None
            try:
                values = tuple(lambdas)
            except TypeError as exc:
                raise ConfigError(f"lambdas must be a schedule name or numbers, got {lambdas!r}") from exc
        if any(not isinstance(v, (int, float, np.number)) or isinstance(v, bool) or not 0 <= v < float("inf")
               for v in values):
            raise ConfigError(f"lambdas must be finite numbers >= 0, got {lambdas!r}")
        values = tuple(float(v) for v in values)
        if len(values) < 2 or len(set(values)) != len(values):
            raise ConfigError(f"lambdas must hold at least 2 distinct values, got {lambdas!r}")
        if penalty not in PENALTIES:
            raise ConfigError(f"penalty must be one of {PENALTIES}, got {penalty!r}")
        if (not isinstance(sparsity_threshold, (int, float)) or isinstance(sparsity_threshold, bool)
                or not 0 < sparsity_threshold < float("inf")):
            raise ConfigError(f"sparsity_threshold must be a finite number > 0, got {sparsity_threshold!r}")
        self._lambdas = tuple(sorted(values, reverse=True))
        self._penalty = penalty
        self._threshold = float(sparsity_threshold)

    @property
    def lambdas(self) -> Tuple[float, ...]:
        """The λ values, largest (η = 1) first."""
        return self._lambdas

    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        return self.with_random_level(self._schedule(demos))

    def _schedule(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        etas = rank_etas(len(self._lambdas))[::-1]
        return [
            LevelSpec(eta=eta, params={"index": i, "l1": lam, "penalty": self._penalty})
            for i, (lam, eta) in enumerate(zip(self._lambdas, etas))
        ]

    def level_airl(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext
    ) -> Tuple[Sequence[Trajectory], Dict[str, Any]]:
        # eps=1e-5 is what SB3 gives its default Adam (it only does so when
        # optimizer_kwargs is None), so λ = 0 equals a plain run.
        optimizer_kwargs = {"eps": 1e-5, "l1": float(spec.params["l1"]), "penalty": str(spec.params["penalty"])}

        def point_at_actor(learner: Any) -> None:
            learner.policy.optimizer.set_l1_params(actor_weights(learner.policy))

        return demos, {
            "policy_kwargs": {"optimizer_class": L1Adam, "optimizer_kwargs": optimizer_kwargs},
            "learner_hook": point_at_actor,
        }

    def level_stats(self, spec: LevelSpec, run: AIRLRun) -> Dict[str, Any]:
        return {
            "l1": float(spec.params["l1"]), "penalty": spec.params["penalty"],
            "sparsity_threshold": self._threshold, **actor_sparsity(run.policy.policy, self._threshold),
        }

    def config(self) -> Dict[str, Any]:
        return {
            "lambdas": list(self._lambdas), "schedule": self._schedule_name, "penalty": self._penalty,
            "sparsity_threshold": self._threshold, **self._multi_run_config(),
        }
