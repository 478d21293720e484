# Plain wheel commands: PPO drives the wheels itself (no controller) every 2 ticks.
name: ppo_wheels
algo: PPO
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks
  residual: false
  decision_ticks: 2
  reward_scale: 10.0
  baseline_reward: true
num_envs: 16
seed: 0
total_timesteps: 10000000
eval_every: 500000
eval_episodes: 200
vecnormalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
hyperparams:
  n_steps: 512
  batch_size: 2048
  n_epochs: 10
  learning_rate: lin_0.0003
  target_kl: 0.02
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
