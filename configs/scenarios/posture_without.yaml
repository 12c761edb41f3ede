# Section 6.1.3 (Figures 10 and 12): admittance of both tools, no posture level. The operator
# pushes the right tool around two loops and lets go; it returns, but the arm's internal
# configuration need not (redundancy drift, a few mrad per loop, that stays).
experiment: lab
duration: 20.0
hierarchy: figure10_admittance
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
