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
from typing import Dict, Optional, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from s3rr_gym.config import AIRLConfig, PPOConfig, RegressionConfig
from s3rr_gym.demos import ObsNormalizer, agent_action_fn, ppo_hyperparams, sb3_kwargs
from s3rr_gym.evaluation import reward_correlation
from s3rr_gym.learner import S3RRRewardLearner
from s3rr_gym.phase1.rollouts import collect_episodes
from s3rr_gym.wrappers import LearnedRewardVecWrapper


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


def train_demonstrator(env_id: str, timesteps: int, n_checkpoints: int, seed: int, env_kwargs=None):
    """PPO with rl-zoo's settings (:func:`s3rr_gym.demos.ppo_hyperparams`) on the true
    reward; returns one action function on raw observations per checkpoint, early to last."""
    hp = ppo_hyperparams(env_id)
    venv = make_vec_env(env_id, n_envs=hp["n_envs"], seed=seed, env_kwargs=env_kwargs)
    if hp["normalize"]:
        venv = VecNormalize(venv, gamma=hp.get("gamma", 0.99))
    model = PPO("MlpPolicy", venv, seed=seed, verbose=0, **sb3_kwargs(hp))
    checkpoints = []
    chunk = max(timesteps // n_checkpoints, 512)
    for _ in range(n_checkpoints):
        model.learn(chunk, reset_num_timesteps=False)
        snapshot = PPO("MlpPolicy", venv, seed=seed, policy_kwargs=model.policy_kwargs)
        snapshot.policy.load_state_dict(model.policy.state_dict())
        norm = ObsNormalizer(venv if isinstance(venv, VecNormalize) else None)
        checkpoints.append(agent_action_fn(snapshot, norm))
    venv.close()
    return checkpoints


def run(
    env_id: str = "HalfCheetah-v4",
    *,
    degrader: str = "noise",
    seed: int = 0,
    budget: QuickstartBudget = QuickstartBudget(),
    out: Optional[str] = None,
    progress: bool = True,
) -> Dict[str, object]:
    """Run the quickstart and return (and print) its report."""
    started = time.perf_counter()
    log = (lambda msg: print(msg, flush=True)) if progress else (lambda msg: None)
    env_kwargs = {} if budget.max_episode_steps is None else {"max_episode_steps": budget.max_episode_steps}
    env_fn = lambda: gym.make(env_id, **env_kwargs)  # noqa: E731
    log(f"[1/4] training a demonstrator on the true reward ({budget.demo_agent_timesteps} PPO steps)")
    checkpoints = train_demonstrator(env_id, budget.demo_agent_timesteps, budget.n_checkpoints, seed, env_kwargs)
    demos = collect_episodes(checkpoints[-1], env_fn, budget.n_demos, seed=seed + 1000)
    demo_returns = [float(np.sum(t.rews)) for t in demos]
    log(f"      demos: {len(demos)} episodes, true return mean {np.mean(demo_returns):.1f}, best {np.max(demo_returns):.1f}")

    held_out = []
    for i, ck in enumerate(checkpoints[:-1]):
        held_out += collect_episodes(ck, env_fn, 2, seed=seed + 2000 + 10 * i)
    space = env_fn().action_space
    rng = np.random.default_rng(seed)
    held_out += collect_episodes(
        lambda o: rng.uniform(space.low, space.high, (len(o),) + space.shape), env_fn, 2, seed=seed + 3000
    )
    held_out += collect_episodes(checkpoints[-1], env_fn, 2, seed=seed + 4000)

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
    venv = LearnedRewardVecWrapper(make_vec_env(env_id, n_envs=4, seed=seed, env_kwargs=env_kwargs), result.reward_net, normalize=True)
    agent = PPO("MlpPolicy", venv, seed=seed, verbose=0, n_steps=512, batch_size=64)
    agent.learn(budget.agent_timesteps)
    venv.close()
    agent_eval = collect_episodes(lambda o: agent.predict(o, deterministic=True)[0], env_fn, 3, seed=seed + 5000)
    agent_returns = [float(np.sum(t.rews)) for t in agent_eval]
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
        folder = result.save(out)
        (folder / "quickstart.json").write_text(json.dumps(report, indent=2))
        log(f"saved the run to {folder}")
    return report


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="s3rr-gym quickstart", description=__doc__.splitlines()[0])
    p.add_argument("--env", default="HalfCheetah-v4")
    p.add_argument("--degrader", default="noise")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tiny", action="store_true", help="a seconds-long smoke budget")
    p.add_argument("-o", "--out", default=None, help="save the run folder here")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    report = run(a.env, degrader=a.degrader, seed=a.seed, budget=TINY if a.tiny else QuickstartBudget(),
                 out=a.out, progress=not a.quiet)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
