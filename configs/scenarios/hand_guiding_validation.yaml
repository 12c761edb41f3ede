# Section 6.1.2 (Figures 8 and 9): the right tool is hand-guided. A push in free space moves it;
# pushes toward the other arm, the torso/head and the base stop where the safety tasks say,
# while the operator keeps pushing (forces in N, in W).
experiment: lab
duration: 28.0
hierarchy: figure8_hand_guiding
lab:
  kind: hand_guiding
  guided: [right]
  pushes:
    - {t_start: 1.0, t_end: 3.0, side: right, force_W: [0.0, -30.0, 0.0]}
    - {t_start: 5.0, t_end: 11.0, side: right, force_W: [0.0, 30.0, 0.0]}
    - {t_start: 13.0, t_end: 19.0, side: right, force_W: [-25.0, 14.0, 10.0]}
    - {t_start: 21.0, t_end: 27.0, side: right, force_W: [0.0, 0.0, -30.0]}
vineyard: {bunches: []}
recording_fps: 16
