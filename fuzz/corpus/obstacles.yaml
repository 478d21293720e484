# A slalom between two boxes and a post inside tight bounds; leaving the reference by more
# than ~0.1 m ends in a collision.
sim_time: 7.0
time_step: 0.01
environment:
  min: [-0.5, -1.0]
  max: [3.5, 1.5]
  obstacles:
    - {center: [0.8, -0.45, 0.1], size: [0.3, 0.7, 0.2]}
    - {center: [1.6, 0.75, 0.1], size: [0.3, 0.9, 0.2]}
    - {center: [2.6, -0.2], radius: 0.15}
start: [0.0, 0.0, 0.0]
goal: [3.2, 0.3, 0.0]
planner:
  waypoints:
    - [0.8, 0.3]
    - [1.6, -0.1]
    - [2.4, 0.3]
  time: 6.0
controller:
  gains: [5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]
robot:
  type: differential_drive
  wheel_radius: 0.016
  base_diameter: 0.089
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
