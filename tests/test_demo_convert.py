"""Demos in (conversion, validation, bad input), and the degradation dataset."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import numpy as np
import pytest
from imitation.data.types import Trajectory, TrajectoryWithRew

import s3rr_gym.degraders.base as degraders_base
from s3rr_gym import (
    DegradationDataset,
    DegradedTrajectory,
    InvalidDemonstrationsError,
    S3RRError,
    SpaceMismatchError,
    UnknownDegraderError,
    UnknownEnvironmentError,
    UnsupportedSpaceError,
    as_trajectories,
)
from s3rr_gym.demos.convert import validate_demos

PENDULUM = "Pendulum-v1"
OBS = gym.spaces.Box(-8.0, 8.0, (3,), np.float32)
ACT = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)


def _traj(n=5, obs_dim=3, act_dim=1, rews=True, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n + 1, obs_dim)).astype(np.float32)
    acts = rng.uniform(-1, 1, (n, act_dim)).astype(np.float32)
    if rews:
        return TrajectoryWithRew(obs=obs, acts=acts, infos=None, terminal=True, rews=rng.normal(size=n).astype(np.float32))
    return Trajectory(obs=obs, acts=acts, infos=None, terminal=True)


def _is_package_error(exc, builtin):
    assert isinstance(exc, S3RRError), type(exc).__mro__
    assert isinstance(exc, builtin), type(exc).__mro__


# ------------------------------------------------------------------------------ conversion


def test_trajectories_pass_through():
    trajs = [_traj(seed=0), _traj(rews=False, seed=1)]
    out = as_trajectories(trajs)
    assert out[0] is trajs[0] and out[1] is trajs[1]
    assert as_trajectories(trajs[0])[0] is trajs[0]  # a single trajectory is accepted
    assert as_trajectories(tuple(trajs)) == out


def test_mappings_are_converted():
    rng = np.random.default_rng(0)
    obs, acts, rews = rng.normal(size=(4, 3)), rng.normal(size=(3, 1)), rng.normal(size=3)
    with_rews, without = as_trajectories([{"obs": obs, "acts": acts, "rews": rews}, {"obs": obs, "acts": acts, "terminal": False}])
    assert isinstance(with_rews, TrajectoryWithRew)
    np.testing.assert_allclose(with_rews.rews, rews.astype(np.float32))
    assert not isinstance(without, TrajectoryWithRew) and not without.terminal
    assert with_rews.obs.dtype == np.float32
    np.testing.assert_allclose(without.obs, obs.astype(np.float32))
    assert len(without) == 3


@pytest.mark.parametrize(
    "demos, match",
    [
        ([], "empty"),
        ((), "empty"),
        (None, "None"),
        (42, "sequence of Trajectory"),
        ([np.zeros((3, 3))], "demo 0 is a ndarray"),
        ([_traj(), "not a demo"], "demo 1 is a str"),
        ([{"obs": np.zeros((4, 3))}], r"without key\(s\) \['acts'\]"),
        ([{"acts": np.zeros((3, 1))}], r"\['obs'\]"),
        ([{"obs": np.zeros((4, 3)), "acts": np.zeros((4, 1))}], r"len\(obs\) == len\(acts\) \+ 1"),
        ([{"obs": np.zeros((1, 3)), "acts": np.zeros((0, 1))}], "no transitions"),
        ([{"obs": np.zeros((4, 3)), "acts": np.zeros((3, 1)), "rews": np.zeros(2)}], "rews shape"),
    ],
)
def test_malformed_demos(demos, match):
    with pytest.raises(InvalidDemonstrationsError, match=match) as info:
        as_trajectories(demos)
    _is_package_error(info.value, ValueError)


# ------------------------------------------------------------------------------ validation


def _bad(kind):
    t = _traj()
    if kind == "obs_shape":
        return [_traj(), _traj(obs_dim=4)], SpaceMismatchError, r"demo 1: observations have shape \(4,\).*\(3,\)"
    if kind == "act_shape":
        return [_traj(act_dim=2)], SpaceMismatchError, r"demo 0: actions have shape \(2,\).*\(1,\)"
    if kind == "obs_nan":
        obs = t.obs.copy()
        obs[2, 1] = np.nan
        return [dataclasses.replace(t, obs=obs)], InvalidDemonstrationsError, "obs holds 1 NaN/inf"
    if kind == "obs_inf":
        obs = t.obs.copy()
        obs[0, 0] = np.inf
        obs[3, 2] = -np.inf
        return [dataclasses.replace(t, obs=obs)], InvalidDemonstrationsError, "obs holds 2 NaN/inf"
    if kind == "acts_nan":
        acts = t.acts.copy()
        acts[1, 0] = np.nan
        return [_traj(), dataclasses.replace(t, acts=acts)], InvalidDemonstrationsError, "demo 1: acts holds"
    if kind == "rews_inf":
        rews = t.rews.copy()
        rews[0] = np.inf
        return [dataclasses.replace(t, rews=rews)], InvalidDemonstrationsError, "rews holds NaN/inf"
    raise AssertionError(kind)


BAD_KINDS = ["obs_shape", "act_shape", "obs_nan", "obs_inf", "acts_nan", "rews_inf"]


@pytest.mark.parametrize("kind", BAD_KINDS)
def test_validate_demos_refuses(kind):
    demos, error, match = _bad(kind)
    with pytest.raises(error, match=match) as info:
        validate_demos(demos, OBS, ACT)
    _is_package_error(info.value, ValueError)


def test_validate_demos_accepts_good_demos():
    demos = [_traj(), _traj(rews=False)]
    before = [(d.obs.copy(), d.acts.copy()) for d in demos]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # inside the bounds: not even a warning
        assert validate_demos(demos, OBS, ACT) is None
        validate_demos(demos, OBS, ACT, bounds="error")
    # validation only reads the demos
    assert all(np.array_equal(d.obs, o) and np.array_equal(d.acts, a) for d, (o, a) in zip(demos, before))


@pytest.mark.parametrize(
    "obs_space, act_space, match",
    [
        (gym.spaces.Dict({"a": OBS}), ACT, "observation space .* is a Dict"),
        (gym.spaces.Tuple((OBS, OBS)), ACT, "observation space .* is a Tuple"),
        (OBS, gym.spaces.Discrete(3), "action space .* is a Discrete"),
    ],
)
def test_validate_demos_unsupported_spaces(obs_space, act_space, match):
    with pytest.raises(UnsupportedSpaceError, match=match) as info:
        validate_demos([_traj()], obs_space, act_space)
    _is_package_error(info.value, TypeError)


# ------------------------------------------------------------------------------ through fit


@pytest.fixture
def no_work(monkeypatch):
    """Make any AIRL run fail loudly: bad input must be refused before any work."""

    def boom(*args, **kwargs):
        raise AssertionError("fit started AIRL on bad input")

    monkeypatch.setattr(degraders_base, "train_airl", boom)


def _fit(demos, env_id=PENDULUM, degrader="noise", **kw):
    from s3rr_gym import S3RRRewardLearner

    return S3RRRewardLearner(seed=0, progress=False).fit(demos, env_id, degrader, **kw)


def _pendulum_demos(n=2, steps=10, seed=0):
    env = gym.make(PENDULUM)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        o, _ = env.reset(seed=seed + i)
        obs, acts, rews = [o], [], []
        for _ in range(steps):
            a = rng.uniform(-2, 2, (1,)).astype(np.float32)
            o, r, *_ = env.step(a)
            obs.append(o)
            acts.append(a)
            rews.append(r)
        out.append(TrajectoryWithRew(obs=np.array(obs), acts=np.array(acts), infos=None, terminal=False, rews=np.array(rews, np.float32)))
    return out


def test_no_work_fixture_really_stops_airl(no_work):
    # guards the guard: with good input, fit reaches AIRL and trips the fixture
    with pytest.raises(AssertionError, match="started AIRL"):
        _fit(_pendulum_demos())


@pytest.mark.parametrize(
    "demos, error, match",
    [
        ([], InvalidDemonstrationsError, "empty"),
        (None, InvalidDemonstrationsError, "None"),
    ],
)
def test_fit_refuses_empty_demos(no_work, demos, error, match):
    with pytest.raises(error, match=match) as info:
        _fit(demos)
    _is_package_error(info.value, ValueError)


@pytest.mark.parametrize("kind", BAD_KINDS)
def test_fit_refuses_bad_demos(no_work, kind):
    demos, error, match = _bad(kind)
    with pytest.raises(error, match=match) as info:
        _fit(demos)
    _is_package_error(info.value, ValueError)


def test_fit_refuses_demos_of_another_env(no_work, demo_factory):
    cheetah = demo_factory("HalfCheetah-v4", 1, seed=0, max_steps=5)
    with pytest.raises(SpaceMismatchError, match=r"observations have shape \(17,\).*\(3,\)"):
        _fit(cheetah)


@pytest.mark.parametrize("env_id", ["NoSuchEnv-v0", "Pendulum-v999"])
def test_fit_refuses_unknown_env(no_work, env_id):
    with pytest.raises(UnknownEnvironmentError, match=env_id) as info:
        _fit(_pendulum_demos(), env_id=env_id)
    _is_package_error(info.value, ValueError)


def test_fit_refuses_non_string_env(no_work):
    with pytest.raises(UnknownEnvironmentError, match="must be a string"):
        _fit(_pendulum_demos(), env_id=gym.make(PENDULUM))


@pytest.mark.parametrize("degrader", ["nope", "Noise", ""])
def test_fit_refuses_unknown_degrader(no_work, degrader):
    with pytest.raises(UnknownDegraderError, match=rf"unknown degrader '{degrader}'; available: .*noise") as info:
        _fit(_pendulum_demos(), degrader=degrader)
    _is_package_error(info.value, ValueError)


@pytest.mark.parametrize("degrader", [42, object()])
def test_fit_refuses_non_degrader(no_work, degrader):
    with pytest.raises(UnknownDegraderError, match=r"registered name.*got (int|object); available: .*noise") as info:
        _fit(_pendulum_demos(), degrader=degrader)
    _is_package_error(info.value, ValueError)


@pytest.mark.parametrize(
    "env_id, match",
    [
        ("S3RRTestDictObs-v0", "observation space .* is a Dict"),
        ("S3RRTestTupleObs-v0", "observation space .* is a Tuple"),
        ("S3RRTestDiscreteAct-v0", "action space .* is a Discrete"),
    ],
)
def test_fit_refuses_unsupported_spaces(no_work, env_id, match):
    demos = [_traj(obs_dim=2, act_dim=1)]
    with pytest.raises(UnsupportedSpaceError, match=match) as info:
        _fit(demos, env_id=env_id)
    _is_package_error(info.value, TypeError)
    # the message tells the user what to do about it
    if "Dict" in match or "Tuple" in match:
        assert "FlattenObservation" in str(info.value)


# ------------------------------------------------------------------------------ dataset


def _dataset():
    items = []
    for eta, ref, n in ((0.5, 10.0, 2), (0.0, 30.0, 3), (1.0, -5.0, 1)):
        for i in range(n):
            t = _traj(seed=int(10 * eta) + i)
            items.append(DegradedTrajectory(eta=eta, trajectory=t, reference_return=ref + i, source="noise"))
    return DegradationDataset(items), items


def test_dataset_levels_and_means():
    ds, items = _dataset()
    assert len(ds) == 6 and list(ds) == items
    assert ds.levels == (0.0, 0.5, 1.0)
    assert len(ds.at(0.0)) == 3 and all(d.eta == 0.0 for d in ds.at(0.0))
    levels, ref = ds.level_means("reference")
    np.testing.assert_array_equal(levels, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ref, [31.0, 10.5, -5.0])
    _, true = ds.level_means("true")
    expected = [np.mean([float(np.sum(d.trajectory.rews)) for d in items if d.eta == e]) for e in (0.0, 0.5, 1.0)]
    np.testing.assert_allclose(true, expected, rtol=1e-6)
    with pytest.raises(ValueError, match="reference"):
        ds.level_means("learned")


def test_dataset_is_immutable_and_slices():
    ds, items = _dataset()
    part = ds[1:3]
    assert isinstance(part, DegradationDataset) and list(part) == items[1:3]
    assert ds[0] is items[0]
    with pytest.raises(TypeError):
        ds[0] = items[1]  # type: ignore[index]
    with pytest.raises(dataclasses.FrozenInstanceError):
        ds[0].eta = 0.7  # type: ignore[misc]
    relabeled = ds.with_source("other")
    assert all(d.source == "other" for d in relabeled) and all(d.source == "noise" for d in ds)


def test_true_return_is_the_sum_of_rewards():
    t = _traj(n=7, seed=3)
    d = DegradedTrajectory(eta=0.2, trajectory=t, reference_return=0.0)
    assert d.true_return == pytest.approx(float(np.sum(t.rews.astype(np.float64))), rel=1e-6)
