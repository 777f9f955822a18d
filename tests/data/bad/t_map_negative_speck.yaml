# bad terrain for the bad-input corpus (tests/test_bad_inputs.py): map t_mapserver_room.yaml
map: t_mapserver_room.yaml
inflation: 0.2
starts: [[0.5, 0.5, 0.0]]
goal: [3.5, 0.6, 0.0]
speck_area: -1.0
