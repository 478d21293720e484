name: ppo_residual_dt2
algo: PPO
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks_tuned
  residual: true
  residual_scale: 0.25
  decision_ticks: 2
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
total_timesteps: 15000000
eval_every: 1000000
eval_episodes: 200
vecnormalize:
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
hyperparams:
  n_steps: 2048
  batch_size: 8192
  n_epochs: 10
  learning_rate: lin_0.0003
  target_kl: 0.02
  gamma: 0.996
  gae_lambda: 0.98
  clip_range: 0.2
  policy_kwargs:
    net_arch:
    - 128
    - 128
    log_std_init: -2.5
max_minutes: 19.5
checkpoint_every: 3000000
torch_threads: 1
eval_seed: 3000000000
keep_best: true
zero_init_action: false
actor_warmup_steps: 0
actor_lr_scale: 1.0
trained:
  timesteps: 15007744
  wall_seconds: 1121.0
  model_from_step: 14000016
  validation_cost: 0.00019026369225104555
  validation_baselines:
    random_tracks_tuned gains: 0.00021645156495835746
    random_tracks gains: 0.0026386188978434243
  command: python -m train.train /tmp/ppo_residual_dt2.yaml --out /tmp/final/ppo_residual_dt2
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
  config_in_repo: 'train/configs/ppo_residual.yaml: the settings above under the name
    ppo_residual'
  elapsed_wall: 18 min 46 s for the whole command (training 1121 s with the learning
    curve's evaluations)
