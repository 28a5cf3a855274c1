"""HDF5 files of pfctl (design.h5, sim.h5), written atomically, read defensively.

Layouts are contracts other tools read:

- ``design.h5``: group ``/design`` with datasets ``M, B_u, B, vertices, D, A, W, K, P, Kz,
  Kz_law`` and attributes (alpha, b1, b2, b3, mu, region, objective, solver, status,
  margins, solve time, ``spec_yaml``, ``spec_sha256``, ``pfctl_version``, ``format``).
- ``sim.h5``: group ``/sim`` with datasets ``t, eta, nu, s, path_xy, path_heading, errors,
  delta, r_c, tau_cmd, tau, thrust, V1, V1dot`` (+ ``thrust_cmd, phi, z, saturated``) and
  attributes (law, plant, ``spec_sha256``, ``design_sha256``, integrator statistics).

Every reader turns a missing, truncated or foreign file into one :class:`InputError` line.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError

DESIGN_FORMAT = "pfctl-design/1"
SIM_FORMAT = "pfctl-sim/1"
DESIGN_DATASETS = ("M", "B_u", "B", "vertices", "D", "A", "W", "K", "P", "Kz", "Kz_law")
SIM_DATASETS = ("t", "eta", "nu", "s", "path_xy", "path_heading", "errors", "delta", "r_c",
                "tau_cmd", "tau", "thrust", "V1", "V1dot")


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@contextmanager
def atomic_path(target: str | Path):
    """Yield a temporary path beside ``target``; rename it into place on success only."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text_atomic(target: str | Path, text: str) -> None:
    with atomic_path(target) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def _attr_value(v):
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    if v is None:
        return "null"
    return v


def _read_attr(v):
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, str) and v[:1] in "[{":
        try:
            return json.loads(v)
        except ValueError:
            return v
    if isinstance(v, np.generic):
        return v.item()
    return v


def write_group(target, group: str, fmt: str, datasets: dict, attrs: dict) -> None:
    """Write one group of datasets and attributes atomically."""
    import h5py

    with atomic_path(target) as tmp:
        with h5py.File(tmp, "w") as f:
            g = f.create_group(group)
            for k, v in datasets.items():
                g.create_dataset(k, data=np.asarray(v))
            for k, v in attrs.items():
                g.attrs[k] = _attr_value(v)
            g.attrs["format"] = fmt
            g.attrs["pfctl_version"] = __version__


def read_group(path, group: str, fmt: str, required: tuple, what: str):
    """Read a group back, refusing anything that is not a complete pfctl file."""
    import h5py

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file (expected a {what} written by pfctl)")
    if p.is_dir():
        raise InputError(f"{p}: is a directory; expected a {what} file")
    try:
        with h5py.File(p, "r") as f:
            if group not in f:
                raise InputError(f"{p}: no /{group} group; not a pfctl {what}")
            g = f[group]
            got = _read_attr(g.attrs.get("format", ""))
            if got != fmt:
                raise InputError(f"{p}: format {got!r}; expected {fmt!r}")
            missing = [k for k in required if k not in g]
            if missing:
                raise InputError(f"{p}: /{group} lacks dataset(s) {', '.join(missing)}")
            data = {k: np.array(g[k]) for k in g.keys()}
            attrs = {k: _read_attr(v) for k, v in g.attrs.items()}
    except InputError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as exc:
        raise InputError(f"{p}: unreadable or truncated HDF5 file "
                         f"({str(exc).splitlines()[0][:120]})") from None
    for k, v in data.items():
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise InputError(f"{p}: /{group}/{k} holds non-finite values")
    return data, attrs


# --------------------------------------------------------------------------- design
def write_design(target, design, spec_text: str) -> None:
    datasets = {k: getattr(design, k) for k in DESIGN_DATASETS}
    attrs = dict(design.attrs)
    attrs.update(spec_yaml=spec_text, spec_sha256=sha256_text(spec_text))
    write_group(target, "design", DESIGN_FORMAT, datasets, attrs)


def read_design(path):
    """Returns ``(Design, spec_text)``; checks the embedded spec hash."""
    from ..design.synthesis import Design

    data, attrs = read_group(path, "design", DESIGN_FORMAT, DESIGN_DATASETS, "design")
    text = attrs.get("spec_yaml")
    if not isinstance(text, str) or attrs.get("spec_sha256") != sha256_text(text):
        raise InputError(f"{path}: the embedded spec does not match its sha256; "
                         "the file was altered")
    n = data["vertices"].shape[0]
    for k in ("D", "A", "W", "K"):
        if data[k].shape != (n, 3, 3):
            raise InputError(f"{path}: /design/{k} has shape {data[k].shape}; "
                             f"expected ({n}, 3, 3)")
    for k in ("M", "B_u", "B", "P", "Kz", "Kz_law"):
        if data[k].shape != (3, 3):
            raise InputError(f"{path}: /design/{k} has shape {data[k].shape}; expected (3, 3)")
    fields = {k: data[k] for k in DESIGN_DATASETS}
    keep = {k: v for k, v in attrs.items() if k not in ("spec_yaml",)}
    return Design(**fields, attrs=keep), text


# --------------------------------------------------------------------------- sim
def write_sim(target, traj, spec_sha: str, design_sha: str) -> None:
    attrs = dict(traj.attrs)
    attrs.update(spec_sha256=spec_sha, design_sha256=design_sha)
    write_group(target, "sim", SIM_FORMAT, traj.data, attrs)


def read_sim(path):
    return read_group(path, "sim", SIM_FORMAT, SIM_DATASETS, "simulation (sim.h5)")
