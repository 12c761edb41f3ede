# Section 6.1.3 (Figures 10 and 12): admittance of both tools, no posture level. The operator
# pushes the right tool twice and lets go; it returns, but the arm's internal configuration
# need not (redundancy drift).
experiment: lab
duration: 18.0
hierarchy: figure10_admittance
lab:
  kind: posture
  pushes:
    - {t_start: 2.0, t_end: 5.0, side: right, force_W: [0.0, -25.0, 10.0]}
    - {t_start: 9.0, t_end: 12.0, side: right, force_W: [-15.0, 0.0, -25.0]}
vineyard: {bunches: []}
recording_fps: 16
