"""Hardened YAML reading: ``yaml.safe_load`` behind size and alias limits (no alias bombs)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

MAX_YAML_BYTES = 1_000_000
MAX_YAML_ALIASES = 100


def read_yaml(path: str | os.PathLike) -> Any:
    """Read a YAML file safely (``yaml.safe_load``), refusing huge files and alias bombs."""
    p = Path(path)
    try:
        if "\0" in str(p) or not p.exists():
            raise ConfigError(p, None, "file not found")
        if p.is_dir():
            raise ConfigError(p, None, "is a directory, expected a YAML file")
        size = p.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigError(p, None, f"file too large ({size} bytes > {MAX_YAML_BYTES})")
        text = p.read_text(encoding="utf-8")
    except ConfigError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(p, None, f"cannot read: {exc}") from None
    return parse_yaml_text(text, p)


def parse_yaml_text(text: str, source: str | os.PathLike = "<input>") -> Any:
    try:
        aliases = 0
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent):
                aliases += 1
                if aliases > MAX_YAML_ALIASES:
                    raise ConfigError(source, None, f"more than {MAX_YAML_ALIASES} YAML aliases (alias bomb?)")
        return yaml.safe_load(text)
    except ConfigError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(source, None, f"invalid YAML: {where}{what}") from None
    except RecursionError:
        raise ConfigError(source, None, "invalid YAML: nested too deeply") from None
    except (ValueError, TypeError, OverflowError, MemoryError) as exc:
        raise ConfigError(source, None, f"invalid YAML: {exc}") from None

