# Issue 18: NDP, IPOPT, FATROP (issue 36) and DSP on the 100 generated worlds x both vehicles (configs/worlds.yaml;
# 800 cases, hours on 2 cores). Resumable: a case whose run folder is complete is skipped, so
# rerunning continues an interrupted sweep. On the process pool or on Dask:
#   neuroplan sweep configs/worlds-sweep.yaml --executor process -j 2
#   neuroplan sweep configs/worlds-sweep.yaml --executor dask --dask-local 2   (or --scheduler tcp://HOST:PORT)
# then `neuroplan worlds-summary results/worlds-sweep` (make worlds-sweep does both).
base: worlds.yaml
grid:
  planners: [ndp, ipopt, fatrop, dsp]
experiment: worlds-sweep
