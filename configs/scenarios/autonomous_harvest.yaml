# Section 6.2.1: an unoccluded bunch; the head camera finds its peduncle and the robot
# harvests it on its own: pre-grasp, grasp, close, cut, pre-release, release, home.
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
    - {name: bunch_a, peduncle_top: [0.50, 0.78, 1.63], mass: 0.35}
recording_fps: 16
