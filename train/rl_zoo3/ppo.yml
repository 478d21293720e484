# rl-zoo3 hyperparameters for the two diffsim environments: those of the shipped models
# train/models/ppo_gains and train/models/ppo_residual (train/configs/*.yaml), in rl-zoo3's
# format. rl-zoo3 makes the environments itself (one gymnasium.make per sub-environment in a
# DummyVecEnv, or SubprocVecEnv with --vec-env subproc) with VecNormalize as below.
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
  n_timesteps: !!float 4e5
  policy: MlpPolicy
  env_kwargs:
    problem: random_tracks
    decision_ticks: 10
    reward_scale: 100.0
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1.0)"

# Residual wheel commands (train/configs/ppo_residual.yaml).
DiffDriveWheels-v0:
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  env_kwargs:
    problem: random_tracks
    residual: true
    decision_ticks: 5
    reward_scale: 100.0
    action_penalty: 0.01
  normalize: "{'norm_obs': True, 'norm_reward': True, 'clip_obs': 10.0}"
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-2.5)"
