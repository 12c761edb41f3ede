# Beyond the paper's single scene: a seeded random row of three bunches along the cane, each
# hidden behind a leaf with probability 0.4. The robot harvests the bunches it sees and asks the
# operator to guide it to the hidden ones. Seed 1 draws three visible bunches; another seed
# draws another row (`--set vineyard.random_bunches.seed=4` hides one of them).
experiment: harvest
duration: 150.0
perception: rendered
hierarchy: figure11_admittance_posture
station:
  time_step: 0.01
  wrist_ft: {force_noise_std: 0.05, torque_noise_std: 0.005, seed: 1}
vineyard:
  post_xs: [-1.2, 1.8]
  cane_y: 0.78
  cane_height: 1.72
  random_bunches:
    count: 3
    seed: 1
    x_range: [0.0, 0.55]
    depth_range: [0.09, 0.12]
    mass_range: [0.2, 0.45]
    occluded_probability: 0.4
    min_spacing: 0.18
recording_fps: 16
