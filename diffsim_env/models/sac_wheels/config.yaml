name: sac_wheels
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks
  residual: false
  decision_ticks: 5
  reward_scale: 10.0
num_envs: 4
seed: 0
total_timesteps: 100000
vecnormalize:
  norm_obs: true
  norm_reward: false
  clip_obs: 10.0
hyperparams:
  learning_rate: 0.0003
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.99
  tau: 0.005
  policy_kwargs:
    net_arch:
    - 128
    - 128
    use_sde: false
checkpoint_every: 20000
torch_threads: 1
trained:
  timesteps: 100000
  wall_seconds: 193.4
  command: python -m train.train train/configs/sac_wheels.yaml --out train/models/sac_wheels
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
