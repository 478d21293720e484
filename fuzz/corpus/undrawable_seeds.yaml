# Found by the fuzz target (fuzz/): a randomization whose seed 0 draws a task but some
# other seeds (1, 8, 85, 176 of the first 200) cannot: 5 m wheels on a 1 m base in a
# 5 x 8 m arena. Those resets must raise, naming randomize.track.
sim_time: 5.0
time_step: 0.01
environment:
  min: [-3.0, -2.0]
  max: [2.0, 6.0]
  obstacles: []
start: [0.0, 0.0, 0.0]
goal: [1.5, 1.0, 1.57]
planner:
  waypoints:
    - [0.5, 0.0]
    - [1.0, 0.5]
  time: 4.0
controller:
  gains: [5.0, 6.0, 3.0, 0.4, 0.4, 0.2, 0.2]
robot:
  type: differential_drive
  wheel_radius: 5.015
  base_diameter: 0.09
  max_wheel_speed: 150.0
  time_constant: 0.05
  slip_r: 0.1
  slip_l: 0.1
estimator:
  type: kf
  wheel_radius: 0.015
  base_diameter: 1.09
  noise_pos: 0.01
  noise_angle: 5.03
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
  noise: [01.5, 15]
