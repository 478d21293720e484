# random_tracks with model-predictive control (src/control/mpc.rs): the same tasks, robots and
# sensor noise as random_tracks; the controller and its filter's assumed process noise differ.
# MPC predicts with the estimator's wheel radius and base diameter and the nominal motor lag
# (robot.time_constant, 0.05 s), never a drawn robot's, over 20 ticks, with a terminal cost
# from the discrete Riccati equation of the horizon end's linearization (terminal: riccati); a
# tick whose solve does not converge takes the geometric law with random_tracks_tuned's gains.
# The best MPC of issue 34 (2026-12-22): its weights and the filter's process noise tuned
# together on equal terms with the geometric law's gains and filter (CMA-ES, 100 trials x 128
# training realizations, seeds 0..127, each from its bundled tuning), chosen among the variants
# on 1000 validation tasks (seeds 5e9 ..):
#   python scripts/bench_mpc.py tune --trials 100 --realizations 128 --only mpc_terminal
# docs/results/2026-12-22-mpc-at-its-best.md has its results on 10,000 fresh test tasks.
# (Before: the plain law, weights [7.06, 1, 0.231, 0.001], random_tracks' process noise.)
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
  type: mpc
  mpc:
    horizon: 20
    position: 1.852660167882759
    heading: 5.87848582345481
    effort: 0.07743143466119168
    rate: 0.0008525344736802676
    terminal: riccati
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
  proc_pos_std: 0.0859785339857926
  proc_theta_std: 0.00709363500626113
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
