# rl-zoo hyperparameters that train on a learned reward through rl-zoo's `env_wrapper`.
#
#   s3rr-gym fit demos.npz HalfCheetah-v5 --degrader weight_sparsity -o runs/cheetah
#   python -m rl_zoo3.train --algo sac --env HalfCheetah-v5 -conf examples/rl_zoo_hyperparams.yml
#
# HalfCheetah-v5 needs gymnasium >= 1.0 (rl-zoo3 >= 2.4: today's stack, docs/install.md);
# on gymnasium 0.29 use the HalfCheetah-v4 entry. The reward must be learned on the same id.
#
# rl-zoo builds each env, puts its Monitor on it (so its logged episode returns are the
# TRUE returns) and then calls s3rr_gym.wrappers.rl_zoo_wrapper(env, reward_path=...),
# which swaps the reward the agent learns from for the learned one.
# Without rl-zoo installed, examples/rl_zoo_env_wrapper.py reads this file the same way.

HalfCheetah-v5:
  # rl-zoo's SAC settings for MuJoCo
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_starts: 10000
  env_wrapper:
    - s3rr_gym.wrappers.rl_zoo_wrapper:
        reward_path: runs/cheetah
        normalize: true

HalfCheetah-v4:
  # rl-zoo's SAC settings for MuJoCo
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_starts: 10000
  env_wrapper:
    - s3rr_gym.wrappers.rl_zoo_wrapper:
        reward_path: runs/cheetah
        normalize: true

Pendulum-v1:
  # rl-zoo's SAC settings for Pendulum
  n_timesteps: 20000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  env_wrapper:
    - s3rr_gym.wrappers.rl_zoo_wrapper:
        reward_path: runs/pendulum
        normalize: true
