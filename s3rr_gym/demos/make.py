"""Make suboptimal demonstrations: a partly trained SB3 agent, or a given checkpoint.

S3RR learns from demos that are *worse* than what the task allows. The quickest
honest source is an RL agent stopped early: :func:`make_demos` trains SB3 PPO on the
env's true reward with rl-zoo's tuned settings (``VecNormalize`` for MuJoCo), checks
its return every ``eval_every`` steps, stops once it reaches ``target_return``, and
rolls out the evaluated snapshot whose return was closest to the target. Or it rolls
out a checkpoint you already have (``checkpoint="agent.zip"``, any SB3 algorithm;
its ``.vecnormalize.npz`` is found next to it; rl-zoo's pickled ``vecnormalize.pkl``
only with ``trust_pickle=True``).

Example:
    A budget of seconds (Pendulum; for HalfCheetah-v4 the quickstart asks for
    ``target_return`` near the demos it wants and tens of thousands of steps):

    >>> demos = make_demos("Pendulum-v1", target_return=-1000, n_episodes=2, max_timesteps=256,
    ...                    eval_every=128, eval_episodes=1, hyperparams={"n_steps": 64, "batch_size": 64},
    ...                    max_episode_steps=50, progress=False)
    >>> len(demos.trajectories), demos.returns.shape, demos.info["source"]
    (2, (2,), 'ppo')
    >>> save_demos("demos.npz", demos).name   # then: S3RRRewardLearner().fit("demos.npz", env_id)
    'demos.npz'
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import gymnasium as gym
import numpy as np
from imitation.data.types import TrajectoryWithRew

from s3rr_gym._util import atomic_write, jsonable
from s3rr_gym._validate import check_output_folder, positive_int, refuse_existing
from s3rr_gym.agents import (
    TrainedAgent,
    check_agent_spaces,
    check_agent_target,
    load_agent,
    plain_hyperparams,
    ppo_hyperparams,
    train_ppo,
)
from s3rr_gym.demos.formats import save_npz
from s3rr_gym.errors import ConfigError
from s3rr_gym.logs import get_logger
from s3rr_gym.progress import as_progress

log = get_logger("demos")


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
    overwrite: bool = False,
    trust_pickle: bool = False,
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
        hyperparams: PPO overrides (see :func:`s3rr_gym.agents.ppo_hyperparams`).
        env_kwargs: passed to ``gymnasium.make``.
        max_episode_steps: cap on episode length (default: the env's time limit).
        progress: ``True``, ``False`` or a ``progress(label, done, total)`` callable.
        save_agent: also save the chosen agent there (``.zip``, plus
            ``<name>.policy.json`` and ``<name>.vecnormalize.npz`` when normalised; see
            :func:`s3rr_gym.agents.save_agent`).
        overwrite: replace an existing ``save_agent`` file (checked before training).
        trust_pickle: let SB3 unpickle ``checkpoint`` and a ``vecnormalize.pkl`` beside
            it (an agent saved elsewhere whose settings exist only pickled); only for
            files you made or trust (see ``docs/security.md``).

    Raises:
        ConfigError: bad numbers, or neither ``target_return`` nor ``checkpoint``.
        UnknownEnvironmentError: unknown ``env_id``.
        ArtifactError: an unreadable checkpoint.
        OutputExistsError: ``save_agent`` exists and ``overwrite`` is False.
    """
    positive_int("n_episodes", n_episodes)
    if checkpoint is None and target_return is None:
        raise ConfigError("give a target_return to train towards, or a checkpoint to roll out")
    if target_return is not None and not np.isfinite(float(target_return)):
        raise ConfigError(f"target_return must be a finite number, got {target_return!r}")
    positive_int("max_timesteps", max_timesteps)
    positive_int("eval_episodes", eval_episodes)
    env_kwargs = dict(env_kwargs or {})
    hp = ppo_hyperparams(env_id, hyperparams)  # also: an unknown env_id fails here, before any work
    if save_agent is not None:
        check_agent_target(save_agent, overwrite=overwrite)
    report = as_progress(progress)
    started = time.perf_counter()
    seeds = np.random.SeedSequence(seed).generate_state(3)
    eval_seed, demo_seed = int(seeds[1]) % 2**31, int(seeds[2]) % 2**31

    if checkpoint is not None:
        env = gym.make(env_id, **env_kwargs)
        try:
            spaces = env.observation_space, env.action_space
        finally:
            env.close()
        model, vecnorm = load_agent(checkpoint, algo=algo, observation_space=spaces[0], action_space=spaces[1],
                                    trust_pickle=trust_pickle)
        check_agent_spaces(model, env_id, env_kwargs, where=f"the agent {checkpoint}")
        agent = TrainedAgent(model=model, vecnorm=vecnorm, env_id=env_id, env_kwargs=env_kwargs)
        info: Dict[str, Any] = {"source": "checkpoint", "checkpoint": str(checkpoint),
                                "algo": type(model).__name__.lower(), "timesteps_trained": None}
    else:
        rollout = int(hp.get("n_steps", 2048)) * int(hp.get("n_envs", 1))
        every = int(eval_every) if eval_every else max(5000, rollout)
        target = float(target_return)
        agent = train_ppo(
            env_id, max_timesteps, seed=seed, hyperparams=hyperparams, env_kwargs=env_kwargs,
            checkpoint_every=every, eval_episodes=eval_episodes, eval_seed=eval_seed,
            eval_deterministic=deterministic, target_return=target, max_episode_steps=max_episode_steps,
            progress=report, label="demos",
        )
        best = agent.closest(target)
        agent.use(best)
        if not agent.reached:
            log.warning("demos: the target return %.1f was not reached in %d steps; using the snapshot at "
                        "%d steps (evaluation return %.1f)", target, agent.timesteps, best.timesteps,
                        best.eval_mean)
        info = {
            "source": "ppo", "timesteps_trained": agent.timesteps, "reached": agent.reached,
            "chosen_timesteps": best.timesteps, "evaluations": agent.evaluations,
            "hyperparams": plain_hyperparams(agent.hyperparams),
        }
    if save_agent is not None:
        info["saved_agent"] = str(agent.save(save_agent, overwrite=overwrite))
    trajs = agent.rollouts(n_episodes, seed=demo_seed, deterministic=deterministic,
                           max_episode_steps=max_episode_steps)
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


def demos_path(path: Union[str, os.PathLike]) -> Path:
    """The file :func:`save_demos` writes for ``path`` (``.npz`` appended when missing)."""
    out = Path(path)
    return out if out.suffix == ".npz" else out.with_name(out.name + ".npz")


def check_demos_target(path: Union[str, os.PathLike], *, overwrite: bool,
                       hint: str = "pass overwrite=True") -> Path:
    """The path :func:`save_demos` would write; raises :class:`OutputExistsError` when
    it exists and ``overwrite`` is False, :class:`ConfigError` when its folder lies
    under a file (call it before making the demos)."""
    out = check_output_folder(demos_path(path))
    refuse_existing((out,), overwrite=overwrite, hint=hint)
    return out


def save_demos(path: Union[str, os.PathLike], demos: DemoSet, *, overwrite: bool = False) -> Path:
    """Write a :class:`DemoSet` as an s3rr-gym ``.npz`` (the info as a JSON string),
    through a temporary file renamed into place.

    Raises:
        OutputExistsError: the file exists and ``overwrite`` is False.
    """
    out = check_demos_target(path, overwrite=overwrite)
    atomic_write(out, lambda tmp: save_npz(tmp, demos.trajectories, returns=demos.returns,
                                           info_json=np.array(json.dumps(jsonable(demos.info)))))
    return out
