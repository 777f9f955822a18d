# bad input: a Python object tag (safe_load refuses it)
experiment: !!python/object/apply:os.system ["echo hi"]
terrains: [quick]
vehicles: [uwv]
output: out
