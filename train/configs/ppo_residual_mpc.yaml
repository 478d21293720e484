# Residual wheel commands on top of model-predictive control: ppo_residual's settings, with
# random_tracks_mpc (the best MPC, tuned on equal terms) as the controller the actions are added to.
# An MPC tick costs about a hundred geometric ticks, so the 30-minute budget of the MPC issue
# buys far fewer steps than ppo_residual's 15 M.
name: ppo_residual_mpc
algo: PPO
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks_mpc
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
eval_every: 250000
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
max_minutes: 25.0
checkpoint_every: 1000000
