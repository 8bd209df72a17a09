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
import logging
import sys
from typing import Optional, Sequence

import gymnasium as gym

from s3rr_gym.cli.commands import (  # noqa: F401  (_fit_settings: what a fit's flags become, tested)
    MISMATCH_FLAG,
    PROG,
    _fit_settings,
    _quickstart_module,
    cmd_degraders,
    cmd_demos,
    cmd_evaluate,
    cmd_fit,
    cmd_quickstart,
    cmd_train,
)
from s3rr_gym.cli.settings import CONFIG_KEYS, load_config, parse_pairs
from s3rr_gym.errors import ConfigError, S3RRError  # noqa: F401  (ConfigError: raised by the parsers above)

__all__ = ["CONFIG_KEYS", "PROG", "build_parser", "load_config", "main", "parse_pairs"]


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
        _quickstart_module().add_arguments(q)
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
