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

``loads(..., plain=True)`` (``pfctl simulate``) rebuilds the same values as :class:`Record`
objects instead, which need neither pydantic nor the spec modules (their import was ~70 ms
of each ``pfctl simulate``): plain frozen attributes under the models' class names, with
the few model methods the simulate path uses (``model_copy``, ``model_dump``,
``model_dump_json``). The stored form names every field of every model (:func:`dumps`
writes them all), and the fingerprint of pfctl's code is that of the code that wrote it.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pydantic import BaseModel

_MODELS: dict[str, type[BaseModel]] = {}
_FINGERPRINT: list[str | None] = []
PREFIX = "pfctl-spec/1 "
"""Leads the stored text (an HDF5 attribute that is text, not a JSON object to decode)."""


class StaleSpec(ValueError):
    """The stored spec cannot be used (absent, altered, of another text or code version)."""


def models() -> dict[str, type[BaseModel]]:
    """Every spec model by class name (the only classes :func:`loads` builds); imports
    pydantic and the spec modules on first use."""
    if not _MODELS:
        from pydantic import BaseModel

        from . import simspec, spec

        _MODELS.update({c.__name__: c for m in (spec, simspec) for c in vars(m).values()
                        if isinstance(c, type) and issubclass(c, BaseModel)
                        and c.__module__ == m.__name__})
    return _MODELS


def __getattr__(name: str):
    if name == "MODELS":  # the former module constant, built on first use
        return models()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def fingerprint() -> str | None:
    """sha256 of the source of every module of pfctl (validation reaches into the vessel,
    path and guidance code through :func:`pfctl.build.check_model`, so no hand-kept list
    of modules is safe), with the pydantic and numpy versions: a stored spec of other code
    is not used (pydantic's version as the bytes of its ``version.py``, read without
    importing pydantic, ~50 ms). (Not PyYAML's version: :mod:`pfctl.io.yamlspec` fixes
    the YAML 1.2 rules it resolves scalars by, and reading that version would cost
    importlib.metadata's ~20 ms.) None where the sources cannot be read (then nothing is
    stored and nothing stored is used)."""
    if not _FINGERPRINT:
        _FINGERPRINT.append(fingerprint_of(Path(__file__).resolve().parent))
    return _FINGERPRINT[0]


def fingerprint_of(root: Path) -> str | None:
    """:func:`fingerprint` of the package whose sources are under ``root`` (uncached)."""
    import importlib.util

    import numpy

    try:
        found = importlib.util.find_spec("pydantic")
        origin = None if found is None else found.origin
        if origin is None:
            return None
        h = hashlib.sha256(Path(origin).with_name("version.py").read_bytes())
        h.update(numpy.__version__.encode())
        base = os.fspath(root)
        files = []  # relative paths as parts, in the order of sorted(root.rglob("*.py"))
        for folder, _, names in os.walk(base):
            rel = os.path.relpath(folder, base)
            parts = () if rel == os.curdir else tuple(rel.split(os.sep))
            files += [(*parts, n) for n in names if n.endswith(".py")]
        for parts in sorted(files):  # os.walk and plain strings: ~2 ms less than pathlib
            h.update("/".join(parts).encode())
            with open(os.path.join(base, *parts), "rb") as fh:
                h.update(fh.read())
    except OSError:
        return None
    return h.hexdigest()


def _enc(v, base, known):
    if isinstance(v, base):
        name = type(v).__name__
        if known.get(name) is not type(v):
            raise TypeError(f"not a spec model: {name}")
        return {"m": name, "s": sorted(v.model_fields_set),
                "f": {k: _enc(getattr(v, k), base, known) for k in type(v).model_fields}}
    if isinstance(v, tuple):
        return {"t": [_enc(x, base, known) for x in v]}
    if v is None or type(v) in (bool, int, float, str):
        return v
    raise TypeError(f"cannot store a {type(v).__name__} in a spec")


def _dec(v, build):
    if isinstance(v, dict):
        if set(v) == {"t"} and isinstance(v["t"], list):
            return tuple(_dec(x, build) for x in v["t"])
        if (set(v) != {"m", "s", "f"} or not isinstance(v["f"], dict)
                or not isinstance(v["s"], list) or not isinstance(v["m"], str)):
            raise StaleSpec("malformed stored spec")
        return build(v["m"], set(v["s"]), {k: _dec(x, build) for k, x in v["f"].items()})
    if isinstance(v, list):
        raise StaleSpec("malformed stored spec (a list)")
    return v


def _model(name: str, fields_set: set, fields: dict):
    cls = models().get(name)
    if cls is None or set(fields) != set(cls.model_fields) or not fields_set <= set(
            cls.model_fields):
        raise StaleSpec(f"stored model {name!r} does not match the spec's code")
    return cls.model_construct(_fields_set=fields_set, **fields)


def _record(name: str, fields_set: set, fields: dict):
    if not name.isidentifier() or not fields_set <= set(fields) or not all(
            isinstance(k, str) and k.isidentifier() and not k.startswith("_")
            for k in fields):
        raise StaleSpec(f"stored model {name!r} is malformed")
    cls = _RECORDS.get(name)
    if cls is None:
        cls = _RECORDS[name] = type(name, (Record,), {"__slots__": (), "__module__": __name__})
    return cls(fields, fields_set)


class Record:
    """A spec model read back without pydantic (``loads(..., plain=True)``): the model's
    fields as frozen attributes, under the model's class name.

    Equal (and hashing equal) to a record of the same name and fields; not equal to the
    pydantic model it stands for. ``model_copy(update=...)``, ``model_dump(mode=...)``
    and ``model_dump_json()`` give what the model's do for these values (tuples stay
    tuples in the Python mode, become lists in the JSON mode)."""

    __slots__ = ("_fields", "model_fields_set")

    def __init__(self, fields: dict, fields_set: set):
        object.__setattr__(self, "_fields", dict(fields))
        object.__setattr__(self, "model_fields_set", set(fields_set))

    def __getattr__(self, name: str):
        try:
            return object.__getattribute__(self, "_fields")[name]
        except KeyError:
            raise AttributeError(f"{type(self).__name__!r} has no field {name!r}") from None

    def __setattr__(self, name, value):
        raise TypeError(f"{type(self).__name__} is frozen")

    def __eq__(self, other):
        if not isinstance(other, Record):
            return NotImplemented
        return type(other).__name__ == type(self).__name__ and other._fields == self._fields

    def __hash__(self):
        return hash((type(self).__name__, tuple(self._fields.items())))

    def __repr__(self):
        inner = ", ".join(f"{k}={v!r}" for k, v in self._fields.items())
        return f"{type(self).__name__}({inner})"

    def __reduce__(self):
        return (_record, (type(self).__name__, set(self.model_fields_set), self._fields))

    def model_copy(self, update: dict | None = None, deep: bool = False):
        """A copy with ``update``'s fields replaced (they count as set, as in pydantic)."""
        if deep:
            raise TypeError("a Record's values are immutable; copy it without deep")
        upd = dict(update or {})
        return type(self)({**self._fields, **upd}, self.model_fields_set | set(upd))

    def model_dump(self, mode: str = "python", exclude_unset: bool = False) -> dict:
        """The fields as a nested dict (``mode="json"``: tuples as lists)."""
        return {k: _dump(v, mode, exclude_unset) for k, v in self._fields.items()
                if not exclude_unset or k in self.model_fields_set}

    def model_dump_json(self) -> str:
        """:meth:`model_dump` in the JSON mode, compact (pydantic's separators)."""
        return json.dumps(self.model_dump(mode="json"), separators=(",", ":"),
                          ensure_ascii=False, allow_nan=False)


_RECORDS: dict[str, type[Record]] = {}


def _dump(v, mode: str, exclude_unset: bool):
    if isinstance(v, Record):
        return v.model_dump(mode, exclude_unset)
    if isinstance(v, tuple):
        out = [_dump(x, mode, exclude_unset) for x in v]
        return out if mode == "json" else tuple(out)
    return v


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()


def dumps(sp, text: str) -> str:
    """The stored form of the validated spec ``sp`` of the YAML ``text`` (raises
    TypeError for a value it cannot store)."""
    from pydantic import BaseModel

    code = fingerprint()
    if code is None:
        raise TypeError("the spec's code cannot be fingerprinted; nothing stored")
    return PREFIX + json.dumps({"code": code, "text_sha256": _sha(text),
                                "spec": _enc(sp, BaseModel, models())},
                               separators=(",", ":"), allow_nan=False)


def loads(stored, text: str, plain: bool = False) -> Any:
    """The spec of ``stored`` (from :func:`dumps`) if it is intact and belongs to ``text``
    and to this code; else raises :class:`StaleSpec`. ``plain``: as :class:`Record`
    objects (pydantic is not imported), else as the spec's pydantic models."""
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
    out = _dec(data.get("spec"), _record if plain else _model)
    if type(out).__name__ != "Spec" or not isinstance(out, Record if plain else models()["Spec"]):
        raise StaleSpec("the stored spec is not a Spec")
    return out
