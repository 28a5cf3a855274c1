"""Where tasks run, behind one :class:`concurrent.futures.Executor` interface.

- :class:`InlineExecutor`: in this process, at submission (``workers=1``).
- :class:`LocalPool`: a local :class:`~concurrent.futures.ProcessPoolExecutor`, created
  once per study; its workers are spawned with single-threaded BLAS, import the task
  modules once (initializer :func:`pfctl.sweep.tasks.warm_up`), stay warm across chunks
  and die with their parent (Linux ``PR_SET_PDEATHSIG``).
- :class:`DaskExecutor`: an existing Dask distributed cluster,
  ``distributed.Client(...).get_executor()``.

Each has ``capacity``, the number of tasks worth keeping in flight, and
``shutdown(wait, cancel_futures)``; cancelling stops the work already started.
"""

from __future__ import annotations

import os
import signal
import threading
from concurrent.futures import Executor, Future, ProcessPoolExecutor

from ..errors import InputError

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Set to 1 for the workers (unless set): the numerics are many small operations, and BLAS
threads spinning in several processes halve the throughput (measured)."""

OVERSUBSCRIBE_ENV = "PFCTL_OVERSUBSCRIBE"
"""Set to 1 to allow more local workers than cores."""


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_workers(workers: int) -> int:
    """``workers``, or InputError when it is over the cores (unless oversubscription is
    asked for with ``PFCTL_OVERSUBSCRIBE=1``)."""
    cores = default_workers()
    if workers > cores and os.environ.get(OVERSUBSCRIBE_ENV) != "1":
        raise InputError(f"--workers {workers}: this machine has {cores} core(s); a sweep is "
                         "CPU-bound, so more workers than cores only add memory (each worker "
                         f"holds ~60 MB) and no speed (set {OVERSUBSCRIBE_ENV}=1 to exceed)")
    return workers


class InlineExecutor(Executor):
    """Run each task at submission, in this process (``workers=1``)."""

    capacity = 1

    def submit(self, fn, /, *args, **kwargs):
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            fut.set_exception(exc)
        return fut


def _die_with_parent(parent: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (no-op elsewhere)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def _init_worker(parent: int) -> None:
    _die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    from .tasks import warm_up

    warm_up()


def _ready() -> bool:
    """A no-op task: it returns once the worker has started (and warmed up)."""
    return True


class LocalPool(ProcessPoolExecutor):
    """A local process pool: spawned, single-threaded BLAS, warm, dies with its parent.

    :meth:`start` spawns every worker at once (a process pool otherwise spawns one per
    submission that finds no idle worker, so the second worker would start, and spend its
    warm-up, only when the first chunk is submitted after the design)."""

    def __init__(self, workers: int):
        import multiprocessing

        self._saved = {v: os.environ.get(v) for v in BLAS_THREAD_VARS}
        for v in BLAS_THREAD_VARS:  # inherited by the workers spawned during the run
            os.environ.setdefault(v, "1")
        super().__init__(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                         initializer=_init_worker, initargs=(os.getpid(),))
        self.capacity = 2 * workers
        self._workers = workers

    def start(self) -> None:
        """Spawn (and warm up) every worker now, in the background: the caller expands
        the study and designs meanwhile."""
        for _ in range(self._workers):
            self.submit(_ready)

    def shutdown(self, wait=True, *, cancel_futures=False):
        if cancel_futures:  # interrupted: stop the workers (queued tasks too)
            procs = list((getattr(self, "_processes", None) or {}).values())
            for p in procs:
                if p.is_alive():
                    p.terminate()
            for p in procs:
                p.join(timeout=10)
        super().shutdown(wait=wait, cancel_futures=cancel_futures)
        for v, old in self._saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def parse_address(address: str) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp://host:port`` (or ``tls://``) address, or InputError."""
    from urllib.parse import urlsplit

    text = address if "://" in address else f"tcp://{address}"
    try:
        u = urlsplit(text)
        host, port = u.hostname, u.port
    except ValueError as exc:
        raise InputError(f"--scheduler {address}: not an address ({exc}); expected "
                         "tcp://host:port") from None
    if u.scheme not in ("tcp", "tls") or not host or not port:
        raise InputError(f"--scheduler {address}: expected tcp://host:port")
    return host, port


def _probe(address: str, host: str, port: int, timeout: float) -> None:
    """Fail fast (one line) when nothing listens at the address."""
    import socket

    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise InputError(f"cannot connect to the Dask scheduler at {address} "
                         f"({exc.strerror or exc})") from None


def _connect(address: str, timeout: float):
    """A ``distributed.Client``, or InputError when none answers within ``timeout`` [s].

    The client is made in a daemon thread joined with the timeout: a port that accepts but
    never speaks the Dask protocol otherwise holds ``Client()`` far beyond its own timeout.
    """
    import dask
    from distributed import Client

    box: dict = {}

    def make():
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout}s"}):
                box["client"] = Client(address, timeout=f"{timeout}s")
        except Exception as exc:  # noqa: BLE001 - any connection failure is one line
            box["error"] = exc

    th = threading.Thread(target=make, name="pfctl-dask-connect", daemon=True)
    th.start()
    th.join(timeout + 1.0)
    if "client" in box:
        return box["client"]
    if "error" in box:
        exc = box["error"]
        raise InputError(f"cannot connect to the Dask scheduler at {address} "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})"
                         if str(exc) else f"cannot connect to the Dask scheduler at "
                         f"{address} ({type(exc).__name__})")
    raise InputError(f"cannot connect to the Dask scheduler at {address}: no answer within "
                     f"{timeout:g} s (--connect-timeout)")


class DaskExecutor(Executor):
    """An existing Dask cluster through ``Client.get_executor()`` (concurrent.futures)."""

    def __init__(self, address: str, connect_timeout: float = 10.0):
        host, port = parse_address(address)
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise InputError("--scheduler needs dask[distributed] "
                             "(pip install 'pfctl[sweep]')") from None
        _probe(address, host, port, connect_timeout)
        self.client = _connect(address, connect_timeout)
        self._ex = self.client.get_executor(pure=False)
        threads = sum(self.client.nthreads().values()) or 1
        self.capacity = 2 * threads

    def submit(self, fn, /, *args, **kwargs):
        return self._ex.submit(fn, *args, **kwargs)

    def shutdown(self, wait=True, *, cancel_futures=False):
        try:
            if not cancel_futures:
                self._ex.shutdown(wait=wait)
        finally:
            self.client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None,
                  connect_timeout: float = 10.0) -> Executor:
    """The executor for a study: Dask at ``scheduler``, else ``workers`` local processes
    (default: all cores; inline for one)."""
    if scheduler:
        return DaskExecutor(scheduler, connect_timeout)
    nw = check_workers(workers or default_workers())
    return InlineExecutor() if nw <= 1 else LocalPool(nw)
