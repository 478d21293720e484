# Plain wheel commands with SAC.
name: sac_wheels
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks
  residual: false
  decision_ticks: 5
  reward_scale: 10.0
num_envs: 4
seed: 0
total_timesteps: 100000
vecnormalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
hyperparams:
  learning_rate: 0.0003
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.99
  tau: 0.005
  policy_kwargs: {net_arch: [128, 128]}
