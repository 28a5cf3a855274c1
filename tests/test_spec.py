"""The spec: strict, frozen, bounded; every refusal is one SpecError line with a key path."""

from __future__ import annotations

import copy
import math
import warnings

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from pfctl.errors import EXIT_BAD_INPUT, InputError, SpecError
from pfctl.io.yamlspec import load_spec, parse_yaml, spec_from_mapping
from pfctl.spec import Spec

from conftest import CIRCLE, REPO_ROOT

SPEC_CONFIGS = ["paper_circle", "paper_literal", "lawnmower", "straight_line"]


def custom_vessel() -> dict:
    """A valid custom vessel with a thruster table and one uncertain damping parameter."""
    return {
        "model": "custom",
        "M": [[5.0e6, 0.0, 0.0], [0.0, 8.0e6, -1.0e6], [0.0, -1.0e6, 3.0e9]],
        "D0": [[2.0e4, 0.0, 0.0], [0.0, 1.0e5, 0.0], [0.0, 0.0, 1.0e8]],
        "D1": [[1.0e4, 0.0, 0.0], [0.0, 2.0e4, 0.0], [0.0, 0.0, 1.0e7]],
        "thrusters": {
            "T": [[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0], [-5.0, 5.0, 30.0, -30.0]],
            "K": [3.0e-2, 3.0e-2, 2.0e-2, 2.0e-2],
            "n_max_rpm": [2000.0, 2000.0, 1500.0, 1500.0],
            "time_constant": [1.0, 1.0, 0.5, 0.5],
        },
        "uncertainty": [{"name": "q", "D_coef": [[1.0e3, 0.0, 0.0], [0.0, 1.0e3, 0.0],
                                                  [0.0, 0.0, 1.0e5]],
                         "min": -1.0, "max": 1.0}],
    }


def _circle() -> dict:
    return parse_yaml(CIRCLE.read_text(), str(CIRCLE))


def expect_refusal(mapping, path: str, *fragments: str) -> SpecError:
    """Assert ``mapping`` is refused with one SpecError line at ``path`` containing
    every fragment; return the error."""
    with pytest.raises(SpecError) as info:
        spec_from_mapping(mapping, source="study.yaml")
    err = info.value
    text = str(err)
    assert "\n" not in text and text.strip() == text and text
    assert err.path == path, text
    assert text.startswith(f"study.yaml: {path}: " if path else "study.yaml: "), text
    for frag in fragments:
        assert frag in text, text
    assert err.exit_code == EXIT_BAD_INPUT
    assert isinstance(err, InputError)
    return err


# --------------------------------------------------------------------------- valid specs
@pytest.mark.parametrize("name", SPEC_CONFIGS)
def test_shipped_configs_validate(name):
    spec, text = load_spec(REPO_ROOT / "configs" / f"{name}.yaml")
    assert isinstance(spec, Spec)
    assert text == (REPO_ROOT / "configs" / f"{name}.yaml").read_text()


def test_circle_values(circle_spec_dict, make_spec):
    spec = make_spec(circle_spec_dict)
    assert spec.path.type == "circle" and spec.path.radius == 300.0
    assert spec.guidance.gamma == 1e-4 and isinstance(spec.guidance.gamma, float)
    assert spec.design.mu == 1e4
    assert spec.design.parameter.min == 0.5 and spec.design.parameter.max == 2.8
    assert spec.design.kz.mode == "zero"
    assert spec.vessel.model == "supply" and spec.simulation.initial.x == -650.0
    assert spec.simulation.initial.psi == 0.0


def test_spec_is_frozen(circle_spec_dict, make_spec):
    spec = make_spec(circle_spec_dict)
    with pytest.raises(ValidationError):
        spec.guidance.K1 = 2.0  # type: ignore[misc]
    assert spec.guidance.K1 == 0.1


def test_int_accepted_for_float(circle_spec_dict, make_spec):
    circle_spec_dict["path"]["radius"] = 250
    assert make_spec(circle_spec_dict).path.radius == 250.0


def test_custom_vessel_accepted(circle_spec_dict, make_spec):
    circle_spec_dict["vessel"] = custom_vessel()
    spec = make_spec(circle_spec_dict)
    assert spec.vessel.M[2][2] == 3.0e9 and len(spec.vessel.thrusters.K) == 4
    assert spec.vessel.uncertainty[0].name == "q"


def test_huge_matrix_is_refused_by_its_range_without_overflow(circle_spec_dict, make_spec):
    """Regression: entries near 1e308 overflowed ``M + M.T`` and the eigenvalue solver
    ('Eigenvalues did not converge'); since issue 17 they are outside the entry range
    (|entry| <= 1e12), refused with the range and why, without a warning. Within the
    range, the checks still work on the scaled matrix."""
    v = custom_vessel()
    v["M"] = [[1e308, 0.0, 0.0], [0.0, 1e308, 0.0], [0.0, 0.0, 1e308]]
    circle_spec_dict["vessel"] = v
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        expect_refusal(circle_spec_dict, "vessel.M[0][0]", "got 1e+308",
                       "in [-1e+12, 1e+12]", "overflow")
    v["M"] = [[1e12, 0.0, 0.0], [0.0, 1e12, 0.0], [0.0, 0.0, 1e12]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        spec = make_spec(circle_spec_dict)
    assert spec.vessel.M[0][0] == 1e12
    v["M"] = [[1e12, 0.0, 0.0], [0.0, -1e12, 0.0], [0.0, 0.0, 1e12]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        expect_refusal(circle_spec_dict, "vessel", "M must be positive definite")


# --------------------------------------------------------------------------- degrees
def test_psi_deg_90_is_half_pi(circle_spec_dict, make_spec):
    circle_spec_dict["simulation"]["initial"]["psi_deg"] = 90
    spec = make_spec(circle_spec_dict)
    assert spec.simulation.initial.psi == pytest.approx(math.pi / 2, rel=0, abs=1e-15)


def test_heading_and_direction_deg(circle_spec_dict, make_spec):
    circle_spec_dict["path"] = {"type": "straight", "heading_deg": -45.0, "length": 100.0}
    circle_spec_dict["simulation"]["plant"]["current"] = {"speed": 0.2, "direction_deg": 180}
    spec = make_spec(circle_spec_dict)
    assert spec.path.heading == pytest.approx(-math.pi / 4, abs=1e-15)
    assert spec.simulation.plant.current.direction == pytest.approx(math.pi, abs=1e-15)


def test_deg_conversion_does_not_mutate_input(circle_spec_dict, make_spec):
    before = copy.deepcopy(circle_spec_dict)
    make_spec(circle_spec_dict)
    assert circle_spec_dict == before
    assert "psi_deg" in circle_spec_dict["simulation"]["initial"]


@pytest.mark.parametrize("value, fragment", [
    ("90", "got '90'; expected a number of degrees"),
    (True, "got True; expected a number of degrees"),
    ([90], "got [90]; expected a number of degrees"),
    (None, "got None; expected a number of degrees"),
    (float("nan"), "expected a finite number of degrees"),
    (float("inf"), "expected a finite number of degrees"),
    (10 ** 400, "expected a finite number of degrees"),  # regression: was OverflowError
])
def test_deg_bad_values(circle_spec_dict, value, fragment):
    circle_spec_dict["simulation"]["initial"]["psi_deg"] = value
    expect_refusal(circle_spec_dict, "simulation.initial.psi_deg", fragment)


def test_deg_and_radians_together_refused(circle_spec_dict):
    circle_spec_dict["simulation"]["initial"]["psi"] = 0.5
    expect_refusal(circle_spec_dict, "simulation.initial.psi_deg",
                   "give either psi [rad] or psi_deg [deg], not both")


def test_deg_only_for_angles(circle_spec_dict):
    """Regression: ``radius_deg: 5`` silently became a radius of 0.087 m."""
    del circle_spec_dict["path"]["radius"]
    circle_spec_dict["path"]["radius_deg"] = 5
    expect_refusal(circle_spec_dict, "path.radius_deg", "only angles",
                   "give radius in its own unit")


# --------------------------------------------------------------------------- refusals
def _set(d, dotted, value):
    *head, last = dotted.split(".")
    for k in head:
        d = d[k]
    d[last] = value


def _del(d, dotted):
    *head, last = dotted.split(".")
    for k in head:
        d = d[k]
    del d[last]


@pytest.mark.parametrize("key, value, path, fragments", [
    # wrong types
    ("path.radius", "300", "path.radius", ["got '300'", "valid number"]),
    ("guidance.K1", True, "guidance.K1", ["got True", "valid number"]),
    ("guidance.K1", None, "guidance.K1", ["got None"]),
    ("guidance.K1", [0.1], "guidance.K1", ["got (0.1,)", "valid number"]),
    ("verify.seed", 1.5, "verify.seed", ["got 1.5", "valid integer"]),
    ("path.center", 5.0, "path.center", ["got 5.0"]),
    ("path.center", [1.0, 2.0, 3.0], "path.center", ["got (1.0, 2.0, 3.0)"]),
    ("path.direction", "left", "path.direction", ["got 'left'", "'cw' or 'ccw'"]),
    ("design.objective", "fast", "design.objective", ["got 'fast'", "'max_decay'"]),
    ("path", 5, "path", ["got 5", "dictionary"]),
    ("guidance", [1, 2], "guidance", ["got (1, 2)", "dictionary"]),
    ("design", None, "design", ["got None", "dictionary"]),
    # non-finite
    ("path.radius", float("nan"), "path.radius", ["got nan", "finite number"]),
    ("path.radius", float("inf"), "path.radius", ["got inf", "finite number"]),
    ("simulation.initial.x", float("-inf"), "simulation.initial.x", ["got -inf", "finite"]),
    ("path.center", [0.0, float("nan")], "path.center[1]", ["got nan", "finite number"]),
    ("path.radius", 10 ** 400, "path.radius", ["valid number"]),
    # ranges
    ("guidance.theta_a", 0.0, "guidance.theta_a", ["got 0.0", "greater than 0"]),
    ("guidance.theta_a", 1.5, "guidance.theta_a", ["got 1.5", "less than or equal to 1"]),
    ("guidance.theta_a", -0.2, "guidance.theta_a", ["greater than 0"]),
    ("guidance.eps", 0.0, "guidance.eps", ["got 0.0", "in [0.1, 100000]"]),
    ("guidance.eps", -1.0, "guidance.eps", ["got -1.0", "in [0.1, 100000]"]),
    ("guidance.u_d", 0.0, "guidance.u_d", ["greater than 0"]),
    ("design.parameter.min", -1.0, "design.parameter.min", ["greater than 0"]),
    ("design.parameter", {"min": 3.0, "max": 2.8}, "design.parameter",
     ["min must be < max, got min=3.0, max=2.8"]),
    ("design.parameter", {"min": 2.0, "max": 2.0}, "design.parameter", ["min must be < max"]),
    ("guidance.u_d", 5.0, "", ["guidance.u_d = 5.0 must lie in design.parameter [0.5, 2.8]"]),
    ("guidance.u_d", 0.4, "", ["guidance.u_d = 0.4 must lie in design.parameter"]),
    ("simulation.output_rate", 0.0, "simulation.output_rate", ["greater than 0"]),
    ("simulation.rtol", 1.0, "simulation.rtol", ["in [1e-12, 0.1]", "float64"]),
    ("verify.grid_points", 1, "verify.grid_points", ["greater than or equal to 2"]),
    ("verify.seed", -1, "verify.seed", ["greater than or equal to 0"]),  # regression
    ("design.input_bound.velocity_error", [0.5, 0.0, 0.01],
     "design.input_bound.velocity_error[1]", ["greater than 0"]),
    ("simulation.plant.M_scale", [1.0, 0.0, 1.0], "simulation.plant.M_scale[1]",
     ["got 0.0", "in [0.1, 10]", "within a decade"]),
    # unknown keys
    ("extra", 1, "extra", ["unknown key (value 1)"]),
    ("path.foo", 1, "path.foo", ["unknown key (value 1)"]),
    ("design.input_bound.fractoin", 0.5, "design.input_bound.fractoin", ["unknown key"]),
    ("simulation.initial.psi_dge", 3, "simulation.initial.psi_dge", ["unknown key"]),
    # discriminated union
    ("path.type", "spiral", "path.type", ["got 'spiral'", "expected one of", "'circle'"]),
    ("path.type", ["circle"], "path.type", ["got ('circle',)", "expected one of"]),
])
def test_refused(circle_spec_dict, key, value, path, fragments):
    _set(circle_spec_dict, key, value)
    expect_refusal(circle_spec_dict, path, *fragments)


@pytest.mark.parametrize("key", ["path", "guidance", "design", "guidance.K1", "guidance.u_d",
                                 "design.parameter", "design.parameter.max", "path.radius"])
def test_missing_required(circle_spec_dict, key):
    _del(circle_spec_dict, key)
    expect_refusal(circle_spec_dict, key, "missing required key")


def test_missing_path_type(circle_spec_dict):
    del circle_spec_dict["path"]["type"]
    expect_refusal(circle_spec_dict, "path.type", "got nothing; expected one of")


def test_several_problems_are_counted(circle_spec_dict):
    del circle_spec_dict["guidance"]["K1"]
    circle_spec_dict["guidance"]["K2"] = "x"
    err = expect_refusal(circle_spec_dict, "guidance.K1", "missing required key")
    assert "(and 1 more problem(s))" in str(err)


@pytest.mark.parametrize("data, fragment", [
    (None, "the spec is empty; expected a mapping with vessel, path, guidance and design"),
    (42, "got a single value (int 42); expected a mapping at the top level"),
    ("text", "got a single value (str 'text'); expected a mapping"),
    ([1, 2], "got a list; expected a mapping at the top level"),
])
def test_top_level_not_a_mapping(data, fragment):
    expect_refusal(data, "", fragment)


def test_non_string_key(circle_spec_dict):
    circle_spec_dict["path"][3] = "x"
    expect_refusal(circle_spec_dict, "path[3]", "keys must be strings")


# --------------------------------------------------------------------------- vessels
@pytest.mark.parametrize("change, path, fragment", [
    ({"M": [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, "vessel", "M must be symmetric"),
    ({"M": [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]}, "vessel",
     "M must be positive definite"),
    ({"M": [[0.0] * 3] * 3}, "vessel", "M must be positive definite"),
    ({"M": [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, "vessel",
     "M must be positive definite"),
    ({"M": [[1.0, 0.0], [0.0, 1.0]]}, "vessel.M[0][2]", "missing entry (the list is too short)"),
    ({"M": [[1.0, 0.0, 0.0], [0.0, float("inf"), 0.0], [0.0, 0.0, 1.0]]}, "vessel.M[1][1]",
     "finite number"),
    ({"B_u": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]}, "vessel",
     "B_u must be invertible (rank 3)"),
    ({"B_u": [[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, "vessel",
     "B_u must be invertible"),
    ({"D1": None}, "vessel", "custom vessel needs D1"),
    ({"tau_max": [1.0, -1.0, 1.0]}, "vessel.tau_max[1]", "in (0, 1e+12]"),
    ({"thrusters": {"T": [[1.0, 1.0], [0.0, 0.0], [1.0, -1.0]], "K": [1.0, 1.0],
                    "n_max_rpm": [1.0, 1.0]}}, "vessel.thrusters", "T must have rank 3"),
    ({"thrusters": {"T": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "K": [1.0],
                    "n_max_rpm": [1.0, 1.0, 1.0]}}, "vessel.thrusters",
     "K and n_max_rpm must have one entry per thruster (3)"),
    ({"thrusters": {"T": [[1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0]], "K": [1.0, 1.0],
                    "n_max_rpm": [1.0, 1.0]}}, "vessel.thrusters",
     "T rows must all have the same length"),
    ({"thrusters": {"T": [[], [], []], "K": [], "n_max_rpm": []}}, "vessel.thrusters",
     "T must have rank 3"),
    ({"uncertainty": [{"name": "q", "D_coef": [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]],
                       "min": 1.0, "max": 1.0}]}, "vessel.uncertainty[0]", "min must be < max"),
    ({"uncertainty": [{"name": "q", "D_coef": [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]],
                       "min": 0.0, "max": 1.0, "nominal": 2.0}]}, "vessel.uncertainty[0]",
     "nominal must lie in [min, max]"),
])
def test_non_physical_custom_vessel(circle_spec_dict, change, path, fragment):
    v = custom_vessel()
    for k, val in change.items():
        if val is None:
            v.pop(k)
        else:
            v[k] = val
    circle_spec_dict["vessel"] = v
    expect_refusal(circle_spec_dict, path, fragment)


def test_matrices_for_supply_vessel_refused(circle_spec_dict):
    circle_spec_dict["vessel"] = {"model": "supply", "M": custom_vessel()["M"]}
    expect_refusal(circle_spec_dict, "vessel", "M given for the built-in supply vessel",
                   "set model: custom")


def test_singular_B_u_on_supply(circle_spec_dict):
    circle_spec_dict["vessel"]["B_u"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]]
    expect_refusal(circle_spec_dict, "vessel", "B_u must be invertible")


def test_waypoints_must_be_distinct(circle_spec_dict, make_spec):
    """Regression: coincident waypoints passed validation and crashed the simulation with
    an internal error (exit 3) instead of being refused as bad input."""
    circle_spec_dict["path"] = {"type": "waypoints", "points": [[0, 0], [0, 0], [500, 5]],
                                "turn_radius": 40.0}
    expect_refusal(circle_spec_dict, "path.points", "consecutive waypoints must be distinct",
                   "points 0 and 1")
    circle_spec_dict["path"]["points"] = [[0, 0], [300, 0], [300, 300]]
    assert make_spec(circle_spec_dict).path.points[1] == (300.0, 0.0)
    circle_spec_dict["path"]["points"] = [[0, 0]]
    expect_refusal(circle_spec_dict, "path.points", "need at least 2 waypoints")


@pytest.mark.parametrize("points, radius, fragment", [
    ([[0, 0], [100, 0], [100, 100]], 500.0,
     "turn_radius too large: fillets do not fit leg 0 (length 100.0 m, needs 500.0 m)"),
    ([[0, 0], [100, 0], [0, 0]], 40.0, "a waypoint turns back on its leg (180 deg)"),
])
def test_waypoint_geometry_is_checked_at_load(circle_spec_dict, points, radius, fragment):
    """Regression: a fillet that does not fit its legs passed validation and ``pfctl design``
    then died with 'internal error: ValueError' (exit 3)."""
    circle_spec_dict["path"] = {"type": "waypoints", "points": points, "turn_radius": radius}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        expect_refusal(circle_spec_dict, "path", fragment)


# --------------------------------------------------------------------------- property test
def _bases() -> list[dict]:
    circle = _circle()
    custom = copy.deepcopy(circle)
    custom["vessel"] = custom_vessel()
    custom["design"]["kz"] = {"mode": "given", "value": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                                                         [0.0, 0.0, 1.0]], "scale": 0.5}
    custom["simulation"]["plant"] = {"model": "truth", "M_scale": [1.1, 0.9, 1.0],
                                     "current": {"speed": 0.3, "direction_deg": 45}}
    lawn = parse_yaml((REPO_ROOT / "configs" / "lawnmower.yaml").read_text())
    wp = copy.deepcopy(circle)
    wp["path"] = {"type": "waypoints", "points": [[0.0, 0.0], [400.0, 0.0], [400.0, 400.0]],
                  "turn_radius": 50.0}
    for b in (circle, custom, lawn, wp):
        spec_from_mapping(b)  # the bases themselves are valid
    return [circle, custom, lawn, wp]


BASES = _bases()
POISON = [float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 1e-320, -1, -1.0, 0, 0.0,
          10 ** 400, 2 ** 63, -(2 ** 70), 1e16]
RETYPE = ["", "text", "1.0", "nan", [], [1, 2], [[1.0]], None, True, False, {}, {"x": 1},
          b"bytes", (1.0,)]


def _paths(obj, here=()):
    """Every location in a nested dict/list, the root included."""
    yield here
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, here + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, here + (i,))


def _get(obj, path):
    for k in path:
        obj = obj[k]
    return obj


@st.composite
def mutated_specs(draw):
    data = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(data))
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["drop", "retype", "poison", "unknown", "deg", "listlen"]))
        target = _get(data, path)
        if op == "drop" and path:
            parent = _get(data, path[:-1])
            del parent[path[-1]]
        elif op in ("retype", "poison") and path:
            parent = _get(data, path[:-1])
            pool = RETYPE if op == "retype" else POISON
            value = draw(st.one_of(st.sampled_from(pool), st.text(max_size=4))
                         if op == "retype" else st.sampled_from(pool))
            parent[path[-1]] = copy.deepcopy(value)
        elif op == "unknown" and isinstance(target, dict):
            key = draw(st.one_of(st.sampled_from(["zz_unknown", "Path", "K1 ", "_deg",
                                                  "x_deg", "psi_deg", "type"]),
                                 st.text(min_size=1, max_size=5), st.integers(-2, 2)))
            target[key] = draw(st.sampled_from(POISON + RETYPE[:8] + [1.0, "circle"]))
        elif op == "deg" and isinstance(target, dict) and target:
            key = draw(st.sampled_from(sorted(target, key=str)))
            target[f"{key}_deg"] = target.pop(key)
        elif op == "listlen" and isinstance(target, list):
            if target and draw(st.booleans()):
                target.pop()
            else:
                target.append(copy.deepcopy(target[0]) if target else 1.0)
    return data


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@pytest.mark.slow
@given(mutated_specs())
def test_property_mutations_give_spec_or_one_line_spec_error(data):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numerical warnings in a validator count as bugs
        try:
            spec = spec_from_mapping(data, source="mutant.yaml")
        except SpecError as exc:
            text = str(exc)
            assert text.startswith("mutant.yaml: ")
            assert len(text) > len("mutant.yaml: ") and "\n" not in text
            if exc.path:
                assert text.startswith(f"mutant.yaml: {exc.path}: ")
            return
    assert isinstance(spec, Spec)
    # what was accepted is finite and consistent
    g, d = spec.guidance, spec.design
    assert d.parameter.min <= g.u_d <= d.parameter.max
    for v in (g.K1, g.K2, g.theta_a, g.eps, g.gamma, d.mu, spec.simulation.t_final):
        assert math.isfinite(v) and v > 0


def _default_factories():
    """Every ``(model, field)`` of the spec modules whose default is a sub-spec."""
    from pydantic import BaseModel

    from pfctl import simspec, spec

    out = []
    for m in (spec, simspec):
        for cls in vars(m).values():
            if isinstance(cls, type) and issubclass(cls, BaseModel) \
                    and cls.__module__ == m.__name__:
                out += [(cls, k) for k, f in cls.model_fields.items()
                        if f.default_factory is not None]
    return out


@pytest.mark.parametrize("model, field", _default_factories(),
                         ids=lambda v: v if isinstance(v, str) else v.__name__)
def test_default_sub_specs_are_the_validated_defaults(model, field):
    """A sub-spec's default (``spectypes.defaults``: made without validating it) is the
    model validated from nothing: equal, with the same dump, repr and set fields, and
    every model validator passes on it (a default that would fail is caught here)."""
    f = model.model_fields[field]
    made = f.default_factory()
    sub = type(made)
    validated = sub()
    assert made == validated and repr(made) == repr(validated)
    assert made.model_dump() == validated.model_dump()
    assert made.model_fields_set == validated.model_fields_set == set()
    assert sub.model_validate(made.model_dump()) == made


def test_omitted_sections_read_as_their_defaults():
    """A spec without its optional sections equals one that spells out their defaults."""
    from pfctl.simspec import SimulationSpec
    from pfctl.spec import DesignSpec, VerifySpec, VesselSpec

    data = _circle()
    for key in ("vessel", "simulation", "verify"):
        data.pop(key, None)
    for key in ("input_bound", "kz", "observer", "bias_observer"):
        data["design"].pop(key, None)
    bare = spec_from_mapping(data)
    full = dict(data, vessel=VesselSpec().model_dump(), simulation=SimulationSpec().model_dump(),
                verify=VerifySpec().model_dump(),
                design={**DesignSpec.model_validate(
                    _tuples(data["design"])).model_dump(), "envelope": None})
    assert bare == spec_from_mapping(full)
    assert bare.model_fields_set == {"path", "guidance", "design"}


def _tuples(obj):
    from pfctl.io.yamlspec import tuplify

    return tuplify(obj)
