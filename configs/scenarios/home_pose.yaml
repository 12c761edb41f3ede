# The robot at its home pose beside a pergola row with three bunches, one behind a leaf.
robot_config: robot.yaml
controller_config: controller.yaml
duration: 2.0
initial_base_pose: [0.0, 0.0, 0.0]
station:
  time_step: 0.01
  contact_approximation: lagged
  wrist_ft:
    bias: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    force_noise_std: 0.05
    torque_noise_std: 0.005
    seed: 1
vineyard:
  post_xs: [-1.2, 1.8]
  post_y: 1.1
  cane_y: 0.78
  cane_height: 1.72
  bunches:
    - {name: bunch_0, peduncle_top: [0.05, 0.78, 1.62], mass: 0.30}
    - {name: bunch_1, peduncle_top: [0.30, 0.78, 1.60], mass: 0.25, occluded: true}
    - {name: bunch_2, peduncle_top: [0.55, 0.78, 1.63], mass: 0.40}
recording_fps: 32
