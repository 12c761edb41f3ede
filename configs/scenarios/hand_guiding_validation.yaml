# Section 6.1.2 (Figures 8 and 9): the right tool is hand-guided. The operator first moves it in
# free space, then pushes it at the other arm, at the torso/head and down at the base (pulling
# it toward a point inside each, up to 30 N): the tool stops where the safety tasks say while
# the operator keeps pushing.
experiment: lab
duration: 34.0
hierarchy: figure8_hand_guiding
lab:
  kind: hand_guiding
  guided: [right]
  pushes:
    - {t_start: 1.0, t_end: 4.0, side: right, toward_W: [0.55, -0.75, 1.25]}
    - {t_start: 5.0, t_end: 13.0, side: right, toward_W: [0.48, 0.40, 1.20]}
    - {t_start: 15.0, t_end: 23.0, side: right, toward_W: [-0.25, 0.0, 1.35]}
    - {t_start: 25.0, t_end: 33.0, side: right, toward_W: [0.30, -0.30, 0.30]}
vineyard: {bunches: []}
recording_fps: 16
