# Residual wheel commands: PPO adds to the tuned controller's wheel commands every 5 ticks
# (corrections up to 0.25 max_wheel_speed), with six reference points ahead in the observation.
name: ppo_residual
algo: PPO
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks_tuned
  residual: true
  residual_scale: 0.25
  decision_ticks: 5
  reward_scale: 100.0
  baseline_reward: true
  action_penalty: 0.0
  lookahead: [2, 5, 10, 20, 35, 50]
num_envs: 16
seed: 0
total_timesteps: 8000000
eval_every: 500000
eval_episodes: 200
vecnormalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
hyperparams:
  n_steps: 1024
  batch_size: 4096
  n_epochs: 10
  learning_rate: lin_0.0003
  target_kl: 0.02
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -2.5
max_minutes: 19.5
