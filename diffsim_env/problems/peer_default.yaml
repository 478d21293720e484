# The JAX peer's default identification setup: a hidden robot (r 0.015 m, L 0.09 m, motor lag
# 0.1 s, slip U[-0.1, 0.1]) driven along the default path by a controller whose model of it
# is badly wrong (r 0.08 m, L 0.4 m). The robot section is the hidden truth of a simulated
# experiment; `diffsim identify` reads only the log's commands, encoders and measurements, and
# this file's time step and sensor noise.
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
  time: 4.0
controller:
  gains: [5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]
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
  wheel_radius: 0.08
  base_diameter: 0.4
  noise_pos: 0.01
  noise_angle: 0.03
  enc_angle_noise: 0.005
  proc_pos_std: 0.02
  proc_theta_std: 0.05
  start: [0.0, 0.0, 0.0]
