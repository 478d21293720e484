# The starting belief of tests/test_active.py (a copy of scripts/bench_active/model.yaml, so
# that the tests read only tests/data): the nominal robot on a fixed track.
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
  gains: [5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]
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
