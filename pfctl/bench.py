"""``make bench``: timings as ratios against baselines measured in the same run.

Not a test: nothing here asserts a time. Every figure is a median of :data:`REPEAT`
runs and is printed against a baseline measured in the same run: a fixed numpy loop
(:func:`baseline_loop`), the process floor ``python -c "import numpy, h5py"`` for whole
processes, and the arithmetic floor of one rhs evaluation (:func:`python_floor`,
:func:`numpy_floor`). Prints the design, the 400 s circle capture against a naive
fixed-step Euler loop at 50 Hz (the way common marine simulators integrate; logging into
a preallocated array) with the fair ratio (pfctl's kernel on both sides) and its
breakdown, the same run on the compiled engine (:mod:`pfctl.ode_jit`, what sweeps use)
against the naive loop (with the scalar kernel, and compiled too), the whole ``pfctl
design`` / ``simulate --no-plot`` / ``--help`` processes, and the sweep engines.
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


def _median_time(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _paired(fn_a, fn_b, repeat=5):
    """Both sides of a ratio, run alternately (``repeat`` timed runs each), so a change of
    the machine's load falls on both: ``((wall_a, cpu_a), (wall_b, cpu_b), out_a,
    out_b)``, medians [s]. Each timed run follows an untimed run of the same side, so both
    are timed warm: right after the other side, the first run of a short side pays for the
    caches and branch predictors the other left cold (the compiled engine's 0.4 ms run
    took 0.8 ms after the naive loop), which the long side amortizes. The CPU time is this
    thread's (``time.thread_time``: both sides run on it), which a loaded machine does not
    inflate; wall medians favour the shorter side there (a run of 0.5 ms often fits
    between two preemptions, one of 0.1 s never does)."""
    runs = ([], []), ([], [])
    outs = [None, None]
    for _ in range(repeat):
        for k, fn in enumerate((fn_a, fn_b)):
            fn()
            c0, t0 = time.thread_time(), time.perf_counter()
            outs[k] = fn()
            runs[k][0].append(time.perf_counter() - t0)
            runs[k][1].append(time.thread_time() - c0)
    (wa, ca), (wb, cb) = ((statistics.median(w), statistics.median(c)) for w, c in runs)
    return (wa, ca), (wb, cb), outs[0], outs[1]


def naive_euler(rhs, X0, t_final, rate=50.0, timed=False):
    """The naive baseline: fixed-step explicit Euler at ``rate`` Hz in a Python loop, the
    way common marine simulators (e.g. the Python port of Fossen's MSS) run a vessel:
    each step evaluates the right-hand side once and logs state and rate into a
    preallocated array (a fair log: not a per-step ``np.vstack``, which is quadratic).
    :func:`main` gives it the straightforward array-based reference ``ClosedLoop.rhs``
    and pfctl's scalar kernel (the fair comparison: same rhs on both sides).

    ``timed``: also clock every rhs call (two ``perf_counter`` calls a step, a few
    percent of the loop: only the breakdown's instrumented runs, never a ratio's).

    Returns ``(X_final, log, seconds spent inside rhs or None)``."""
    dt = 1.0 / rate
    X = X0.copy()
    n = int(round(t_final * rate))
    sim_data = np.empty((n, 2 * X.size))
    if not timed:
        for k in range(n):
            dX = rhs(k * dt, X)
            sim_data[k, :X.size] = X
            sim_data[k, X.size:] = dX
            X = X + dt * dX
        return X, sim_data, None
    in_rhs = 0.0
    clock = time.perf_counter
    for k in range(n):
        t0 = clock()
        dX = rhs(k * dt, X)
        in_rhs += clock() - t0
        sim_data[k, :X.size] = X
        sim_data[k, X.size:] = dX
        X = X + dt * dX
    return X, sim_data, in_rhs


REPEAT = 5
"""Every timed figure is the median of this many runs, on both sides of a ratio."""
FLOOR_FLOPS = 480
FLOOR_TRANSCENDENTAL = 16
"""Arithmetic of one closed-loop rhs evaluation (issue 16): ~480 floating-point
operations and 16 transcendental calls."""


def baseline_loop() -> float:
    """A fixed numpy workload timed alongside every figure, so that a loaded machine
    scales both [s]: 400 passes of ``sin`` and an affine map over 2e5 doubles."""
    a = np.random.default_rng(0).random(200_000)
    t0 = time.perf_counter()
    for _ in range(400):
        a = np.sin(a) * 1.0001 + 0.5
    return time.perf_counter() - t0


def python_floor() -> float:
    """Seconds of :data:`FLOOR_FLOPS` float operations and :data:`FLOOR_TRANSCENDENTAL`
    ``math`` calls in a tight pure-Python loop: the least one rhs evaluation written in
    Python can cost."""
    from math import cos, sin

    x, y = 0.3, 0.7
    reps = 2000
    t0 = time.thread_time()
    for _ in range(reps):
        for _ in range(FLOOR_FLOPS // 8):   # 8 operations per line
            x = x * 0.999 + y * 0.001 - x * 1e-9 + 0.1 * y
        for _ in range(FLOOR_TRANSCENDENTAL // 2):
            y = sin(x) + cos(y)
    return (time.thread_time() - t0) / reps


def numpy_floor(rows: int = 125) -> float:
    """Seconds per row of the same arithmetic in numpy over ``rows`` rows at once (one
    array operation per float operation): the floor of the batched engine per scenario."""
    x = np.random.default_rng(1).random(rows)
    y = x.copy()
    reps = 50
    t0 = time.thread_time()
    for _ in range(reps):
        for _ in range(FLOOR_FLOPS // 2):
            x = x * 0.999 + y
        for _ in range(FLOOR_TRANSCENDENTAL):
            y = np.sin(x)
    return (time.thread_time() - t0) / reps / rows


def _timed(rhs):
    """``rhs`` and a list that accumulates the seconds spent inside it."""
    acc = [0.0]
    clock = time.perf_counter

    def f(t, X):
        t0 = clock()
        out = rhs(t, X)
        acc[0] += clock() - t0
        return out

    return f, acc


def _bytecode_note() -> str:
    """Whether pfctl's bytecode is current (``make install`` compiles it): a process
    whose pfctl modules have no current .pyc compiles them at every start, ~70 ms when
    PYTHONDONTWRITEBYTECODE is set."""
    import importlib.util
    import os

    pkg = Path(__file__).resolve().parent
    stale = []
    for src in pkg.rglob("*.py"):
        pyc = Path(importlib.util.cache_from_source(str(src)))
        if not pyc.exists() or pyc.stat().st_mtime < src.stat().st_mtime:
            stale.append(src.name)
    env = ("PYTHONDONTWRITEBYTECODE set" if os.environ.get("PYTHONDONTWRITEBYTECODE")
           else "bytecode written on import")
    state = "current" if not stale else f"{len(stale)} modules without a current .pyc"
    return f"pfctl bytecode: {state} ({env}; `make install` compiles it)"


def _per_evaluation(rhs, states, repeat=REPEAT) -> float:
    """Median CPU time (this thread's) of one ``rhs`` evaluation over ``states`` [s]: the
    clock of the arithmetic floors it is divided by."""
    times = []
    for _ in range(repeat):
        t0 = time.thread_time()
        for x in states:
            rhs(0.0, x)
        times.append(time.thread_time() - t0)
    return statistics.median(times) / len(states)


def benchmark(n: int = 16, study=None) -> dict:
    """Scenarios per second of the batched engine, of the compiled one (the sweep's, when
    numba is installed) and of a one-at-a-time loop of :func:`pfctl.simulate.simulate` on
    the same ``n`` scenarios (the first ``n`` of ``configs/sweep_mc.yaml``), in one
    process; and their ratios and agreement.

    Both sides simulate and record every signal (no verification, no files).
    """
    from .design.synthesis import synthesize
    from .simulate import simulate, simulate_many
    from .sweep import expand, load_study

    study = study or Path(__file__).resolve().parents[1] / "configs" / "sweep_mc.yaml"
    st = load_study(study)
    scs = [s for s in expand(st) if s.spec is not None][:n]
    specs = [s.spec for s in scs]
    design = synthesize(specs[0])
    simulate_many(specs[:2], design)  # warm-up (imports, caches)
    t0 = time.perf_counter()
    batched = simulate_many(specs, design)
    tb = time.perf_counter() - t0
    t0 = time.perf_counter()
    serial = [simulate(s, design) for s in specs]
    ts = time.perf_counter() - t0
    dy = max(abs(float(a["errors"][-1, 1]) - float(b["errors"][-1, 1]))
             for a, b in zip(batched, serial))
    out = {"scenarios": len(specs), "batched_per_s": len(specs) / tb,
           "one_at_a_time_per_s": len(specs) / ts, "ratio": ts / tb,
           "max_final_y1_difference_m": dy}
    from . import kernel_jit

    if kernel_jit.available():  # the sweep's engine (simulate and record, as above)
        simulate_many(specs[:2], design, compiled=True)  # loads the compiled functions
        t0 = time.perf_counter()
        comp = simulate_many(specs, design, compiled=True)
        tc = time.perf_counter() - t0
        out.update(compiled_per_s=len(specs) / tc, compiled_ratio=ts / tc,
                   compiled_max_final_y1_difference_m=max(
                       abs(float(a["errors"][-1, 1]) - float(b["errors"][-1, 1]))
                       for a, b in zip(comp, serial)))
    return out


def _processes(cmds: dict) -> dict:
    """Median wall and CPU time [s] (children's CPU included) of whole processes, by name:
    ``cmds`` maps a name to ``(argv, env or None)``; :data:`REPEAT` rounds, each running
    every command once in turn (the order rotated each round), so a change of the
    machine's load reaches every figure."""
    import resource

    walls: dict = {k: [] for k in cmds}
    cpus: dict = {k: [] for k in cmds}
    names = list(cmds)
    for i in range(REPEAT):
        for name in names[i % len(names):] + names[:i % len(names)]:  # rotated order
            cmd, env = cmds[name]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
            walls[name].append(time.perf_counter() - t0)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus[name].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
    return {k: (statistics.median(walls[k]), statistics.median(cpus[k])) for k in cmds}


def _compiled_figures(loop, spec, X0, tf, rate, t_naive, t_naive_k, X, vs):
    """The compiled engine (:mod:`pfctl.ode_jit`, what sweeps use) on the same run, against
    the naive Euler loop: printed; returns its cost per rhs evaluation in its DOPRI5 loop
    (everything from the Python call to the returned samples, divided by the evaluations)
    and the compiled kernel's alone [s] (None, None without numba)."""
    from . import kernel_jit, ode_jit

    if not kernel_jit.available():
        print("compiled engine: numba not installed; skipped")
        return None, None
    sim = spec.simulation
    t_eval = np.linspace(0.0, tf, int(np.floor(tf * sim.output_rate + 1e-9)) + 1)

    def run():
        return ode_jit.dopri5_rows(loop, X0[None], t_eval, sim.max_cross_track,
                                   sim.max_speed, rtol=sim.rtol, atol=sim.atol)[0][0]

    t_load = time.perf_counter()
    ode_jit.warm()
    ode_jit.euler(loop, X0, 1.0, rate)
    packed = kernel_jit.pack(loop)
    args, row = packed[:-1], packed[-1][0]
    states = np.ascontiguousarray(X)
    rates = np.empty_like(states)
    kernel_jit.rhs_many(*args, row, states, rates)
    t_load = time.perf_counter() - t_load

    def compiled_rhs(t, X):  # the compiled rhs called from Python, one state per call
        out = np.empty(X.size)
        kernel_jit.rhs_into(*args, row, X, out)
        return out

    (t_pc, c_pc), (t_c, c_c), _, r = _paired(
        lambda: naive_euler(compiled_rhs, X0, tf, rate), run)
    (t_e, c_e), _, _, _ = _paired(lambda: ode_jit.euler(loop, X0, tf, rate), lambda: None)
    passes = 20
    (_, c_k), _, _, _ = _paired(lambda: [kernel_jit.rhs_many(*args, row, states, rates)
                                         for _ in range(passes)], lambda: None)
    kernel_alone = c_k / passes / len(states)
    dX = float(np.max(np.abs(r.y[-1] - X[-1])))
    print(f"compiled pfctl's DOPRI5 loop and kernel compiled (numba, what sweeps use; "
          f"loading it took {t_load:.2f} s in this process): {1e3 * t_c:.3f} ms wall "
          f"({vs(t_c)}), {1e3 * c_c:.3f} ms CPU; {r.nfev} rhs evaluations, "
          f"{1e9 * c_c / r.nfev:.0f} ns CPU each with the integrator and the Python entry; "
          f"last state within {dX:.1e} of the scalar run")
    print(f"ratio   naive Euler on pfctl's scalar kernel / compiled pfctl: {t_naive_k:.3f} s "
          f"/ {1e3 * t_c:.3f} ms = {t_naive_k / t_c:.0f}x wall; on the reference rhs: "
          f"{t_naive / t_c:.0f}x (not the same rhs on both sides)")
    print(f"ratio   FAIR, compiled: the same compiled rhs on both sides, naive Euler's loop in "
          f"Python: CPU {c_pc:.4f} s / {1e3 * c_c:.3f} ms = {c_pc / c_c:.0f}x (wall "
          f"{t_pc:.4f} s, {vs(t_pc)} / {1e3 * t_c:.3f} ms = {t_pc / t_c:.0f}x; {REPEAT} "
          f"warm runs each, alternating, medians; the naive side's "
          f"{1e6 * c_pc / round(tf * rate):.2f} us a step is mostly the call of the "
          "compiled rhs from Python)")
    print(f"ratio   naive Euler compiled too (its loop and the compiled kernel, log "
          f"preallocated) / compiled pfctl: CPU {1e3 * c_e:.2f} ms / {1e3 * c_c:.3f} ms = "
          f"{c_e / c_c:.1f}x (the integration strategy alone, both compiled)")
    return c_c / r.nfev, kernel_alone


def main() -> None:
    from .design.synthesis import synthesize
    from .io.yamlspec import load_spec
    from .kernel import make_rhs
    from .simulate import build_loop, integrate, start

    base = statistics.median(baseline_loop() for _ in range(REPEAT))
    print(f"baseline fixed numpy loop (run alongside): {base:.3f} s wall (median of "
          f"{REPEAT}); 'x base' below = figure / this")

    def vs(t):
        return f"{t / base:.3g} x base"

    spec, _ = load_spec(CIRCLE)
    t_design, d = _median_time(lambda: synthesize(spec))
    print(f"design  paper_circle: {t_design:.3f} s wall ({vs(t_design)}, median of "
          f"{REPEAT}), {d.attrs['solves']} LMI solves, solver time "
          f"{d.attrs['solve_time']:.3f} s, alpha {d.attrs['alpha']:.6f} 1/s")

    loop = start(build_loop(spec, d), spec)[0]  # heading branch k0 fixed (theory 3.5)
    kernel = make_rhs(loop)
    tf = spec.simulation.t_final
    rate = 50.0
    n_naive = int(round(tf * rate))
    i0 = spec.simulation.initial
    X0 = loop.initial_state(np.array([i0.x, i0.y, i0.psi]), np.array([i0.u, i0.v, i0.r]))
    (t_naive_k, c_naive_k), (t_sim, c_sim), _, res = _paired(
        lambda: naive_euler(kernel, X0, tf, rate), lambda: integrate(loop, spec))
    _, X, status, _, stats = res
    nfev = stats.nfev
    t_sim_ref, _ = _median_time(lambda: integrate(loop, spec, rhs=loop.rhs))
    t_naive, (Xn, _, _) = _median_time(lambda: naive_euler(loop.rhs, X0, tf, rate))
    runs = []
    for _ in range(REPEAT):  # instrumented naive runs (breakdown only), median by wall time
        t0 = time.perf_counter()
        acc = naive_euler(kernel, X0, tf, rate, timed=True)[2]
        runs.append((time.perf_counter() - t0, acc))
    t_naive_k_timed, naive_k_in_rhs = sorted(runs)[REPEAT // 2]
    c_ref, c_ker = _per_evaluation(loop.rhs, X), _per_evaluation(kernel, X)
    runs = []
    for _ in range(REPEAT):  # instrumented runs: (wall, inside rhs), median by wall time
        timed, acc = _timed(kernel)
        t0 = time.perf_counter()
        integrate(loop, spec, rhs=timed)
        runs.append((time.perf_counter() - t0, acc[0]))
    t_sim_timed, pfctl_in_rhs = sorted(runs)[REPEAT // 2]
    err = float(np.linalg.norm(Xn[:2] - X[-1, :2]))
    print(f"simulate {tf:.0f} s circle capture, pfctl (DOPRI5, scalar kernel rhs): "
          f"{t_sim:.4f} s wall ({vs(t_sim)}; {1e3 * t_sim / tf:.3f} ms per simulated "
          f"s, {nfev} rhs evaluations, {status})")
    print(f"baseline naive: fixed-step Euler at {rate:.0f} Hz in a Python loop, logging "
          f"into a preallocated array, reference (array-based) rhs: {t_naive:.3f} s wall "
          f"({n_naive} steps); final position differs by {err:.3f} m")
    print(f"ratio   naive / pfctl, each with its usual rhs (NOT the same rhs): "
          f"{t_naive / t_sim:.1f}x")
    print(f"ratio   FAIR: naive Euler with pfctl's kernel / pfctl with its kernel "
          f"(same rhs, {REPEAT} warm runs each, alternating, medians): CPU {c_naive_k:.3f} s / "
          f"{c_sim:.4f} s = {c_naive_k / c_sim:.1f}x (wall {t_naive_k:.3f} s / "
          f"{t_sim:.4f} s = {t_naive_k / t_sim:.1f}x)")
    print("  where it comes from:")
    print(f"    rhs evaluations           {n_naive} / {nfev} = {n_naive / nfev:.1f}x fewer "
          "(error-controlled DOPRI5 steps of 6 evaluations instead of Euler at 50 Hz)")
    print(f"    cost of one evaluation (CPU) reference {1e6 * c_ref:.1f} us, kernel "
          f"{1e6 * c_ker:.1f} us = {c_ref / c_ker:.1f}x cheaper (alone, on the run's samples)")
    print(f"    naive wall time           {naive_k_in_rhs:.3f} s inside the kernel rhs, "
          f"{t_naive_k_timed - naive_k_in_rhs:.3f} s in the loop and its log (instrumented "
          f"run: {t_naive_k_timed:.3f} s; the ratios use the loop without the clock, "
          f"{t_naive_k:.3f} s)")
    print(f"    pfctl wall time           {1e3 * pfctl_in_rhs:.1f} ms inside the rhs, "
          f"{1e3 * (t_sim_timed - pfctl_in_rhs):.1f} ms in the integrator, events, sampling "
          f"(instrumented run, median of {REPEAT})")
    print(f"    ceiling, same rhs         a free integrator would leave pfctl its {nfev} "
          f"evaluations: {t_naive_k:.3f} s / {1e3 * pfctl_in_rhs:.1f} ms = "
          f"{t_naive_k / pfctl_in_rhs:.1f}x at most ({n_naive / nfev:.1f}x fewer "
          f"evaluations x {t_naive_k / naive_k_in_rhs:.2f} for the naive loop's own "
          "cost); 100x needs a cheaper rhs on pfctl's side only (the compiled engine, below)")
    print(f"    same rhs in both: reference  naive {t_naive:.3f} s / pfctl {t_sim_ref:.3f} s "
          f"= {t_naive / t_sim_ref:.1f}x (the integration strategy alone)")

    compiled, compiled_alone = _compiled_figures(loop, spec, X0, tf, rate, t_naive,
                                                 t_naive_k, X, vs)

    fl_py, fl_np = python_floor(), numpy_floor()
    print(f"floor   one rhs evaluation is ~{FLOOR_FLOPS} flops + {FLOOR_TRANSCENDENTAL} "
          f"transcendental calls (CPU): a tight pure-Python loop of that arithmetic takes "
          f"{1e6 * fl_py:.1f} us, numpy over 125 rows {1e6 * fl_np:.2f} us per row")
    print(f"        scalar kernel {1e6 * c_ker:.1f} us per evaluation = "
          f"{c_ker / fl_py:.2f}x the Python floor; reference rhs {1e6 * c_ref:.1f} us = "
          f"{c_ref / fl_py:.1f}x")
    if compiled is not None:
        print(f"        compiled kernel alone (on the run's {len(X)} samples, CPU) "
              f"{1e9 * compiled_alone:.0f} ns per evaluation = {compiled_alone / fl_py:.3f}x "
              f"the Python floor, {compiled_alone / fl_np:.2f}x the numpy-per-row floor; in "
              f"pfctl's compiled DOPRI5 loop (integrator and Python entry included) "
              f"{1e9 * compiled:.0f} ns = {compiled / fl_py:.3f}x, {compiled / fl_np:.2f}x")

    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        exe = [sys.executable, "-m", "pfctl"]
        subprocess.run(exe + ["-q", "design", str(CIRCLE), "--out", str(run)], check=True)
        import os

        env = {k: v for k, v in os.environ.items() if k != "PFCTL_JOBS"}  # the default
        floor_cmd = [sys.executable, "-c", "import numpy, h5py"]
        design_cmd = exe + ["-q", "design", str(CIRCLE), "--out", str(run)]
        got = _processes({
            "floor": (floor_cmd, env),
            "floor1": (floor_cmd, {**env, "OPENBLAS_NUM_THREADS": "1"}),
            "design": (design_cmd, env),
            "design1": (design_cmd, {**env, "PFCTL_JOBS": "1"}),
            "simulate": (exe + ["-q", "simulate", str(run), "--no-plot"], env),
            "help": (exe + ["--help"], env)})
    floor, floor1 = got["floor"], got["floor1"]
    print(_bytecode_note())
    print(f"process floor `python -c 'import numpy, h5py'`: {floor[0]:.3f} s wall, "
          f"{floor[1]:.3f} s CPU (median of {REPEAT}, interleaved with the processes "
          f"below); with OPENBLAS_NUM_THREADS=1 (as pfctl runs numpy): {floor1[0]:.3f} s "
          f"wall, {floor1[1]:.3f} s CPU (the floor's thread pool start is CPU on both cores, "
          "so its wall is below its CPU on an idle machine)")
    for name, key in (("pfctl design paper_circle", "design"),
                      ("pfctl design paper_circle, PFCTL_JOBS=1 (one process)", "design1"),
                      ("pfctl simulate --no-plot", "simulate"), ("pfctl --help", "help")):
        w, c = got[key]
        print(f"process `{name}`: {w:.3f} s wall = {w / floor[0]:.2f}x floor, {c:.3f} s "
              f"CPU = {c / floor[1]:.2f}x floor")

    b = benchmark()
    per = 1.0 / b["batched_per_s"]
    per_c = 1.0 / b["compiled_per_s"] if "compiled_per_s" in b else float("nan")
    print("sweep   " + ", ".join(f"{k}: {v:.3g}" if isinstance(v, float) else f"{k}: {v}"
                                 for k, v in b.items())
          + f"; batched {1e3 * per:.1f} ms per scenario ({vs(per)}), compiled "
          f"{1e3 * per_c:.1f} ms ({vs(per_c)}), simulate and record only")
    base2 = statistics.median(baseline_loop() for _ in range(REPEAT))
    print(f"baseline fixed numpy loop again at the end: {base2:.3f} s "
          f"({base2 / base:.2f}x the first: the machine's load changed by that much)")


if __name__ == "__main__":
    main()
