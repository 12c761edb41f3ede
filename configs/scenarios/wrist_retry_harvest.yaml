# Figure 3's wrist-camera retry: a leaf hangs 20 cm in front of the peduncle, its top edge just
# below the peduncle's top (hidden_from: head). The head camera, below the peduncle and a metre
# away, sees the berries but not the peduncle; the arm brings the wrist camera to the peduncle
# and looks from the viewpoints of harvest.views in turn (straight on, over the leaf, along the
# row); the first that finds the peduncle wins, and the robot harvests the bunch without help.
experiment: harvest
duration: 60.0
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
    - {name: bunch_behind_leaf, peduncle_top: [0.0, 0.78, 1.60], mass: 0.3, occluded: true,
       hidden_from: head}
recording_fps: 16
