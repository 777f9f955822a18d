# Wheel slip (UWV): the effective wheel radius r (1 - s), s = 0 to 20 % on both wheels.
# results/robustness/slip/
base: ../robustness.yaml
grid:
  vehicles: [uwv]
  plant.slip.ratio: [0.0, 0.05, 0.1, 0.2]
experiment: slip
