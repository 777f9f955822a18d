# Noise on the measured position (both vehicles): standard deviation 0 to 5 cm on each axis,
# white from step to step. results/robustness/noise/
base: ../robustness.yaml
grid:
  plant.noise.position: [0.0, 0.02, 0.05]
experiment: noise
