"""Where cases run: one small ``concurrent.futures.Executor`` per backend.

In the manner of pymoo's parallelization helpers, every backend is a plain
:class:`concurrent.futures.Executor` (``submit`` returns a ``concurrent.futures.Future``), so
the sweep and experiment drivers contain no backend-specific code:

* ``serial``  — :class:`SerialExecutor`: runs each call in the calling thread, inside
  ``submit`` (the returned future is already done). No processes, easiest to debug.
* ``process`` — :class:`ProcessExecutor`: a ``ProcessPoolExecutor`` on the ``spawn`` context,
  one worker per core by default, BLAS/OpenMP thread counts pinned to 1 in the workers
  (set in the parent's environment while workers are spawned, since numpy reads them when
  it is first imported, which in a spawned worker happens before any initializer runs).
  Workers ignore SIGINT (the driver decides what a Ctrl-C means) and die with the driver,
  even when it is killed by SIGKILL: on Linux the kernel sends them SIGKILL when it dies
  (``prctl(PR_SET_PDEATHSIG)``, :func:`die_with_parent`), elsewhere a watchdog thread sees
  the parent change within a second. The progress of running cases comes back through a
  plain ``multiprocessing`` queue handed to the workers when they start, not through a
  ``Manager``: a manager is a server process of its own, which outlived a killed driver
  (re-parented to init, and holding multiprocessing's resource tracker alive with it;
  issue 38). With the workers gone, the resource tracker sees its pipe close and exits too,
  so a killed sweep leaves no process behind.
* ``dask``    — :class:`DaskExecutor`: ``distributed.Client(...).get_executor()`` on an
  existing cluster (``scheduler="tcp://HOST:PORT"``) or on a ``LocalCluster`` of
  ``dask_local`` single-threaded worker processes on this machine. Dask is optional: asking
  for it without ``distributed`` installed raises :class:`~neuroplan.config.ConfigError`.
  On a remote cluster the output folder must be on a file system every worker sees (the
  workers write the run folders). A local cluster's scheduler and nannies are threads of
  the driver; its worker processes hold a pipe from it and exit at once when it closes
  (``distributed.process.AsyncProcess``), so a killed driver leaves none behind either
  (tests/test_orphans.py).

Calls must take and return plain data (the resolved case dict, the metrics dict), never
solver objects. Every executor here also has ``workers`` (how many calls it runs at once,
for bounded submission) and ``abandon()`` (stop now: drop queued calls and stop running
ones; run folders are written atomically, so nothing half-written is left).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import importlib.util
import logging
import multiprocessing as mp
import os
import signal
import sys
import threading
import time

from ..config import ConfigError

#: backends of :func:`make_executor`
KINDS = ("process", "serial", "dask")
#: BLAS/OpenMP thread counts pinned to 1 inside workers (one worker per core)
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS")
#: the ``file`` part of errors about executor options
_WHERE = "command line"


# ----------------------------------------------------------------------------- serial
class SerialExecutor(cf.Executor):
    """Runs every call at once in the calling thread; ``submit`` returns a done future.

    An exception of the call is stored in the future; ``KeyboardInterrupt`` and other
    non-``Exception`` errors are stored too and then re-raised, so Ctrl-C stops the caller.
    """

    workers = 1

    def __init__(self) -> None:
        self._shutdown = False

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        if self._shutdown:
            raise RuntimeError("cannot schedule new futures after shutdown")
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            result = fn(*args, **kwargs)
        except Exception as exc:
            fut.set_exception(exc)
        except BaseException as exc:
            fut.set_exception(exc)
            raise
        else:
            fut.set_result(result)
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._shutdown = True

    def abandon(self) -> None:
        self.shutdown()


# ----------------------------------------------------------------------------- process
@contextlib.contextmanager
def pinned_threads():
    """Temporarily set :data:`THREAD_VARS` to 1 in this process's environment (what spawned
    children inherit)."""
    saved = {v: os.environ.get(v) for v in THREAD_VARS}
    os.environ.update({v: "1" for v in THREAD_VARS})
    try:
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


@contextlib.contextmanager
def _preserved_environ():
    """Undo changes to this process's environment on exit (a Dask Nanny sets its
    ``pre-spawn-environ`` in the parent's environment for good)."""
    saved = dict(os.environ)
    try:
        yield
    finally:
        for k in set(os.environ) - set(saved):
            os.environ.pop(k, None)
        for k, v in saved.items():
            if os.environ.get(k) != v:
                os.environ[k] = v


#: exit status of a worker that finds its driver gone
EXIT_ORPHANED = 70
#: prctl option (linux/prctl.h)
_PR_SET_PDEATHSIG = 1
#: the progress queue of this worker process (set by :func:`init_worker`; None elsewhere)
_PROGRESS_QUEUE = None


def _watch_parent(parent_pid: int, period_s: float = 0.5) -> None:
    while True:
        time.sleep(period_s)
        if os.getppid() != parent_pid:
            os._exit(EXIT_ORPHANED)  # the driver is gone: stop now (a half-built temp folder is ignored)


def die_with_parent(parent_pid: int) -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux
    ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` through ctypes); exit at once if the parent is already
    gone (it may have died before the request). Returns whether the request was made.

    The signal comes when the parent *thread* that started this process ends: process-pool
    workers are started by ``submit`` in the driver's thread running the cases, which
    outlives the pool. A worker killed this way may leave a hidden temp folder, which every
    reader ignores and the next start removes.
    """
    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:
        os._exit(EXIT_ORPHANED)
    return armed


def init_worker(parent_pid: int | None = None, progress_queue=None) -> None:
    """Initializer of process-pool workers: threads pinned, SIGINT ignored, death with the
    parent (:func:`die_with_parent`, plus a watchdog thread where the kernel cannot do it),
    and the driver's progress queue (:func:`worker_progress_queue`)."""
    global _PROGRESS_QUEUE
    os.environ.update({v: "1" for v in THREAD_VARS})
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None and not die_with_parent(parent_pid):
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="parent-watch").start()
    if progress_queue is not None:
        progress_queue.cancel_join_thread()  # never wait at exit for progress nobody reads any more
    _PROGRESS_QUEUE = progress_queue


def worker_progress_queue():
    """The driver's progress queue in a process-pool worker (None in any other process)."""
    return _PROGRESS_QUEUE


class ProcessExecutor(cf.ProcessPoolExecutor):
    """``ProcessPoolExecutor`` on the ``spawn`` context, ``jobs`` workers (default: one per
    core), BLAS/OpenMP threads pinned to 1 in the workers (see module docstring).

    ``progress``: give the workers a ``multiprocessing`` queue (``progress_queue``, which only
    the driver reads) for the progress of running cases; see :func:`worker_progress_queue`.
    """

    def __init__(self, jobs: int | None = None, progress: bool = False) -> None:
        self.workers = max(1, int(jobs or os.cpu_count() or 1))
        ctx = mp.get_context("spawn")
        self.progress_queue = ctx.Queue() if progress else None
        super().__init__(max_workers=self.workers, mp_context=ctx,
                         initializer=init_worker, initargs=(os.getpid(), self.progress_queue))

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        with pinned_threads():  # workers are spawned on demand, inside submit
            return super().submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        super().shutdown(wait=wait, cancel_futures=cancel_futures)
        if self.progress_queue is not None and wait:
            with contextlib.suppress(Exception):
                self.progress_queue.close()

    def abandon(self) -> None:
        procs = list((getattr(self, "_processes", None) or {}).values())
        for p in procs:
            with contextlib.suppress(Exception):
                p.terminate()
        self.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            with contextlib.suppress(Exception):
                p.join(5)
        if self.progress_queue is not None:
            with contextlib.suppress(Exception):
                self.progress_queue.close()


# ----------------------------------------------------------------------------- dask
def dask_available() -> bool:
    try:
        return importlib.util.find_spec("distributed") is not None
    except (ImportError, ValueError):
        return False


_NO_DASK = "dask is not installed (pip install 'neuroplan[dask]', or use --executor process)"


class DaskExecutor(cf.Executor):
    """``distributed.Client(...).get_executor()``: an existing cluster at ``scheduler`` or a
    ``LocalCluster`` of ``n_workers`` single-threaded worker processes (``processes=True``).

    ``shutdown`` closes the client, and the cluster if this executor started it.
    """

    def __init__(self, scheduler: str | None = None, n_workers: int | None = None,
                 connect_timeout_s: float = 20.0) -> None:
        try:
            import distributed
        except ImportError:
            raise ConfigError(_WHERE, "--executor dask", _NO_DASK) from None
        self._cluster = None
        self._client = None
        try:
            if scheduler is None:
                with _preserved_environ():
                    self._cluster = distributed.LocalCluster(
                        n_workers=int(n_workers or os.cpu_count() or 1), threads_per_worker=1, processes=True,
                        dashboard_address=None, silence_logs=logging.CRITICAL, env={v: "1" for v in THREAD_VARS})
                self._client = distributed.Client(self._cluster)
            else:
                self._client = distributed.Client(scheduler, timeout=connect_timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            self._close()
            what = f"cannot connect to {scheduler}" if scheduler else "cannot start a local Dask cluster"
            raise ConfigError(_WHERE, "--scheduler" if scheduler else "--dask-local",
                              f"{what}: {type(exc).__name__}: {exc}") from None
        self._executor = self._client.get_executor(pure=False)

    @property
    def client(self):
        return self._client

    @property
    def workers(self) -> int:
        """Worker threads in the cluster now (at least 1; re-read on every access)."""
        try:
            return max(1, sum(self._client.nthreads().values()))
        except Exception:
            return 1

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        return self._executor.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._client is None:
            return
        with contextlib.suppress(Exception):
            self._executor.shutdown(wait=wait and not cancel_futures)
        self._close()

    def abandon(self) -> None:
        self.shutdown(wait=False, cancel_futures=True)

    def _close(self) -> None:
        for obj in (self._client, self._cluster):
            if obj is not None:
                with contextlib.suppress(Exception):
                    obj.close()
        self._client = self._cluster = None


# ----------------------------------------------------------------------------- factory
def check_executor(kind: str, jobs: int | None = None, scheduler: str | None = None,
                   dask_local: int | None = None) -> None:
    """Refuse bad executor options (ConfigError) without starting anything."""
    if kind not in KINDS:
        raise ConfigError(_WHERE, "--executor", f"unknown executor {kind!r} (known: {', '.join(KINDS)})")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ConfigError(_WHERE, "--jobs", f"must be a whole number >= 1, got {jobs!r}")
    if dask_local is not None and (isinstance(dask_local, bool) or not isinstance(dask_local, int) or dask_local < 1):
        raise ConfigError(_WHERE, "--dask-local", f"must be a whole number >= 1, got {dask_local!r}")
    if kind != "dask":
        if scheduler is not None:
            raise ConfigError(_WHERE, "--scheduler", "needs --executor dask")
        if dask_local is not None:
            raise ConfigError(_WHERE, "--dask-local", "needs --executor dask")
        return
    if scheduler is not None and dask_local is not None:
        raise ConfigError(_WHERE, "--scheduler", "give either --scheduler or --dask-local, not both")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ConfigError(_WHERE, "--scheduler", f"expected an address such as tcp://HOST:8786, got {scheduler!r}")
    if not dask_available():
        raise ConfigError(_WHERE, "--executor dask", _NO_DASK)


def make_executor(kind: str = "process", jobs: int | None = None, scheduler: str | None = None,
                  dask_local: int | None = None, progress: bool = False) -> cf.Executor:
    """The executor of backend ``kind`` (``process`` | ``serial`` | ``dask``).

    ``jobs``: process workers (default: one per core); for ``dask`` without ``scheduler`` or
    ``dask_local`` it is the size of the local cluster. ``scheduler``: address of an existing
    Dask cluster. ``dask_local``: workers of a LocalCluster on this machine. ``progress``: a
    process pool gets a progress queue (``progress_queue``). Bad options, or
    ``dask`` without Dask installed, raise :class:`~neuroplan.config.ConfigError`.
    """
    check_executor(kind, jobs, scheduler, dask_local)
    if kind == "serial":
        return SerialExecutor()
    if kind == "process":
        return ProcessExecutor(jobs, progress=progress)
    return DaskExecutor(scheduler, dask_local or jobs or os.cpu_count() or 1)


def executor_workers(executor: cf.Executor) -> int:
    """How many calls ``executor`` runs at once (its ``workers``, else 1)."""
    n = getattr(executor, "workers", None)
    if n is None:
        n = getattr(executor, "_max_workers", 1)
    return max(1, int(n))


def abandon(executor: cf.Executor) -> None:
    """Stop ``executor`` now (its ``abandon()``, else ``shutdown(wait=False, cancel_futures=True)``)."""
    stop = getattr(executor, "abandon", None)
    if stop is not None:
        stop()
    else:
        executor.shutdown(wait=False, cancel_futures=True)
