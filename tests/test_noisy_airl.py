"""Noisy-AIRL: the importance weights, the per-env ε-greedy generator envs that keep the
policy's action, the weighted discriminator update, and the noise degrader's option."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import torch.nn.functional as F
from demo_helpers import make_demos
from imitation.util.util import make_vec_env
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from s3rr_gym import AIRLConfig, ConfigError, PPOConfig, RegressionConfig, RolloutConfig, S3RRRewardLearner
from s3rr_gym.degraders import NoiseDegrader
from s3rr_gym.phase1.airl import build_reward_net
from s3rr_gym.phase1.noisy_airl import (
    EPSILON_KEY,
    REPLACED_KEY,
    SSRR_NOISY_EPSILONS,
    NoisyActionVecWrapper,
    NoisyAIRL,
    noisy_importance_weights,
    uniform_density,
)


class EchoEnv(gym.Env):
    """Observation = the action the env executed (so a test can see it); asymmetric box."""

    def __init__(self):
        self.action_space = gym.spaces.Box(np.array([-1.0, 2.0], np.float32), np.array([1.0, 5.0], np.float32))
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.asarray(action, np.float32), 0.0, False, False, {}


def test_weights_equal_the_formula_on_a_hand_computed_case():
    # U = 1 / ((1 - -1) * (5 - 2)) = 1/6 for EchoEnv's box
    assert uniform_density(EchoEnv().action_space) == pytest.approx(1 / 6)
    # pi = 0.5, eps = 0.2, U = 1/6:  0.5 / (0.2/6 + 0.8*0.5) = 0.5 / (13/30) = 15/13
    # pi = 0.5, eps = 0:             1 (expert rows and eps = 0 envs are unweighted)
    # pi = 2.0, eps = 0.25, U = 1/6: 2 / (0.25/6 + 0.75*2) = 2 / (1/24 + 3/2) = 48/37
    # pi = 0.01, eps = 0.5, U = 1/6: 0.01 / (1/12 + 0.005) = 0.12 / 1.06
    logp = th.log(th.tensor([0.5, 0.5, 2.0, 0.01], dtype=th.float64))
    eps = th.tensor([0.2, 0.0, 0.25, 0.5], dtype=th.float64)
    w = noisy_importance_weights(logp, eps, 1 / 6)
    assert w.numpy() == pytest.approx([15 / 13, 1.0, 48 / 37, 0.12 / 1.06], rel=1e-9)
    # SSRR's box [-1, 1]^6: U = 0.5^6
    assert uniform_density(gym.spaces.Box(-1.0, 1.0, (6,))) == pytest.approx(0.5 ** 6)


def test_uniform_density_needs_a_bounded_box():
    with pytest.raises(ConfigError, match="bounded Box"):
        uniform_density(gym.spaces.Box(-np.inf, np.inf, (2,)))


def test_each_env_replaces_actions_with_its_own_epsilon_and_keeps_the_policy_action():
    venv = DummyVecEnv([EchoEnv, EchoEnv])
    wrapper = NoisyActionVecWrapper(venv, (0.0, 0.9), seed=0, capacity=1000)
    wrapper.reset()
    policy_action = np.array([[0.5, 3.0], [0.5, 3.0]], np.float32)
    replaced = []
    for _ in range(200):
        wrapper.step_async(policy_action.copy())
        obs, _, _, infos = wrapper.step_wait()
        assert np.array_equal(obs[0], policy_action[0])  # eps = 0: always the policy's action
        replaced.append(infos[1][REPLACED_KEY])
        if infos[1][REPLACED_KEY]:
            assert not np.array_equal(obs[1], policy_action[1])
            assert np.all(obs[1] >= [-1.0, 2.0]) and np.all(obs[1] <= [1.0, 5.0])  # from the box
        else:
            assert np.array_equal(obs[1], policy_action[1])
        assert (infos[0][EPSILON_KEY], infos[1][EPSILON_KEY]) == (0.0, 0.9)
    assert 0.8 < np.mean(replaced) < 0.97  # 200 coins with p = 0.9
    batch = wrapper.sample(64)
    # what the discriminator sees is the policy's action, with its env's epsilon
    assert np.all(batch["acts"] == policy_action[0])
    assert set(np.unique(batch["epsilon"])) <= {0.0, 0.9}
    assert wrapper.size() == 400


def test_one_epsilon_per_env_is_required():
    with pytest.raises(ConfigError, match="one epsilon per generator env"):
        NoisyActionVecWrapper(DummyVecEnv([EchoEnv] * 3), (0.0, 0.1), seed=0)
    with pytest.raises(ConfigError):
        NoisyActionVecWrapper(DummyVecEnv([EchoEnv]), (1.0,), seed=0)


def _demos(n: int, length: int):
    return make_demos([length] * n)


def test_discriminator_step_weights_the_generator_term():
    """One SGD step of NoisyAIRL's discriminator equals the gradient of SSRR's loss
    mean[-log D(expert)] + mean[-w log(1 - D(gen))] computed by hand, and differs from
    the unweighted step."""
    th.manual_seed(0)
    venv = make_vec_env("Pendulum-v1", n_envs=2, rng=np.random.default_rng(0))
    gen = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, seed=0, policy_kwargs=dict(net_arch=[8]))
    config = AIRLConfig(reward_hid_sizes=(8,), potential_hid_sizes=(8,))
    reward_net = build_reward_net(venv.observation_space, venv.action_space, config)
    demos = _demos(2, 10)
    trainer = NoisyAIRL(
        noise_epsilons=(0.0, 0.5), venv=venv, demonstrations=demos, demo_batch_size=8, gen_algo=gen,
        reward_net=reward_net, disc_opt_cls=th.optim.SGD, disc_opt_kwargs={"lr": 1.0},
        allow_variable_horizon=True,
    )
    rng = np.random.default_rng(1)
    d = demos[0]
    expert = {"obs": d.obs[:8], "acts": d.acts[:8], "next_obs": d.obs[1:9], "dones": np.zeros(8, bool)}
    gen_samples = {
        "obs": rng.normal(size=(8, 3)).astype(np.float32),
        "acts": rng.uniform(-2, 2, size=(8, 1)).astype(np.float32),
        "next_obs": rng.normal(size=(8, 3)).astype(np.float32),
        "dones": np.zeros(8, bool),
        "epsilon": np.array([0.0, 0.5] * 4),
    }
    # by hand, on a copy
    net = copy.deepcopy(trainer.reward_train)
    obs = np.concatenate([expert["obs"], gen_samples["obs"]])
    acts = np.concatenate([expert["acts"], gen_samples["acts"]])
    nxt = np.concatenate([expert["next_obs"], gen_samples["next_obs"]])
    dones = np.zeros(16, bool)
    with th.no_grad():
        _, logp, _ = trainer.policy.evaluate_actions(th.as_tensor(obs), th.as_tensor(acts))
    pi, eps, U = th.exp(logp.double()), th.tensor(np.concatenate([np.zeros(8), gen_samples["epsilon"]])), 0.25
    w = pi / (eps * U + (1 - eps) * pi)  # Pendulum's box [-2, 2]: U = 1/4
    assert not th.allclose(w[8:], th.ones(8, dtype=th.float64))  # the weights matter here
    logits = net(*net.preprocess(obs, acts, nxt, dones)) - logp
    loss = th.cat([F.softplus(-logits[:8]), w[8:].float() * F.softplus(logits[8:])]).mean()
    loss.backward()
    expected = {k: p.detach() - p.grad for k, p in net.named_parameters()}
    unweighted = copy.deepcopy(trainer.reward_train)
    plain = th.cat([F.softplus(-(unweighted(*unweighted.preprocess(obs, acts, nxt, dones)) - logp)[:8]),
                    F.softplus((unweighted(*unweighted.preprocess(obs, acts, nxt, dones)) - logp)[8:])]).mean()
    plain.backward()
    not_expected = {k: p.detach() - p.grad for k, p in unweighted.named_parameters()}

    stats = trainer.train_disc(expert_samples=expert, gen_samples=gen_samples)
    got = dict(trainer.reward_train.named_parameters())
    for k, v in expected.items():
        assert th.allclose(got[k].detach(), v, atol=1e-6), k
    assert any(not th.allclose(got[k].detach(), v, atol=1e-6) for k, v in not_expected.items())
    assert stats["noisy_weight_mean"] == pytest.approx(float(w[8:].mean()), rel=1e-5)


def test_noise_degrader_with_noisy_airl_fits_end_to_end():
    airl = AIRLConfig(
        total_timesteps=320, n_envs=2, demo_batch_size=32, n_disc_updates_per_round=1,
        ppo=PPOConfig(n_steps=16, batch_size=32, n_epochs=1, net_arch=(8,)),
        reward_hid_sizes=(8,), potential_hid_sizes=(8,),
    )
    learner = S3RRRewardLearner(
        seed=0, progress=False, airl=airl, rollout=RolloutConfig(rollouts_per_level=1, max_episode_steps=20),
        regression=RegressionConfig(hidden_sizes=(8,), ensemble_size=1, iterations=5, n_snippets=40,
                                    snippet_min_length=5, snippet_max_length=20),
    )
    deg = NoiseDegrader(levels=(0.0, 0.5, 1.0), noisy_airl=True)
    result = learner.fit(_demos(2, 20), "Pendulum-v1", degrader=deg)
    shared = result.diagnostics["shared_airl"]
    assert shared["noisy_airl"] is True
    assert shared["n_envs"] == len(SSRR_NOISY_EPSILONS) == 10  # made to match, whatever airl.n_envs says
    assert shared["timesteps"] == 320  # 2 rounds of 16 steps x 10 envs
    assert result.dataset.levels == (0.0, 0.5, 1.0)
    assert result.diagnostics["degrader_config"]["noisy_epsilons"] == list(SSRR_NOISY_EPSILONS)
    with pytest.raises(ConfigError):
        NoiseDegrader(noisy_airl=True, noisy_epsilons=(0.0, 1.5))
