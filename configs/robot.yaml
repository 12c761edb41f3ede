# CANOPIES robot: the limits the controller enforces (Table 1 of the paper).
# Positions in rad or m, velocities in rad/s or m/s. Order: torso, left arm 1..7, right arm 1..7.
model_url: package://canopies_drake/canopies_robot/canopies_robot.sdf
base:
  yaw: [-3.14, 3.14]
  # Not in Table 1: the Alitrak base's speeds used while harvesting.
  linear_velocity: [-0.5, 0.5]
  angular_velocity: [-0.5, 0.5]
joints:
  - {name: torso_yaw, position: [-1.60, 3.00], velocity: [-0.7, 0.7]}
  - {name: torso_lift, position: [0.0, 0.30], velocity: [-0.2, 0.2]}
  - {name: left_arm_1, position: [-0.73, 1.44], velocity: [-1.95, 1.95]}
  - {name: left_arm_2, position: [-1.45, 1.47], velocity: [-1.95, 1.95]}
  - {name: left_arm_3, position: [-2.41, 2.41], velocity: [-1.95, 1.95]}
  - {name: left_arm_4, position: [-2.30, 1.49], velocity: [-1.95, 1.95]}
  - {name: left_arm_5, position: [-2.42, 2.42], velocity: [-1.95, 1.95]}
  - {name: left_arm_6, position: [-2.03, 2.03], velocity: [-1.95, 1.95]}
  - {name: left_arm_7, position: [-3.48, 1.28], velocity: [-1.95, 1.95]}
  - {name: right_arm_1, position: [-0.73, 1.44], velocity: [-1.95, 1.95]}
  - {name: right_arm_2, position: [-1.45, 1.47], velocity: [-1.95, 1.95]}
  - {name: right_arm_3, position: [-2.41, 2.41], velocity: [-1.95, 1.95]}
  - {name: right_arm_4, position: [-2.30, 1.49], velocity: [-1.95, 1.95]}
  - {name: right_arm_5, position: [-2.42, 2.42], velocity: [-1.95, 1.95]}
  - {name: right_arm_6, position: [-2.03, 2.03], velocity: [-1.95, 1.95]}
  - {name: right_arm_7, position: [-3.48, 1.28], velocity: [-1.95, 1.95]}
# Home pose: tools in front of the torso, above the collecting box, pointing forward.
home:
  torso_lift: 0.15
  left_arm_1: 0.7
  left_arm_2: 0.2
  left_arm_4: -1.6
  left_arm_6: 0.9
  right_arm_1: 0.7
  right_arm_2: 0.2
  right_arm_4: -1.6
  right_arm_6: 0.9
