name: sac_residual
algo: SAC
env_id: DiffDriveWheels-v0
env_kwargs:
  problem: random_tracks_tuned
  residual: true
  residual_scale: 0.03
  decision_ticks: 5
  reward_scale: 10000.0
  baseline_reward: true
  action_penalty: 0.0
  lookahead:
  - 2
  - 5
  - 10
  - 20
  - 35
  - 50
num_envs: 4
seed: 0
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
actor_warmup_steps: 30000
max_minutes: 19.5
checkpoint_every: 100000
critic_layer_norm: true
torch_threads: 1
eval_seed: 3000000000
keep_best: true
actor_lr_scale: 1.0
trained:
  timesteps: 514608
  wall_seconds: 1170.6
  model_from_step: 375004
  validation_cost: 0.00019963333139659883
  validation_baselines:
    random_tracks_tuned gains: 0.00021645156495835746
    random_tracks gains: 0.0026386188978434243
  command: python -m train.train /tmp/cfg/sr_w30.yaml --out /tmp/final/sr_w30 --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
  config_in_repo: 'train/configs/sac_residual.yaml: the settings above under the name
    sac_residual'
  elapsed_wall: 19 min 38 s for the whole command (max_minutes 19.5 stopped it at
    514608 of 1M steps)
  selection: one run; within it, the best validation point (375k steps; the curve
    is flat from 200k on, 0.000202-0.000205)
