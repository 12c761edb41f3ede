# Section 6.1.3 (Figures 11 and 13): as posture_without, plus the preferred posture as the lowest
# level: after each release the arm comes back to the same internal configuration.
experiment: lab
duration: 20.0
hierarchy: figure11_admittance_posture
lab:
  kind: posture
  # Two pushes, each a loop: a second force joins the first before it ends, so the tool goes
  # out one way and comes back another (a straight out-and-back push the min-norm rates would
  # retrace, leaving no drift to show).
  pushes:
    - {t_start: 2.0, t_end: 6.0, side: right, force_W: [0.0, -40.0, 16.0]}
    - {t_start: 4.0, t_end: 7.0, side: right, force_W: [-24.0, 0.0, -40.0]}
    - {t_start: 11.0, t_end: 15.0, side: right, force_W: [0.0, 32.0, 24.0]}
    - {t_start: 13.0, t_end: 16.0, side: right, force_W: [24.0, -16.0, 0.0]}
vineyard: {bunches: []}
recording_fps: 16
