# A distribution of tasks for training and evaluation: every episode seed draws a random track
# (1 to 3 waypoints inside a 4 x 4 m arena, some with headings, planned so the wheels need at
# most 60 % of their limit), a random start heading, a slightly different true robot (wheel radius
# and base within 3 % of the estimator's model, slip up to 0.15, motor lag 20-80 ms) and a sensor
# noise level between half and one and a half times the nominal one.
# A drawn track is redrawn when its sampled reference turns faster than the robot can: the
# heading step between two samples must stay within speed x 2 r u_max / L x dt (0.6 x 0.5 = 0.3
# rad here, the true robot's r and L), and the reference speed must not dip below 2% of its
# peaks before and after between the start ramp and the final stop. Before this rule 0.12-0.18%
# of the tasks reversed through a cusp (a heading step of about pi, a cost of ~45 where a whole
# episode costs 0.0002). Redraws on seeds 11e9 .. +50,000 (cargo run --release --example
# track_rejections): 45.9% of draws for a sharp turn, 0.063% for a heading step, 0.002% for a
# speed dip, 0.001% for leaving the arena.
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
