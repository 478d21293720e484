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
vecnormalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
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
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -2.0
checkpoint_every: 1200000
torch_threads: 1
eval_seed: 3000000000
keep_best: true
zero_init_action: false
trained:
  timesteps: 6004736
  wall_seconds: 389.9
  model_from_step: 2250016
  validation_cost: 0.00017931711552065076
  validation_baselines:
    random_tracks_tuned gains: 0.00021645156495835746
    random_tracks gains: 0.0026386188978434243
  command: python -m train.train train/configs/ppo_gains.yaml --out /tmp/final/ppo_gains
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
