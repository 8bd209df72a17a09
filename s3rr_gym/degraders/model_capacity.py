"""S3RR's reduction of model capacity: one AIRL run per level with fewer hidden layers
(the paper's schedule) or narrower ones."""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch as th
from imitation.data.types import Trajectory
from torch import nn

from s3rr_gym.degraders.base import DegradationContext, LevelSpec
from s3rr_gym.degraders.multi_run import MultiRunDegrader, ReferenceOption, distinct_positive_ints
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.airl import AIRLRun

#: The paper's schedule: 1 … 5 hidden layers → η = 1.0, 0.75, 0.5, 0.25, 0.0.
PAPER_LAYERS = (1, 2, 3, 4, 5)
DEFAULT_LAYERS = PAPER_LAYERS
#: The default schedule: 2 hidden layers of these widths. Measured on HalfCheetah-v4
#: (the standard profile's demos, seed 0; ``benchmarks/results/calibrate/halfcheetah_standard_demos.json``): the narrow widths degrade the
#: return; the paper's 1 … 5 layers of width 4 do not, in order (not monotone in η).
DEFAULT_WIDTHS = (32, 8, 4, 2, 1)
#: The default of ``procedure="finetune"``: the base actor (2 layers of 32, the PPO
#: default) pruned to halving widths; measured in benchmarks/results/calibrate/finetune_levels.md.
DEFAULT_FINETUNE_WIDTHS = (32, 16, 8, 4, 2)
DEFAULT_DEPTH = 2
#: The paper's width for HalfCheetah (it used 8 for Ant).
DEFAULT_WIDTH = 4


def _linears(module: nn.Module) -> List[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


@th.no_grad()
def prune_actor(new: nn.Module, old: nn.Module) -> None:
    """Copy SB3 actor-critic policy ``old`` into ``new``, whose actor MLP has as many
    layers but fewer (or as many) units a layer: each layer keeps the units with the
    largest ‖incoming weights‖ · ‖outgoing weights‖ (structured magnitude pruning), in
    their order; every other tensor (critic, ``log_std``, the input normaliser) is copied.

    Raises:
        ConfigError: the actors differ in depth, or ``new`` is wider than ``old``.
    """
    old_pi, new_pi = _linears(old.mlp_extractor.policy_net), _linears(new.mlp_extractor.policy_net)
    if len(old_pi) != len(new_pi):
        raise ConfigError(f"model_capacity fine-tuning prunes units, not layers: the base actor has "
                          f"{len(old_pi)} hidden layers, the level {len(new_pi)}")
    state = new.state_dict()
    for key, value in old.state_dict().items():
        if not key.startswith(("mlp_extractor.policy_net.", "action_net.")):
            state[key] = value
    new.load_state_dict(state)
    outs = old_pi[1:] + [old.action_net]
    keep_in = th.arange(old_pi[0].in_features)
    for o, n, nxt in zip(old_pi, new_pi, outs):
        if n.out_features > o.out_features:
            raise ConfigError(f"model_capacity fine-tuning cannot widen the base actor's {o.out_features} "
                              f"units to {n.out_features}")
        w = o.weight[:, keep_in]
        score = w.norm(dim=1) * nxt.weight.norm(dim=0)
        keep = th.sort(th.topk(score, n.out_features).indices).values
        n.weight.copy_(w[keep])
        n.bias.copy_(o.bias[keep])
        keep_in = keep
    new.action_net.weight.copy_(old.action_net.weight[:, keep_in])
    new.action_net.bias.copy_(old.action_net.bias)


class ModelCapacityDegrader(MultiRunDegrader):
    """One AIRL run per level with smaller networks: narrower (the default) or fewer
    hidden layers (the paper's schedule).

    A level's sizes apply to every network of its AIRL run: the PPO policy's actor (pi)
    and critic (vf) MLPs, and the discriminator's state-only reward g(s) and shaping
    potential h(s).

    * Widths (default, :data:`DEFAULT_WIDTHS` at :data:`DEFAULT_DEPTH` layers):
      η = (ln W_max − ln w) / (ln W_max − ln W_min), log-spaced; 32, 8, 4, 2, 1 give
      η = 0, 0.4, 0.6, 0.8, 1.0.
    * Layers (``layers=``, e.g. the paper's ``layers=(1, 2, 3, 4, 5), width=4``):
      η = (L_max − L) / (L_max − L_min), at ``width`` units a layer; the paper's give
      η = 1.0, 0.75, 0.5, 0.25, 0.0. With the fast AIRL round they did not order the
      true returns on HalfCheetah-v4 (see :data:`DEFAULT_WIDTHS`).

    Args:
        layers: the hidden-layer counts of the levels (distinct positive ints, ≥ 2),
            or None for the width schedule.
        width: units in every hidden layer of the layer schedule (default 4, the
            paper's for HalfCheetah; it used 8 for Ant).
        widths: the widths of the width schedule (distinct positive ints, ≥ 2;
            default :data:`DEFAULT_WIDTHS`).
        depth: hidden layers of every level of the width schedule.
        reference, random_level, procedure, finetune_timesteps, cross_noise, cross_order, shared_discriminator,
            disc_updates: the settings every S3RR degrader shares,
            documented once in :class:`~s3rr_gym.degraders.multi_run.MultiRunDegrader`
            (defaults: g(s) of the η = 0 run scores every level, a uniform-random level at
            η = 1, levels that continue one base AIRL run under their degradation, and
            each level's policy also played ε-greedy at ε = 0.3, 0.55, 0.9 as sublevels,
            ``cross_noise=True``, placed by g where g agrees with their construction:
            ``cross_order="auto"``; ``cross_noise=False`` is the paper's levels alone).

    Raises:
        ConfigError: a bad schedule, or both ``layers`` and ``widths``.

    Example:
        >>> deg = ModelCapacityDegrader(layers=(1, 3), width=8, random_level=False)
        >>> [(s.params["layers"], s.eta) for s in deg.levels([])]
        [(3, 0.0), (1, 1.0)]
        >>> [s.params.get("hidden_sizes", "random") for s in ModelCapacityDegrader().levels([])]
        [[32, 32], [16, 16], [8, 8], [4, 4], [2, 2], 'random']
    """

    name = "model_capacity"
    description = ("S3RR: the actor pruned to narrower layers (32, 16, 8, 4, 2 units), each level continuing "
                   "one base AIRL run, each also played epsilon-greedy at 3 epsilons (the paper's 1..5 layers, a fresh run each: "
                   "layers=..., procedure='scratch', cross_noise=False)")

    def __init__(
        self,
        *,
        layers: Optional[Sequence[int]] = None,
        width: Optional[int] = None,
        widths: Optional[Sequence[int]] = None,
        depth: int = DEFAULT_DEPTH,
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
        if layers is not None and widths is not None:
            raise ConfigError("give model_capacity either layers (with width) or widths (with depth), not both")
        if layers is None and width is not None:
            raise ConfigError(f"width={width!r} sets the layer schedule's width; pass layers=... with it, "
                              "or widths=... for the width schedule")
        if layers is None and widths is None:
            widths = DEFAULT_FINETUNE_WIDTHS if procedure == "finetune" else DEFAULT_WIDTHS
        width = DEFAULT_WIDTH if width is None else width
        self._layers = distinct_positive_ints("layers", DEFAULT_LAYERS if layers is None else layers, "layer counts")
        if not isinstance(width, (int, np.integer)) or isinstance(width, bool) or width < 1:
            raise ConfigError(f"width must be a positive int, got {width!r}")
        self._width = int(width)
        if not isinstance(depth, (int, np.integer)) or isinstance(depth, bool) or depth < 1:
            raise ConfigError(f"depth must be a positive int, got {depth!r}")
        self._depth = int(depth)
        self._widths: Optional[Tuple[int, ...]] = (
            None if widths is None else distinct_positive_ints("widths", widths, "widths"))

    def levels(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        return self.with_random_level(self._schedule(demos))

    def _schedule(self, demos: Sequence[Trajectory]) -> List[LevelSpec]:
        if self._widths is not None:
            wide, narrow = math.log(self._widths[0]), math.log(self._widths[-1])
            return [
                LevelSpec(
                    eta=min(1.0, max(0.0, (wide - math.log(w)) / (wide - narrow))),
                    params={"index": i, "layers": self._depth, "width": w, "hidden_sizes": [w] * self._depth},
                )
                for i, w in enumerate(self._widths)
            ]
        top, bottom = self._layers[0], self._layers[-1]
        return [
            LevelSpec(
                eta=(top - n) / (top - bottom),
                params={"index": i, "layers": n, "width": self._width, "hidden_sizes": [self._width] * n},
            )
            for i, n in enumerate(self._layers)
        ]

    def level_airl(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext
    ) -> Tuple[Sequence[Trajectory], Dict[str, Any]]:
        sizes = [int(h) for h in spec.params["hidden_sizes"]]
        return demos, {
            "policy_net_arch": sizes,  # a list: the same sizes for SB3's pi and vf MLPs
            "reward_hid_sizes": sizes,
            "potential_hid_sizes": sizes,
        }

    def finetune_airl(
        self, spec: LevelSpec, demos: Sequence[Trajectory], ctx: DegradationContext, base: AIRLRun
    ) -> Tuple[Sequence[Trajectory], Dict[str, Any]]:
        # The level's actor is the base actor pruned to its sizes (prune_actor); the critic
        # and the discriminator keep the base run's sizes and weights, so only the
        # policy's capacity differs between levels.
        sizes = [int(h) for h in spec.params["hidden_sizes"]]
        vf = [int(m.out_features) for m in base.policy.policy.mlp_extractor.value_net if isinstance(m, nn.Linear)]
        return demos, {"policy_net_arch": {"pi": sizes, "vf": vf}, "init_policy": prune_actor}

    def config(self) -> Dict[str, Any]:
        if self._widths is not None:
            return {"widths": sorted(self._widths), "depth": self._depth, **self._multi_run_config()}
        return {"layers": sorted(self._layers), "width": self._width, **self._multi_run_config()}
