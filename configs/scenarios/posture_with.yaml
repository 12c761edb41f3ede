# Section 6.1.3 (Figures 11 and 13): as posture_without, plus the preferred posture as the lowest
# level: after each release the arm comes back to the same internal configuration.
experiment: lab
duration: 18.0
hierarchy: figure11_admittance_posture
lab:
  kind: posture
  pushes:
    - {t_start: 2.0, t_end: 5.0, side: right, force_W: [0.0, -25.0, 10.0]}
    - {t_start: 9.0, t_end: 12.0, side: right, force_W: [-15.0, 0.0, -25.0]}
vineyard: {bunches: []}
recording_fps: 16
