"""Render the file references (docs/spec.md, docs/study.md) from the pydantic models.

``python -m pfctl.specdoc > docs/spec.md`` and ``python -m pfctl.specdoc study >
docs/study.md``; a test keeps both files in step with the code. Types are written for the
reader of a YAML file (``[float, float, float]``, ``3x3 matrix``, ``one of: a | b``,
``float >= 0``), from the annotations and their constraints, never as Python reprs.
"""

from __future__ import annotations

import sys
import typing
from enum import Enum

import annotated_types as at
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from . import spec as spec_mod

_NAMES = {float: "float", int: "int", str: "string", bool: "bool", type(None): "none",
          typing.Any: "any value"}


def _constraints(meta) -> list:
    """annotated_types constraints from Annotated metadata or a FieldInfo's metadata."""
    out = []
    for m in meta:
        if isinstance(m, FieldInfo):
            out += _constraints(m.metadata)
        elif isinstance(m, (at.Gt, at.Ge, at.Lt, at.Le)):
            out.append(m)
    return out


def _bounded(name: str, cons) -> str:
    """``float > 0``, ``float >= 0``, ``int in [1, 1000]``, ``float in (0, 1]``."""
    lo = next(((c.gt, "(") for c in cons if isinstance(c, at.Gt)), None) or next(
        ((c.ge, "[") for c in cons if isinstance(c, at.Ge)), None)
    hi = next(((c.lt, ")") for c in cons if isinstance(c, at.Lt)), None) or next(
        ((c.le, "]") for c in cons if isinstance(c, at.Le)), None)
    if lo and hi:
        return f"{name} in {lo[1]}{_num(lo[0])}, {_num(hi[0])}{hi[1]}"
    if lo:
        return f"{name} {'>' if lo[1] == '(' else '>='} {_num(lo[0])}"
    if hi:
        return f"{name} {'<' if hi[1] == ')' else '<='} {_num(hi[0])}"
    return name


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def type_text(ann, meta=()) -> str:
    """A readable type for a field annotation ``ann`` with constraints ``meta``."""
    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if origin is typing.Annotated:
        return type_text(args[0], (*meta, *args[1:]))
    if ann in _NAMES:
        return _bounded(_NAMES[ann], _constraints(meta))
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann.__name__
    if origin is typing.Literal and len(args) == 1:
        return f"`{args[0]}`"
    if origin is typing.Literal:
        return "one of: " + " | ".join(str(a) for a in args)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        given = [a for a in args if a is not type(None)]
        text = (type_text(given[0]) if len(given) == 1
                else "one of: " + " | ".join(type_text(a) for a in given))
        return text + (", or none" if len(given) < len(args) else "")
    if origin is tuple:
        return _tuple_text(args)
    if origin is dict:
        return f"mapping: {type_text(args[0])} -> {type_text(args[1])}"
    if isinstance(ann, type) and issubclass(ann, Enum):
        return "one of: " + " | ".join(str(m.value) for m in ann)
    return str(ann).replace("typing.", "")


def _tuple_text(args) -> str:
    if len(args) == 2 and args[1] is Ellipsis:
        return f"list of {type_text(args[0])}"
    inner = [type_text(a) for a in args]
    rows = [typing.get_args(_strip(a)) for a in args]
    if len(args) > 1 and all(typing.get_origin(_strip(a)) is tuple for a in args):
        if all(len(r) == 2 and r[1] is Ellipsis for r in rows):
            return f"{len(args)} x n matrix"
        if all(len(r) == len(args) and Ellipsis not in r for r in rows):
            return f"{len(args)}x{len(args)} matrix"
    return "[" + ", ".join(inner) + "]"


def _strip(ann):
    while typing.get_origin(ann) is typing.Annotated:
        ann = typing.get_args(ann)[0]
    return ann


def _default_text(f) -> str:
    if f.default is PydanticUndefined and f.default_factory is None:
        return "**required**"
    value = f.default_factory() if f.default is PydanticUndefined else f.default
    if isinstance(value, BaseModel):
        return "(defaults)"
    if value is None:
        return "none"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, tuple):
        value = list(value)
    if isinstance(value, str):
        return f"`{value}`"
    return f"`{value!r}`"


def _models(root):
    seen, order = set(), []

    def visit(m):
        if m in seen:
            return
        seen.add(m)
        order.append(m)
        for f in m.model_fields.values():
            for arg in _walk(f.annotation):
                if isinstance(arg, type) and issubclass(arg, BaseModel):
                    visit(arg)

    visit(root)
    return order


def _walk(ann):
    yield ann
    for a in typing.get_args(ann):
        yield from _walk(a)


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _own_attribute_docs(cls) -> dict[str, str]:
    """The docstrings under the annotated attributes of one class body (as pydantic's
    ``use_attribute_docstrings`` reads them: the string right after ``name: type``)."""
    import ast
    import inspect
    import textwrap

    try:
        src = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    node = ast.parse(src).body[0]
    out: dict[str, str] = {}
    body = getattr(node, "body", [])
    for prev, stmt in zip(body, body[1:]):
        if (isinstance(prev, ast.AnnAssign) and isinstance(prev.target, ast.Name)
                and isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant)
                and isinstance(stmt.value.value, str)):
            out[prev.target.id] = inspect.cleandoc(stmt.value.value)
    return out


def attribute_docs(model) -> dict[str, str]:
    """Field name -> docstring of a model, its bases' first (a subclass's own wins)."""
    out: dict[str, str] = {}
    for cls in reversed(model.__mro__):
        if isinstance(cls, type) and issubclass(cls, BaseModel) and cls is not BaseModel:
            out.update(_own_attribute_docs(cls))
    return out


def render_models(root, header: list[str]) -> str:
    """Markdown: ``header`` lines, then one table per model reachable from ``root``."""
    lines = list(header)
    for m in _models(root):
        lines += [f"## {m.__name__}", ""]
        if m.__doc__ and m.__doc__ is not BaseModel.__doc__:
            lines += [" ".join(m.__doc__.split()), ""]
        lines += ["| key | type | default | description |", "|---|---|---|---|"]
        docs = attribute_docs(m)
        for name, f in m.model_fields.items():
            typ = type_text(f.annotation, f.metadata)
            if f.discriminator:
                typ += f" (chosen by `{f.discriminator}`)"
            lines.append(f"| `{name}` | {_cell(typ)} | {_cell(_default_text(f))} | "
                         f"{_cell(f.description or docs.get(name, ''))} |")
        lines.append("")
    return "\n".join(lines)


def render() -> str:
    """docs/spec.md: the spec file's keys, their ranges, the ranges that combine keys and
    the resource budgets (issue 17)."""
    return render_models(spec_mod.Spec, [
        "# Spec reference", "",
        "Generated from `pfctl/spec.py` by `python -m pfctl.specdoc`; do not edit.",
        "SI units and radians; a key ending in `_deg` takes degrees instead. Unknown "
        "keys are errors; every number must be finite and within the range shown (the "
        "range the physics and float64 allow; a refusal names the key, the value, the "
        "range and why, exit 2).", ""]).rstrip() + "\n\n" + render_limits()


def render_limits() -> str:
    """The combined ranges (:data:`pfctl.spec.COMBINATIONS`) and the budgets."""
    from . import simulate
    from .design import synthesis
    from .io import yamlspec

    lines = ["## Ranges that combine keys", "",
             "A refusal names both keys.", "", "| keys | range |", "|---|---|"]
    lines += [f"| `{k}` | {r} |" for k, r in spec_mod.COMBINATIONS]
    lines += [f"| matrix entries (`M`, `D0`, `D1`, `B_u`, coefficients) | within "
              f"+-{spec_mod.MATRIX_MAX:g}; `design.kz.value` within +-1e6 1/s; cond(M) <= "
              f"{spec_mod.COND_MAX:g} |"]
    lines += ["", "## Budgets", "",
              "Checked before anything is read, allocated or solved; over a budget the "
              "answer is exit 2 with the estimate, or for the integrator a `failed` run "
              "(exit 3) whose partial trajectory is in sim.h5 (`status = failed`, "
              "`partial = true`).", "",
              "| what | budget |", "|---|---|",
              f"| spec file | a regular file (no FIFO, device, socket) of at most "
              f"{yamlspec.MAX_SPEC_BYTES} bytes; YAML 1.2 core numbers (`0400` is 400, "
              "`6:40` is a string); integers of at most 30 digits |",
              f"| values in a spec | at most {yamlspec._MAX_VALUES} (aliases expanded), "
              f"nesting at most {yamlspec._MAX_DEPTH} |",
              f"| output samples | t_final x output_rate <= {spec_mod.MAX_SAMPLES - 1} |",
              f"| integrator | {simulate.MAX_STEPS} accepted steps (DOPRI5), "
              f"{simulate.MAX_RHS_CALLS} right-hand-side evaluations (scipy's methods), a "
              f"step of at least {simulate.MIN_STEP:g} max(1, t), {simulate.MAX_SECONDS:g} s "
              "of wall time |",
              f"| uncertainty box | {spec_mod.MAX_CORNERS} corners, "
              f"{spec_mod.MAX_INERTIA_SCALARS} scalars in M |",
              f"| bisection | at most {synthesis.MAX_BISECTIONS} solves |",
              f"| verify grid | {spec_mod.MAX_GRID} points |", ""]
    return "\n".join(lines)


def render_study() -> str:
    """docs/study.md: the study file's keys (``pfctl sweep``)."""
    from .sweep import StudySpec

    return render_models(StudySpec, [
        "# Study reference", "",
        "Generated from the study models (`pfctl.sweep`) by "
        "`python -m pfctl.specdoc study`; do not edit.",
        "A study file names a base spec (docs/spec.md) and the keys to vary; a key is a "
        "dotted spec key such as `path.radius` or `simulation.initial.psi_deg`. Unknown "
        "keys are errors; every number must be finite.", ""])


if __name__ == "__main__":
    print(render_study() if sys.argv[1:] == ["study"] else render())
