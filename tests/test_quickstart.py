"""The quickstart's report: the learned-reward agent beside PPO on the true reward.

One ``--tiny`` run on Pendulum-v1 (about 15 s), in process; the script form runs in
``tests/test_examples.py`` and ``tests/test_cli.py`` (slow).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from s3rr_gym import quickstart as qs
from s3rr_gym.agents import evaluate_agent, train_ppo
from s3rr_gym.config import AIRLConfig, RegressionConfig
from s3rr_gym.errors import ConfigError, S3RRError

ENV = "Pendulum-v1"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("quickstart") / "run"
    report = qs.run(ENV, budget=qs.TINY, out=str(out), progress=False)
    return report, out


def test_report_is_saved_as_quickstart_json(tiny_run):
    report, out = tiny_run
    saved = json.loads((out / "quickstart.json").read_text())
    assert saved == json.loads(json.dumps(report))
    assert (out / "report.json").is_file()


def test_both_agents_are_evaluated_on_the_true_reward_from_the_same_start_states(tiny_run):
    report, _ = tiny_run
    agents = report["agents"]
    assert agents["timesteps"] == qs.TINY.agent_timesteps
    assert agents["hyperparams"]["n_envs"] == 4 and agents["hyperparams"]["use_sde"]  # rl-zoo's Pendulum PPO
    assert agents["eval"]["n_episodes"] == qs.TINY.eval_episodes
    for name in ("learned_reward", "true_reward"):
        rets = agents[name]["true_returns"]
        assert len(rets) == qs.TINY.eval_episodes
        assert agents[name]["true_return_mean"] == pytest.approx(np.mean(rets))
        # Pendulum's true reward is in [-16.3, 0] a step, episodes capped at 100 steps
        assert all(-16.3 * qs.TINY.max_episode_steps <= r <= 0 for r in rets)
    wider = report["held_out_with_agents"]
    assert wider["n"] == report["held_out"]["n"] + 2 * qs.TINY.eval_episodes
    assert wider["true_return_min"] <= min(agents["learned_reward"]["true_returns"] + agents["true_reward"]["true_returns"])
    for name in ("learned_reward", "true_reward"):
        assert len(agents[name]["learned_returns"]) == qs.TINY.eval_episodes
        assert np.isfinite(agents[name]["learned_returns"]).all()
    assert report["agent_true_return_mean"] == agents["learned_reward"]["true_return_mean"]
    assert report["true_reward_agent_true_return_mean"] == agents["true_reward"]["true_return_mean"]
    # Pendulum's returns are negative: a ratio to them would not say better or worse
    assert agents["ratio_learned_to_true_reward"] is None
    assert agents["ratio_learned_to_demo_best"] is None
    assert report["demo_return_best"] >= report["demo_return_mean"]


def test_the_true_reward_agent_is_ppo_with_the_same_settings_seed_and_steps(tiny_run):
    """Retraining PPO on the true reward with rl-zoo's settings (the quickstart's)
    reproduces its baseline's returns exactly (SB3 on CPU is deterministic given the seed)."""
    report, _ = tiny_run
    env_kwargs = {"max_episode_steps": qs.TINY.max_episode_steps}
    again = train_ppo(ENV, qs.TINY.agent_timesteps, seed=report["seed"], env_kwargs=env_kwargs)  # rl-zoo's
    ev = report["agents"]["eval"]
    got = evaluate_agent(again, ENV, n_episodes=ev["n_episodes"], seed=ev["seed"], env_kwargs=env_kwargs)
    assert [e["true_return"] for e in got["episodes"]] == pytest.approx(
        report["agents"]["true_reward"]["true_returns"])
    # and the learned-reward agent is a different policy (it never saw the true reward)
    assert report["agents"]["learned_reward"]["true_returns"] != pytest.approx(
        report["agents"]["true_reward"]["true_returns"])


def test_airl_uses_the_package_defaults_but_the_budget(tiny_run):
    report, _ = tiny_run
    assert report["airl"]["total_timesteps"] == qs.TINY.airl_timesteps
    assert report["airl"]["n_envs"] == qs.TINY.airl_n_envs
    default = AIRLConfig()
    assert qs.airl_config(qs.FULL) == default  # --full: all the package's defaults
    # the default quickstart: the package's defaults with fewer steps (its 5-minute budget)
    assert qs.airl_config(qs.QuickstartBudget()) == dataclasses.replace(
        default, total_timesteps=qs.QuickstartBudget().airl_timesteps)
    assert qs.QuickstartBudget().airl_timesteps < default.total_timesteps
    cfg = qs.airl_config(qs.TINY)
    for f in dataclasses.fields(AIRLConfig):
        if f.name not in ("total_timesteps", "n_envs"):
            assert getattr(cfg, f.name) == getattr(default, f.name), f.name


def test_regression_uses_the_package_defaults_but_the_budget(tiny_run):
    report, _ = tiny_run
    assert report["regression"]["iterations"] == qs.TINY.regression_iterations
    assert report["regression"]["ensemble_size"] == qs.TINY.ensemble_size
    assert qs.regression_config(qs.FULL) == RegressionConfig()
    assert qs.regression_config(qs.QuickstartBudget()) == dataclasses.replace(
        RegressionConfig(), iterations=qs.QuickstartBudget().regression_iterations)
    cfg, default = qs.regression_config(qs.TINY), RegressionConfig()
    for f in dataclasses.fields(RegressionConfig):
        if f.name not in ("iterations", "ensemble_size"):
            assert getattr(cfg, f.name) == getattr(default, f.name), f.name


def test_the_command_line_names_the_budget():
    assert qs.budget_for() == qs.QuickstartBudget()
    assert qs.budget_for(tiny=True) == qs.TINY and qs.budget_for(full=True) == qs.FULL
    with pytest.raises(ConfigError, match="--tiny and --full"):
        qs.budget_for(tiny=True, full=True)
    with pytest.raises(SystemExit):  # argparse refuses both at once
        qs.main(["--tiny", "--full"])


def test_the_report_gives_wall_and_cpu_time(tiny_run):
    report, _ = tiny_run
    assert report["wall_s"] > 0 and report["cpu_s"] > 0


def test_ratio_or_none():
    assert qs.ratio_or_none(1500.0, 1000.0) == pytest.approx(1.5)
    assert qs.ratio_or_none(-20.0, 1000.0) == pytest.approx(-0.02)
    assert qs.ratio_or_none(500.0, 0.0) is None
    assert qs.ratio_or_none(-500.0, -1000.0) is None


@pytest.mark.parametrize("change", [
    {"agent_timesteps": 0}, {"eval_episodes": -1}, {"n_demos": 2.5}, {"airl_timesteps": True},
    {"n_checkpoints": 1}, {"airl_n_envs": 0}, {"ensemble_size": 0}, {"max_episode_steps": "100"},
])
def test_bad_budget_is_refused(change):
    with pytest.raises(ConfigError, match=next(iter(change))) as info:
        qs.QuickstartBudget(**change)
    assert isinstance(info.value, S3RRError) and isinstance(info.value, ValueError)
