"""The settings of the agents the package trains: rl-zoo's tuned PPO for MuJoCo and
Pendulum, SAC's warm-up, and their translation into SB3 keywords.

Example:
    >>> ppo_hyperparams("HalfCheetah-v4")["normalize"], ppo_hyperparams("Pendulum-v1")["n_envs"]
    (True, 4)
"""

from __future__ import annotations

import copy
from typing import Any, Dict, Mapping, Optional, Type

import gymnasium as gym
import torch as th
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm

from s3rr_gym.errors import ConfigError, UnknownEnvironmentError

#: The SB3 algorithms an agent file may hold (``load_agent(algo=...)``).
ALGOS: Dict[str, Type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3, "a2c": A2C}

#: rl-zoo's tuned PPO settings for HalfCheetah (hyperparams/ppo.yml), used for every
#: MuJoCo env: with VecNormalize it reaches the demos' returns quickly (the quickstart's
#: demonstrator, ``benchmarks/results/quickstart_seeds.json``), a quick source of
#: suboptimal demos.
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
_RL_ZOO_ONLY = ("normalize", "n_envs")


def check_env_id(env_id: str) -> str:
    """The entry point of a registered env id (raises :class:`UnknownEnvironmentError`)."""
    if not isinstance(env_id, str):
        raise UnknownEnvironmentError(f"env_id must be a string, got {type(env_id).__name__}")
    try:
        return str(gym.spec(env_id).entry_point)
    except gym.error.Error as exc:
        raise UnknownEnvironmentError(f"cannot make env {env_id!r}: {exc}") from exc


def _merge(hp: Dict[str, Any], overrides: Optional[Mapping[str, Any]]) -> Dict[str, Any]:
    for k, v in dict(overrides or {}).items():
        if k == "policy_kwargs" and isinstance(v, Mapping):
            hp["policy_kwargs"] = {**hp.get("policy_kwargs", {}), **v}
        else:
            hp[k] = v
    return hp


def ppo_hyperparams(env_id: str, overrides: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """rl-zoo-like PPO settings for ``env_id`` (plus ``normalize`` and ``n_envs``).

    MuJoCo envs get :data:`MUJOCO_PPO`, ``Pendulum-v1`` :data:`PENDULUM_PPO`, anything
    else SB3's PPO defaults without normalisation. ``overrides`` replace single keys
    (``policy_kwargs`` is merged).

    Raises:
        UnknownEnvironmentError: ``env_id`` is not registered.

    Example:
        >>> ppo_hyperparams("Pendulum-v1", {"n_steps": 64})["n_steps"]
        64
    """
    entry = check_env_id(env_id)
    if "mujoco" in entry:
        hp = copy.deepcopy(dict(MUJOCO_PPO))
    elif env_id.startswith("Pendulum-"):
        hp = copy.deepcopy(dict(PENDULUM_PPO))
    else:
        hp = {"normalize": False, "n_envs": 1}
    return _merge(hp, overrides)


def sac_hyperparams(timesteps: int, overrides: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """SB3's SAC defaults with rl-zoo's MuJoCo warm-up of 10k random steps, capped at a
    tenth of a short budget; ``overrides`` replace single keys.

    Example:
        >>> sac_hyperparams(1_000)["learning_starts"], sac_hyperparams(10**6)["learning_starts"]
        (100, 10000)
    """
    hp: Dict[str, Any] = {"learning_starts": min(10_000, max(100, int(timesteps) // 10))}
    return _merge(hp, overrides)


def sb3_kwargs(hp: Mapping[str, Any]) -> Dict[str, Any]:
    """SB3 constructor keywords from rl-zoo-style settings (drops ``normalize`` and
    ``n_envs``; an ``activation_fn`` name becomes the torch class).

    Raises:
        ConfigError: an unknown activation name.

    Example:
        >>> sb3_kwargs({"normalize": True, "n_steps": 8, "policy_kwargs": {"activation_fn": "tanh"}})
        {'n_steps': 8, 'policy_kwargs': {'activation_fn': <class 'torch.nn.modules.activation.Tanh'>}}
    """
    kwargs = {k: v for k, v in hp.items() if k not in _RL_ZOO_ONLY}
    pk = dict(kwargs.get("policy_kwargs") or {})
    act = pk.get("activation_fn")
    if isinstance(act, str):
        if act.lower() not in _ACTIVATIONS:
            raise ConfigError(f"activation_fn {act!r} is unknown; choose from {sorted(_ACTIVATIONS)}")
        pk["activation_fn"] = _ACTIVATIONS[act.lower()]
    if pk:
        kwargs["policy_kwargs"] = pk
    return kwargs


def plain_hyperparams(hp: Mapping[str, Any]) -> Dict[str, Any]:
    """``hp`` with callables (activation classes, schedules) as strings, for JSON."""
    def plain(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        return str(v) if callable(v) else v

    return plain(hp)
