name: sac_residual
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks
  residual: true
  decision_ticks: 5
  reward_scale: 100.0
  action_penalty: 0.01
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
  ent_coef: auto_0.001
  target_entropy: -6.0
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -3.0
    use_sde: false
checkpoint_every: 20000
torch_threads: 1
trained:
  timesteps: 100000
  wall_seconds: 155.2
  command: python -m train.train train/configs/sac_residual.yaml --out train/models/sac_residual
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
