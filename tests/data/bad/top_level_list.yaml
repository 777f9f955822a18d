# bad input: a list, not a mapping
- terrains: [quick]
- vehicles: [uwv]
