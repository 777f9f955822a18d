# Defaults of `neuroplan animate` and `neuroplan report` (drawing only; not an experiment and
# not part of any run's resolved config, so changing them never changes a run id).
animate:
  fps: 6                    # frames per second; one frame per receding-horizon step
  final_hold_s: 2.0         # the last frame (the run's end) is shown this long
  figsize: [10.0, 5.6]      # inches (terrain left, zoom around the vehicle right)
  dpi: 100                  # pixels per inch of the frames
  max_bytes: 10000000       # a GIF above this is redrawn at lower resolution (at most twice)
  shrink: 0.75              # resolution factor of each redraw
  colors: 128               # GIF palette size (one palette for all frames)
  heading_length: 0.04      # heading mark length, fraction of the larger box side
  zoom_max_fraction: 0.25   # the zoom window is at most this fraction of the larger box side, each way
report:
  animation_names: [animation.gif, animation.mp4]   # files in a run folder shown as its animation
  image_width_px: 900       # display width of figures in report.html
