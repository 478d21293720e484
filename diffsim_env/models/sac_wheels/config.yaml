name: sac_wheels
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks
  residual: false
  decision_ticks: 2
  reward_scale: 100.0
  baseline_reward: true
num_envs: 4
seed: 0
total_timesteps: 600000
eval_every: 25000
eval_episodes: 200
vecnormalize:
  norm_obs: true
  norm_reward: false
  clip_obs: 10.0
hyperparams:
  learning_rate: 0.0003
  buffer_size: 200000
  batch_size: 512
  learning_starts: 2000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.98
  tau: 0.005
  policy_kwargs:
    net_arch:
    - 128
    - 128
    use_sde: false
checkpoint_every: 120000
torch_threads: 1
eval_seed: 3000000000
keep_best: true
zero_init_action: false
trained:
  timesteps: 600000
  wall_seconds: 1392.7
  model_from_step: 480000
  validation_cost: 0.010672841465100417
  validation_baselines:
    random_tracks gains: 0.0026386188978434243
    random_tracks_tuned gains: 0.00021645156495835746
  command: python -m train.train train/configs/sac_wheels.yaml --out /tmp/final/sac_wheels
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
  selection: checkpoints/model_480000_steps.zip, the last checkpoint within the 20-minute
    budget (about 1110 s; the whole run took 1393 s because it shared the 2 cores
    with two other processes); the best validation point, 0.00543 at 600000 steps,
    came after it
