# Section 6.1.1 (Figures 4 and 7): joint limits | self-collisions + virtual wall | a sinusoidal
# motion of every arm joint (q_d = 3 sin(2 pi t / 25)) that would break every constraint.
# Joint velocities are cut to +-0.5 rad/s as in the paper (0.5 / 1.95 of Table 1).
experiment: lab
duration: 25.0
hierarchy: figure4_safety
velocity_scale: 0.2564
lab: {kind: safety}
vineyard: {bunches: []}
recording_fps: 16
