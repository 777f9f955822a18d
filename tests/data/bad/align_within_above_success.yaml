# bad input: the terminal phase's align radius beyond the success disc (its two stages would alternate)
terrains: [quick]
vehicles: [uwv]
output: out
overrides: {procedure.align_within: 0.2}
