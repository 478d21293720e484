# The gain-tuning benchmark: the default path over 5 s on a fast robot with motor lag 0.1 s,
# slip 0.1 and EKF noise; the given gains are the starting point of `diffsim tune`.
sim_time: 5.0
time_step: 0.01
environment:
  min: [-5, -5]
  max: [5, 5]
  obstacles: []
start: [0.0, 0.0, 0.0]
goal: [2.0, 1.0, 1.57]
planner:
  waypoints:
    - [0.5, 0.0, -1.57]
    - [1.0, 0.5, 1.57]
  time: 5.0
controller:
  gains: [5.0, 5.0, 3.5, 5.0, 5.0, 0.0, 0.0]
robot:
  type: differential_drive
  wheel_radius: 0.015
  base_diameter: 0.09
  max_wheel_speed: 150.0
  time_constant: 0.1
  slip_r: 0.1
  slip_l: 0.1
estimator:
  type: kf
  wheel_radius: 0.015
  base_diameter: 0.09
  noise_pos: 0.02
  noise_angle: 0.07
  enc_angle_noise: 0.01
  proc_pos_std: 0.02
  proc_theta_std: 0.05
  start: [0.0, 0.0, 0.0]
