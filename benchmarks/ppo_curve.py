"""Table 2's PPO run on a learned reward, trained longer, with its curve on both rewards.

On Ant-v4 a PPO run on a learned reward either walks or stays near standing by 200k steps
(``table2_seed.py``). This trains the same PPO (the protocol's settings and seed, so its
200k snapshot is Table 2's run when the learning rate is constant, as rl-zoo's Ant-v4 one
is) for ``--steps`` and evaluates a snapshot every ``--every`` steps on the true reward
and on the learned one, beside the demos' learned return and that of the zero action
(standing still on Ant-v4). It tells whether a stalled run leaves standing with more steps,
and whether the reward or PPO holds it there: a policy whose learned return is below the
demos' has not found what the reward prefers::

    python benchmarks/ppo_curve.py --results benchmarks/results/standard_cross_order --env Ant-v4 \\
        --cell model_capacity --seed 0 --ppo-seed 0 --steps 500000 --out benchmarks/results/ppo_curve_ant.json

``--true-reward`` trains on the env's own reward (the learned return is then the cell's
reward's view of that run). Each finished run is added to ``--out`` under
``<env>/<cell>/s<seed>/ppo<k>`` (``true_reward/<env>/ppo<k>``); runs started side by side
add to one file under a lock. Run from the folder the protocol ran in (its run folders and
demo cache are not committed).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import add_run, machine_info, portable, write_doc  # noqa: E402
from benchmarks.paper_protocol.finished import stage1_data, zero_action_episodes  # noqa: E402
from benchmarks.paper_protocol.profiles import PROFILES, env_kwargs_for  # noqa: E402
from benchmarks.paper_protocol.runner import Protocol  # noqa: E402


def summarise(doc: Dict[str, Any], table2_steps: int = 200_000) -> Dict[str, Any]:
    """Per run, at the snapshot nearest Table 2's steps and at the last: the true return, it
    over the demos' best, the learned return over the demos' learned mean; and beside the
    true-reward run of the same env and PPO seed (where one ran) at the same snapshot."""
    out: Dict[str, Any] = {}
    for key, row in sorted(doc["runs"].items()):
        base = doc["runs"].get(f"true_reward/{row['env_id']}/ppo{row['ppo_seed']}")
        rec: Dict[str, Any] = {}
        for name, snap in (("table2", min(row["curve"], key=lambda c: abs(c["step"] - table2_steps))),
                           ("last", row["curve"][-1])):
            at: Dict[str, Any] = {"step": snap["step"], "true_return": snap["true_return"],
                                  "over_demos_best": snap["true_return"] / row["demos_true_best"],
                                  "learned_over_demos": snap["learned_return"] / row["demos_learned_mean"]}
            same = [c for c in (base or {}).get("curve", []) if c["step"] == snap["step"]]
            if same and row.get("reward") != "true":
                at["true_reward_run"] = same[0]["true_return"]
                at["vs_true_reward"] = snap["true_return"] / same[0]["true_return"]
            rec[name] = at
        out[key] = rec
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, help="a protocol results folder (its results.json)")
    ap.add_argument("--env")
    ap.add_argument("--cell", help="the cell whose reward trains PPO (or scores a true-reward run)")
    ap.add_argument("--seed", type=int, help="the cell's seed")
    ap.add_argument("--ppo-seed", type=int, help="PPO's seed (default: the cell's seed, as the protocol)")
    ap.add_argument("--true-reward", action="store_true", help="train on the env's own reward")
    ap.add_argument("--steps", type=int, default=600_000)
    ap.add_argument("--every", type=int, default=50_000, help="evaluate a snapshot every this many steps")
    ap.add_argument("--episodes", type=int, help="evaluation episodes a snapshot (default: Table 2's, the profile's)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--summarise", action="store_true", help="only rewrite --out's summary")
    args = ap.parse_args(argv)
    if args.summarise:
        doc = json.loads(args.out.read_text())
        doc["summary"] = summarise(doc)
        write_doc(args.out, doc)
        return 0
    if None in (args.results, args.env, args.cell, args.seed):
        ap.error("a run needs --results, --env, --cell and --seed (or pass --summarise)")
    if args.steps < 1 or args.every < 1 or (args.episodes is not None and args.episodes < 1):
        ap.error("--steps, --every and --episodes must be positive")
    import torch as th

    from s3rr_gym.agents import evaluate_agent, train_ppo
    from s3rr_gym.run_folder import open_reward

    th.set_num_threads(1)  # as the protocol's workers
    res = json.loads((args.results / "results.json").read_text())
    profile = PROFILES[res["profile"]]
    if profile.policy_algo != "ppo":
        ap.error(f"profile {profile.name} trains Table 2 with {profile.policy_algo}, not PPO")
    episodes = profile.policy_eval_episodes if args.episodes is None else args.episodes
    cell = res["envs"][args.env]["cells"][args.cell][str(args.seed)]
    ppo_seed = args.seed if args.ppo_seed is None else args.ppo_seed
    reward = open_reward(cell["run_dir"])[0]
    proto = Protocol(profile, argparse.Namespace(out=args.results, runs=None, cache=None))
    demos, _, _ = stage1_data(proto, args.env)
    kwargs = env_kwargs_for(args.env, profile)
    cap = {"max_episode_steps": profile.episode_steps} if profile.episode_steps else {}
    still = zero_action_episodes(args.env, demos, episodes, {**kwargs, **cap})
    hp = profile.ppo_for(args.env)
    started = time.perf_counter()
    agent = train_ppo(args.env, args.steps, seed=ppo_seed, hyperparams=hp, env_kwargs=kwargs,
                      reward=None if args.true_reward else reward, n_envs=int((hp or {}).get("n_envs", 1)),
                      checkpoint_steps=list(range(args.every, args.steps + 1, args.every)),
                      label=f"{args.env} ppo curve")
    train_s = time.perf_counter() - started
    curve = []
    for snap in agent.snapshots:
        agent.use(snap)
        ev = evaluate_agent(agent, args.env, n_episodes=episodes, seed=6_000_000, env_kwargs={**kwargs, **cap},
                            reward=reward, deterministic=True)
        curve.append({"step": int(snap.timesteps), "true_return": ev["true_return_mean"],
                      "learned_return": ev["learned_return_mean"],
                      "length": float(np.mean([e["length"] for e in ev["episodes"]]))})
        print(f"step {snap.timesteps}: true {ev['true_return_mean']:.0f}, learned {ev['learned_return_mean']:.1f}",
              flush=True)
    demos_l = float(np.mean([reward.trajectory_return(t) for t in demos]))
    row: Dict[str, Any] = {
        "env_id": args.env, "cell": args.cell, "reward_seed": args.seed, "ppo_seed": ppo_seed,
        "reward": "true" if args.true_reward else "learned", "steps": args.steps, "every": args.every,
        "eval": {"episodes": episodes, "seed": 6_000_000, "deterministic": True},
        "settings": {"algo": "ppo", **(hp or {})}, "curve": curve,
        "demos_true_best": float(max(np.sum(t.rews) for t in demos)),
        "demos_learned_mean": demos_l,
        "zero_action_true_mean": float(np.mean([np.sum(t.rews) for t in still])),
        "zero_action_learned_mean": float(np.mean([reward.trajectory_return(t) for t in still])),
        "held_out_pearson": cell["correlation"]["held_out"]["pearson"], "results": portable(str(args.results)),
        "train_wall_s": train_s, "wall_s": time.perf_counter() - started,
        "command": portable(" ".join(["python", *sys.argv])), "machine": machine_info(),
    }
    key = (f"true_reward/{args.env}" if args.true_reward else f"{args.env}/{args.cell}/s{args.seed}") + f"/ppo{ppo_seed}"
    add_run(args.out, key, row, {"what": __doc__.splitlines()[0], "runs": {}},
            lambda doc: doc.update(summary=summarise(doc)))
    print(f"{key}: demos' learned return {demos_l:.1f}, zero action {row['zero_action_learned_mean']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
