"""Noisy-AIRL (SSRR's strongest initial-IRL baseline) on top of ``imitation``'s AIRL.

The generator collects its rollouts from parallel envs that each act ε-greedy with
their own ε (SSRR: 0, 0, 0, 0, 0, 0.05, 0.10, 0.15, 0.20, 0.25): with probability ε
the env executes a uniform random action from the action box instead of the
policy's. As in the SSRR reference code (its ``NoisySampler`` keeps the policy's
actions, its ``NoisyAIRL`` weights the loss), every transition stores the action the
*policy sampled* — PPO learns from it, and the discriminator scores it — and the
discriminator's policy-sample term is weighted by

    w = π(a|s) / (ε·U + (1 − ε)·π(a|s)),   U = 1 / ∏(high − low),

U the uniform density of the action box (SSRR: 0.5^d for [−1, 1]^d). Expert samples
and ε = 0 samples have w = 1, so with all ε = 0 this is plain AIRL.

Public extension points used: ``imitation``'s AIRL takes any ``VecEnv``, so
:class:`NoisyActionVecWrapper` does the ε replacement and records each transition
with its ε; :class:`NoisyAIRL` overrides the public ``train_disc`` (which accepts
``gen_samples``) to hand the discriminator generator samples whose ε it knows, and
the public ``logits_expert_is_high`` to apply the weight (see its comment).
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Sequence

import gymnasium as gym
import numpy as np
import torch as th
from imitation.algorithms.adversarial.airl import AIRL
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from s3rr_gym.errors import ConfigError

#: [SSRR] the ε of the 10 generator envs.
SSRR_NOISY_EPSILONS = (0.0, 0.0, 0.0, 0.0, 0.0, 0.05, 0.10, 0.15, 0.20, 0.25)
#: Info keys the wrapper adds to every step's info dict.
EPSILON_KEY = "s3rr_noisy_epsilon"
REPLACED_KEY = "s3rr_action_replaced"


def check_epsilons(epsilons: Sequence[float]) -> tuple:
    """Validate per-env ε values (each in [0, 1), at least one)."""
    try:
        values = tuple(float(e) for e in epsilons)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"noisy epsilons must be numbers in [0, 1), got {epsilons!r}") from exc
    if not values or any(not 0.0 <= e < 1.0 for e in values):
        raise ConfigError(f"noisy epsilons must be at least one number in [0, 1), got {epsilons!r}")
    return values


def uniform_density(space: gym.spaces.Box) -> float:
    """U = 1 / ∏(high − low) of a bounded ``Box``."""
    if not isinstance(space, gym.spaces.Box) or not space.is_bounded("both"):
        raise ConfigError(f"Noisy-AIRL needs a bounded Box action space, got {space}")
    return float(1.0 / np.prod(np.asarray(space.high, np.float64) - np.asarray(space.low, np.float64)))


def noisy_importance_weights(log_prob: th.Tensor, epsilon: th.Tensor, density: float) -> th.Tensor:
    """w = π / (ε·U + (1 − ε)·π) from log π, computed in log space.

    Args:
        log_prob: log π(a|s) of the stored (policy-sampled) actions.
        epsilon: each sample's ε (0 for expert samples), same shape.
        density: U, the uniform density of the action box.
    """
    log_prob = log_prob.to(th.float64)
    eps = th.as_tensor(epsilon, dtype=th.float64, device=log_prob.device)
    mix = th.logaddexp(th.log(eps) + float(np.log(density)), th.log1p(-eps) + log_prob)
    return th.exp(log_prob - mix)


class NoisyActionVecWrapper(VecEnvWrapper):
    """Env ``i`` executes a uniform random action with probability ``epsilons[i]``.

    The wrappers above (imitation's buffer, hence PPO and the discriminator) keep the
    action the policy chose; this wrapper also records every transition
    ``(obs, policy action, next obs, done, ε)`` in a ring buffer of ``capacity``
    rows, and adds ``s3rr_noisy_epsilon`` / ``s3rr_action_replaced`` to each info.

    Args:
        venv: the generator's vectorised env (``len(epsilons)`` envs).
        epsilons: ε of each env.
        seed: seeds the ε coins and the random actions.
        capacity: rows kept (set later, before the first step, when ``None``).
    """

    def __init__(self, venv: VecEnv, epsilons: Sequence[float], *, seed: int, capacity: Optional[int] = None):
        super().__init__(venv)
        self.epsilons = np.asarray(check_epsilons(epsilons), dtype=np.float64)
        if len(self.epsilons) != venv.num_envs:
            raise ConfigError(
                f"Noisy-AIRL needs one epsilon per generator env: {len(self.epsilons)} epsilons "
                f"{tuple(self.epsilons)} for {venv.num_envs} envs (set AIRLConfig.n_envs="
                f"{len(self.epsilons)})"
            )
        self.density = uniform_density(venv.action_space)
        self.rng = np.random.default_rng(seed)
        self.capacity = capacity
        self._obs: Optional[np.ndarray] = None
        self._acts: Optional[np.ndarray] = None
        self._rows: Optional[Dict[str, np.ndarray]] = None
        self._next = 0
        self._size = 0

    def reset(self, **kwargs: Any):
        obs = self.venv.reset(**kwargs)
        self._obs = np.array(obs, copy=True)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._acts = np.array(actions, copy=True)
        executed = np.array(actions, copy=True)  # the buffers above hold `actions` itself
        self._replaced = self.rng.random(self.num_envs) < self.epsilons
        n = int(self._replaced.sum())
        if n:
            space = self.action_space
            executed[self._replaced] = self.rng.uniform(space.low, space.high, size=(n,) + space.shape)
        self.venv.step_async(executed)

    def step_wait(self):
        obs, rews, dones, infos = self.venv.step_wait()
        next_obs = np.array(obs, copy=True)
        for i, info in enumerate(infos):
            if dones[i] and "terminal_observation" in info:
                next_obs[i] = info["terminal_observation"]
            info[EPSILON_KEY] = float(self.epsilons[i])
            info[REPLACED_KEY] = bool(self._replaced[i])
        self._record(self._obs, self._acts, next_obs, np.asarray(dones, dtype=bool))
        self._obs = np.array(obs, copy=True)
        return obs, rews, dones, infos

    def _record(self, obs, acts, next_obs, dones) -> None:
        if self.capacity is None:
            raise RuntimeError("NoisyActionVecWrapper.capacity must be set before stepping")
        if self._rows is None:
            self._rows = {
                "obs": np.zeros((self.capacity,) + obs.shape[1:], obs.dtype),
                "acts": np.zeros((self.capacity,) + acts.shape[1:], np.float32),
                "next_obs": np.zeros((self.capacity,) + obs.shape[1:], obs.dtype),
                "dones": np.zeros(self.capacity, bool),
                "epsilon": np.zeros(self.capacity, np.float64),
            }
        for i in range(self.num_envs):
            j = self._next
            self._rows["obs"][j] = obs[i]
            self._rows["acts"][j] = acts[i]
            self._rows["next_obs"][j] = next_obs[i]
            self._rows["dones"][j] = dones[i]
            self._rows["epsilon"][j] = self.epsilons[i]
            self._next = (j + 1) % self.capacity
            self._size = min(self._size + 1, self.capacity)

    def size(self) -> int:
        """Transitions recorded (at most ``capacity``)."""
        return self._size

    def sample(self, n: int) -> Dict[str, np.ndarray]:
        """``n`` recorded transitions drawn uniformly with replacement (as imitation's
        replay buffer does), with their ε under ``"epsilon"``."""
        if self._size == 0:
            raise RuntimeError("no generator samples recorded yet; call train_gen() first")
        idx = self.rng.integers(0, self._size, size=n)
        return {k: v[idx] for k, v in self._rows.items()}


class NoisyAIRL(AIRL):
    """imitation's AIRL with SSRR's noisy generator and importance-weighted discriminator.

    Args:
        noise_epsilons: ε of each generator env (``venv.num_envs`` of them).
        noise_seed: seeds the ε coins, the random actions and the sampling of
            generator transitions for the discriminator.
        venv: the generator env; it is wrapped in a :class:`NoisyActionVecWrapper`.
        **kwargs: as for ``imitation``'s ``AIRL``.

    Example:
        >>> import gymnasium as gym
        >>> from s3rr_gym.config import AIRLConfig, PPOConfig
        >>> from s3rr_gym.phase1.airl import train_airl
        >>> from s3rr_gym.phase1.rollouts import random_episodes
        >>> demos = random_episodes(lambda: gym.make("Pendulum-v1"), 2, seed=0)
        >>> config = AIRLConfig(total_timesteps=256, n_envs=2, demo_batch_size=64,
        ...                     ppo=PPOConfig(n_steps=64, batch_size=64))
        >>> run = train_airl(demos, "Pendulum-v1", config, seed=0, trainer_cls=NoisyAIRL,
        ...                  trainer_kwargs={"noise_epsilons": [0.0, 0.5], "noise_seed": 0})
        >>> run.policy.num_timesteps
        256

        (SSRR's 20 generator envs use :data:`SSRR_NOISY_EPSILONS`, one ε each.)
    """

    def __init__(self, *, noise_epsilons: Sequence[float], noise_seed: int = 0, venv: VecEnv, **kwargs: Any):
        noisy = NoisyActionVecWrapper(venv, noise_epsilons, seed=noise_seed)
        super().__init__(venv=noisy, **kwargs)
        self.noisy_venv = noisy
        capacity = kwargs.get("gen_replay_buffer_capacity")
        # imitation's documented default capacity: one round of generator samples.
        noisy.capacity = int(capacity if capacity is not None else self.gen_train_timesteps)
        self._pending: Optional[Dict[str, Any]] = None

    def train_disc(
        self, *, expert_samples: Optional[Mapping] = None, gen_samples: Optional[Mapping] = None
    ) -> Mapping[str, float]:
        """One discriminator update; generator samples come from the noisy recorder
        (so their ε is known) unless given, in which case an ``"epsilon"`` entry is
        used when present (ε = 0 otherwise)."""
        if gen_samples is None:
            gen_samples = self.noisy_venv.sample(self.demo_batch_size)
        eps = gen_samples.get("epsilon")
        eps = np.zeros(len(gen_samples["acts"])) if eps is None else np.asarray(eps, np.float64)
        self._pending = {"acts": np.asarray(gen_samples["acts"]), "epsilon": eps, "cursor": 0, "weights": []}
        try:
            stats = dict(super().train_disc(expert_samples=expert_samples, gen_samples=gen_samples))
        finally:
            pending, self._pending = self._pending, None
        if pending["weights"]:
            w = th.cat(pending["weights"])
            stats["noisy_weight_mean"] = float(w.mean())
            stats["noisy_weight_min"] = float(w.min())
        return stats

    def logits_expert_is_high(
        self,
        state: th.Tensor,
        action: th.Tensor,
        next_state: th.Tensor,
        done: th.Tensor,
        log_policy_act_prob: Optional[th.Tensor] = None,
    ) -> th.Tensor:
        logits = super().logits_expert_is_high(state, action, next_state, done, log_policy_act_prob)
        pending = self._pending
        if pending is None:  # not called from train_disc: no weights to apply
            return logits
        # imitation's train_disc minimises the mean of BCE(logits, label) and has no
        # per-sample weight argument; overriding it would copy its body. For a
        # generator sample (label 0) the loss is softplus(l), so returning
        # l' = l.detach() + w * (l - l.detach()) keeps every logit's value (and
        # imitation's accuracy statistics) while the gradient becomes
        # w * d softplus(l) — exactly SSRR's weighted term. Expert rows get w = 1.
        # imitation builds each minibatch as [expert rows; generator rows]; the check
        # below confirms that layout against the actions we handed it.
        m = len(logits) // 2
        start = pending["cursor"]
        expected = th.as_tensor(pending["acts"][start:start + m], dtype=action.dtype, device=action.device)
        if len(logits) % 2 or not th.equal(action[m:].reshape(expected.shape), expected):
            raise RuntimeError(
                "NoisyAIRL: imitation's discriminator batch is not [expert; generator] rows in "
                "the order given; the importance weights cannot be matched to their samples"
            )
        pending["cursor"] = start + m
        eps = np.concatenate([np.zeros(m), pending["epsilon"][start:start + m]])
        w = noisy_importance_weights(log_policy_act_prob, th.as_tensor(eps), self.noisy_venv.density)
        pending["weights"].append(w[m:].detach())
        w = w.to(logits.dtype)
        return logits.detach() + w * (logits - logits.detach())
