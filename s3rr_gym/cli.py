"""The ``s3rr-gym`` console script (also ``python -m s3rr_gym``).

Subcommands, in the order of a typical session::

    s3rr-gym demos HalfCheetah-v4 --target-return 1000 --n 10 -o demos.npz
    s3rr-gym fit demos.npz HalfCheetah-v4 --degrader weight_sparsity -o runs/cheetah
    s3rr-gym train runs/cheetah --algo sac --timesteps 1000000 -o agent.zip
    s3rr-gym evaluate runs/cheetah --trajectories held_out.npz
    s3rr-gym degraders
    s3rr-gym quickstart --tiny

Settings follow rl-zoo's habits: the main ones are flags, everything else comes from
``--config file.json`` / ``.toml`` (sections ``airl`` with ``ppo``, ``rollout``,
``curve``, ``regression``, ``degrader``; see :func:`load_config`), and
``--hyperparams key:value`` pairs for SB3 agents. Messages and progress go to stderr
(``--quiet`` silences them), results to stdout and files. On bad input the command
prints one line, ``s3rr-gym: error: ...``, and exits with status 1 (``--debug`` shows
the traceback instead).
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import Any, Dict, Iterator, Mapping, Optional, Sequence

import gymnasium as gym

from s3rr_gym._compat import default_env_id, make_env
from s3rr_gym.errors import ConfigError, EnvironmentMismatchError, S3RRError, UnknownEnvironmentError

PROG = "s3rr-gym"

#: Top-level keys of a ``--config`` file.
CONFIG_KEYS = (
    "seed", "airl", "rollout", "curve", "regression", "degrader", "env_kwargs", "n_jobs",
    "executor", "torch_threads",
)


# -- small parsers -------------------------------------------------------------------------
def _literal(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        low = text.lower()
        if low in ("true", "false"):
            return low == "true"
        if low in ("none", "null"):
            return None
        return text


def parse_pairs(pairs: Optional[Sequence[str]], what: str) -> Dict[str, Any]:
    """rl-zoo style ``key:value`` pairs → dict (values as Python literals when they parse).

    Example:
        >>> parse_pairs(["n_steps:256", "use_sde:True", "policy_kwargs:dict(log_std_init=-2)"], "x")
        {'n_steps': 256, 'use_sde': True, 'policy_kwargs': {'log_std_init': -2}}
    """
    out: Dict[str, Any] = {}
    for pair in pairs or ():
        key, sep, value = pair.partition(":")
        if not sep or not key:
            raise ConfigError(f"{what} must be key:value pairs, got {pair!r}")
        if value.startswith("dict(") and value.endswith(")"):
            try:
                tree = ast.parse(value, mode="eval").body
                out[key] = {kw.arg: ast.literal_eval(kw.value) for kw in tree.keywords}  # type: ignore[attr-defined]
                continue
            except (ValueError, SyntaxError, AttributeError) as exc:
                raise ConfigError(f"cannot parse {what} {pair!r}: {exc}") from exc
        out[key] = _literal(value)
    return out


def _read_structured(path: Path) -> Dict[str, Any]:
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    text = path.read_text()
    if path.suffix.lower() == ".toml":
        try:
            import tomllib  # Python >= 3.11
        except ImportError:  # pragma: no cover - Python 3.10
            try:
                import tomli as tomllib  # type: ignore[no-redef]
            except ImportError as exc:
                raise ConfigError("TOML config files need Python >= 3.11 or `pip install tomli`") from exc
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path} is not valid TOML: {exc}") from exc
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a table/object of settings, got {type(data).__name__}")
    return data


def _build_config(cls: type, values: Any, where: str) -> Any:
    """A config dataclass from a mapping; unknown keys name the valid ones."""
    from s3rr_gym.config import AIRLConfig, PPOConfig

    if isinstance(values, cls):
        return values
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where} must be a table/object, got {type(values).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"unknown setting(s) {unknown} in {where}; valid: {', '.join(sorted(names))}")
    kwargs = dict(values)
    if cls is AIRLConfig and "ppo" in kwargs:
        kwargs["ppo"] = _build_config(PPOConfig, kwargs["ppo"], f"{where}.ppo")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"bad {where} settings: {exc}") from exc


def load_config(path: Optional[str]) -> Dict[str, Any]:
    """Read a ``--config`` file (JSON, or TOML by extension) into plain sections.

    Top-level keys: ``seed``, ``airl`` (with a nested ``ppo``), ``rollout``,
    ``curve``, ``regression`` (each holding fields of the config class of the same
    name), ``degrader`` (a name, or ``{"name": ..., <constructor arguments>}``),
    ``env_kwargs``, ``n_jobs``, ``executor``, ``torch_threads``.

    Raises:
        ConfigError: missing / unparsable file, unknown keys.
    """
    if path is None:
        return {}
    data = _read_structured(Path(path))
    unknown = sorted(set(data) - set(CONFIG_KEYS))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in {path}; valid: {', '.join(CONFIG_KEYS)}")
    return data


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
        "airl": _build_config(AIRLConfig, airl, f"{where} [airl]"),
        "rollout": _build_config(RolloutConfig, rollout, f"{where} [rollout]"),
        "curve": _build_config(CurveConfig, cfg.get("curve") or {}, f"{where} [curve]"),
        "regression": _build_config(RegressionConfig, regression, f"{where} [regression]"),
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
    from s3rr_gym.data import as_trajectories
    from s3rr_gym.degraders import get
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
    from s3rr_gym.data import as_trajectories
    from s3rr_gym.demo_io import recorded_env_id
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
    report = qs.run(args.env, degrader=args.degrader, seed=args.seed, budget=budget, out=args.output,
                    progress=not args.quiet, overwrite=args.overwrite)
    print(json.dumps(report, indent=2, default=str))
    return 0


# -- parser ----------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    from s3rr_gym import __version__

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bars or log messages")
    common.add_argument("-v", "--verbose", action="store_true", help="debug log messages")
    common.add_argument("--debug", action="store_true", help="show a traceback on errors")

    p = argparse.ArgumentParser(
        prog=PROG, description="Learn a reward from suboptimal demonstrations (S3RR / SSRR) and "
        "train Stable-Baselines3 agents on it.",
        epilog="Run `s3rr-gym COMMAND --help` for a command's options.",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    d = sub.add_parser("demos", parents=[common], help="make suboptimal demos with SB3 (.npz)",
                       description="Train PPO on the true reward until it reaches --target-return "
                       "(rl-zoo settings, VecNormalize for MuJoCo), or roll out --from-checkpoint, "
                       "and save the episodes as .npz.")
    d.add_argument("env", help="Gymnasium env id, e.g. HalfCheetah-v4")
    d.add_argument("--target-return", type=float, default=None,
                   help="stop training at this evaluation return (a negative one in "
                   "exponent form needs =: --target-return=-1e3)")
    d.add_argument("--n", type=int, default=10, help="number of demo episodes (default 10)")
    d.add_argument("-o", "--output", default="demos.npz", help="output .npz (default demos.npz)")
    d.add_argument("--max-timesteps", type=int, default=200_000, help="PPO budget (default 200000)")
    d.add_argument("--from-checkpoint", default=None, metavar="AGENT.zip",
                   help="roll out this SB3 agent instead")
    d.add_argument("--algo", default=None, choices=["ppo", "sac", "td3", "a2c"],
                   help="algorithm of --from-checkpoint (read from the file by default)")
    d.add_argument("--trust-pickle", action="store_true",
                   help="let SB3 unpickle --from-checkpoint and a vecnormalize.pkl beside it (runs code the "
                        "file holds: only for files you made or trust; see docs/security.md)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--eval-every", type=int, default=None, help="steps between evaluations")
    d.add_argument("--eval-episodes", type=int, default=3, help="episodes per evaluation (default 3)")
    d.add_argument("--deterministic", action="store_true", help="roll out mean actions")
    d.add_argument("--max-episode-steps", type=int, default=None, help="cap episode length")
    d.add_argument("--hyperparams", nargs="*", metavar="KEY:VALUE", help="PPO overrides, e.g. n_steps:256")
    d.add_argument("--env-kwargs", nargs="*", metavar="KEY:VALUE", help="gymnasium.make keyword arguments")
    d.add_argument("--save-agent", default=None, metavar="AGENT.zip", help="also save the demonstrator")
    d.add_argument("--overwrite", action="store_true", help="replace existing output files")
    d.set_defaults(func=cmd_demos)

    f = sub.add_parser("fit", parents=[common], help="learn a reward and write a run folder",
                       description="Run the three S3RR phases and write the run folder: reward/, "
                       "dataset.npz, curve.json, diagnostics.json, config.json, report.json, plots/.")
    f.add_argument("demos",
                   help="demos: .npz, an imitation trajectory folder, or a Minari dataset (minari:ID)")
    f.add_argument("env", help="Gymnasium env id")
    f.add_argument("--degrader", default=None,
                   help="registered degrader (see `s3rr-gym degraders`; default noise)")
    f.add_argument("-o", "--output", required=True, help="run folder to write")
    f.add_argument("--config", default=None, help="JSON or TOML file with any config fields")
    f.add_argument("--airl-timesteps", type=int, default=None)
    f.add_argument("--rollouts-per-level", type=int, default=None)
    f.add_argument("--regression-iterations", type=int, default=None)
    f.add_argument("--ensemble-size", type=int, default=None)
    f.add_argument("--seed", type=int, default=None, help="default 0 (or the config's)")
    f.add_argument("--n-jobs", type=int, default=None, help="levels run in parallel processes")
    f.add_argument("--checkpoint-dir", default=None, help="resume finished levels from this folder")
    f.add_argument("--env-kwargs", nargs="*", metavar="KEY:VALUE", help="gymnasium.make keyword arguments")
    f.add_argument("--tensorboard", action="store_true", help="TensorBoard scalars in RUN/tb")
    f.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    f.add_argument("--overwrite", action="store_true",
                   help="replace an existing run folder (the whole folder, once the new fit is done)")
    f.set_defaults(func=cmd_fit)

    t = sub.add_parser("train", parents=[common], help="train an SB3 agent on a learned reward",
                       description="Train PPO or SAC on the run's learned reward, evaluate the agent "
                       "on the true reward, save AGENT.zip and AGENT.eval.json.")
    t.add_argument("run", help="run folder written by `s3rr-gym fit` (or a saved reward folder)")
    t.add_argument("--algo", choices=["ppo", "sac"], default="ppo")
    t.add_argument("--timesteps", type=int, required=True)
    t.add_argument("-o", "--output", default="agent.zip")
    t.add_argument("--env", default=None, help="env id (default: the run's)")
    t.add_argument("--n-envs", type=int, default=None, help="PPO envs (default: rl-zoo's)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--eval-episodes", type=int, default=5)
    t.add_argument("--normalize-reward", action="store_true",
                   help="scale the learned reward by its running std")
    t.add_argument("--hyperparams", nargs="*", metavar="KEY:VALUE",
                   help="SB3 overrides, e.g. learning_rate:3e-4")
    t.add_argument("--tensorboard-log", default=None, help="SB3's TensorBoard folder")
    t.add_argument(MISMATCH_FLAG, action="store_true",
                   help="train on a reward learned on another env (same shapes) on purpose: a transfer")
    t.add_argument("--overwrite", action="store_true", help="replace an existing AGENT.zip and its files")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("evaluate", parents=[common], help="correlation of learned and true returns",
                       description="Pearson / Spearman correlation of the learned return with the true "
                       "return over trajectories (JSON on stdout and in RUN/evaluation/), plus a "
                       "scatter plot.")
    e.add_argument("run", help="run folder (or saved reward folder)")
    e.add_argument("--trajectories", default=None,
                   help="held-out trajectories with rewards (.npz, ...); default: the run's own "
                   "dataset (optimistic)")
    e.add_argument("-o", "--output", default=None,
                   help="folder for the JSON and plot (default RUN/evaluation)")
    e.add_argument("--no-plots", action="store_true")
    e.add_argument(MISMATCH_FLAG, action="store_true",
                   help="evaluate on trajectories recorded on another env (same shapes) on purpose")
    e.set_defaults(func=cmd_evaluate)

    g = sub.add_parser("degraders", parents=[common], help="list the registered degraders")
    g.add_argument("--json", action="store_true", help="as a JSON object")
    g.set_defaults(func=cmd_degraders)

    if _quickstart_module() is not None:
        q = sub.add_parser("quickstart", parents=[common],
                           help="demos → fit → evaluation → agent, end to end",
                           description="The quickstart pipeline on a built-in budget "
                                       "(the quickstart's small budget; --full: the package's defaults).")
        q.add_argument("--env", default=default_env_id("HalfCheetah"))
        q.add_argument("--degrader", default="noise")
        q.add_argument("--seed", type=int, default=0)
        size = q.add_mutually_exclusive_group()
        size.add_argument("--tiny", action="store_true", help="a seconds-long smoke budget")
        size.add_argument("--full", action="store_true",
                          help="the fit at the package's defaults (wall times: benchmarks/results/quickstart_seeds.json)")
        q.add_argument("-o", "--output", default=None, help="save the run folder here")
        q.add_argument("--overwrite", action="store_true", help="replace an existing run folder")
        q.set_defaults(func=cmd_quickstart)
    return p


def _error_message(exc: BaseException) -> str:
    if isinstance(exc, FileNotFoundError) and exc.filename:
        return f"no such file or directory: {exc.filename}"
    if isinstance(exc, OSError) and exc.filename:
        return f"{exc.strerror or exc}: {exc.filename}"
    text = str(exc).strip() or type(exc).__name__
    return " ".join(text.split())  # one line


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``s3rr-gym``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    from s3rr_gym.logs import configure_logging

    logger = logging.getLogger("s3rr_gym")
    old_level = logger.level
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    handler = configure_logging(level)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except (S3RRError, OSError, ImportError, gym.error.Error) as exc:
        # S3RRError: every bad input the package detects; OSError: missing or unwritable
        # files; ImportError: a missing optional extra; gym.error.Error: an unknown env.
        # Anything else is a bug and keeps its traceback.
        if args.debug:
            raise
        print(f"{PROG}: error: {_error_message(exc)}", file=sys.stderr)
        return 1
    finally:  # main() may be called from Python (tests, notebooks): leave logging as it was
        logger.removeHandler(handler)
        logger.setLevel(old_level)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
