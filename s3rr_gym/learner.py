"""S3RRRewardLearner: runs the three phases in order, and S3RRResult, what it returns."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
import torch as th

from s3rr_gym._util import jsonable, preserved_global_rng
from s3rr_gym.config import AIRLConfig, CurveConfig, RegressionConfig, RolloutConfig, config_to_dict
from s3rr_gym.curve import SigmoidCurve, fit_sigmoid
from s3rr_gym.data import DegradationDataset, as_trajectories, validate_demos
from s3rr_gym.degraders.base import DegradationContext, Degrader
from s3rr_gym.degraders.registry import resolve
from s3rr_gym.errors import ConfigError, UnknownEnvironmentError
from s3rr_gym.evaluation.report import fit_diagnostics, write_report
from s3rr_gym.logs import get_logger, open_metrics
from s3rr_gym.phase1.airl import ReferenceReward
from s3rr_gym.phase1.executors import make_executor
from s3rr_gym.progress import Progress as _Progress
from s3rr_gym.regression import regress
from s3rr_gym.reward import LearnedReward


@dataclass(frozen=True)
class S3RRResult:
    """What :meth:`S3RRRewardLearner.fit` returns (immutable).

    Attributes:
        reward_net: the learned reward (a :class:`LearnedReward`).
        dataset: every degraded trajectory with its η and reference return.
        curve: the fitted degradation curve (``curve.degenerate`` flags bad fits).
        diagnostics: per-phase wall times, AIRL stats, per-level returns, fit quality.

    Example:
        >>> result = S3RRRewardLearner(seed=0).fit(demos, "HalfCheetah-v4")  # doctest: +SKIP
        >>> result.save("runs/cheetah")  # doctest: +SKIP
        >>> LearnedReward.load("runs/cheetah")  # doctest: +SKIP
    """

    reward_net: LearnedReward
    dataset: DegradationDataset
    curve: SigmoidCurve
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    reference_reward: Optional[ReferenceReward] = None
    """The reference reward g(s) that scored the degradation data (AIRL's state-only
    term; for evaluation, e.g. as a baseline). Not saved by :meth:`save`."""

    def save(self, path: Union[str, os.PathLike], *, report: bool = True) -> Path:
        """Write the reward (``reward/``), the curve and the diagnostics (JSON), and the
        dataset (``dataset.npz``: per-trajectory arrays, η, returns) into ``path``;
        with ``report``, also ``report.json`` and ``plots/`` (see :mod:`s3rr_gym.evaluation.report`)."""
        folder = Path(path)
        folder.mkdir(parents=True, exist_ok=True)
        self.reward_net.save(folder / "reward")
        (folder / "curve.json").write_text(json.dumps(self.curve.to_dict(), indent=2))
        (folder / "diagnostics.json").write_text(json.dumps(jsonable(self.diagnostics), indent=2))
        arrays: Dict[str, np.ndarray] = {
            "eta": np.array([d.eta for d in self.dataset]),
            "reference_return": np.array([d.reference_return for d in self.dataset]),
            "true_return": np.array([d.true_return for d in self.dataset]),
            "source": np.array([d.source for d in self.dataset]),
        }
        for i, d in enumerate(self.dataset):
            arrays[f"obs_{i}"] = d.trajectory.obs
            arrays[f"acts_{i}"] = d.trajectory.acts
            arrays[f"rews_{i}"] = d.trajectory.rews
        np.savez_compressed(folder / "dataset.npz", **arrays)
        if report:
            write_report(self, folder)
        return folder


log = get_logger("learner")


class S3RRRewardLearner:
    """Learns a reward from suboptimal demos by degradation and reward regression.

    Args:
        seed: the only source of randomness of a fit.
        airl_timesteps: shortcut for ``airl.total_timesteps``.
        rollouts_per_level: shortcut for ``rollout.rollouts_per_level``.
        regression_iterations: shortcut for ``regression.iterations``.
        progress: print progress lines to stderr (live bars on a terminal, plain
            lines when piped; see :mod:`s3rr_gym.progress`).
        tensorboard_log: a folder for TensorBoard scalars (AIRL and regression
            losses, per-level returns); ``None`` writes none. Needs ``tensorboard``.
        airl, rollout, curve, regression: full settings of each phase.
        n_jobs: levels run at once in worker processes (``-1``: one per core). For the
            same seed the result is identical to ``n_jobs=1``. Workers are started
            with ``spawn``: call ``fit`` under ``if __name__ == "__main__":`` in a
            script, and keep custom degraders and envs in importable modules (see
            :mod:`s3rr_gym.phase1.executors`).
        executor: ``"serial"``, ``"process"`` or ``"ray"`` (each level a Ray task;
            ``pip install 's3rr-gym[ray]'``); ``None`` picks ``"process"`` when
            ``n_jobs != 1``, else ``"serial"``.
        ray_address: the Ray cluster for ``executor="ray"`` (``None``: the Ray this
            process is connected to, else a local one started for the fit).
        torch_threads: torch threads of each level, in this process or a worker
            (default 1, so parallel levels do not oversubscribe the cores and every
            executor gives the same numbers); ``None`` leaves torch's default.

    Example:
        >>> learner = S3RRRewardLearner(seed=0, airl_timesteps=100_000)
        >>> learner.airl.total_timesteps
        100000
    """

    def __init__(
        self,
        *,
        seed: int = 0,
        airl_timesteps: Optional[int] = None,
        rollouts_per_level: Optional[int] = None,
        regression_iterations: Optional[int] = None,
        progress: bool = True,
        tensorboard_log: Optional[str] = None,
        airl: Optional[AIRLConfig] = None,
        rollout: Optional[RolloutConfig] = None,
        curve: Optional[CurveConfig] = None,
        regression: Optional[RegressionConfig] = None,
        n_jobs: int = 1,
        executor: Optional[str] = None,
        ray_address: Optional[str] = None,
        torch_threads: Optional[int] = 1,
    ):
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
            raise ConfigError(f"seed must be an int, got {seed!r}")
        self.seed = int(seed)
        airl = airl or AIRLConfig()
        if airl_timesteps is not None:
            airl = airl.replace(total_timesteps=airl_timesteps)
        rollout = rollout or RolloutConfig()
        if rollouts_per_level is not None:
            rollout = RolloutConfig(**{**config_to_dict(rollout), "rollouts_per_level": rollouts_per_level})
        regression = regression or RegressionConfig()
        if regression_iterations is not None:
            regression = RegressionConfig(**{**config_to_dict(regression), "iterations": regression_iterations})
        self.airl, self.rollout, self.curve, self.regression = airl, rollout, curve or CurveConfig(), regression
        self.progress = bool(progress)
        self.tensorboard_log = None if tensorboard_log is None else str(tensorboard_log)
        self.executor = make_executor(executor, n_jobs=n_jobs, torch_threads=torch_threads, ray_address=ray_address)

    def fit(
        self,
        demos: Any,
        env_id: str,
        degrader: Union[str, Degrader, Sequence[Any]] = "noise",
        *,
        env_kwargs: Optional[Mapping[str, Any]] = None,
        checkpoint_dir: Optional[Union[str, os.PathLike]] = None,
    ) -> S3RRResult:
        """Run phases 1–3 and return the learned reward.

        Args:
            demos: imitation ``Trajectory`` objects (or mappings with obs/acts).
            env_id: a registered Gymnasium id, e.g. ``"HalfCheetah-v4"``.
            degrader: a registered name, a :class:`Degrader`, or a list of them.
            env_kwargs: passed to ``gymnasium.make``.
            checkpoint_dir: a folder where every finished level (and the degrader's
                shared step) is written as soon as it finishes; a fit restarted with
                the same arguments reuses them and runs only the rest. A folder
                written for other demos, env, degrader settings, AIRL / rollout
                settings, seed or package version is refused
                (:class:`~s3rr_gym.errors.CheckpointMismatchError`). Curve and
                regression settings may change between runs.

        Raises:
            InvalidDemonstrationsError, SpaceMismatchError, UnsupportedSpaceError,
            UnknownEnvironmentError, UnknownDegraderError: on bad input, before any work.
        """
        started = time.perf_counter()
        trajs = as_trajectories(demos)
        env_kwargs = dict(env_kwargs or {})
        obs_space, act_space = _probe_spaces(env_id, env_kwargs)
        validate_demos(trajs, obs_space, act_space)
        deg = resolve(degrader)
        deg.levels(trajs)  # schedule errors (e.g. too few demos) surface before any work
        progress = _Progress(self.progress)
        log.info("fit on %s: %d demos, degrader %s, seed %d", env_id, len(trajs), deg.name, self.seed)
        metrics = open_metrics(self.tensorboard_log)
        timings: Dict[str, float] = {}
        # SB3 seeds the global RNGs; keep the caller's state as it was.
        with preserved_global_rng():
            try:
                th.manual_seed(self.seed)
                t = time.perf_counter()
                ctx = DegradationContext(
                    env_id=env_id, env_kwargs=env_kwargs, airl=self.airl, rollout=self.rollout,
                    seed=self.seed, progress=progress,
                )
                out = deg.degrade(trajs, ctx, executor=self.executor, checkpoint_dir=checkpoint_dir)
                dataset = out.dataset(deg.name)
                timings["degradation_s"] = time.perf_counter() - t
                log.info("phase 1 done: %d trajectories at %d levels (%.1f s)",
                         len(dataset), len(dataset.levels), timings["degradation_s"])
                if metrics is not None:
                    metrics.log_dataset(dataset)

                t = time.perf_counter()
                levels, means = dataset.level_means("reference")
                curve = fit_sigmoid(levels, means, self.curve)
                timings["curve_s"] = time.perf_counter() - t
                log.info("phase 2 done: sigmoid fit r2=%.3g%s", curve.r2,
                         f" (degenerate: {curve.reason})" if curve.degenerate else "")

                t = time.perf_counter()
                reward = LearnedReward(
                    obs_space, act_space, hidden_sizes=self.regression.hidden_sizes,
                    ensemble_size=self.regression.ensemble_size,
                    use_actions=self.regression.use_actions, env_id=env_id,
                )
                reg = regress(reward, dataset, curve, self.regression, seed=self.seed, progress=progress)
                timings["regression_s"] = time.perf_counter() - t
                log.info("phase 3 done: %d reward net(s) regressed (%.1f s)",
                         reward.ensemble_size, timings["regression_s"])
            finally:
                progress.close()
                if metrics is not None:
                    metrics.close()
        timings["total_s"] = time.perf_counter() - started
        diagnostics = fit_diagnostics(
            env_id=env_id, degrader=deg, output=out, curve=curve, regression=reg, seed=self.seed,
            timings=timings,
            configs={"airl": self.airl, "rollout": self.rollout, "curve": self.curve, "regression": self.regression},
        )
        return S3RRResult(reward_net=reg.reward, dataset=dataset, curve=curve, diagnostics=diagnostics,
                          reference_reward=out.reference_reward)


def _probe_spaces(env_id: str, env_kwargs: Mapping[str, Any]) -> Tuple[gym.Space, gym.Space]:
    if not isinstance(env_id, str):
        raise UnknownEnvironmentError(f"env_id must be a string, got {type(env_id).__name__}")
    try:
        env = gym.make(env_id, **env_kwargs)
    except gym.error.Error as exc:
        raise UnknownEnvironmentError(f"cannot make env {env_id!r}: {exc}") from exc
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()
