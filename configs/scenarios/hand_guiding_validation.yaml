# Section 6.1.2 (Figures 8 and 9): both tools are hand-guided (Eq. 30), the operator holds only
# the right one. They first move it in free space, then pull it toward the left tool, the torso
# and straight down at the base (toward a point inside each, up to 30 N): the tool stops where
# the safety tasks say while the operator keeps pulling. Only the right arm is free, as on the
# bench: the base, torso and left arm are held (zero velocity limits). Free, they would yield
# to the pull instead of stopping the tool: Eq. (30) leaves base and torso in the null space of
# the tools' rows, and the self-collision CBF shares the avoidance between the two arms, whose
# rows weigh the same, so the left arm would back away from the right tool.
experiment: lab
duration: 38.0
hierarchy: figure8_hand_guiding
lab:
  kind: hand_guiding
  guided: [left, right]
  held: [base_v, base_omega, torso_yaw, torso_lift, left_arm_1, left_arm_2, left_arm_3,
         left_arm_4, left_arm_5, left_arm_6, left_arm_7]
  pushes:
    - {t_start: 1.0, t_end: 4.0, side: right, toward_W: [0.48, -0.75, 1.19]}
    - {t_start: 5.0, t_end: 17.0, side: right, toward_W: [0.48, 0.40, 1.19]}
    - {t_start: 19.0, t_end: 27.0, side: right, toward_W: [-0.25, 0.0, 1.20]}
    - {t_start: 29.0, t_end: 37.0, side: right, toward_W: [0.10, 0.10, 0.30]}
vineyard: {bunches: []}
recording_fps: 16
