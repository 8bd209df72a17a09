"""Train SB3 PPO on a learned reward in a VecEnv (with VecNormalize), score it on the true reward.

    python examples/train_ppo_vecenv.py --reward runs/cheetah           # 200k steps, 4 envs
    python examples/train_ppo_vecenv.py --reward runs/cheetah --tiny    # smoke run

``LearnedRewardVecWrapper`` computes the learned reward for all envs in one batched
call. Order matters: the reward must see raw observations, so it wraps the envs first
and ``VecNormalize`` goes outside it. SB3's ``Monitor`` (added by ``make_vec_env``) sits
innermost and records the env's *true* episode returns, so ``evaluate_policy`` reports
the true return while PPO learns from the learned one.
"""

from __future__ import annotations

from _common import load, parse, parser
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecNormalize

from s3rr_gym import LearnedRewardVecWrapper


def main(argv=None) -> int:
    args = parse(parser(__doc__.splitlines()[0]), argv)
    reward, env_id, env_kwargs = load(args)
    n_envs = 2 if args.tiny else 4
    timesteps = args.timesteps or (128 if args.tiny else 200_000)
    tiny = dict(n_steps=64, batch_size=64, n_epochs=1, policy_kwargs=dict(net_arch=[16]))
    kwargs = tiny if args.tiny else {}

    venv = VecNormalize(LearnedRewardVecWrapper(make_vec_env(env_id, n_envs=n_envs, seed=args.seed, env_kwargs=env_kwargs), reward))
    model = PPO("MlpPolicy", venv, seed=args.seed, verbose=0, **kwargs)
    model.learn(timesteps)

    # Evaluation envs share the training observation statistics and leave rewards alone.
    eval_base = make_vec_env(env_id, n_envs=1, seed=args.seed + 1000, env_kwargs=env_kwargs)
    eval_venv = VecNormalize(LearnedRewardVecWrapper(eval_base, reward), training=False, norm_reward=False)
    eval_venv.obs_rms = venv.obs_rms
    mean, std = evaluate_policy(model, eval_venv, n_eval_episodes=1 if args.tiny else 5, deterministic=True)
    print(f"PPO ({n_envs} envs), {timesteps} steps on the learned reward of {args.reward}: "
          f"true return {mean:.1f} ± {std:.1f} (Monitor's episode returns)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
