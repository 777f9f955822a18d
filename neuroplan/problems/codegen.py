"""Code generation: CasADi functions compiled to C by gcc, cached on disk (``problem.jit``).

Compiled functions give bitwise the interpreter's numbers (``-ffp-contract=off``); when gcc
is missing or fails, the function stays interpreted and a warning says so on stderr.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

from ..config.errors import ConfigError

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
#: against 23 ms for 10 candidates), so such functions stay interpreted. Below it: the ASV's
#: K = 20 Hessian of the Lagrangian (20.0 MB of C with the midpoint rows) took gcc -O1 165 s
#: and 4.5 GB and runs 13.5x faster than the interpreter (0.40 against 5.4 ms, the same
#: numbers); with two samples inside every sub-step (problem.between_samples = 3) it is 30 MB
#: (gcc -O1: 5-10 min on this machine)
HUGE_SOURCE_BYTES = 32_000_000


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
    """Where compiled problem functions are kept (NEUROPLAN_CACHE or ~/.cache/neuroplan).

    NEUROPLAN_COMPILE_LOG, if set, names a file to which every compilation (a cache miss)
    appends a line: library, bytes of C, wall seconds of gcc, CPU seconds of gcc (its units
    compile in parallel: :func:`compile_jobs`)."""
    return Path(os.environ.get("NEUROPLAN_CACHE", Path.home() / ".cache" / "neuroplan"))


def _untrusted(path: Path, st: os.stat_result) -> str | None:
    """Why another user could change ``path`` (None: only its owner, the current user, can)."""
    if st.st_uid != os.getuid():
        return f"{path} is owned by uid {st.st_uid}, not by the current user (uid {os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        who = "group and others" if st.st_mode & stat.S_IWGRP and st.st_mode & stat.S_IWOTH else (
            "its group" if st.st_mode & stat.S_IWGRP else "others")
        return f"{path} is writable by {who} (mode {stat.S_IMODE(st.st_mode):o}; chmod go-w it)"
    return None


def check_cache(library: Path | None = None) -> None:
    """Refuse (:class:`~neuroplan.config.ConfigError`) a compile cache another user can write.

    The cache holds shared libraries that are loaded into the process, so, as ssh refuses a
    key file others can write, the cache folder (if it exists) and ``library`` (if given and
    present) must be owned by the current user and writable by neither group nor others.
    """
    folder = cache_dir()
    for path in (folder, library):
        if path is None:
            continue
        try:
            st = path.stat()
        except FileNotFoundError:
            continue
        except OSError as exc:
            raise ConfigError(path, "NEUROPLAN_CACHE", f"cannot check the compile cache: {exc.strerror or exc}") from None
        why = _untrusted(path, st)
        if why:
            raise ConfigError(path, "NEUROPLAN_CACHE", f"refusing the compile cache: {why}")


def _flags_for(name: str, size: int, flags: tuple[str, ...]) -> tuple[str, ...] | None:
    """The gcc flags for ``size`` bytes of generated C of ``name`` (None, with a warning: too
    large to pay, it stays interpreted)."""
    if size > HUGE_SOURCE_BYTES:
        _warn_fallback(name, f"{size / 1e6:.0f} MB of C, above the {HUGE_SOURCE_BYTES / 1e6:.0f} MB limit")
        return None
    if flags == FAST_FLAGS and size > LARGE_SOURCE_BYTES:
        return LARGE_FLAGS
    return flags


def _library(name: str, units: list[tuple[str, bytes, tuple[str, ...]]]) -> Path:
    """The cached shared library of C translation units ``(stem, source, flags)``, compiled
    one object per unit and linked (compiled now if it is not in the cache).

    The library is keyed by a hash of the sources and their flags, the CasADi version and
    (with -march=native) the CPU, and written atomically, so parallel workers may race
    safely. Raises OSError / SubprocessError when gcc fails."""
    h = hashlib.sha256(ca.__version__.encode())
    for stem, src, flags in units:
        h.update(stem.encode() + b"\0" + " ".join(flags).encode() + b"\0" + src)
        if any("native" in f for f in flags):
            h.update(_cpu_id().encode())
    so = cache_dir() / f"{name}-{h.hexdigest()[:16]}.so"
    check_cache(so)  # a library another user can write is never loaded
    if so.exists():
        return so
    so.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    # one compiler per library: a parallel worker that needs the same library waits for it
    # instead of compiling it too (on a cold cache the two workers of make reproduce otherwise
    # compiled most functions twice, 95 s of gcc for 51 s of distinct work)
    with open(so.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not so.exists():
                _compile_units(name, units, so)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return so


def compile_jobs() -> int:
    """How many gcc processes compile one library's units at once: NEUROPLAN_COMPILE_JOBS, else
    the cores this process may use."""
    env = os.environ.get("NEUROPLAN_COMPILE_JOBS", "")
    if env.strip().isdigit() and int(env) > 0:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _compile_units(name: str, units: list[tuple[str, bytes, tuple[str, ...]]], so: Path) -> None:
    """gcc: one object per unit (up to :func:`compile_jobs` at once), linked into ``so``
    (written atomically); a line on stderr says what is compiled, how large, and that it
    happens once per machine."""
    import resource
    from concurrent.futures import ThreadPoolExecutor

    t0 = time.perf_counter()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    size = sum(len(u[1]) for u in units)
    print(f"neuroplan: compiling {name} ({len(units)} functions, {size / 1e6:.1f} MB of C) into "
          f"{cache_dir()}: once per machine, then cached", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        def one(unit):
            stem, src, flags = unit
            c = Path(tmp, f"{stem}.c")
            c.write_bytes(src)
            o = c.with_suffix(".o")
            subprocess.run(["gcc", *flags, "-fPIC", "-c", str(c), "-o", str(o)], check=True, capture_output=True,
                           timeout=1200)
            return str(o)

        # the largest units first, so that the last one to start is not the longest
        order = sorted(units, key=lambda u: -len(u[1]))
        with ThreadPoolExecutor(max_workers=min(compile_jobs(), len(units))) as pool:
            objs = list(pool.map(one, order))
        out = Path(tmp, f"{name}.so")
        subprocess.run(["gcc", "-shared", *objs, "-o", str(out), "-lm"], check=True, capture_output=True, timeout=600)
        part = so.with_suffix(f".so.part{os.getpid()}")
        shutil.copyfile(out, part)
        os.chmod(part, 0o644)  # writable by its owner alone, whatever the umask (check_cache)
        os.replace(part, so)
    log = os.environ.get("NEUROPLAN_COMPILE_LOG")
    if log:  # one line per compiled library: what a cold cache costs (docs/guide/bench.md)
        try:
            with open(log, "a") as fh:
                ru = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = (ru.ru_utime - ru0.ru_utime) + (ru.ru_stime - ru0.ru_stime)
                fh.write(f"{name}\t{size}\t{time.perf_counter() - t0:.2f}\t{cpu:.2f}\n")
        except OSError as exc:  # the library is built: a log that cannot be written only warns
            print(f"neuroplan: warning: NEUROPLAN_COMPILE_LOG {log}: {exc.strerror or exc}", file=sys.stderr)


#: (owner, function, bytes) of every C source generated in this process, in order (``owner``:
#: 'problem' for :func:`compiled`, the solver's name for :func:`compiled_nlpsol`); the bench
#: reports the largest per horizon length from it
GENERATED: list[tuple[str, str, int]] = []


def _source(fn: ca.Function, comments: bool = True) -> bytes:
    """CasADi's generated C of one function (its own translation unit); ``comments`` False
    leaves out CasADi's comment per operation (a quarter of the stage-wise functions' source;
    the single-shooting functions keep them, so their cached libraries stay valid)."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False, "verbose": bool(comments)})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        return Path(tmp, f"{fn.name()}.c").read_bytes()


def compiled(fn: ca.Function, flags: tuple[str, ...] = ("-O1",), comments: bool = True) -> ca.Function:
    """The same function compiled to C by CasADi's code generator and gcc, cached on disk.

    The shared library is keyed by a hash of the generated source, so a change of model,
    weights, flags, CasADi version (or, with -march=native, CPU) compiles anew; compilation
    happens once per machine (with FAST_FLAGS about 40 s for the derivatives of a K = 20
    problem, a few seconds for fgh) and is written atomically, so parallel workers may race
    safely. Falls back to the interpreted function if compilation fails. ``comments``: see
    :func:`_source`.
    """
    name = fn.name()
    src = _source(fn, comments)
    GENERATED.append(("problem", name, len(src)))
    fl = _flags_for(name, len(src), flags)
    if fl is None:
        return fn
    try:
        so = _library(name, [(name, src, fl)])
    except (OSError, subprocess.SubprocessError) as exc:
        _warn_fallback(name, exc)
        return fn
    return ca.external(name, str(so))


def compiled_nlpsol(name: str, plugin: str, nlp: dict, opts: dict,
                    flags: tuple[str, ...] = FAST_FLAGS, comments: bool = True) -> ca.Function:
    """``ca.nlpsol(name, plugin, nlp, opts)`` whose functions are compiled C, cached on disk.

    The solver evaluates the functions it is built with (for IPOPT: f, g, grad f, the
    Jacobian of g and the Hessian of the Lagrangian, from CasADi's exact AD) through the
    same code generator and gcc as :func:`compiled`: one translation unit per function,
    flags by its size, linked with the oracle ``nlp`` into one library that
    ``nlpsol(name, plugin, library)`` loads. Same numbers as the interpreted solver
    (-ffp-contract=off); falls back to it, with a warning, when a function is too large to
    compile or gcc fails. The bench gives IPOPT this wherever CNO's functions are compiled,
    so neither solver is timed on CasADi's interpreter against the other's C."""
    ref = ca.nlpsol(name, plugin, nlp, opts)
    oracle = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
    units = []
    too_large = False
    for fn in [oracle] + [ref.get_function(k) for k in ref.get_function()]:
        src = _source(fn, comments)
        GENERATED.append((name, fn.name(), len(src)))  # every source, also after one too large (codegen.csv)
        fl = _flags_for(f"{name} ({fn.name()})", len(src), flags)
        too_large = too_large or fl is None
        units.append((fn.name(), src, fl))
    if too_large:
        return ref
    try:
        so = _library(f"nlpsol-{plugin}", units)  # one library for every solver of these functions
    except (OSError, subprocess.SubprocessError) as exc:
        _warn_fallback(name, exc)
        return ref
    return ca.nlpsol(name, plugin, str(so), opts)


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


def jit_enabled(jit: bool) -> bool:
    """Whether problem functions are compiled: ``problem.jit`` on, NEUROPLAN_JIT not 0, gcc found."""
    return bool(jit) and os.environ.get("NEUROPLAN_JIT", "1") != "0" and gcc_available()


def gcc_available() -> bool:
    """Whether gcc is on PATH; warns once when it is not (the functions stay interpreted)."""
    if shutil.which("gcc") is not None:
        return True
    _warn_fallback("problem functions", "gcc not found")
    return False
