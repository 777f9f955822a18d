"""Results: run folders written atomically and read back (``io``), and the metrics of an
executed trajectory (``metrics``)."""

from .io import (
    COMPLETE_MARKER,
    CONFIG_FILE,
    METRICS_CSV,
    METRICS_FILE,
    NEURONS_FILE,
    PHASE_NAVIGATION,
    PHASE_TERMINAL,
    STEPS_COLUMNS,
    STEPS_FILE,
    TRAJECTORY_COLUMNS,
    TRAJECTORY_FILE,
    Run,
    atomic_write_bytes,
    atomic_write_text,
    complete_run_dirs,
    format_float,
    is_complete,
    read_run,
    rebuild_metrics_csv,
    to_plain,
    trajectory_columns,
    write_run_folder,
)
from .metrics import (
    arrival_time_s,
    clearance_m,
    compute_metrics,
    dense_states,
    input_ratios,
    split_trajectory,
    success_mask,
    velocity_ratios,
    wrap_angle,
)
