"""verify.lyapunov.residual_level (docs/theory.md sec. 6.5): the vectorized refinement
against the golden-section search it replaced (kept here as the reference) and against a
dense brute force in the (X, Z) plane."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfctl.verify.lyapunov import residual_level


def _reference(b1, lam, a1, a0, c1, cx, cz, n=20001) -> float:
    """residual_level as it was: rays, then 80 golden-section steps on the best bracket."""
    if b1 <= 0 or lam <= 0 or a1 >= 2 * np.sqrt(b1 * lam):
        return float("inf")
    sb, sl = math.sqrt(b1), math.sqrt(lam)
    th = np.linspace(0.0, np.pi / 2, n)
    c, s = np.cos(th), np.sin(th)
    q = 1.0 - a1 * c * s / (sb * sl)
    rho = np.maximum(a0 * s / sl + c1 * c / sb, 0.0) / q
    vals = rho**2 * (cx * c**2 / b1 + cz * s**2 / lam)

    def level(t):
        c, s = math.cos(t), math.sin(t)
        q = 1.0 - a1 * c * s / (sb * sl)
        rho = max(a0 * s / sl + c1 * c / sb, 0.0) / q
        return rho**2 * (cx * c**2 / b1 + cz * s**2 / lam)

    j = int(np.argmax(vals))
    lo, hi = float(th[max(j - 1, 0)]), float(th[min(j + 1, n - 1)])
    for _ in range(80):
        a = hi - 0.618033988749895 * (hi - lo)
        b = lo + 0.618033988749895 * (hi - lo)
        if level(a) > level(b):
            hi = b
        else:
            lo = a
    return float(max(vals[j], level(0.5 * (lo + hi))))


def _cases(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        b1, lam = 10.0 ** rng.uniform(-6, 2, 2)
        a1 = rng.uniform(0, 1.999) * 2 * math.sqrt(b1 * lam) * rng.choice([0.0, 1.0, 1.0])
        a0, c1 = 10.0 ** rng.uniform(-4, 2, 2) * rng.choice([0.0, 1.0, 1.0, 1.0], 2)
        cx, cz = 0.5, 10.0 ** rng.uniform(-3, 3)
        yield b1, lam, a1, a0, c1, cx, cz


def test_equals_the_golden_section_reference():
    for args in _cases(400, 11):
        new, ref = residual_level(*args), _reference(*args)
        assert new == pytest.approx(ref, rel=1e-9, abs=0.0), args
        assert new >= ref * (1 - 1e-12), args  # never below: best ray kept, then refined


def test_the_sweeps_regime_b1_much_smaller_than_lam():
    # b1 << lam: the peak sits between rays; both refinements find it
    args = (1e-6, 50.0, 0.0, 3.0, 0.02, 0.5, 40.0)
    assert residual_level(*args) == pytest.approx(_reference(*args), rel=1e-9)


@pytest.mark.parametrize("args", list(_cases(20, 5)))
def test_against_a_dense_brute_force(args):  # 20 cases, each a 2e6-direction scan
    """Largest V1 on the set {bound >= 0}, on 2e6 directions of the *unscaled* (X, Z)
    plane, where the boundary's radius is the root of the bound along the direction: the
    level is attained, and nothing larger is found."""
    b1, lam, a1, a0, c1, cx, cz = args
    lev = residual_level(*args)
    if not np.isfinite(lev):
        assert a1 >= 2 * math.sqrt(b1 * lam)
        return
    ph = np.linspace(0.0, np.pi / 2, 2_000_001)
    c, s = np.cos(ph), np.sin(ph)
    r = np.maximum(a0 * s + c1 * c, 0.0) / (b1 * c**2 + lam * s**2 - a1 * c * s)
    brute = float(np.max(r**2 * (cx * c**2 + cz * s**2)))
    assert brute == pytest.approx(lev, rel=1e-6)
    assert brute <= lev * (1 + 1e-9)


def test_not_negative_definite_is_inf():
    assert residual_level(1.0, 1.0, 2.0, 1.0, 1.0, 0.5, 1.0) == float("inf")
    assert residual_level(0.0, 1.0, 0.0, 1.0, 1.0, 0.5, 1.0) == float("inf")


def _hard_cases(n, seed, closest=-9):
    """Near the edge of negative definiteness (a1 -> 2 sqrt(b1 lam), to a relative
    ``10**closest``): a narrow, high peak."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        b1, lam = 10.0 ** rng.uniform(-6, 2, 2)
        a1 = (1 - 10.0 ** rng.uniform(closest, -1)) * 2 * math.sqrt(b1 * lam)
        a0, c1 = 10.0 ** rng.uniform(-4, 2, 2)
        yield b1, lam, a1, a0, c1, 0.5, 10.0 ** rng.uniform(-3, 3)


def test_the_coarse_scan_finds_the_best_ray_of_the_full_scan():
    """The coarse-then-window scan gives bitwise the level of a scan of every ray."""
    for args in list(_cases(400, 11)) + list(_hard_cases(200, 3)):
        assert residual_level(*args) == residual_level(*args, coarse=1), args


def test_narrow_peaks_equal_the_reference():
    """Closer to the edge than 1e-6 the level itself is ill-conditioned (1 - a1 cs/(...)
    cancels: round-off / margin, 2e-8 relative at a margin of 1e-9), in both versions."""
    for args in _hard_cases(200, 3, closest=-6):
        assert residual_level(*args) == pytest.approx(_reference(*args), rel=1e-9,
                                                      abs=0.0), args


def test_compiled_search_is_the_vectorized_one_to_the_last_bit(monkeypatch):
    """The sweep workers' compiled search (verify.residual_jit) gives the numpy search's
    level bit for bit, with and without the cross term, and on the coarse=1 scan."""
    from pfctl.kernel_jit import available
    from pfctl.verify import residual_jit

    if not available():
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(7)
    cases = []
    for i in range(400):
        b1, lam = 10 ** rng.uniform(-4, 0, 2)
        a1 = rng.uniform(0, 1.95) * np.sqrt(b1 * lam) * (i % 2)
        a0, c1 = 10 ** rng.uniform(-5, 1, 2)
        cases.append((b1, lam, a1, a0, c1, 0.5, 10 ** rng.uniform(-2, 2)))
    cases.append((0.02, 0.3, 0.0, 0.0, 0.05, 0.5, 1.0))  # no a0: the peak at a ray's end
    got = {}
    for on in (False, True):
        monkeypatch.setattr(residual_jit, "active", lambda on=on: on)
        got[on] = [residual_level(*c) for c in cases] + [
            residual_level(*cases[0], coarse=1), residual_level(*cases[1], n=2001)]
    assert got[True] == got[False]
    # and the search is not trivially constant: the levels span decades
    assert max(got[True]) / min(got[True]) > 1e3
