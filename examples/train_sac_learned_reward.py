"""Train SB3 SAC on a learned reward (one Gymnasium env), then score it on the true reward.

    s3rr-gym fit demos.npz HalfCheetah-v5 --degrader weight_sparsity -o runs/cheetah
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
from s3rr_gym.agents import evaluate_agent


def main(argv=None) -> int:
    args = parse(parser(__doc__.splitlines()[0]), argv)
    reward, env_id, env_kwargs = load(args)
    timesteps = args.timesteps or (64 if args.tiny else 100_000)
    kwargs = dict(learning_starts=32, batch_size=16, policy_kwargs=dict(net_arch=[16])) if args.tiny else {}

    # normalize=True divides the learned reward by its running std: its scale is arbitrary
    env = LearnedRewardWrapper(gym.make(env_id, **env_kwargs), reward, normalize=True)
    model = SAC("MlpPolicy", env, seed=args.seed, verbose=0, **kwargs)
    model.learn(timesteps)

    # Evaluate on the true reward: the wrapper keeps it in info["original_reward"], and
    # s3rr_gym.agents.evaluate_agent sums it (and the learned reward) episode by episode.
    evaluation = evaluate_agent(model, env_id, n_episodes=1 if args.tiny else 5, seed=args.seed + 1000,
                                env_kwargs=env_kwargs, reward=reward)
    returns = [e["true_return"] for e in evaluation["episodes"]]
    print(f"SAC, {timesteps} steps on the learned reward of {args.reward}: "
          f"true return {np.mean(returns):.1f} over {len(returns)} episode(s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
