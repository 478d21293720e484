# The plain MPC law as random_tracks_mpc bundled it until 2026-12-22 (before the best MPC of issue
# 34 replaced it): the tests of the plain law and its variants run on it.
# random_tracks with model-predictive control (src/mpc.rs): the same tasks, robots and noise as
# random_tracks; only the controller differs. MPC predicts with the estimator's wheel radius and
# base diameter and the nominal motor lag (robot.time_constant, 0.05 s), never a drawn robot's,
# over 20 ticks; a tick whose solve does not converge takes the geometric law with
# random_tracks_tuned's gains (below). Weights tuned on training seeds only (0..127; the first
# trial was the hand-set [1, 0.1, 0.03, 0.01]), on the aligned tracking_cost:
#   diffsim tune --problem random_tracks_mpc.yaml --trials 120 --realizations 128 --seed 0 \
#       --timeout 0 --output s1
# Held-out (1000 seeds from 2**40): mean tracking_cost 0.000240 against 0.000250 for the
# hand-set weights (-3.8%). A second stage centered on the result (--seed 1, seeds 1e6 ..,
# 100 trials) scaled every weight up about sixfold, the same ratios, and gained 0.1%: only the
# ratios matter, and these are at the optimum of this design.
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
    position: 7.063669490281034
    heading: 1.0
    effort: 0.23114341189704704
    rate: 0.0010000000000000002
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
