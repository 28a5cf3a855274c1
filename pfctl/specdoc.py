"""Render the spec reference (docs/spec.md) from the pydantic models' own field docs.

``python -m pfctl.specdoc > docs/spec.md``; a test keeps the file in step with the code.
"""

from __future__ import annotations

import typing

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from . import spec as spec_mod


def _type_name(ann) -> str:
    text = str(ann).replace("typing.", "").replace("pfctl.spec.", "")
    text = text.replace("NoneType", "None").replace("<class '", "").replace("'>", "")
    return text.replace("Annotated[float, FieldInfo(annotation=NoneType, required=True, "
                        "metadata=[Gt(gt=0)])]", "float > 0")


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


def render() -> str:
    lines = ["# Spec reference", "",
             "Generated from `pfctl/spec.py` by `python -m pfctl.specdoc`; do not edit.",
             "SI units and radians; a key ending in `_deg` takes degrees instead. Unknown "
             "keys are errors.", ""]
    for m in _models(spec_mod.Spec):
        lines += [f"## {m.__name__}", ""]
        if m.__doc__:
            lines += [" ".join(m.__doc__.split()), ""]
        lines += ["| key | type | default | description |", "|---|---|---|---|"]
        for name, f in m.model_fields.items():
            if f.default is PydanticUndefined and f.default_factory is None:
                default = "**required**"
            elif isinstance(f.default, BaseModel):
                default = "(defaults)"
            else:
                default = f"`{f.default!r}`"
            desc = " ".join((f.description or "").split()).replace("|", "\\|")
            typ = _type_name(f.annotation).replace("|", "\\|")
            if len(typ) > 60:
                typ = typ[:57] + "..."
            lines.append(f"| `{name}` | `{typ}` | {default} | {desc} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(render())
