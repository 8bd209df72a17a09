"""Tasks that end early (the body falls): reference returns and regression targets of
episodes of different lengths."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from imitation.data.types import TrajectoryWithRew

from s3rr_gym import ConfigError, DegradationDataset, DegradedTrajectory, LearnedReward, RegressionConfig
from s3rr_gym.degraders.base import LevelResult, LevelSpec
from s3rr_gym.phase1.levels import DegradationOutput
from s3rr_gym.phase2.curve import fit_sigmoid
from s3rr_gym.phase3.regression import regress, survival_offset

OBS = gym.spaces.Box(-5.0, 5.0, (2,), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)


def _traj(n: int, value: float, terminal: bool) -> TrajectoryWithRew:
    obs = np.full((n + 1, 2), value, dtype=np.float32)
    return TrajectoryWithRew(obs=obs, acts=np.zeros((n, 1), np.float32), infos=None, terminal=terminal,
                             rews=np.zeros(n, np.float32))


class _G:
    """A reference reward g(s) = s[0] (negative states: a task where every step costs)."""

    def __call__(self, obs):
        return np.asarray(obs, dtype=np.float64)[:, 0]


def test_an_episode_that_falls_early_scores_below_one_that_runs_on():
    runs_on = _traj(100, -1.0, terminal=False)          # Σg = -100
    falls = _traj(10, -1.0, terminal=True)              # Σg = -10 unpadded: it would score best
    truncated = _traj(10, -1.0, terminal=False)         # a time limit, not a fall: not padded
    out = DegradationOutput(
        levels=(LevelResult(LevelSpec(eta=0.0, params={}), (runs_on, truncated), None, {}),
                LevelResult(LevelSpec(eta=1.0, params={}), (falls,), None, {})),
        reference_reward=_G(), reference_source="test",
    )
    first, second = out.reference_returns()
    assert first.tolist() == [-100.0, -10.0]
    assert second.tolist() == [-10.0 + 90 * -1.0]       # padded with the lowest g, to 100 steps
    assert [d.reference_return for d in out.dataset("x")] == [-100.0, -10.0, -100.0]
    diag = out.level_diagnostics("x")
    assert [lv["reference_return_mean"] for lv in diag] == [-55.0, -100.0]
    assert [lv["episode_length_mean"] for lv in diag] == [55.0, 10.0]


def test_survival_offset_is_on_only_when_some_episode_ended_early():
    cfg = RegressionConfig()
    assert survival_offset(np.array([False, False]), cfg) == 0.0
    assert survival_offset(np.array([False, True]), cfg) == 1.0
    assert survival_offset(np.array([False, True]), RegressionConfig(survival_offset=0.0)) == 0.0
    with pytest.raises(ConfigError, match="survival_offset"):
        RegressionConfig(survival_offset=-1.0)


def test_the_learned_reward_pays_for_staying_alive_when_episodes_fall():
    rng = np.random.default_rng(0)
    items = []
    for eta in (0.0, 0.5, 1.0):
        for _ in range(4):
            n = 200 if eta < 1.0 else 40                      # the worst level falls after 40 steps
            obs = (rng.normal(0, 0.1, (n + 1, 2)) + np.array([1.0 - eta, 0.0])).astype(np.float32)
            t = TrajectoryWithRew(obs=obs, acts=np.zeros((n, 1), np.float32), infos=None,
                                  terminal=eta == 1.0, rews=np.zeros(n, np.float32))
            items.append(DegradedTrajectory(eta=eta, trajectory=t, reference_return=float(1.0 - eta)))
    ds = DegradationDataset(items)
    curve = fit_sigmoid(*ds.level_means("reference"))
    cfg = RegressionConfig(hidden_sizes=(16,), ensemble_size=1, iterations=300, n_snippets=200,
                           snippet_min_length=5, snippet_max_length=40, learning_rate=1e-2, init_std=0.1)
    result = regress(LearnedReward(OBS, ACT, hidden_sizes=(16,), ensemble_size=1), ds, curve, cfg, seed=0)
    assert result.members[0]["survival_offset"] == 1.0
    worst = np.concatenate([d.trajectory.obs[:-1] for d in ds if d.eta == 1.0])
    per_step = result.reward.predict(worst, np.zeros((len(worst), 1), np.float32), worst)
    assert float(np.mean(per_step)) > 0.02  # staying alive at the worst level still earns (offset 1 → 0.05 a step)
