actor_warmup_steps: 100000
algo: SAC
checkpoint_every: 100000
env_id: DiffDriveWheels-v0
env_kwargs:
  action_penalty: 0.0
  baseline_reward: true
  decision_ticks: 5
  lookahead:
  - 2
  - 5
  - 10
  - 20
  - 35
  - 50
  problem: random_tracks_tuned
  residual: true
  residual_scale: 0.1
  reward_scale: 10000.0
eval_episodes: 200
eval_every: 25000
hyperparams:
  batch_size: 512
  buffer_size: 200000
  ent_coef: auto_0.001
  gamma: 0.95
  gradient_steps: 1
  learning_rate: 0.0003
  learning_starts: 10000
  n_steps: 3
  policy_kwargs:
    log_std_init: -3.0
    net_arch:
    - 64
    - 64
    use_sde: false
  target_entropy: -6.0
  tau: 0.005
  train_freq: 1
keep_best: true
max_minutes: 19.5
name: sac_residual_w1
num_envs: 4
seed: 0
total_timesteps: 1000000
vecnormalize:
  clip_obs: 10.0
  norm_obs: true
  norm_reward: false
zero_init_action: true
torch_threads: 1
eval_seed: 3000000000
trained:
  timesteps: 693544
  wall_seconds: 1170.5
  model_from_step: 693544
  validation_cost: 0.00021601532935887826
  validation_baselines:
    random_tracks_tuned gains: 0.00021645156495835746
    random_tracks gains: 0.0026386188978434243
  command: python -m train.train /tmp/sac_residual_w1.yaml --out /tmp/final/sac_residual_w1
    --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
  config_in_repo: 'train/configs/sac_residual.yaml: the settings above under the name
    sac_residual'
  elapsed_wall: 19 min 35 s for the whole command (max_minutes 19.5 stopped it at
    693544 of 1M steps)
  selection: 'the best validation point, which is the last one (0.000216015 against
    the tuned gains'' 0.000216452: not a significant difference)'
