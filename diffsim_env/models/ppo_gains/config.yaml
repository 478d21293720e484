name: ppo_gains
algo: PPO
env_id: DiffDriveGains-v0
env_kwargs:
  problem: random_tracks
  decision_ticks: 10
  reward_scale: 100.0
num_envs: 16
seed: 0
total_timesteps: 400000
vecnormalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
hyperparams:
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -1.0
checkpoint_every: 80000
torch_threads: 1
trained:
  timesteps: 401408
  wall_seconds: 44.0
  command: python -m train.train train/configs/ppo_gains.yaml --out train/models/ppo_gains
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
