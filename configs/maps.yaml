# Defaults of occupancy-grid terrains (SPEC §9, revision 2), read when a terrain with a
# `map:` key is loaded (neuroplan/maps.py). They are terrain settings, not planner
# settings: a terrain YAML may set `unknown` and `speck_area` itself, and the values used
# enter the resolved terrain (config.yaml, run id) with the map's cells. They cannot be
# overridden per experiment (an experiment's overrides act after the terrain is built).
unknown: occupied          # cells neither free nor occupied (map_server's -1, scale-mode greys): occupied | free
speck_area: 0.0            # m^2; occupied regions smaller than this are not turned into polygons (0: keep all)
simplify_buffer: 0.25      # cells; outline first pushed outward by this (round joins) ...
simplify_tolerance: 0.24   # cells; ... then Douglas-Peucker simplified by this (sum <= 0.5 cell: SPEC)
max_cells: 25000000        # refuse a map image of more pixels than this (before decoding it)
tile_cells: 64             # cells; larger pieces are cut along a lattice of this size (0: never)
