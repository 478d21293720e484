# seed 11,000,000,074 of random_tracks as drawn before tracks had to keep their heading steps within
# the robot's turn limit: the path reverses at t = 1.72 s (heading 1.20 -> 4.31 rad in one tick at
# 0.0006 m/s). Every problem with such a step gets a warning (CLI and the PDF's summary page).
sim_time: 9.38
time_step: 0.01
environment:
  min:
  - -2.0
  - -2.0
  max:
  - 2.0
  - 2.0
  obstacles: []
start:
- 0.0
- 0.0
- 1.1421167379778634
goal:
- -0.14756935812591732
- -0.0841134771384886
planner:
  waypoints:
  - - 0.1292720340900753
    - -0.4940028084787036
  - - 1.141892820675915
    - 0.22825415098994992
  time: 8.38
controller:
  gains:
  - 5.0
  - 5.0
  - 3.0
  - 0.4
  - 0.4
  - 0.2
  - 0.2
robot:
  type: differential_drive
  wheel_radius: 0.015248698869071946
  base_diameter: 0.09065018611625313
  max_wheel_speed: 150.0
  time_constant: 0.0293263873124474
  slip_r: 0.02481793336000458
  slip_l: 0.01576050620293598
estimator:
  type: kf
  wheel_radius: 0.015
  base_diameter: 0.09
  noise_pos: 0.010657676076689394
  noise_angle: 0.03197302823006818
  enc_angle_noise: 0.005328838038344697
  proc_pos_std: 0.02
  proc_theta_std: 0.05
