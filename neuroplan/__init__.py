"""neuroplan: receding-horizon trajectory planning of under-actuated vehicles by
collaborative neurodynamic optimisation (Wang, Wang and Han, IEEE/CAA JAS 2022)."""

__version__ = "0.1.0"
