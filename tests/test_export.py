"""``pfctl export``: the generated C99 controller, compiled with the system compiler and run
against a harness written here, reproduces pfctl's own law; refusal, provenance, formats.

Norm of the comparisons (stated in docs/export.md): per sample and per component,
``|tau_C - tau_ref| / max(|tau_ref|, tau_max)`` with ``tau_max`` the vessel's force capacity
per DOF, and ``|s_dot_C - s_dot_ref| / max(|s_dot_ref|, V_d)``; both must be <= 1e-9.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from pfctl import workflows
from pfctl.io import hdf5

pytestmark = pytest.mark.slow  # end-to-end: designs, runs, compiles (make test runs it)


CONFIGS = ("paper_circle", "straight_line", "lawnmower", "uncertain_inertia", "paper_literal")
UNCERTIFIED = {"paper_literal"}
RTOL = 1e-9
CFLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]

HARNESS = r"""
#include <stdio.h>
#include <string.h>
#include "pfctl_controller.h"

/* stdin: records of doubles; stdout: records of doubles. Modes:
 * law:  eta[3] nu[3] xc[NX]        -> tau[3] xc_dot[NX] code
 * init: eta[3] nu[3]               -> xc[NX]
 * step: dt eta[3] nu[3] xc[NX]     -> xc[NX] tau[3] code */
int main(int argc, char **argv)
{
    double in[7 + PFCTL_NX], out[4 + PFCTL_NX];
    const char *mode = argc > 1 ? argv[1] : "law";
    size_t nin = strcmp(mode, "law") == 0 ? 6 + PFCTL_NX
                 : (strcmp(mode, "init") == 0 ? 6 : 7 + PFCTL_NX);
    while (fread(in, sizeof(double), nin, stdin) == nin) {
        size_t nout;
        if (strcmp(mode, "law") == 0) {
            int code = pfctl_law(0.0, in, in + 3, in + 6, out, out + 3);
            out[3 + PFCTL_NX] = (double)code;
            nout = 4 + PFCTL_NX;
        } else if (strcmp(mode, "init") == 0) {
            pfctl_init(in, in + 3, out);
            nout = PFCTL_NX;
        } else {
            int code;
            memcpy(out, in + 7, sizeof(double) * PFCTL_NX);
            code = pfctl_step(in[0], in + 1, in + 4, out, out + PFCTL_NX);
            out[3 + PFCTL_NX] = (double)code;
            nout = 4 + PFCTL_NX;
        }
        if (fwrite(out, sizeof(double), nout, stdout) != nout) {
            return 1;
        }
    }
    return 0;
}
"""


@pytest.fixture(scope="session")
def cc():
    exe = shutil.which("cc")
    if exe is None:
        pytest.skip("no C compiler: 'cc' is not on PATH (the C tests need one)")
    return exe


class CController:
    """The compiled harness around one generated controller."""

    def __init__(self, exe: Path, nx: int = 2):
        self.exe, self.nx = exe, nx

    def _run(self, mode, rows, nout):
        data = np.ascontiguousarray(np.atleast_2d(np.asarray(rows, float)))
        res = subprocess.run([str(self.exe), mode], input=data.tobytes(),
                             capture_output=True, check=True)
        return np.frombuffer(res.stdout, float).reshape(-1, nout)

    def law(self, eta, nu, xc):
        out = self._run("law", np.hstack([eta, nu, xc]), 4 + self.nx)
        return out[:, :3], out[:, 3:3 + self.nx], out[:, -1].astype(int)

    def init(self, eta, nu):
        return self._run("init", np.hstack([np.atleast_2d(eta), np.atleast_2d(nu)]), self.nx)

    def step(self, dt, eta, nu, xc):
        eta = np.atleast_2d(eta)
        rows = np.hstack([np.full((len(eta), 1), dt), eta, np.atleast_2d(nu),
                          np.atleast_2d(xc)])
        out = self._run("step", rows, 4 + self.nx)
        return out[:, :self.nx], out[:, self.nx:self.nx + 3], out[:, -1].astype(int)


def compile_controller(cc, src_dir: Path, build: Path) -> CController:
    build.mkdir(parents=True, exist_ok=True)
    (build / "harness.c").write_text(HARNESS)
    exe = build / "harness"
    res = subprocess.run([cc, *CFLAGS, "-I", str(src_dir), str(build / "harness.c"),
                          str(src_dir / "pfctl_controller.c"), "-o", str(exe), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return CController(exe)


@pytest.fixture(scope="module")
def runs(config_run):
    """``runs(name) -> run dir`` with design.h5 and sim.h5 of configs/<name>.yaml."""
    return config_run


@pytest.fixture(scope="module")
def exported(runs):
    """``exported(name, fmt) -> output dir`` of ``pfctl export`` (cached)."""
    cache = {}

    def get(name, fmt):
        if (name, fmt) not in cache:
            run = runs(name)
            out = run / "export" / fmt
            workflows.run_export(run, fmt, out, allow_uncertified=name in UNCERTIFIED)
            cache[name, fmt] = out
        return cache[name, fmt]

    return get


@pytest.fixture(scope="module")
def compiled(exported, cc, tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = compile_controller(cc, exported(name, "c"),
                                             tmp_path_factory.mktemp(f"{name}_build"))
        return cache[name]

    return get


def recorded(run: Path):
    traj = hdf5.read_sim(run / "sim.h5")
    sim, attrs = traj.data, traj.attrs
    xc = sim["xc"]  # /sim/xc: the controller states, s first
    np.testing.assert_array_equal(xc[:, 0], sim["s"])
    return sim, attrs, xc


def pfctl_reference(run: Path, sim):
    """pfctl's own evaluation at the recorded states: tau_cmd and the applied s_dot."""
    from pfctl.simulate import build_loop

    spec, d, _ = workflows.load_run_design(run)
    loop = build_loop(spec, d)
    sig = loop.controller.command(sim["eta"], sim["nu"], sim["s"], loop.path,
                                  sim["xc"][:, 1])  # the run's heading branch k0
    s_dot = np.array([loop.s_rate(s, v) for s, v in zip(sim["s"], sig["s_dot"])])
    return sig, s_dot, loop


def tau_error(tau, ref, tau_max):
    return np.max(np.abs(tau - ref) / np.maximum(np.abs(ref), np.asarray(tau_max)))


# ---------------------------------------------------------------- the C law reproduces pfctl
@pytest.mark.parametrize("name", [c if c in ("paper_circle", "straight_line")
                                  else pytest.param(c, marks=pytest.mark.slow)
                                  for c in CONFIGS])
def test_c_law_reproduces_sim(name, runs, compiled, capsys):
    run = runs(name)
    sim, attrs, xc = recorded(run)
    ctl = compiled(name)
    tau, xc_dot, code = ctl.law(sim["eta"], sim["nu"], xc)
    err_tau = tau_error(tau, sim["tau_cmd"], attrs["tau_max"])
    sig, s_dot, loop = pfctl_reference(run, sim)
    Vd = loop.controller.kin.V_d
    err_sd = np.max(np.abs(xc_dot[:, 0] - s_dot) / np.maximum(np.abs(s_dot), Vd))
    with capsys.disabled():
        print(f"\n{name}: {len(tau)} samples, worst relative tau error {err_tau:.3e}, "
              f"s_dot {err_sd:.3e}")
    assert err_tau <= RTOL
    assert err_sd <= RTOL
    assert tau_error(tau, sig["tau_cmd"], attrs["tau_max"]) <= RTOL
    assert np.all((code & 4) == 0)


@pytest.mark.parametrize("name", ["paper_circle", "lawnmower", "paper_literal"])
def test_c_law_matches_runtime_off_trajectory(name, runs, exported, compiled):
    """Random states (some outside the speed range and the region): C = pfctl.runtime =
    pfctl's Controller.command, and the same codes."""
    from pfctl.runtime import ExportedController

    run = runs(name)
    sim, attrs, _ = recorded(run)
    rt = ExportedController.load(exported(name, "json") / "pfctl_controller.json")
    _, _, loop = pfctl_reference(run, sim)
    rng = np.random.default_rng(15)
    n = 3000
    s = rng.uniform(-50, loop.path.length + 50, n)
    p = loop.path.point(s)
    h = loop.path.heading(s)
    off = rng.normal(0, 1, (n, 1)) * rng.choice([3.0, 300.0, 1500.0], (n, 1))
    normal = np.stack([-np.sin(h), np.cos(h)], -1)
    eta = np.column_stack([p + off * normal + rng.normal(0, 60, (n, 2)),
                           h + rng.uniform(-np.pi, np.pi, n)])
    nu = np.column_stack([rng.uniform(-0.5, 3.5, n), rng.normal(0, 0.5, n),
                          rng.normal(0, 0.02, n)])
    xc = np.column_stack([s, 0.0 * s])  # heading branch k0 = 0 (as command's default)
    tau_c, xcd_c, code_c = compiled(name).law(eta, nu, xc)
    tau_r, xcd_r, code_r = rt.law(eta, nu, xc)
    sig = loop.controller.command(eta, nu, s, loop.path, 0.0)
    tau_max = attrs["tau_max"]
    assert tau_error(tau_c, tau_r, tau_max) <= RTOL
    assert tau_error(tau_c, sig["tau_cmd"], tau_max) <= RTOL
    np.testing.assert_allclose(xcd_c, xcd_r, rtol=RTOL, atol=1e-12)
    ref_sd = np.array([loop.s_rate(si, v) for si, v in zip(s, sig["s_dot"])])
    assert np.max(np.abs(xcd_c[:, 0] - ref_sd)) <= RTOL * max(loop.controller.kin.V_d, 1)
    np.testing.assert_array_equal(code_c, code_r)
    assert {0, 1, 2, 3} <= set(code_c.tolist())  # all codes seen, so the test can fail


def test_mirrored_path_gives_mirrored_forces(runs, cc, tmp_path):
    """Frame test: the path and the state mirrored in the x axis (y -> -y, psi -> -psi,
    v -> -v, r -> -r; model and gains conjugated by diag(1, -1, -1)) give X the same and
    Y, N negated."""
    from pfctl.export import render
    from pfctl.export.model import law_numbers, mirrored
    from pfctl.export.provenance import from_checks
    from pfctl.simulate import build_loop

    T = np.array([1.0, -1.0, -1.0])
    for name in ("lawnmower", "paper_circle"):
        run = runs(name)
        spec, d, _ = workflows.load_run_design(run)
        numbers = law_numbers(build_loop(spec, d), d.attrs["R_y"], d.attrs["R_s"])
        prov = from_checks([], "0" * 64, "0" * 64, "0" * 64, numbers["law"], "pass")
        ctl = {}
        for tag, nums in (("plain", numbers), ("mirror", mirrored(numbers))):
            src = tmp_path / name / tag
            src.mkdir(parents=True)
            for fname, text in render("c", nums, prov).items():
                (src / fname).write_text(text)
            ctl[tag] = compile_controller(cc, src, tmp_path / name / f"{tag}_build")
        sim, attrs, xc = recorded(run)
        tau, xcd, code = ctl["plain"].law(sim["eta"], sim["nu"], xc)
        # the mirror image turns the other way: its heading branch is -k0
        tau_m, xcd_m, code_m = ctl["mirror"].law(sim["eta"] * T, sim["nu"] * T,
                                                 xc * [1.0, -1.0])
        assert tau_error(tau_m, tau * T, attrs["tau_max"]) <= RTOL
        assert np.max(np.abs(tau[:, 1:])) > 1e3  # lateral forces are there to flip
        np.testing.assert_allclose(xcd_m, xcd, rtol=RTOL, atol=1e-12)
        np.testing.assert_array_equal(code_m, code)
        # and the unmirrored controller on the mirrored state does NOT give it
        tau_x, _, _ = ctl["plain"].law(sim["eta"] * T, sim["nu"] * T, xc)
        assert tau_error(tau_x, tau * T, attrs["tau_max"]) > 1e-3


# ---------------------------------------------------------------- codes, init, step
def test_validity_codes(runs, exported, compiled):
    from pfctl.runtime import ExportedController

    name = "paper_circle"
    run = runs(name)
    sim, attrs, xc = recorded(run)
    rt = ExportedController.load(exported(name, "json") / "pfctl_controller.json")
    ctl = compiled(name)
    doc = rt.doc
    pmin, pmax, Ry = doc["scheduling"]["p_min"], doc["scheduling"]["p_max"], doc["limits"]["R_y"]
    eta0, nu0, s0 = sim["eta"][-1], sim["nu"][-1], xc[-1]
    far = eta0 + [0.0, 0.0, 0.0]
    x, y, psi_c, _ = rt.path(s0[0])
    far[:2] = [x - np.sin(psi_c) * (Ry + 5), y + np.cos(psi_c) * (Ry + 5)]  # y1 = R_y + 5
    cases = [  # (eta, nu, expected code)
        (eta0, nu0, 0),
        (eta0, nu0 * [0, 1, 1] + [pmin - 0.1, 0, 0], 1),
        (eta0, nu0 * [0, 1, 1] + [pmax + 0.1, 0, 0], 1),
        (far, nu0, 2),
        (far, nu0 * [0, 1, 1] + [pmin - 0.2, 0, 0], 3),
    ]
    eta = np.array([c[0] for c in cases])
    nu = np.array([c[1] for c in cases])
    xcs = np.repeat(xc[-1:], len(cases), 0)
    tau, _, code = ctl.law(eta, nu, xcs)
    assert code.tolist() == [c[2] for c in cases]
    tau_r, _, code_r = rt.law(eta, nu, xcs)
    assert code_r.tolist() == code.tolist()
    assert tau_error(tau, tau_r, attrs["tau_max"]) <= RTOL  # tau written (clipped gain)
    assert np.all(np.abs(tau) > 0)
    # clipping: below p_min the gain is the one at p_min
    at_min = nu0 * [0, 1, 1] + [pmin, 0, 0]
    below = nu0 * [0, 1, 1] + [pmin - 0.1, 0, 0]
    assert np.allclose(rt.signals(eta0, at_min, s0)["K"], rt.signals(eta0, below, s0)["K"])
    # non-finite inputs: code 4 alone, tau and xc_dot zero
    bad = [(np.array([np.nan, 0, 0]), nu0, s0), (eta0, np.array([0, np.inf, 0]), s0),
           (eta0, nu0, np.array([np.nan, 0.0]))]
    for e, n_, x_ in bad:
        t_, xd_, c_ = ctl.law(e[None], n_[None], x_[None])
        assert c_.tolist() == [4] and np.all(t_ == 0) and np.all(xd_ == 0)
        assert rt.law(e, n_, x_)[2] == 4
    # pfctl_step: bad dt -> 8 alone, tau 0, xc unchanged; non-finite -> 4, xc unchanged
    for dt in (-0.5, np.nan, np.inf):
        xn, t_, c_ = ctl.step(dt, eta0, nu0, s0)
        assert c_.tolist() == [8] and np.all(t_ == 0) and np.array_equal(xn[0], s0)
    xn, t_, c_ = ctl.step(0.5, np.array([np.nan, 0, 0]), nu0, s0)
    assert c_.tolist() == [4] and np.array_equal(xn[0], s0)


def test_step_and_init(runs, exported, compiled):
    from pfctl.runtime import ExportedController

    for name in ("lawnmower", "paper_circle"):
        run = runs(name)
        sim, _, xc = recorded(run)
        _, _, loop = pfctl_reference(run, sim)
        ctl = compiled(name)
        rt = ExportedController.load(exported(name, "json") / "pfctl_controller.json")
        # init: s at the closest point, as simulate sets it
        init_c = ctl.init(sim["eta"][:1], sim["nu"][:1])
        assert abs(init_c[0, 0] - sim["s"][0]) <= 1e-9 * max(1.0, loop.path.length)
        assert init_c[0, 1] == xc[0, 1] == rt.init(sim["eta"][0], sim["nu"][0])[1]  # k0
        rng = np.random.default_rng(3)
        pts = np.column_stack([rng.uniform(-800, 800, (20, 2)), np.zeros(20)])
        vels = rng.normal(0, 1, (20, 3))
        got_all = ctl.init(pts, vels)
        # no velocity-observer state: nu changes nothing (not even a non-finite one)
        for other in (np.zeros((20, 3)), np.full((20, 3), np.nan)):
            np.testing.assert_array_equal(ctl.init(pts, other), got_all)
        got = got_all[:, 0]
        want = np.array([loop.path.closest(p[:2]) for p in pts])
        # the squared distance is flat at its minimum: the arc lengths agree to ~1e-5 m
        # (where round-off decides the golden section), the distances to round-off
        def dist(s_, loop=loop, pts=pts):
            return np.hypot(*(loop.path.point(s_) - pts[:, :2]).T)

        assert np.max(np.abs(got - want)) <= 1e-4
        np.testing.assert_allclose(dist(got), dist(want), rtol=1e-12, atol=1e-9)
        got_rt = np.array([rt.init(p, v)[0] for p, v in zip(pts, vels)])
        assert np.max(np.abs(got - got_rt)) <= 1e-4
        # step: tau of the law at the sample, xc advanced by dt * s_dot
        dt = 0.1
        xn, tau, _ = ctl.step(dt, sim["eta"], sim["nu"], xc)
        tau_l, xcd, _ = ctl.law(sim["eta"], sim["nu"], xc)
        np.testing.assert_array_equal(tau, tau_l)
        want = xc + dt * xcd
        if not loop.path.closed:  # the target stops at the ends of an open path
            want = np.where((xcd < 0) & (want < 0), 0.0, want)
            want = np.where((xcd > 0) & (want > loop.path.length), loop.path.length, want)
        np.testing.assert_allclose(xn, want, rtol=0, atol=1e-9)
        xr, _, _ = rt.step(dt, sim["eta"], sim["nu"], xc)
        np.testing.assert_allclose(xn, xr, rtol=0, atol=1e-9)
    # an open path: the target stops exactly at the end
    run = runs("lawnmower")
    sim, _, _ = recorded(run)
    ctl = compiled("lawnmower")
    _, _, loop = pfctl_reference(run, sim)
    Lp = loop.path.length
    p = loop.path.point(Lp - 0.05)
    h = float(loop.path.heading(Lp - 0.05))
    eta = np.array([[p[0] + 5 * np.cos(h), p[1] + 5 * np.sin(h), h]])
    nu = np.array([[2.0, 0.0, 0.0]])
    xn, _, _ = ctl.step(1.0, eta, nu, [[Lp - 0.05, 0.0]])
    assert xn[0, 0] == Lp
    _, xcd, _ = ctl.law(eta, nu, [[Lp, 0.0]])
    assert xcd[0, 0] == 0.0


# ---------------------------------------------------------------- refusal and provenance
def _tamper_design_keep_sim_consistent(run: Path, edit_h5):
    """Negate the gain W (C.2 fails) and re-seal; point sim.h5 at the new design."""
    with edit_h5(run / "design.h5") as f:
        f["design/W"][...] = -f["design/W"][...]
    with edit_h5(run / "sim.h5") as f:
        f["sim"].attrs["design_sha256"] = hdf5.sha256_file(run / "design.h5")


@pytest.mark.slow
def test_tampered_design_is_refused(runs, copy_run, edit_h5, snapshot, cli):
    run = copy_run(runs("paper_circle"), "tampered")
    _tamper_design_keep_sim_consistent(run, edit_h5)
    # a forged verify.json saying "pass" is not trusted
    (run / "verify.json").write_text(json.dumps({"overall": "pass", "checks": []}))
    before = snapshot(run)
    for fmt in ("c", "json", "ros2"):
        res = cli("export", run, "--format", fmt)
        assert res.exit_code == 1, res.output
        assert "C.2 vertex LMI on grid is fail" in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1
        assert snapshot(run) == before


def test_tampered_trajectory_is_refused(runs, copy_run, edit_h5, snapshot, cli):
    run = copy_run(runs("paper_circle"), "tampered_sim")
    with edit_h5(run / "sim.h5") as f:
        V1 = f["sim/V1"][...]
        V1[len(V1) // 2:] *= 3.0
        f["sim/V1"][...] = V1
    before = snapshot(run)
    res = cli("export", run, "--format", "c", "--out", run / "out")
    assert res.exit_code == 1
    # verify recomputes V1 from the states: the edit fails "recorded signals"
    assert "is fail" in res.stderr and "recorded signals" in res.stderr
    assert snapshot(run) == before


def test_design_without_matching_sim_is_bad_input(runs, copy_run, edit_h5, snapshot, cli):
    run = copy_run(runs("paper_circle"), "mismatch")
    with edit_h5(run / "design.h5") as f:
        f["design/W"][...] = -f["design/W"][...]
    before = snapshot(run)
    res = cli("export", run, "--format", "json")
    assert res.exit_code == 2 and "design sha256 mismatch" in res.stderr
    assert snapshot(run) == before


def test_bad_input_one_line_exit_2(runs, tmp_path, cli, snapshot, copy_run):
    run = runs("paper_circle")
    before = snapshot(run)
    for args, needle in [((tmp_path / "nope", "--format", "c"), "not a run directory"),
                         ((run, "--format", "fortran"), "expected one of c, json, ros2")]:
        res = cli("export", *args)
        assert res.exit_code == 2, res.output
        assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert snapshot(run) == before
    no_sim = copy_run(run, "no_sim")
    (no_sim / "sim.h5").unlink()
    before = snapshot(no_sim)
    res = cli("export", no_sim, "--format", "c", "--out", no_sim / "new")
    assert res.exit_code == 2 and "run pfctl simulate" in res.stderr
    assert snapshot(no_sim) == before


def test_uncertified_refused_then_marked(runs, cli, tmp_path, snapshot):
    run = runs("paper_literal")
    before = snapshot(run)
    res = cli("export", run, "--format", "c", "--out", tmp_path / "refused")
    assert res.exit_code == 1 and "not certified" in res.stderr
    assert not (tmp_path / "refused").exists() and snapshot(run) == before
    for fmt in ("c", "json", "ros2"):
        out = tmp_path / fmt
        res = cli("export", run, "--format", fmt, "--out", out, "--allow-uncertified")
        assert res.exit_code == 0, res.output
        for f in sorted(out.iterdir()):
            head = f.read_text().splitlines()[:3]
            if f.suffix == ".json":
                prov = json.loads(f.read_text())["provenance"]
                assert prov["certified"] is False and prov["verify_overall"] == "fail"
                assert "C.1 kinematic decrease is fail" in prov["uncertified_reason"]
            else:
                assert any("UNCERTIFIED" in x and "C.1 kinematic decrease is fail" in x
                           for x in head), (f, head)
    assert "#define PFCTL_CERTIFIED 0" in (tmp_path / "c" / "pfctl_controller.h").read_text()


def test_provenance_and_reproducible_bytes(runs, exported, tmp_path, repo_root):
    run = runs("paper_circle")
    text = (repo_root / "configs" / "paper_circle.yaml").read_text(encoding="utf-8")
    sha = hdf5.sha256_text(text)
    for fmt in ("c", "json", "ros2"):
        first = exported("paper_circle", fmt)
        again = tmp_path / fmt
        workflows.run_export(run, fmt, again)
        names = sorted(p.name for p in first.iterdir())
        assert names == sorted(p.name for p in again.iterdir())
        for n in names:
            body = (first / n).read_bytes()
            assert body == (again / n).read_bytes()
            s = body.decode()
            for needle in (sha, "0.1.0", "NED", "x north", "relative to a current",
                           "C.2 vertex LMI on grid", "rad"):
                assert needle in s, (n, needle)
    h = (exported("paper_circle", "c") / "pfctl_controller.h").read_text()
    assert "CERTIFIED: pfctl verify passes" in h and "#define PFCTL_NX 2" in h
    for code in ("PFCTL_SPEED_RANGE 1", "PFCTL_OUTSIDE_REGION 2", "PFCTL_NONFINITE 4"):
        assert f"#define {code}" in h


def test_c_uses_only_math_h(exported):
    for name in ("paper_circle", "paper_literal"):
        src = exported(name, "c")
        for f in src.iterdir():
            incl = [x for x in f.read_text().splitlines() if x.startswith("#include")]
            assert set(incl) <= {"#include <math.h>", '#include "pfctl_controller.h"'}


# ---------------------------------------------------------------- JSON and ROS 2 numbers
def test_json_numbers_come_from_the_design(runs, exported):
    from pfctl import paths as paths_mod
    from pfctl import vessel as vessel_mod

    for name in ("paper_circle", "uncertain_inertia", "lawnmower"):
        run = runs(name)
        doc = json.loads((exported(name, "json") / "pfctl_controller.json").read_text())
        spec, d, _ = workflows.load_run_design(run)
        W_ends = d.W_ends()
        assert np.array_equal(doc["gains"]["W_min"], W_ends[0])
        assert np.array_equal(doc["gains"]["W_max"], W_ends[1])
        assert np.array_equal(doc["gains"]["P"], d.P)
        assert np.array_equal(doc["gains"]["Kz"], d.Kz_law)
        assert doc["gains"]["mu"] == d.attrs["mu"]
        assert [doc["scheduling"]["p_min"], doc["scheduling"]["p_max"]] == list(d.p_range)
        assert np.array_equal(doc["model"]["M"], d.M)
        ves = vessel_mod.from_spec(spec.vessel)
        assert np.array_equal(doc["model"]["D1"], ves.D1)
        # D(p) = D0 + p D1 equals the design's D at its corners of nominal q
        for theta, Dj in zip(d.vertices, d.D):
            if np.allclose(theta[1:], ves.q_nominal):
                np.testing.assert_allclose(
                    np.add(doc["model"]["D0"], theta[0] * np.asarray(doc["model"]["D1"])),
                    Dj, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(np.asarray(doc["gains"]["P_inv"]) @ d.P, np.eye(3),
                                   atol=1e-9)
        path = paths_mod.from_spec(spec.path)
        assert doc["path"]["closed"] == path.closed and doc["path"]["length"] == path.length
        assert np.array_equal(doc["path"]["kappa"], path.k)
        assert [doc["limits"]["R_y"], doc["limits"]["R_s"]] == [d.attrs["R_y"], d.attrs["R_s"]]
        assert "clip(nu[0], p_min, p_max)" in doc["rules"]["scheduling"]
        assert doc["states"] == ["s", "k0"]


def _flat(v):
    if isinstance(v, list) and v and isinstance(v[0], list):
        return [x for row in v for x in row]
    return v


def test_ros2_parameters_match_json(exported):
    for name in ("paper_circle", "lawnmower"):
        doc = json.loads((exported(name, "json") / "pfctl_controller.json").read_text())
        text = (exported(name, "ros2") / "pfctl_controller.ros2.yaml").read_text()
        y = yaml.safe_load(text)
        assert list(y) == ["pfctl_controller"] and list(y["pfctl_controller"]) == [
            "ros__parameters"]
        par = y["pfctl_controller"]["ros__parameters"]
        n_numbers = 0
        for sect in ("guidance", "path", "scheduling", "gains", "model", "limits", "init"):
            assert set(par[sect]) == set(doc[sect]), sect
            for k, v in doc[sect].items():
                got, want = par[sect][k], _flat(v)
                assert got == want, (sect, k)
                if isinstance(want, list):
                    assert all(type(g) is type(w) for g, w in zip(got, want)), (sect, k)
                    n_numbers += len(want)
                else:
                    assert type(got) is type(want), (sect, k)
        assert len(par["gains"]["W_min"]) == 9 and n_numbers > 60
        assert par["law"] == doc["law"] and par["states"] == ["s", "k0"]
        assert par["provenance"]["spec_sha256"] == doc["provenance"]["spec_sha256"]
        assert par["provenance"]["check_names"] == [c["name"] for c in
                                                    doc["provenance"]["checks"]]
        assert "rows first" in par["provenance"]["matrix_layout"]


# ------------------------------------------------- the current law (feedforward_current)
def _current_setup(runs, exported, compiled):
    from pfctl.runtime import ExportedController
    from pfctl.simulate import build_loop

    run = runs("current_circle")
    sim, attrs, xc = recorded(run)
    spec, d, _ = workflows.load_run_design(run)
    loop = build_loop(spec, d)
    loop = loop.started(_full_states(loop, sim["eta"][:1], sim["nu"][:1], xc[:1]))
    assert loop.rows.k0[0] == xc[0, 1]  # the recorded heading branch
    ctl = CController(compiled("current_circle").exe, nx=12)
    rt = ExportedController.load(exported("current_circle", "json") / "pfctl_controller.json")
    return sim, attrs, xc, loop, ctl, rt


def _full_states(loop, eta, nu, xc):
    X = np.zeros((len(eta), loop.n_states))
    X[:, :3], X[:, 3:6], X[:, 6], X[:, loop.ix_obs] = eta, nu, xc[:, 0], xc[:, 2:]
    return X


def _rate_error(got, ref, floor):
    return np.max(np.abs(got - ref) / np.maximum(np.abs(ref), floor))


def test_c_current_law_reproduces_sim(runs, exported, compiled, capsys):
    """configs/current_circle.yaml: the exported law (PFCTL_NX 12) at every recorded sample
    gives sim.h5's tau_cmd, and xc_dot = [s_dot, 0, q_hat_dot, V_hat_dot, nu_hat_dot,
    b_hat_dot] of pfctl's closed loop, to 1e-9 relative."""
    sim, attrs, xc, loop, ctl, rt = _current_setup(runs, exported, compiled)
    assert xc.shape[1] == 12
    tau, xcd, code = ctl.law(sim["eta"], sim["nu"], xc)
    ref = loop.rhs(_full_states(loop, sim["eta"], sim["nu"], xc))
    err_tau = tau_error(tau, sim["tau_cmd"], attrs["tau_max"])
    Vd, k2 = loop.controller.kin.V_d, loop.current_law.observer.k2
    err_s = _rate_error(xcd[:, 0], ref[:, 6], Vd)
    assert np.all(xcd[:, 1] == 0.0)  # k0 is a constant
    err_q = _rate_error(xcd[:, 2:4], ref[:, loop.ix_obs][:, :2], Vd)
    err_v = _rate_error(xcd[:, 4:6], ref[:, loop.ix_obs][:, 2:4], k2 * 1.0)
    # the bias observer: nu_hat_dot ~ nu_dot, b_hat_dot = l2 e (floors: their scales)
    bo = loop.current_law.bias
    err_n = _rate_error(xcd[:, 6:9], ref[:, loop.ix_obs][:, 4:7], 1e-3)
    err_f = _rate_error(xcd[:, 9:], ref[:, loop.ix_obs][:, 7:], bo.l2 * 1e-3)
    with capsys.disabled():
        print(f"\ncurrent_circle: tau {err_tau:.3e}, s_dot {err_s:.3e}, q_hat_dot "
              f"{err_q:.3e}, V_hat_dot {err_v:.3e}, nu_hat_dot {err_n:.3e}, b_hat_dot "
              f"{err_f:.3e}")
    assert max(err_tau, err_s, err_q, err_v, err_n, err_f) <= RTOL
    tau_r, xcd_r, code_r = rt.law(sim["eta"], sim["nu"], xc)
    assert tau_error(tau_r, tau, attrs["tau_max"]) <= RTOL
    np.testing.assert_allclose(xcd_r, xcd, rtol=RTOL, atol=1e-12)
    np.testing.assert_array_equal(code, code_r)


def test_c_current_law_off_trajectory(runs, exported, compiled):
    """Random states with estimates inside and beyond the saturation radius r0 (and beyond
    r1): C = pfctl.runtime = pfctl.current.command."""
    sim, attrs, _, loop, ctl, rt = _current_setup(runs, exported, compiled)
    rng = np.random.default_rng(12)
    n = 2000
    s = rng.uniform(0, loop.path.length, n)
    p, h = loop.path.point(s), loop.path.heading(s)
    off = rng.normal(0, 1, (n, 1)) * rng.choice([3.0, 100.0, 600.0], (n, 1))
    normal = np.stack([-np.sin(h), np.cos(h)], -1)
    q = p + off * normal + rng.normal(0, 20, (n, 2))
    eta = np.column_stack([q, h + rng.uniform(-np.pi, np.pi, n)])
    nu = np.column_stack([rng.uniform(0.3, 3.0, n), rng.normal(0, 0.3, n),
                          rng.normal(0, 0.01, n)])
    ang = rng.uniform(-np.pi, np.pi, n)
    mag = rng.uniform(0, 0.8, n)  # r0 = 0.5, r1 = 0.6: every branch of the saturation
    from pfctl.guidance import heading_branch

    k0 = heading_branch(eta[:, 2], s, loop.path)  # psi_f in [-pi, pi): as the wrapped loop
    f0 = np.asarray(loop.current_law.bias.f0)  # bias estimates on every saturation branch
    Minv = loop.vessel.Minv
    xc = np.column_stack([s, k0, q + rng.normal(0, 5, (n, 2)), mag * np.cos(ang),
                          mag * np.sin(ang), nu + rng.normal(0, [0.05, 0.05, 1e-3], (n, 3)),
                          (rng.uniform(-2, 2, (n, 3)) * f0) @ Minv.T])
    from pfctl.simulate import build_loop

    loop = build_loop(*workflows.load_run_design(runs("current_circle"))[:2])  # wrapped
    tau_c, xcd_c, code_c = ctl.law(eta, nu, xc)
    tau_r, xcd_r, code_r = rt.law(eta, nu, xc)
    X = _full_states(loop, eta, nu, xc)
    sig = loop.evaluate(X)
    ref = loop.rhs(X)
    tau_max = attrs["tau_max"]
    assert tau_error(tau_c, sig["tau_cmd"], tau_max) <= RTOL
    assert tau_error(tau_r, sig["tau_cmd"], tau_max) <= RTOL
    assert _rate_error(xcd_c[:, 2:], ref[:, loop.ix_obs], 1e-3) <= RTOL
    np.testing.assert_allclose(xcd_c, xcd_r, rtol=RTOL, atol=1e-12)
    np.testing.assert_array_equal(code_c, code_r)
    assert np.mean(mag > 0.5) > 0.3  # the saturated branch is exercised
    assert np.mean(np.abs(xc[:, 9:] @ loop.vessel.M.T) > f0) > 0.3  # and the bias's


def test_c_current_step_is_the_exact_observer_solution(runs, exported, compiled):
    """pfctl_step: s by Euler, the observer by the exact solution over dt with q and
    R(psi) [u, v] held: equal to pfctl.runtime (augmented matrix exponential) and to an
    independent fine Runge-Kutta integration of the held system."""
    from scipy.integrate import solve_ivp

    sim, _, xc, loop, ctl, rt = _current_setup(runs, exported, compiled)
    k1, k2 = loop.current_law.observer.k1, loop.current_law.observer.k2
    idx = np.arange(0, len(sim["t"]), 40)
    eta, nu, x0 = sim["eta"][idx], sim["nu"][idx], xc[idx]
    for dt in (0.1, 2.0, 30.0):
        xn, tau, _ = ctl.step(dt, eta, nu, x0)
        tau_l, xcd, _ = ctl.law(eta, nu, x0)
        np.testing.assert_array_equal(tau, tau_l)
        np.testing.assert_allclose(xn[:, 0], x0[:, 0] + dt * xcd[:, 0], rtol=0, atol=1e-9)
        xr, _, _ = rt.step(dt, eta, nu, x0)
        np.testing.assert_allclose(xn, xr, rtol=1e-10, atol=1e-9)
        for j in range(0, len(idx), 5):
            c, sn = np.cos(eta[j, 2]), np.sin(eta[j, 2])
            vel = np.array([c * nu[j, 0] - sn * nu[j, 1], sn * nu[j, 0] + c * nu[j, 1]])

            def f(t, x, j=j, vel=vel):
                qt = eta[j, :2] - x[:2]
                return np.concatenate([vel + x[2:] + k1 * qt, k2 * qt])

            ode = solve_ivp(f, (0, dt), x0[j, 2:6], method="DOP853", rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(xn[j, 2:6], ode.y[:, -1], rtol=1e-9, atol=1e-8)
            # the bias observer with nu and tau held: nu_hat' = M^-1 (tau - D(u) nu) +
            # b_hat + l1 (nu - nu_hat), b_hat' = l2 (nu - nu_hat)
            ves, bo = loop.vessel, loop.current_law.bias
            a = ves.Minv @ (tau[j] - ves.D(nu[j, 0]) @ nu[j])

            def fb(t, x, j=j, a=a, bo=bo):
                ev = nu[j] - x[:3]
                return np.concatenate([a + x[3:] + bo.l1 * ev, bo.l2 * ev])

            ode = solve_ivp(fb, (0, dt), x0[j, 6:], method="DOP853", rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(xn[j, 6:], ode.y[:, -1], rtol=1e-9, atol=1e-11)
        assert np.all(xn[:, 1] == x0[:, 1])  # k0 is a constant


def test_c_current_init_is_the_simulated_start(runs, exported, compiled, capsys):
    """pfctl_init(eta, nu, xc) starts the controller as pfctl simulate does (docs/theory.md
    sec. 9.11): xc = /sim/xc at t = 0 (q_hat = q, V_hat = 0, nu_hat = nu, b_hat = 0), so
    the bias observer's error and b_hat_dot are 0 there, and pfctl_law on the init'd xc
    (not the recorded one) gives /sim/tau_cmd at t = 0. The old start nu_hat = 0 would
    move the estimate at once, b_hat_dot = l2 nu(0) (checked, so the test can fail)."""
    sim, attrs, xc, loop, ctl, rt = _current_setup(runs, exported, compiled)
    eta0, nu0 = sim["eta"][:1], sim["nu"][:1]
    init = ctl.init(eta0, nu0)
    assert abs(init[0, 0] - sim["s"][0]) <= 1e-9 * loop.path.length
    assert init[0, 1] == xc[0, 1]  # the recorded heading branch k0
    np.testing.assert_array_equal(init[0, 2:4], eta0[0, :2])  # q_hat = q
    np.testing.assert_array_equal(init[0, 4:6], np.zeros(2))  # V_hat = 0
    np.testing.assert_array_equal(init[0, 6:9], nu0[0])  # nu_hat = nu
    np.testing.assert_array_equal(init[0, 9:], np.zeros(3))  # b_hat = 0
    np.testing.assert_array_equal(init[0, 2:], xc[0, 2:])  # the recorded start
    init_rt = rt.init(eta0[0], nu0[0])
    assert abs(init_rt[0] - init[0, 0]) <= 1e-4
    np.testing.assert_array_equal(init_rt[1:], init[0, 1:])
    # a non-finite nu leaves nu_hat at 0 (the law then returns PFCTL_NONFINITE anyway)
    bad = ctl.init(eta0, [[np.nan, 0.0, 0.0]])
    np.testing.assert_array_equal(bad[0, 6:], np.zeros(6))
    np.testing.assert_array_equal(bad[0, :6], init[0, :6])
    np.testing.assert_array_equal(rt.init(eta0[0], [np.nan, 0.0, 0.0]), bad[0])
    # the first force of the exported start is the simulated one. Only s differs from the
    # recorded start: the two closest-point searches agree to ds ~ 2e-7 m here (a flat
    # minimum; bounded above), so allow what ds moves: |dtau/ds| |ds| (central difference)
    tau, xcd, code = ctl.law(eta0, nu0, init)
    tau_r, xcd_r, _ = rt.law(eta0, nu0, init_rt[None])
    ref, tau_max = sim["tau_cmd"][:1], np.asarray(attrs["tau_max"])
    h, ds = 1e-3, abs(init[0, 0] - sim["s"][0])
    plus, minus = init.copy(), init.copy()
    plus[0, 0] += h
    minus[0, 0] -= h
    dtau_ds = (ctl.law(eta0, nu0, plus)[0] - ctl.law(eta0, nu0, minus)[0]) / (2 * h)
    allowed = 2 * np.abs(dtau_ds) * ds + RTOL * np.maximum(np.abs(ref), tau_max)
    with capsys.disabled():
        print(f"\ncurrent_circle start: |ds| {ds:.2e} m, tau(init) vs /sim/tau_cmd[0]: C "
              f"{tau_error(tau, ref, tau_max):.3e}, runtime {tau_error(tau_r, ref, tau_max):.3e}"
              f", allowed {np.max(allowed / np.maximum(np.abs(ref), tau_max)):.3e}")
    assert np.all(np.abs(tau - ref) <= allowed) and np.all(np.abs(tau_r - ref) <= allowed)
    assert (code[0] & 4) == 0
    np.testing.assert_array_equal(xcd[0, 9:], np.zeros(3))  # b_hat' = l2 (nu - nu_hat)
    # mutation: the old start nu_hat = 0 is not at rest
    bo = loop.current_law.bias
    assert bo.enabled and bo.l2 > 0
    old = init.copy()
    old[0, 6:9] = 0.0
    _, xcd_old, _ = ctl.law(eta0, nu0, old)
    np.testing.assert_allclose(xcd_old[0, 9:], bo.l2 * nu0[0], rtol=1e-12)
    assert abs(xcd_old[0, 9]) > 1e-3
