# Gain scheduling: PPO sets the seven controller gains every 10 ticks on random tracks.
name: ppo_gains
algo: PPO
env_id: DiffDriveGains-v0
env_kwargs:
  problem: random_tracks_tuned
  decision_ticks: 10
  reward_scale: 100.0
  baseline_reward: true
num_envs: 16
seed: 0
total_timesteps: 6000000
eval_every: 250000
eval_episodes: 200
vecnormalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
hyperparams:
  n_steps: 512
  batch_size: 1024
  n_epochs: 10
  learning_rate: lin_0.0003
  target_kl: 0.02
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: {net_arch: [64, 64], log_std_init: -2.0}
