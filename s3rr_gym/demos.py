"""Make suboptimal demonstrations: a partly trained SB3 agent, or a given checkpoint.

S3RR learns from demos that are *worse* than what the task allows. The quickest
honest source is an RL agent stopped early: :func:`make_demos` trains SB3 PPO on the
env's true reward with rl-zoo's tuned settings (``VecNormalize`` for MuJoCo), checks
its return every ``eval_every`` steps, stops once it reaches ``target_return``, and
rolls out the evaluated snapshot whose return was closest to the target. Or it rolls
out a checkpoint you already have (``checkpoint="agent.zip"``, any SB3 algorithm;
rl-zoo's ``vecnormalize.pkl`` is found next to it).

Example:
    >>> # demos = make_demos("HalfCheetah-v4", target_return=1000, n_episodes=10, seed=0)
    >>> # save_demos("demos.npz", demos); S3RRRewardLearner().fit("demos.npz", "HalfCheetah-v4")
"""

from __future__ import annotations

import copy
import json
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple, Type, Union

import gymnasium as gym
import numpy as np
import torch as th
from imitation.data.types import TrajectoryWithRew
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from s3rr_gym.demo_io import save_npz
from s3rr_gym.errors import ArtifactError, ConfigError, SpaceMismatchError, UnknownEnvironmentError
from s3rr_gym.logs import get_logger
from s3rr_gym.phase1.rollouts import collect_episodes
from s3rr_gym.progress import ProgressFn, SB3ProgressCallback, as_progress

log = get_logger("demos")

ALGOS: Dict[str, Type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3, "a2c": A2C}

#: rl-zoo's tuned PPO settings for HalfCheetah (hyperparams/ppo.yml), used for every
#: MuJoCo env: with VecNormalize it reaches a HalfCheetah return of about 1,000 in
#: about 30k steps, a quick source of suboptimal demos.
MUJOCO_PPO: Mapping[str, Any] = {
    "normalize": True, "n_envs": 1, "n_steps": 512, "batch_size": 64, "gamma": 0.98,
    "learning_rate": 2.0633e-05, "ent_coef": 0.000401762, "clip_range": 0.1, "n_epochs": 20,
    "gae_lambda": 0.92, "max_grad_norm": 0.8, "vf_coef": 0.58096,
    "policy_kwargs": {"log_std_init": -2, "ortho_init": False, "activation_fn": "relu",
                      "net_arch": {"pi": [256, 256], "vf": [256, 256]}},
}

#: rl-zoo's tuned PPO settings for Pendulum-v1.
PENDULUM_PPO: Mapping[str, Any] = {
    "normalize": False, "n_envs": 4, "n_steps": 1024, "gae_lambda": 0.95, "gamma": 0.9,
    "n_epochs": 10, "ent_coef": 0.0, "learning_rate": 1e-3, "clip_range": 0.2,
    "use_sde": True, "sde_sample_freq": 4,
}

_ACTIVATIONS = {"relu": th.nn.ReLU, "tanh": th.nn.Tanh, "elu": th.nn.ELU, "leaky_relu": th.nn.LeakyReLU}


def ppo_hyperparams(env_id: str, overrides: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """rl-zoo-like PPO settings for ``env_id`` (plus ``normalize`` and ``n_envs``).

    MuJoCo envs get :data:`MUJOCO_PPO`, ``Pendulum-v1`` :data:`PENDULUM_PPO`, anything
    else SB3's PPO defaults without normalisation. ``overrides`` replace single keys
    (``policy_kwargs`` is merged).

    Example:
        >>> ppo_hyperparams("HalfCheetah-v4")["normalize"], ppo_hyperparams("Pendulum-v1")["n_envs"]
        (True, 4)
    """
    try:
        entry = str(gym.spec(env_id).entry_point)
    except gym.error.Error as exc:
        raise UnknownEnvironmentError(f"cannot make env {env_id!r}: {exc}") from exc
    if "mujoco" in entry:
        hp = copy.deepcopy(dict(MUJOCO_PPO))
    elif env_id.startswith("Pendulum-"):
        hp = copy.deepcopy(dict(PENDULUM_PPO))
    else:
        hp = {"normalize": False, "n_envs": 1}
    for k, v in dict(overrides or {}).items():
        if k == "policy_kwargs" and isinstance(v, Mapping):
            hp["policy_kwargs"] = {**hp.get("policy_kwargs", {}), **v}
        else:
            hp[k] = v
    return hp


def sb3_kwargs(hp: Mapping[str, Any]) -> Dict[str, Any]:
    """SB3 constructor keywords from rl-zoo-style settings (drops ``normalize`` and
    ``n_envs``; an ``activation_fn`` name becomes the torch class)."""
    kwargs = {k: v for k, v in hp.items() if k not in ("normalize", "n_envs")}
    pk = dict(kwargs.get("policy_kwargs") or {})
    act = pk.get("activation_fn")
    if isinstance(act, str):
        if act.lower() not in _ACTIVATIONS:
            raise ConfigError(f"activation_fn {act!r} is unknown; choose from {sorted(_ACTIVATIONS)}")
        pk["activation_fn"] = _ACTIVATIONS[act.lower()]
    if pk:
        kwargs["policy_kwargs"] = pk
    return kwargs


@dataclass(frozen=True)
class DemoSet:
    """Demonstrations and how they were made.

    Attributes:
        trajectories: the episodes, true rewards in ``rews``.
        info: plain numbers: the source (training or checkpoint), timesteps trained,
            the evaluation history, the chosen snapshot, return statistics.
    """

    trajectories: Tuple[TrajectoryWithRew, ...]
    info: Mapping[str, Any] = field(default_factory=dict)

    @property
    def returns(self) -> np.ndarray:
        """True return of each episode."""
        return np.array([float(np.sum(t.rews)) for t in self.trajectories])


class ObsNormalizer:
    """The observation normalisation of a ``VecNormalize`` snapshot, in numpy: lets an
    agent trained on normalised observations act on raw ones (``None``: identity)."""

    def __init__(self, vecnorm: Optional[VecNormalize]):
        self.active = vecnorm is not None and bool(vecnorm.norm_obs)
        if self.active:
            self.mean = np.array(vecnorm.obs_rms.mean, dtype=np.float64)
            self.var = np.array(vecnorm.obs_rms.var, dtype=np.float64)
            self.clip, self.eps = float(vecnorm.clip_obs), float(vecnorm.epsilon)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if not self.active:
            return obs
        z = (np.asarray(obs, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.eps)
        return np.clip(z, -self.clip, self.clip).astype(np.float32)


def agent_action_fn(model: BaseAlgorithm, normalizer: Optional[ObsNormalizer] = None, *,
                    deterministic: bool = False) -> Callable[[np.ndarray], np.ndarray]:
    """Batched actions of an SB3 agent on raw observations (normalised first if needed)."""
    norm = normalizer or ObsNormalizer(None)

    def act(obs: np.ndarray) -> np.ndarray:
        actions, _ = model.predict(norm(obs), deterministic=deterministic)
        return np.asarray(actions, dtype=np.float32)

    return act


class _TargetReturn(BaseCallback):
    """Evaluates the agent every ``every`` steps; stops once the mean return reaches
    the target; keeps the snapshot whose return was closest to it."""

    def __init__(self, evaluate: Callable[[], float], every: int, target: float,
                 snapshot: Callable[[], Any]):
        super().__init__(verbose=0)
        self.evaluate, self.every, self.target, self.snapshot = evaluate, every, target, snapshot
        self.history: List[Dict[str, float]] = []
        self.best: Optional[Tuple[float, int, Any]] = None  # (|gap|, step, snapshot)
        self.reached = False
        self._next = 0

    def check(self) -> bool:
        mean = self.evaluate()
        step = int(self.num_timesteps)
        self.history.append({"timesteps": step, "mean_return": mean})
        gap = abs(mean - self.target)
        if self.best is None or gap < self.best[0]:
            self.best = (gap, step, self.snapshot())
        log.info("demos: %d steps, evaluation return %.1f (target %.1f)", step, mean, self.target)
        if mean >= self.target:
            self.reached = True
            return False
        self._next = step + self.every
        return True

    def _on_training_start(self) -> None:
        self._next = int(self.num_timesteps) + self.every  # step 0 was checked before learn()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            return self.check()
        return True


def make_demos(
    env_id: str,
    *,
    target_return: Optional[float] = None,
    n_episodes: int = 10,
    max_timesteps: int = 200_000,
    checkpoint: Optional[Union[str, Path]] = None,
    algo: Optional[str] = None,
    seed: int = 0,
    eval_every: Optional[int] = None,
    eval_episodes: int = 3,
    deterministic: bool = False,
    hyperparams: Optional[Mapping[str, Any]] = None,
    env_kwargs: Optional[Mapping[str, Any]] = None,
    max_episode_steps: Optional[int] = None,
    progress: Any = True,
    save_agent: Optional[Union[str, Path]] = None,
) -> DemoSet:
    """Suboptimal demonstrations from a partly trained PPO agent or a checkpoint.

    Args:
        env_id: a registered Gymnasium id.
        target_return: stop training once the evaluation return reaches it (needed
            unless ``checkpoint`` is given).
        n_episodes: demos to roll out.
        max_timesteps: training budget; when the target is not reached by then, the
            snapshot closest to it is used and ``info["reached"]`` is False.
        checkpoint: an SB3 ``.zip`` to roll out instead of training.
        algo: the checkpoint's algorithm (``ppo``, ``sac``, ``td3``, ``a2c``); read
            from the file when ``None``.
        seed: seeds training, evaluations and rollouts.
        eval_every: steps between evaluations (default: max(5,000, one PPO rollout)).
        eval_episodes: episodes per evaluation.
        deterministic: roll out the mean action instead of sampling the policy.
        hyperparams: PPO overrides (see :func:`ppo_hyperparams`).
        env_kwargs: passed to ``gymnasium.make``.
        max_episode_steps: cap on episode length (default: the env's time limit).
        progress: ``True``, ``False`` or a ``progress(label, done, total)`` callable.
        save_agent: also save the chosen agent there (``.zip``, plus
            ``<name>.vecnormalize.pkl`` when normalised).

    Raises:
        ConfigError: bad numbers, or neither ``target_return`` nor ``checkpoint``.
        UnknownEnvironmentError: unknown ``env_id``.
        ArtifactError: an unreadable checkpoint.
    """
    if not isinstance(n_episodes, int) or isinstance(n_episodes, bool) or n_episodes <= 0:
        raise ConfigError(f"n_episodes must be a positive int, got {n_episodes!r}")
    if checkpoint is None and target_return is None:
        raise ConfigError("give a target_return to train towards, or a checkpoint to roll out")
    if target_return is not None and not np.isfinite(float(target_return)):
        raise ConfigError(f"target_return must be a finite number, got {target_return!r}")
    if not isinstance(max_timesteps, int) or isinstance(max_timesteps, bool) or max_timesteps <= 0:
        raise ConfigError(f"max_timesteps must be a positive int, got {max_timesteps!r}")
    if not isinstance(eval_episodes, int) or eval_episodes <= 0:
        raise ConfigError(f"eval_episodes must be a positive int, got {eval_episodes!r}")
    env_kwargs = dict(env_kwargs or {})
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        raise UnknownEnvironmentError(f"cannot make env {env_id!r}: {exc}") from exc
    env_fn = lambda: gym.make(env_id, **env_kwargs)  # noqa: E731
    report = as_progress(progress)
    started = time.perf_counter()
    seeds = np.random.SeedSequence(seed).generate_state(3)
    eval_seed, demo_seed = int(seeds[1]) % 2**31, int(seeds[2]) % 2**31

    if checkpoint is not None:
        model, vecnorm = load_agent(checkpoint, algo=algo)
        _check_agent_spaces(model, env_fn, checkpoint)
        info: Dict[str, Any] = {"source": "checkpoint", "checkpoint": str(checkpoint),
                                "algo": type(model).__name__.lower(), "timesteps_trained": None}
    else:
        model, vecnorm, info = _train_to_target(
            env_id, env_kwargs, float(target_return), max_timesteps=max_timesteps, seed=seed,
            eval_every=eval_every, eval_episodes=eval_episodes, eval_seed=eval_seed,
            deterministic=deterministic, hyperparams=hyperparams, progress=report,
            max_episode_steps=max_episode_steps,
        )
    if save_agent is not None:
        info["saved_agent"] = str(save_agent_files(model, vecnorm, save_agent))
    act = agent_action_fn(model, ObsNormalizer(vecnorm), deterministic=deterministic)
    trajs = collect_episodes(act, env_fn, n_episodes, seed=demo_seed, max_episode_steps=max_episode_steps)
    returns = np.array([float(np.sum(t.rews)) for t in trajs])
    info.update({
        "env_id": env_id, "env_kwargs": env_kwargs, "seed": seed, "n_episodes": n_episodes,
        "deterministic": deterministic, "target_return": target_return,
        "return_mean": float(returns.mean()), "return_std": float(returns.std()),
        "return_min": float(returns.min()), "return_max": float(returns.max()),
        "episode_lengths": [len(t) for t in trajs], "wall_s": time.perf_counter() - started,
    })
    log.info("demos: %d episodes, return %.1f ± %.1f (min %.1f, max %.1f)", n_episodes,
             info["return_mean"], info["return_std"], info["return_min"], info["return_max"])
    return DemoSet(tuple(trajs), info)


def _train_to_target(
    env_id: str, env_kwargs: Mapping[str, Any], target: float, *, max_timesteps: int, seed: int,
    eval_every: Optional[int], eval_episodes: int, eval_seed: int, deterministic: bool,
    hyperparams: Optional[Mapping[str, Any]], progress: Optional[ProgressFn],
    max_episode_steps: Optional[int],
):
    hp = ppo_hyperparams(env_id, hyperparams)
    n_envs = int(hp.get("n_envs", 1))
    venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=dict(env_kwargs))
    vecnorm = None
    if hp.get("normalize"):
        vecnorm = VecNormalize(venv, gamma=float(hp.get("gamma", 0.99)))
        venv = vecnorm
    try:
        model = PPO("MlpPolicy", venv, seed=seed, verbose=0, device="cpu", **sb3_kwargs(hp))
    except (TypeError, ValueError) as exc:
        venv.close()
        raise ConfigError(f"bad PPO hyperparameters {hp}: {exc}") from exc
    rollout = model.n_steps * n_envs
    every = int(eval_every) if eval_every else max(5000, rollout)
    env_fn = lambda: gym.make(env_id, **dict(env_kwargs))  # noqa: E731

    def evaluate() -> float:
        act = agent_action_fn(model, ObsNormalizer(vecnorm), deterministic=deterministic)
        trajs = collect_episodes(act, env_fn, eval_episodes, seed=eval_seed,
                                 max_episode_steps=max_episode_steps)
        return float(np.mean([np.sum(t.rews) for t in trajs]))

    def snapshot() -> Any:
        return (copy.deepcopy(model.policy.state_dict()), copy.deepcopy(vecnorm.obs_rms) if vecnorm else None)

    target_cb = _TargetReturn(evaluate, every, target, snapshot)
    callbacks: List[BaseCallback] = [target_cb]
    if progress is not None:
        callbacks.append(SB3ProgressCallback(progress, max_timesteps, "demos: PPO on the true reward"))
    target_cb.num_timesteps = 0
    if target_cb.check():  # the untrained policy may already be good enough
        model.learn(max_timesteps, callback=callbacks)
        last_eval = target_cb.history[-1]["timesteps"] if target_cb.history else -1
        if not target_cb.reached and last_eval < model.num_timesteps:  # evaluate the final policy too
            target_cb.num_timesteps = model.num_timesteps
            target_cb.check()
    venv.close()
    _, best_step, (state, obs_rms) = target_cb.best
    model.policy.load_state_dict(state)
    if vecnorm is not None:
        vecnorm.obs_rms = obs_rms
    if not target_cb.reached:
        log.warning("demos: the target return %.1f was not reached in %d steps; using the snapshot at "
                    "%d steps (evaluation return %.1f)", target, model.num_timesteps, best_step,
                    next(h["mean_return"] for h in target_cb.history if h["timesteps"] == best_step))
    info = {
        "source": "ppo", "timesteps_trained": int(model.num_timesteps), "reached": target_cb.reached,
        "chosen_timesteps": best_step, "evaluations": target_cb.history,
        "hyperparams": {k: (v if not callable(v) else str(v)) for k, v in hp.items()},
    }
    return model, vecnorm, info


def _check_agent_spaces(model: BaseAlgorithm, env_fn: Callable[[], gym.Env], path: Any) -> None:
    env = env_fn()
    try:
        for what, mine, theirs in (("observation", env.observation_space, model.observation_space),
                                   ("action", env.action_space, model.action_space)):
            if getattr(mine, "shape", None) != getattr(theirs, "shape", None):
                raise SpaceMismatchError(
                    f"the agent {path} expects {what}s of shape {theirs.shape} but the env's "
                    f"{what} space has shape {mine.shape}"
                )
    finally:
        env.close()


# -- checkpoints ---------------------------------------------------------------------------
_POLICY_MODULES = {
    "stable_baselines3.sac.policies": "sac",
    "stable_baselines3.td3.policies": "td3",
    "stable_baselines3.common.policies": "ppo",
    "stable_baselines3.ppo.policies": "ppo",
}


def detect_algo(path: Union[str, Path]) -> str:
    """The algorithm of an SB3 ``.zip`` from its policy class (PPO for A2C files too:
    they share the policy, which is all a rollout needs)."""
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except FileNotFoundError as exc:
        raise ArtifactError(f"no agent checkpoint at {path}") from exc
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError, OSError) as exc:
        raise ArtifactError(f"{path} is not a Stable-Baselines3 .zip ({type(exc).__name__}: {exc})") from exc
    module = str((data.get("policy_class") or {}).get("__module__", ""))
    if module not in _POLICY_MODULES:
        raise ArtifactError(
            f"cannot tell the algorithm of {path} (policy module {module or 'unknown'!r}); "
            f"pass algo= one of {sorted(ALGOS)}"
        )
    return _POLICY_MODULES[module]


def vecnormalize_path(agent: Union[str, Path]) -> Optional[Path]:
    """The VecNormalize statistics saved with an agent, if any: ``<name>.vecnormalize.pkl``
    beside it (what s3rr-gym writes), or rl-zoo's ``vecnormalize.pkl`` beside it or in
    ``<name>/``."""
    p = Path(agent)
    stem = p.name[:-4] if p.name.endswith(".zip") else p.name
    for cand in (p.with_name(stem + ".vecnormalize.pkl"), p.parent / "vecnormalize.pkl",
                 p.parent / stem / "vecnormalize.pkl"):
        if cand.is_file():
            return cand
    return None


def load_agent(
    path: Union[str, Path], *, algo: Optional[str] = None
) -> Tuple[BaseAlgorithm, Optional[VecNormalize]]:
    """Load an SB3 agent (and its VecNormalize statistics, when saved beside it).

    SB3 checkpoints hold pickled objects: load only files you trust.

    Raises:
        ArtifactError: missing or unreadable file, unknown algorithm.
    """
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"no agent checkpoint at {path}")
    name = (algo or detect_algo(path)).lower()
    if name not in ALGOS:
        raise ConfigError(f"unknown algo {algo!r}; choose from {sorted(ALGOS)}")
    try:
        model = ALGOS[name].load(str(path), device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a damaged or foreign file
        raise ArtifactError(
            f"cannot load {path} as an SB3 {name.upper()} agent ({type(exc).__name__}: {exc})"
        ) from exc
    vecnorm = None
    stats = vecnormalize_path(path)
    if stats is not None:
        try:
            vecnorm = _read_vecnormalize(stats)
        except Exception as exc:
            raise ArtifactError(f"cannot read VecNormalize statistics {stats}: {exc}") from exc
        log.info("using observation normalisation from %s", stats)
    return model, vecnorm


def _read_vecnormalize(path: Path) -> VecNormalize:
    import pickle

    # SB3's own format (VecNormalize.save pickles the wrapper without its env); we only
    # read its observation statistics, so no env is attached.
    with open(path, "rb") as f:
        obj = pickle.load(f)
    if not isinstance(obj, VecNormalize):
        raise ArtifactError(f"expected a VecNormalize object, got {type(obj).__name__}")
    return obj


def save_agent_files(model: BaseAlgorithm, vecnorm: Optional[VecNormalize], path: Union[str, Path]) -> Path:
    """Save ``model`` as ``path`` (``.zip``) and VecNormalize stats beside it."""
    out = Path(path)
    if out.suffix != ".zip":
        out = out.with_name(out.name + ".zip")
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(str(out))
    if vecnorm is not None:
        vecnorm.save(str(out.with_name(out.name[:-4] + ".vecnormalize.pkl")))
    return out


def save_demos(path: Union[str, Path], demos: DemoSet) -> Path:
    """Write a :class:`DemoSet` as an s3rr-gym ``.npz`` (the info as a JSON string)."""
    return save_npz(path, demos.trajectories, returns=demos.returns,
                    info_json=np.array(json.dumps(_plain(demos.info))))


def _plain(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)
