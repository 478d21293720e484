name: ppo_wheels
algo: PPO
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks
  residual: false
  decision_ticks: 5
  reward_scale: 10.0
num_envs: 16
seed: 0
total_timesteps: 1000000
vecnormalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
hyperparams:
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  policy_kwargs:
    net_arch:
    - 128
    - 128
    log_std_init: -1.0
checkpoint_every: 200000
torch_threads: 1
trained:
  timesteps: 1003520
  wall_seconds: 94.1
  command: python -m train.train train/configs/ppo_wheels.yaml --out train/models/ppo_wheels
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
