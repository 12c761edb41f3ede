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
# Safety-task geometry (Sections 5.1.2-5.1.3). Points sit on the frames the model declares
# ({side}_cp_1..5: upper arm, elbow, forearm, wrist, tool centre point).
safety:
  points:
    - {name: left_upper_arm, frame: left_cp_1}
    - {name: left_elbow, frame: left_cp_2}
    - {name: left_forearm, frame: left_cp_3}
    - {name: left_wrist, frame: left_cp_4}
    - {name: left_tool, frame: left_cp_5}
    - {name: right_upper_arm, frame: right_cp_1}
    - {name: right_elbow, frame: right_cp_2}
    - {name: right_forearm, frame: right_cp_3}
    - {name: right_wrist, frame: right_cp_4}
    - {name: right_tool, frame: right_cp_5}
    - {name: torso_bottom, frame: torso_box_frame, offset: [0.0, 0.0, -0.25]}
    - {name: torso_top, frame: torso_box_frame, offset: [0.0, 0.0, 0.25]}
    - {name: head, frame: head_sphere_frame}
  # The plane over the base top (z = 0.40 m in the base frame); normal up.
  walls:
    - name: base_top
      frame: base_link
      plane: [[0.0, 0.0, 0.40], [1.0, 0.0, 0.40], [0.0, 1.0, 0.40]]
      points: [left_upper_arm, left_elbow, left_forearm, left_wrist, left_tool,
               right_upper_arm, right_elbow, right_forearm, right_wrist, right_tool]
  obstacles:
    - {name: torso_axis, kind: segment, points: [torso_bottom, torso_top]}
    - {name: head, kind: point, points: [head]}
    - {name: left_upper_arm_link, kind: segment, points: [left_upper_arm, left_elbow]}
    - {name: left_forearm_link, kind: segment, points: [left_elbow, left_wrist]}
    - {name: right_upper_arm_link, kind: segment, points: [right_upper_arm, right_elbow]}
    - {name: right_forearm_link, kind: segment, points: [right_elbow, right_wrist]}
    - {name: left_tool_point, kind: point, points: [left_tool]}
    - {name: left_wrist_point, kind: point, points: [left_wrist]}
    - {name: left_forearm_point, kind: point, points: [left_forearm]}
    - {name: left_elbow_point, kind: point, points: [left_elbow]}
    - {name: left_upper_arm_point, kind: point, points: [left_upper_arm]}
  pairs:
    - {obstacle: torso_axis, threshold: torso,
       points: [left_elbow, left_forearm, left_wrist, left_tool,
                right_elbow, right_forearm, right_wrist, right_tool]}
    - {obstacle: head, threshold: head,
       points: [left_elbow, left_forearm, left_wrist, left_tool,
                right_elbow, right_forearm, right_wrist, right_tool]}
    # Arm against arm: every point of one arm against the other's links and points.
    - {obstacle: right_upper_arm_link, threshold: arm,
       points: [left_upper_arm, left_elbow, left_forearm, left_wrist, left_tool]}
    - {obstacle: right_forearm_link, threshold: arm,
       points: [left_upper_arm, left_elbow, left_forearm, left_wrist, left_tool]}
    - {obstacle: left_upper_arm_link, threshold: arm,
       points: [right_upper_arm, right_elbow, right_forearm, right_wrist, right_tool]}
    - {obstacle: left_forearm_link, threshold: arm,
       points: [right_upper_arm, right_elbow, right_forearm, right_wrist, right_tool]}
    - {obstacle: left_tool_point, threshold: arm,
       points: [right_upper_arm, right_elbow, right_forearm, right_wrist, right_tool]}
    - {obstacle: left_wrist_point, threshold: arm,
       points: [right_upper_arm, right_elbow, right_forearm, right_wrist, right_tool]}
    - {obstacle: left_forearm_point, threshold: arm,
       points: [right_upper_arm, right_elbow, right_forearm, right_wrist, right_tool]}
    - {obstacle: left_elbow_point, threshold: arm,
       points: [right_upper_arm, right_elbow, right_forearm, right_wrist, right_tool]}
    - {obstacle: left_upper_arm_point, threshold: arm,
       points: [right_upper_arm, right_elbow, right_forearm, right_wrist, right_tool]}
