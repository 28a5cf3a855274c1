"""Executors of studies (pfctl.sweep.executors): Dask, scheduler addresses, workers.

A real Dask scheduler and worker on loopback; real subprocesses and signals.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sweep_helpers import read_csv, study_file

from pfctl import sweep


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A real ``dask scheduler`` and ``dask worker`` on loopback, shut down afterwards."""
    dask = Path(sys.executable).parent / "dask"
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    logs = [open(tmp_path / n, "w") for n in ("scheduler.log", "worker.log")]
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], stdout=logs[0],
                              stderr=subprocess.STDOUT, env=env)]
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        procs.append(subprocess.Popen(
            [str(dask), "worker", addr, "--nworkers", "1", "--nthreads", "1",
             "--host", "127.0.0.1", "--no-dashboard", "--local-directory",
             str(tmp_path / "worker")], stdout=logs[1], stderr=subprocess.STDOUT, env=env))
        from distributed import Client

        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(1, timeout=60)
        yield addr
    finally:
        for pr in reversed(procs):
            pr.send_signal(signal.SIGINT)
        for pr in reversed(procs):
            try:
                pr.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pr.kill()
                pr.wait(timeout=10)
        for f in logs:
            f.close()


@pytest.mark.dask
@pytest.mark.slow
def test_dask_scheduler_gives_the_local_table(tmp_path, dask_cluster):
    text = """
base: base.yaml
set:
  simulation.t_final: 60.0
  simulation.plant.model: truth
  verify.envelope: false
grid:
  guidance.K2: [0.03, 0.05]
  simulation.plant.D_scale[1]: [0.8, 1.2]
batch_size: 1
"""
    # verify.envelope off: its level search, once per design in each of the two studies,
    # was 60 % of the CPU time; what travels through Dask (specs, designs, rows) is the
    # same, and the envelope's sweep columns are tested in tests/test_sweep_tasks.py
    p = study_file(tmp_path, text)
    local = sweep.run_study(p, tmp_path / "local", workers=2)
    remote = sweep.run_study(p, tmp_path / "dask", scheduler=dask_cluster)
    assert local["run"] == remote["run"] == 4 and remote["designs_solved"] == 2
    a, b = read_csv(tmp_path / "local" / "table.csv"), read_csv(tmp_path / "dask" / "table.csv")
    assert [r["scenario"] for r in a] == [r["scenario"] for r in b]
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for k in ra:
            try:
                x, y = float(ra[k]), float(rb[k])
            except ValueError:
                assert ra[k] == rb[k], k
            else:
                assert x == pytest.approx(y, rel=1e-7, abs=1e-9), k
    assert (tmp_path / "dask" / "heatmap.png").exists()


@pytest.mark.slow
def test_unreachable_scheduler_is_one_line(tmp_path, cli):
    p = study_file(tmp_path, "base: base.yaml\ngrid: {guidance.K2: [0.03]}\n")
    r = cli("sweep", p, "--out", tmp_path / "out", "--scheduler",
            f"tcp://127.0.0.1:{_free_port()}")
    assert r.exit_code == 2 and "cannot connect to the Dask scheduler" in r.stderr




@pytest.mark.parametrize("address", ["tcp://127.0.0.1:99999", "tcp://[::1", "http://x:1",
                                     "tcp://:8786"])
def test_bad_scheduler_address_is_one_line(tmp_path, cli, address):
    p = study_file(tmp_path, "base: base.yaml\ngrid: {guidance.K2: [0.03]}\n")
    r = cli("sweep", p, "--out", tmp_path / "out", "--scheduler", address)
    assert r.exit_code == 2, r.stdout + r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "--scheduler" in err and "internal" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.dask
def test_connect_timeout_bounds_a_silent_scheduler(tmp_path, pfctl_exe):
    """A port that accepts and never answers: --connect-timeout ends the wait."""
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    port = srv.getsockname()[1]
    held = []
    stop = threading.Event()

    def accept():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])  # accept, then stay silent
            except OSError:
                pass

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    p = study_file(tmp_path, "base: base.yaml\ngrid: {guidance.K2: [0.03]}\n")
    try:
        r = subprocess.run([str(pfctl_exe), "sweep", str(p), "--out", str(tmp_path / "out"),
                            "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout",
                            "2"], capture_output=True, text=True, timeout=60)
    finally:
        stop.set()
        th.join(5)
        for c in held:
            c.close()
        srv.close()
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "cannot connect to the Dask scheduler" in err
    assert held, "the client did connect to the silent port"


def test_workers_are_capped_at_the_cores(tmp_path, cli, monkeypatch):
    p = study_file(tmp_path, "base: base.yaml\ngrid: {guidance.K2: [0.03]}\n")
    n = sweep.default_workers() + 1
    monkeypatch.delenv("PFCTL_OVERSUBSCRIBE", raising=False)
    r = cli("sweep", p, "--out", tmp_path / "out", "--workers", n)
    assert r.exit_code == 2 and f"--workers {n}" in r.stderr and "core" in r.stderr
    assert "PFCTL_OVERSUBSCRIBE" in r.stderr
    assert not (tmp_path / "out").exists()
    monkeypatch.setenv("PFCTL_OVERSUBSCRIBE", "1")
    assert sweep.executors.check_workers(n) == n


def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_sigkill_of_the_sweep_leaves_no_worker_or_tracker(tmp_path, pfctl_exe):
    p = study_file(tmp_path, """
base: base.yaml
set:
  simulation.t_final: 400.0
grid:
  simulation.initial.y: [-60.0, -40.0, -20.0, 0.0, 20.0, 40.0]
batch_size: 1
""")
    proc = subprocess.Popen([str(pfctl_exe), "-q", "sweep", str(p), "--out",
                             str(tmp_path / "out"), "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kids: set[int] = set()
    try:
        deadline = time.time() + 90
        while time.time() < deadline and proc.poll() is None:
            kids |= _children(proc.pid)
            if len(kids) >= 3:  # the resource tracker and two workers
                break
            time.sleep(0.1)
        assert proc.poll() is None and len(kids) >= 3, kids
        time.sleep(0.5)
        kids |= _children(proc.pid)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    deadline = time.time() + 30
    while time.time() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    left = [k for k in kids if _alive(k)]
    for k in left:  # clean up before failing
        os.kill(k, signal.SIGKILL)
    assert not left, f"processes left behind after SIGKILL: {left}"
