"""Load -> compute -> write: the only place where I/O meets the numerics.

Each ``run_*`` function is one command of the CLI (verbs here, nouns for the modules they
call: :mod:`pfctl.design`, :mod:`pfctl.simulate`, :mod:`pfctl.verify`) and returns a plain
summary mapping.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from .errors import InputError, NumericalError
from .io import hdf5
from .io.rundirs import RESULTS, default_run_dir  # noqa: F401 - re-exported
from .io.rundirs import check_writable as _check_writable
from .io.rundirs import latest_run as _latest_run


def load_spec(config):
    """:func:`pfctl.io.yamlspec.load_spec` (PyYAML and the spec's validation load only
    where a YAML text is parsed; a run directory's spec is read back validated)."""
    from .io.yamlspec import load_spec as load

    return load(config)


def parse_spec_text(text: str, source: str | None = None):
    """:func:`pfctl.io.yamlspec.parse_spec_text`, imported when first needed."""
    from .io.yamlspec import parse_spec_text as parse

    return parse(text, source)


def run_design(config, out=None) -> dict:
    """``pfctl design``: solve, recheck, write ``design.h5``: the gains and the
    certificates they are designed by (C.2/C.3 and the SI recheck, the thruster lag's
    ``T_lag_max``, the sampled-data ``T_max``). The operating envelope, an analysis of the
    closed loop, is ``pfctl verify``'s: it searches and proves the level itself (docs/
    theory.md sec. 6.10.10), unless ``design.envelope`` asks design to pick the guidance
    for it."""
    concurrent = design_concurrently()
    spec, text = load_spec_beside_imports(config) if concurrent else load_spec(config)
    from .design.synthesis import synthesize  # after the fork: beside the validation
    out_dir = Path(out) if out else default_run_dir(config)
    _check_writable(out_dir)
    d = synthesize(spec, concurrent=concurrent)
    tuning = None
    if spec.design.envelope is not None:
        spec, text, tuning = _tune_for_envelope(d, spec, text, config)
        d = synthesize(spec, concurrent=concurrent)  # C.1's constants depend on the gains
    if tuning is not None:
        from dataclasses import replace

        d = replace(d, attrs={**d.attrs, "envelope_tuning": tuning})
    target = out_dir / "design.h5"
    hdf5.write_design(target, d, text, spec)  # spec: validated from text (no second parse)
    out = design_summary(d, target)
    if tuning is not None:
        out["envelope_tuning"] = tuning
    return out


DESIGN_IMPORTS = ("pfctl.design.synthesis", "cvxopt.solvers", "cvxopt.misc",
                  "cvxopt.cholmod", "h5py", "pfctl.design.lag", "pfctl.design.sampled",
                  "pfctl.spec", "pfctl.specstore", "hashlib")
"""What ``pfctl design`` imports after the spec is validated (the synthesis, the solver
with what its first solve imports, the certificates' modules, the HDF5 writer and its
hashes) and what unpickles the validated spec: imported by :func:`load_spec_beside_imports`
while the spec is validated. A speed hint only: a module left out is imported when first
used."""


def load_spec_beside_imports(config):
    """:func:`load_spec` in a forked child (:func:`pfctl.forkjoin.fork_call`: YAML,
    pydantic's schema and the validation, ~0.1 s of ``pfctl design``) while this process
    imports :data:`DESIGN_IMPORTS` and reads the code's fingerprint
    (:func:`pfctl.specstore.fingerprint`, for design.h5's stored spec); the validated
    spec comes back pickled (its fields, and the fields set, exactly). A bad spec's error is
    re-raised here as the child raised it (or, where it does not pickle, the spec is
    validated here again: the same error)."""
    import importlib

    from .forkjoin import fork_call

    with fork_call(load_spec, config) as pending:
        for name in DESIGN_IMPORTS:
            try:
                importlib.import_module(name)
            except ImportError:  # a hint only: the design meets it where it needs it
                pass
        from . import specstore

        specstore.fingerprint()
        return pending.result()


JOBS_ENV = "PFCTL_JOBS"
"""The most processes ``pfctl design`` computes in (1: one). With two or more, the spec
is validated beside the imports (:func:`load_spec_beside_imports`) and the sampled-data
and thruster-lag certificates run side by side
(:func:`pfctl.design.synthesis.synthesize`, ``concurrent``)."""


def design_concurrently() -> bool:
    """Whether ``pfctl design`` works in two processes (:data:`JOBS_ENV`): where
    :data:`JOBS_ENV` says 2 or more, or, unset, where this process may run on two or more
    cores and one of them is idle now (:func:`pfctl.forkjoin.spare_cpu`)."""
    from .forkjoin import spare_cpu

    jobs = design_jobs()
    if jobs is not None:
        return jobs >= 2
    cores = _cores()
    return cores >= 2 and spare_cpu(cores)


def design_jobs() -> int | None:
    """:data:`JOBS_ENV` (a positive integer in ASCII digits, else InputError); None if
    unset or empty."""
    value = os.environ.get(JOBS_ENV)
    if value is None or not value.strip():
        return None
    text = value.strip()
    jobs = int(text) if text.isascii() and text.isdigit() and len(text) <= 6 else 0
    if jobs < 1:
        raise InputError(f"environment variable {JOBS_ENV}={value!r}: expected a positive "
                         "integer below 1000000 (1: design in one process)")
    return jobs


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _tune_for_envelope(d, spec, text: str, config):
    """``design.envelope``: the guidance with the largest certified cross-track start at
    the required decay (:func:`pfctl.envelope.tune_guidance`). Returns the spec and YAML
    text with the picked ``guidance.eps``/``gamma`` and without ``design.envelope`` (what
    design.h5 embeds, so simulate and verify use the picked law), and the trade-off."""
    import yaml

    from . import envelope
    from .errors import SpecError
    from .io.yamlspec import parse_yaml

    want = spec.design.envelope
    if spec.design.kz.mode == "c3":
        raise SpecError("design.envelope", "needs design.kz.mode zero or given (with c3, Kz "
                        "depends on the kinematic gains)", str(config))
    best, rows = envelope.tune_guidance(d, spec, want.cross_track_decay, want.eps,
                                        want.gamma or (None,), n=spec.verify.envelope_grid)
    if best is None:
        raise SpecError("design.envelope.eps", f"no candidate reaches cross_track_decay "
                        f"{want.cross_track_decay:g} 1/s (theta_a V_d / eps); expected a "
                        "smaller eps", str(config))
    data = parse_yaml(text, str(config))
    data["guidance"].update(eps=float(best["eps"]), gamma=float(best["gamma"]))
    for k in ("gamma_deg",):
        data["guidance"].pop(k, None)
    del data["design"]["envelope"]
    new_text = (f"# pfctl design (design.envelope): guidance.eps = {best['eps']:g} m and "
                f"gamma = {best['gamma']:g} 1/m^2 picked\n# for the largest certified "
                f"cross-track start at decay >= {want.cross_track_decay:g} 1/s; source "
                f"sha256 {hdf5.sha256_text(text)}\n"
                + yaml.safe_dump(data, sort_keys=False))
    tuning = dict(required_decay=want.cross_track_decay, picked=best, candidates=rows,
                  source_sha256=hdf5.sha256_text(text))
    return parse_spec_text(new_text, source=f"{config} (tuned)"), new_text, tuning


def design_summary(d, target) -> dict:
    a = d.attrs
    return {
        "file": str(target), "objective": a["objective"], "alpha": a["alpha"],
        "b1": a["b1"], "b2": a["b2"], "b3": a["b3"], "mu": a["mu"], "region": a["region"],
        "margin_c2": a["margin_c2"], "margin_c3": a["margin_c3"],
        "lmi_form": a.get("c2_form", "standard"),
        "input_bound": a["input_bound"], "solver": a["solver"], "status": a["status"],
        "solve_time": a["solve_time"], "solves": a["solves"],
        "P_condition": float(np.linalg.cond(d.P)),
        "K_norm_max": float(np.max(np.linalg.norm(d.K, 2, axis=(1, 2)))),
        "Kz_trace": float(np.trace(d.Kz)), "kz_mode": a["kz_mode"],
        "vertices": d.vertices.tolist(), "decay_per_vertex": a["decay_per_vertex"],
        "sampled": {k[len("sampled_"):]: v for k, v in a.items() if k.startswith("sampled_")},
    }


def load_run_design(run_dir: Path, validate: bool = False, plain: bool = False):
    """Read ``design.h5`` and its embedded spec; check they belong together.

    The spec is the stored validated form (:mod:`pfctl.specstore`, a cache of the text's
    validation) with the model checks that depend on the rest of pfctl's code run again
    (:func:`pfctl.build.check_model`: thrust capacity, start, path), or, where the stored
    form is absent, stale or unreadable, or ``validate`` is set (``pfctl verify``, which
    takes nothing on trust), the embedded text validated as ``pfctl design`` did.
    ``plain``: the stored form as :class:`pfctl.specstore.Record` objects, without
    importing pydantic (``pfctl simulate``; a validated text is pydantic's models)."""
    from . import specstore
    from .build import build, check_model

    path = run_dir / "design.h5"
    d, text, stored = hdf5.read_design_spec(path)
    source = f"{path} (embedded spec)"
    spec = None
    if not validate:
        try:  # the spec design validated, stored with its text (pfctl.specstore)
            spec = specstore.loads(stored, text, plain=plain)
            check_model(spec, source)
        except InputError:  # the stored spec fails today's model checks: as the text would
            raise
        except Exception:  # noqa: BLE001 (StaleSpec, or a form the checks cannot read)
            spec = None
    if spec is None:  # absent, of other code, or verify: validate the text
        spec = parse_spec_text(text, source=source)
    ves = build(spec).vessel
    expected = ves.vertices(spec.design.parameter.min, spec.design.parameter.max)
    if (d.vertices.shape != expected.shape or not np.allclose(d.vertices, expected)
            or not np.allclose(d.M, ves.M, rtol=1e-9)):
        raise InputError(f"{path}: the design does not match its spec (vessel or parameter "
                         "range differ); run pfctl design again")
    return spec, d, text


def resolve_run(target) -> Path:
    """RUN_DIR, CONFIG (designs first if needed) or None (the most recent run)."""
    if target is None:
        return _latest_run()
    p = Path(target)
    if p.is_dir():
        return p
    if p.suffix in (".yaml", ".yml") or p.is_file():
        spec, text = load_spec(p)
        run = default_run_dir(p)
        h5 = run / "design.h5"
        if h5.exists():
            try:
                _, old_text = hdf5.read_design(h5)
                if old_text == text:
                    return run
            except InputError:
                pass
        run_design(p, run)
        return run
    raise InputError(f"{p}: no such run directory or config file")


def run_simulation(target=None, plot=True) -> dict:
    """``pfctl simulate``: integrate the closed loop, write ``sim.h5`` and plots."""
    from .simulate import simulate

    run = resolve_run(target)
    # plain records without the plots (their envelope code is not the records' concern;
    # with the figures' second, pydantic's import does not count)
    spec, d, text = load_run_design(run, plain=not plot)
    t0 = time.perf_counter()
    traj = simulate(spec, d)
    wall = time.perf_counter() - t0
    if traj.status == "diverged" and traj.t.size == 1 and "initial state" in traj.message:
        sim = spec.simulation  # D05: beyond a terminal limit before the first step
        raise InputError(f"simulation.initial: {traj.message} (simulation.max_cross_track = "
                         f"{sim.max_cross_track:g} m, simulation.max_speed = "
                         f"{sim.max_speed:g} m/s); expected a start within the limits")
    target_h5 = run / "sim.h5"
    hdf5.write_sim(target_h5, traj, hdf5.sha256_text(text), hdf5.sha256_file(run / "design.h5"))
    if traj.status == "failed":  # the budget or the step size ran out: exit 3
        raise NumericalError(f"simulation failed: {traj.message}; the partial trajectory "
                             f"up to t = {float(traj.t[-1]):.4g} s is in {target_h5} "
                             "(status 'failed', partial = true)")
    written = [str(target_h5)]
    if plot:
        from .build import build_path
        from .plots import plot_run

        path = build_path(spec.path)
        s = np.linspace(0, path.length, 2000)
        thr = traj.attrs.get("thrust_max") or None
        written += [str(p) for p in plot_run(traj.data, path.point(s), run,
                                             title=f"({spec.simulation.law} law)",
                                             thrust_max=thr)]
        written += _plot_envelope(run, spec, d, traj.data)
    data = traj.data
    y1 = np.abs(data["errors"][:, 1])
    return {"run": str(run), "status": traj.attrs["status"], "message": traj.attrs["message"],
            "law": (spec.simulation.law if spec.simulation.controller == "kaminer"
                    else spec.simulation.controller),
            "plant": spec.simulation.plant.model,
            "t_end": float(data["t"][-1]), "final_abs_y1": float(y1[-1]),
            "max_abs_y1": float(y1.max()),
            "peak_force_over_capacity": float(np.max(np.abs(data["tau"]) /
                                                     np.asarray(traj.attrs["tau_max"]))),
            "saturated_fraction": float(np.mean(data["saturated"])),
            "rhs_evaluations": traj.attrs["integrator_nfev"],
            "method": traj.attrs["integrator_method"], "wall_time": wall, "files": written}


def _plot_envelope(run: Path, spec, d, data) -> list[str]:
    """``run/envelope.png`` (the certified set in the ``(y1, psi_f)`` plane with the run)
    when ``verify.envelope`` is on and the certificate covers the law; else nothing."""
    from . import envelope

    if (not spec.verify.envelope or envelope.LAW_REASON in envelope.not_covered(spec)
            or not np.all(np.linalg.eigvalsh(0.5 * (d.P + d.P.T)) > 0)):
        return []
    from .plots.run import plot_envelope

    env = envelope.envelope_of(d, spec)
    if not env.level > 0:
        return []
    return [str(plot_envelope(envelope.boundary_y1_psi(env), data, run, env.level,
                              title=f"({env.binding}-limited)"))]


def _is_config(target) -> bool:
    p = Path(target)
    return not p.is_dir() and (p.suffix in (".yaml", ".yml") or p.is_file())


def _sim_matches(run: Path, text: str) -> bool:
    """``run/sim.h5`` exists and was made from this spec text and ``run/design.h5``."""
    h5 = run / "sim.h5"
    if not h5.exists():
        return False
    try:
        attrs = hdf5.read_sim(h5).attrs
    except InputError:
        return False
    return (attrs.get("spec_sha256") == hdf5.sha256_text(text)
            and attrs.get("design_sha256") == hdf5.sha256_file(run / "design.h5"))


def run_verify(target=None, junit=None) -> tuple[list, dict]:
    """``pfctl verify``: every check the run directory supports; writes verify.json.

    ``target`` is a RUN_DIR, a CONFIG or None (the most recent run). A CONFIG works as for
    :func:`run_simulation`: it is designed into ``results/<stem>/`` unless that run's
    design.h5 holds the same spec, and simulated (without plots) unless its sim.h5 belongs
    to that design; then the run is verified. ``junit``: also write the JUnit XML
    report there (:mod:`pfctl.io.junit`).
    """
    from .verify import overall, verify_run

    if target is not None and _is_config(target):
        run = resolve_run(target)
        _, _, text = load_run_design(run)
        if not _sim_matches(run, text):
            run_simulation(run, plot=False)
    else:
        run = resolve_run(None) if target is None else Path(target)
    if not run.is_dir():
        raise InputError(f"{run}: not a run directory or config file")
    spec, d, text = load_run_design(run, validate=True)
    sim, sim_attrs = _load_run_sim(run, text, required=False)
    checks = verify_run(spec, d, sim, sim_attrs)
    if sim is None and spec.verify.envelope:  # a design alone: the envelope without a run
        from .verify.run import check_envelope

        checks.append(check_envelope(spec, d))
    report = {"run": str(run), "overall": overall(checks),
              "checks": [c.to_dict() for c in checks]}
    samp = next((c for c in checks if c.name == "sampled-data certificate"), None)
    if samp is not None:  # the certified largest sample period [s] and the configured one
        report.update(T_max=samp.detail["T_max"], sample_time=samp.detail["sample_time"])
    env = next((c for c in checks if c.name == "envelope"), None)
    if env is not None:  # the issue-14 keys at the top of the block (docs/theory.md 6.9)
        report["envelope"] = env.detail
    hdf5.write_text_atomic(run / "verify.json", json.dumps(report, indent=2, default=float))
    png = run / "envelope.png"  # pfctl simulate drew it for this run already: keep it
    if env is not None and not (png.exists() and sim is not None and all(
            png.stat().st_mtime >= (run / f).stat().st_mtime for f in ("sim.h5", "design.h5"))):
        _plot_envelope(run, spec, d, sim)
    if junit is not None:
        from .io.junit import write_junit

        write_junit(junit, checks, str(run), report["overall"])
    return checks, report


def _load_run_sim(run: Path, text: str, required: bool = True):
    """``(data, attrs)`` of ``run/sim.h5``, checked to come from the run's spec and design.

    ``(None, None)`` when there is no sim.h5 and it is not ``required`` (verify checks the
    design alone); export requires it, since the certificate includes the trajectory.
    """
    target = run / "sim.h5"
    if not target.exists():
        if not required:
            return None, None
        raise InputError(f"{target}: no such file; run pfctl simulate {run} first (export "
                         "verifies the design together with its trajectory)")
    traj = hdf5.read_sim(target)
    sim, sim_attrs = traj.data, traj.attrs
    if sim_attrs.get("spec_sha256") != hdf5.sha256_text(text):
        raise InputError(f"{target}: made from another spec than design.h5 "
                         "(spec sha256 mismatch); run pfctl simulate again")
    if sim_attrs.get("design_sha256") != hdf5.sha256_file(run / "design.h5"):
        raise InputError(f"{target}: made from another design than design.h5 "
                         "(design sha256 mismatch); run pfctl simulate again")
    if "saturated" not in sim:
        sim["saturated"] = np.zeros(len(sim["t"]), bool)
    return sim, sim_attrs


def run_export(run_dir, fmt: str, out=None, allow_uncertified: bool = False) -> dict:
    """``pfctl export``: verify the run in-process, then write the law in format ``fmt``.

    A design whose verification is not ``pass`` is refused (exit 1, nothing written)
    unless ``allow_uncertified``; then every file says UNCERTIFIED and why. Files go
    atomically into ``out`` (default ``RUN_DIR/export/<fmt>/``).
    """
    from .export import FORMATS, NotCertifiedError, refusal, render
    from .export.model import law_numbers
    from .export.provenance import from_checks
    from .simulate import build_loop
    from .verify import overall, verify_run

    if fmt not in FORMATS:
        raise InputError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    run = Path(run_dir)
    if not run.is_dir():
        raise InputError(f"{run}: not a run directory (expected design.h5 and sim.h5)")
    spec, d, text = load_run_design(run)
    if spec.simulation.controller != "kaminer":
        raise InputError(f"{run}: simulation.controller is {spec.simulation.controller!r}; "
                         "export writes the Kaminer controller only ('kaminer')")
    sim, sim_attrs = _load_run_sim(run, text)
    checks = verify_run(spec, d, sim, sim_attrs)
    prov = from_checks(checks, hdf5.sha256_text(text), hdf5.sha256_file(run / "design.h5"),
                       hdf5.sha256_file(run / "sim.h5"), spec.simulation.law,
                       overall(checks), allow_uncertified)
    if not prov.certified and not allow_uncertified:
        raise NotCertifiedError(refusal(prov))
    numbers = law_numbers(build_loop(spec, d), d.attrs["R_y"], d.attrs["R_s"])
    files = render(fmt, numbers, prov)
    out_dir = Path(out) if out else run / "export" / fmt
    _check_writable(out_dir)
    written = []
    for name, body in files.items():
        hdf5.write_text_atomic(out_dir / name, body)
        written.append(str(out_dir / name))
    return {"run": str(run), "format": fmt, "certified": prov.certified,
            "verify": prov.overall, "reason": prov.reason, "files": written}
