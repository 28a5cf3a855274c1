"""The validated spec stored next to its YAML text in ``design.h5``, read back without
validating it again (issue 16: parsing and validating the embedded YAML was ~40 ms of each
``pfctl simulate``, ``verify`` and ``export``: PyYAML, the pydantic schema of the whole
spec, the plugin scan).

:func:`dumps` writes the spec that ``pfctl design`` validated as JSON: every model as
``{"m": class name, "s": fields set, "f": fields}``, tuples as ``{"t": [...]}``; floats
round-trip exactly. :func:`loads` rebuilds the same frozen models with
``model_construct`` (no validation: the values were validated when stored) from a closed
set of classes (:data:`MODELS`; never arbitrary code, unlike a pickle). The stored form is a
cache of the validation of the text, so it is used only when it is intact and belongs to
this text *and* to this version of pfctl's code (:func:`fingerprint`, the sha256 of every
module of pfctl and the versions of the libraries that parse); otherwise :func:`loads`
raises :class:`StaleSpec` and the caller validates the text as before, with its one-line
errors for bad input.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pydantic import BaseModel

from . import simspec, spec

MODELS: dict[str, type[BaseModel]] = {
    c.__name__: c for m in (spec, simspec) for c in vars(m).values()
    if isinstance(c, type) and issubclass(c, BaseModel) and c.__module__ == m.__name__}
"""Every spec model by class name (the only classes :func:`loads` builds)."""
_FINGERPRINT: list[str] = []
PREFIX = "pfctl-spec/1 "
"""Leads the stored text (an HDF5 attribute that is text, not a JSON object to decode)."""


class StaleSpec(ValueError):
    """The stored spec cannot be used (absent, altered, of another text or code version)."""


def fingerprint() -> str | None:
    """sha256 of the source of every module of pfctl (validation reaches into the vessel,
    path and guidance code through :func:`pfctl.build.check_model`, so no hand-kept list
    of modules is safe), with the pydantic and numpy versions: a stored spec of other code
    is not used. (Not PyYAML's version: :mod:`pfctl.io.yamlspec` fixes the YAML 1.2 rules
    it resolves scalars by, and reading that version would cost importlib.metadata's
    ~20 ms.) None where the sources cannot be read (then nothing is stored and nothing
    stored is used)."""
    if not _FINGERPRINT:
        _FINGERPRINT.append(fingerprint_of(Path(__file__).resolve().parent))
    return _FINGERPRINT[0]


def fingerprint_of(root: Path) -> str | None:
    """:func:`fingerprint` of the package whose sources are under ``root`` (uncached)."""
    import numpy
    import pydantic

    h = hashlib.sha256(pydantic.VERSION.encode())
    h.update(numpy.__version__.encode())
    try:
        for f in sorted(root.rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    except OSError:
        return None
    return h.hexdigest()


def _enc(v):
    if isinstance(v, BaseModel):
        name = type(v).__name__
        if MODELS.get(name) is not type(v):
            raise TypeError(f"not a spec model: {name}")
        return {"m": name, "s": sorted(v.model_fields_set),
                "f": {k: _enc(getattr(v, k)) for k in type(v).model_fields}}
    if isinstance(v, tuple):
        return {"t": [_enc(x) for x in v]}
    if v is None or type(v) in (bool, int, float, str):
        return v
    raise TypeError(f"cannot store a {type(v).__name__} in a spec")


def _dec(v):
    if isinstance(v, dict):
        if set(v) == {"t"} and isinstance(v["t"], list):
            return tuple(_dec(x) for x in v["t"])
        if set(v) != {"m", "s", "f"} or not isinstance(v["f"], dict):
            raise StaleSpec("malformed stored spec")
        cls = MODELS.get(v["m"])
        if cls is None or set(v["f"]) != set(cls.model_fields) or not set(v["s"]) <= set(
                cls.model_fields):
            raise StaleSpec(f"stored model {v['m']!r} does not match the spec's code")
        return cls.model_construct(_fields_set=set(v["s"]),
                                   **{k: _dec(x) for k, x in v["f"].items()})
    if isinstance(v, list):
        raise StaleSpec("malformed stored spec (a list)")
    return v


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()


def dumps(sp, text: str) -> str:
    """The stored form of the validated spec ``sp`` of the YAML ``text`` (raises
    TypeError for a value it cannot store)."""
    code = fingerprint()
    if code is None:
        raise TypeError("the spec's code cannot be fingerprinted; nothing stored")
    return PREFIX + json.dumps({"code": code, "text_sha256": _sha(text),
                                "spec": _enc(sp)}, separators=(",", ":"), allow_nan=False)


def loads(stored, text: str):
    """The spec of ``stored`` (from :func:`dumps`) if it is intact and belongs to ``text``
    and to this code; else raises :class:`StaleSpec`."""
    if not isinstance(stored, str) or not stored.startswith(PREFIX):
        raise StaleSpec("no stored spec")
    try:
        data = json.loads(stored[len(PREFIX):])
    except ValueError:
        raise StaleSpec("the stored spec is not JSON") from None
    code = fingerprint()
    if code is None or not isinstance(data, dict) or data.get("code") != code:
        raise StaleSpec("the stored spec is of another version of the spec's code")
    if data.get("text_sha256") != _sha(text):
        raise StaleSpec("the stored spec is not of this text")
    out = _dec(data.get("spec"))
    if not isinstance(out, spec.Spec):
        raise StaleSpec("the stored spec is not a Spec")
    return out
