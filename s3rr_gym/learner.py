"""S3RRRewardLearner: runs the three phases in order, and S3RRResult, what it returns."""

from __future__ import annotations

import inspect
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
import torch as th

from s3rr_gym._compat import make_env
from s3rr_gym._util import preserved_global_rng
from s3rr_gym._validate import check_device_available, check_env_kwargs, check_folder_path, check_seed
from s3rr_gym.config import AIRLConfig, CurveConfig, PPOConfig, RegressionConfig, RolloutConfig
from s3rr_gym.degraders.base import DegradationContext, Degrader
from s3rr_gym.degraders.registry import resolve
from s3rr_gym.demos.convert import as_trajectories, validate_demos
from s3rr_gym.errors import ConfigError, SpaceMismatchError, UnknownEnvironmentError
from s3rr_gym.evaluation.report import fit_diagnostics
from s3rr_gym.logs import get_logger, open_metrics
from s3rr_gym.phase1.airl import ReferenceReward
from s3rr_gym.phase1.dataset import DegradationDataset
from s3rr_gym.phase1.executors import make_executor
from s3rr_gym.phase2.curve import SigmoidCurve, fit_sigmoid
from s3rr_gym.phase3.regression import regress
from s3rr_gym.progress import Progress as _Progress
from s3rr_gym.reward import LearnedReward
from s3rr_gym.run_folder import read_run, save_run


@dataclass(frozen=True)
class S3RRResult:
    """What :meth:`S3RRRewardLearner.fit` returns (immutable).

    Attributes:
        reward_net: the learned reward (a :class:`LearnedReward`).
        dataset: every degraded trajectory with its η and reference return.
        curve: the fitted degradation curve (``curve.degenerate`` flags bad fits).
        diagnostics: per-phase wall times, AIRL stats, per-level returns, fit quality.

    Example (a budget of seconds on Pendulum-v1, :meth:`S3RRRewardLearner.tiny`;
    ``S3RRRewardLearner(seed=0)`` is the package's real budget):
        >>> from s3rr_gym.degraders.noise import NoiseDegrader
        >>> from s3rr_gym.phase1.rollouts import random_episodes
        >>> demos = random_episodes(lambda: gym.make("Pendulum-v1"), 2, seed=0)
        >>> result = S3RRRewardLearner.tiny().fit(demos, "Pendulum-v1", degrader=NoiseDegrader(levels=[0.0, 1.0]))
        >>> result.dataset.levels, result.reward_net.ensemble_size
        ((0.0, 1.0), 1)
        >>> LearnedReward.load(result.save("runs/pendulum", report=False)).env_id
        'Pendulum-v1'
    """

    reward_net: LearnedReward
    dataset: DegradationDataset
    curve: SigmoidCurve
    diagnostics: Mapping[str, Any] = field(default_factory=dict)
    reference_reward: Optional[ReferenceReward] = None
    """The reference reward g(s) that scored the degradation data (AIRL's state-only
    term; for evaluation, e.g. as a baseline). Not saved by :meth:`save`."""

    def save(self, path: Union[str, os.PathLike], *, report: bool = True, overwrite: bool = False) -> Path:
        """Write the run folder (:mod:`s3rr_gym.run_folder`): ``reward/``,
        ``dataset.npz`` (per-trajectory arrays with terminal flags, η, returns),
        ``curve.json``, ``diagnostics.json``, ``config.json`` (with the env kwargs)
        and, with ``report``, ``report.json`` and ``plots/`` (see :mod:`s3rr_gym.evaluation.report`).

        The folder is written beside ``path`` and renamed into place in one step, so
        an interrupted save never leaves a half-written run.

        Raises:
            ArtifactError: ``path`` already holds a run and ``overwrite`` is False, or
                it is something else that is never replaced (a file, another folder).
        """
        return save_run(self, path, report=report, overwrite=overwrite)

    @classmethod
    def load(cls, path: Union[str, os.PathLike]) -> "S3RRResult":
        """Read a run folder written by :meth:`save` or ``s3rr-gym fit`` back (the
        reference reward is not saved: ``reference_reward`` is ``None``).

        Raises:
            ArtifactError: no run folder there, or an incomplete one.
        """
        run = read_run(path)
        return cls(reward_net=run.reward(), dataset=run.dataset(), curve=run.curve(),
                   diagnostics=run.diagnostics())


log = get_logger("learner")


@dataclass(frozen=True)
class RewardFit:
    """What :meth:`S3RRRewardLearner.fit_reward` returns: phases 2 and 3 of a dataset.

    Attributes:
        reward_net: the learned reward.
        curve: the fitted degradation curve.
        regression: phase 3's record (losses, members, data sizes).
        timings: ``curve_s`` and ``regression_s``.
    """

    reward_net: LearnedReward
    curve: SigmoidCurve
    regression: Any
    timings: Mapping[str, float] = field(default_factory=dict)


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
        torch_threads: the fit's one torch-threads setting. ``"auto"`` (default): 1
            thread for each phase-1 level, in this process or a worker (so parallel
            levels do not oversubscribe the cores and every executor gives the same
            numbers), and the phase-3 regression with torch's setting as it is; an int:
            that many threads for each level and for the regression; ``None``: torch's
            setting left as it is everywhere (in a worker: torch's default).
            (``RegressionConfig.torch_threads`` is deprecated; it still sets the
            regression's threads when this is not an int.)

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
        torch_threads: Union[int, None, str] = "auto",
    ):
        self.seed = check_seed(seed)
        for name, value, cls in (("airl", airl, AIRLConfig), ("rollout", rollout, RolloutConfig),
                                 ("curve", curve, CurveConfig), ("regression", regression, RegressionConfig)):
            if value is not None and not isinstance(value, cls):
                raise ConfigError(f"{name} must be an {cls.__name__} or None, got {type(value).__name__}")
        airl = airl or AIRLConfig()
        if airl_timesteps is not None:
            airl = airl.replace(total_timesteps=airl_timesteps)
        rollout = rollout or RolloutConfig()
        if rollouts_per_level is not None:
            rollout = rollout.replace(rollouts_per_level=rollouts_per_level)
        regression = regression or RegressionConfig()
        if regression_iterations is not None:
            regression = regression.replace(iterations=regression_iterations)
        self.airl, self.rollout, self.curve, self.regression = airl, rollout, curve or CurveConfig(), regression
        check_device_available(self.airl.device, "airl.device")
        if not isinstance(progress, (bool, np.bool_)):
            raise ConfigError(f"progress must be True or False, got {progress!r}")
        self.progress = bool(progress)
        if tensorboard_log is not None:
            check_folder_path(tensorboard_log, "tensorboard_log")
        self.tensorboard_log = None if tensorboard_log is None else str(tensorboard_log)
        if isinstance(torch_threads, str) and torch_threads != "auto":
            raise ConfigError(f"torch_threads must be 'auto', a positive int or None, got {torch_threads!r}")
        self.executor = make_executor(executor, n_jobs=n_jobs, torch_threads=1 if torch_threads == "auto" else
                                      torch_threads, ray_address=ray_address)
        self.torch_threads = torch_threads if torch_threads is None or torch_threads == "auto" else int(torch_threads)

    @classmethod
    def tiny(cls, *, seed: int = 0, **settings: Any) -> "S3RRRewardLearner":
        """A learner with a budget of seconds (256 AIRL steps on 2 envs, one rollout a
        level, one reward net of 20 iterations, no progress lines): for examples, smoke
        tests and checking an install, not for a reward worth using. ``settings``
        replace any of these (the keywords of the constructor).

        Example:
            >>> S3RRRewardLearner.tiny().airl.total_timesteps
            256
        """
        budget: Dict[str, Any] = {
            "airl": AIRLConfig(total_timesteps=256, n_envs=2, demo_batch_size=64,
                               ppo=PPOConfig(n_steps=64, batch_size=64)),
            "rollouts_per_level": 1,
            "progress": False,
            "regression": RegressionConfig(iterations=20, ensemble_size=1, n_snippets=100),
        }
        return cls(seed=seed, **{**budget, **settings})

    def fit(
        self,
        demos: Any,
        env_id: str,
        degrader: Union[str, Degrader, Sequence[Any]] = "noise",
        *,
        env_kwargs: Optional[Mapping[str, Any]] = None,
        checkpoint_dir: Optional[Union[str, os.PathLike]] = None,
        demo_bounds: str = "warn",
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
            demo_bounds: demos outside the env's observation / action bounds:
                ``"warn"`` (a :class:`~s3rr_gym.errors.DemoBoundsWarning` with the
                fraction outside), ``"error"`` or ``"ignore"``
                (see :func:`s3rr_gym.demos.convert.check_demo_bounds`).

        Raises:
            InvalidDemonstrationsError, SpaceMismatchError, UnsupportedSpaceError,
            UnknownEnvironmentError, UnknownDegraderError: on bad input, before any work.
        """
        started = time.perf_counter()
        env_kwargs = check_env_kwargs(env_kwargs)
        if checkpoint_dir is not None:
            check_folder_path(checkpoint_dir, "checkpoint_dir")
        trajs = as_trajectories(demos)
        obs_space, act_space = _probe_spaces(env_id, env_kwargs)
        validate_demos(trajs, obs_space, act_space, bounds=demo_bounds, env_id=env_id)
        deg = resolve(degrader)
        deg.levels(trajs)  # schedule errors (e.g. too few demos) surface before any work
        _check_rollout_env(env_id, env_kwargs, self.airl, self.rollout, self.seed)  # and rollout-only settings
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
                _check_level_trajectories(out, obs_space, act_space, deg.name)
                dataset = out.dataset(deg.name)
                timings["degradation_s"] = time.perf_counter() - t
                log.info("phase 1 done: %d trajectories at %d levels (%.1f s)",
                         len(dataset), len(dataset.levels), timings["degradation_s"])
                if metrics is not None:
                    metrics.log_dataset(dataset)

                curve, reg, phase_timings = self._phases_2_3(dataset, env_id, obs_space, act_space, trajs, progress)
                timings.update(phase_timings)
            finally:
                progress.close()
                if metrics is not None:
                    metrics.close()
        timings["total_s"] = time.perf_counter() - started
        diagnostics = fit_diagnostics(
            env_id=env_id, env_kwargs=env_kwargs, degrader=deg, output=out, curve=curve, regression=reg, seed=self.seed,
            timings=timings,
            configs={"airl": self.airl, "rollout": self.rollout, "curve": self.curve, "regression": self.regression},
        )
        return S3RRResult(reward_net=reg.reward, dataset=dataset, curve=curve, diagnostics=diagnostics,
                          reference_reward=out.reference_reward)

    def fit_reward(
        self,
        dataset: DegradationDataset,
        env_id: str,
        *,
        demos: Any = None,
        env_kwargs: Optional[Mapping[str, Any]] = None,
    ) -> RewardFit:
        """Phases 2 and 3 alone: the curve and the regressed reward of a degradation
        dataset that phase 1 made earlier (a run folder's ``dataset``, or several pooled).

        The same steps as :meth:`fit` after phase 1, with this learner's ``curve`` and
        ``regression`` settings and seed: try other phase-3 settings without running
        AIRL again, or pool the data of two fits.

        Args:
            dataset: a :class:`~s3rr_gym.phase1.dataset.DegradationDataset`.
            env_id: the env the dataset was made on (its spaces shape the reward).
            demos: the demos the dataset was made from; phase 3 uses them when
                ``regression.use_demos`` (the default), and may be left out otherwise.
            env_kwargs: passed to ``gymnasium.make``.

        Raises:
            ConfigError: ``dataset`` is not a DegradationDataset, ``use_demos`` without
                demos, or a trajectory with non-finite values.
            SpaceMismatchError: a trajectory or a demo does not fit the env's spaces.
            InvalidDemonstrationsError: demos that ``fit`` would refuse too.
            NonFiniteWeightsError: the regression diverged.

        Example:
            >>> from s3rr_gym.degraders.noise import NoiseDegrader
            >>> from s3rr_gym.phase1.rollouts import random_episodes
            >>> demos = random_episodes(lambda: gym.make("Pendulum-v1"), 2, seed=0)
            >>> learner = S3RRRewardLearner.tiny()
            >>> first = learner.fit(demos, "Pendulum-v1", degrader=NoiseDegrader(levels=[0.0, 1.0]))
            >>> again = learner.fit_reward(first.dataset, "Pendulum-v1", demos=demos)
            >>> again.reward_net.ensemble_size, sorted(again.timings)
            (1, ['curve_s', 'regression_s'])
        """
        if not isinstance(dataset, DegradationDataset):
            raise ConfigError(f"dataset must be a DegradationDataset, got {type(dataset).__name__}")
        env_kwargs = check_env_kwargs(env_kwargs)
        trajs = as_trajectories(demos) if demos is not None else None
        if self.regression.use_demos and not trajs:
            raise ConfigError("regression.use_demos=True needs the demos: pass demos=...")
        obs_space, act_space = _probe_spaces(env_id, env_kwargs)
        if trajs:
            validate_demos(trajs, obs_space, act_space, bounds="warn", env_id=env_id)
        _check_trajectories(((f"dataset trajectory {i} (eta={d.eta:g})", d.trajectory) for i, d in enumerate(dataset)),
                            obs_space, act_space)
        progress = _Progress(self.progress)
        try:
            with preserved_global_rng():
                curve, reg, timings = self._phases_2_3(dataset, env_id, obs_space, act_space, trajs, progress)
        finally:
            progress.close()
        return RewardFit(reward_net=reg.reward, curve=curve, regression=reg, timings=timings)

    def _phases_2_3(self, dataset: DegradationDataset, env_id: str, obs_space: gym.Space, act_space: gym.Space,
                    demos: Optional[Sequence[Any]], progress: Any) -> Tuple[SigmoidCurve, Any, Dict[str, float]]:
        """The curve of the dataset's level means, then the regressed reward."""
        timings: Dict[str, float] = {}
        t = time.perf_counter()
        levels, means = dataset.level_means("reference")
        curve = fit_sigmoid(levels, means, self.curve)
        timings["curve_s"] = time.perf_counter() - t
        log.info("phase 2 done: %s curve, r2=%.3g%s", curve.method, curve.r2,
                 f" (degenerate: {curve.reason})" if curve.degenerate
                 else f" ({curve.reason})" if curve.reason else "")

        t = time.perf_counter()
        reward = LearnedReward(
            obs_space, act_space, hidden_sizes=self.regression.hidden_sizes,
            ensemble_size=self.regression.ensemble_size,
            use_actions=self.regression.use_actions, env_id=env_id,
            negative_slope=self.regression.negative_slope,
        )
        reg = regress(reward, dataset, curve, self.regression, seed=self.seed, progress=progress,
                      demos=demos if self.regression.use_demos else None,
                      torch_threads=self.torch_threads if isinstance(self.torch_threads, int) else None)
        reg.reward.check_finite("after phase 3 (the regression diverged)")
        timings["regression_s"] = time.perf_counter() - t
        log.info("phase 3 done: %d reward net(s) regressed (%.1f s)", reward.ensemble_size, timings["regression_s"])
        return curve, reg, timings


def _check_rollout_env(env_id: str, env_kwargs: Mapping[str, Any], airl: AIRLConfig, rollout: RolloutConfig,
                       seed: int) -> None:
    """Make and reset the degraded rollouts' env once when ``rollout`` changes it
    (``env_kwargs``, ``warmup_steps``), so a setting the env cannot take fails before AIRL
    trains rather than at the first rollout."""
    if not (rollout.warmup_steps or rollout.env_kwargs):
        return
    ctx = DegradationContext(env_id=env_id, env_kwargs=env_kwargs, airl=airl, rollout=rollout, seed=seed)
    env = ctx.rollout_env_fn()()
    try:
        env.reset(seed=int(seed))
    finally:
        env.close()


def _check_level_trajectories(out: Any, obs_space: gym.Space, act_space: gym.Space, name: str) -> None:
    """Every level's trajectories must fit the env's spaces and be finite before
    phases 2 and 3 use them (a custom degrader's, or a stored level's)."""
    _check_trajectories(((f"degrader {name!r}, level eta={level.spec.eta:g}, trajectory {j}", traj)
                         for level in out.levels for j, traj in enumerate(level.trajectories)), obs_space, act_space)


def _check_trajectories(items: Any, obs_space: gym.Space, act_space: gym.Space) -> None:
    """``(where, trajectory)`` pairs: each must fit the env's spaces and be finite."""
    obs_shape, act_shape = tuple(obs_space.shape), tuple(act_space.shape)
    for where, traj in items:
        obs, acts = np.asarray(traj.obs), np.asarray(traj.acts)
        if obs.ndim < 1 or obs.shape[1:] != obs_shape or acts.shape[1:] != act_shape \
                or len(obs) != len(acts) + 1 or len(acts) == 0:
            raise SpaceMismatchError(
                f"{where}: observations {obs.shape} and actions {acts.shape} do not fit the env's spaces "
                f"(expected (T + 1, {', '.join(map(str, obs_shape))}) and (T, {', '.join(map(str, act_shape))}))")
        if obs.dtype.kind not in "fiu" or acts.dtype.kind not in "fiu" or not (
                np.all(np.isfinite(obs)) and np.all(np.isfinite(acts))):
            raise ConfigError(f"{where}: observations and actions must be finite numbers")


def _env_kwarg_names(env_id: str) -> Sequence[str]:
    """The keyword arguments ``gymnasium.make(env_id, ...)`` takes (best effort)."""
    names = ["max_episode_steps", "autoreset", "disable_env_checker", "render_mode"]
    try:
        entry = gym.spec(env_id).entry_point
        cls = gym.envs.registration.load_env_creator(entry) if isinstance(entry, str) else entry
        params = inspect.signature(cls).parameters.values()
        names += [p.name for p in params if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)]
    except Exception:  # an entry point without a signature: list make's own only
        pass
    return sorted(set(names))


def _probe_spaces(env_id: str, env_kwargs: Mapping[str, Any]) -> Tuple[gym.Space, gym.Space]:
    if not isinstance(env_id, str):
        raise UnknownEnvironmentError(f"env_id must be a string, got {type(env_id).__name__}")
    try:
        env = make_env(env_id, **env_kwargs)
    except gym.error.Error as exc:
        raise UnknownEnvironmentError(f"cannot make env {env_id!r}: {exc}") from exc
    except TypeError as exc:  # an unknown or ill-typed keyword reaches the env's __init__
        raise ConfigError(
            f"env_kwargs {dict(env_kwargs)!r} are not accepted by {env_id} "
            f"({str(exc).split(' was raised from')[0]}); valid "
            f"keywords: {', '.join(_env_kwarg_names(env_id))}"
        ) from exc
    except (ValueError, OSError, AttributeError, KeyError) as exc:
        raise ConfigError(f"cannot make env {env_id!r} with env_kwargs {dict(env_kwargs)!r}: {exc}") from exc
    try:
        _probe_step(env, env_id)
        return env.observation_space, env.action_space
    finally:
        env.close()


def _probe_step(env: gym.Env, env_id: str) -> None:
    """One reset and one step, before any work: observations of the space's shape and
    a finite reward (an env that broadcasts or returns NaN fails here, not in AIRL)."""
    space = env.observation_space
    if not isinstance(space, gym.spaces.Box) or not isinstance(env.action_space, gym.spaces.Box):
        return  # refused with its own message by validate_demos / check_box_space
    try:
        obs, _ = env.reset(seed=0)
        shapes = [("reset", np.shape(obs))]
        obs, reward, *_ = env.step(env.action_space.sample())
        shapes.append(("step", np.shape(obs)))
    except (ValueError, TypeError, IndexError) as exc:
        raise SpaceMismatchError(f"{env_id} fails a first reset/step with a sampled action: "
                                 f"{type(exc).__name__}: {exc}") from exc
    for where, shape in shapes:
        if tuple(shape) != tuple(space.shape):
            raise SpaceMismatchError(f"{env_id}'s {where}() returned an observation of shape {tuple(shape)}, "
                                     f"but its observation_space has shape {space.shape}; fix the env (or its space)")
    if not np.isfinite(np.asarray(reward, dtype=np.float64)).all():
        raise ConfigError(f"{env_id}'s first step returned the reward {reward!r}; rewards must be finite "
                          "(check env_kwargs)")
