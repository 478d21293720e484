# The seed document's own problem (the default): the true robot (r 0.016, L 0.089) differs
# from the estimator's model (0.015, 0.09), wheels saturate at 40 rad/s (0.64 m/s, far below the
# ~2 m/s the path needs), first-order motor lag 0.05 s, slip U[-0.4, 0.4] / U[-0.5, 0.5], all noise on.
sim_time: 5.0
time_step: 0.01
environment:
  min: [-5, -5]
  max: [5, 5]
  obstacles: []
start: [0.0, 0.0, 0.0]
goal:  [2.0, 1.0, 1.57]
planner:
  waypoints:
    - [0.5, 0.0, -1.57]
    - [1.0, 0.5,  1.57]
  time: 4.0
controller:
  gains: [5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]
robot:
  wheel_radius: 0.016
  base_diameter: 0.089
  max_wheel_speed: 40.0
  time_constant: 0.05
  slip_r: 0.4
  slip_l: 0.5
estimator:
  type: "kf"
  wheel_radius: 0.015
  base_diameter: 0.09
  noise_pos: 0.0001
  noise_angle: 0.07
  enc_angle_noise: 0.01
  proc_pos_std: 0.7
  proc_theta_std: 0.7
  start: [0.0, 0.0, 0.0]
