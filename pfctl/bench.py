"""``make bench``: timings as ratios against baselines measured in the same run.

Not a test: nothing here asserts a time. Prints design solve time, the 400 s circle
capture against a naive fixed-step Euler loop at 50 Hz (the way common marine simulators
integrate), the whole ``pfctl simulate --no-plot`` process, and the sweep engine when
present.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CIRCLE = ROOT / "configs" / "paper_circle.yaml"


def _median_time(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def naive_euler(loop, X0, t_final, rate=50.0):
    """The naive baseline: fixed-step explicit Euler at ``rate`` Hz in a Python loop, the
    way common marine simulators (e.g. the Python port of Fossen's MSS) run a vessel:
    each step evaluates the same closed loop and appends a row of signals to the log with
    ``np.vstack`` (one right-hand-side evaluation per step). Same right-hand side as pfctl, so the ratio measures the integration
    strategy (step count, logging), not a different model."""
    dt = 1.0 / rate
    X = X0.copy()
    sim_data = np.empty((0, 2 * X.size))
    for k in range(int(round(t_final * rate))):
        dX = loop.rhs(k * dt, X)
        sim_data = np.vstack([sim_data, np.concatenate([X, dX])])  # log state and rate
        X = X + dt * dX
    return X, sim_data


def main() -> None:
    from .design.synthesis import synthesize
    from .io.yamlspec import load_spec
    from .simulate import build_loop, integrate

    spec, _ = load_spec(CIRCLE)
    t_design, d = _median_time(lambda: synthesize(spec))
    print(f"design  paper_circle: {t_design:.3f} s wall (median of 3), "
          f"{d.attrs['solves']} LMI solves, solver time {d.attrs['solve_time']:.3f} s")

    loop = build_loop(spec, d)
    tf = spec.simulation.t_final
    t_sim, res = _median_time(lambda: integrate(loop, spec))
    _, X, status, _, stats = res
    i0 = spec.simulation.initial
    X0 = loop.initial_state(np.array([i0.x, i0.y, i0.psi]), np.array([i0.u, i0.v, i0.r]))
    t_naive, (Xn, _) = _median_time(lambda: naive_euler(loop, X0, tf), repeat=1)
    err = float(np.linalg.norm(Xn[:2] - X[-1, :2]))
    print(f"simulate {tf:.0f} s circle capture: {t_sim:.3f} s wall "
          f"({1e3 * t_sim / tf:.2f} ms per simulated s, {stats['nfev']} rhs evaluations, "
          f"{stats['method']}, {status})")
    print(f"baseline fixed-step Euler 50 Hz Python loop with per-step np.vstack logging: "
          f"{t_naive:.3f} s wall ({1e3 * t_naive / tf:.2f} ms per simulated s, "
          f"{int(tf * 50)} steps); final position differs by {err:.3f} m")
    print(f"ratio   naive / pfctl per simulated second: {t_naive / t_sim:.1f}x")

    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        exe = [sys.executable, "-m", "pfctl"]
        subprocess.run(exe + ["-q", "design", str(CIRCLE), "--out", str(run)], check=True)
        t_proc, _ = _median_time(lambda: subprocess.run(
            exe + ["-q", "simulate", str(run), "--no-plot"], check=True))
        t_help, _ = _median_time(lambda: subprocess.run(
            exe + ["--help"], check=True, stdout=subprocess.DEVNULL))
    print(f"process `pfctl simulate --no-plot`: {t_proc:.3f} s wall (median of 3)")
    print(f"process `pfctl --help`: {t_help:.3f} s wall (median of 3)")

    try:
        from .sweep import benchmark
    except ImportError:
        print("sweep   (no sweep engine installed)")
        return
    b = benchmark()
    print("sweep   " + ", ".join(f"{k}: {v:.3g}" if isinstance(v, float) else f"{k}: {v}"
                                 for k, v in b.items()))


if __name__ == "__main__":
    main()
