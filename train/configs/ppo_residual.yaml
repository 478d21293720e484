# Residual wheel commands: PPO adds to the tuned controller's wheel commands every 2 ticks
# (corrections up to 0.25 max_wheel_speed), with six reference points ahead in the observation.
# gamma and gae_lambda are those of 5-tick decisions (0.99, 0.95) per 2 ticks: the same horizon
# in time.
name: ppo_residual
algo: PPO
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks_tuned
  residual: true
  residual_scale: 0.25
  decision_ticks: 2
  reward_scale: 100.0
  baseline_reward: true
  action_penalty: 0.0
  lookahead: [2, 5, 10, 20, 35, 50]
num_envs: 16
seed: 0
total_timesteps: 15000000
eval_every: 1000000
eval_episodes: 200
vecnormalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
hyperparams:
  n_steps: 2048
  batch_size: 8192
  n_epochs: 10
  learning_rate: lin_0.0003
  target_kl: 0.02
  gamma: 0.996
  gae_lambda: 0.98
  clip_range: 0.2
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -2.5
max_minutes: 19.5
checkpoint_every: 3000000
