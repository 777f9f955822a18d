"""The world a vehicle moves in: obstacle geometry, visibility and free-space cells
(``geometry``, shapely), grid shortest paths and waypoints (``gridpath``, csgraph)."""
