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

from s3rr_gym._compat import make_env, quiet_mujoco_compile
from s3rr_gym.config import AIRLConfig
from s3rr_gym.errors import ConfigError
from s3rr_gym.logs import current_metrics
from s3rr_gym.phase1.airl_round import FastAIRL, fast_trainer_cls
from s3rr_gym.phase1.vec_env import LeanVecEnv

RoundCallback = Callable[[int, int], None]
"""Called as ``callback(round_done, n_rounds)`` after every AIRL round."""
PolicyInit = Callable[[th.nn.Module, th.nn.Module], None]
"""``fn(new_policy, old_policy)``: copies a finished run's policy into a new one."""


class ReferenceReward:
    """A state-only reward g(s) that scores trajectories (the SSRR initial reward).

    Wraps the base term of AIRL's shaped reward net, in eval mode, so scoring never
    updates its input normalisation.

    Example (a budget of seconds on Pendulum-v1):
        >>> from s3rr_gym.config import PPOConfig
        >>> from s3rr_gym.phase1.rollouts import random_episodes
        >>> demos = random_episodes(lambda: gym.make("Pendulum-v1"), 2, seed=0)
        >>> config = AIRLConfig(total_timesteps=256, n_envs=2, demo_batch_size=64,
        ...                     ppo=PPOConfig(n_steps=64, batch_size=64))
        >>> run = train_airl(demos, "Pendulum-v1", config, seed=0)
        >>> g = run.reference_reward
        >>> g(demos[0].obs).shape == (len(demos[0].obs),), type(g.trajectory_return(demos[0])).__name__
        (True, 'float')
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


def copy_policy(new: th.nn.Module, old: th.nn.Module) -> None:
    """Copy every parameter and buffer of ``old`` into ``new`` (same architecture).

    Raises:
        ConfigError: the two policies' tensors differ in names or shapes.
    """
    try:
        new.load_state_dict(old.state_dict())
    except RuntimeError as exc:
        raise ConfigError(f"init_from: its policy does not fit this run's policy ({exc})") from None


def make_env_fn(env_id: str, env_kwargs: Optional[Mapping[str, Any]]) -> Callable[[], gym.Env]:
    """A zero-argument factory for the env (used for rollouts and wrappers)."""
    kwargs = dict(env_kwargs or {})
    return lambda: make_env(env_id, **kwargs)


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
    init_from: Optional[AIRLRun] = None,
    init_policy: Optional[PolicyInit] = None,
    total_timesteps: Optional[int] = None,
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
        learner_hook: called with the PPO generator right after it is built (and
            initialised from ``init_from``), before any training (e.g. to point an L1
            optimiser at the actor's weights).
        init_from: a finished run to continue from (the fine-tune procedure of the S3RR
            degraders): its discriminator's weights (and normalisation statistics) and its
            generator's policy weights are copied into the new run before training; the
            optimisers start fresh. The new run's discriminator must have the same sizes.
        init_policy: ``fn(new_policy, old_policy)`` that copies ``init_from``'s policy into
            the new one (default :func:`copy_policy`: every tensor, same shapes); a degrader
            whose levels change the policy's sizes passes its own (model capacity prunes).
        total_timesteps: generator steps of this run (default ``config.total_timesteps``;
            whole rounds of ``config.round_timesteps``).
    """
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    th.manual_seed(seed)
    fast = config.fast_round
    if fast:
        trainer_cls = fast_trainer_cls(trainer_cls)
    venv = _make_venv(env_id, config, rng, env_kwargs, venv_post_wrappers)
    n_transitions = sum(len(t) for t in demos)
    demo_batch = min(config.demo_batch_size, n_transitions)
    learner = _make_ppo(venv, config, seed, policy_net_arch, policy_kwargs)
    reward_net = build_reward_net(
        venv.observation_space, venv.action_space, config,
        reward_hid_sizes=reward_hid_sizes, potential_hid_sizes=potential_hid_sizes,
    ).to(config.device)
    if init_from is not None:
        try:
            reward_net.load_state_dict(init_from.reward_net.state_dict())
        except RuntimeError as exc:
            raise ConfigError(f"init_from: its discriminator does not fit this run's sizes ({exc})") from None
        (init_policy or copy_policy)(learner.policy, init_from.policy.policy)
    if learner_hook is not None:
        learner_hook(learner)
    steps = config.total_timesteps if total_timesteps is None else int(total_timesteps)
    with tempfile.TemporaryDirectory(prefix="s3rr-airl-") as tmp:
        trainer = _make_trainer(trainer_cls, demos, demo_batch, venv, learner, reward_net, config, seed,
                                log_dir, tmp, trainer_kwargs, config.n_disc_updates_per_round)
        n_rounds = max(1, steps // config.round_timesteps)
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
    stats = _run_stats(config, n_rounds, demo_batch, n_transitions, len(demos), started, disc_stats, trainer)
    if init_from is not None:
        stats["continued_from_timesteps"] = int(init_from.stats.get("timesteps", 0))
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


@dataclass(frozen=True)
class Generator:
    """How one generator of :func:`train_airl_shared` differs from the default: its
    policy's hidden sizes, extra SB3 ``policy_kwargs`` and a hook called with the PPO
    learner once built (the arguments of the same names of :func:`train_airl`)."""

    policy_net_arch: Optional[Sequence[int]] = None
    policy_kwargs: Optional[Mapping[str, Any]] = None
    learner_hook: Optional[Callable[[BaseAlgorithm], None]] = None


def train_airl_shared(
    demos: Sequence[Trajectory],
    env_id: str,
    config: AIRLConfig,
    generators: Sequence[Generator],
    *,
    seed: int,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    disc_updates: str = "split",
    round_callback: Optional[RoundCallback] = None,
    log_dir: Optional[str] = None,
) -> List[AIRLRun]:
    """AIRL with one discriminator shared by K generators (the S3RR paper's future work).

    Each generator is a PPO learner of its own, on envs of its own, built as
    :func:`train_airl` builds one (each from ``seed``: common random numbers) and
    changed as its :class:`Generator` says; the reward net g(s) + γh(s') − h(s) is one
    object with one optimiser. A round steps every generator in turn through
    :class:`~s3rr_gym.phase1.airl_round.FastAIRL`'s round: its rollout, discriminator
    updates on the demos against that rollout (the policy term log π(a|s) is that
    generator's), its rewards from the updated discriminator, its PPO update. So the
    discriminator learns from every generator's behaviour, which the paper expects to
    make it more robust to the states of differently performing policies.

    Args:
        generators: one :class:`Generator` per level (at least one).
        disc_updates: ``"split"``: ``n_disc_updates_per_round`` updates a round in all,
            spread over the generators (at least one each; K separate runs do K times
            as many); ``"each"``: that many per generator.
        Others: as for :func:`train_airl`; ``config.fast_round`` is required.

    Returns:
        One :class:`AIRLRun` per generator, in order, all with the same ``reward_net``
        and ``reference_reward``.

    Raises:
        ConfigError: no generators, an unknown ``disc_updates``, or the stock round.
    """
    if not generators:
        raise ConfigError("train_airl_shared needs at least one Generator")
    if disc_updates not in ("split", "each"):
        raise ConfigError(f"disc_updates must be 'split' or 'each', got {disc_updates!r}")
    if not config.fast_round:
        raise ConfigError("a shared discriminator runs on the fast round only; use AIRLConfig(fast_round=True)")
    started = time.perf_counter()
    k = len(generators)
    n = config.n_disc_updates_per_round
    per = n if disc_updates == "each" else max(1, -(-n // k))
    n_transitions = sum(len(t) for t in demos)
    demo_batch = min(config.demo_batch_size, n_transitions)
    venvs, learners = [], []
    for gen in generators:
        th.manual_seed(seed)
        venv = _make_venv(env_id, config, np.random.default_rng(seed), env_kwargs, ())
        learner = _make_ppo(venv, config, seed, gen.policy_net_arch, gen.policy_kwargs)
        if gen.learner_hook is not None:
            gen.learner_hook(learner)
        venvs.append(venv)
        learners.append(learner)
    th.manual_seed(seed)
    reward_net = build_reward_net(venvs[0].observation_space, venvs[0].action_space, config).to(config.device)
    n_rounds = config.total_timesteps // config.round_timesteps
    with tempfile.TemporaryDirectory(prefix="s3rr-airl-") as tmp:
        trainers = []
        for i, (venv, learner) in enumerate(zip(venvs, learners)):
            sub = None if log_dir is None else f"{log_dir}/generator-{i}"
            trainers.append(_make_trainer(FastAIRL, demos, demo_batch, venv, learner, reward_net, config,
                                          seed + i, sub, f"{tmp}/generator-{i}", None, per))
        for t in trainers[1:]:  # one discriminator: one optimiser, its state shared by every update
            t.disc_optimizer = trainers[0].disc_optimizer
        disc_stats: List[List[Mapping[str, float]]] = [[] for _ in trainers]
        for r in range(n_rounds):
            for i, t in enumerate(trainers):
                disc_stats[i] = list(t.train_round())
            if round_callback is not None:
                round_callback(r + 1, n_rounds)
    for venv in venvs:
        venv.close()
    wall = time.perf_counter() - started
    spec = reward_net_spec(config)
    reference = ReferenceReward(base_reward_term(reward_net))
    runs = []
    for i, (learner, t) in enumerate(zip(learners, trainers)):
        stats = _run_stats(config, n_rounds, demo_batch, n_transitions, len(demos), started, disc_stats[i], t)
        stats.update({"wall_s": wall, "shared_discriminator": {
            "generators": k, "index": i, "disc_updates": disc_updates, "disc_updates_per_round": per * k}})
        learner.policy.set_training_mode(False)
        runs.append(AIRLRun(policy=learner, reward_net=reward_net, reference_reward=reference, stats=stats,
                            reward_net_spec=spec))
    return runs


def _make_venv(env_id: str, config: AIRLConfig, rng: np.random.Generator, env_kwargs: Optional[Mapping[str, Any]],
               venv_post_wrappers: Sequence[Callable[[gym.Env, int], gym.Env]]) -> Any:
    fast = config.fast_round
    # The fast round records its own transitions; imitation's stock round needs
    # RolloutInfoWrapper's trajectories.
    post = list(venv_post_wrappers) if fast else [lambda env, _: RolloutInfoWrapper(env), *venv_post_wrappers]
    make_kwargs = dict(env_kwargs or {})
    # imitation's make_vec_env passes max_episode_steps to gym.make itself
    max_steps = make_kwargs.pop("max_episode_steps", None)
    with quiet_mujoco_compile():  # imitation's DummyVecEnv makes its envs here
        venv = make_vec_env(
            env_id, rng=rng, n_envs=config.n_envs, post_wrappers=post,
            env_make_kwargs=make_kwargs, max_episode_steps=max_steps,
        )
    if fast and isinstance(venv, DummyVecEnv) and isinstance(venv.observation_space, gym.spaces.Box):
        venv = LeanVecEnv(venv.envs)  # the same envs, stepped without deep-copying infos
    return venv


def _make_ppo(venv: Any, config: AIRLConfig, seed: int, policy_net_arch: Optional[Sequence[int]],
              policy_kwargs: Optional[Mapping[str, Any]]) -> PPO:
    ppo = config.ppo
    # a mapping {"pi": [...], "vf": [...]} gives the actor and critic their own sizes
    arch = ({k: [int(h) for h in v] for k, v in policy_net_arch.items()} if isinstance(policy_net_arch, Mapping)
            else list(policy_net_arch or ppo.net_arch))
    pk: Dict[str, Any] = dict(
        net_arch=arch,
        features_extractor_class=NormalizeFeaturesExtractor,
        features_extractor_kwargs=dict(normalize_class=networks.RunningNorm),
        log_std_init=float(ppo.log_std_init),
    )
    pk.update(policy_kwargs or {})
    return PPO(
        "MlpPolicy", venv, policy_kwargs=pk, seed=seed, device=config.device, verbose=0,
        learning_rate=ppo.learning_rate, n_steps=ppo.n_steps, batch_size=ppo.batch_size,
        n_epochs=ppo.n_epochs, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda,
        clip_range=ppo.clip_range, ent_coef=ppo.ent_coef, vf_coef=ppo.vf_coef,
        max_grad_norm=ppo.max_grad_norm,
    )


def _make_trainer(trainer_cls: type, demos: Sequence[Trajectory], demo_batch: int, venv: Any, learner: PPO,
                  reward_net: reward_nets.RewardNet, config: AIRLConfig, seed: int, log_dir: Optional[str],
                  tmp: str, trainer_kwargs: Optional[Mapping[str, Any]], n_disc_updates: int) -> Any:
    fast = config.fast_round
    capacity = config.gen_replay_buffer_capacity or max(config.round_timesteps, demo_batch)
    folder, formats = log_dir or tmp, []
    metrics = current_metrics()  # a fit with tensorboard_log: imitation writes TensorBoard scalars
    if metrics is not None:
        folder, formats = log_dir or str(metrics.new_run_folder("airl")), ["tensorboard"]
    return trainer_cls(
        demonstrations=list(demos),
        demo_batch_size=demo_batch,
        gen_replay_buffer_capacity=capacity,
        n_disc_updates_per_round=n_disc_updates,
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


def _run_stats(config: AIRLConfig, n_rounds: int, demo_batch: int, n_transitions: int, n_demos: int,
               started: float, disc_stats: Sequence[Mapping[str, float]], trainer: Any) -> Dict[str, Any]:
    fast = config.fast_round
    last = {k: float(np.mean([s[k] for s in disc_stats])) for k in disc_stats[0]} if disc_stats else {}
    stats: Dict[str, Any] = {
        "timesteps": n_rounds * config.round_timesteps,
        "rounds": n_rounds,
        "demo_batch_size": demo_batch,
        "demo_transitions": n_transitions,
        "n_demos": n_demos,
        "wall_s": time.perf_counter() - started,
        "final_disc": {k: v for k, v in last.items() if k in ("disc_loss", "disc_acc", "disc_acc_expert", "disc_acc_gen")},
        "fast_round": fast,
        "round_order": config.round_order if fast else "imitation",
    }
    if fast:
        stats["round_timings_s"] = {k: v for k, v in trainer.timings.items() if k.endswith("_s")}
    return stats
