# DSP with dsp.safe_stop (the dynamic window's admissible velocities; docs/guide/design.md) on the 100
# generated worlds x both vehicles (200 cases, 14.7 min on 2 cores). Beside
# configs/worlds-sweep.yaml's DSP rows it shows what the stop test buys: its collisions
# removed, at what cost in arrivals. `make worlds-dsp-safe` runs it and summarises it.
base: worlds.yaml
grid:
  planners: [dsp]
  dsp.safe_stop: [true]
experiment: worlds-dsp-safe
