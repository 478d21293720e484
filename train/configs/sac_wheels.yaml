# Plain wheel commands with SAC, every 2 ticks, with 3-step returns and layer-normalized
# critics (critic_layer_norm).
name: sac_wheels
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs: {problem: random_tracks, residual: false, decision_ticks: 2, reward_scale: 100.0,
  baseline_reward: true}
num_envs: 4
seed: 3
total_timesteps: 1000000
eval_every: 25000
eval_episodes: 200
vecnormalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
hyperparams:
  learning_rate: 0.0003
  buffer_size: 200000
  batch_size: 512
  learning_starts: 2000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.98
  tau: 0.005
  n_steps: 3
  policy_kwargs:
    net_arch: [128, 128]
    optimizer_kwargs: {fused: true}
max_minutes: 19.5
checkpoint_every: 100000
critic_layer_norm: true
