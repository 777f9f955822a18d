# Resource sanity (issue 15 item 4; neuroplan/resources.py). A case whose estimated peak
# memory exceeds memory_fraction x the machine's physical memory is bad input (exit 2,
# the message gives the estimate). Not planner settings: they never enter a run config.
memory_fraction: 0.75      # of the physical memory (os.sysconf SC_PHYS_PAGES x SC_PAGE_SIZE)
bytes_per_grid_cell: 120   # occupancy grid, graph edges, Dijkstra arrays, per cell (measured, see resources.py)
bytes_per_map_cell: 40     # decoded map image and its masks, per pixel
overhead_bytes: 500000000  # interpreter, numpy, CasADi and compiled problem functions
