# HQP controller parameters (Table 2 of the paper). CBF gains in 1/s, distances in m.
period: 0.01
joint_limit_gain: 10.0
virtual_wall_gain: 5.0
virtual_wall_min_distance: 0.3
self_collision_gain: 10.0
self_collision_min_distance: {arm: 0.2, torso: 0.35, head: 0.5}
# Admittance per end effector: [translational, rotational].
autonomous:
  mass: [20.0, 3.0]
  damping: [253.0, 27.0]
  stiffness: [800.0, 60.0]
guided:
  mass: [20.0, 3.0]
  damping: [253.0, 27.0]
  stiffness: [0.0, 0.0]
# K_jc: torso yaw, torso lift, then 14 arm joints.
posture_gain: [2.0, 0.5, 10, 10, 10, 10, 10, 10, 10, 10, 10, 10, 10, 10, 10, 10]
# Not in the paper: λ of the hand-guided tools' damped least squares near singularities
# (m/s of tool velocity per rad/s; 0 keeps the rows exact). See canopies_drake/hqp/tasks.py.
singularity_damping: 0.01
# Not in the paper: a tracking tool is damped too (up to the λ above) while the smallest singular
# value of its arm's Jacobian is below this (0 keeps tracking tools exact).
singularity_threshold: 0.02
# Not in the paper: the posture level turns the base back to its parked heading (1/s; 0 only
# keeps it still), so the next bunch starts from the parked pose. See Posture in hqp/tasks.py.
base_heading_gain: 0.5
# Not in the paper: every command's rate limit is its velocity limit over this time [s]
# (canopies_drake/hqp/limits.py): 0.2 s keeps the arm within the ~10 rad/s² its wrists follow.
acceleration_time: 0.2
# Not in the paper: the servos' tracking lag [s]; every CBF is enforced that far ahead.
tracking_lag: 0.03
# Not in the paper: the distance CBFs are enforced this far [m] inside their thresholds, for
# the servos' tracking error (field runs: 1-1.3 mm below a threshold without it).
cbf_margin: 0.0015
# Not in the paper: commands stay within this fraction of the velocity limits, for the servos'
# overshoot as they catch up after accelerating (the torso lift measured 1.077x without it).
velocity_headroom: 0.95
# Not in the paper: a hand-guided tool's speed cap [m/s], ISO 10218-1's reduced speed for hand
# guiding, at the safety level (canopies_drake/hqp/limits.py).
guided_max_tool_speed: 0.25
# Fault detection and the protective stop (canopies_drake/hqp/faults.py): s, N, ticks, rad/s,
# s, rad, m, the factor on guided_max_tool_speed, s.
faults:
  resume_delay: 0.5
  release_force: 5.0
  frozen_ticks: 5
  frozen_min_rate: 0.01
  divergence_time_constant: 0.2
  divergence_rad: 0.05
  divergence_m: 0.02
  overspeed_factor: 1.1
  overspeed_time_constant: 0.03
