"""Code generation: CasADi functions compiled to C by gcc, cached on disk (``problem.jit``).

Compiled functions give bitwise the interpreter's numbers (``-ffp-contract=off``); when gcc
is missing or fails, the function stays interpreted and a warning says so on stderr.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

#: gcc flags of the hot functions (derivatives and merit trials): -O3 with the host's
#: instruction set is 2-3x faster than -O1 here (0.33 against 0.74-1.07 ms for the
#: derivatives of 10 UWV candidates) at about 40 s of one-off compile time; the cache key
#: includes the CPU. -ffp-contract=off forbids fused multiply-adds, so the compiled
#: functions give bitwise the same numbers as CasADi's interpreter and as a plain -O1
#: build on any x86-64 machine (checked on this one): results do not depend on the CPU.
FAST_FLAGS = ("-O3", "-march=native", "-ffp-contract=off")
#: above this much generated C (K = 20: 4 MB UWV, 9 MB ASV; K = 40: 15 MB UWV), -O3 costs minutes and
#: gigabytes of compiler memory, so such functions are compiled with these flags instead
LARGE_SOURCE_BYTES = 12_000_000
LARGE_FLAGS = ("-O1", "-march=native", "-ffp-contract=off")
#: above this, not even -O1 pays: the ASV's K = 40 derivatives (33 MB of C) took gcc -O1
#: 20 GB of memory, and at -O0 (67 s, 6.8 GB) ran slower than CasADi's interpreter (35
#: against 23 ms for 10 candidates), so such functions stay interpreted
HUGE_SOURCE_BYTES = 20_000_000


def _cpu_id() -> str:
    """Identity of the host CPU (for code compiled with -march=native)."""
    import platform
    ident = platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "flags")):
                ident += line
                if line.startswith("flags"):
                    break
    except OSError:
        pass
    return ident


def cache_dir() -> Path:
    """Where compiled problem functions are kept (NEUROPLAN_CACHE or ~/.cache/neuroplan)."""
    return Path(os.environ.get("NEUROPLAN_CACHE", Path.home() / ".cache" / "neuroplan"))


def compiled(fn: ca.Function, flags: tuple[str, ...] = ("-O1",)) -> ca.Function:
    """The same function compiled to C by CasADi's code generator and gcc, cached on disk.

    The shared library is keyed by a hash of the generated source, so a change of model,
    weights, flags, CasADi version (or, with -march=native, CPU) compiles anew; compilation
    happens once per machine (with FAST_FLAGS about 40 s for the derivatives of a K = 20
    problem, a few seconds for fgh) and is written atomically, so parallel workers may race
    safely. Falls back to the interpreted function if compilation fails.
    """
    name = fn.name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        src = Path(tmp, f"{name}.c").read_bytes()
        if len(src) > HUGE_SOURCE_BYTES:
            _warn_fallback(name, f"{len(src) / 1e6:.0f} MB of C, above the {HUGE_SOURCE_BYTES / 1e6:.0f} MB limit")
            return fn
        if flags == FAST_FLAGS and len(src) > LARGE_SOURCE_BYTES:
            flags = LARGE_FLAGS
        tag = " ".join(flags) + ca.__version__ + (_cpu_id() if any("native" in f for f in flags) else "")
        key = hashlib.sha256(src + tag.encode()).hexdigest()[:16]
        d = cache_dir()
        so = d / f"{name}-{key}.so"
        if not so.exists():
            try:
                d.mkdir(parents=True, exist_ok=True)
                out = Path(tmp, f"{name}.so")
                subprocess.run(["gcc", *flags, "-shared", "-fPIC", str(Path(tmp, f"{name}.c")), "-o", str(out), "-lm"],
                               check=True, capture_output=True, timeout=600)
                part = so.with_suffix(f".so.part{os.getpid()}")
                shutil.copyfile(out, part)
                os.replace(part, so)
            except (OSError, subprocess.SubprocessError) as exc:
                _warn_fallback(name, exc)
                return fn
    return ca.external(name, str(so))


_WARNED: set[str] = set()


def _warn_fallback(name: str, exc: Exception | str) -> None:
    """Say once per function and process on stderr that it runs interpreted (slower, same numbers)."""
    if name in _WARNED:
        return
    _WARNED.add(name)
    if isinstance(exc, str):
        why = exc
    else:
        detail = exc.stderr.decode(errors="replace").strip().splitlines()[-1:] if getattr(exc, "stderr", None) else []
        why = detail[0] if detail else f"{type(exc).__name__}: {exc}"
    print(f"neuroplan: warning: compiling {name} failed ({why}); it runs interpreted (slower, same numbers)",
          file=sys.stderr)


def gcc_available() -> bool:
    """Whether gcc is on PATH; warns once when it is not (the functions stay interpreted)."""
    if shutil.which("gcc") is not None:
        return True
    _warn_fallback("problem functions", "gcc not found")
    return False
