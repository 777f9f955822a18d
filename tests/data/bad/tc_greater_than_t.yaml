# bad input: Tc > T
terrains: [quick]
vehicles: [v_tc_gt_t.yaml]
output: out
