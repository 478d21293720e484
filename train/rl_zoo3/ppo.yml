# rl-zoo3 hyperparameters for the two diffsim environments: those of the shipped models
# ppo_gains and ppo_residual (train/configs/ppo_gains.yaml, ppo_residual.yaml; a test keeps
# the two in step), in rl-zoo3's format. rl-zoo3 makes the environments itself (one
# gymnasium.make per sub-environment in a DummyVecEnv, or SubprocVecEnv with --vec-env
# subproc) with VecNormalize as below.
#
#   python -m rl_zoo3.train --algo ppo --gym-packages diffsim_env --env DiffDriveGains-v0 \
#       --conf-file train/rl_zoo3/ppo.yml -f logs --seed 0 --device cpu
#   python -m rl_zoo3.enjoy --algo ppo --gym-packages diffsim_env --env DiffDriveGains-v0 \
#       -f logs --exp-id 0 --no-render --deterministic -n 5000
#
# rl-zoo3 wants the bare id with --gym-packages (it refuses "diffsim_env:DiffDriveGains-v0").

# Gain scheduling (train/configs/ppo_gains.yaml).
DiffDriveGains-v0:
  n_envs: 16
  n_timesteps: !!float 6e6
  policy: MlpPolicy
  env_kwargs:
    problem: random_tracks_tuned
    decision_ticks: 10
    reward_scale: 100.0
    baseline_reward: true
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  n_steps: 512
  batch_size: 1024
  n_epochs: 10
  learning_rate: lin_3e-4
  target_kl: 0.02
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-2.0)"

# Residual wheel commands (train/configs/ppo_residual.yaml).
DiffDriveWheels-v0:
  n_envs: 16
  n_timesteps: !!float 15e6
  policy: MlpPolicy
  env_kwargs:
    problem: random_tracks_tuned
    residual: true
    residual_scale: 0.25
    decision_ticks: 2
    reward_scale: 100.0
    baseline_reward: true
    action_penalty: 0.0
    lookahead: [2, 5, 10, 20, 35, 50]
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  n_steps: 2048
  batch_size: 8192
  n_epochs: 10
  learning_rate: lin_3e-4
  target_kl: 0.02
  gamma: 0.996
  gae_lambda: 0.98
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-2.5)"
