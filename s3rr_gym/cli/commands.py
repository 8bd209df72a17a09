"""The subcommands of ``s3rr-gym``: demos, fit, train, evaluate, degraders, quickstart.

Each ``cmd_*`` takes the parsed arguments and returns the exit status; the packages'
modules are imported inside them, so ``s3rr-gym --help`` starts fast.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
from pathlib import Path
from typing import Any, Dict, Iterator, Mapping

import gymnasium as gym

from s3rr_gym._compat import make_env
from s3rr_gym.cli.settings import build_config, load_config, parse_pairs
from s3rr_gym.errors import ConfigError, EnvironmentMismatchError, UnknownEnvironmentError

PROG = "s3rr-gym"


# -- helpers -----------------------------------------------------------------------------------
def _progress(args: argparse.Namespace):
    from s3rr_gym.progress import Progress

    return Progress(enabled=not args.quiet)


def _info(msg: str) -> None:
    """A result line on stdout (kept with --quiet: it is the command's output)."""
    print(msg, flush=True)


OVERWRITE_HINT = "pass --overwrite"
MISMATCH_FLAG = "--allow-env-mismatch"


@contextlib.contextmanager
def _mismatch_names_the_flag() -> Iterator[None]:
    """An :class:`EnvironmentMismatchError` from the Python API names ``allow_env_mismatch=True``;
    on the command line the fix is ``--allow-env-mismatch``."""
    try:
        yield
    except EnvironmentMismatchError as exc:
        text = str(exc)
        cli = text.replace("allow_env_mismatch=True", MISMATCH_FLAG)
        if cli == text:
            cli = f"{text}; pass {MISMATCH_FLAG} to go ahead anyway"
        raise EnvironmentMismatchError(cli) from exc


#: SB3 seeds numpy's global generator (< 2**32) with the seed and its envs with seed + i.
MAX_AGENT_SEED = 2**31 - 1


def _check_agent_seed(seed: int) -> None:
    if not 0 <= seed <= MAX_AGENT_SEED:
        raise ConfigError(f"--seed must be an int between 0 and 2**31 - 1, got {seed}")


def _check_reward_env(reward: Any, env_id: str, env_kwargs: Mapping[str, Any], *, allow: bool) -> None:
    """Compare the reward with the env it is about to wrap, before any training."""
    from s3rr_gym.wrappers import check_reward_matches_env

    try:
        env = make_env(env_id, **dict(env_kwargs))
    except gym.error.Error as exc:
        raise UnknownEnvironmentError(f"cannot make env {env_id!r}: {exc}") from exc
    except TypeError as exc:
        raise ConfigError(f"cannot make {env_id} with the env kwargs {dict(env_kwargs)!r}: {exc}") from exc
    try:
        check_reward_matches_env(reward, env, allow_env_mismatch=allow)
    finally:
        env.close()


# -- demos -----------------------------------------------------------------------------------------
def cmd_demos(args: argparse.Namespace) -> int:
    from s3rr_gym.agents import check_agent_target
    from s3rr_gym.demos import check_demos_target, make_demos, save_demos

    if args.target_return is None and args.from_checkpoint is None:
        raise ConfigError(
            "give --target-return (train PPO until it reaches it) or --from-checkpoint AGENT.zip"
        )
    _check_agent_seed(args.seed)
    # refuse existing outputs before training, not after
    check_demos_target(args.output, overwrite=args.overwrite, hint=OVERWRITE_HINT)
    if args.save_agent:
        check_agent_target(args.save_agent, overwrite=args.overwrite, hint=OVERWRITE_HINT)
    with _progress(args) as progress:
        demos = make_demos(
            args.env, target_return=args.target_return, n_episodes=args.n,
            max_timesteps=args.max_timesteps, checkpoint=args.from_checkpoint, algo=args.algo,
            seed=args.seed, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
            deterministic=args.deterministic, hyperparams=parse_pairs(args.hyperparams, "--hyperparams"),
            env_kwargs=parse_pairs(args.env_kwargs, "--env-kwargs"),
            max_episode_steps=args.max_episode_steps, progress=progress, save_agent=args.save_agent,
            overwrite=args.overwrite, trust_pickle=args.trust_pickle,
        )
    out = save_demos(args.output, demos, overwrite=args.overwrite)
    info = demos.info
    reached = info.get("reached")
    how = (f"from {args.from_checkpoint}" if args.from_checkpoint else
           f"PPO after {info['timesteps_trained']} steps" + ("" if reached else " (target NOT reached)"))
    _info(f"wrote {len(demos.trajectories)} demos to {out}: true return {info['return_mean']:.1f} "
          f"± {info['return_std']:.1f} (min {info['return_min']:.1f}, max {info['return_max']:.1f}), "
          f"{how}")
    if info.get("saved_agent"):
        _info(f"saved the demonstrator to {info['saved_agent']}")
    return 0


# -- fit ---------------------------------------------------------------------------------------------
def _fit_settings(args: argparse.Namespace) -> Dict[str, Any]:
    """Config file sections with the command-line flags applied on top."""
    from s3rr_gym.config import AIRLConfig, CurveConfig, RegressionConfig, RolloutConfig

    cfg = load_config(args.config)
    where = args.config or "the config"
    airl = dict(cfg.get("airl") or {})
    rollout = dict(cfg.get("rollout") or {})
    regression = dict(cfg.get("regression") or {})
    if args.airl_timesteps is not None:
        airl["total_timesteps"] = args.airl_timesteps
    if args.rollouts_per_level is not None:
        rollout["rollouts_per_level"] = args.rollouts_per_level
    if args.regression_iterations is not None:
        regression["iterations"] = args.regression_iterations
    if args.ensemble_size is not None:
        regression["ensemble_size"] = args.ensemble_size
    deg = cfg.get("degrader")
    deg_kwargs: Dict[str, Any] = {}
    if isinstance(deg, Mapping):
        deg_kwargs = {k: v for k, v in deg.items() if k != "name"}
        deg_name = deg.get("name")
    else:
        deg_name = deg
    if args.degrader is not None:
        if deg_kwargs and deg_name not in (None, args.degrader):
            raise ConfigError(
                f"--degrader {args.degrader} conflicts with the settings for degrader {deg_name!r} in {where}"
            )
        deg_name = args.degrader
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    env_kwargs.update(parse_pairs(args.env_kwargs, "--env-kwargs"))
    settings = {
        "seed": args.seed if args.seed is not None else cfg.get("seed", 0),
        "airl": build_config(AIRLConfig, airl, f"{where} [airl]"),
        "rollout": build_config(RolloutConfig, rollout, f"{where} [rollout]"),
        "curve": build_config(CurveConfig, cfg.get("curve") or {}, f"{where} [curve]"),
        "regression": build_config(RegressionConfig, regression, f"{where} [regression]"),
        "degrader": deg_name or "noise",
        "degrader_kwargs": deg_kwargs,
        "env_kwargs": env_kwargs,
        "n_jobs": args.n_jobs if args.n_jobs is not None else cfg.get("n_jobs", 1),
        "executor": cfg.get("executor"),
        "torch_threads": cfg.get("torch_threads"),
    }
    settings["degrader_spec"] = {"name": settings["degrader"], **deg_kwargs}
    return settings


def cmd_fit(args: argparse.Namespace) -> int:
    from s3rr_gym.degraders import get
    from s3rr_gym.demos.convert import as_trajectories
    from s3rr_gym.learner import S3RRRewardLearner
    from s3rr_gym.run_folder import RunWriter, check_target

    out = Path(args.output)
    check_target(out, overwrite=args.overwrite, hint=OVERWRITE_HINT)  # before any work
    if args.checkpoint_dir:
        ck, target = Path(args.checkpoint_dir).resolve(), out.resolve()
        if ck == target or target in ck.parents:
            raise ConfigError(f"--checkpoint-dir {args.checkpoint_dir} lies inside the output folder {out}, which is "
                              "written whole at the end (and replaced by --overwrite); put the checkpoint beside "
                              f"it, e.g. --checkpoint-dir {out.name}.ckpt")
    s = _fit_settings(args)
    demos = as_trajectories(args.demos)  # read once: the report describes them too
    try:
        degrader = get(s["degrader"], **s["degrader_kwargs"])
    except TypeError as exc:
        raise ConfigError(f"bad settings for degrader {s['degrader']!r}: {exc}") from exc
    # the run is written into a temporary sibling and renamed into place at the end
    with RunWriter(out, overwrite=args.overwrite, hint=OVERWRITE_HINT) as writer:
        tb = str(out / "tb") if args.tensorboard else None
        learner_kwargs: Dict[str, Any] = dict(
            seed=s["seed"], progress=not args.quiet, tensorboard_log=str(writer.staging / "tb") if tb else None,
            airl=s["airl"], rollout=s["rollout"], curve=s["curve"], regression=s["regression"],
        )
        # parallel settings only when asked, so a plain fit runs with the learner's defaults
        if s["n_jobs"] not in (None, 1):
            learner_kwargs["n_jobs"] = s["n_jobs"]
        for key in ("executor", "torch_threads"):
            if s[key] is not None:
                learner_kwargs[key] = s[key]
        learner = S3RRRewardLearner(**learner_kwargs)
        fit_kwargs: Dict[str, Any] = {"env_kwargs": s["env_kwargs"]}
        if args.checkpoint_dir:
            fit_kwargs["checkpoint_dir"] = args.checkpoint_dir
        result = learner.fit(demos, args.env, degrader=degrader, **fit_kwargs)
        extra = {
            "env_kwargs": s["env_kwargs"], "demos_source": str(args.demos),
            "command": [PROG, *(args.argv or [])], "tensorboard_log": tb,
        }
        writer.write_result(result, demos=demos, extra=extra, plots=not args.no_plots,
                            degrader=s["degrader_spec"])
        report = json.loads((writer.staging / "report.json").read_text())
    corr = (report.get("correlation") or {}).get("degradation_data") or {}
    pearson = corr.get("pearson")
    _info(f"wrote the run folder {out}: reward/, dataset.npz ({len(result.dataset)} trajectories, "
                f"{len(result.dataset.levels)} levels), curve.json, report.json"
                + (", plots/" if report.get("files", {}).get("degradation_curve") else ""))
    _info("learned vs true return on the degradation data (optimistic): Pearson "
                + (f"{pearson:.3f}" if isinstance(pearson, float) else "n/a")
                + ("; curve fit DEGENERATE: " + result.curve.reason if result.curve.degenerate else ""))
    if tb:
        _info(f"TensorBoard logs: {tb} (tensorboard --logdir {tb})")
    return 0


# -- train ---------------------------------------------------------------------------------------------
def cmd_train(args: argparse.Namespace) -> int:
    from s3rr_gym.agents import check_agent_target, evaluate_agent, plain_hyperparams, train_on_reward, write_json
    from s3rr_gym.run_folder import open_reward

    # numbers first: nothing is read or built for a command that cannot run
    if args.timesteps <= 0:
        raise ConfigError(f"--timesteps must be positive, got {args.timesteps}")
    if args.eval_episodes <= 0:
        raise ConfigError(f"--eval-episodes must be positive, got {args.eval_episodes}")
    _check_agent_seed(args.seed)
    if args.n_envs is not None:
        if args.n_envs <= 0:
            raise ConfigError(f"--n-envs must be a positive number of PPO envs, got {args.n_envs} "
                              "(leave it out for rl-zoo's default)")
        if args.algo == "sac" and args.n_envs != 1:
            raise ConfigError(f"--n-envs applies to --algo ppo only (SAC trains on one env), got {args.n_envs}")
    run = Path(args.run)
    reward, folder = open_reward(run)
    env_id = args.env or (folder.env_id if folder is not None else None) or reward.env_id
    if env_id is None:
        raise ConfigError(f"the run folder {run} does not record its env; pass --env")
    if not args.env:  # read from a file: only an id registered already, nothing imported to find it
        from s3rr_gym.trust import registered_env_id

        registered_env_id(env_id, f"the run folder {run}")
    env_kwargs = dict(folder.env_kwargs) if folder is not None else {}
    agent_path = check_agent_target(args.output, overwrite=args.overwrite, hint=OVERWRITE_HINT)
    allow = args.allow_env_mismatch
    with _mismatch_names_the_flag():
        _check_reward_env(reward, env_id, env_kwargs, allow=allow)  # before any training
        with _progress(args) as progress:
            agent = train_on_reward(
                reward, env_id, args.timesteps, algo=args.algo, seed=args.seed, env_kwargs=env_kwargs,
                hyperparams=parse_pairs(args.hyperparams, "--hyperparams"), n_envs=args.n_envs,
                normalize_reward=args.normalize_reward, progress=progress, tensorboard_log=args.tensorboard_log,
                allow_env_mismatch=allow,
            )
        saved = agent.save(agent_path, overwrite=args.overwrite)
        # evaluated on the true reward: the wrapper keeps it in info["original_reward"]
        result = evaluate_agent(agent, env_id, n_episodes=args.eval_episodes, seed=args.seed + 10_000,
                                env_kwargs=env_kwargs, reward=reward, deterministic=True,
                                allow_env_mismatch=allow)
    evaluation = {
        "agent": str(saved), "algo": args.algo, "timesteps": args.timesteps, "env_id": env_id,
        "env_kwargs": env_kwargs, "run": str(run), "seed": args.seed, "deterministic": True,
        "true_return_mean": result["true_return_mean"], "true_return_std": result["true_return_std"],
        "learned_return_mean": result["learned_return_mean"], "episodes": result["episodes"],
        "hyperparams": plain_hyperparams(agent.hyperparams), "vecnormalize": agent.vecnorm is not None,
        "reward_env_id": reward.env_id, "allow_env_mismatch": allow,
    }
    eval_path = write_json(saved.with_name(saved.name[:-4] + ".eval.json"), evaluation)
    _info(f"saved the agent to {saved}; true return over {len(result['episodes'])} episodes: "
          f"{result['true_return_mean']:.1f} ± {result['true_return_std']:.1f} (evaluation: {eval_path})")
    return 0


# -- evaluate --------------------------------------------------------------------------------------
def cmd_evaluate(args: argparse.Namespace) -> int:
    from s3rr_gym._util import jsonable
    from s3rr_gym.agents import write_json
    from s3rr_gym.demos.convert import as_trajectories
    from s3rr_gym.demos.formats import recorded_env_id
    from s3rr_gym.evaluation import reward_correlation
    from s3rr_gym.run_folder import DATASET_FILE, open_reward, read_dataset

    run = Path(args.run)
    reward, folder = open_reward(run)
    run_env = folder.env_id if folder is not None else reward.env_id
    recorded = None
    if args.trajectories:
        recorded = recorded_env_id(args.trajectories)
        if recorded is not None and run_env is not None and recorded != run_env and not args.allow_env_mismatch:
            raise EnvironmentMismatchError(
                f"the trajectories {args.trajectories} were recorded on {recorded!r} but the reward was "
                f"learned on {run_env!r}; evaluate on {run_env} trajectories, or pass {MISMATCH_FLAG} "
                "to compare them anyway (a transfer)"
            )
        trajs = as_trajectories(args.trajectories)
        source, note = str(args.trajectories), "held-out trajectories given with --trajectories"
        name = Path(str(args.trajectories).replace(":", "_")).name
        name = name[:-4] if name.endswith(".npz") else name
    else:
        if folder is None:
            raise ConfigError(f"{run} is a reward folder without a dataset; pass --trajectories")
        trajs = [d.trajectory for d in read_dataset(folder.path)]
        source, note = str(folder.path / DATASET_FILE), "the degradation data the reward was fitted on (optimistic)"
        name = "degradation_data"
    corr = reward_correlation(reward, trajs)
    out_dir = Path(args.output) if args.output else run / "evaluation"
    report: Dict[str, Any] = {
        "run": str(run), "env_id": run_env,
        "env_kwargs": dict(folder.env_kwargs) if folder is not None else None,
        "trajectories": source, "trajectories_env_id": recorded, "set": note, **corr.to_dict(),
        "true_return_min": float(corr.true.min()), "true_return_max": float(corr.true.max()),
        "returns": {"true": corr.true.tolist(), "learned": corr.learned.tolist()},
    }
    plot = None
    if not args.no_plots:
        try:
            from s3rr_gym.evaluation.plots import plot_return_scatter

            plot = plot_return_scatter(reward, out_dir / f"{name}_scatter.png", held_out=trajs,
                                       title=f"Learned vs true return: {name}")
        except ImportError as exc:
            logging.getLogger("s3rr_gym.cli").warning("no plot: %s", exc)
    report["plot"] = str(plot) if plot else None
    path = write_json(out_dir / f"{name}.json", report)
    report["report"] = str(path)
    print(json.dumps(jsonable({k: v for k, v in report.items() if k != "returns"}), indent=2))
    return 0


# -- degraders / quickstart -----------------------------------------------------------------------
def cmd_degraders(args: argparse.Namespace) -> int:
    from s3rr_gym.degraders import describe

    names = describe()
    if args.json:
        print(json.dumps(names, indent=2))
        return 0
    width = max((len(n) for n in names), default=0)
    for name, text in names.items():
        print(f"{name:<{width}}  {text or '(no description)'}")
    return 0


def _quickstart_module():
    try:
        from s3rr_gym import quickstart
    except ImportError:
        return None
    return quickstart if hasattr(quickstart, "run") else None


def cmd_quickstart(args: argparse.Namespace) -> int:
    qs = _quickstart_module()
    if qs is None:  # pragma: no cover - the module ships with the package
        raise ConfigError("this installation has no s3rr_gym.quickstart module")
    budget = qs.budget_for(tiny=args.tiny, full=args.full)
    report = qs.run(args.env, degrader=args.degrader, seed=args.seed, budget=budget, out=args.out,
                    progress=not args.quiet, overwrite=args.overwrite)
    print(json.dumps(report, indent=2, default=str))
    return 0
