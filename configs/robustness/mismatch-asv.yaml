# Model mismatch (ASV): the hull's masses and inertia m11, m22, m33 times 0.8, 1.0, 1.2 in the
# plant (the planner keeps the vehicle YAML's). results/robustness/mismatch-asv/
base: ../robustness.yaml
grid:
  vehicles: [asv]
  plant.mismatch:
    - {m11: 0.8, m22: 0.8, m33: 0.8}
    - {m11: 1.0, m22: 1.0, m33: 1.0}
    - {m11: 1.2, m22: 1.2, m33: 1.2}
experiment: mismatch-asv
