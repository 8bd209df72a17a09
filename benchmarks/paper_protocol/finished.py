"""Reading a finished protocol run: what the scripts that refit or probe its cells share.

``pool_cells.py``, ``degradation_design.py`` and ``reward_probe.py`` take the same four
arguments (profile, results folder, run folders, demo cache), open the run's
``results.json`` and its stage-1 data, and (the first two) train Table 2's PPO on a reward
they saved, as the protocol's stage 3 does.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Dict, List, Mapping, Sequence, Tuple

import numpy as np

from benchmarks.paper_protocol.cells import fitted_profile, stage_policy
from benchmarks.paper_protocol.data import load_heldout, load_trajectories
from benchmarks.paper_protocol.profiles import PROFILES, Profile
from benchmarks.paper_protocol.runner import Protocol


def add_run_arguments(ap: argparse.ArgumentParser) -> None:
    """``--profile``, ``--results`` (required), ``--runs``, ``--cache``."""
    ap.add_argument("--profile", default="standard")
    ap.add_argument("--results", required=True, help="the protocol's results folder")
    ap.add_argument("--runs", help="its run folders (default: the results' own run_dir entries)")
    ap.add_argument("--cache", help="its demo cache (default runs/protocol-cache)")


def open_run(args: argparse.Namespace) -> Tuple[Profile, Protocol, Dict[str, Any]]:
    """The run's profile, its :class:`Protocol` (paths) and its ``results.json``. The profile
    carries the phase-3 settings the folder's cells were fitted with (its recorded budgets,
    ``fitted_profile``), so a script that refits them compares like with like."""
    proto = Protocol(PROFILES[args.profile], argparse.Namespace(out=args.results, runs=args.runs, cache=args.cache))
    results = json.loads((proto.out / "results.json").read_text())
    return fitted_profile(PROFILES[args.profile], results.get("budgets")), proto, results


def resume_doc(ap: argparse.ArgumentParser, args: argparse.Namespace, doc: Dict[str, Any],
               replace: Tuple[str, ...] = ()) -> Dict[str, Any]:
    """``doc`` (a fresh results document with ``command``, ``env_id`` and ``machine``), or,
    with ``--resume`` and an existing ``--out``, the earlier document with this run's command
    appended to its ``commands``, this machine, and ``doc``'s values of ``replace``; an
    ``--out`` that holds another env is refused."""
    if not (args.resume and args.out.is_file()):
        return doc
    old = json.loads(args.out.read_text())
    if old.get("env_id") != args.env:
        ap.error(f"--resume: {args.out} holds {old.get('env_id')}, not {args.env}; pass another --out")
    return {**old, **{k: doc[k] for k in replace}, "machine": doc["machine"],
            "commands": [*old.get("commands", [old.get("command")]), doc["command"]]}


def stage1_data(proto: Protocol, env_id: str) -> Tuple[List[Any], List[Any], List[str]]:
    """The env's demos, held-out trajectories and held-out labels, from the run's cache."""
    paths = proto.stage1_paths(env_id)
    demos, _ = load_trajectories(Path(paths["demos_path"]))
    held, labels = load_heldout(paths)
    return demos, held, labels


def policy_on_reward(profile: Profile, env_id: str, seed: int, cell: str, reward_dir: Path,
                     demo_stats: Mapping[str, Any]) -> Dict[str, Any]:
    """Table 2 on a saved reward: the protocol's stage 3 (PPO, its true return against the
    demos'), without the reward's local path."""
    rec = stage_policy({"profile": profile.to_dict(), "env_id": env_id, "seed": seed, "cell": cell,
                        "run_dir": str(reward_dir),
                        "demos": {"best": demo_stats["best"], "mean": demo_stats["mean"]}})
    rec.pop("run_dir", None)
    return rec


def zero_action_episodes(env_id: str, demos: Sequence[Any], episodes: int, env_kwargs: Mapping[str, Any]) -> List[Any]:
    """``episodes`` episodes of the zero action (the demos give its shape; on Ant-v4 it stands
    still), from the same start states (seed 123) for every script that scores them."""
    from s3rr_gym.agents import rollouts

    shape = demos[0].acts.shape[1:]
    return rollouts(lambda obs: np.zeros((len(obs),) + shape, np.float32), env_id, episodes, seed=123,
                    env_kwargs=dict(env_kwargs))


def past_demos(reward: Any, demos: Sequence[Any], held: Sequence[Any]) -> Dict[str, Any]:
    """Does ``reward`` rank behaviour past the demos above the demos? Of the held-out
    trajectories whose true return beats the demos' best, the share whose learned return
    beats the demos' mean learned return (Table 2 can only beat the demonstrator when the
    reward prefers such behaviour; held-out Pearson alone does not say so)."""
    best = max(float(np.sum(t.rews)) for t in demos)
    demo_l = float(np.mean([reward.trajectory_return(t) for t in demos]))
    fast_l = [float(reward.trajectory_return(t)) for t in held if float(np.sum(t.rews)) > best]
    return {"demos_learned_mean": demo_l, "n_faster_than_demos": len(fast_l),
            "faster_learned_mean": float(np.mean(fast_l)) if fast_l else None,
            "faster_share_above_demos": float(np.mean([x > demo_l for x in fast_l])) if fast_l else None}
