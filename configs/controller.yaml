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
