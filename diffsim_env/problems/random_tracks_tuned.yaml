# random_tracks with the static gains of `diffsim tune` (the strongest static baseline for
# learned policies): the same tasks, robots and noise as random_tracks, only controller.gains
# differ. Tuned on training seeds only (0..127, then 1000000..1000255; evaluations use other
# seeds), on the aligned tracking_cost, in two stages, the second centered on the first's
# result because the first reached the edge of its search box (kp_r = 4 = 10 x 0.4):
#   diffsim tune --problem random_tracks --trials 250 --realizations 128 --seed 0 --output s1
#   diffsim tune --problem s1/tuned.yaml --trials 300 --realizations 256 --seed 1 --output s2
# Held-out (1000 seeds from 2**40): mean tracking_cost 0.000283 against 0.002697 for the
# given gains (-89.5 %).
# Re-tuned when random tracks stopped drawing cusps (the same two commands with --timeout 0 on
# the corrected distribution gave [6.62, 21.08, 11.37, 3.79, 3.83, 0.55, 0.031]): on 5000
# validation tasks (seeds 3e9 ..) those gains cost +0.04% [-0.03, +0.12] against the ones
# below, no difference, so these stay (the shipped policies act on top of them).
sim_time: 5.0
time_step: 0.01
environment:
  min: [-2.0, -2.0]
  max: [2.0, 2.0]
  obstacles: []
start: [0.0, 0.0, 0.0]
goal: [1.5, 1.0, 1.57]
planner:
  waypoints:
    - [0.5, 0.0]
    - [1.0, 0.5]
  time: 4.0
controller:
  gains: [7.7001310626993185, 20.955886732726782, 11.699670054533728, 3.8054326550484845,
          3.8437758982200947, 0.03890595357159853, 0.20769287992859425]
robot:
  type: differential_drive
  wheel_radius: 0.015
  base_diameter: 0.09
  max_wheel_speed: 150.0
  time_constant: 0.05
  slip_r: 0.1
  slip_l: 0.1
estimator:
  type: kf
  wheel_radius: 0.015
  base_diameter: 0.09
  noise_pos: 0.01
  noise_angle: 0.03
  enc_angle_noise: 0.005
  proc_pos_std: 0.02
  proc_theta_std: 0.05
randomize:
  track:
    waypoints: [1, 3]
    spread: 0.7
    margin: 0.3
    min_step: 0.4
    heading_prob: 0.3
    speed: 0.6
    settle: 1.0
  start_heading: [-3.14159, 3.14159]
  robot:
    wheel_radius: [0.97, 1.03]
    base_diameter: [0.97, 1.03]
    slip: [0.0, 0.15]
    time_constant: [0.02, 0.08]
  noise: [0.5, 1.5]
