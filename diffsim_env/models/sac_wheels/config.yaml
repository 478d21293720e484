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
critic_layer_norm: true
torch_threads: 1
eval_seed: 3000000000
keep_best: true
zero_init_action: false
actor_warmup_steps: 0
actor_lr_scale: 1.0
trained:
  timesteps: 427552
  wall_seconds: 1171.1
  model_from_step: 427552
  validation_cost: 0.0017717749804582134
  validation_baselines:
    random_tracks gains: 0.0026386188978434243
    random_tracks_tuned gains: 0.00021645156495835746
  command: python -m train.train /tmp/cfg/sw_ln.yaml --out /tmp/final/sw_ln --no-progress
  machine: x86_64
  versions:
    diffsim: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.15.0+cu132
    python: 3.11.7
  config_in_repo: 'train/configs/sac_wheels.yaml: the settings above under the name
    sac_wheels'
  elapsed_wall: 19 min 37 s for the whole command (max_minutes 19.5 stopped it at
    427552 of 1M steps)
  selection: 'one run (seed 3, the seed of the previous model, so that the layer-normalized
    critics are the only change); within the run, the best validation point, which
    was the last (the curve is noisy: 0.0239 at 400k, 0.00192 at 425k)'
