name: ppo_wheels
algo: PPO
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks
  residual: false
  decision_ticks: 2
  reward_scale: 10.0
  baseline_reward: true
num_envs: 16
seed: 0
total_timesteps: 10000000
eval_every: 500000
eval_episodes: 200
vecnormalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
hyperparams:
  n_steps: 512
  batch_size: 2048
  n_epochs: 10
  learning_rate: lin_0.0003
  target_kl: 0.02
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  policy_kwargs:
    net_arch:
    - 128
    - 128
    log_std_init: -1.0
checkpoint_every: 2000000
torch_threads: 1
eval_seed: 3000000000
keep_best: true
zero_init_action: false
trained:
  timesteps: 10002432
  wall_seconds: 653.9
  model_from_step: 9000016
  validation_cost: 0.002126689086393874
  validation_baselines:
    random_tracks gains: 0.0026386188978434243
    random_tracks_tuned gains: 0.00021645156495835746
  command: python -m train.train train/configs/ppo_wheels.yaml --out /tmp/final/ppo_wheels
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
