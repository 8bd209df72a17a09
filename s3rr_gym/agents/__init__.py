"""RL agents around the fit: PPO on the true reward (demos, held-out sets), an agent on a
learned reward, their evaluation on the true reward, and saving / loading them.

Everything that trains or runs a Stable-Baselines3 agent goes through here, so the demos
(:mod:`s3rr_gym.demos`), the quickstart, the ``s3rr-gym train`` command and the
benchmarks share one set of settings and one training loop. One module a job:

* :mod:`~s3rr_gym.agents.settings`: :data:`MUJOCO_PPO` / :data:`PENDULUM_PPO` and
  :func:`ppo_hyperparams` (rl-zoo's tuned PPO, ``VecNormalize`` for MuJoCo),
  :func:`sac_hyperparams`, :func:`sb3_kwargs`;
* :mod:`~s3rr_gym.agents.acting`: :class:`ObsNormalizer` and :func:`action_fn` (act on
  raw observations with an agent trained on normalised ones), :func:`rollouts`;
* :mod:`~s3rr_gym.agents.training`: :func:`train_ppo` (snapshots every N steps, each
  optionally evaluated, an optional stop at a target return) and
  :func:`train_on_reward` (PPO or SAC on a :class:`~s3rr_gym.reward.LearnedReward`);
* :mod:`~s3rr_gym.agents.evaluate`: :func:`evaluate_agent`, true (and learned) return
  episode by episode;
* :mod:`~s3rr_gym.agents.files`: :func:`save_agent` / :func:`load_agent` without
  unpickling (:mod:`s3rr_gym.sb3_io`), :func:`check_agent_target`, :func:`write_json`.
"""

from s3rr_gym.agents.acting import ActionFn, ObsNormalizer, action_fn, rollouts
from s3rr_gym.agents.evaluate import evaluate_agent
from s3rr_gym.agents.files import (
    agent_files,
    check_agent_spaces,
    check_agent_target,
    detect_algo,
    load_agent,
    save_agent,
    vecnormalize_path,
    write_json,
)
from s3rr_gym.agents.settings import (
    ALGOS,
    MUJOCO_PPO,
    PENDULUM_PPO,
    plain_hyperparams,
    ppo_hyperparams,
    sac_hyperparams,
    sb3_kwargs,
)
from s3rr_gym.agents.training import Snapshot, TrainedAgent, train_on_reward, train_ppo

__all__ = [
    "ALGOS", "ActionFn", "MUJOCO_PPO", "ObsNormalizer", "PENDULUM_PPO", "Snapshot", "TrainedAgent", "action_fn",
    "agent_files", "check_agent_spaces", "check_agent_target", "detect_algo", "evaluate_agent", "load_agent",
    "plain_hyperparams", "ppo_hyperparams", "rollouts", "sac_hyperparams", "save_agent", "sb3_kwargs",
    "train_on_reward", "train_ppo", "vecnormalize_path", "write_json",
]
