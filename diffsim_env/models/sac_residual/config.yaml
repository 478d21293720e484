name: sac_residual_c
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks_tuned
  residual: true
  residual_scale: 0.1
  decision_ticks: 5
  reward_scale: 10000.0
  baseline_reward: true
  action_penalty: 0.0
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
  learning_starts: 10000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.95
  tau: 0.005
  ent_coef: auto_0.001
  target_entropy: -6.0
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -3.0
    use_sde: false
  n_steps: 3
zero_init_action: true
checkpoint_every: 120000
torch_threads: 1
eval_seed: 3000000000
keep_best: true
trained:
  timesteps: 600000
  wall_seconds: 1036.1
  model_from_step: 600000
  validation_cost: 0.00022004862
  validation_baselines:
    random_tracks_tuned gains: 0.00021645156495835746
    random_tracks gains: 0.0026386188978434243
  command: python -m train.train /tmp/sr_c.yaml --out /tmp/final/sac_residual_c --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
  selection: 'the last point (checkpoints/model_600000_steps.zip): the best validation
    point was step 4, the zero-initialized policy, which is exactly the tuned controller
    and not a learned policy'
  config_in_repo: 'train/configs/sac_residual.yaml: the settings above under the name
    sac_residual; keep_best off, max_minutes 19.5'
