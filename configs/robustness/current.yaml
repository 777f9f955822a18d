# A water current (ASV): 0 to 0.2 m/s flowing north (+y, direction pi/2), constant, the
# vessel's top surge speed being 0.5 m/s. results/robustness/current/
base: ../robustness.yaml
grid:
  vehicles: [asv]
  plant.current.direction: [1.5707963]
  plant.current.speed: [0.0, 0.05, 0.1, 0.2]
experiment: current
