# A water current (ASV): 0 to 0.05 m/s flowing north (+y, direction pi/2), constant, the
# vessel's top surge speed being 0.5 m/s. Measured (2026-12-21): at 0.05 m/s every planner
# misses the goal on every terrain (a)-(e), so the axis stops there instead of at the 0.2 m/s
# issue 37 named; 0.1 and 0.2 cost about 200 s of wall time a run and could only show 0 %.
base: ../robustness.yaml
grid:
  vehicles: [asv]
  plant.current.direction: [1.5707963]
  plant.current.speed: [0.0, 0.01, 0.02, 0.05]
experiment: current
