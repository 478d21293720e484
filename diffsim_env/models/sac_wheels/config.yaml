name: sac_wheels_n3f_s3
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks
  residual: false
  decision_ticks: 2
  reward_scale: 100.0
  baseline_reward: true
num_envs: 4
seed: 3
total_timesteps: 1000000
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
  n_steps: 3
  policy_kwargs:
    net_arch:
    - 128
    - 128
    optimizer_kwargs:
      fused: true
    use_sde: false
max_minutes: 19.5
checkpoint_every: 100000
torch_threads: 1
eval_seed: 3000000000
keep_best: true
zero_init_action: false
actor_warmup_steps: 0
actor_lr_scale: 1.0
trained:
  timesteps: 540868
  wall_seconds: 1170.9
  model_from_step: 540868
  validation_cost: 0.0031092729925741858
  validation_baselines:
    random_tracks gains: 0.0026386188978434243
    random_tracks_tuned gains: 0.00021645156495835746
  command: python -m train.train /tmp/sac_wheels_n3f_s3.yaml --out /tmp/final/sac_wheels_n3f_s3
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
  config_in_repo: 'train/configs/sac_wheels.yaml: the settings above under the name
    sac_wheels'
  elapsed_wall: 19 min 35 s for the whole command (max_minutes 19.5 stopped it at
    540868 of 1M steps)
  selection: 'the best of four 19.5-minute runs by validation cost: seeds 0 (fused
    Adam off), 1, 2, 3 ended at 0.00326, 0.00343, 0.00606, 0.00311; within the run,
    the last point, the best'
