"""Frozen, keyword-only settings for every phase of a fit.

Defaults are the numbers of DESIGN.md section 2 ([SSRR] reference code and the S3RR
paper) and, for AIRL, ``imitation``'s tuned seals-HalfCheetah settings.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Tuple

from s3rr_gym.errors import ConfigError


def _positive(name: str, value: Any, *, allow_zero: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be a number {bound}, got {value!r}")


def _int_positive(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise ConfigError(f"{name} must be a positive int, got {value!r}")


def _sizes(name: str, value: Any) -> Tuple[int, ...]:
    try:
        sizes = tuple(int(v) for v in value)
    except TypeError as exc:
        raise ConfigError(f"{name} must be a sequence of ints, got {value!r}") from exc
    if any(s <= 0 for s in sizes):
        raise ConfigError(f"{name} must hold positive layer widths, got {value!r}")
    return sizes


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """The PPO generator of AIRL.

    imitation's tuned seals-HalfCheetah values, except ``n_steps`` (1024 -> 256, with
    ``AIRLConfig.n_envs`` 8 -> 16), ``batch_size`` (64 -> 256) and ``log_std_init``
    (0 -> -2), chosen from ``benchmarks/results/airl_tuning.json`` and ``airl.json``
    (see ``benchmarks/airl.py``).
    """

    learning_rate: float = 4.7248619386801587e-4
    """Adam learning rate of the policy and value function."""
    n_steps: int = 256
    """Steps per env per PPO rollout; one AIRL round is ``n_steps * n_envs`` steps.
    256 with 16 envs: rounds of 4,096 steps (imitation's tuned rounds are 1024 x 8 =
    8,192). Halving the round was the largest gain measured on HalfCheetah-v4 (return
    1,023 vs 743 at 303k steps, seed 0)."""
    batch_size: int = 256
    """PPO minibatch size. 256 (imitation's tuned value is 64): a quarter of the PPO
    gradient steps (PPO's update, about 4x cheaper, was the largest cost of a generator
    step). It costs steps but saves wall time: on HalfCheetah-v4 (seed 0) 64 reached
    the demos' mean at 147k steps, 256 at 197k, at about half the time per step."""
    n_epochs: int = 5
    """PPO epochs per rollout."""
    gamma: float = 0.95
    """Discount factor (also used for AIRL's potential shaping)."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.1
    """PPO clipping parameter."""
    ent_coef: float = 0.0005544771755195421
    """Entropy bonus coefficient."""
    vf_coef: float = 0.11483689492120866
    """Value-loss coefficient."""
    max_grad_norm: float = 0.8
    """Gradient clipping norm."""
    net_arch: Tuple[int, ...] = (32, 32)
    """Hidden layer widths of the policy and value MLPs."""
    log_std_init: float = -2.0
    """Initial log standard deviation of the Gaussian policy (SB3's ``log_std_init``).
    -2 (std 0.14, as rl-zoo's HalfCheetah PPO; SB3's default is 0, std 1): with std 1
    the generator's actions are mostly noise and AIRL stayed below a true return of 0
    for 300k HalfCheetah-v4 steps; with -2 it passed the demos' mean."""

    def __post_init__(self) -> None:
        for name in ("learning_rate", "clip_range", "max_grad_norm"):
            _positive(name, getattr(self, name))
        for name in ("ent_coef", "vf_coef"):
            _positive(name, getattr(self, name), allow_zero=True)
        for name in ("n_steps", "batch_size", "n_epochs"):
            _int_positive(name, getattr(self, name))
        for name in ("gamma", "gae_lambda"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
                raise ConfigError(f"{name} must be in (0, 1], got {v!r}")
        object.__setattr__(self, "net_arch", _sizes("net_arch", self.net_arch))
        v = self.log_std_init
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not -20.0 <= v <= 5.0:
            raise ConfigError(f"log_std_init must be a number in [-20, 5], got {v!r}")


@dataclass(frozen=True, kw_only=True)
class AIRLConfig:
    """One AIRL run through ``imitation`` with an SB3 PPO generator."""

    total_timesteps: int = 245_760
    """Generator env steps (60 rounds of 4,096 at the defaults). Measured on
    HalfCheetah-v4 with 10 demos of mean return 882 (benchmarks/results/airl.json): the
    generator's true return passed the demos' mean by 196,608 steps in each of 3 seeds
    and was 982-1,046 at 245,760 (imitation's stock round at its tuned settings: below
    0 at 303k steps). Raise it for harder envs."""
    n_envs: int = 16
    """Parallel generator envs, stepped in turn in this process. 16 (imitation's tuned
    value is 8): the policy's per-step forward pass is batched over twice the envs, for
    2.80x stock imitation's generator steps/s instead of 2.36x at 8, with the same
    returns (HalfCheetah-v4, 3 seeds: 917-1,072 at 196,608 steps)."""
    demo_batch_size: int = 2048
    """Expert samples per discriminator update; clamped to the number of demo
    transitions when there are fewer (recorded in the diagnostics)."""
    gen_replay_buffer_capacity: Optional[int] = None
    """Generator replay buffer size; ``None`` means one AIRL round of samples. Values
    below ``demo_batch_size`` are refused (imitation would resample silently)."""
    n_disc_updates_per_round: int = 16
    """Discriminator updates after each generator round."""
    disc_learning_rate: float = 1e-3
    """Adam learning rate of the discriminator (imitation's default)."""
    reward_hid_sizes: Tuple[int, ...] = (32,)
    """Hidden widths of the state-only reward term g(s) of the discriminator."""
    potential_hid_sizes: Tuple[int, ...] = (32, 32)
    """Hidden widths of the shaping potential h(s)."""
    normalize_reward: bool = True
    """Give the generator a running-normalised reward (imitation's tuned setup)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """The PPO generator's settings."""
    device: str = "cpu"
    """Torch device of the generator and the discriminator."""
    fast_round: bool = True
    """Run AIRL with ``s3rr_gym.phase1.airl_round.FastAIRL`` (generator rewards labelled
    in one batched pass per rollout, tensor-built discriminator batches); ``False``
    runs imitation's stock ``AIRL`` round (per-step reward wrapper, DataLoader)."""
    round_order: str = "algorithm1"
    """``"algorithm1"``: collect a rollout, train the discriminator on it, then update
    the generator with the fresh reward (AIRL's Algorithm 1, imitation PR #731).
    ``"imitation"``: each round trains the generator on the
    previous discriminator's reward, then the discriminator on that rollout (imitation
    1.0.1). Measured on HalfCheetah-v4: return 743 vs 663 at 303k steps (seed 0).
    With ``fast_round=False`` imitation's stock round runs its own order and this
    setting is ignored."""

    def __post_init__(self) -> None:
        if not isinstance(self.fast_round, bool):
            raise ConfigError(f"fast_round must be a bool, got {self.fast_round!r}")
        if self.round_order not in ("imitation", "algorithm1"):
            raise ConfigError(
                f"round_order must be 'imitation' or 'algorithm1', got {self.round_order!r}"
            )
        for name in ("total_timesteps", "n_envs", "demo_batch_size", "n_disc_updates_per_round"):
            _int_positive(name, getattr(self, name))
        _positive("disc_learning_rate", self.disc_learning_rate)
        cap = self.gen_replay_buffer_capacity
        if cap is not None:
            _int_positive("gen_replay_buffer_capacity", cap)
            if cap < self.demo_batch_size:
                raise ConfigError(
                    f"gen_replay_buffer_capacity={cap} is below demo_batch_size="
                    f"{self.demo_batch_size}: imitation would resample generator data "
                    "with replacement; use None or a value >= demo_batch_size"
                )
        if not isinstance(self.ppo, PPOConfig):
            raise ConfigError(f"ppo must be a PPOConfig, got {type(self.ppo).__name__}")
        object.__setattr__(self, "reward_hid_sizes", _sizes("reward_hid_sizes", self.reward_hid_sizes))
        object.__setattr__(
            self, "potential_hid_sizes", _sizes("potential_hid_sizes", self.potential_hid_sizes)
        )
        if self.total_timesteps < self.round_timesteps:
            raise ConfigError(
                f"total_timesteps={self.total_timesteps} is less than one AIRL round "
                f"(ppo.n_steps * n_envs = {self.round_timesteps})"
            )

    @property
    def round_timesteps(self) -> int:
        """Generator steps in one AIRL round."""
        return self.ppo.n_steps * self.n_envs

    def replace(self, **changes: Any) -> "AIRLConfig":
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, kw_only=True)
class RolloutConfig:
    """Rollouts of the degraded policies."""

    rollouts_per_level: int = 5
    """Full episodes collected at each degradation level ([SSRR]: 5)."""
    max_episode_steps: Optional[int] = None
    """Episode cap; ``None`` uses the env's own time limit (1000 for MuJoCo)."""

    def __post_init__(self) -> None:
        _int_positive("rollouts_per_level", self.rollouts_per_level)
        if self.max_episode_steps is not None:
            _int_positive("max_episode_steps", self.max_episode_steps)


@dataclass(frozen=True, kw_only=True)
class CurveConfig:
    """Phase 2: the sigmoid fit of the degradation-performance curve."""

    normalize: bool = True
    """Min-max normalise the per-level mean returns to [0, 1] before fitting ([SSRR])."""
    max_evaluations: int = 20_000
    """Function-evaluation budget of ``scipy.optimize.curve_fit``."""

    def __post_init__(self) -> None:
        _int_positive("max_evaluations", self.max_evaluations)


@dataclass(frozen=True, kw_only=True)
class RegressionConfig:
    """Phase 3: snippet regression of an ensemble of reward nets ([SSRR] defaults)."""

    hidden_sizes: Tuple[int, ...] = (256, 256)
    """Hidden ReLU layers of each ensemble member."""
    init_std: float = 0.001
    """Std of the normal weight initialisation (biases start at 0)."""
    use_actions: bool = False
    """Feed (s, a) instead of s alone; the default is a state-only reward."""
    normalize_inputs: bool = True
    """Standardise inputs with the dataset's mean and std (stored with the reward)."""
    loss: str = "regression"
    """``"regression"`` (SSRR) or ``"ranking"`` (D-REX/T-REX Bradley-Terry pairs)."""
    snippet_min_length: int = 50
    """Shortest snippet (inclusive)."""
    snippet_max_length: int = 500
    """Longest snippet (exclusive)."""
    target_scale: float = 10.0
    """target = sigma(eta) * L / T * target_scale."""
    horizon: Optional[int] = None
    """T in the target; ``None`` uses the longest trajectory (1000 for MuJoCo)."""
    l2: float = 0.1
    """Weight of the L2 penalty sum ||W||^2 on weights (not biases)."""
    learning_rate: float = 1e-4
    """Adam learning rate."""
    batch_size: int = 64
    """Snippets per step."""
    iterations: int = 3000
    """Optimiser steps per ensemble member."""
    n_snippets: int = 5000
    """Snippets drawn per member before the train/validation split."""
    validation_fraction: float = 0.2
    """Share of the snippets held out for the validation loss."""
    ensemble_size: int = 3
    """Members of the ensemble; the prediction is their mean."""
    ranking_snippet_length: int = 50
    """Snippet length of the ranking loss."""
    ranking_min_eta_gap: float = 0.3
    """Minimum |delta eta| of a ranking pair."""
    torch_threads: Optional[int] = None
    """``torch.set_num_threads`` during the regression; ``None`` leaves it as is."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", _sizes("hidden_sizes", self.hidden_sizes))
        for name in ("init_std", "learning_rate", "target_scale"):
            _positive(name, getattr(self, name))
        _positive("l2", self.l2, allow_zero=True)
        for name in (
            "snippet_min_length", "snippet_max_length", "batch_size", "iterations",
            "n_snippets", "ensemble_size", "ranking_snippet_length",
        ):
            _int_positive(name, getattr(self, name))
        if self.snippet_max_length <= self.snippet_min_length:
            raise ConfigError(
                f"snippet_max_length ({self.snippet_max_length}) must exceed "
                f"snippet_min_length ({self.snippet_min_length})"
            )
        if self.loss not in ("regression", "ranking"):
            raise ConfigError(f"loss must be 'regression' or 'ranking', got {self.loss!r}")
        if not 0.0 <= self.validation_fraction < 1.0:
            raise ConfigError(
                f"validation_fraction must be in [0, 1), got {self.validation_fraction!r}"
            )
        if self.horizon is not None:
            _int_positive("horizon", self.horizon)
        if self.torch_threads is not None:
            _int_positive("torch_threads", self.torch_threads)


def config_to_dict(config: Any) -> Mapping[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass."""
    return dataclasses.asdict(config)
