"""The quickstart: suboptimal demos → S3RR/SSRR fit → held-out correlation → SB3 agent.

The built-in default (:class:`QuickstartBudget`) is the quickstart's own small budget
(HalfCheetah-v5 on gymnasium >= 1.0, HalfCheetah-v4 before): the package's AIRL and phase-3 settings with fewer AIRL steps and 1,000 phase-3 iterations,
a shorter demonstrator and shorter final agents; its wall time is not measured end to end
yet. :data:`FULL` is the fit at the package's defaults (``AIRLConfig()``,
``RegressionConfig()``; wall time and output per seed, measured when phase 3's default was
3 x 3,000 iterations: ``benchmarks/results/quickstart_seeds.json``), :data:`TINY` a seconds-long smoke run. Each
run prints its wall time (and CPU time)::

    s3rr-gym quickstart            # or: python examples/quickstart.py  (--full, --tiny)

1. trains PPO briefly on the true reward of ``Pendulum-v1``-sized or MuJoCo envs and
   keeps checkpoints; the last one makes the (suboptimal) demos;
2. fits a reward with the ``noise`` degrader (any registered name works);
3. prints Pearson / Spearman of learned vs true return on held-out trajectories
   (the other checkpoints and a random policy: none of the phases saw them);
4. trains SB3 PPO on ``LearnedRewardWrapper`` and, as the yardstick, the same PPO (same
   settings, seed and number of steps) on the env's true reward; both are evaluated on
   the true reward from the same start states, and the report gives both returns, their
   ratio and the demos' mean and best (``quickstart.json`` in the run folder with ``-o``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, fields
from typing import Dict, List, Optional, Sequence

import numpy as np

from s3rr_gym._compat import default_env_id, make_env
from s3rr_gym.agents import ActionFn, plain_hyperparams, rollouts, train_on_reward, train_ppo
from s3rr_gym.config import AIRLConfig, RegressionConfig, Replaceable, config_to_dict
from s3rr_gym.errors import ConfigError
from s3rr_gym.evaluation import reward_correlation
from s3rr_gym.learner import S3RRRewardLearner
from s3rr_gym.run_folder import RunWriter, check_target

#: Budget fields where ``None`` means the package's default.
OPTIONAL_FIELDS = ("airl_timesteps", "airl_n_envs", "regression_iterations", "ensemble_size", "max_episode_steps")


@dataclass(frozen=True, kw_only=True)
class QuickstartBudget(Replaceable):
    """Budgets of one quickstart run.

    The defaults are the quickstart's own small budget (HalfCheetah-v4; quickstart-only
    settings: the package's defaults are :data:`FULL`'s). Its wall time and what it prints,
    over seeds: ``benchmarks/results/quickstart_seeds_5min.json`` (``python
    benchmarks/quickstart_seeds.py``). :data:`TINY` is a seconds-long smoke run.
    """

    demo_agent_timesteps: int = 20_000
    """PPO steps (true reward) of the demonstrator; its last checkpoint makes the demos."""
    n_checkpoints: int = 4
    """Demonstrator checkpoints; all but the last make held-out trajectories."""
    n_demos: int = 10
    """Demo episodes from the last checkpoint."""
    airl_timesteps: Optional[int] = 122_880
    """AIRL generator steps of phase 1 (30 rounds of the default 16 x 256; ``None``:
    :class:`~s3rr_gym.config.AIRLConfig`'s default, 245,760)."""
    airl_n_envs: Optional[int] = None
    """AIRL generator envs (``None``: :class:`~s3rr_gym.config.AIRLConfig`'s default)."""
    rollouts_per_level: int = 2
    """Degradation rollouts per noise level (phase 1's data)."""
    regression_iterations: Optional[int] = 1_000
    """Phase-3 iterations per ensemble member (``None``:
    :class:`~s3rr_gym.config.RegressionConfig`'s default, 500). The README's quickstart
    numbers (``benchmarks/results/quickstart_seeds_5min.json``) ran at this value, 1,000."""
    ensemble_size: Optional[int] = None
    """Phase-3 reward nets (``None``: :class:`~s3rr_gym.config.RegressionConfig`'s default)."""
    agent_timesteps: int = 30_000
    """PPO steps of each final agent: one on the learned reward, one on the true reward
    (1.5 x the demonstrator's steps, so an agent can pass the demos)."""
    eval_episodes: int = 5
    """True-reward evaluation episodes of each final agent (the same start states)."""
    max_episode_steps: Optional[int] = None
    """Episode cap of every env (``None``: the env's own)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name in OPTIONAL_FIELDS:
                continue
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"QuickstartBudget.{f.name} must be a positive int, got {v!r}")
        if self.n_checkpoints < 2:
            raise ConfigError(f"QuickstartBudget.n_checkpoints must be >= 2 (the last makes the demos, "
                              f"the others held-out data), got {self.n_checkpoints}")


#: What the held-out set is (recorded in the report).
HELD_OUT_WHAT = ("2 episodes of each earlier checkpoint of the demonstrator's PPO run, 2 of random actions and "
                 "2 more of the demos' checkpoint (new start states); no phase of the fit saw them")

#: The fit at the package's defaults (``AIRLConfig()``, ``RegressionConfig()``), a 40k-step
#: demonstrator and 100k-step final agents: the quickstart's default before issue 19
#: (1,124-2,169 s a seed here, measured when phase 3's default was 3 x 3,000 iterations;
#: ``benchmarks/results/quickstart_seeds.json``).
FULL = QuickstartBudget(
    demo_agent_timesteps=40_000, airl_timesteps=None, rollouts_per_level=3, regression_iterations=None,
    agent_timesteps=100_000,
)

TINY = QuickstartBudget(
    demo_agent_timesteps=2_048, n_checkpoints=2, n_demos=2, airl_timesteps=2_048, airl_n_envs=2,
    rollouts_per_level=1, regression_iterations=20, ensemble_size=1, agent_timesteps=512, eval_episodes=2,
    max_episode_steps=100,
)

#: The final agents' PPO settings: rl-zoo's for the env, as the demonstrator's
#: (:func:`s3rr_gym.agents.ppo_hyperparams`; HalfCheetah: 1 env, 512-step rollouts); the
#: learned-reward agent also scales its reward by a running std. (With 4 envs and
#: 2,048-step rollouts PPO on the *true* reward had barely learned in the quickstart's
#: budget on HalfCheetah-v4: a yardstick too weak to say anything.)
AGENT_HYPERPARAMS: Dict[str, object] = {}


def _cpu_s() -> float:
    """CPU seconds of this process so far (all its threads, user + system)."""
    t = os.times()
    return t.user + t.system


def ratio_or_none(value: float, reference: float) -> Optional[float]:
    """``value / reference``, or ``None`` when the reference return is not positive (a
    ratio to a return <= 0 does not say better or worse)."""
    return float(value) / float(reference) if reference > 0 else None


def airl_config(budget: QuickstartBudget) -> AIRLConfig:
    """The package's AIRL defaults (:class:`~s3rr_gym.config.AIRLConfig`) with only the
    budget's steps (and, if set, its number of envs) replaced."""
    changes: Dict[str, object] = {}
    if budget.airl_timesteps is not None:
        changes["total_timesteps"] = budget.airl_timesteps
    if budget.airl_n_envs is not None:
        changes["n_envs"] = budget.airl_n_envs
    return AIRLConfig(**changes)


def regression_config(budget: QuickstartBudget) -> RegressionConfig:
    """The package's phase-3 defaults (:class:`~s3rr_gym.config.RegressionConfig`) with
    only the budget's iterations and ensemble size replaced where set."""
    changes = {name: v for name, v in (("iterations", budget.regression_iterations),
                                       ("ensemble_size", budget.ensemble_size)) if v is not None}
    return RegressionConfig(**changes)


def train_demonstrator(env_id: str, timesteps: int, n_checkpoints: int, seed: int,
                       env_kwargs=None) -> List[ActionFn]:
    """PPO with rl-zoo's settings (:func:`s3rr_gym.agents.train_ppo`) on the true
    reward; returns one action function on raw observations per checkpoint, early to last."""
    chunk = max(timesteps // n_checkpoints, 512)
    agent = train_ppo(env_id, chunk * n_checkpoints, seed=seed, env_kwargs=env_kwargs,
                      checkpoint_steps=[chunk * (i + 1) for i in range(n_checkpoints)], label="quickstart demos")
    return [agent.act(snap) for snap in agent.snapshots]


def run(
    env_id: Optional[str] = None,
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
    ``overwrite``). ``env_id`` defaults to HalfCheetah-v5 on gymnasium >= 1.0 and
    HalfCheetah-v4 before (:func:`s3rr_gym._compat.default_env_id`)."""
    if env_id is None:
        env_id = default_env_id("HalfCheetah")
    started = time.perf_counter()
    cpu_started = _cpu_s()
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
    space = make_env(env_id, **env_kwargs).action_space
    rng = np.random.default_rng(seed)
    held_out += rollouts(lambda o: rng.uniform(space.low, space.high, (len(o),) + space.shape), env_id, 2,
                         seed=seed + 3000, env_kwargs=env_kwargs)
    held_out += rollouts(checkpoints[-1], env_id, 2, seed=seed + 4000, env_kwargs=env_kwargs)

    stages = {"demonstrator_and_held_out_s": time.perf_counter() - started}
    airl = airl_config(budget)
    log(f"[2/4] fitting the reward with degrader={degrader!r} (AIRL {airl.total_timesteps} steps, "
        f"{airl.n_envs} envs x {airl.ppo.n_steps})")
    t = time.perf_counter()
    learner = S3RRRewardLearner(
        seed=seed, progress=progress,
        airl=airl,
        rollouts_per_level=budget.rollouts_per_level,
        regression=regression_config(budget),
    )
    result = learner.fit(demos, env_id, degrader=degrader, env_kwargs=env_kwargs)
    stages["fit_s"] = time.perf_counter() - t
    corr = reward_correlation(result.reward_net, held_out)
    pooled = reward_correlation(result.reward_net, list(demos) + [d.trajectory for d in result.dataset])
    log(f"[3/4] held-out correlation ({corr.n} trajectories, true returns "
        f"{corr.true.min():.0f} .. {corr.true.max():.0f}): Pearson {corr.pearson:.3f}, Spearman {corr.spearman:.3f}")
    log(f"      (on the SSRR-style pool of demos + degradation data: Pearson {pooled.pearson:.3f})")

    log(f"[4/4] training SB3 PPO on the learned reward, then on the true reward "
        f"({budget.agent_timesteps} steps each, seed {seed})")
    t = time.perf_counter()
    agent = train_on_reward(result.reward_net, env_id, budget.agent_timesteps, algo="ppo", seed=seed,
                            env_kwargs=env_kwargs, normalize_reward=True, hyperparams=AGENT_HYPERPARAMS)
    baseline = train_ppo(env_id, budget.agent_timesteps, seed=seed, env_kwargs=env_kwargs,
                         hyperparams=AGENT_HYPERPARAMS, label="quickstart: ppo on the true reward")
    eval_seed = seed + 5000
    # both agents from the same start states (episode i: reset(seed=eval_seed + i)), mean actions
    evals = {name: rollouts(a.act(deterministic=True), env_id, budget.eval_episodes, seed=eval_seed,
                            env_kwargs=env_kwargs)
             for name, a in (("learned_reward", agent), ("true_reward", baseline))}
    stages["agents_s"] = time.perf_counter() - t
    # the held-out set plus both agents' episodes: behaviour the fit never saw, some of it
    # (the true-reward agent, once it passes the demos) better than the demos
    wider = reward_correlation(result.reward_net, held_out + evals["learned_reward"] + evals["true_reward"])
    demo_mean, demo_best = float(np.mean(demo_returns)), float(np.max(demo_returns))
    agents: Dict[str, object] = {
        "timesteps": budget.agent_timesteps, "hyperparams": plain_hyperparams(baseline.hyperparams),
        "eval": {"n_episodes": budget.eval_episodes, "seed": eval_seed, "deterministic": True},
    }
    k = budget.eval_episodes
    for i, (name, a) in enumerate((("learned_reward", agent), ("true_reward", baseline))):
        true_rets = np.array([float(np.sum(tr.rews)) for tr in evals[name]])
        start = len(held_out) + i * k  # wider's order: held-out, learned-reward agent, true-reward agent
        agents[name] = {"true_return_mean": float(true_rets.mean()), "true_return_std": float(true_rets.std()),
                        "true_returns": true_rets.tolist(),
                        "learned_returns": [float(v) for v in wider.learned[start:start + k]],
                        "wall_s": a.wall_s}
    learned_mean = agents["learned_reward"]["true_return_mean"]
    true_mean = agents["true_reward"]["true_return_mean"]
    agents.update({
        "ratio_learned_to_true_reward": ratio_or_none(learned_mean, true_mean),
        "ratio_learned_to_demo_best": ratio_or_none(learned_mean, demo_best),
        "ratio_learned_to_demo_mean": ratio_or_none(learned_mean, demo_mean),
    })
    report = {
        "env_id": env_id, "degrader": degrader, "seed": seed, "budget": asdict(budget),
        "airl": config_to_dict(learner.airl), "regression": config_to_dict(learner.regression),
        "demo_return_mean": demo_mean, "demo_return_best": demo_best,
        "held_out": {"pearson": corr.pearson, "spearman": corr.spearman, "n": corr.n,
                     "true_return_min": float(corr.true.min()), "true_return_max": float(corr.true.max()),
                     "what": HELD_OUT_WHAT},
        "held_out_with_agents": {"pearson": wider.pearson, "spearman": wider.spearman, "n": wider.n,
                                 "true_return_min": float(wider.true.min()),
                                 "true_return_max": float(wider.true.max())},
        "pooled_ssrr_style": {"pearson": pooled.pearson, "spearman": pooled.spearman, "n": pooled.n},
        "curve_degenerate": result.curve.degenerate,
        "agents": agents,
        "agent_true_return_mean": learned_mean,
        "true_reward_agent_true_return_mean": true_mean,
        "timings": dict(result.diagnostics["timings"]),
        "stages": stages,
        "wall_s": time.perf_counter() - started,
        "cpu_s": _cpu_s() - cpu_started,
    }
    r = agents["ratio_learned_to_true_reward"]
    log(f"      true return over {budget.eval_episodes} episodes: PPO on the learned reward {learned_mean:.1f}, "
        f"PPO on the true reward {true_mean:.1f} (ratio "
        + (f"{r:.2f}" if r is not None else "undefined: the true-reward agent's return is <= 0")
        + f"); demos: mean {demo_mean:.1f}, best {demo_best:.1f}")
    log(f"      held-out set + both agents' episodes ({wider.n}, true returns {wider.true.min():.0f} .. "
        f"{wider.true.max():.0f}): Pearson {wider.pearson:.3f}, Spearman {wider.spearman:.3f}")
    log(f"done in {report['wall_s']:.0f} s ({report['cpu_s']:.0f} CPU-s)")
    if out:
        with RunWriter(out, overwrite=overwrite) as writer:
            writer.write_result(result, demos=demos, extra={"demos_source": "quickstart"})
            writer.write_json("quickstart.json", report)
        log(f"saved the run to {writer.path}")
    return report


def budget_for(*, tiny: bool = False, full: bool = False) -> QuickstartBudget:
    """The budget the command line names: :data:`TINY`, :data:`FULL` or the default."""
    if tiny and full:
        raise ConfigError("choose one of --tiny and --full")
    return TINY if tiny else FULL if full else QuickstartBudget()


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The quickstart's flags (``python examples/quickstart.py`` and ``s3rr-gym quickstart``)."""
    p.add_argument("--env", default=default_env_id("HalfCheetah"))
    p.add_argument("--degrader", default="noise")
    p.add_argument("--seed", type=int, default=0)
    size = p.add_mutually_exclusive_group()
    size.add_argument("--tiny", action="store_true", help="a seconds-long smoke budget")
    size.add_argument("--full", action="store_true",
                      help="the fit at the package's defaults (wall times, at the earlier 3 x 3,000-iteration phase 3: "
                           "benchmarks/results/quickstart_seeds.json)")
    p.add_argument("-o", "--output", "--out", dest="out", default=None, help="save the run folder here")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run folder at --out")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = add_arguments(argparse.ArgumentParser(prog="s3rr-gym quickstart", description=__doc__.splitlines()[0]))
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    report = run(a.env, degrader=a.degrader, seed=a.seed, budget=budget_for(tiny=a.tiny, full=a.full),
                 out=a.out, progress=not a.quiet, overwrite=a.overwrite)
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
