"""The YAML edge: read a spec file strictly into :class:`pfctl.spec.Spec`.

- ``1e-4`` is a float (PyYAML's YAML 1.1 resolver would make it a string).
- Duplicate keys are errors.
- ``*_deg`` keys are converted to radians under the name without the suffix.
- Every failure is a :class:`pfctl.errors.SpecError` naming file, key path, value and
  what was expected, in one line.
"""

from __future__ import annotations

import math
import re
import typing
from pathlib import Path

import yaml
from pydantic import BaseModel, ValidationError

from .. import spec as spec_mod
from ..build import check_model  # also imported from here by pfctl.sweep
from ..errors import InputError, SpecError
from ..spec import Spec

_FLOAT = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+][0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


_INT = re.compile(r"^(?:[-+]?[0-9][0-9_]*|0o[0-7]+|0x[0-9a-fA-F]+)$")
"""YAML 1.2 core schema integers: ``0400`` is decimal 400; no base 60 (``6:40`` stays a
string), no ``0b``. ``_`` digit separators are kept (as for floats)."""
_BOOL = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
"""YAML 1.2 core booleans (``yes``/``no``/``on``/``off`` stay strings)."""
_NULL = re.compile(r"^(?:~|null|Null|NULL|)$")
_MAX_DIGITS = 30
"""Longest integer literal accepted (a spec needs at most ~19 digits, a 64-bit seed)."""


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader with the YAML 1.2 core schema for numbers, booleans and null (duplicate
    keys are refused by :func:`_check_nodes`)."""


_StrictLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag not in (
        "tag:yaml.org,2002:float", "tag:yaml.org,2002:int", "tag:yaml.org,2002:bool",
        "tag:yaml.org,2002:null")]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
_StrictLoader.add_implicit_resolver("tag:yaml.org,2002:int", _INT, list("-+0123456789"))
_StrictLoader.add_implicit_resolver("tag:yaml.org,2002:bool", _BOOL, list("tTfF"))
_StrictLoader.add_implicit_resolver("tag:yaml.org,2002:null", _NULL, ["~", "n", "N", ""])


def _construct_int(loader, node):
    """A YAML 1.2 integer; one refusal line for a literal too long to be a spec value
    (Python refuses to convert more than 4300 digits; no spec needs 30)."""
    text = loader.construct_scalar(node)
    digits = text.lstrip("+-").replace("_", "")
    if len(digits) > _MAX_DIGITS:
        raise SpecError("", f"line {node.start_mark.line + 1}: an integer of {len(digits)} "
                            f"digits; expected at most {_MAX_DIGITS} digits")
    if not _INT.match(text):  # an explicit !!int tag on something else
        raise SpecError("", f"line {node.start_mark.line + 1}: {text[:40]!r} is not a YAML "
                            "1.2 integer")
    if digits.startswith("0o"):
        return int(text.replace("0o", ""), 8)
    if digits.startswith("0x"):
        return int(text.replace("0x", ""), 16)
    return int(text.replace("_", ""), 10)


def _construct_float(loader, node):
    text = loader.construct_scalar(node)
    if len(text) > 400:
        raise SpecError("", f"line {node.start_mark.line + 1}: a number of {len(text)} "
                            "characters; expected a float literal")
    return yaml.SafeLoader.construct_yaml_float(loader, node)


def _refusing(constructor, what: str, detail: bool = False):
    """``constructor`` with one refusal line where PyYAML's own raises a Python error
    (``!!float x``: ValueError, ``!!float ""`` or ``"_"``: IndexError, ``!!bool x``:
    KeyError, ``!!timestamp soon``: AttributeError, ``2001-02-30``: ValueError), which
    would otherwise be an internal error (exit 3) instead of bad input. With ``detail``
    the line gives the reason of a ValueError only (datetime's "day is out of range for
    month"); other errors are PyYAML's internals, not a reason."""
    def construct(loader, node):
        try:
            return constructor(loader, node)
        except (ValueError, KeyError, IndexError, AttributeError, TypeError,
                OverflowError) as exc:
            why = f" ({exc})" if detail and isinstance(exc, ValueError) and str(exc) else ""
            raise SpecError("", f"line {node.start_mark.line + 1}: "
                                f"{str(node.value)[:40]!r} is not {what}{why}") from None
    return construct


_StrictLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
_StrictLoader.add_constructor("tag:yaml.org,2002:float",
                              _refusing(_construct_float, "a YAML float"))
_StrictLoader.add_constructor("tag:yaml.org,2002:bool", _refusing(
    yaml.SafeLoader.yaml_constructors["tag:yaml.org,2002:bool"], "a YAML boolean"))
_StrictLoader.add_constructor("tag:yaml.org,2002:timestamp", _refusing(
    yaml.SafeLoader.yaml_constructors["tag:yaml.org,2002:timestamp"], "a date or time",
    detail=True))

_MAX_VALUES = 200_000
"""Most values a spec may hold, aliases expanded (refuses "billion laughs" files; a spec
with 10000 waypoints holds about 30000)."""

MAX_SPEC_BYTES = 1 << 20
"""Largest spec file [bytes] read (checked before reading; a spec is a few kB, 10000
waypoints about 300 kB)."""

_MAX_DEPTH = 50
"""Deepest nesting accepted (a spec needs about 5 levels)."""

ANGLE_FIELDS = ("heading", "psi", "direction")
"""Keys that may be given in degrees as ``<key>_deg`` (in a spec and in a study)."""


_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


def _join(path: str, key) -> str:
    """Extend a key path: ``a.b``, ``a[0]``; odd keys (spaces, newlines, ...) as ``a['x y']``."""
    if isinstance(key, int) and not isinstance(key, bool):
        return f"{path}[{key}]"
    if isinstance(key, str) and _PLAIN_KEY.match(key):
        return f"{path}.{key}" if path else key
    return f"{path}[{key!r}]"


def _check_nodes(root) -> None:
    """Refuse duplicate keys, non-scalar keys, recursive aliases and alias bombs, naming the
    key path and line. Linear in the number of nodes (aliased nodes are visited once)."""
    sizes: dict[int, int] = {}
    active: set[int] = set()
    aliased = [False]

    def walk(node, path, depth=0):
        if id(node) in sizes:
            aliased[0] = True
            return sizes[id(node)]
        if depth > _MAX_DEPTH:
            raise SpecError(path, f"line {node.start_mark.line + 1}: nested deeper than "
                                  f"{_MAX_DEPTH} levels; expected a spec")
        if id(node) in active:
            raise SpecError(path, f"line {node.start_mark.line + 1}: recursive alias (an "
                                  "anchor refers to itself); expected a tree of values")
        active.add(id(node))
        size = 1
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, val_node in node.value:
                line = key_node.start_mark.line + 1
                if key_node.tag == "tag:yaml.org,2002:merge":
                    size += walk(val_node, path, depth + 1)
                    continue
                if not isinstance(key_node, yaml.ScalarNode):
                    raise SpecError(path, f"line {line}: a mapping key must be a plain value")
                key = (key_node.tag, key_node.value)
                here = _join(path, key_node.value)
                if key in seen:
                    raise SpecError(here, f"duplicate key (lines {seen[key]} and {line})")
                seen[key] = line
                size += walk(val_node, here, depth + 1)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                size += walk(item, _join(path, i), depth + 1)
        active.discard(id(node))
        if size > _MAX_VALUES:
            why = " through aliases" if aliased[0] else ""
            raise SpecError(path, f"the document holds more than {_MAX_VALUES} values{why}; "
                                  "expected a spec")
        sizes[id(node)] = size
        return size

    walk(root, "")


def parse_yaml(text: str, source: str | None = None):
    """Parse YAML text strictly into plain Python data (no validation against Spec).

    YAML 1.2 floats (``1e-4`` is a float), duplicate keys refused, one document only.
    Raises :class:`SpecError` naming ``source``, the key path and the line.
    """
    loader = None
    try:
        loader = _StrictLoader(text)  # the reader already refuses control characters
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(node)
        return loader.construct_document(node)
    except SpecError as exc:
        raise SpecError(exc.path, exc.message, source) from None
    except RecursionError:  # PyYAML's composer recurses once per nesting level
        raise SpecError("", f"malformed YAML: nested deeper than {_MAX_DEPTH} levels",
                        source) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise SpecError("", f"malformed YAML: {where}{problem}", source) from None
    finally:
        if loader is not None:
            loader.dispose()


def _convert_degrees(obj, path=""):
    """Replace ``name_deg: value`` by ``name: radians(value)``, recursively."""
    if isinstance(obj, dict):
        out = {}
        for key, val in obj.items():
            if not isinstance(key, str):
                raise SpecError(_join(path, key), "keys must be strings")
            here = _join(path, key)
            if key.endswith("_deg"):
                base = key[: -len("_deg")]
                if base not in ANGLE_FIELDS:
                    angles = ", ".join(a + "_deg" for a in ANGLE_FIELDS)
                    raise SpecError(here, f"only angles ({angles}) may be given in degrees; "
                                          f"give {base} in its own unit")
                if base in obj:
                    raise SpecError(here, f"give either {base} [rad] or {key} [deg], not both")
                if isinstance(val, bool) or not isinstance(val, (int, float)):
                    raise SpecError(here, f"got {_short(val)}; expected a number of degrees")
                try:
                    rad = math.radians(val)
                except OverflowError:
                    rad = math.inf
                if not math.isfinite(rad):
                    raise SpecError(here, f"got {_short(val)}; expected a finite number "
                                          "of degrees")
                out[base] = rad
            else:
                out[key] = _convert_degrees(val, here)
        return out
    if isinstance(obj, list):
        return [_convert_degrees(v, _join(path, i)) for i, v in enumerate(obj)]
    return obj


def _short(value, limit=60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def tuplify(obj):
    """Lists (and tuples) to tuples, recursively, so that strict pydantic accepts them for
    tuple fields."""
    if isinstance(obj, dict):
        return {k: tuplify(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return tuple(tuplify(v) for v in obj)
    return obj




def _did_you_mean(loc, model=Spec, tag_models=None) -> str | None:
    """The closest field name of the model that holds an unknown key, if any is close."""
    import difflib

    tag_models = PATH_TYPES if tag_models is None else tag_models
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        if part in tag_models:
            model = tag_models[part]
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return None
        nxt = None
        for arg in [field.annotation, *typing.get_args(field.annotation)]:
            if isinstance(arg, type) and issubclass(arg, BaseModel):
                nxt = arg
        if nxt is None:
            return None
        model = nxt
    names = list(getattr(model, "model_fields", {}))
    close = difflib.get_close_matches(str(loc[-1]), names, n=1, cutoff=0.6)
    return close[0] if close else None


def validation_text(exc: ValidationError, model=Spec, tags=None,
                    tag_models=None) -> tuple[str, str]:
    """One pydantic ValidationError as ``(key path, one-line message)``.

    An unknown key is reported first (it explains a "missing" one next to it, a typo), with
    its value and the closest field name ("did you mean"). ``tags``: union tags pydantic
    puts into error locations (not keys of the file; default :data:`UNION_TAGS`);
    ``model``/``tag_models``: where the did-you-mean looks up field names.
    """
    tags = UNION_TAGS if tags is None else tags
    errors = exc.errors()
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc = ""
    for p in err["loc"]:
        if isinstance(p, str) and p in tags:
            continue
        loc = _join(loc, p)
    msg = err["msg"]
    kind = err["type"]
    if kind == "missing" and err["loc"] and isinstance(err["loc"][-1], int):
        text = "missing entry (the list is too short)"
    elif kind == "missing":
        text = "missing required key"
    elif kind == "value_error":
        text = msg.removeprefix("Value error, ")
    elif kind == "extra_forbidden":
        text = f"unknown key (value {_short(err.get('input'))})"
        hint = _did_you_mean(err["loc"], model, tag_models)
        if hint:
            text += f"; did you mean {hint!r}?"
    elif kind in ("union_tag_invalid", "union_tag_not_found"):
        ctx = err.get("ctx") or {}
        disc = str(ctx.get("discriminator", "'type'")).strip("'")
        expected = ctx.get("expected_tags", ", ".join(sorted(tags)))
        loc = _join(loc, disc)
        given = err.get("input")
        got = (_short(given.get(disc)) if isinstance(given, dict) and disc in given
               else "nothing")
        text = f"got {got}; expected one of {expected}"
    elif kind in _BOUND_KINDS:
        text = f"got {_short(err.get('input'))}; {_range_text(err, errors)}"
    else:
        text = f"got {_short(err.get('input'))}; expected: {msg}"
    if len(errors) > 1:
        text += f" (and {len(errors) - 1} more problem(s))"
    return loc, " ".join(text.split())


_BOUND_KINDS = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
                "less_than_equal": "<="}


def _range_text(err, errors) -> str:
    """``expected a value in [lo, hi] (why)`` for a bound error: both bounds of the field
    (pydantic reports the one violated) and the reason from :data:`spec.RANGE_WHY`."""
    ctx = err.get("ctx") or {}
    bound = next(iter(ctx.values()), None)
    op = _BOUND_KINDS[err["type"]]
    text = f"expected a value {op} {bound:g}" if isinstance(bound, (int, float)) \
        else f"expected: {err['msg']}"
    field = next((p for p in reversed(err["loc"]) if isinstance(p, str)), "")
    rng = field_range(err["loc"])
    if rng:
        text = f"expected a value in {rng}"
    said = err["msg"].removeprefix("Input should be ")
    why = spec_mod.RANGE_WHY.get(field)
    return f"{text} ({said}; {why})" if why else f"{text} ({said})"


def spec_from_mapping(data, source: str | None = None) -> Spec:
    """Validate a parsed mapping (``*_deg`` keys are converted here) into a Spec.

    Every refusal is one :class:`SpecError` line naming ``source``, the key path, the value
    and what was expected.
    """
    if data is None:
        raise SpecError("", "the spec is empty; expected a mapping with vessel, path, "
                            "guidance and design", source)
    if not isinstance(data, dict):
        raise SpecError("", f"got {_kind(data)}; expected a mapping at the top "
                            "level (vessel, path, guidance, design, ...)", source)
    try:
        data = _convert_degrees(data)
    except SpecError as exc:
        raise SpecError(exc.path, exc.message, source) from None
    try:
        spec = Spec.model_validate(tuplify(data))
    except ValidationError as exc:
        loc, text = validation_text(exc)
        raise SpecError(loc, text, source) from None
    check_model(spec, source)
    return spec


def _kind(value) -> str:
    if isinstance(value, (list, tuple)):
        return "a list"
    return f"a single value ({type(value).__name__} {_short(value)})"


PATH_TYPES: dict[str, type[BaseModel]] = {
    "straight": spec_mod.StraightPath, "circle": spec_mod.CirclePath,
    "lawnmower": spec_mod.LawnmowerPath, "waypoints": spec_mod.WaypointPath}
"""Path type tag -> its model (the tags pydantic puts into error locations)."""
UNION_TAGS = frozenset(PATH_TYPES)


def parse_spec_text(text: str, source: str | None = None) -> Spec:
    """Parse YAML text into a Spec."""
    return spec_from_mapping(parse_yaml(text, source), source)


def read_spec_text(path: str | Path, max_bytes: int = MAX_SPEC_BYTES) -> str:
    """Read a spec file's text, refusing directories, devices, FIFOs, sockets, files over
    ``max_bytes``, binaries and missing files. The checks come before any byte is read:
    the file is opened without blocking (a FIFO would wait for a writer) and checked on
    the open descriptor (no race between the check and the read)."""
    import os
    import stat

    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory; expected a YAML spec file") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{p}: is a directory; expected a YAML spec file")
        if not stat.S_ISREG(st.st_mode):
            kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else
                    "a character device" if stat.S_ISCHR(st.st_mode) else
                    "a block device" if stat.S_ISBLK(st.st_mode) else
                    "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise InputError(f"{p}: is {kind}; expected a regular YAML spec file")
        if st.st_size > max_bytes:
            raise InputError(f"{p}: {st.st_size} bytes; expected a spec of at most "
                             f"{max_bytes} bytes")
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb", closefd=True) as fh:
            fd = -1
            raw = fh.read(max_bytes + 1)
        if len(raw) > max_bytes:  # grew while being read
            raise InputError(f"{p}: more than {max_bytes} bytes; expected a spec")
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror})") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if b"\x00" in raw:
        raise InputError(f"{p}: binary data; expected a YAML text file")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{p}: not UTF-8 text; expected a YAML text file") from None


def load_spec(path: str | Path) -> tuple[Spec, str]:
    """Load and validate a spec file. Returns the spec and its exact text."""
    text = read_spec_text(path)
    return parse_spec_text(text, source=str(path)), text


def field_range(loc) -> str | None:
    """``[lo, hi]`` of the scalar field at a pydantic error location, if it has both."""
    import annotated_types as at

    model: type[BaseModel] | None = Spec
    ann = None
    for part in loc:
        if isinstance(part, int) or part in ("straight", "circle", "lawnmower",
                                             "waypoints"):
            if isinstance(part, str):
                model = PATH_TYPES[part]
            continue
        if model is None:
            return None
        f = model.model_fields.get(part)
        if f is None:
            return None
        ann = f
        model = next((a for a in [f.annotation, *typing.get_args(f.annotation)]
                      if isinstance(a, type) and issubclass(a, BaseModel)), None)
    if ann is None:
        return None
    metas = list(ann.metadata)
    # the element type of a tuple / matrix field (all entries share the bounds)
    t = ann.annotation
    while not metas and t is not None:
        args = [a for a in typing.get_args(t) if a is not type(None) and a is not Ellipsis]
        if not args:
            break
        t = args[0]
        if typing.get_origin(t) is typing.Annotated:
            metas = [m for x in typing.get_args(t)[1:]
                     for m in ([x] if not hasattr(x, "metadata") else x.metadata)]
    lo = next((f"[{m.ge:g}" for m in metas if isinstance(m, at.Ge)),
              next((f"({m.gt:g}" for m in metas if isinstance(m, at.Gt)), None))
    hi = next((f"{m.le:g}]" for m in metas if isinstance(m, at.Le)),
              next((f"{m.lt:g})" for m in metas if isinstance(m, at.Lt)), None))
    if lo and hi:
        return f"{lo}, {hi}"
    return None
