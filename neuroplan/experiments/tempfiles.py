"""Hidden temp entries of killed writers: ``.name.tmp-PID[-TID]``, ``.name.old-PID`` and
``.write-test-PID`` in an output folder whose writer process no longer exists are removed when
a run or sweep starts (readers ignore them anyway). A leaf module: ``experiments/driver.py``
and ``experiments/sweep.py`` both use it.
"""

from __future__ import annotations

import os
import re
import shutil
import sys
from pathlib import Path

_TEMP = re.compile(r"^\..+\.(?:tmp|old)-(\d+)(?:-\d+)?$|^\.write-test-(\d+)$")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    try:  # a zombie has finished writing for good
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def clean_stale_temp(folder: str | os.PathLike) -> list[Path]:
    """Remove hidden temp entries (``.name.tmp-PID[-TID]``, ``.name.old-PID``,
    ``.write-test-PID``) in ``folder`` whose writer process no longer exists; returns them."""
    folder = Path(folder)
    removed = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _TEMP.match(p.name)
        if m is None or _pid_alive(int(m.group(1) or m.group(2))):
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            removed.append(p)
        except FileNotFoundError:
            pass
        except OSError as exc:
            print(f"neuroplan: warning: cannot remove {p}: {exc.strerror or exc}", file=sys.stderr)
    return removed


__all__ = ["clean_stale_temp"]
