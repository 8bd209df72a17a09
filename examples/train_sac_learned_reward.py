"""Train SB3 SAC on a learned reward (one Gymnasium env), then score it on the true reward.

    s3rr-gym fit demos.npz HalfCheetah-v4 --degrader weight_sparsity -o runs/cheetah
    python examples/train_sac_learned_reward.py --reward runs/cheetah            # 100k steps
    python examples/train_sac_learned_reward.py --reward runs/cheetah --tiny     # smoke run

``LearnedRewardWrapper`` replaces the env's reward by the learned one (r(s') of the
observation ``step`` returns) and keeps the env's own reward in
``info["original_reward"]``: SAC learns from the first, we report the second.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from _common import load, parse, parser
from stable_baselines3 import SAC

from s3rr_gym import LearnedRewardWrapper


def main(argv=None) -> int:
    args = parse(parser(__doc__.splitlines()[0]), argv)
    reward, env_id = load(args)
    timesteps = args.timesteps or (64 if args.tiny else 100_000)
    kwargs = dict(learning_starts=32, batch_size=16, policy_kwargs=dict(net_arch=[16])) if args.tiny else {}

    # normalize=True divides the learned reward by its running std: its scale is arbitrary
    env = LearnedRewardWrapper(gym.make(env_id), reward, normalize=True)
    model = SAC("MlpPolicy", env, seed=args.seed, verbose=0, **kwargs)
    model.learn(timesteps)

    # Evaluate: the same wrapper, frozen statistics, summing the true reward it keeps.
    eval_env = LearnedRewardWrapper(gym.make(env_id), reward, normalize=True, update_stats=False)
    returns = []
    for episode in range(1 if args.tiny else 5):
        obs, _ = eval_env.reset(seed=args.seed + 1000 + episode)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _learned, terminated, truncated, info = eval_env.step(action)
            total += info["original_reward"]
            done = terminated or truncated
        returns.append(total)
    print(f"SAC, {timesteps} steps on the learned reward of {args.reward}: "
          f"true return {np.mean(returns):.1f} over {len(returns)} episode(s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
