"""The building blocks of the spec: the frozen strict base model and the bounded scalar
types (units and ranges from :mod:`pfctl.ranges`). Used by :mod:`pfctl.spec` and
:mod:`pfctl.simspec`; no I/O, no geometry."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from .ranges import ANGLE_LIMIT, CUSTOM_SPEED_LIMIT, DOMAIN, MATRIX_MAX, MIN_RADIUS

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]

Coord = Annotated[float, Field(ge=-DOMAIN, le=DOMAIN, allow_inf_nan=False)]
Length = Annotated[float, Field(gt=0, le=DOMAIN, allow_inf_nan=False)]
Radius = Annotated[float, Field(ge=MIN_RADIUS, le=DOMAIN, allow_inf_nan=False)]
Angle = Annotated[float, Field(ge=-ANGLE_LIMIT, le=ANGLE_LIMIT, allow_inf_nan=False)]
Speed = Annotated[float, Field(ge=-CUSTOM_SPEED_LIMIT, le=CUSTOM_SPEED_LIMIT,
                               allow_inf_nan=False)]
PosSpeed = Annotated[float, Field(gt=0, le=CUSTOM_SPEED_LIMIT, allow_inf_nan=False)]
Entry = Annotated[float, Field(ge=-MATRIX_MAX, le=MATRIX_MAX, allow_inf_nan=False)]
Matrix3 = tuple[tuple[Entry, Entry, Entry], tuple[Entry, Entry, Entry],
                tuple[Entry, Entry, Entry]]
Vec2 = tuple[Coord, Coord]
Force = Annotated[float, Field(gt=0, le=MATRIX_MAX, allow_inf_nan=False)]
Vec3 = tuple[Force, Force, Force]
Scale = Annotated[float, Field(ge=0.1, le=10, allow_inf_nan=False)]
TimeConstant = Annotated[float, Field(ge=0, le=60, allow_inf_nan=False)]


class StrictModel(BaseModel):
    """Base of every spec and study model: unknown keys are errors, values are frozen,
    never coerced, finite. Each field's docstring is its description in docs/spec.md
    (read from the source by :func:`pfctl.specdoc.attribute_docs`, not at import:
    pydantic's ``use_attribute_docstrings`` parses every model's source, ~50 ms of each
    command's start, issue 16)."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, strict=True, allow_inf_nan=False, defer_build=True,
    )


_Frozen = StrictModel


def defaults(model: type[StrictModel]):
    """The ``default_factory`` of a sub-spec field: ``model`` with every field at its
    default, made by ``model_construct`` (not validated: the defaults are valid, each
    model's default equals ``model()``, tests/test_spec.py). ``model()`` would build the
    model's own validator at the first spec read (0.2-0.7 ms each, issue 16), for values
    the spec's validator never checks (pydantic does not validate defaults)."""
    def factory():
        return model.model_construct()

    factory.__qualname__ = f"defaults({model.__name__})"
    return factory


Arm = Annotated[float, Field(ge=-1e3, le=1e3, allow_inf_nan=False)]
