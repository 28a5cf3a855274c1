"""HDF5 files of pfctl (design.h5, sim.h5), written atomically, read defensively.

Layouts are contracts other tools read:

- ``design.h5``: group ``/design`` with datasets ``M, B_u, B, vertices, D, A, W, K, P, Kz,
  Kz_law, M_vertices, B_vertices`` (+ ``descriptor_X3, descriptor_X4, descriptor_Lambda``
  for a design with uncertain inertia) and attributes (alpha, b1, b2, b3, mu, region,
  objective, solver, status, margins, solve time, ``spec_yaml``, ``spec_sha256``,
  ``pfctl_version``, ``format``).
- ``sim.h5``: group ``/sim`` with datasets ``t, eta, nu, s, path_xy, path_heading, errors,
  delta, r_c, tau_cmd, tau, thrust, V1, V1dot`` (+ ``thrust_cmd, phi, z, saturated``) and
  attributes (law, plant, ``spec_sha256``, ``design_sha256``, integrator statistics).

Both are sealed: a 512-byte HDF5 user block holds the sha256 of the rest of the file
(:func:`seal_file`), so truncation, bit flips and later edits of a sealed file are refused
before HDF5 parses. The seal is a checksum against accidents, not a trust boundary: a file
without a user block (foreign, h5py-made) is read like any other, and verify trusts only its
raw state, recomputing every derived signal from it (docs/theory.md sec. 6.11).
Every reader turns a missing, truncated or malformed file into one :class:`InputError` line.
"""

from __future__ import annotations

import errno
import glob
import json
import os
import time
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import __version__
from ..errors import DiskFullError, InputError, PfctlError

if TYPE_CHECKING:  # pfctl.trajectory is imported where a sim.h5 is read (not by design)
    from ..trajectory import Trajectory

DESIGN_FORMAT = "pfctl-design/1"
SIM_FORMAT = "pfctl-sim/1"
DESIGN_DATASETS = ("M", "B_u", "B", "vertices", "D", "A", "W", "K", "P", "Kz", "Kz_law")
DESIGN_CERTIFICATE = {"descriptor_X3": (2, 3, 3), "descriptor_X4": (2, 3, 3),
                      "descriptor_Lambda": (9, 3)}
"""Optional datasets of a descriptor-form design and their shapes."""


def sim_datasets() -> tuple[str, ...]:
    """The datasets a ``sim.h5`` must hold: :data:`pfctl.trajectory.SIGNALS` but the five
    an older pfctl did not write and the current law's optional ones
    (:data:`pfctl.trajectory.CURRENT_SIGNALS`: ``q_hat``, ``Vc_hat``, ``Vc_used``, ``Vc``,
    ``V_T``, ``V_T_dot``, written for ``feedforward_current`` runs only). A function, so
    that ``pfctl design``, which reads no sim.h5, does not import pfctl.trajectory."""
    from ..trajectory import CURRENT_SIGNALS, SIGNALS

    return tuple(k for k in SIGNALS
                 if k not in ("xc", "thrust_cmd", "phi", "z", "saturated", *CURRENT_SIGNALS))


def sha256_text(text: str) -> str:
    import hashlib  # here: OpenSSL's load is ~3 ms of every command's start

    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def sha256_file(path: str | Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _new_file_mode(target: Path) -> int:
    """Permission bits for a new output: the old file's, else 0o666 minus the umask
    (``mkstemp`` alone would leave every output readable by its owner only)."""
    try:
        return target.stat().st_mode & 0o777
    except OSError:
        pass
    umask = None
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                umask = int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    if umask is None:
        umask = os.umask(0o022)
        os.umask(umask)
    return 0o666 & ~umask


_FULL_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}
FREE_MARGIN = 256 * 1024
"""Bytes kept free beyond a write's estimate (metadata, the directory entry)."""


def is_disk_full(exc: BaseException) -> bool:
    """``exc`` (an OSError, also h5py's, which carries errno only in its text) says the
    disk or quota is full."""
    if isinstance(exc, OSError) and exc.errno in _FULL_ERRNOS:
        return True
    text = str(exc)
    return "No space left" in text or "errno = 28" in text or "Disk quota" in text


def _full(target: Path, exc=None) -> DiskFullError:
    why = f" ({exc.strerror})" if isinstance(exc, OSError) and exc.strerror else ""
    return DiskFullError(f"{target}: the disk is full{why}; nothing was written "
                         "(free some space and run again)")


def check_free_space(target: Path, need: int) -> None:
    """DiskFullError unless the file system of ``target``'s nearest existing folder has
    ``need`` bytes (+ :data:`FREE_MARGIN`) free, checked before anything is written."""
    probe = Path(target).parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        st = os.statvfs(probe)
    except OSError:
        return
    free = st.f_bavail * st.f_frsize
    if free < need + FREE_MARGIN:
        raise DiskFullError(f"{target}: needs about {need + FREE_MARGIN} bytes, but only "
                            f"{free} are free; nothing was written (free some space)")


def _make_parents(folder: Path) -> list[Path]:
    """Create the missing folders of ``folder``; return them, deepest last."""
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    made = []
    for d in reversed(missing):
        d.mkdir()
        made.append(d)
    return made


def _remove_empty(made: list[Path]) -> None:
    for d in reversed(made):
        try:
            d.rmdir()
        except OSError:
            break


_TEMP_FLAGS = (os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
               | getattr(os, "O_CLOEXEC", 0))


def _mkstemp(folder: Path, prefix: str, suffix: str) -> tuple[int, str]:
    """``tempfile.mkstemp(suffix, prefix, folder)``: a new file only this user may read,
    opened exclusively under a random name (without tempfile's import, which brings
    shutil, bz2, lzma and random: ~4 ms of each command)."""
    for _ in range(100):
        name = os.path.join(folder, f"{prefix}{os.urandom(6).hex()}{suffix}")
        try:
            return os.open(name, _TEMP_FLAGS, 0o600), os.path.abspath(name)
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no unused temporary file name", str(folder))


@contextmanager
def atomic_path(target: str | Path, need: int = 0):
    """Yield a temporary path beside ``target``; rename it into place on success only.

    An exception (or KeyboardInterrupt) inside the block removes the temporary file and
    leaves a previous ``target`` untouched; folders made for it are removed again, so a
    failed write leaves nothing behind. A folder that cannot be created or written is an
    :class:`InputError`; a full disk (also found before writing, from ``need`` bytes) is a
    :class:`DiskFullError` (exit 3).
    """
    target = Path(target)
    made: list[Path] = []
    if need:
        check_free_space(target, need)
    try:
        made = _make_parents(target.parent)
        fd, tmp = _mkstemp(target.parent, f".{target.name}.", ".tmp")
    except OSError as exc:
        _remove_empty(made)
        if is_disk_full(exc):
            raise _full(target, exc) from None
        raise InputError(f"{target}: cannot write here ({exc.strerror or exc})") from None
    try:
        os.fchmod(fd, _new_file_mode(target))
    except OSError:
        pass
    finally:
        os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        try:
            os.replace(tmp, target)
        except OSError as exc:  # e.g. the target is a directory
            raise InputError(f"{target}: cannot write here ({exc.strerror or exc})") from None
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        _remove_empty(made)
        if isinstance(exc, Exception) and not isinstance(exc, DiskFullError) \
                and is_disk_full(exc):
            raise _full(target, exc) from None
        raise
    try:  # make the rename itself durable
        dfd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    _remove_stale_temps(target)


STALE_TEMP_SECONDS = 3600.0
"""A temporary file untouched this long was orphaned by a killed writer (SIGKILL, power)."""


def _remove_stale_temps(target: Path) -> None:
    """Best effort: delete ``.<name>.*.tmp`` siblings of ``target`` left by killed writers.
    Fresh ones may belong to a concurrent writer and are kept."""
    now = time.time()
    try:
        for p in target.parent.glob(f".{glob.escape(target.name)}.*.tmp"):
            try:
                if now - p.stat().st_mtime > STALE_TEMP_SECONDS:
                    p.unlink()
            except OSError:
                pass
    except OSError:
        pass


def write_text_atomic(target: str | Path, text: str) -> None:
    with atomic_path(target, need=len(text.encode("utf-8"))) as tmp:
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


# A corrupted HDF5 file can send the HDF5 library into an endless loop (observed: 64 zeroed
# bytes in the attribute heap of a design.h5 hang ``g.attrs[k]``), and bit flips in data
# regions go unnoticed. So pfctl files carry a seal: a standard HDF5 user block (ignored by
# every HDF5 reader) holding the sha256 of the rest of the file, checked before HDF5 parses.
USERBLOCK = 512
SEAL_MAGIC = b"pfctl-sha256:"
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _digest_after_userblock(fh) -> str:
    import hashlib

    h = hashlib.sha256()
    fh.seek(USERBLOCK)
    for chunk in iter(lambda: fh.read(1 << 20), b""):
        h.update(chunk)
    return h.hexdigest()


def seal_file(path: str | Path) -> None:
    """Write the seal (sha256 of everything after the user block) into the user block of
    an HDF5 file created with ``userblock_size=USERBLOCK``."""
    with open(path, "r+b") as fh:
        head = fh.read(USERBLOCK + len(_HDF5_SIGNATURE))
        if head[USERBLOCK:] != _HDF5_SIGNATURE:
            raise ValueError(f"{path}: no {USERBLOCK}-byte HDF5 user block to seal")
        header = _seal_header(_digest_after_userblock(fh))
        fh.seek(0)
        fh.write(header)


def _seal_header(digest: str) -> bytes:
    return (SEAL_MAGIC + digest.encode() + b"\n").ljust(USERBLOCK, b"\0")


def check_seal(path: str | Path, what: str) -> bool:
    """Verify the seal of a pfctl HDF5 file before HDF5 parses it.

    Returns True for a sealed file that checks, False for a file without a user block (a
    foreign or hand-made HDF5 file: left to the structural checks); raises InputError for a
    truncated, corrupted or altered pfctl file.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(USERBLOCK + len(_HDF5_SIGNATURE))
            if head.startswith(SEAL_MAGIC):
                if _seal_header(_digest_after_userblock(fh)) == head[:USERBLOCK]:
                    return True
                raise InputError(f"{p}: truncated, corrupted or altered {what} (checksum "
                                 "mismatch); write it again with pfctl")
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if head[USERBLOCK:] == _HDF5_SIGNATURE and not head.startswith(_HDF5_SIGNATURE):
        raise InputError(f"{p}: damaged or unknown {USERBLOCK}-byte header; not a {what} "
                         "as pfctl writes it")
    return False


def write_group(target, group: str, fmt: str, datasets: dict, attrs: dict) -> None:
    """Write one group of datasets and attributes atomically, sealed (see seal_file)."""
    import h5py

    need = USERBLOCK + 64 * 1024 + sum(np.asarray(v).nbytes + 2048 for v in datasets.values())
    need += sum(len(str(v)) + 512 for v in attrs.values())
    # The file is built in memory (HDF5's core driver) and written by plain Python I/O: a
    # full disk is then one OSError (ENOSPC) on our write, not HDF5 failing inside its
    # own writes and destructors (12 tracebacks and SIGSEGV, issue 17 D18).
    with atomic_path(target, need=need) as tmp:
        with h5py.File(f"{Path(target).name}.mem", "w", driver="core", backing_store=False,
                       userblock_size=USERBLOCK) as f:
            g = f.create_group(group)
            for k, v in datasets.items():
                g.create_dataset(k, data=np.asarray(v))
            for k, v in attrs.items():
                g.attrs[k] = _attr_value(v)
            g.attrs["format"] = fmt
            g.attrs["pfctl_version"] = __version__
            f.flush()
            image = f.id.get_file_image()
        if image[:len(_HDF5_SIGNATURE)] == _HDF5_SIGNATURE:  # the image omits the user
            image = bytes(USERBLOCK) + image  # block; HDF5 finds the superblock at 512
        with open(tmp, "wb") as fh:
            fh.write(image)
        seal_file(tmp)


_MAX_DATASET_BYTES = 1 << 30
"""Largest dataset a reader loads (a corrupted shape must not exhaust memory)."""


def read_group(path, group: str, fmt: str, required: tuple, what: str):
    """Read a group back, refusing anything that is not a complete pfctl file."""
    import h5py

    p = Path(path)
    try:
        exists, is_dir = p.exists(), p.is_dir()
    except OSError as exc:  # e.g. a folder on the way that may not be read
        raise InputError(f"{p}: cannot read ({exc.strerror or exc}); "
                         f"expected a {what} written by pfctl") from None
    if not exists:
        raise InputError(f"{p}: no such file (expected a {what} written by pfctl)")
    if is_dir:
        raise InputError(f"{p}: is a directory; expected a {what} file")
    check_seal(p, what)
    try:
        with h5py.File(p, "r") as f:
            if group not in f or not isinstance(f[group], h5py.Group):
                raise InputError(f"{p}: no /{group} group; not a pfctl {what}")
            g = f[group]
            got = _read_attr(g.attrs.get("format", ""))
            if got != fmt:
                raise InputError(f"{p}: format {_short(got)}; expected {fmt!r}")
            missing = [k for k in required if k not in g]
            if missing:
                raise InputError(f"{p}: /{group} lacks dataset(s) {', '.join(missing)}")
            data = {}
            for k in g.keys():
                ds = g[k]
                if not isinstance(ds, h5py.Dataset):
                    raise InputError(f"{p}: /{group}/{k} is not a dataset")
                if ds.dtype.kind not in "biuf":
                    raise InputError(f"{p}: /{group}/{k} has type {ds.dtype}; "
                                     "expected numbers")
                if ds.size * ds.dtype.itemsize > _MAX_DATASET_BYTES:
                    raise InputError(f"{p}: /{group}/{k} claims shape {ds.shape}; "
                                     "the file is corrupted")
                data[k] = np.array(ds)
            attrs = {k: _read_attr(v) for k, v in g.attrs.items()}
    except InputError:
        raise
    except Exception as exc:  # h5py raises many types on corrupted files
        first = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise InputError(f"{p}: unreadable or truncated HDF5 file ({first})") from None
    # A controller without a Lyapunov certificate (the ILOS baseline) records NaN V1.
    no_certificate = group == "sim" and attrs.get("controller", "kaminer") != "kaminer"
    for k, v in data.items():
        if no_certificate and k in ("V1", "V1dot"):
            continue
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise InputError(f"{p}: /{group}/{k} holds non-finite values")
    return data, attrs


def _short(value, limit=60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _require_attrs(path, group: str, attrs: dict, numbers=(), strings=(), vectors=()):
    """Attributes the consumers read: present and of the right kind, else InputError."""
    for k in numbers:
        v = attrs.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise InputError(f"{path}: /{group} attribute {k} is {_short(v)}; "
                             "expected a finite number")
    for k in strings:
        if not isinstance(attrs.get(k), str):
            raise InputError(f"{path}: /{group} attribute {k} is {_short(attrs.get(k))}; "
                             "expected text")
    for k, n in vectors:
        v = attrs.get(k)
        ok = isinstance(v, list) and len(v) == n and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)
            for x in v)
        if not ok:
            raise InputError(f"{path}: /{group} attribute {k} is {_short(v)}; "
                             f"expected {n} finite numbers")


# --------------------------------------------------------------------------- design
def write_design(target, design, spec_text: str, spec=None) -> None:
    """Write ``design.h5``: the design, the spec's YAML text and its validated form
    (:mod:`pfctl.specstore`, read back by :func:`read_design_spec` without validating
    again). ``spec``: the spec validated from ``spec_text``; validated here if not given."""
    datasets = {k: getattr(design, k) for k in DESIGN_DATASETS}
    for k in ("M_vertices", "B_vertices"):
        if getattr(design, k) is not None:
            datasets[k] = getattr(design, k)
    datasets.update(design.certificate)
    attrs = {k: v for k, v in design.attrs.items() if k not in STORED_SPEC_ATTRS}
    attrs.update(spec_yaml=spec_text, spec_sha256=sha256_text(spec_text))
    stored = _stored_spec(spec_text, spec)
    if stored is not None:
        attrs.update(spec_validated=stored, spec_validated_sha256=sha256_text(stored))
    write_group(target, "design", DESIGN_FORMAT, datasets, attrs)


STORED_SPEC_ATTRS = ("spec_validated", "spec_validated_sha256")
"""Attributes of ``/design`` that hold the validated spec (:mod:`pfctl.specstore`)."""


def _stored_spec(text: str, spec) -> str | None:
    from .. import specstore

    if spec is None:
        from .yamlspec import parse_spec_text

        try:
            spec = parse_spec_text(text)
        except PfctlError:  # not valid on its own: nothing stored, readers validate
            return None
    try:
        return specstore.dumps(spec, text)
    except TypeError:
        return None


def read_design(path):
    """Returns ``(Design, spec_text)``; checks the embedded spec hash."""
    d, text, _ = read_design_spec(path)
    return d, text


def read_design_spec(path):
    """Returns ``(Design, spec_text, stored)``: :func:`read_design` and the stored
    validated spec (a string for :func:`pfctl.specstore.loads`, None when absent or when
    it does not match its sha256)."""
    from ..design.synthesis import Design

    data, attrs = read_group(path, "design", DESIGN_FORMAT, DESIGN_DATASETS, "design")
    text = attrs.get("spec_yaml")
    try:
        intact = isinstance(text, str) and attrs.get("spec_sha256") == sha256_text(text)
    except UnicodeEncodeError:  # undecodable bytes in the stored text (h5py surrogates)
        intact = False
    if not intact:
        raise InputError(f"{path}: the embedded spec does not match its sha256; "
                         "the file was altered")
    vert = data["vertices"]
    if vert.ndim != 2 or vert.shape[0] < 2 or vert.shape[1] < 1:
        raise InputError(f"{path}: /design/vertices has shape {vert.shape}; "
                         "expected (corners, parameters)")
    n = vert.shape[0]
    for k in ("D", "A", "W", "K"):
        if data[k].shape != (n, 3, 3):
            raise InputError(f"{path}: /design/{k} has shape {data[k].shape}; "
                             f"expected ({n}, 3, 3)")
    for k in ("M", "B_u", "B", "P", "Kz", "Kz_law"):
        if data[k].shape != (3, 3):
            raise InputError(f"{path}: /design/{k} has shape {data[k].shape}; expected (3, 3)")
    optional = dict(DESIGN_CERTIFICATE, M_vertices=(n, 3, 3), B_vertices=(n, 3, 3))
    for k, shape in optional.items():
        if k in data and data[k].shape != shape:
            raise InputError(f"{path}: /design/{k} has shape {data[k].shape}; "
                             f"expected {shape}")
    _require_attrs(path, "design", attrs,
                   numbers=("alpha", "b1", "b2", "b3", "mu", "R_y", "R_s", "kappa_max"),
                   strings=("region",))
    fields = {k: data[k] for k in DESIGN_DATASETS}
    keep = {k: v for k, v in attrs.items() if k not in ("spec_yaml", *STORED_SPEC_ATTRS)}
    certificate = {k: data[k] for k in DESIGN_CERTIFICATE if k in data}
    stored = attrs.get("spec_validated")
    try:
        if not (isinstance(stored, str)
                and attrs.get("spec_validated_sha256") == sha256_text(stored)):
            stored = None
    except UnicodeEncodeError:
        stored = None
    return Design(**fields, attrs=keep, M_vertices=data.get("M_vertices"),
                  B_vertices=data.get("B_vertices"), certificate=certificate), text, stored


# --------------------------------------------------------------------------- sim
def write_sim(target, traj, spec_sha: str, design_sha: str) -> None:
    attrs = dict(traj.attrs)
    attrs.update(spec_sha256=spec_sha, design_sha256=design_sha)
    write_group(target, "sim", SIM_FORMAT, traj.data, attrs)


def read_sim(path) -> Trajectory:
    """The :class:`pfctl.trajectory.Trajectory` of a ``sim.h5``; every dataset has one row
    per sample of ``t`` (``traj.data``, ``traj.attrs`` give the datasets and attributes as
    read)."""
    from ..trajectory import SAMPLE_SIGNALS, Trajectory

    data, attrs = read_group(path, "sim", SIM_FORMAT, sim_datasets(), "simulation (sim.h5)")
    t = data["t"]
    if t.ndim != 1 or t.size < 1:
        raise InputError(f"{path}: /sim/t has shape {t.shape}; expected (samples,)")
    ts = data.get("t_samples")
    for k, v in data.items():
        if k in SAMPLE_SIGNALS:
            if ts is None or v.ndim < 1 or v.shape[0] != ts.size:
                raise InputError(f"{path}: /sim/{k} has shape {v.shape}; expected one row "
                                 "per sample instant of /sim/t_samples")
            continue
        if v.ndim < 1 or v.shape[0] != t.size:
            raise InputError(f"{path}: /sim/{k} has shape {v.shape}; expected {t.size} rows "
                             "(one per sample of t)")
    _require_attrs(path, "sim", attrs, strings=("status", "message"),
                   vectors=(("tau_max", 3),))
    return Trajectory.from_mapping(data, attrs)
