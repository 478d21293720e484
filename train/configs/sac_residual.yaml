# Residual wheel commands with SAC on the tuned controller (corrections up to 0.03
# max_wheel_speed) every 5 ticks, starting from action 0 (zero_init_action) with a small
# entropy target and layer-normalized critics; the critics learn alone for the first 30k
# steps (actor_warmup_steps).
name: sac_residual
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs: {problem: random_tracks_tuned, residual: true, residual_scale: 0.03, decision_ticks: 5,
  reward_scale: 10000.0, baseline_reward: true, action_penalty: 0.0,
  lookahead: [2, 5, 10, 20, 35, 50]}
num_envs: 4
seed: 0
total_timesteps: 1000000
eval_every: 25000
eval_episodes: 200
vecnormalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
hyperparams:
  learning_rate: 0.0003
  buffer_size: 200000
  batch_size: 512
  learning_starts: 10000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.95
  tau: 0.005
  ent_coef: auto_0.001
  target_entropy: -6.0
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -3.0  # as run; SB3's SAC uses it with gSDE only
    use_sde: false
  n_steps: 3
zero_init_action: true
actor_warmup_steps: 30000
max_minutes: 19.5
checkpoint_every: 100000
critic_layer_norm: true
