"""A fast AIRL round: ``imitation``'s AIRL with batched reward labelling.

:class:`FastAIRL` is ``imitation``'s :class:`~imitation.algorithms.adversarial.airl.AIRL`
(its reward nets, its logit ``g(s) + γh(s') − h(s) − log π(a|s)`` and its binary
cross-entropy loss) driven through public methods only, with the per-step overheads
of the stock round removed:

* **Generator rewards in one batched pass.** Stock AIRL steps the generator through
  ``RewardVecEnvWrapper``, which calls the reward net once per env step (batch
  ``n_envs``). Here the generator steps a thin :class:`~s3rr_gym.phase1.vec_env.RolloutRecorder` that stores the
  transitions and hands PPO a zero reward; when the rollout is finished (SB3's
  ``on_rollout_end`` callback) the whole rollout is labelled in one call and PPO's
  returns and advantages are recomputed (``RolloutBuffer.compute_returns_and_advantage``).
  The timeout bootstrap SB3 adds to the buffer (γ·V(terminal obs)) is kept, because
  the learned reward is *added* to the buffer's rewards. With a normalised reward net
  the running output normalisation is applied as imitation's per-step wrapper does it
  (every step normalised with the statistics of the steps before it, then the
  statistics updated), from prefix sums, so both give the same rewards
  (``tests/test_airl_round.py``).
* **Expert batches from tensors.** The demos are flattened once into tensors; each
  discriminator update draws epochs of shuffled indices (``drop_last``, like
  imitation's ``DataLoader``) from an explicit ``np.random.Generator`` instead of
  collating ``demo_batch_size`` samples one at a time.
* **Discriminator batches without copies.** The ``[expert; generator]`` batch is
  gathered with ``index_select(..., out=...)`` straight into preallocated tensors;
  the generator replay buffer is a tensor ring filled from the recorder.
* **No per-step deep copies.** :class:`~s3rr_gym.phase1.vec_env.LeanVecEnv` steps the same envs as SB3's
  ``DummyVecEnv`` without deep-copying each step's infos; ``RolloutInfoWrapper`` is
  left out (its trajectories are unused here). Both leave the learning bit-identical.
* **Round order.** ``round_order="imitation"`` is imitation 1.0.1's round (the
  generator learns from the reward of the previous round's discriminator, then the
  discriminator trains on that rollout). ``"algorithm1"`` is AIRL's Algorithm 1 (and
  imitation's PR #731): collect a rollout, train the discriminator on it, label the
  rollout with the updated reward, then update PPO.

``s3rr_gym.phase1.airl.train_airl`` runs every AIRL of the package this way unless
``AIRLConfig(fast_round=False)``; AIRL subclasses (Noisy-AIRL) are combined with
:class:`FastAIRL` by :func:`fast_trainer_cls`.

Example (a budget of seconds; ``train_airl`` builds all of this from an
:class:`~s3rr_gym.config.AIRLConfig`):
    >>> import gymnasium as gym
    >>> from imitation.rewards.reward_nets import BasicShapedRewardNet
    >>> from imitation.util.logger import configure
    >>> from stable_baselines3 import PPO
    >>> from s3rr_gym.phase1.rollouts import random_episodes
    >>> from s3rr_gym.phase1.vec_env import LeanVecEnv
    >>> demos = random_episodes(lambda: gym.make("Pendulum-v1"), 2, seed=0)
    >>> venv = LeanVecEnv([gym.make("Pendulum-v1") for _ in range(2)])
    >>> net = BasicShapedRewardNet(venv.observation_space, venv.action_space)
    >>> ppo = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0)
    >>> trainer = FastAIRL(demonstrations=demos, demo_batch_size=64, venv=venv, gen_algo=ppo,
    ...                    reward_net=net, n_disc_updates_per_round=2, round_order="algorithm1",
    ...                    sample_seed=0, custom_logger=configure(format_strs=[]))
    >>> trainer.train(256)
    >>> ppo.num_timesteps
    256
"""

from __future__ import annotations

import functools
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np
import torch as th
import torch.nn.functional as F
from imitation.algorithms.adversarial.airl import AIRL
from imitation.algorithms.adversarial.common import compute_train_stats
from imitation.data import rollout as imit_rollout
from imitation.data import types
from imitation.rewards import reward_nets
from imitation.util import networks
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import VecEnv

from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.vec_env import RolloutRecorder

#: The round orders :class:`FastAIRL` knows.
ROUND_ORDERS = ("imitation", "algorithm1")


class _RolloutEndCallback(BaseCallback):
    """Hands the finished rollout to the trainer (SB3's public callback hook)."""

    def __init__(self, trainer: "FastAIRL"):
        super().__init__()
        self.trainer = trainer

    def _on_step(self) -> bool:  # SB3's abstract per-step hook: nothing to do per step
        return True

    def on_rollout_start(self) -> None:
        self.trainer.timings["rollout_started"] = time.perf_counter()

    def on_rollout_end(self) -> None:
        timings = self.trainer.timings
        timings["collect_s"] += time.perf_counter() - timings["rollout_started"]
        self.trainer.finish_rollout(self.model.rollout_buffer, self.locals["values"], self.locals["dones"])


def progressive_normalize(
    raw: np.ndarray, n_envs: int, *, mean: np.ndarray, var: np.ndarray, count: int, eps: float
) -> tuple:
    """Normalise rewards step by step as imitation's per-step reward wrapper does.

    ``raw`` holds ``steps * n_envs`` rewards in step-major order. Step ``t`` is
    normalised with the running statistics of ``(count, mean, var)`` merged with steps
    ``0 … t−1`` (Chan et al.'s merge, as ``RunningNorm.update_stats``); computed from
    prefix sums in float64 instead of a loop.

    Returns:
        ``(normalised rewards, shape (steps * n_envs,))`` and the statistics after the
        last step as ``(mean, var, count)``.
    """
    x = np.asarray(raw, np.float64).reshape(-1, n_envs)
    steps = len(x)
    m0, v0, c0 = float(np.asarray(mean).reshape(-1)[0]), float(np.asarray(var).reshape(-1)[0]), int(count)
    shift = m0 if c0 else float(x[0].mean())  # centre the sums for numerical stability
    xs = x - shift
    s1 = np.concatenate([[0.0], np.cumsum(xs.sum(axis=1))])[:steps]
    s2 = np.concatenate([[0.0], np.cumsum((xs * xs).sum(axis=1))])[:steps]
    n = c0 + n_envs * np.arange(steps, dtype=np.float64)
    d0 = m0 - shift
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = (c0 * d0 + s1) / n
        ex2 = (c0 * (v0 + d0 * d0) + s2) / n
    var_t = np.maximum(ex2 - mu * mu, 0.0)
    if c0 == 0:  # before any update RunningNorm is the identity (mean 0, var 1)
        mu[0], var_t[0] = d0, v0
    out = (x - (mu + shift)[:, None]) / np.sqrt(var_t + eps)[:, None]
    tot = c0 + n_envs * steps
    s1_all, s2_all = xs.sum(), (xs * xs).sum()
    mu_all = (c0 * d0 + s1_all) / tot
    var_all = max((c0 * (v0 + d0 * d0) + s2_all) / tot - mu_all * mu_all, 0.0)
    return out.reshape(-1), (mu_all + shift, var_all, tot)


def label_rollout_rewards(
    net: reward_nets.RewardNet,
    obs: np.ndarray,
    acts: np.ndarray,
    next_obs: np.ndarray,
    dones: np.ndarray,
    *,
    n_envs: int,
) -> np.ndarray:
    """The generator's rewards for a finished rollout, in one batched pass.

    Same values as imitation's per-step ``RewardVecEnvWrapper`` with
    ``net.predict_processed``: for a ``NormalizedRewardNet`` with a ``RunningNorm``
    output layer each step is normalised with the statistics of the steps before it
    (:func:`progressive_normalize`), and the layer's statistics are then updated with the
    whole rollout (one ``update_stats`` call, which equals the per-step updates up to
    float rounding). Any other reward net is called once on the whole rollout.

    Args:
        net: the reward net (imitation's ``reward_train``).
        obs, acts, next_obs, dones: the rollout flattened step-major
            (``steps * n_envs`` rows).
        n_envs: transitions per step.

    Returns:
        The rewards, shape ``(steps * n_envs,)``, float64.
    """
    if isinstance(net, reward_nets.NormalizedRewardNet) and isinstance(net.normalize_output_layer, networks.RunningNorm):
        raw = net.base.predict_processed(obs, acts, next_obs, dones)
        norm = net.normalize_output_layer
        rew, _ = progressive_normalize(
            raw, n_envs, mean=norm.running_mean.numpy(), var=norm.running_var.numpy(),
            count=int(norm.count), eps=norm.eps,
        )
        with th.no_grad():
            norm.update_stats(th.as_tensor(raw, dtype=norm.running_mean.dtype))
        return rew
    return np.asarray(net.predict_processed(obs, acts, next_obs, dones), dtype=np.float64)


class FastAIRL(AIRL):
    """imitation's AIRL with batched generator rewards and tensor-built batches.

    Args:
        round_order: ``"imitation"`` (generator, then discriminator) or
            ``"algorithm1"`` (rollout, discriminator on it, generator on the fresh
            reward), see the module docstring.
        sample_seed: seeds the expert and generator sampling of the discriminator.
        demonstrations, demo_batch_size, venv, gen_algo, reward_net: as for
            imitation's ``AIRL``. ``demonstrations`` must be a sequence of
            trajectories or a ``Transitions`` object (it is flattened into tensors).
        disc_opt_cls, disc_opt_kwargs: the discriminator's optimiser (imitation's
            defaults: Adam, its default learning rate).
        gen_replay_buffer_capacity: generator transitions kept for the discriminator
            (default: one round).
        **kwargs: passed to imitation's ``AIRL`` (e.g. ``n_disc_updates_per_round``,
            ``custom_logger``). ``demo_minibatch_size`` is not supported (each update
            is one batch).

    Example: see the module docstring (it trains one on Pendulum-v1).
    """

    def __init__(
        self,
        *,
        demonstrations: Any,
        demo_batch_size: int,
        venv: VecEnv,
        gen_algo: Any,
        reward_net: reward_nets.RewardNet,
        round_order: str = "imitation",
        sample_seed: int = 0,
        disc_opt_cls: type = th.optim.Adam,
        disc_opt_kwargs: Optional[Mapping[str, Any]] = None,
        gen_replay_buffer_capacity: Optional[int] = None,
        **kwargs: Any,
    ):
        if round_order not in ROUND_ORDERS:
            raise ConfigError(f"round_order must be one of {ROUND_ORDERS}, got {round_order!r}")
        if kwargs.get("demo_minibatch_size") not in (None, demo_batch_size):
            raise ConfigError(
                f"FastAIRL updates the discriminator on whole batches; demo_minibatch_size="
                f"{kwargs['demo_minibatch_size']!r} must be None or demo_batch_size ({demo_batch_size})"
            )
        self.round_order = round_order
        self.sample_rng = np.random.default_rng(sample_seed)
        self._expert: Optional[Dict[str, th.Tensor]] = None  # set by set_demonstrations
        super().__init__(
            demonstrations=demonstrations, demo_batch_size=demo_batch_size, venv=venv,
            gen_algo=gen_algo, reward_net=reward_net, disc_opt_cls=disc_opt_cls,
            disc_opt_kwargs=disc_opt_kwargs, gen_replay_buffer_capacity=gen_replay_buffer_capacity,
            **kwargs,
        )
        # The generator steps the recorder, not imitation's per-step reward wrapper.
        self.recorder = RolloutRecorder(self.venv)
        self.venv_train = self.recorder
        self.gen_algo.set_env(self.recorder)
        # Our own optimiser over the same parameters, with the same class and settings
        # (imitation's is a private attribute; it is never stepped here).
        self.disc_optimizer = disc_opt_cls(self.reward_train.parameters(), **dict(disc_opt_kwargs or {}))
        self.gen_capacity = int(gen_replay_buffer_capacity or self.gen_train_timesteps)
        self._gen: Optional[Dict[str, th.Tensor]] = None
        self._gen_next = 0
        self._gen_size = 0
        self._expert_order = np.empty(0, dtype=np.int64)
        self._batch: Optional[Dict[str, th.Tensor]] = None
        self.last_disc_stats: List[Mapping[str, float]] = []
        #: Discriminator updates done so far (the step of its log records).
        self.disc_steps = 0
        #: The latest rollout, flattened step-major: obs, acts, next_obs, dones, rews (true).
        self.last_rollout: Dict[str, np.ndarray] = {}
        self.rollout_stats: Dict[str, float] = {}
        self._callback = _RolloutEndCallback(self)
        #: Cumulative seconds: env + policy stepping (``collect_s``), batched labelling and
        #: PPO's return/advantage recomputation (``label_s``), discriminator updates
        #: (``disc_s``), whole rounds (``round_s``); PPO's update is the rest.
        self.timings: Dict[str, float] = {"collect_s": 0.0, "label_s": 0.0, "disc_s": 0.0, "round_s": 0.0}

    # -- data ---------------------------------------------------------------------
    def set_demonstrations(self, demonstrations: Any) -> None:
        """Keep imitation's loader (for callers that use it) and flatten the demos
        once into tensors for :meth:`train_disc`."""
        super().set_demonstrations(demonstrations)
        if isinstance(demonstrations, types.TransitionsMinimal):
            flat = demonstrations
        elif isinstance(demonstrations, Sequence) and demonstrations and isinstance(demonstrations[0], types.Trajectory):
            flat = imit_rollout.flatten_trajectories(list(demonstrations))
        else:
            raise ConfigError(
                "FastAIRL needs demonstrations as a sequence of Trajectory or a Transitions "
                f"object, got {type(demonstrations).__name__}"
            )
        if not isinstance(flat, types.Transitions):
            raise ConfigError("FastAIRL needs next observations and dones: pass trajectories or Transitions")
        if len(flat) < self.demo_batch_size:
            raise ConfigError(
                f"demo_batch_size={self.demo_batch_size} exceeds the {len(flat)} demo transitions"
            )
        self._expert = {
            "obs": th.tensor(np.asarray(flat.obs), dtype=th.float32),
            "acts": th.tensor(np.asarray(flat.acts), dtype=th.float32),
            "next_obs": th.tensor(np.asarray(flat.next_obs), dtype=th.float32),
            "dones": th.tensor(np.asarray(flat.dones), dtype=th.float32),
        }

    def _expert_indices(self) -> th.Tensor:
        n, b = len(self._expert["obs"]), self.demo_batch_size
        if len(self._expert_order) < b:  # a new epoch (the tail is dropped, like drop_last)
            self._expert_order = self.sample_rng.permutation(n)
        idx, self._expert_order = self._expert_order[:b], self._expert_order[b:]
        return th.from_numpy(np.ascontiguousarray(idx))

    def store_generator_samples(self, data: Mapping[str, np.ndarray]) -> None:
        """Put flattened generator transitions into the tensor replay ring."""
        n = len(data["obs"])
        if self._gen is None:
            self._gen = {
                k: th.zeros((self.gen_capacity,) + tuple(np.shape(data[k])[1:]), dtype=th.float32)
                for k in ("obs", "acts", "next_obs", "dones")
            }
        pos = (self._gen_next + np.arange(n)) % self.gen_capacity
        if n > self.gen_capacity:  # only the newest rows fit
            pos, sel = pos[-self.gen_capacity:], slice(n - self.gen_capacity, n)
        else:
            sel = slice(0, n)
        pos_t = th.from_numpy(pos)
        for k, t in self._gen.items():
            t.index_copy_(0, pos_t, th.as_tensor(np.asarray(data[k][sel], dtype=np.float32)))
        self._gen_next = int((self._gen_next + n) % self.gen_capacity)
        self._gen_size = min(self._gen_size + n, self.gen_capacity)

    # -- rewards ------------------------------------------------------------------
    def label_rewards(
        self, obs: np.ndarray, acts: np.ndarray, next_obs: np.ndarray, dones: np.ndarray, *, n_envs: int
    ) -> np.ndarray:
        """The generator's rewards for a finished rollout (:func:`label_rollout_rewards`
        with ``reward_train``)."""
        return label_rollout_rewards(self.reward_train, obs, acts, next_obs, dones, n_envs=n_envs)

    def finish_rollout(self, rollout_buffer: RolloutBuffer, last_values: th.Tensor, dones: np.ndarray) -> None:
        """Called at SB3's rollout end: store the rollout for the discriminator,
        (``algorithm1``: train the discriminator on it), label it, and recompute PPO's
        returns and advantages."""
        data = self.recorder.pop()
        steps, n_envs = data["dones"].shape
        if (steps, n_envs) != rollout_buffer.rewards.shape:
            raise RuntimeError(
                f"recorded rollout {(steps, n_envs)} does not match PPO's buffer {rollout_buffer.rewards.shape}"
            )
        flat = {k: v.reshape((steps * n_envs,) + v.shape[2:]) for k, v in data.items()}
        self.last_rollout = flat
        self.store_generator_samples(flat)
        if self.round_order == "algorithm1":
            self.last_disc_stats = self._disc_updates()
        t0 = time.perf_counter()
        rew = self.label_rewards(flat["obs"], flat["acts"], flat["next_obs"], flat["dones"], n_envs=n_envs)
        rollout_buffer.rewards += rew.reshape(steps, n_envs).astype(np.float32)
        rollout_buffer.compute_returns_and_advantage(last_values=last_values, dones=dones)
        self.timings["label_s"] += time.perf_counter() - t0
        self.rollout_stats = {
            "true_reward_per_step": float(data["rews"].mean()),
            "learned_reward_mean": float(rew.mean()),
        }

    # -- the round ------------------------------------------------------------------
    def train_gen(self, total_timesteps: Optional[int] = None, learn_kwargs: Optional[Mapping] = None) -> None:
        """PPO on the recorder; every finished rollout is labelled in one pass."""
        total_timesteps = self.gen_train_timesteps if total_timesteps is None else total_timesteps
        kwargs = dict(learn_kwargs or {})
        extra = kwargs.pop("callback", None)
        callback = self._callback if extra is None else CallbackList([self._callback, extra])
        if self.round_order == "imitation":
            with self.logger.accumulate_means("gen"):
                self.gen_algo.learn(total_timesteps=total_timesteps, reset_num_timesteps=False, callback=callback, **kwargs)
        else:  # the discriminator trains (and logs under "disc") inside the rollout
            self.gen_algo.learn(total_timesteps=total_timesteps, reset_num_timesteps=False, callback=callback, **kwargs)

    def train_disc(
        self, *, expert_samples: Optional[Mapping] = None, gen_samples: Optional[Mapping] = None
    ) -> Mapping[str, float]:
        """One discriminator update on ``[expert; generator]`` rows (imitation's loss).

        Without arguments, ``demo_batch_size`` expert rows come from the demo tensors
        and as many generator rows (uniform, with replacement, like imitation's replay
        buffer) from the generator ring; given samples (mappings of arrays or tensors)
        are used as they are.
        """
        b = self.demo_batch_size
        batch = self._batch_buffers()
        with th.no_grad():
            self._fill(batch, 0, expert_samples, self._expert, self._expert_indices if expert_samples is None else None)
            if gen_samples is None and self._gen_size == 0:
                raise RuntimeError("No generator samples for training. Call `train_gen()` first.")
            gen_idx = None
            if gen_samples is None:
                gen_idx = lambda: th.from_numpy(self.sample_rng.integers(0, self._gen_size, size=b))  # noqa: E731
            self._fill(batch, b, gen_samples, self._gen, gen_idx)
            _, log_prob, _ = self.policy.evaluate_actions(batch["obs"], batch["acts"])
            log_prob = log_prob.reshape(-1)
        state, action, next_state, done = self.reward_train.preprocess(
            batch["obs"], batch["acts"], batch["next_obs"], batch["dones"]
        )
        logits = self.logits_expert_is_high(state, action, next_state, done, log_prob)
        loss = F.binary_cross_entropy_with_logits(logits, batch["labels"])
        self.disc_optimizer.zero_grad()
        loss.backward()
        self.disc_optimizer.step()
        with th.no_grad():
            stats = compute_train_stats(logits.detach(), batch["labels"], loss.detach())
        self.disc_steps += 1
        with self.logger.accumulate_means("disc"):  # the same log layout as imitation's
            for k, v in stats.items():
                self.logger.record(k, v)
            self.logger.dump(self.disc_steps)
        return stats

    def _batch_buffers(self) -> Dict[str, th.Tensor]:
        if self._batch is None:
            b, e = self.demo_batch_size, self._expert
            self._batch = {k: th.empty((2 * b,) + tuple(e[k].shape[1:]), dtype=th.float32) for k in e}
            self._batch["labels"] = th.cat([th.ones(b), th.zeros(b)])
        return self._batch

    def _fill(self, batch, start, given, store, draw) -> None:
        b = self.demo_batch_size
        if given is not None:
            if len(given["obs"]) != b:
                raise ValueError(f"need exactly demo_batch_size={b} samples, got {len(given['obs'])}")
            for k in ("obs", "acts", "next_obs", "dones"):
                rows = batch[k][start:start + b]
                value = given[k] if th.is_tensor(given[k]) else np.asarray(given[k])
                rows.copy_(th.as_tensor(value).reshape(rows.shape))
            return
        idx = draw()
        for k in ("obs", "acts", "next_obs", "dones"):
            th.index_select(store[k], 0, idx, out=batch[k][start:start + b])

    def _disc_updates(self) -> List[Mapping[str, float]]:
        t0 = time.perf_counter()
        stats = []
        with networks.training(self.reward_train):
            for _ in range(self.n_disc_updates_per_round):
                stats.append(self.train_disc())
        self.timings["disc_s"] += time.perf_counter() - t0
        return stats

    def train_round(self) -> List[Mapping[str, float]]:
        """One AIRL round of ``gen_train_timesteps`` generator steps in ``round_order``;
        returns the discriminator statistics of its updates."""
        t0 = time.perf_counter()
        self.train_gen(self.gen_train_timesteps)
        if self.round_order == "imitation":
            self.last_disc_stats = self._disc_updates()
        self.timings["round_s"] += time.perf_counter() - t0
        self.logger.dump(self.gen_algo.num_timesteps)
        return self.last_disc_stats

    def train(self, total_timesteps: int, callback: Optional[Any] = None) -> None:
        """Rounds until another would exceed ``total_timesteps``; ``callback(round)``
        after each (as imitation's ``train``)."""
        n_rounds = total_timesteps // self.gen_train_timesteps
        if n_rounds < 1:
            raise ConfigError(
                f"total_timesteps={total_timesteps} is less than one round ({self.gen_train_timesteps})"
            )
        for r in range(n_rounds):
            self.train_round()
            if callback is not None:
                callback(r)



@functools.lru_cache(maxsize=None)
def fast_trainer_cls(trainer_cls: type) -> type:
    """The class that runs ``trainer_cls``'s AIRL with :class:`FastAIRL`'s round.

    ``AIRL`` itself maps to :class:`FastAIRL`; a :class:`FastAIRL` subclass is returned
    as it is; any other ``AIRL`` subclass (e.g. Noisy-AIRL, which overrides the public
    ``train_disc`` / ``logits_expert_is_high``) is combined with it as
    ``class Fast<Name>(trainer_cls, FastAIRL)``, so its overrides run on top of the fast
    round.

    Raises:
        ConfigError: ``trainer_cls`` is not an ``AIRL`` subclass.
    """
    if not (isinstance(trainer_cls, type) and issubclass(trainer_cls, AIRL)):
        raise ConfigError(
            f"trainer_cls must be imitation's AIRL or a subclass of it, got {trainer_cls!r}"
        )
    if issubclass(trainer_cls, FastAIRL):
        return trainer_cls
    if trainer_cls is AIRL:
        return FastAIRL
    return type(f"Fast{trainer_cls.__name__}", (trainer_cls, FastAIRL), {"__module__": trainer_cls.__module__})
