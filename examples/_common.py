"""Shared bits of the examples: the --tiny smoke budget and loading a learned reward."""

from __future__ import annotations

import argparse
import os
from typing import Optional, Sequence

from s3rr_gym.run_folder import open_reward

TINY_ENV_VAR = "S3RR_EXAMPLES_TINY"


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--reward", required=True,
                   help="run folder written by `s3rr-gym fit` (or a saved reward folder)")
    p.add_argument("--env", default=None, help="env id (default: the one the reward was fitted on)")
    p.add_argument("--timesteps", type=int, default=None, help="RL budget (default: the example's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tiny", action="store_true",
                   help=f"a seconds-long smoke budget (also: {TINY_ENV_VAR}=1)")
    return p


def parse(p: argparse.ArgumentParser, argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    args = p.parse_args(argv)
    args.tiny = args.tiny or os.environ.get(TINY_ENV_VAR, "") not in ("", "0")
    return args


def load(args: argparse.Namespace):
    """(reward, env_id, env_kwargs) for the example: a run folder records the env's
    ``gymnasium.make`` keywords; a bare reward folder has none."""
    reward, run = open_reward(args.reward)
    env_id = args.env or (run.env_id if run is not None else None) or reward.env_id
    if env_id is None:
        raise SystemExit("the reward does not record its env: pass --env")
    env_kwargs = dict(run.env_kwargs) if run is not None and not args.env else {}
    return reward, env_id, env_kwargs
