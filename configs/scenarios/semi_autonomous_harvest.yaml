# Section 6.2.2: a bunch whose peduncle hides behind a leaf. The head camera sees the berries
# but not the peduncle, the wrist camera fails too, the robot asks for help, the operator guides
# the tool to the peduncle, and 3 s after letting go the robot cuts and stores the bunch itself.
experiment: harvest
duration: 90.0
perception: rendered
hierarchy: figure11_admittance_posture
station:
  time_step: 0.01
  wrist_ft: {force_noise_std: 0.05, torque_noise_std: 0.005, seed: 1}
vineyard:
  post_xs: [-1.2, 1.8]
  cane_y: 0.78
  cane_height: 1.72
  bunches:
    - {name: bunch_occluded, peduncle_top: [0.30, 0.78, 1.60], mass: 0.25, occluded: true}
recording_fps: 16
