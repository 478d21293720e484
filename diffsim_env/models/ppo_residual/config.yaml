name: ppo_residual_big2
algo: PPO
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks_tuned
  residual: true
  residual_scale: 0.25
  decision_ticks: 5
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
total_timesteps: 8000000
eval_every: 500000
eval_episodes: 200
vecnormalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
hyperparams:
  n_steps: 1024
  batch_size: 4096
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
    log_std_init: -2.5
max_minutes: 19.5
checkpoint_every: 1600000
torch_threads: 1
eval_seed: 3000000000
keep_best: true
zero_init_action: false
trained:
  timesteps: 8011776
  wall_seconds: 585.0
  model_from_step: 7500016
  validation_cost: 0.00019488410026525304
  validation_baselines:
    random_tracks_tuned gains: 0.00021645156495835746
    random_tracks gains: 0.0026386188978434243
  command: python -m train.train /tmp/pr_big2.yaml --out /tmp/final/ppo_residual_big2
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
  config_in_repo: 'train/configs/ppo_residual.yaml: the settings above under the name
    ppo_residual; max_minutes 19.5'
