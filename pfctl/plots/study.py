"""Figures of a study (``pfctl sweep``): one function per figure.

Each takes the table's rows (mappings of column -> value) and writes one PNG atomically
with matplotlib's Figure API (no pyplot, no backend switch). :func:`write_plots` picks the
figures a study calls for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def prewarm() -> None:
    """Import what the figures need and build matplotlib's mathtext grammar (the log
    axes' tick labels, ~0.15 s once per process): :func:`pfctl.sweep.run_study` calls it
    in a thread while the workers run, so that the figures at the end only draw."""
    from matplotlib.backends import backend_agg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401
    from matplotlib.mathtext import MathTextParser

    MathTextParser("agg").parse(r"$10^{-1}$", dpi=72)


def _text(v) -> str:
    from ..sweep.table import text

    return text(v)


def _save(fig, target: Path) -> Path:
    from ..io.hdf5 import atomic_path

    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return target


def _figure(**kw):
    from matplotlib.figure import Figure

    return Figure(**kw)


def _num(rows, key):
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows], float)


def _bins(x, n=30):
    x = x[np.isfinite(x) & (x > 0)]
    if x.size == 0:
        return n, False
    lo, hi = x.min(), x.max()
    if hi > 100 * lo:
        return np.geomspace(lo, hi * 1.0001, n + 1), True
    return n, False


def _groups(rows, keys):
    labels, groups, where = [], [], {}
    for r in rows:
        lab = ", ".join(_text(r[k]) for k in keys)
        if lab not in where:
            where[lab] = len(labels)
            labels.append(lab)
            groups.append([])
        groups[where[lab]].append(r)
    return labels, groups


def _ecdf(ax, x, label):
    n = x.size
    x = np.sort(x[np.isfinite(x)])
    if x.size == 0:
        return
    y = np.arange(1, x.size + 1) / n
    ax.step(x, y, where="post", label=f"{label} (n={n})" if label else f"n={n}")
    if x.min() > 0 and x.max() > 100 * x.min():
        ax.set_xscale("log")


def heatmap(rows, a: str, b: str, metric: str, title: str, target: Path) -> Path:
    """A two-axis grid: ``metric`` over axes ``a`` (rows) and ``b`` (columns), each cell
    labelled with its value (or the status where there is none)."""
    va = list(dict.fromkeys(_text(r[a]) for r in rows))
    vb = list(dict.fromkeys(_text(r[b]) for r in rows))
    ia, ib = {v: i for i, v in enumerate(va)}, {v: j for j, v in enumerate(vb)}
    Z = np.full((len(va), len(vb)), np.nan)
    S = [["" for _ in vb] for _ in va]
    for r in rows:
        i, j = ia[_text(r[a])], ib[_text(r[b])]
        v = r.get(metric)
        Z[i, j] = np.nan if v is None else v
        S[i][j] = r["status"]
    fig = _figure(figsize=(1.6 * len(vb) + 3, 1.1 * len(va) + 2.5))
    ax = fig.subplots()
    im = ax.imshow(np.ma.masked_invalid(Z), cmap="viridis", aspect="auto")
    for i in range(len(va)):
        for j in range(len(vb)):
            ok = np.isfinite(Z[i, j])
            light = ok and im.norm(Z[i, j]) > 0.6
            ax.text(j, i, f"{Z[i, j]:.3g}" if ok else S[i][j], ha="center",
                    va="center", color="k" if light or not ok else "w", fontsize=8)
    ax.set_xticks(range(len(vb)), vb)
    ax.set_yticks(range(len(va)), va)
    ax.set_xlabel(b)
    ax.set_ylabel(a)
    fig.colorbar(im, ax=ax, label=metric)
    ax.set_title(f"{title}: {metric}")
    fig.tight_layout()
    return _save(fig, target)


def line(rows, a: str, metric: str, title: str, target: Path) -> Path:
    """A one-axis grid: ``metric`` against axis ``a`` (a bar chart for non-numbers)."""
    x = [r[a] for r in rows]
    y = _num(rows, metric)
    fig = _figure(figsize=(7, 4))
    ax = fig.subplots()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
        ax.plot(x, y, "o-")
    else:
        ax.bar([_text(v) for v in x], y)
    ax.set_xlabel(a)
    ax.set_ylabel(metric)
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{title}: {metric}")
    fig.tight_layout()
    return _save(fig, target)


def histograms(rows, keys: list[str], title: str, target: Path) -> Path:
    """Monte Carlo: histograms of final and RMS |y1|, peak force and settling time, one
    curve per grid point (``keys``: the grid axes)."""
    labels, groups = _groups(rows, keys)
    fig = _figure(figsize=(10, 7))
    axs = fig.subplots(2, 2)
    for ax, (key, name) in zip(axs.flat, [
            ("final_abs_y1", "final |y1| [m]"), ("rms_y1", "RMS |y1| [m]"),
            ("peak_force_over_capacity", "peak |tau| / capacity [-]"),
            ("settling_time_5m", "settling time to 5 m [s]")]):
        bins, logx = _bins(_num(rows, key))
        for lab, g in zip(labels, groups):
            x = _num(g, key)
            x = x[np.isfinite(x)]
            if x.size:
                ax.hist(x, bins=bins, histtype="step", lw=1.5, label=lab or None)
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(name)
        ax.set_ylabel("scenarios")
        ax.grid(True, alpha=0.3)
    if any(labels):
        axs[0, 0].legend(fontsize=8)
    fig.suptitle(f"{title}: {len(rows)} scenarios")
    # fixed margins, not tight_layout (which draws the figure once more: half the cost)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.08, top=0.93, wspace=0.22,
                        hspace=0.28)
    return _save(fig, target)


def ecdf(rows, keys: list[str], title: str, target: Path) -> Path:
    """Monte Carlo: empirical CDFs of final and RMS |y1|, one per grid point."""
    labels, groups = _groups(rows, keys)
    fig = _figure(figsize=(11, 4.5))
    axs = fig.subplots(1, 2)
    for ax, (key, name) in zip(axs, [("final_abs_y1", "final |y1| [m]"),
                                     ("rms_y1", "RMS |y1| [m]")]):
        for lab, g in zip(labels, groups):
            _ecdf(ax, _num(g, key), lab)
        ax.set_xlabel(name)
        ax.set_ylabel("fraction of scenarios <= x")
        ax.grid(True, which="both", alpha=0.3)
        if any(labels):
            ax.legend(fontsize=8)
    fig.suptitle(f"{title}: empirical CDF of the cross-track error")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.12, top=0.89, wspace=0.2)
    return _save(fig, target)


def compare(rows, axis: str, title: str, target: Path) -> Path:
    """Box plots of final and RMS |y1| by the values of ``axis``, and their ECDFs."""
    labels, groups = _groups(rows, [axis])
    fig = _figure(figsize=(15, 4.5))
    axs = fig.subplots(1, 3)
    for ax, (key, name) in zip(axs[:2], [("final_abs_y1", "final |y1| [m]"),
                                         ("rms_y1", "RMS |y1| [m]")]):
        data = [_num(g, key) for g in groups]
        data = [d[np.isfinite(d)] for d in data]
        ax.boxplot([d if d.size else [np.nan] for d in data], showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels)
        if all(d.size and d.min() > 0 for d in data) and \
                max(d.max() for d in data) > 100 * min(d.min() for d in data):
            ax.set_yscale("log")
        ax.set_ylabel(name)
        ax.set_title(f"{name} by {axis}")
        ax.grid(True, which="both", alpha=0.3)
    for lab, g in zip(labels, groups):
        _ecdf(axs[2], _num(g, "rms_y1"), lab)
    axs[2].set_xlabel("RMS |y1| [m]")
    axs[2].set_ylabel("fraction of scenarios <= x")
    axs[2].grid(True, which="both", alpha=0.3)
    axs[2].legend(fontsize=8)
    fig.suptitle(f"{title}: cross-track error, {len(rows)} scenarios")
    fig.tight_layout()
    return _save(fig, target)


def steady_state(rows, axis: str, title: str, target: Path) -> Path:
    """The comparison at a glance: per value of ``axis`` (e.g. the controller), the
    empirical CDF of the steady-state |y1| (``steady_abs_y1``, log axis) and of the
    capture time (``capture_time``); a curve that stays below 1 counts the scenarios
    never captured (or failed). Legends give the median and p95."""
    from ..sweep.study import CAPTURE_LEVEL, STEADY_WINDOW
    from ..sweep.summary import compare_summary

    summ = compare_summary(rows, axis)["groups"]
    labels, groups = _groups(rows, [axis])
    fig = _figure(figsize=(12, 4.8))
    axs = fig.subplots(1, 2)
    for lab, g in zip(labels, groups):
        done = [r for r in g if r.get("status") == "completed"]
        x = _num(done, "steady_abs_y1")
        sm = summ.get(lab, {})
        med, p95 = sm.get("steady_abs_y1_median"), sm.get("steady_abs_y1_p95")
        _ecdf_of(axs[0], x, len(g), f"{lab}: median {_fmt(med, 'm')}, p95 {_fmt(p95, 'm')}")
        c = _num(done, "capture_time")
        cm, cp = sm.get("capture_time_median"), sm.get("capture_time_p95")
        _ecdf_of(axs[1], c, len(g), f"{lab}: median {_fmt(cm, 's')}, p95 {_fmt(cp, 's')}")
    axs[0].set_xscale("log")
    axs[0].set_xlabel(f"steady-state |y1|: max over the last {STEADY_WINDOW:.0f} s [m]")
    axs[1].set_xlabel(f"capture time: first |y1| <= {CAPTURE_LEVEL:g} m [s]")
    for ax, where in zip(axs, ("upper left", "lower right")):
        ax.set_ylabel("fraction of scenarios <= x")
        ax.set_ylim(0, 1.02)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc=where)
    axs[0].set_title("accuracy (left is better)")
    axs[1].set_title("speed of capture (left and high is better)")
    fig.suptitle(f"{title}: {len(rows)} runs, {len(labels)} values of {axis}")
    fig.tight_layout()
    return _save(fig, target)


def _fmt(v, unit) -> str:
    if v is None:
        return "-"
    return "never" if np.isinf(v) else f"{v:.3g} {unit}"


def _ecdf_of(ax, x, n: int, label: str) -> None:
    """ECDF of the finite ``x`` over ``n`` scenarios (the rest never reach the curve)."""
    x = np.sort(x[np.isfinite(x)])
    if x.size == 0:
        ax.plot([], [], label=label)
        return
    ax.step(x, np.arange(1, x.size + 1) / n, where="post", label=label)


def write_plots(out: Path, study, rows: list[dict]) -> list[Path]:
    """Summary figures: heatmap (two-axis grid), line plot (one axis), histograms and an
    empirical CDF of the cross-track error (Monte Carlo), compare.png and steady_state.png
    (``compare``)."""
    from ..sweep.study import GridRange

    st = study.spec
    written = []
    axes = [k for k, v in st.variants.items() if len(v) > 1] + [
        k for k, v in st.grid.items() if len(v.values() if isinstance(v, GridRange) else v) > 1]
    metric = st.plots.metric
    if st.monte_carlo is None and len(axes) == 2:
        written.append(heatmap(rows, axes[0], axes[1], metric, study.name,
                               out / "heatmap.png"))
    elif st.monte_carlo is None and len(axes) == 1:
        written.append(line(rows, axes[0], metric, study.name, out / "sweep.png"))
    if st.monte_carlo is not None:
        keys = st.axes
        written.append(histograms(rows, keys, study.name, out / "histograms.png"))
        written.append(ecdf(rows, keys, study.name, out / "ecdf.png"))
    if st.compare is not None:
        written.append(compare(rows, st.compare, study.name, out / "compare.png"))
        written.append(steady_state(rows, st.compare, study.name, out / "steady_state.png"))
    return written
