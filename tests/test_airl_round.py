"""The fast AIRL round: batched reward labelling equals imitation's per-step wrapper,
the relabelled PPO buffer holds those rewards, and a short run is deterministic."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from demo_helpers import make_demos
from imitation.data.wrappers import RolloutInfoWrapper
from imitation.rewards.reward_wrapper import RewardVecEnvWrapper
from imitation.util import networks
from imitation.util.util import make_vec_env

from s3rr_gym.config import AIRLConfig, PPOConfig
from s3rr_gym.errors import ConfigError
from s3rr_gym.phase1.airl import build_reward_net, train_airl
from s3rr_gym.phase1.airl_round import FastAIRL, fast_trainer_cls, label_rollout_rewards, progressive_normalize
from s3rr_gym.phase1.vec_env import LeanVecEnv, RolloutRecorder

ENV = "HalfCheetah-v4"


def _venv(seed: int, n_envs: int = 3, max_steps: int = 7):
    return make_vec_env(
        ENV, rng=np.random.default_rng(seed), n_envs=n_envs, max_episode_steps=max_steps,
        post_wrappers=[lambda env, _: RolloutInfoWrapper(env)],
    )


def _discriminator(venv, normalize: bool):
    """A real AIRL reward net with non-trivial weights and primed running statistics."""
    config = AIRLConfig(total_timesteps=8192, normalize_reward=normalize)
    net = build_reward_net(venv.observation_space, venv.action_space, config)
    gen = th.Generator().manual_seed(1)
    with th.no_grad():
        for p in net.parameters():
            p.add_(0.5 * th.randn(p.shape, generator=gen))
    rng = np.random.default_rng(2)
    obs = rng.normal(size=(11,) + venv.observation_space.shape).astype(np.float32)
    acts = rng.uniform(-1, 1, size=(11,) + venv.action_space.shape).astype(np.float32)
    dones = np.zeros(11, bool)
    with networks.training(net):  # input normalisation: non-identity statistics
        net(*net.preprocess(obs, acts, obs[::-1].copy(), dones))
    net.predict_processed(obs, acts, obs[::-1].copy(), dones)  # output normalisation: count 11
    return net


@pytest.mark.parametrize("normalize", [True, False])
def test_batched_labelling_equals_imitations_per_step_wrapper(normalize):
    steps, n_envs = 20, 3
    probe = _venv(0, n_envs)
    net = _discriminator(probe, normalize)
    probe.close()
    actions = np.random.default_rng(3).uniform(-1, 1, size=(steps, n_envs, 6)).astype(np.float32)

    per_step_net = copy.deepcopy(net)
    wrapped = RewardVecEnvWrapper(_venv(0, n_envs), reward_fn=per_step_net.predict_processed)
    wrapped.reset()
    per_step, dones_seen = [], []
    for t in range(steps):
        _, rew, dones, _ = wrapped.step(actions[t])
        per_step.append(rew)
        dones_seen.append(dones)
    per_step = np.concatenate(per_step)
    assert np.concatenate(dones_seen).sum() >= 2 * n_envs  # episode ends inside the rollout

    batched_net = copy.deepcopy(net)
    recorder = RolloutRecorder(_venv(0, n_envs))
    recorder.reset()  # imitation's wrapper resets once in __init__ and once here
    recorder.reset()
    for t in range(steps):
        _, rew, _, _ = recorder.step(actions[t])
        assert not rew.any()  # PPO sees no env reward before relabelling
    data = {k: v.reshape((steps * n_envs,) + v.shape[2:]) for k, v in recorder.pop().items()}
    batched = label_rollout_rewards(
        batched_net, data["obs"], data["acts"], data["next_obs"], data["dones"], n_envs=n_envs
    )
    assert batched.shape == per_step.shape
    assert np.std(per_step) > 0.1
    np.testing.assert_allclose(batched, per_step, rtol=1e-4, atol=1e-5)
    if normalize:
        a, b = per_step_net.normalize_output_layer, batched_net.normalize_output_layer
        assert int(a.count) == int(b.count) == 11 + steps * n_envs
        np.testing.assert_allclose(b.running_mean.numpy(), a.running_mean.numpy(), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(b.running_var.numpy(), a.running_var.numpy(), rtol=1e-4)


def test_progressive_normalize_matches_sequential_updates():
    raw = np.random.default_rng(0).normal(3.0, 2.0, size=40)
    norm = networks.RunningNorm(1)
    expected = []
    for chunk in raw.reshape(-1, 4):
        x = th.as_tensor(chunk, dtype=th.float32)
        with networks.evaluating(norm):
            expected.append(norm(x).numpy())
        norm.update_stats(x)
    out, (mean, var, count) = progressive_normalize(
        raw, 4, mean=np.zeros(1), var=np.ones(1), count=0, eps=norm.eps
    )
    np.testing.assert_allclose(out, np.concatenate(expected), rtol=1e-4, atol=1e-5)
    assert count == 40
    np.testing.assert_allclose([mean, var], [norm.running_mean.item(), norm.running_var.item()], rtol=1e-4)


def _tiny_config(**changes):
    base = AIRLConfig(
        total_timesteps=256, n_envs=2, demo_batch_size=64, n_disc_updates_per_round=2,
        ppo=PPOConfig(n_steps=64, batch_size=32, n_epochs=1, net_arch=(8, 8)),
        reward_hid_sizes=(8,), potential_hid_sizes=(8,),
    )
    return base.replace(**changes)


def _params(run):
    return [p.detach().clone() for p in run.policy.policy.parameters()] + [
        p.detach().clone() for p in run.reward_net.parameters()
    ]


@pytest.mark.parametrize("order", ["imitation", "algorithm1"])
def test_short_run_is_deterministic_and_learns(order):
    demos = make_demos([60, 70, 80])
    config = _tiny_config(round_order=order)
    runs = [train_airl(demos, "Pendulum-v1", config, seed=5) for _ in range(2)]
    other = train_airl(demos, "Pendulum-v1", config, seed=6)
    a, b, c = (_params(r) for r in (*runs, other))
    assert all(th.equal(x, y) for x, y in zip(a, b))
    assert not all(th.equal(x, y) for x, y in zip(a, c))
    assert runs[0].stats["timesteps"] == 256 and runs[0].stats["rounds"] == 2
    assert set(runs[0].stats["final_disc"]) >= {"disc_loss", "disc_acc"}
    assert np.isfinite(runs[0].reference_reward(demos[0].obs[:5])).all()


@pytest.mark.parametrize("order", ["imitation", "algorithm1"])
def test_ppo_buffer_holds_the_batched_rewards(order):
    """After a round the PPO buffer's rewards are exactly the rollout's learned rewards
    from the discriminator of that moment (in ``algorithm1`` order, the one just
    trained on the rollout); no timeouts inside this rollout, so no bootstrap term."""
    demos = make_demos([60, 70, 80])
    config = _tiny_config(total_timesteps=128, round_order=order)
    holder = {}

    class Spy(FastAIRL):
        def label_rewards(self, obs, acts, next_obs, dones, *, n_envs):
            holder["net"] = copy.deepcopy(self.reward_train)
            holder["disc_updates_before"] = len(self.last_disc_stats)
            return super().label_rewards(obs, acts, next_obs, dones, n_envs=n_envs)

        def finish_rollout(self, rollout_buffer, last_values, dones):
            super().finish_rollout(rollout_buffer, last_values, dones)
            holder["rewards"] = rollout_buffer.rewards.copy()
            holder["trainer"] = self

    train_airl(demos, "Pendulum-v1", config, seed=0, trainer_cls=Spy)
    assert holder["disc_updates_before"] == (2 if order == "algorithm1" else 0)
    roll = holder["trainer"].last_rollout
    assert len(roll["obs"]) == 128 and not roll["dones"].any()
    expected = label_rollout_rewards(holder["net"], roll["obs"], roll["acts"], roll["next_obs"], roll["dones"], n_envs=2)
    np.testing.assert_allclose(holder["rewards"].reshape(-1), expected, rtol=1e-5, atol=1e-6)


def test_bad_round_order_is_refused():
    with pytest.raises(ConfigError, match="round_order"):
        AIRLConfig(round_order="gen_first")
    with pytest.raises(ConfigError, match="fast_round"):
        AIRLConfig(fast_round=1)


def test_fast_trainer_cls_keeps_subclass_overrides():
    from imitation.algorithms.adversarial.airl import AIRL

    from s3rr_gym.phase1.noisy_airl import NoisyAIRL

    assert fast_trainer_cls(AIRL) is FastAIRL
    fast_noisy = fast_trainer_cls(NoisyAIRL)
    assert issubclass(fast_noisy, NoisyAIRL) and issubclass(fast_noisy, FastAIRL)
    assert fast_noisy.train_disc is NoisyAIRL.train_disc
    assert fast_trainer_cls(fast_noisy) is fast_noisy
    with pytest.raises(ConfigError, match="AIRL"):
        fast_trainer_cls(dict)


def test_lean_vec_env_steps_like_dummy_vec_env():
    dummy, lean_src = _venv(4), _venv(4)
    lean = LeanVecEnv(lean_src.envs)
    dummy.seed(11)
    lean.seed(11)
    np.testing.assert_array_equal(dummy.reset(), lean.reset())
    actions = np.random.default_rng(0).uniform(-1, 1, size=(16, 3, 6)).astype(np.float32)
    ends = 0
    for a in actions:
        d_obs, d_rew, d_done, d_info = dummy.step(a)
        l_obs, l_rew, l_done, l_info = lean.step(a)
        np.testing.assert_array_equal(d_obs, l_obs)
        np.testing.assert_array_equal(d_rew, l_rew)
        np.testing.assert_array_equal(d_done, l_done)
        assert d_obs.dtype == l_obs.dtype and d_rew.dtype == l_rew.dtype
        for di, li in zip(d_info, l_info):
            assert di["TimeLimit.truncated"] == li["TimeLimit.truncated"]
            if "terminal_observation" in di:
                ends += 1
                np.testing.assert_array_equal(di["terminal_observation"], li["terminal_observation"])
    assert ends >= 3
    assert lean.get_attr("spec")[0].id == ENV and lean.env_is_wrapped(RolloutInfoWrapper) == [True] * 3
