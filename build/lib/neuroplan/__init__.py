"""neuroplan: receding-horizon trajectory planning of under-actuated vehicles by
collaborative neurodynamic optimisation (Wang, Wang and Han, IEEE/CAA JAS 2022)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("neuroplan")
except PackageNotFoundError:  # run from a source tree that was never installed
    __version__ = "0.0.0+unknown"
