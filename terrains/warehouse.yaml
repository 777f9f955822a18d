# A warehouse floor from an occupancy-grid map (SPEC §9, revision 2): 24 m x 12 m at
# 0.05 m, racks with unknown interiors, pillars, pallets, clutter and specks
# (terrains/maps/make_warehouse.py draws it). The box is the map's extent.
name: warehouse
map: maps/warehouse.yaml
unknown: occupied
inflation: 0.25
starts: [[0.5, 1.2, 0.0], [0.5, 8.7, -1.5707963]]
goal: [21.5, 6.8, 1.5707963]
