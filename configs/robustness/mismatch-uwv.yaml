# Model mismatch (UWV): the chassis and wheel masses and inertias times 0.8, 1.0, 1.2 in the
# plant (the planner keeps the vehicle YAML's). results/robustness/mismatch-uwv/
base: ../robustness.yaml
grid:
  vehicles: [uwv]
  plant.mismatch:
    - {m_c: 0.8, m_w: 0.8, I_c: 0.8, I_w: 0.8, I_m: 0.8}
    - {m_c: 1.0, m_w: 1.0, I_c: 1.0, I_w: 1.0, I_m: 1.0}
    - {m_c: 1.2, m_w: 1.2, I_c: 1.2, I_w: 1.2, I_m: 1.2}
experiment: mismatch-uwv
