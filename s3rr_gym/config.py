"""Frozen, keyword-only settings for every phase of a fit.

Defaults are the numbers of docs/design.md section 2 ([SSRR] reference code and the S3RR
paper) and, for AIRL, ``imitation``'s tuned seals-HalfCheetah settings.

Every field is checked in ``__post_init__`` for type, range and finiteness (``inf`` and
``nan`` are refused; a bool is not a number; a string is not a list of widths), and
values that would exhaust memory before any work are capped (the ``MAX_*`` constants
below). Hidden-layer widths may be empty, ``()``: a net without hidden layers (a
linear reward / linear policy). It is accepted on purpose, as the classic linear IRL
reward; torch, SB3 and imitation build it as one linear layer, and the reward's numpy
predictor has its own linear path, tested against torch.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Sequence, Tuple

import numpy as np

from s3rr_gym._validate import (
    boolean,
    check_env_kwargs,
    choice,
    kind_of,
    number,
    positive,
    positive_int,
    torch_device,
)
from s3rr_gym.errors import ConfigError

#: Values of ``CurveConfig.method``.
CURVE_FIT_METHODS = ("sigmoid", "sigmoid_unconstrained", "isotonic", "linear")


#: Upper bounds that keep a config from exhausting memory before any work is done.
#: They sit one to two orders of magnitude above the defaults and the published setups.
MAX_LAYER_WIDTH = 16_384
"""Widest hidden layer (one 16,384 x 16,384 float32 layer is 1 GiB per member)."""
MAX_DEPTH = 64
"""Most hidden layers of one MLP."""
MAX_ROUND_TIMESTEPS = 2**21
"""Largest AIRL round ``ppo.n_steps * n_envs`` (2,097,152 steps): SB3's rollout buffer
and imitation's replay buffer hold a round each, about 2 x 2M x (obs + act + 6) float32,
i.e. 0.5 GB on HalfCheetah-v4 and 6 GB on Humanoid-v4 (``n_steps=10**8`` would need
hundreds of GB and die in SB3 with a MemoryError)."""
MAX_N_ENVS = 1024
"""Most generator envs of one AIRL run (each is a live simulator)."""
MAX_BATCH_ROWS = 2**20
"""Largest regression minibatch in input rows (``batch_size * snippet length``)."""
MAX_SNIPPETS = 10**7
"""Most snippets drawn per ensemble member (their indices live in memory)."""
MAX_ENSEMBLE_SIZE = 64
"""Most reward nets in an ensemble."""
MAX_ROLLOUTS_PER_LEVEL = 10_000
"""Most rollouts per degradation level (each is kept in memory, 1000 steps on MuJoCo)."""
MAX_EPISODE_STEPS = 10**6
"""Longest episode cap of a rollout."""


def _sizes(name: str, value: Any, *, allow_empty: bool = True) -> Tuple[int, ...]:
    """Hidden layer widths: a sequence of positive ints (integral floats such as 64.0
    from a JSON file are accepted; strings and fractional widths are refused).

    An empty sequence is a net without hidden layers (a linear model), which every
    consumer supports: SB3 and imitation build a single linear layer and the reward's
    numpy predictor has a linear path.
    """
    accepted = "a list/tuple of positive int layer widths, e.g. (256, 256)" + (
        " or () for no hidden layer" if allow_empty else ""
    )
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, range, np.ndarray)):
        raise ConfigError(f"{name} must be {accepted}; got {kind_of(value)}")
    sizes = []
    for v in value:
        integral = isinstance(v, numbers.Integral) or (
            isinstance(v, numbers.Real) and math.isfinite(float(v)) and float(v).is_integer()
        )
        if isinstance(v, (bool, np.bool_)) or not integral:
            raise ConfigError(f"{name} must be {accepted}; got {value!r} (element {v!r} is not an int)")
        if not 1 <= int(v) <= MAX_LAYER_WIDTH:
            raise ConfigError(
                f"{name} must be {accepted}, each between 1 and {MAX_LAYER_WIDTH:,}; got {value!r}"
            )
        sizes.append(int(v))
    if not sizes and not allow_empty:
        raise ConfigError(f"{name} must be {accepted}; got an empty sequence")
    if len(sizes) > MAX_DEPTH:
        raise ConfigError(f"{name} must hold at most {MAX_DEPTH} hidden layers, got {len(sizes)}")
    return tuple(sizes)


#: The smallest leaky slope accepted: below it the products run into subnormal floats
#: (see ``RegressionConfig.flush_denormal``) and the units are ReLUs in all but cost.
MIN_NEGATIVE_SLOPE = 1e-4


def _slope(name: str, value: Any, hidden_sizes: Sequence[int]) -> float:
    """The hidden units' slope below zero: 0 (ReLU) or a number in [1e-4, 1) (leaky ReLU),
    which needs hidden layers (``hidden_sizes``)."""
    number(name, value, low=0.0, low_open=False, high=1.0, high_open=True)
    v = float(value)
    if 0.0 < v < MIN_NEGATIVE_SLOPE:
        raise ConfigError(f"{name} must be 0 (ReLU) or in [{MIN_NEGATIVE_SLOPE:g}, 1), got {value!r}")
    if v and not hidden_sizes:
        raise ConfigError(f"{name} needs hidden layers: a linear reward (hidden_sizes=()) has no units")
    return v + 0.0  # -0.0 is ReLU


class Replaceable:
    """``replace()`` for the frozen config dataclasses (mixed into each of them)."""

    def replace(self, **changes: Any) -> Any:
        """A copy with ``changes`` applied (validated again, as a new config is).

        Raises:
            ConfigError: a name that is not one of the config's fields (the valid ones
                are listed), or a value the config refuses.

        Example:
            >>> RolloutConfig().replace(rollouts_per_level=2).rollouts_per_level
            2
        """
        names = [f.name for f in dataclasses.fields(self)]  # type: ignore[arg-type]
        unknown = sorted(set(changes) - set(names))
        if unknown:
            raise ConfigError(
                f"{type(self).__name__} has no field(s) {', '.join(map(repr, unknown))}; "
                f"valid: {', '.join(names)}"
            )
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


@dataclass(frozen=True, kw_only=True)
class PPOConfig(Replaceable):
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
    8,192). Halving the round was the largest gain measured on HalfCheetah-v4
    (``benchmarks/results/airl_tuning.json``)."""
    batch_size: int = 256
    """PPO minibatch size. 256 (imitation's tuned value is 64): a quarter of the PPO
    gradient steps (PPO's update was the largest cost of a generator step). It costs
    steps but saves wall time on HalfCheetah-v4 (``benchmarks/results/airl_tuning.json``)."""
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
            positive(name, getattr(self, name))
        for name in ("ent_coef", "vf_coef"):
            positive(name, getattr(self, name), allow_zero=True)
        positive_int("n_steps", self.n_steps, maximum=MAX_ROUND_TIMESTEPS)
        for name in ("batch_size", "n_epochs"):
            positive_int(name, getattr(self, name))
        for name in ("gamma", "gae_lambda"):
            number(name, getattr(self, name), low=0.0, high=1.0)
        object.__setattr__(self, "net_arch", _sizes("net_arch", self.net_arch))
        number("log_std_init", self.log_std_init, low=-20.0, high=5.0, low_open=False)


@dataclass(frozen=True, kw_only=True)
class AIRLConfig(Replaceable):
    """One AIRL run through ``imitation`` with an SB3 PPO generator."""

    total_timesteps: int = 245_760
    """Generator env steps (60 rounds of 4,096 at the defaults). On HalfCheetah-v4 the
    generator's true return passes the demos' mean within this budget in every seed
    measured, where imitation's stock round at its tuned settings does not
    (``benchmarks/results/airl.json``). Raise it for harder envs."""
    n_envs: int = 16
    """Parallel generator envs, stepped in turn in this process. 16 (imitation's tuned
    value is 8): the policy's per-step forward pass is batched over twice the envs, for
    more generator steps/s with the same returns (HalfCheetah-v4,
    ``benchmarks/results/airl.json``)."""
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
    1.0.1). ``"algorithm1"`` measured better on HalfCheetah-v4
    (``benchmarks/results/airl_tuning.json``).
    With ``fast_round=False`` imitation's stock round runs its own order and this
    setting is ignored."""

    def __post_init__(self) -> None:
        boolean("fast_round", self.fast_round)
        choice("round_order", self.round_order, ("algorithm1", "imitation"))
        for name in ("total_timesteps", "n_disc_updates_per_round"):
            positive_int(name, getattr(self, name))
        positive_int("n_envs", self.n_envs, maximum=MAX_N_ENVS)
        positive_int("demo_batch_size", self.demo_batch_size, maximum=MAX_ROUND_TIMESTEPS)
        positive("disc_learning_rate", self.disc_learning_rate)
        boolean("normalize_reward", self.normalize_reward)
        torch_device("device", self.device)
        cap = self.gen_replay_buffer_capacity
        if cap is not None:
            positive_int("gen_replay_buffer_capacity", cap, maximum=MAX_ROUND_TIMESTEPS)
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
        if self.round_timesteps > MAX_ROUND_TIMESTEPS:
            raise ConfigError(
                f"one AIRL round (ppo.n_steps * n_envs = {self.ppo.n_steps:,} * {self.n_envs} = "
                f"{self.round_timesteps:,} steps) exceeds the cap of {MAX_ROUND_TIMESTEPS:,}: SB3's "
                "rollout buffer and imitation's replay buffer each hold a round in memory; "
                "lower ppo.n_steps or n_envs"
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


@dataclass(frozen=True, kw_only=True)
class RolloutConfig(Replaceable):
    """Rollouts of the degraded policies."""

    rollouts_per_level: int = 5
    """Full episodes collected at each degradation level ([SSRR]: 5)."""
    max_episode_steps: Optional[int] = None
    """Episode cap; ``None`` uses the env's own time limit (1000 for MuJoCo)."""
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    """``gymnasium.make`` keyword arguments for these rollouts only, over the fit's own
    ``env_kwargs`` (AIRL trains without them), e.g. ``{"reset_noise_scale": 1.0}`` on a
    MuJoCo task: the degraded policies start from more varied states. Measured in
    ``benchmarks/results/degradation_design/`` (docs/results.md): 10x the env's reset noise
    lifted held-out Pearson on HalfCheetah-v4, was mixed on Ant-v4 and lowered it on
    Walker2d-v4, so the default is none."""
    warmup_steps: int = 0
    """Uniform-random actions played from each rollout's reset state before the episode is
    recorded (:class:`~s3rr_gym.phase1.rollouts.RandomWarmup`; the degraded policies and the
    random level start from more varied states on any env with a bounded Box action space,
    not only those with a reset-noise argument). The warm-up steps the base env, so its time limit counts from the recorded
    start; a warm-up that ends the episode is drawn again from a new reset. ``0``: none
    (measured in ``benchmarks/results/degradation_design/``, docs/results.md)."""

    def __post_init__(self) -> None:
        positive_int("rollouts_per_level", self.rollouts_per_level, maximum=MAX_ROLLOUTS_PER_LEVEL)
        if self.max_episode_steps is not None:
            positive_int("max_episode_steps", self.max_episode_steps, maximum=MAX_EPISODE_STEPS)
        object.__setattr__(self, "env_kwargs", check_env_kwargs(self.env_kwargs, "RolloutConfig.env_kwargs"))
        object.__setattr__(self, "warmup_steps",
                           positive_int("warmup_steps", self.warmup_steps, allow_zero=True, maximum=MAX_EPISODE_STEPS))

    def __hash__(self) -> int:  # as hashable as before env_kwargs (a dict) was a field
        return hash((self.rollouts_per_level, self.max_episode_steps, repr(sorted(self.env_kwargs.items())),
                     self.warmup_steps))


@dataclass(frozen=True, kw_only=True)
class CurveConfig(Replaceable):
    """Phase 2: the fit of the degradation-performance curve (see :mod:`s3rr_gym.phase2.curve`)."""

    method: str = "sigmoid"
    """``"sigmoid"``: the sigmoid constrained to be non-increasing in eta with its
    inflection in [0, 1], replaced by a monotone (isotonic) curve when it does not fit;
    ``"sigmoid_unconstrained"``: the [SSRR] paper's free least-squares fit;
    ``"isotonic"``: always the isotonic (non-increasing) curve; ``"linear"``: targets
    falling evenly with eta over the means' range (the degrader's order alone)."""
    normalize: bool = True
    """Min-max normalise the per-level mean returns to [0, 1] before fitting ([SSRR])."""
    max_evaluations: int = 20_000
    """Function-evaluation budget of each least-squares fit."""
    min_r2: float = 0.5
    """The constrained sigmoid is used only when its r2 (fitted units, at the levels)
    reaches this; below it the isotonic curve is used."""
    max_spearman: float = -0.5
    """The level means count as monotone when Spearman rho(eta, mean) <= this (-1 = they
    fall monotonically); otherwise the sigmoid is not used and the curve says so."""
    max_steepness: float = 100.0
    """Bound on the constrained sigmoid's steepness |k| (per unit of eta)."""
    min_gap: float = 1e-6
    """Smallest drop of the constrained sigmoid between neighbouring levels, as a share of
    the means' range, for it to count as keeping their order; a (near-)step fit that gives
    neighbouring levels the same target is replaced by the isotonic curve."""
    min_range: float = 0.5
    """Share of the means' range the isotonic fallback must keep; when its pooled blocks
    span less (the means barely fall with eta) the targets fall linearly with eta over the
    data's range instead, so they are never near-flat unless the data are."""

    def __post_init__(self) -> None:
        choice("method", self.method, CURVE_FIT_METHODS)
        boolean("normalize", self.normalize)
        positive_int("max_evaluations", self.max_evaluations)
        positive("max_steepness", self.max_steepness)
        if not math.isfinite(self.max_steepness):
            raise ConfigError(f"max_steepness must be finite, got {self.max_steepness!r}")
        for name, lo in (("min_r2", -math.inf), ("max_spearman", -1.0), ("min_gap", 0.0),
                         ("min_range", 0.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= 1.0:
                raise ConfigError(f"{name} must be a number in [{lo:g}, 1], got {value!r}")


@dataclass(frozen=True, kw_only=True)
class RegressionConfig(Replaceable):
    """Phase 3: snippet regression of an ensemble of reward nets ([SSRR]'s, but 500 iterations)."""

    hidden_sizes: Tuple[int, ...] = (256, 256)
    """Hidden layer widths of each ensemble member (ReLU units; see ``negative_slope``)."""
    negative_slope: float = 0.0
    """The hidden units' slope below zero: 0 (default) is ReLU; a value in [1e-4, 1) makes them
    leaky ReLUs (``torch.nn.LeakyReLU``), whose returns keep changing with the input below
    their kink instead of running flat. Needs hidden layers. Saved with the reward. Measured on every
    ``standard_default*`` cell in ``benchmarks/results/refit_activation.json``
    (docs/results.md, "Phase 3's function class")."""
    init_std: float = 0.001
    """Std of the normal weight initialisation (biases start at 0)."""
    use_actions: bool = False
    """Feed (s, a) instead of s alone; the default is a state-only reward."""
    normalize_inputs: bool = False
    """Standardise inputs with a mean and std (stored with the reward); ``normalize_by``
    says whose. Off by default: on the standard profile's noise cells raw observations
    beat the dataset's standardisation in held-out Pearson in every fit
    (``benchmarks/results/refit_phase3.json``; docs/design.md, phase 3)."""
    normalize_by: str = "dataset"
    """``"dataset"``: every row phase 3 trains on (degradation data, and the demos when
    they join); ``"demos"``: the demos' rows only (needs ``use_demos``). Measured worse
    than both others on the same cells (``benchmarks/results/refit_phase3.json``)."""
    loss: str = "regression"
    """``"regression"`` (SSRR: snippet sums regressed on σ(η)), ``"ranking"``
    (D-REX/T-REX Bradley-Terry pairs) or ``"both"`` (regression + ``ranking_weight``
    × ranking)."""
    ranking_weight: float = 1.0
    """Weight of the ranking term when ``loss="both"``."""
    formulation: str = "prefix"
    """How a step computes its snippet sums: ``"gather"`` (SSRR: every snippet's
    states through the net, a fixed pool of ``n_snippets``) or ``"prefix"`` (a few
    whole trajectories through the net once, the snippets read off their prefix sums;
    fresh snippets every step). Same loss and gradient for the same snippets."""
    trajectories_per_batch: int = 1
    """``formulation="prefix"``: trajectories evaluated per step (the ranking loss
    uses ``trajectories_per_batch // 2`` pairs of them); the step's ``batch_size``
    snippets are drawn on them."""
    use_demos: bool = True
    """Add the demos (passed to ``regress(demos=...)``; ``fit`` passes them) as an extra
    level above every degraded one. They raise the held-out Pearson on HalfCheetah-v4
    (``benchmarks/results/regression.json``)."""
    demo_margin: float = 1.0
    """The demos' σ: max σ(levels) + demo_margin × (max − min σ(levels)): with 1, the demos
    sit as far above the best degraded level as it sits above the worst (the margins
    compared in ``benchmarks/results/regression.json``)."""
    flush_denormal: bool = True
    """Keep subnormal floats out of phase 3 (without it a member slows down as it trains;
    ``benchmarks/results/regression.json``):
    weights and Adam moments below 1e-20 in magnitude (dead units' weights, decayed by
    the L2 term) are zeroed after each step, and ``torch.set_flush_denormal`` is on
    during the regression (the caller's setting is restored)."""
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
    iterations: int = 500
    """Optimiser steps per ensemble member. [SSRR] trains 3,000 (``iterations=3000``). Past
    500 the reward ranks unseen behaviour worse on two of three envs: refitting the
    ``standard`` / ``standard_walker`` profiles' cells at 3 x 3,000 lost held-out Pearson on
    Ant-v4 and HalfCheetah-v4 and stopped beating AIRL's g in some Ant-v4 cells, while
    Walker2d-v4 gained a little (``benchmarks/results/refit_iterations.json``; docs/design.md,
    phase 3)."""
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
    survival_offset: Optional[float] = None
    """Added to every trajectory's normalised σ target (per step) so the learned reward
    is positive on every visited state and an episode that ends early (a fall) sums to
    less than one that runs on. ``None`` (default): 1.0 when some trajectory of the data
    (degraded or demo) ended by termination before the longest one, else 0 (fixed-length
    tasks such as HalfCheetah are unchanged). [SSRR] has none (0)."""
    torch_threads: Optional[int] = None
    """Deprecated: use ``S3RRRewardLearner(torch_threads=...)``, the one torch-threads
    setting of a fit. Still honoured (``torch.set_num_threads`` during the regression)
    when the learner's is left at ``"auto"``; setting it warns (``FutureWarning``)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", _sizes("hidden_sizes", self.hidden_sizes))
        object.__setattr__(self, "negative_slope", _slope("negative_slope", self.negative_slope, self.hidden_sizes))
        for name in ("init_std", "learning_rate", "target_scale"):
            positive(name, getattr(self, name))
        positive("l2", self.l2, allow_zero=True)
        boolean("use_actions", self.use_actions)
        boolean("normalize_inputs", self.normalize_inputs)
        if self.normalize_by not in ("dataset", "demos"):
            raise ConfigError(f"normalize_by must be 'dataset' or 'demos', got {self.normalize_by!r}")
        if self.normalize_by == "demos" and not self.use_demos:
            raise ConfigError("normalize_by='demos' needs use_demos=True (the demos must reach phase 3)")
        for name in (
            "snippet_min_length", "snippet_max_length", "batch_size", "iterations",
            "ranking_snippet_length",
        ):
            positive_int(name, getattr(self, name))
        positive_int("n_snippets", self.n_snippets, maximum=MAX_SNIPPETS)
        positive_int("ensemble_size", self.ensemble_size, maximum=MAX_ENSEMBLE_SIZE)
        rows = self.batch_size * max(self.snippet_max_length, 2 * self.ranking_snippet_length)
        if rows > MAX_BATCH_ROWS:
            raise ConfigError(
                f"a regression minibatch of batch_size * longest snippet = {rows:,} input rows "
                f"exceeds the cap of {MAX_BATCH_ROWS:,}; lower batch_size or snippet_max_length"
            )
        if self.snippet_max_length <= self.snippet_min_length:
            raise ConfigError(
                f"snippet_max_length ({self.snippet_max_length}) must exceed "
                f"snippet_min_length ({self.snippet_min_length})"
            )
        choice("loss", self.loss, ("regression", "ranking", "both"))
        choice("formulation", self.formulation, ("gather", "prefix"))
        positive_int("trajectories_per_batch", self.trajectories_per_batch)
        positive("ranking_weight", self.ranking_weight)
        positive("demo_margin", self.demo_margin, allow_zero=True)
        boolean("use_demos", self.use_demos)
        boolean("flush_denormal", self.flush_denormal)
        number("validation_fraction", self.validation_fraction, low=0.0, low_open=False, high=1.0, high_open=True)
        positive("ranking_min_eta_gap", self.ranking_min_eta_gap, allow_zero=True)
        if self.horizon is not None:
            positive_int("horizon", self.horizon)
        if self.survival_offset is not None:
            number("survival_offset", self.survival_offset, low=0.0, low_open=False, high=100.0, high_open=False)
        if self.torch_threads is not None:
            positive_int("torch_threads", self.torch_threads)
            warnings.warn(
                "RegressionConfig(torch_threads=...) is deprecated and will be removed; pass "
                "S3RRRewardLearner(torch_threads=...) (or torch_threads in a fit config file), "
                "which sets the threads of phase 1's levels and of the regression",
                FutureWarning, stacklevel=3,
            )


def config_to_dict(config: Any) -> Mapping[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass."""
    return dataclasses.asdict(config)
