# Resource sanity (issue 15 item 4; neuroplan/resources.py). A case whose estimated peak
# memory exceeds memory_fraction x the machine's physical memory is bad input (exit 2,
# the message gives the estimate). Not planner settings: they never enter a run config.
memory_fraction: 0.75      # of the physical memory (os.sysconf SC_PHYS_PAGES x SC_PAGE_SIZE)
bytes_per_grid_cell: 180   # grid, graph edges, Dijkstra arrays (tracemalloc peak of plan_routes on the warehouse: 183 B at 0.05 m, 174 B at 0.025 m)
bytes_per_map_cell: 40     # decoded image and masks (tracemalloc: 28 B per pixel to load nav2's warehouse map, 21 B to polygonise it)
overhead_bytes: 500000000  # interpreter, numpy, CasADi and compiled problem functions
