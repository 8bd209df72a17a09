"""One AIRL run through ``imitation`` with an SB3 PPO generator, from a config.

Only public hooks are used: ``AIRL.train_gen`` / ``AIRL.train_disc`` drive the rounds
(so progress and logging are ours), SB3's ``policy_kwargs`` carries any optimiser
change, and the reference reward is the state-only base term g(s) of imitation's
shaped reward net. By default (``AIRLConfig.fast_round``) the rounds run through
:class:`~s3rr_gym.phase1.airl_round.FastAIRL` (imitation's AIRL with batched reward
labelling); ``fast_round=False`` runs imitation's stock round.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

import gymnasium as gym
import numpy as np
import torch as th
from imitation.algorithms.adversarial.airl import AIRL
from imitation.data.types import Trajectory
from imitation.data.wrappers import RolloutInfoWrapper
from imitation.policies.base import NormalizeFeaturesExtractor
from imitation.rewards import reward_nets
from imitation.util import logger as imit_logger
from imitation.util import networks
from imitation.util.util import make_vec_env
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv

from s3rr_gym.config import AIRLConfig
from s3rr_gym.logs import current_metrics
from s3rr_gym.phase1.airl_round import LeanVecEnv, fast_trainer_cls

RoundCallback = Callable[[int, int], None]
"""Called as ``callback(round_done, n_rounds)`` after every AIRL round."""


class ReferenceReward:
    """A state-only reward g(s) that scores trajectories (the SSRR initial reward).

    Wraps the base term of AIRL's shaped reward net, in eval mode, so scoring never
    updates its input normalisation.

    Example:
        >>> run = train_airl(demos, "HalfCheetah-v4", AIRLConfig(), seed=0)  # doctest: +SKIP
        >>> run.reference_reward.trajectory_return(traj)  # doctest: +SKIP
    """

    def __init__(self, net: reward_nets.RewardNet):
        self.net = net.eval()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """g(s) for a batch of states, shape ``(n,)``."""
        obs = np.asarray(obs, dtype=np.float32)
        n = len(obs)
        acts = np.zeros((n,) + self.net.action_space.shape, dtype=np.float32)
        with th.no_grad(), networks.evaluating(self.net):
            state, action, next_state, done = self.net.preprocess(obs, acts, obs, np.zeros(n, dtype=bool))
            return self.net(state, action, next_state, done).cpu().numpy().astype(np.float64)

    def trajectory_return(self, traj: Trajectory) -> float:
        """Σ_t g(s_t) over the states where actions were taken."""
        return float(np.sum(self(np.asarray(traj.obs)[:-1])))

    def state_dict(self) -> Dict[str, th.Tensor]:
        return self.net.state_dict()


@dataclass(frozen=True)
class AIRLRun:
    """The outcome of one AIRL run.

    Attributes:
        policy: the trained SB3 generator (stochastic PPO policy).
        reward_net: imitation's full (shaped, normalised) discriminator reward net.
        reference_reward: its state-only base term g(s).
        stats: plain numbers: timesteps, rounds, wall time, final discriminator stats.
        reward_net_spec: how ``reward_net`` was built (see :func:`reward_net_spec`), so the
            run can be rebuilt from plain tensors (worker processes, checkpoints);
            ``None`` for a run built some other way (it then cannot be serialised).
    """

    policy: BaseAlgorithm
    reward_net: reward_nets.RewardNet
    reference_reward: ReferenceReward
    stats: Mapping[str, Any]
    reward_net_spec: Optional[Mapping[str, Any]] = None


def make_env_fn(env_id: str, env_kwargs: Optional[Mapping[str, Any]]) -> Callable[[], gym.Env]:
    """A zero-argument factory for the env (used for rollouts and wrappers)."""
    kwargs = dict(env_kwargs or {})
    return lambda: gym.make(env_id, **kwargs)


def build_reward_net(
    observation_space: gym.Space,
    action_space: gym.Space,
    config: AIRLConfig,
    *,
    reward_hid_sizes: Optional[Sequence[int]] = None,
    potential_hid_sizes: Optional[Sequence[int]] = None,
) -> reward_nets.RewardNet:
    """AIRL's discriminator reward: g(s) + γ h(s') − h(s), optionally normalised.

    g is state-only (``use_action=False``) so it can score any trajectory; the shaping
    discount is the PPO γ (imitation's default of 0.99 would silently differ).
    """
    spec = reward_net_spec(config, reward_hid_sizes=reward_hid_sizes, potential_hid_sizes=potential_hid_sizes)
    return reward_net_from_spec(observation_space, action_space, spec)


def reward_net_spec(
    config: AIRLConfig,
    *,
    reward_hid_sizes: Optional[Sequence[int]] = None,
    potential_hid_sizes: Optional[Sequence[int]] = None,
) -> Dict[str, Any]:
    """The plain (JSON-able) description of the reward net :func:`build_reward_net` makes."""
    return {
        "kind": "basic_shaped",
        "reward_hid_sizes": [int(h) for h in (reward_hid_sizes or config.reward_hid_sizes)],
        "potential_hid_sizes": [int(h) for h in (potential_hid_sizes or config.potential_hid_sizes)],
        "discount_factor": float(config.ppo.gamma),
        "normalize_reward": bool(config.normalize_reward),
    }


def reward_net_from_spec(
    observation_space: gym.Space, action_space: gym.Space, spec: Mapping[str, Any]
) -> reward_nets.RewardNet:
    """A fresh reward net as described by :func:`reward_net_spec` (load weights after)."""
    if spec.get("kind") != "basic_shaped":
        raise ValueError(f"unknown reward net kind {spec.get('kind')!r}; known: 'basic_shaped'")
    net: reward_nets.RewardNet = reward_nets.BasicShapedRewardNet(
        observation_space,
        action_space,
        reward_hid_sizes=tuple(spec["reward_hid_sizes"]),
        potential_hid_sizes=tuple(spec["potential_hid_sizes"]),
        use_state=True,
        use_action=False,
        use_next_state=False,
        use_done=False,
        discount_factor=float(spec["discount_factor"]),
        normalize_input_layer=networks.RunningNorm,
    )
    if spec["normalize_reward"]:
        net = reward_nets.NormalizedRewardNet(net, normalize_output_layer=networks.RunningNorm)
    return net


def base_reward_term(net: reward_nets.RewardNet) -> reward_nets.RewardNet:
    """The innermost (unshaped, unnormalised) net: AIRL's g(s)."""
    while isinstance(net, reward_nets.RewardNetWrapper) or isinstance(net, reward_nets.ShapedRewardNet):
        net = net.base
    return net


def train_airl(
    demos: Sequence[Trajectory],
    env_id: str,
    config: AIRLConfig,
    *,
    seed: int,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    policy_net_arch: Optional[Sequence[int]] = None,
    reward_hid_sizes: Optional[Sequence[int]] = None,
    potential_hid_sizes: Optional[Sequence[int]] = None,
    policy_kwargs: Optional[Mapping[str, Any]] = None,
    trainer_cls: type = AIRL,
    trainer_kwargs: Optional[Mapping[str, Any]] = None,
    venv_post_wrappers: Sequence[Callable[[gym.Env, int], gym.Env]] = (),
    round_callback: Optional[RoundCallback] = None,
    log_dir: Optional[str] = None,
    learner_hook: Optional[Callable[[BaseAlgorithm], None]] = None,
) -> AIRLRun:
    """Run AIRL on ``demos`` and return the generator and the reward.

    Args:
        demos: validated expert trajectories.
        env_id: a registered Gymnasium id.
        config: the AIRL / PPO settings.
        seed: seeds the env, the networks and the samplers.
        env_kwargs: passed to ``gym.make``.
        policy_net_arch: overrides ``config.ppo.net_arch`` (model-capacity degrader).
        reward_hid_sizes, potential_hid_sizes: override the discriminator's widths.
        policy_kwargs: extra SB3 ``policy_kwargs`` (e.g. an ``optimizer_class``).
        trainer_cls, trainer_kwargs: an AIRL subclass and its extra arguments
            (Noisy-AIRL). With ``config.fast_round`` the class runs with
            :class:`~s3rr_gym.phase1.airl_round.FastAIRL`'s round
            (:func:`~s3rr_gym.phase1.airl_round.fast_trainer_cls`).
        venv_post_wrappers: extra per-env wrappers of the generator env.
        round_callback: progress hook, ``callback(round_done, n_rounds)``.
        log_dir: folder for imitation's logs (a temporary one when ``None``).
        learner_hook: called with the PPO generator right after it is built, before
            any training (e.g. to point an L1 optimiser at the actor's weights).
    """
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    th.manual_seed(seed)
    fast = config.fast_round
    if fast:
        trainer_cls = fast_trainer_cls(trainer_cls)
    # The fast round records its own transitions; imitation's stock round needs
    # RolloutInfoWrapper's trajectories.
    post = list(venv_post_wrappers) if fast else [lambda env, _: RolloutInfoWrapper(env), *venv_post_wrappers]
    make_kwargs = dict(env_kwargs or {})
    # imitation's make_vec_env passes max_episode_steps to gym.make itself
    max_steps = make_kwargs.pop("max_episode_steps", None)
    venv = make_vec_env(
        env_id, rng=rng, n_envs=config.n_envs, post_wrappers=post,
        env_make_kwargs=make_kwargs, max_episode_steps=max_steps,
    )
    if fast and isinstance(venv, DummyVecEnv) and isinstance(venv.observation_space, gym.spaces.Box):
        venv = LeanVecEnv(venv.envs)  # the same envs, stepped without deep-copying infos
    n_transitions = sum(len(t) for t in demos)
    demo_batch = min(config.demo_batch_size, n_transitions)
    ppo = config.ppo
    pk: Dict[str, Any] = dict(
        net_arch=list(policy_net_arch or ppo.net_arch),
        features_extractor_class=NormalizeFeaturesExtractor,
        features_extractor_kwargs=dict(normalize_class=networks.RunningNorm),
        log_std_init=float(ppo.log_std_init),
    )
    pk.update(policy_kwargs or {})
    learner = PPO(
        "MlpPolicy", venv, policy_kwargs=pk, seed=seed, device=config.device, verbose=0,
        learning_rate=ppo.learning_rate, n_steps=ppo.n_steps, batch_size=ppo.batch_size,
        n_epochs=ppo.n_epochs, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda,
        clip_range=ppo.clip_range, ent_coef=ppo.ent_coef, vf_coef=ppo.vf_coef,
        max_grad_norm=ppo.max_grad_norm,
    )
    if learner_hook is not None:
        learner_hook(learner)
    reward_net = build_reward_net(
        venv.observation_space, venv.action_space, config,
        reward_hid_sizes=reward_hid_sizes, potential_hid_sizes=potential_hid_sizes,
    ).to(config.device)
    capacity = config.gen_replay_buffer_capacity or max(config.round_timesteps, demo_batch)
    with tempfile.TemporaryDirectory(prefix="s3rr-airl-") as tmp:
        folder, formats = log_dir or tmp, []
        metrics = current_metrics()  # a fit with tensorboard_log: imitation writes TensorBoard scalars
        if metrics is not None:
            folder, formats = log_dir or str(metrics.new_run_folder("airl")), ["tensorboard"]
        trainer = trainer_cls(
            demonstrations=list(demos),
            demo_batch_size=demo_batch,
            gen_replay_buffer_capacity=capacity,
            n_disc_updates_per_round=config.n_disc_updates_per_round,
            venv=venv,
            gen_algo=learner,
            reward_net=reward_net,
            disc_opt_kwargs=dict(lr=config.disc_learning_rate),
            custom_logger=imit_logger.configure(folder, format_strs=formats),
            log_dir=folder,
            allow_variable_horizon=True,
            **(dict(round_order=config.round_order, sample_seed=seed) if fast else {}),
            **dict(trainer_kwargs or {}),
        )
        n_rounds = config.total_timesteps // config.round_timesteps
        disc_stats: List[Mapping[str, float]] = []
        for r in range(n_rounds):
            if fast:
                disc_stats = list(trainer.train_round())
            else:
                trainer.train_gen(config.round_timesteps)
                disc_stats = []
                for _ in range(config.n_disc_updates_per_round):
                    with networks.training(trainer.reward_train):
                        disc_stats.append(trainer.train_disc())
            if round_callback is not None:
                round_callback(r + 1, n_rounds)
    venv.close()
    last = {k: float(np.mean([s[k] for s in disc_stats])) for k in disc_stats[0]} if disc_stats else {}
    stats = {
        "timesteps": n_rounds * config.round_timesteps,
        "rounds": n_rounds,
        "demo_batch_size": demo_batch,
        "demo_transitions": n_transitions,
        "n_demos": len(demos),
        "wall_s": time.perf_counter() - started,
        "final_disc": {k: v for k, v in last.items() if k in ("disc_loss", "disc_acc", "disc_acc_expert", "disc_acc_gen")},
        "fast_round": fast,
        "round_order": config.round_order if fast else "imitation",
    }
    if fast:
        stats["round_timings_s"] = {k: v for k, v in trainer.timings.items() if k.endswith("_s")}
    learner.policy.set_training_mode(False)
    return AIRLRun(
        policy=learner,
        reward_net=reward_net,
        reference_reward=ReferenceReward(base_reward_term(reward_net)),
        stats=stats,
        reward_net_spec=reward_net_spec(
            config, reward_hid_sizes=reward_hid_sizes, potential_hid_sizes=potential_hid_sizes
        ),
    )
