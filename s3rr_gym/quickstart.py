"""The quickstart: suboptimal demos → S3RR/SSRR fit → held-out correlation → SB3 agent.

Runs on a small built-in default in a few minutes on 2 CPU cores::

    s3rr-gym quickstart            # or: python examples/quickstart.py

1. trains PPO briefly on the true reward of ``Pendulum-v1``-sized or MuJoCo envs and
   keeps checkpoints; the last one makes the (suboptimal) demos;
2. fits a reward with the ``noise`` degrader (any registered name works);
3. prints Pearson / Spearman of learned vs true return on held-out trajectories
   (the other checkpoints and a random policy: none of the phases saw them);
4. trains a short SB3 PPO agent on ``LearnedRewardWrapper`` and prints its true return.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import gymnasium as gym
import numpy as np

from s3rr_gym.agents import ActionFn, evaluate_agent, rollouts, train_on_reward, train_ppo
from s3rr_gym.config import AIRLConfig, PPOConfig, RegressionConfig
from s3rr_gym.evaluation import reward_correlation
from s3rr_gym.learner import S3RRRewardLearner
from s3rr_gym.run_folder import RunWriter, check_target


@dataclass(frozen=True)
class QuickstartBudget:
    """Budgets of one quickstart run."""

    demo_agent_timesteps: int = 40_000
    n_checkpoints: int = 4
    n_demos: int = 10
    airl_timesteps: int = 98_304
    rollouts_per_level: int = 3
    regression_iterations: int = 300
    ensemble_size: int = 2
    agent_timesteps: int = 30_000
    max_episode_steps: Optional[int] = None


TINY = QuickstartBudget(
    demo_agent_timesteps=2_048, n_checkpoints=2, n_demos=2, airl_timesteps=2_048,
    rollouts_per_level=1, regression_iterations=20, ensemble_size=1, agent_timesteps=512,
    max_episode_steps=100,
)


def train_demonstrator(env_id: str, timesteps: int, n_checkpoints: int, seed: int,
                       env_kwargs=None) -> List[ActionFn]:
    """PPO with rl-zoo's settings (:func:`s3rr_gym.agents.train_ppo`) on the true
    reward; returns one action function on raw observations per checkpoint, early to last."""
    chunk = max(timesteps // n_checkpoints, 512)
    agent = train_ppo(env_id, chunk * n_checkpoints, seed=seed, env_kwargs=env_kwargs,
                      checkpoint_steps=[chunk * (i + 1) for i in range(n_checkpoints)], label="quickstart demos")
    return [agent.act(snap) for snap in agent.snapshots]


def run(
    env_id: str = "HalfCheetah-v4",
    *,
    degrader: str = "noise",
    seed: int = 0,
    budget: QuickstartBudget = QuickstartBudget(),
    out: Optional[str] = None,
    progress: bool = True,
    overwrite: bool = False,
) -> Dict[str, object]:
    """Run the quickstart and return (and print) its report; with ``out``, also save
    the run folder there (an existing run is refused before any work unless
    ``overwrite``)."""
    started = time.perf_counter()
    log = (lambda msg: print(msg, flush=True)) if progress else (lambda msg: None)
    if out:
        check_target(out, overwrite=overwrite)  # before any work
    env_kwargs = {} if budget.max_episode_steps is None else {"max_episode_steps": budget.max_episode_steps}
    log(f"[1/4] training a demonstrator on the true reward ({budget.demo_agent_timesteps} PPO steps)")
    checkpoints = train_demonstrator(env_id, budget.demo_agent_timesteps, budget.n_checkpoints, seed, env_kwargs)
    demos = rollouts(checkpoints[-1], env_id, budget.n_demos, seed=seed + 1000, env_kwargs=env_kwargs)
    demo_returns = [float(np.sum(t.rews)) for t in demos]
    log(f"      demos: {len(demos)} episodes, true return mean {np.mean(demo_returns):.1f}, best {np.max(demo_returns):.1f}")

    held_out = []
    for i, ck in enumerate(checkpoints[:-1]):
        held_out += rollouts(ck, env_id, 2, seed=seed + 2000 + 10 * i, env_kwargs=env_kwargs)
    space = gym.make(env_id, **env_kwargs).action_space
    rng = np.random.default_rng(seed)
    held_out += rollouts(lambda o: rng.uniform(space.low, space.high, (len(o),) + space.shape), env_id, 2,
                         seed=seed + 3000, env_kwargs=env_kwargs)
    held_out += rollouts(checkpoints[-1], env_id, 2, seed=seed + 4000, env_kwargs=env_kwargs)

    log(f"[2/4] fitting the reward with degrader={degrader!r} (AIRL {budget.airl_timesteps} steps)")
    learner = S3RRRewardLearner(
        seed=seed, progress=progress,
        airl=AIRLConfig(total_timesteps=budget.airl_timesteps, n_envs=8 if budget.airl_timesteps >= 8192 else 2,
                        ppo=PPOConfig(n_steps=1024 if budget.airl_timesteps >= 8192 else 512)),
        rollouts_per_level=budget.rollouts_per_level,
        regression=RegressionConfig(iterations=budget.regression_iterations, ensemble_size=budget.ensemble_size),
    )
    result = learner.fit(demos, env_id, degrader=degrader, env_kwargs=env_kwargs)
    corr = reward_correlation(result.reward_net, held_out)
    pooled = reward_correlation(result.reward_net, list(demos) + [d.trajectory for d in result.dataset])
    log(f"[3/4] held-out correlation ({corr.n} trajectories, true returns "
        f"{corr.true.min():.0f} .. {corr.true.max():.0f}): Pearson {corr.pearson:.3f}, Spearman {corr.spearman:.3f}")
    log(f"      (on the SSRR-style pool of demos + degradation data: Pearson {pooled.pearson:.3f})")

    log(f"[4/4] training SB3 PPO on the learned reward ({budget.agent_timesteps} steps)")
    agent = train_on_reward(result.reward_net, env_id, budget.agent_timesteps, algo="ppo", seed=seed,
                            env_kwargs=env_kwargs, n_envs=4, normalize_reward=True,
                            hyperparams={"n_steps": 512, "batch_size": 64})
    agent_eval = evaluate_agent(agent, env_id, n_episodes=3, seed=seed + 5000, env_kwargs=env_kwargs)
    agent_returns = [e["true_return"] for e in agent_eval["episodes"]]
    report = {
        "env_id": env_id, "degrader": degrader, "seed": seed, "budget": budget.__dict__,
        "demo_return_mean": float(np.mean(demo_returns)), "demo_return_best": float(np.max(demo_returns)),
        "held_out": {"pearson": corr.pearson, "spearman": corr.spearman, "n": corr.n,
                     "true_return_min": float(corr.true.min()), "true_return_max": float(corr.true.max())},
        "pooled_ssrr_style": {"pearson": pooled.pearson, "spearman": pooled.spearman, "n": pooled.n},
        "curve_degenerate": result.curve.degenerate,
        "agent_true_return_mean": float(np.mean(agent_returns)),
        "timings": dict(result.diagnostics["timings"]),
        "wall_s": time.perf_counter() - started,
    }
    log(f"      agent true return {np.mean(agent_returns):.1f} (demos: mean {np.mean(demo_returns):.1f})")
    log(f"done in {report['wall_s']:.0f} s")
    if out:
        with RunWriter(out, overwrite=overwrite) as writer:
            writer.write_result(result, demos=demos, extra={"demos_source": "quickstart"})
            writer.write_json("quickstart.json", report)
        log(f"saved the run to {writer.path}")
    return report


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="s3rr-gym quickstart", description=__doc__.splitlines()[0])
    p.add_argument("--env", default="HalfCheetah-v4")
    p.add_argument("--degrader", default="noise")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tiny", action="store_true", help="a seconds-long smoke budget")
    p.add_argument("-o", "--out", default=None, help="save the run folder here")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run folder at --out")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    report = run(a.env, degrader=a.degrader, seed=a.seed, budget=TINY if a.tiny else QuickstartBudget(),
                 out=a.out, progress=not a.quiet, overwrite=a.overwrite)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
