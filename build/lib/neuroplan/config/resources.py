"""Where names are looked up, and the data shipped with the package.

The shipped data are ``configs/defaults.yaml``, ``configs/vehicles/*.yaml`` and
``terrains/*.yaml`` of the checkout. An installed (non-editable) package carries a copy of
them as package data in ``neuroplan/_data/`` (``setup.py`` copies them at build time), read
through :mod:`importlib.resources`; an editable install reads the checkout itself.
``NEUROPLAN_HOME`` points elsewhere (a folder with the same ``configs/`` and ``terrains/``).
"""

from __future__ import annotations

import importlib.resources
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .errors import show as _show

#: the data folders shipped with the package, relative to :func:`data_root`
DEFAULTS_FILE = "configs/defaults.yaml"
VEHICLES_DIR = "configs/vehicles"
TERRAINS_DIR = "terrains"


@lru_cache(maxsize=None)
def _data_root(home: str | None) -> Path:
    if home:
        return Path(home)
    packaged = importlib.resources.files("neuroplan") / "_data"
    if packaged.is_dir():
        return Path(str(packaged))
    return Path(__file__).resolve().parents[2]  # the checkout of an editable install


def data_root() -> Path:
    """The folder holding ``configs/`` and ``terrains/`` of the shipped data."""
    return _data_root(os.environ.get("NEUROPLAN_HOME") or None)


def source_checkout() -> Path | None:
    """The git checkout the package runs from (editable install), else None."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / ".git").exists() else None


def resolve_ref(ref: Any, folder: str, base_dir, referrer, key: str) -> Path:
    """A name (``a``, ``uwv``) or a path relative to ``base_dir``.

    A name is looked up as ``<base_dir>/<folder>/<name>.yaml`` (beside the file that names
    it), ``<base_dir>/../<folder>/<name>.yaml`` (the project folder of an experiment kept in
    ``configs/``), then in the shipped data (:func:`data_root`).
    """
    if not isinstance(ref, str) or not ref:
        raise ConfigError(referrer, key, f"expected a name or a path, got {_show(ref)}")
    if "\0" in ref:
        raise ConfigError(referrer, key, f"a name or a path may not contain a NUL character, got {_show(ref)}")
    try:
        if ref.endswith((".yaml", ".yml")) or "/" in ref or os.sep in ref:
            p = Path(ref)
            if not p.is_absolute():
                p = Path(base_dir or ".") / p
            if not p.exists():
                raise ConfigError(referrer, key, f"file not found: {p}")
            if p.is_dir():
                raise ConfigError(referrer, key, f"{p} is a directory, expected a YAML file")
            return p
        candidates = [Path(base_dir) / folder / f"{ref}.yaml", Path(base_dir).parent / folder / f"{ref}.yaml"] if base_dir else []
        candidates.append(data_root() / folder / f"{ref}.yaml")
        for c in candidates:
            if c.is_file():
                return c
    except OSError as exc:  # e.g. a name too long for the file system
        raise ConfigError(referrer, key, f"cannot look up {_show(ref)}: {exc.strerror or exc}") from None
    known = sorted(p.stem for p in (data_root() / folder).glob("*.yaml"))
    what = folder.split("/")[-1].rstrip("s")
    raise ConfigError(referrer, key, f"unknown {what} name {ref!r} (known: {', '.join(known)})")

