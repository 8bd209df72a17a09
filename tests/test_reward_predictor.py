"""The numpy fast path (``NumpyRewardPredictor``, used by both wrappers) equals the
torch ensemble over random architectures.

A property test with plain seeded numpy randomness (no extra test dependency): depth
0-3 (0 = a linear reward), widths 1-300, ensembles 1-4, state-only and (s, a) rewards,
observation / action sizes 1-40, batch 1 (the per-step kernel), a small batch (one BLAS
thread) and a batch above 256 rows (all BLAS threads), through the predictor, the
Gymnasium wrapper and the SB3 VecEnv wrapper.

Tolerance: both paths compute in float32, the numpy one with the input standardisation
folded into the first layer and the members fused, so they differ by rounding only:
``|numpy - torch| <= 1e-5 * (1 + max |torch reward| of the batch)``. The largest
error over these cases is 0.09 of that bound (measured when this was written; the test
``test_largest_error_is_far_below_the_tolerance`` keeps it under half).
"""

from __future__ import annotations

import math
from typing import List, NamedTuple, Tuple

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from s3rr_gym import LearnedReward, LearnedRewardVecWrapper, LearnedRewardWrapper
from s3rr_gym.errors import ConfigError, NonFiniteWeightsError, SpaceMismatchError

RTOL = 1e-5


class Arch(NamedTuple):
    hidden: Tuple[int, ...]
    ensemble: int
    use_actions: bool
    obs_dim: int
    act_dim: int
    seed: int


def _architectures(n: int = 48, seed: int = 2024) -> List[Arch]:
    rng = np.random.default_rng(seed)
    out = [  # the corners first: linear rewards, width 1, width 300, one member, four
        Arch((), 1, False, 3, 1, 0), Arch((), 4, True, 17, 6, 1), Arch((1,), 1, False, 1, 1, 2),
        Arch((300, 300, 300), 4, True, 40, 8, 3), Arch((1, 1, 1), 3, True, 2, 1, 4), Arch((300,), 2, False, 11, 3, 5),
    ]
    while len(out) < n:
        depth = int(rng.integers(0, 4))
        hidden = tuple(int(w) for w in rng.integers(1, 301, size=depth))
        out.append(Arch(hidden, int(rng.integers(1, 5)), bool(rng.integers(0, 2)),
                        int(rng.integers(1, 41)), int(rng.integers(1, 9)), len(out)))
    return out


ARCHS = _architectures()


def _spaces(a: Arch) -> Tuple[gym.spaces.Box, gym.spaces.Box]:
    return (gym.spaces.Box(-np.inf, np.inf, (a.obs_dim,), np.float32),
            gym.spaces.Box(-1.0, 1.0, (a.act_dim,), np.float32))


def _reward(a: Arch, negative_slope: float = 0.0) -> LearnedReward:
    """Random weights at He scale (outputs of order 1 at every depth) and a non-trivial
    input standardisation, so that folding it into the first layer is exercised."""
    obs_space, act_space = _spaces(a)
    r = LearnedReward(obs_space, act_space, hidden_sizes=a.hidden, ensemble_size=a.ensemble,
                      use_actions=a.use_actions, negative_slope=negative_slope)
    gen = th.Generator().manual_seed(a.seed)
    with th.no_grad():
        for p in r.members.parameters():
            fan_in = p.shape[-1] if p.ndim == 2 else 1
            p.copy_(th.randn(p.shape, generator=gen) * math.sqrt(2.0 / fan_in) * (1.0 if p.ndim == 2 else 0.3))
        r.input_mean.copy_(th.randn(r.in_size, generator=gen))
        r.input_std.copy_(0.3 + 2.0 * th.rand(r.in_size, generator=gen))
    return r.eval()


def _batch(a: Arch, n: int, rng: np.random.Generator):
    obs = rng.normal(size=(n, a.obs_dim)).astype(np.float32) * 3
    acts = rng.uniform(-1, 1, size=(n, a.act_dim)).astype(np.float32)
    nxt = rng.normal(size=(n, a.obs_dim)).astype(np.float32) * 3
    return obs, acts, nxt


def _torch(r: LearnedReward, obs, acts, nxt) -> np.ndarray:
    x = th.as_tensor(r.inputs(obs, acts, nxt))
    with th.no_grad():
        return th.stack([m(((x - r.input_mean) / r.input_std)).squeeze(-1) for m in r.members]).mean(0).double().numpy()


def _assert_close(got, want) -> float:
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    assert got.shape == want.shape
    bound = RTOL * (1.0 + float(np.max(np.abs(want))))
    err = float(np.max(np.abs(got - want)))
    assert err <= bound, f"max |numpy - torch| = {err:.3g} > {bound:.3g}"
    return err / bound


class RandomObsEnv(gym.Env):
    """Gaussian observations of any size, so a wrapper sees inputs of every width."""

    def __init__(self, obs_dim: int, act_dim: int, seed: int, horizon: int = 5):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
        self._rng, self._t, self._horizon = np.random.default_rng(seed), 0, horizon

    def _obs(self) -> np.ndarray:
        return (self._rng.normal(size=self.observation_space.shape) * 3).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        self._t += 1
        return self._obs(), 0.0, False, self._t >= self._horizon, {}


@pytest.mark.parametrize("arch", ARCHS, ids=[f"d{len(a.hidden)}-w{max(a.hidden, default=0)}-m{a.ensemble}-{'sa' if a.use_actions else 's'}-{a.seed}" for a in ARCHS])
def test_numpy_predictor_equals_torch(arch: Arch):
    r = _reward(arch)
    pred = r.numpy_predictor()
    rng = np.random.default_rng(arch.seed + 1000)
    for n in (1, 17, 300):  # the batch-1 kernel, one BLAS thread, every BLAS thread
        obs, acts, nxt = _batch(arch, n, rng)
        want = _torch(r, obs, acts, nxt)
        _assert_close(pred.predict(obs, acts, nxt), want)
        _assert_close(r.predict(obs, acts, nxt), want)
        if n == 1:
            _assert_close([pred.single(r.inputs(obs, acts, nxt)[0])], want)


@pytest.mark.parametrize("arch", ARCHS[::3], ids=[f"d{len(a.hidden)}-m{a.ensemble}-{'sa' if a.use_actions else 's'}-{a.seed}" for a in ARCHS[::3]])
def test_both_wrappers_equal_torch(arch: Arch):
    r = _reward(arch)
    env = LearnedRewardWrapper(RandomObsEnv(arch.obs_dim, arch.act_dim, arch.seed), r)
    prev, _ = env.reset(seed=0)
    rng = np.random.default_rng(arch.seed)
    for _ in range(4):
        a = rng.uniform(-1, 1, arch.act_dim).astype(np.float32)
        obs, got, *_ = env.step(a)
        _assert_close([got], _torch(r, prev[None], a[None], obs[None]))
        prev = obs
    n = 3
    venv = LearnedRewardVecWrapper(DummyVecEnv([lambda i=i: RandomObsEnv(arch.obs_dim, arch.act_dim, i, 3 + i) for i in range(n)]), r)
    prev = venv.reset()
    for _ in range(6):  # across the auto-resets of envs with horizons 3, 4, 5
        acts = rng.uniform(-1, 1, (n, arch.act_dim)).astype(np.float32)
        obs, got, dones, infos = venv.step(acts)
        nxt = obs.copy()
        for i in np.flatnonzero(dones):
            nxt[i] = infos[i]["terminal_observation"]
        _assert_close(got, _torch(r, prev, acts, nxt))
        prev = obs


@pytest.mark.parametrize("arch", [a for a in ARCHS if not a.use_actions][:12],
                         ids=lambda a: f"d{len(a.hidden)}-m{a.ensemble}-{a.seed}")
def test_the_stacked_batch1_kernel_equals_torch_on_any_row_form(arch: Arch):
    """The wrapper's per-step kernel (``batch1()``: the stacked ensemble over reused
    buffers) on float64, float32 and (1, n) rows, interleaved with batched calls that
    must not disturb its buffers; a row of the wrong size is refused."""
    r = _reward(arch)
    pred = r.numpy_predictor()
    one = pred.batch1()
    rng = np.random.default_rng(arch.seed + 7)
    for _ in range(3):
        _, _, nxt = _batch(arch, 1, rng)
        want = _torch(r, None, None, nxt)
        for row in (nxt[0].astype(np.float64), nxt[0], nxt):
            _assert_close([one(row)], want)
        _, _, other = _batch(arch, 5, rng)
        _assert_close(pred(other), _torch(r, None, None, other))
        _assert_close([one(nxt[0])], want)
    with pytest.raises(ValueError):
        one(np.zeros(arch.obs_dim + 1))


def test_largest_error_is_far_below_the_tolerance():
    worst = 0.0
    for arch in ARCHS:
        r = _reward(arch)
        obs, acts, nxt = _batch(arch, 64, np.random.default_rng(arch.seed))
        worst = max(worst, _assert_close(r.numpy_predictor().predict(obs, acts, nxt), _torch(r, obs, acts, nxt)))
    assert worst < 0.5  # error / bound: the stated tolerance is not tight


@pytest.mark.parametrize("use_actions", [False, True])
def test_wrong_width_is_refused_not_reshaped(use_actions):
    r = _reward(Arch((8,), 2, use_actions, 3, 2, 0))
    pred = r.numpy_predictor()
    x = np.zeros((4, 6), np.float32)  # two observations' worth per row: used to become 8 rows
    with pytest.raises(SpaceMismatchError, match=r"shape \(4, 6\).*observations of shape \(3,\)"):
        r.predict(x, np.zeros((4, 2)), x)
    with pytest.raises(SpaceMismatchError, match=r"shape \(4, 6\)"):
        pred.predict(x, np.zeros((4, 2)), x)
    with pytest.raises(SpaceMismatchError, match=r"input rows have width"):
        pred(np.zeros((4, r.in_size + 1), np.float32))
    if use_actions:
        with pytest.raises(SpaceMismatchError, match=r"obs has 4 rows but acts has 3"):
            r.predict(np.zeros((4, 3)), np.zeros((3, 2)), None)
        with pytest.raises(SpaceMismatchError, match=r"acts is None"):
            r.predict(np.zeros((4, 3)), None, None)
    else:
        with pytest.raises(SpaceMismatchError, match=r"next_obs is None"):
            r.predict(None, None, None)
    # one row of the space's shape, and a batch of scalars for a one-dimensional space
    assert r.predict(np.zeros(3), np.zeros(2), np.zeros(3)).shape == (1,)
    one_d = _reward(Arch((4,), 1, True, 1, 1, 0))
    assert one_d.predict(np.zeros(5), np.zeros(5), np.zeros(5)).shape == (5,)


def _nan_reward() -> LearnedReward:
    r = _reward(Arch((4,), 2, False, 3, 1, 0))
    with th.no_grad():
        r.members[1][0].weight[0, 0] = float("nan")
    return r


def test_nan_weights_are_refused_by_save_load_and_the_wrappers(tmp_path):
    r = _nan_reward()
    with pytest.raises(NonFiniteWeightsError, match=r"members.1.0.weight hold NaN/inf .*refusing to save"):
        r.save(tmp_path / "nan")
    assert not (tmp_path / "nan").exists()
    env = RandomObsEnv(3, 1, 0)
    with pytest.raises(NonFiniteWeightsError, match=r"refusing to wrap"):
        LearnedRewardWrapper(env, r)
    with pytest.raises(NonFiniteWeightsError, match=r"refusing to wrap"):
        LearnedRewardVecWrapper(DummyVecEnv([lambda: RandomObsEnv(3, 1, 0)]), r)
    good = _reward(Arch((4,), 2, False, 3, 1, 0))
    wrapped = LearnedRewardWrapper(env, good)
    with th.no_grad():
        good.input_std[0] = float("inf")
    with pytest.raises(NonFiniteWeightsError, match=r"input_std"):
        wrapped.refresh()


def test_nan_weights_are_refused_on_load(tmp_path):
    """A file with NaN weights but consistent hashes (e.g. written by an older version
    that did not check) is refused with the reason, not loaded."""
    import hashlib
    import json

    from safetensors.numpy import load as st_load
    from safetensors.numpy import save as st_save

    folder = _reward(Arch((4,), 2, False, 3, 1, 0)).save(tmp_path / "r")
    tensors = st_load((folder / "reward.safetensors").read_bytes())
    tensors["members.0.0.bias"][1] = np.nan
    blob = st_save(tensors)
    (folder / "reward.safetensors").write_bytes(blob)
    manifest = json.loads((folder / "reward.json").read_text())
    manifest["weights_sha256"] = hashlib.sha256(blob).hexdigest()
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    manifest["manifest_sha256"] = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    (folder / "reward.json").write_text(json.dumps(manifest))
    from s3rr_gym.errors import ArtifactError

    with pytest.raises(ArtifactError, match=r"members.0.0.bias hold NaN/inf"):
        LearnedReward.load(folder)


def test_a_diverged_regression_is_refused_after_phase_3():
    """A finite but absurd learning rate makes the regression diverge to NaN weights:
    the fit stops with the reason instead of returning a reward that predicts NaN."""
    import dataclasses

    from conftest import random_demos, tiny_learner

    from s3rr_gym.degraders.noise import NoiseDegrader

    learner = tiny_learner(0)
    learner.regression = dataclasses.replace(learner.regression, learning_rate=1e30)
    with pytest.raises(NonFiniteWeightsError, match=r"after phase 3 .*smaller regression learning_rate"):
        learner.fit(random_demos("Pendulum-v1", 2, seed=100), "Pendulum-v1", degrader=NoiseDegrader(levels=(0.0, 1.0)))


def test_a_linear_reward_fits_saves_loads_and_wraps_correctly(tmp_path):
    """Depth 0 end to end (issue 10: wrong in every wrapper before): fit with
    ``hidden_sizes=()``, save, load, and step both wrappers against torch."""
    import dataclasses

    from conftest import random_demos, tiny_learner

    from s3rr_gym.degraders.noise import NoiseDegrader

    learner = tiny_learner(0)
    learner.regression = dataclasses.replace(learner.regression, hidden_sizes=())
    result = learner.fit(random_demos("Pendulum-v1", 2, seed=100), "Pendulum-v1", degrader=NoiseDegrader(levels=(0.0, 1.0)))
    reward = LearnedReward.load(result.reward_net.save(tmp_path / "linear"))
    assert reward.hidden_sizes == () and len(reward.members[0]) == 1
    env = LearnedRewardWrapper(gym.make("Pendulum-v1"), reward)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, r, *_ = env.step(env.action_space.sample())
        _assert_close([r], reward.predict(None, None, obs[None]))
    venv = LearnedRewardVecWrapper(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2), reward)
    venv.reset()
    obs, r, *_ = venv.step(np.zeros((2, 1), np.float32))
    _assert_close(r, reward.predict(None, None, obs))
    assert np.ptp(reward.predict(None, None, np.random.default_rng(0).normal(size=(10, 3)))) > 0  # not constant


LEAKY = [Arch((16, 16), 3, False, 17, 6, 100), Arch((300,), 2, True, 5, 2, 101), Arch((7, 5, 3), 1, False, 3, 1, 102)]


@pytest.mark.parametrize("a", LEAKY, ids=lambda a: "x".join(map(str, a.hidden)))
def test_leaky_units_give_the_torch_reward_through_numpy_the_wrappers_and_a_saved_file(a, tmp_path):
    r = _reward(a, negative_slope=0.2)
    relu = _reward(a)  # the same weights with ReLU units
    rng = np.random.default_rng(a.seed)
    predictor = r.numpy_predictor()
    for n in (1, 8, 300):  # the one-row, small-batch and large-batch paths of the numpy predictor
        obs, acts, nxt = _batch(a, n, rng)
        want = _torch(r, obs, acts, nxt)
        _assert_close(predictor.predict(obs, acts, nxt), want)
        assert not np.allclose(want, _torch(relu, obs, acts, nxt), rtol=1e-3)  # the slope is used
    row = r.inputs(obs[:1], acts[:1], nxt[:1])[0]
    _assert_close([predictor.single(row)], want[:1])
    _assert_close([predictor.batch1()(row)], want[:1])
    back = LearnedReward.load(r.save(tmp_path / "leaky"))
    assert back.negative_slope == 0.2 and back.manifest()["architecture"]["activation"] == "leaky_relu"
    _assert_close(back.numpy_predictor().predict(obs, acts, nxt), want)
    venv = LearnedRewardVecWrapper(DummyVecEnv([lambda s=s: RandomObsEnv(a.obs_dim, a.act_dim, seed=s) for s in (1, 2)]), back)
    first = venv.reset()
    acts2 = np.full((2, a.act_dim), -0.5, np.float32)
    obs2, got, *_ = venv.step(acts2)
    _assert_close(got, _torch(back, first, acts2, obs2))
    env = LearnedRewardWrapper(RandomObsEnv(a.obs_dim, a.act_dim, seed=a.seed), back)
    first, _ = env.reset(seed=0)
    action = np.full(a.act_dim, 0.5, np.float32)
    obs2, got, *_ = env.step(action)
    want = _torch(back, first[None], action[None], obs2[None])  # r(s, a) or r(s')
    _assert_close([got], want)


def test_a_relu_reward_saves_the_manifest_it_always_had():
    r = _reward(LEAKY[0])
    arch = r.manifest()["architecture"]
    assert arch["activation"] == "relu" and "negative_slope" not in arch
    for bad, match in ((1.0, "negative_slope must be"), (1e-9, r"0 \(ReLU\) or in \[0.0001, 1\)"),
                       (10**400, "integer of 401 digits")):
        with pytest.raises(ConfigError, match=match):
            _reward(LEAKY[0], negative_slope=bad)
    with pytest.raises(ConfigError, match="needs hidden layers"):
        _reward(Arch((), 1, False, 3, 1, 0), negative_slope=0.1)
    assert _reward(LEAKY[0], negative_slope=-0.0).manifest()["architecture"] == arch  # -0.0 is ReLU


def test_a_fit_with_leaky_units_saves_and_wraps_them(tmp_path):
    import dataclasses

    from conftest import random_demos, tiny_learner

    from s3rr_gym import RegressionConfig
    from s3rr_gym.degraders.noise import NoiseDegrader

    for bad in (-0.1, 1.0, float("nan"), True, "0.1", 1e-5, 10**400):
        with pytest.raises(ConfigError, match="negative_slope must be"):
            RegressionConfig(negative_slope=bad)
    with pytest.raises(ConfigError, match="needs hidden layers"):
        RegressionConfig(hidden_sizes=(), negative_slope=0.1)
    learner = tiny_learner(0)
    learner.regression = dataclasses.replace(learner.regression, negative_slope=0.1)
    result = learner.fit(random_demos("Pendulum-v1", 2, seed=100), "Pendulum-v1", degrader=NoiseDegrader(levels=(0.0, 1.0)))
    assert result.reward_net.negative_slope == 0.1
    assert all(isinstance(m[1], th.nn.LeakyReLU) for m in result.reward_net.members)
    reward = LearnedReward.load(result.save(tmp_path / "run"))
    assert reward.negative_slope == 0.1
    env = LearnedRewardWrapper(gym.make("Pendulum-v1"), reward)
    env.reset(seed=0)
    obs, r, *_ = env.step(np.zeros(1, np.float32))
    _assert_close([r], reward.predict(None, None, obs[None]))
