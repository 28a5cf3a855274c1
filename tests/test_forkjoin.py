"""pfctl.forkjoin: one call in a forked child, joined (real processes, no mocks), and its
use by ``synthesize(spec, concurrent=True)`` (the same design, bit for bit)."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import textwrap
import threading
import time
import warnings

import numpy as np
import pytest

from pfctl import forkjoin
from pfctl.errors import SpecError
from pfctl.forkjoin import ChildTraceback, deferred, fork_call

pytestmark = pytest.mark.skipif(not forkjoin.can_fork(), reason="fork_call forks on Linux")

PARENT = os.getpid()


@pytest.fixture(autouse=True)
def _no_other_thread():
    """fork_call forks only a process without other threads: under a thread of pytest's
    (``faulthandler_timeout``'s watchdog, a timeout plugin's) or numpy's BLAS pool
    (numpy loaded before conftest set it to one thread) these tests cannot fork."""
    if not _single_threaded(2.0):
        pytest.skip(f"{forkjoin.threads_alive()} threads in this process: fork_call does "
                    "not fork here")


def _reaped(pid: int) -> bool:
    """No child ``pid`` left, not even a zombie."""
    try:
        return os.waitpid(pid, os.WNOHANG) == (0, 0) and not os.path.exists(f"/proc/{pid}")
    except ChildProcessError:
        return True


def _in_child() -> bool:
    return os.getpid() != PARENT


def test_value_comes_back_from_the_child():
    p = fork_call(lambda a, b=0: (os.getpid(), a + b), 2, b=3)
    child = p.pid
    assert p.forked and child is not None
    assert p.result() == (child, 5) and not p.fell_back
    assert p.result() == (child, 5)  # remembered, not computed again
    assert p.pid is None and _reaped(child)


def test_child_exception_is_raised_in_the_parent():
    def fail():
        raise ValueError(f"boom {os.getpid() != PARENT}")

    p = fork_call(fail)
    with pytest.raises(ValueError, match="^boom True$") as info:
        p.result()
    assert not p.fell_back
    assert isinstance(info.value.__cause__, ChildTraceback)
    assert "in fail" in str(info.value.__cause__)  # the child's own traceback


@pytest.mark.parametrize("death", ["exit3", "sigkill"])
def test_child_that_dies_falls_back_to_the_parent(death):
    def fn():
        if _in_child():
            if death == "exit3":
                os._exit(3)
            os.kill(os.getpid(), signal.SIGKILL)
        return ("parent", os.getpid())

    p = fork_call(fn)
    pid = p.pid
    assert p.result() == ("parent", PARENT)
    assert p.fell_back and _reaped(pid)


def test_unpicklable_value_falls_back_to_the_parent():
    p = fork_call(lambda: (lambda: "child") if _in_child() else "parent")
    assert p.result() == "parent" and p.fell_back


class _Unpicklable(Exception):
    """An exception whose ``__init__`` does not take its args back (unpickling fails)."""

    def __init__(self, a, b):
        super().__init__(f"{a} {b}")


def test_exception_that_does_not_unpickle_is_raised_by_the_parent():
    """The parent computes, and raises the same error itself."""

    def fn():
        raise _Unpicklable("refused in child", _in_child())

    p = fork_call(fn)
    with pytest.raises(_Unpicklable, match="refused in child False"):
        p.result()
    assert p.fell_back


def test_spec_error_comes_back_from_the_child():
    """SpecError pickles by its own arguments: a bad spec's error is the child's, with its
    key path, message and source (no second validation in the parent)."""

    def fn():
        raise SpecError("design.mu", f"refused in child={_in_child()}", "c.yaml")

    with fork_call(fn) as p:
        with pytest.raises(SpecError) as err:
            p.result()
    assert not p.fell_back and str(err.value) == "c.yaml: design.mu: refused in child=True"
    assert (err.value.path, err.value.message, err.value.source) == (
        "design.mu", "refused in child=True", "c.yaml")


def test_result_larger_than_the_pipe_buffer():
    big = np.random.default_rng(0).standard_normal(300_000)  # 2.4 MB, the pipe holds 64 KiB
    p = fork_call(lambda: (big * 2.0, b"x" * (3 << 20)))
    arr, raw = p.result()
    assert np.array_equal(arr, big * 2.0) and raw == b"x" * (3 << 20)
    assert not p.fell_back


def test_warnings_of_the_child_reach_the_parent():
    def fn():
        warnings.warn(f"from child={_in_child()}", RuntimeWarning, stacklevel=1)
        return 1

    with pytest.warns(RuntimeWarning, match="from child=True"):
        assert fork_call(fn).result() == 1


def test_child_ignores_sigint():
    def fn():
        os.kill(os.getpid(), signal.SIGINT)  # the whole foreground group gets a Ctrl-C
        return os.getpid()

    p = fork_call(fn)
    try:
        pid = p.result()
    except KeyboardInterrupt:  # the child's handler raised it (delivered as its error)
        pytest.fail("the child did not ignore SIGINT")
    assert pid != PARENT and not p.fell_back


@pytest.mark.parametrize("leave", [RuntimeError, KeyboardInterrupt])
def test_leaving_without_result_kills_and_reaps_the_child(leave):
    start = time.monotonic()
    with pytest.raises(leave):
        with fork_call(time.sleep, 600) as p:
            pid = p.pid
            raise leave("the parent's own part failed")
    assert time.monotonic() - start < 60  # killed, not waited for (it sleeps 600 s)
    assert p.pid is None and _reaped(pid)
    p.cancel()  # idempotent


def test_cancel_after_result_is_harmless():
    with fork_call(int, "7") as p:
        assert p.result() == 7
    assert p.result() == 7


def test_deferred_computes_in_the_parent():
    p = deferred(lambda k: (os.getpid(), k), k=4)
    assert not p.forked and p.pid is None
    assert p.result() == (PARENT, 4)


def _single_threaded(timeout: float = 10.0) -> bool:
    """Wait until this process has one thread again (a joined thread's OS task may
    linger a moment in ``/proc/self/task``)."""
    end = time.monotonic() + timeout
    while forkjoin.threads_alive() > 1:
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


def test_not_forked_beside_other_threads():
    """A forked child would have only the calling thread (a lock held by another one never
    released there): with another thread running, computed in the parent."""
    release = threading.Event()
    other = threading.Thread(target=release.wait, daemon=True)
    other.start()
    try:
        p = fork_call(os.getpid)
        assert not p.forked and p.result() == PARENT
    finally:
        release.set()
        other.join()
    assert _single_threaded()
    with fork_call(os.getpid) as p:
        assert p.forked and p.result() != PARENT


def test_not_forked_beside_native_threads():
    """Threads Python does not know of count too (OpenBLAS's pool with
    ``OPENBLAS_NUM_THREADS=2``: ``/proc/self/task``), and a profiler: computed in the
    parent."""
    script = textwrap.dedent("""
        import cProfile, os
        import numpy  # OpenBLAS starts its pool here
        from pfctl.forkjoin import fork_call, threads_alive
        p = fork_call(os.getpid)
        print(threads_alive() > 1, p.forked, p.result() == os.getpid())
    """)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, timeout=60, env=env).stdout.split()
    assert out == ["True", "False", "True"]
    prof = textwrap.dedent("""
        import cProfile, os
        from pfctl.forkjoin import fork_call
        cProfile.run("p = fork_call(os.getpid)", os.devnull)
        print(p.forked, p.result() == os.getpid())
    """)
    out = subprocess.run([sys.executable, "-c", prof], capture_output=True, text=True,
                         check=True, timeout=60).stdout.split()
    assert out == ["False", "True"]


def test_dropped_pending_leaves_no_fd_and_no_child():
    """A :class:`Pending` dropped without ``result()`` or ``cancel()`` closes its pipe and
    kills and reaps its child when collected."""
    import gc

    fds = len(os.listdir("/proc/self/fd"))
    pids = []
    for _ in range(5):
        p = fork_call(time.sleep, 600)
        pids.append(p.pid)
        del p
    gc.collect()
    assert len(os.listdir("/proc/self/fd")) == fds
    assert all(_reaped(pid) for pid in pids)


def test_bad_pfctl_jobs_is_one_line_exit_2(tmp_path, circle_config):
    out = tmp_path / "run"
    env = {**os.environ, "PFCTL_JOBS": "two"}
    proc = subprocess.run([os.path.join(os.path.dirname(sys.executable), "pfctl"), "design",
                           str(circle_config), "--out", str(out)], capture_output=True,
                          text=True, env=env, timeout=120)
    assert proc.returncode == 2 and not out.exists()
    assert proc.stderr.splitlines() == ["pfctl: error: environment variable PFCTL_JOBS='two': "
                                        "expected a positive integer below 1000000 (1: "
                                        "design in one process)"]


def test_child_never_runs_the_parents_exit_paths(tmp_path):
    """Buffered output printed once (flushed before the fork), the caller's ``finally``
    and atexit handlers run once (the child ends with os._exit)."""
    log = tmp_path / "atexit.log"
    script = textwrap.dedent(f"""
        import atexit, sys
        from pfctl.forkjoin import fork_call
        atexit.register(lambda: open({str(log)!r}, "a").write("atexit\\n"))
        sys.stdout.write("before\\n")  # block-buffered: stdout is a pipe
        def child():
            print("child", flush=True)
            return 7
        try:
            p = fork_call(child)
            print(p.result())
        finally:
            print("finally")
    """)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, timeout=60, env=env)
    assert out.stdout.splitlines() == ["before", "child", "7", "finally"]
    assert log.read_text() == "atexit\n"


def test_fork_refused_computes_in_the_parent():
    """At the process limit fork raises OSError (EAGAIN): computed in the parent."""
    script = textwrap.dedent("""
        import os, resource
        from pfctl.forkjoin import fork_call
        resource.setrlimit(resource.RLIMIT_NPROC, (0, 0))
        try:
            pid = os.fork()
        except OSError:
            p = fork_call(os.getpid)
            print("refused", p.forked, p.result() == os.getpid())
        else:
            if pid == 0:
                os._exit(0)
            os.waitpid(pid, 0)
            print("allowed")
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, timeout=60).stdout.split()
    if out == ["allowed"]:
        pytest.skip("the process limit is not enforced for this user (root)")
    assert out == ["refused", "False", "True"]


# --- synthesize(spec, concurrent=True): the design the serial path gives, bit for bit ----

TIMINGS = {"solve_time"}
"""Attributes that are wall times of the solves, different on every run."""


def _assert_same_design(a, b):
    assert list(a.attrs) == list(b.attrs)  # the same keys, in the same order
    for k, v in a.attrs.items():
        if k not in TIMINGS:
            assert type(v) is type(b.attrs[k]) and np.array_equal(v, b.attrs[k]), k
    for name in ("M", "B_u", "B", "vertices", "D", "A", "W", "K", "P", "Kz", "Kz_law",
                 "M_vertices", "B_vertices"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.certificate.keys() == b.certificate.keys()
    for k, v in a.certificate.items():
        assert np.array_equal(v, b.certificate[k]), k


@pytest.mark.parametrize("name", [
    "paper_circle",  # thrusters, the whole loop's lag certificate
    "current_circle",  # the current law: velocity-loop lag certificate only
    pytest.param("uncertain_inertia", marks=pytest.mark.slow),  # descriptor form, ~2 s
])
def test_concurrent_synthesis_is_the_serial_one(name, config_design):
    from pfctl.design.synthesis import synthesize

    spec, serial = config_design(name)
    assert any(k.startswith("lag_") for k in serial.attrs)  # the child had work to do
    if not _single_threaded():
        pytest.skip("another thread runs in this process: synthesize would not fork")
    before = _children_cpu()
    concurrent = synthesize(spec, concurrent=True)
    assert _children_cpu() > before  # a child ran, and was reaped
    _assert_same_design(serial, concurrent)


def _children_cpu() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def test_spare_cpu_counts_this_process():
    assert not forkjoin.spare_cpu(1)  # this process is running: no idle CPU of one
    assert forkjoin.spare_cpu(10**6)


def test_design_jobs(monkeypatch):
    from pfctl.errors import InputError
    from pfctl.workflows import JOBS_ENV, design_concurrently, design_jobs

    monkeypatch.delenv(JOBS_ENV, raising=False)
    assert design_jobs() is None
    assert isinstance(design_concurrently(), bool)  # cores and an idle one decide
    monkeypatch.setenv(JOBS_ENV, "1")
    assert design_jobs() == 1 and not design_concurrently()
    monkeypatch.setenv(JOBS_ENV, "2")
    assert design_jobs() == 2 and design_concurrently()  # asked for: whatever the load
    monkeypatch.setenv(JOBS_ENV, " 2 ")
    assert design_jobs() == 2
    monkeypatch.setenv(JOBS_ENV, " ")
    assert design_jobs() is None  # empty: unset
    for bad in ("0", "two", "-2", "+2", "2.0", "\u0662", "99999999999999999999"):
        monkeypatch.setenv(JOBS_ENV, bad)
        with pytest.raises(InputError, match="expected a positive integer"):
            design_jobs()


def test_a_copy_of_a_pending_in_another_child_leaves_it_alone():
    """A later fork's child holds a copy of an unjoined :class:`Pending`: cancelling or
    collecting that copy there (``__del__``) must not kill its sibling."""
    with fork_call(lambda: (time.sleep(0.5), os.getpid())[1]) as first:
        def drop_the_copy():
            first.__del__()  # what the collector does to a dropped copy
            first.cancel()
            return "dropped"

        assert fork_call(drop_the_copy).result() == "dropped"
        assert first.result() not in (None, PARENT) and not first.fell_back


def test_fork_refused_in_process_computes_in_the_parent(monkeypatch):
    """``os.fork`` raising (EAGAIN at the process limit; root is exempt from the limit of
    the test above): computed in the parent, no fd left open."""
    import errno

    def refused():
        raise OSError(errno.EAGAIN, "Resource temporarily unavailable")

    fds = len(os.listdir("/proc/self/fd"))
    monkeypatch.setattr(os, "fork", refused)
    p = fork_call(os.getpid)
    assert not p.forked and p.result() == PARENT
    assert len(os.listdir("/proc/self/fd")) == fds


def test_spare_cpu_reads_the_cgroup_quota(tmp_path, monkeypatch):
    """``cpu.max`` of this process's cgroup or a parent: ``max``, no file or garbage is no
    quota; a quota below two CPUs means no spare one, whatever ``/proc/loadavg`` says."""
    with open("/proc/self/cgroup", encoding="ascii") as f:
        rel = next((ln.split(":", 2)[2].strip() for ln in f if ln.startswith("0::")), "/")
    own = tmp_path.joinpath(*[p for p in rel.split("/") if p])
    own.mkdir(parents=True, exist_ok=True)
    monkeypatch.setattr(forkjoin, "CGROUP_ROOT", str(tmp_path))
    cpu_max = own / "cpu.max"
    assert forkjoin.cgroup_cpus() == float("inf")  # no file
    for text, cpus in (("max 100000\n", float("inf")), ("50000 100000\n", 0.5),
                       ("250000 100000\n", 2.5), ("x y\n", float("inf")),
                       ("100000 0\n", float("inf"))):
        cpu_max.write_text(text)
        assert forkjoin.cgroup_cpus() == cpus, text
    cpu_max.write_text("150000 100000\n")
    assert not forkjoin.spare_cpu(64)  # 1.5 CPUs: no second one to fork onto
    if own != tmp_path:  # a parent's quota binds too
        cpu_max.write_text("max 100000\n")
        (tmp_path / "cpu.max").write_text("100000 100000\n")
        assert forkjoin.cgroup_cpus() == 1.0


# --- the spec validated in a child while pfctl design imports its numerics ---------------

def test_spec_validated_beside_imports_is_the_spec(tmp_path, circle_config):
    """:func:`pfctl.workflows.load_spec_beside_imports`: the validated spec and text of
    :func:`load_spec` (every field and the fields set: the stored form design.h5 keeps),
    validated in a child; a bad spec's error is the same line."""
    from pfctl import specstore
    from pfctl.workflows import load_spec, load_spec_beside_imports

    if not _single_threaded():
        pytest.skip("another thread runs in this process: the spec would not fork")
    before = _children_cpu()
    spec, text = load_spec_beside_imports(circle_config)
    assert _children_cpu() > before  # validated in a child, reaped
    ref, ref_text = load_spec(circle_config)
    assert text == ref_text and spec == ref
    assert specstore.dumps(spec, text) == specstore.dumps(ref, ref_text)
    bad = tmp_path / "bad.yaml"
    bad.write_text(circle_config.read_text().replace("radius: 300.0", "radius: -300.0", 1))
    errors = []
    for load in (load_spec_beside_imports, load_spec):
        with pytest.raises(SpecError) as err:
            load(bad)
        errors.append((type(err.value), str(err.value)))
    assert errors[0] == errors[1]


def test_concurrent_design_file_is_the_serial_one(tmp_path, circle_config):
    """``pfctl design`` with ``PFCTL_JOBS=2`` (spec validated in a child, lag certificate
    in another) writes the design.h5 of ``PFCTL_JOBS=1``: every dataset and attribute
    but the solve times; and the same error line for a bad spec."""
    import h5py

    exe = os.path.join(os.path.dirname(sys.executable), "pfctl")
    files = {}
    for jobs in ("1", "2"):
        out = tmp_path / f"j{jobs}"
        env = {**os.environ, "PFCTL_JOBS": jobs}
        subprocess.run([exe, "-q", "design", str(circle_config), "--out", str(out)],
                       check=True, env=env, timeout=300)
        with h5py.File(out / "design.h5", "r") as f:
            g = f["design"]
            files[jobs] = ({k: v for k, v in g.attrs.items() if k not in TIMINGS},
                           {k: g[k][()] for k in g})
    (a1, d1), (a2, d2) = files["1"], files["2"]
    assert list(a1) == list(a2) and list(d1) == list(d2)
    for k in a1:
        assert np.array_equal(a1[k], a2[k]), k
    for k in d1:
        assert np.array_equal(d1[k], d2[k]), k
    bad = tmp_path / "bad.yaml"
    bad.write_text(circle_config.read_text().replace("radius: 300.0", "radius: -300.0", 1))
    lines = {}
    for jobs in ("1", "2"):
        proc = subprocess.run([exe, "design", str(bad), "--out", str(tmp_path / "bad")],
                              capture_output=True, text=True, timeout=120,
                              env={**os.environ, "PFCTL_JOBS": jobs})
        lines[jobs] = (proc.returncode, proc.stdout, proc.stderr)
    assert lines["1"] == lines["2"] and lines["2"][0] == 2
    assert lines["2"][2].count("\n") == 1 and not (tmp_path / "bad").exists()
