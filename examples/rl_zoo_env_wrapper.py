"""Train on a learned reward from rl-zoo hyperparameters (its ``env_wrapper`` setting).

    python -m rl_zoo3.train --algo sac --env HalfCheetah-v5 -conf examples/rl_zoo_hyperparams.yml
    # or, without rl-zoo, the same file read by this script:
    python examples/rl_zoo_env_wrapper.py --env HalfCheetah-v5 --reward runs/cheetah
    python examples/rl_zoo_env_wrapper.py --env Pendulum-v1 --reward runs/pendulum --tiny

The YAML names ``s3rr_gym.wrappers.rl_zoo_wrapper`` with its keyword arguments; rl-zoo
imports it by its dotted path and calls ``wrapper(env, **kwargs)`` on every env it makes,
after its ``Monitor``. This script resolves the entry the same way (with rl-zoo's own
``get_wrapper_class`` when rl_zoo3 is installed), builds the env like rl-zoo
(``make_vec_env`` with ``wrapper_class``), and trains SAC with the file's settings.
``--reward`` replaces the ``reward_path`` written in the file.
"""

from __future__ import annotations

import argparse
import importlib
import os
from pathlib import Path
from typing import Any, Callable, Dict, List, Tuple

import yaml
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

HERE = Path(__file__).resolve().parent
RL_ZOO_ONLY = ("n_timesteps", "env_wrapper", "normalize", "n_envs", "frame_stack", "callback", "policy")


def wrapper_entries(spec: Any) -> List[Tuple[str, Dict[str, Any]]]:
    """``env_wrapper`` as (dotted name, kwargs) pairs: a name, or a list of names and
    one-key ``{name: kwargs}`` mappings (rl-zoo's format)."""
    items = spec if isinstance(spec, list) else [spec]
    out = []
    for item in items:
        if isinstance(item, dict):
            (name, kwargs), = item.items()
            out.append((name, dict(kwargs or {})))
        else:
            out.append((str(item), {}))
    return out


def resolve_wrapper(entries: List[Tuple[str, Dict[str, Any]]]) -> Callable:
    """One callable applying every wrapper in order, each imported by its dotted path."""
    funcs = []
    for name, kwargs in entries:
        module, _, attr = name.rpartition(".")
        funcs.append((getattr(importlib.import_module(module), attr), kwargs))

    def wrap(env):
        for fn, kwargs in funcs:
            env = fn(env, **kwargs)
        return env

    return wrap


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Pendulum-v1")
    p.add_argument("--reward", default=None, help="replaces the reward_path in the file")
    p.add_argument("--conf", default=str(HERE / "rl_zoo_hyperparams.yml"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tiny", action="store_true",
                   help="a seconds-long smoke budget (also S3RR_EXAMPLES_TINY=1)")
    args = p.parse_args(argv)
    tiny = args.tiny or os.environ.get("S3RR_EXAMPLES_TINY", "") not in ("", "0")

    hyperparams = dict(yaml.safe_load(Path(args.conf).read_text())[args.env])
    entries = wrapper_entries(hyperparams["env_wrapper"])
    if args.reward is not None:
        for name, kwargs in entries:
            if name.endswith("rl_zoo_wrapper"):
                kwargs["reward_path"] = args.reward
    try:  # rl-zoo's own resolver, when it is installed
        from rl_zoo3.utils import get_wrapper_class

        wrapper = get_wrapper_class({"env_wrapper": [{n: kw} for n, kw in entries]})
        how = "rl_zoo3.utils.get_wrapper_class"
    except ImportError:
        wrapper = resolve_wrapper(entries)
        how = "this script's resolver (rl_zoo3 is not installed)"

    venv = make_vec_env(args.env, n_envs=1, seed=args.seed, wrapper_class=wrapper)
    timesteps = 64 if tiny else int(hyperparams["n_timesteps"])
    kwargs = {k: v for k, v in hyperparams.items() if k not in RL_ZOO_ONLY}
    if tiny:
        kwargs.update(learning_starts=32, batch_size=16, policy_kwargs=dict(net_arch=[16]))
    model = SAC(hyperparams.get("policy", "MlpPolicy"), venv, seed=args.seed, verbose=0, **kwargs)
    model.learn(timesteps)
    # the Monitor under the wrapper records true returns, as in rl-zoo's logs
    mean, _ = evaluate_policy(model, venv, n_eval_episodes=1 if tiny else 5, deterministic=True)
    print(f"SAC via {how}, wrappers {[n for n, _ in entries]}: {timesteps} steps on the learned "
          f"reward, true return {mean:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
