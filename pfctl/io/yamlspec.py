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
from pathlib import Path

import yaml
from pydantic import ValidationError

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


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 floats and refusal of duplicate keys."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                hash(key)
            except TypeError:
                raise SpecError("", f"line {key_node.start_mark.line + 1}: "
                                    "a mapping key must be a plain value") from None
            if key in seen:
                raise SpecError(str(key), f"duplicate key (line {key_node.start_mark.line + 1})")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_StrictLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def _convert_degrees(obj, path=""):
    """Replace ``name_deg: value`` by ``name: radians(value)``, recursively."""
    if isinstance(obj, dict):
        out = {}
        for key, val in obj.items():
            if not isinstance(key, str):
                raise SpecError(f"{path}{key}", "keys must be strings")
            here = f"{path}{key}"
            if key.endswith("_deg"):
                base = key[: -len("_deg")]
                if base in obj:
                    raise SpecError(here, f"give either {base} [rad] or {key} [deg], not both")
                if isinstance(val, bool) or not isinstance(val, (int, float)):
                    raise SpecError(here, f"got {val!r}; expected a number of degrees")
                out[base] = math.radians(val)
            else:
                out[key] = _convert_degrees(val, here + ".")
        return out
    if isinstance(obj, list):
        return [_convert_degrees(v, f"{path[:-1]}[{i}].") for i, v in enumerate(obj)]
    return obj


def _short(value, limit=60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _tuplify(obj):
    """Lists to tuples so that strict pydantic accepts them for tuple fields."""
    if isinstance(obj, dict):
        return {k: _tuplify(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return tuple(_tuplify(v) for v in obj)
    return obj


def spec_from_mapping(data, source: str | None = None) -> Spec:
    """Validate a parsed mapping (degrees already converted or not) into a Spec."""
    if data is None:
        raise SpecError("", "the spec is empty; expected a mapping with vessel, path, "
                            "guidance and design", source)
    if not isinstance(data, dict):
        raise SpecError("", f"got a {type(data).__name__}; expected a mapping at the top "
                            "level (vessel, path, guidance, design, ...)", source)
    try:
        data = _convert_degrees(data)
    except SpecError as exc:
        raise SpecError(exc.path, str(exc).split(": ", 1)[-1], source) from None
    try:
        return Spec.model_validate(_tuplify(data))
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"]
                       if not (isinstance(p, str) and p in _UNION_TAGS))
        msg = err["msg"]
        if err["type"] == "missing":
            text = "missing required key"
        elif err["type"] == "value_error":
            text = msg.removeprefix("Value error, ")
        elif err["type"] == "extra_forbidden":
            text = f"unknown key (value {_short(err.get('input'))})"
        else:
            text = f"got {_short(err.get('input'))}; expected: {msg}"
        if len(exc.errors()) > 1:
            text += f" (and {len(exc.errors()) - 1} more problem(s))"
        raise SpecError(loc, text, source) from None


_UNION_TAGS = {"straight", "circle", "lawnmower", "waypoints"}


def parse_spec_text(text: str, source: str | None = None) -> Spec:
    """Parse YAML text into a Spec."""
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 (SafeLoader subclass)
    except SpecError as exc:
        raise SpecError(exc.path, str(exc).split(": ", 1)[-1] if exc.path else str(exc),
                        source) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise SpecError("", f"malformed YAML: {where}{problem}", source) from None
    return spec_from_mapping(data, source)


def read_spec_text(path: str | Path) -> str:
    """Read a spec file's text, refusing directories, binaries and missing files."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a directory; expected a YAML spec file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror})") from None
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
