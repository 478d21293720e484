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
  lookahead:
  - 2
  - 5
  - 10
  - 20
  - 35
  - 50
num_envs: 16
seed: 0
total_timesteps: 15000000
eval_every: 250000
eval_episodes: 200
vecnormalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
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
    net_arch:
    - 128
    - 128
    log_std_init: -2.5
max_minutes: 25.0
checkpoint_every: 1000000
torch_threads: 1
eval_seed: 3000000000
keep_best: true
zero_init_action: false
actor_warmup_steps: 0
actor_lr_scale: 1.0
critic_layer_norm: false
trained:
  timesteps: 5731216
  wall_seconds: 1510.7
  model_from_step: 5000016
  validation_cost: 0.00016880730903215293
  validation_baselines:
    random_tracks_mpc mpc: 0.00019544476525621833
    random_tracks gains: 0.0026386188978434243
    random_tracks_tuned gains: 0.00021645156495835746
  command: diffsim train train/configs/ppo_residual_mpc.yaml --out runs/ppo_residual_mpc
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.16.0+cu132
    python: 3.11.7
