"""Every effect is complete, in one module: the registry of flexlink_ros/effects/ keeps its promise.

For each effect of the schema (``effects:``) its module must give: the schema, validation
that names the field, the plant numbers or states of the reference plant and where the plant
integrates its term, the compiled kernel's functions and slots (or why the kernel does not
have it), whether the batch simulator vectorises it (or why not), its candidate (or why it has
none), its default hypothesis for experiment design (or why none), a docstring with its
equation, and a row in docs/model.md. :func:`missing` lists what an
effect lacks; the tests fail with that list. The pinned figures (``PINNED``) were printed by
``test/effects_pin_cases.py`` on the code from before the move (see that file): the move
changed no simulation.
"""
from __future__ import annotations

import ast
import importlib
import math
from pathlib import Path

import numpy as np
import pytest

import effects_pin_cases as pin_cases
from flexlink_ros import effects as E
from flexlink_ros import params as P
from flexlink_ros.diagnosis import candidates as C
from flexlink_ros.effects._base import PLANT_NUMBERS, Effect
from flexlink_ros.errors import ParameterError
from flexlink_ros.schema import Spec
from flexlink_ros.simulation import batch, kernel, min_jerk, plant
from flexlink_ros.simulation.batch import simulate_batch
from flexlink_ros.simulation.closed_loop import simulate_reference

REPO = Path(__file__).resolve().parent.parent
PACKAGE = Path(E.__file__).resolve().parent
KERNEL_SOURCE = Path(kernel.__file__).resolve().parent / "_kernel_jit.py"
MODEL_MD = REPO / "docs" / "model.md"
SECTION = "## Effects: one module each"
BASE = P.testbed_params()
CMD = min_jerk(0.5, 1.5, 2.5)


def _kernel_functions() -> dict[str, str]:
    text = KERNEL_SOURCE.read_text()
    return {n.name: ast.get_source_segment(text, n) for n in ast.parse(text).body
            if isinstance(n, ast.FunctionDef)}


def _plant_attr(qualname: str):
    obj = plant
    for part in qualname.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


def _docs_section() -> str:
    text = MODEL_MD.read_text() if MODEL_MD.exists() else ""
    if SECTION not in text:
        return ""
    rest = text.split(SECTION, 1)[1]
    return rest.split("\n## ", 1)[0]


def missing(e: Effect) -> list[str]:
    """What effect e lacks (empty: complete), as one short phrase each."""
    out = []
    if not (e.doc or "").strip():
        out.append("a docstring (its doc: equation, units)")
    elif e.setting not in e.doc:
        out.append(f"its docstring names where it is switched on ({e.setting})")
    module = PACKAGE / f"{e.name}.py"
    if not module.exists():
        out.append(f"its module flexlink_ros/effects/{e.name}.py")
    elif getattr(importlib.import_module(f"flexlink_ros.effects.{e.name}"), "EFFECT", None) is not e:
        out.append(f"flexlink_ros/effects/{e.name}.py defines it as EFFECT")
    if e.name not in E.ALL or E.ALL[e.name] is not e:
        out.append("a line in the registry (flexlink_ros/effects/__init__.py)")
    if e.in_schema:
        if e.setting != f"effects.{e.name}":
            out.append(f"setting effects.{e.name}")
        if not e.schema:
            out.append("schema fields")
        for f, spec in e.schema.items():
            if not isinstance(spec, Spec):
                out.append(f"a Spec for field {f}")
            elif spec.kind == "float" and not spec.unit:
                out.append(f"a unit for field {f}")
        if e.coefficients is None and not e.extended:
            out.append("a reference-plant term: coefficients() or extended=True")
        if not e.plant_terms:
            out.append("plant_terms: where simulation/plant.py integrates it")
        for q in e.plant_terms:
            if _plant_attr(q) is None:
                out.append(f"plant_terms names simulation/plant.py's {q}, which does not exist")
        if e.in_kernel:
            funcs = _kernel_functions()
            for f in e.kernel_terms:
                if f not in funcs:
                    out.append(f"kernel_terms names _kernel_jit.{f}, which does not exist")
            if not e.kernel_slots:
                out.append("kernel_slots: its slots of the kernel's coefficient vector")
            for s in e.kernel_slots:
                if not isinstance(getattr(kernel, s, None), int):
                    out.append(f"kernel slot {s} in simulation/kernel.py")
                elif not any(f"C[{s}]" in funcs.get(f, "") for f in e.kernel_terms):
                    out.append(f"one of its kernel_terms reads slot {s}")
        elif not e.kernel_reason:
            out.append("kernel_terms, or kernel_reason: why the compiled kernel lacks it")
        if e.vectorised:
            for f in e.batch_fields:
                if f.split(".")[-1] not in e.schema or not f.startswith(f"effects.{e.name}."):
                    out.append(f"batch field {f} is one of its own fields")
        if e.hypothesis is None and not e.hypothesis_reason:
            out.append("a hypothesis() for experiment design, or hypothesis_reason: why none")
        for other in e.incompatible:
            if other not in E.EFFECTS:
                out.append(f"incompatible names an unknown effect {other}")
    else:
        section, _, field = e.setting.partition(".")
        if field not in P.SCHEMA.get(section, {}):
            out.append(f"setting {e.setting} is a field of the parameter schema")
    if e.candidate is None:
        if not e.not_a_candidate:
            out.append("a candidate(), or not_a_candidate: why the finder does not try it")
    elif e.name not in E.LIBRARY_ORDER:
        out.append("its place in LIBRARY_ORDER (the finder's order)")
    rows = [line for line in _docs_section().splitlines() if line.startswith(f"| `{e.name}` |")]
    if not rows or f"`flexlink_ros/effects/{e.name}.py`" not in rows[0]:
        out.append(f"its row (`{e.name}`, `flexlink_ros/effects/{e.name}.py`) in docs/model.md, "
                   f"'{SECTION[3:]}'")
    elif e.in_schema:  # the row's batch and kernel columns say what the module declares
        cols = [c.strip() for c in rows[0].strip("|").split("|")]
        if len(cols) != 7:
            out.append("a docs row of 7 columns")
        else:
            if cols[4] != ("vectorised" if e.vectorised else "member by member"):
                out.append(f"docs/model.md's batch column for {e.name} agrees with the module")
            if cols[5].startswith("no") == e.in_kernel:
                out.append(f"docs/model.md's kernel column for {e.name} agrees with the module")
    return out


@pytest.mark.parametrize("name", list(E.ALL))
def test_every_effect_is_complete(name):
    assert not missing(E.ALL[name]), f"effect {name} lacks: " + "; ".join(missing(E.ALL[name]))


def test_every_effect_module_is_registered_and_the_schema_is_built_from_them():
    modules = {p.stem for p in PACKAGE.glob("*.py") if not p.stem.startswith("_")}
    assert modules == set(E.ALL), f"not in the registry: {sorted(modules - set(E.ALL))}"
    assert set(P.EFFECT_SCHEMA) == set(E.EFFECTS)
    for name, e in E.EFFECTS.items():
        assert P.EFFECT_SCHEMA[name] == dict(e.schema)
    assert not set(E.EFFECTS) & set(E.MODEL_OPTIONS)


def test_the_simulators_and_the_library_are_built_from_the_registry():
    assert batch.BATCH_EFFECTS == tuple(n for n, e in E.EFFECTS.items() if e.vectorised)
    assert set(batch.BATCH_EFFECTS) == {"stiction", "torque_saturation", "gravity", "cogging"}
    assert kernel.KERNEL_EFFECTS == {n for n, e in E.EFFECTS.items() if e.in_kernel}
    assert set(E.batch_fields()) <= set(batch.VECTOR_FIELDS)
    assert C.CANDIDATE_NAMES == E.LIBRARY_ORDER
    assert sorted(E.LIBRARY_ORDER) == sorted(n for n, e in E.ALL.items() if e.candidate)
    for cand in C.library():
        assert isinstance(cand, C.Candidate) and cand.name in E.ALL


def test_effect_modules_import_only_leaf_modules_at_the_top():
    """params imports the registry: an effect module importing params, the simulation or the
    diagnosis at module level would make a cycle (its candidate imports them inside)."""
    allowed = {"__future__", "math", "typing", "dataclasses", "flexlink_ros.schema",
               "flexlink_ros.errors", "flexlink_ros.effects", "flexlink_ros.effects._base"}
    for path in sorted(PACKAGE.glob("*.py")):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = {1: "flexlink_ros.effects", 2: "flexlink_ros"}.get(node.level, "")
                names = [f"{base}.{node.module}" if base and node.module else
                         (base or node.module)]
            else:
                continue
            assert set(names) <= allowed, f"{path.name} imports {names} at module level"


def test_effect_knowledge_left_outside_the_modules_is_listed():
    """What is still written elsewhere (effects.ELSEWHERE) is where the list says, so that the
    list stays true: when a line moves into its effect module, drop it from the list."""
    for path, marker, what in E.ELSEWHERE:
        assert marker in (REPO / path).read_text(), (
            f"{path} no longer holds {marker!r} ({what}): drop it from effects.ELSEWHERE")


def test_the_checker_names_what_an_incomplete_effect_lacks():
    ripple = Effect(name="ripple", doc="", setting="effects.ripple",
                    schema={"amplitude": Spec("float", check="nonneg")},
                    kernel_terms=("no_such_function",), kernel_slots=("NO_SLOT",))
    text = "; ".join(missing(ripple))
    for phrase in ("a docstring", "its module flexlink_ros/effects/ripple.py",
                   "a line in the registry", "a unit for field amplitude",
                   "a reference-plant term", "plant_terms", "_kernel_jit.no_such_function",
                   "kernel slot NO_SLOT", "a candidate()", "docs/model.md"):
        assert phrase in text, (phrase, text)


@pytest.mark.parametrize("name", list(E.EFFECTS))
def test_each_effect_acts_in_the_plant_and_takes_the_declared_paths(name):
    e = E.EFFECTS[name]
    p = BASE.replace(e.example)
    assert name in p.effects
    if e.coefficients is not None:
        numbers = e.coefficients(p.effects[name], p.actuator.coulomb, math.sin)
        assert numbers and set(numbers) <= set(PLANT_NUMBERS)
    pl = plant.Plant(p)
    assert (pl._ext is not None) == e.extended
    with_it = simulate_reference(p, CMD)
    without = simulate_reference(BASE, CMD)
    change = max(float(np.max(np.abs(with_it.theta - without.theta))),
                 float(np.max(np.abs(with_it.tip - without.tip))))
    assert change > 1e-6, f"{name}: its example changes hub and tip by {change:.2g} only"
    b = simulate_batch(p, CMD, values={"actuator.coulomb": np.array([0.018, 0.02])})
    assert b.vectorized == e.vectorised
    np.testing.assert_allclose(b.theta[1], with_it.theta, rtol=0, atol=1e-9)
    if kernel.available():
        skips = e.kernel_skips(p.effects[name]) if e.kernel_skips else None
        assert kernel.covers(p) == (e.in_kernel and skips is None)


@pytest.mark.parametrize("name", list(E.EFFECTS))
def test_absolute_angle_is_declared_where_the_term_depends_on_it(name):
    """A move from theta0 = 1 rad equals the move from 0 shifted by 1 rad, unless the effect's
    term depends on the absolute angle (``absolute_angle``: the batch fits cannot shift)."""
    from flexlink_ros.simulation import simulate
    p = BASE.replace(E.EFFECTS[name].example)
    at0 = simulate(p, CMD)
    at1 = simulate(p, CMD + 1.0, theta0=1.0)
    shift = float(np.max(np.abs(at1.theta - 1.0 - at0.theta)))
    if E.EFFECTS[name].absolute_angle:
        assert shift > 1e-6, f"{name}: declared absolute_angle, but shifting changes {shift:.2g}"
    else:
        assert shift < 1e-9, f"{name}: depends on the absolute angle ({shift:.2g} rad)"


@pytest.mark.parametrize("name", [n for n, e in E.ALL.items() if e.hypothesis])
def test_each_default_hypothesis_switches_its_effect_on(name):
    from flexlink_ros.experiment.hypotheses import default_hypotheses, scaled_effect_values
    e = E.ALL[name]
    base = BASE.replace({"actuator.coulomb": 0.0}) if name == "coulomb_friction" else BASE
    values = e.hypothesis(base)
    assert values, f"{name}: no default hypothesis on the testbed model"
    p = C.apply_values(base, values)
    assert p != base and (name not in E.EFFECTS or name in p.effects)
    assert e.hypothesis(p) is None, f"{name}: a hypothesis for a model that has it already"
    if e.hypothesis_magnitude:
        assert e.hypothesis_magnitude in values
    if e.hypothesis_magnitude or e.excess_of:
        assert scaled_effect_values(base, name, values, 2.0) != values
    for shape in e.hypothesis_shapes:
        assert set(shape) <= set(values), f"{name}: a shape sets fields its default lacks"
    hyps = default_hypotheses(base, effects=[name], families=True)
    assert hyps[1].effect == name and len(hyps[1].alternatives) == len(e.hypothesis_shapes)


@pytest.mark.parametrize("name", list(E.EFFECTS))
def test_validation_names_each_field(name):
    e = E.EFFECTS[name]
    d = BASE.replace(e.example).to_dict()
    for field, spec in e.schema.items():
        bad = dict(d, effects={name: dict(d["effects"][name], **{field: "x"})})
        with pytest.raises(ParameterError) as info:
            P.params_from_dict(bad)
        assert f"effects.{name}.{field}" in str(info.value)
        if spec.default is P.REQUIRED:
            body = {k: v for k, v in d["effects"][name].items() if k != field}
            with pytest.raises(ParameterError, match="is missing"):
                P.params_from_dict(dict(d, effects={name: body}))


def test_the_cross_field_checks_of_the_effect_modules_run_at_load():
    cd = BASE.actuator.coulomb
    with pytest.raises(ParameterError, match="effects.stiction.breakaway"):
        BASE.replace({"effects.stiction.breakaway": 0.5 * cd})
    with pytest.raises(ParameterError, match="effects.stribeck.static"):
        BASE.replace({"effects.stribeck.static": 0.5 * cd, "effects.stribeck.velocity": 0.05})
    with pytest.raises(ParameterError, match="give either"):
        BASE.replace({"effects.stiction.breakaway": 2 * cd, "effects.stribeck.static": 2 * cd,
                      "effects.stribeck.velocity": 0.05})
    p = BASE.replace({"effects.stribeck.static": 2 * cd, "effects.stribeck.velocity": 0.05,
                      "effects.backlash.width": 0.01})  # loads; the plant refuses it
    with pytest.raises(ParameterError, match="not supported together with effects.backlash"):
        plant.Plant(p)


@pytest.mark.parametrize("case", list(pin_cases.CASES))
def test_simulations_are_those_of_before_the_move(case):
    got = pin_cases.run(case)
    want = PINNED[case]
    assert got["batch_vectorized"] == want["batch_vectorized"]
    for path in ("simulate", "reference", "batch"):
        for key, values in want[path].items():
            np.testing.assert_allclose(got[path][key], values, rtol=1e-10, atol=1e-13,
                                       err_msg=f"{case} {path} {key}")


PINNED = {
 "nominal": {
  "simulate": {
   "theta": [0.0, 0.03484282281120046, 0.4544339857347492, 0.5990861530340392, 0.4379257386755555],
   "tau": [0.012085778962962965, 0.1316254906083781, -0.05230957209386454, -0.09296993859787253,
    0.06893254511304314],
   "peak_tip": [0.016593913888920713],
  },
  "reference": {
   "theta": [0.0, 0.03484282281120046, 0.4544339857347492, 0.5990861530340392, 0.4379257386755555],
   "tau": [0.012085778962962965, 0.1316254906083781, -0.05230957209386454, -0.09296993859787253,
    0.06893254511304314],
   "peak_tip": [0.016593913888920713],
  },
  "batch": {
   "theta": [0.0, 0.038106797866360634, 0.46008452998708216, 0.5981709381313887,
    0.43270251790006115, 0.0, 0.03484282281120046, 0.4544339857347492, 0.5990861530340392,
    0.4379257386755555, 0.0, 0.03182882370339328, 0.44860893627088283, 0.5999076632926539,
    0.443412994351726],
   "tau": [0.012085778962962965, 0.1266104228754278, -0.05877947183077406, -0.09006169085996443,
    0.0725398917613419, 0.012085778962962965, 0.1316254906083781, -0.05230957209386454,
    -0.09296993859787253, 0.06893254511304314, 0.012085778962962965, 0.13632778102605267,
    -0.04561261457620207, -0.09583993191565264, 0.06500131749185416],
   "peak_tip": [0.016259826545238856, 0.016593913888920713, 0.01692173894827832],
  },
  "batch_vectorized": True,
 },
 "stiction": {
  "simulate": {
   "theta": [0.0, 0.03463657542498935, 0.4545745665557268, 0.5990799185113937, 0.4378832101755211],
   "tau": [0.012085778962962965, 0.13187803338848303, -0.052502491508511745, -0.09288725676836919,
    0.06893170033600446],
   "peak_tip": [0.016615098354040476],
  },
  "reference": {
   "theta": [0.0, 0.03463657542498935, 0.4545745665557268, 0.5990799185113937, 0.4378832101755211],
   "tau": [0.012085778962962965, 0.13187803338848303, -0.052502491508511745, -0.09288725676836919,
    0.06893170033600446],
   "peak_tip": [0.016615098354040476],
  },
  "batch": {
   "theta": [0.0, 0.03744432693333451, 0.46054013867504673, 0.5981245351913291, 0.4325925278108872,
    0.0, 0.03463657542498935, 0.4545745665557268, 0.5990799185113937, 0.4378832101755211, 0.0,
    0.03182882370339328, 0.44860893627088283, 0.5999076632926539, 0.443412994351726],
   "tau": [0.012085778962962965, 0.12742829244733853, -0.05939230305020728, -0.08977135489773294,
    0.07250239406040192, 0.012085778962962965, 0.13187803338848303, -0.052502491508511745,
    -0.09288725676836919, 0.06893170033600446, 0.012085778962962965, 0.13632778102605267,
    -0.04561261457620207, -0.09583993191565264, 0.06500131749185416],
   "peak_tip": [0.016308399337364467, 0.016615098354040476, 0.01692173894827832],
  },
  "batch_vectorized": True,
 },
 "stribeck": {
  "simulate": {
   "theta": [0.0, 0.03195651959124318, 0.4558395558094218, 0.6000288798110774,
    0.43588580774935437],
   "tau": [0.012085778962962965, 0.13517812238014326, -0.05486886052146914, -0.09314821765220307,
    0.0716822070688346],
   "peak_tip": [0.017387112366003824],
  },
  "reference": {
   "theta": [0.0, 0.03195651959124318, 0.4558395558094218, 0.6000288798110774,
    0.43588580774935437],
   "tau": [0.012085778962962965, 0.13517812238014326, -0.05486886052146914, -0.09314821765220307,
    0.0716822070688346],
   "peak_tip": [0.017387112366003824],
  },
  "batch": {
   "theta": [0.0, 0.0334821142684338, 0.4624295667923297, 0.5994466384574452, 0.4300677050017186,
    0.0, 0.03195651959124318, 0.4558395558094218, 0.6000288798110774, 0.43588580774935437, 0.0,
    0.03046847305016325, 0.44924390969538996, 0.6004214311907992, 0.44226201425692413],
   "tau": [0.012085778962962965, 0.1322987591065794, -0.06290290864079698, -0.09004092728186215,
    0.07556397658059151, 0.012085778962962965, 0.13517812238014326, -0.05486886052146914,
    -0.09314821765220307, 0.0716822070688346, 0.012085778962962965, 0.13800604087045396,
    -0.0468091812934371, -0.09601890975569252, 0.06680242780151126],
   "peak_tip": [0.017510402042588694, 0.017387112366003824, 0.01730339567356161],
  },
  "batch_vectorized": False,
 },
 "torque_saturation": {
  "simulate": {
   "theta": [0.0, 0.03484282281120046, 0.4544339857347492, 0.5990861530340392, 0.4379257386755555],
   "tau": [0.012085778962962965, 0.1316254906083781, -0.05230957209386454, -0.09296993859787253,
    0.06893254511304314],
   "peak_tip": [0.016593913888920713],
  },
  "reference": {
   "theta": [0.0, 0.03484282281120046, 0.4544339857347492, 0.5990861530340392, 0.4379257386755555],
   "tau": [0.012085778962962965, 0.1316254906083781, -0.05230957209386454, -0.09296993859787253,
    0.06893254511304314],
   "peak_tip": [0.016593913888920713],
  },
  "batch": {
   "theta": [0.0, 0.038106797866360634, 0.46008452998708216, 0.5981709381313887,
    0.43270251790006115, 0.0, 0.03484282281120046, 0.4544339857347492, 0.5990861530340392,
    0.4379257386755555, 0.0, 0.03182882370339328, 0.44860893627088283, 0.5999076632926539,
    0.443412994351726],
   "tau": [0.012085778962962965, 0.1266104228754278, -0.05877947183077406, -0.09006169085996443,
    0.0725398917613419, 0.012085778962962965, 0.1316254906083781, -0.05230957209386454,
    -0.09296993859787253, 0.06893254511304314, 0.012085778962962965, 0.13632778102605267,
    -0.04561261457620207, -0.09583993191565264, 0.06500131749185416],
   "peak_tip": [0.016259826545238856, 0.016593913888920713, 0.01692173894827832],
  },
  "batch_vectorized": True,
 },
 "input_delay": {
  "simulate": {
   "theta": [0.0, 0.034041126240207324, 0.4556237847033677, 0.6006707497327273,
    0.43448008900997054],
   "tau": [0.012085778962962965, 0.13285262022852032, -0.05469399709600774, -0.09367785610592938,
    0.07207457473063486],
   "peak_tip": [0.016964835289126387],
  },
  "reference": {
   "theta": [0.0, 0.034041126240207324, 0.4556237847033677, 0.6006707497327273,
    0.43448008900997054],
   "tau": [0.012085778962962965, 0.13285262022852032, -0.05469399709600774, -0.09367785610592938,
    0.07207457473063486],
   "peak_tip": [0.016964835289126387],
  },
  "batch": {
   "theta": [0.0, 0.0372975127487815, 0.461325368339816, 0.5996041079541956, 0.4293836929991608,
    0.0, 0.034041126240207324, 0.4556237847033677, 0.6006707497327273, 0.43448008900997054, 0.0,
    0.03103764064653958, 0.4497409527974088, 0.6016352515614402, 0.43985269326689475],
   "tau": [0.012085778962962965, 0.1278379144230708, -0.061203096425543446, -0.090562563323459,
    0.07543284732720393, 0.012085778962962965, 0.13285262022852032, -0.05469399709600774,
    -0.09367785610592938, 0.07207457473063486, 0.012085778962962965, 0.1375524809720766,
    -0.04794702383446263, -0.09674973776556645, 0.06838292491843485],
   "peak_tip": [0.016619923158875227, 0.016964835289126387, 0.017300251238271086],
  },
  "batch_vectorized": False,
 },
 "gravity": {
  "simulate": {
   "theta": [0.0, 0.034851412974486386, 0.4527116427776548, 0.5929320992545305,
    0.4360579388073064],
   "tau": [0.012085778962962965, 0.13161215941341672, -0.04946857439541898, -0.0851401302688656,
    0.0709666286397947],
   "peak_tip": [0.015279938318675511],
  },
  "reference": {
   "theta": [0.0, 0.034851412974486386, 0.4527116427776548, 0.5929320992545305,
    0.4360579388073064],
   "tau": [0.012085778962962965, 0.13161215941341672, -0.04946857439541898, -0.0851401302688656,
    0.0709666286397947],
   "peak_tip": [0.015279938318675511],
  },
  "batch": {
   "theta": [0.0, 0.03811491386850641, 0.4582926607398297, 0.5919371885816554, 0.43111396256995355,
    0.0, 0.034851412974486386, 0.4527116427776548, 0.5929320992545305, 0.4360579388073064, 0.0,
    0.031837277599039523, 0.44695339295327996, 0.5938351401562766, 0.4412627277168795],
   "tau": [0.012085778962962965, 0.12660033197828724, -0.0558420075245559, -0.08214507363590912,
    0.07416971293724983, 0.012085778962962965, 0.13161215941341672, -0.04946857439541898,
    -0.0851401302688656, 0.0709666286397947, 0.012085778962962965, 0.13631286458763153,
    -0.0428654786136118, -0.08810025561823323, 0.06745122380276379],
   "peak_tip": [0.014935816453849955, 0.015279938318675511, 0.015617451812334452],
  },
  "batch_vectorized": True,
 },
 "cogging": {
  "simulate": {
   "theta": [0.0, 0.03478172724500273, 0.45300069030925266, 0.6015139930965997,
    0.4388950749641097],
   "tau": [0.012085778962962965, 0.13177054591393958, -0.05071869911032534, -0.09632164797428394,
    0.06800293221686021],
   "peak_tip": [0.016699867498793097],
  },
  "reference": {
   "theta": [0.0, 0.03478172724500273, 0.45300069030925266, 0.6015139930965997,
    0.4388950749641097],
   "tau": [0.012085778962962965, 0.13177054591393958, -0.05071869911032534, -0.09632164797428394,
    0.06800293221686021],
   "peak_tip": [0.016699867498793097],
  },
  "batch": {
   "theta": [0.0, 0.038033300439836916, 0.4586608675373251, 0.6006784265781295, 0.4334870796608608,
    0.0, 0.03478172724500273, 0.45300069030925266, 0.6015139930965997, 0.4388950749641097, 0.0,
    0.031777891789011005, 0.4471672346572437, 0.6022554670568244, 0.44455209760640885],
   "tau": [0.012085778962962965, 0.12677952756449393, -0.057228423723308955, -0.09348503114523352,
    0.0718658586155207, 0.012085778962962965, 0.13177054591393958, -0.05071869911032534,
    -0.09632164797428394, 0.06800293221686021, 0.012085778962962965, 0.13645241185575238,
    -0.043983930383430785, -0.09911842973707255, 0.06383428715638156],
   "peak_tip": [0.01638477928825359, 0.016699867498793097, 0.017007851571507176],
  },
  "batch_vectorized": True,
 },
 "backlash": {
  "simulate": {
   "theta": [0.0, 0.03488287647138856, 0.4562935622155093, 0.5977710779655554, 0.4385141205566879],
   "tau": [0.012085778962962965, 0.13155258213591012, -0.05379928871038263, -0.09073700128721254,
    0.06719780753480939],
   "peak_tip": [0.016955964058597162],
  },
  "reference": {
   "theta": [0.0, 0.03488287647138856, 0.4562935622155093, 0.5977710779655554, 0.4385141205566879],
   "tau": [0.012085778962962965, 0.13155258213591012, -0.05379928871038263, -0.09073700128721254,
    0.06719780753480939],
   "peak_tip": [0.016955964058597162],
  },
  "batch": {
   "theta": [0.0, 0.03814285409578687, 0.4618478524805699, 0.59678944626502, 0.43336931245457083,
    0.0, 0.03488287647138856, 0.4562935622155093, 0.5977710779655554, 0.4385141205566879, 0.0,
    0.03187641502154284, 0.4505504713893116, 0.5986587855605153, 0.4441474366561862],
   "tau": [0.012085778962962965, 0.12659834740966744, -0.06009118307090823, -0.08783035500018516,
    0.07074067882592933, 0.012085778962962965, 0.13155258213591012, -0.05379928871038263,
    -0.09073700128721254, 0.06719780753480939, 0.012085778962962965, 0.13618997604890376,
    -0.04727346312664608, -0.09361888620794075, 0.0630452182785581],
   "peak_tip": [0.016524722271794842, 0.016955964058597162, 0.017335328110843005],
  },
  "batch_vectorized": False,
 },
 "backlash_mesh": {
  "simulate": {
   "theta": [0.0, 0.03479908312624651, 0.45519629111612775, 0.5984770106462062,
    0.4383452492741028],
   "tau": [0.012085778962962965, 0.1316808408344284, -0.053941843839784676, -0.09190617740953455,
    0.06787526406261987],
   "peak_tip": [0.016687463950518486],
  },
  "reference": {
   "theta": [0.0, 0.03479908312624651, 0.45519629111612775, 0.5984770106462062,
    0.4383452492741028],
   "tau": [0.012085778962962965, 0.1316808408344284, -0.053941843839784676, -0.09190617740953455,
    0.06787526406261987],
   "peak_tip": [0.016687463950518486],
  },
  "batch": {
   "theta": [0.0, 0.03807849705717842, 0.46085533978426907, 0.5974178745812486, 0.4331728745068379,
    0.0, 0.03479908312624651, 0.45519629111612775, 0.5984770106462062, 0.4383452492741028, 0.0,
    0.03178654820394105, 0.4493742715078829, 0.599417839251663, 0.4437979958868862],
   "tau": [0.012085778962962965, 0.12666968747705248, -0.06094705693221781, -0.08889129904371229,
    0.07144766595294264, 0.012085778962962965, 0.1316808408344284, -0.053941843839784676,
    -0.09190617740953455, 0.06787526406261987, 0.012085778962962965, 0.13636050407571768,
    -0.04673722819661723, -0.09487089456219845, 0.06395690235971858],
   "peak_tip": [0.01627000713549981, 0.016687463950518486, 0.01706757999937506],
  },
  "batch_vectorized": False,
 },
 "second_mode": {
  "simulate": {
   "theta": [0.0, 0.03484302933290464, 0.45443287447075836, 0.5990873627935777,
    0.4379268425607907],
   "tau": [0.012085778962962965, 0.13162514645342874, -0.05230831023674434, -0.09296876337676532,
    0.06893115038607339],
   "peak_tip": [0.016617079918823625],
  },
  "reference": {
   "theta": [0.0, 0.03484302933290464, 0.45443287447075836, 0.5990873627935777,
    0.4379268425607907],
   "tau": [0.012085778962962965, 0.13162514645342874, -0.05230831023674434, -0.09296876337676532,
    0.06893115038607339],
   "peak_tip": [0.016617079918823625],
  },
  "batch": {
   "theta": [0.0, 0.03810703588537091, 0.4600834654525887, 0.598172141344964, 0.4327026691125612,
    0.0, 0.03484302933290464, 0.45443287447075836, 0.5990873627935777, 0.4379268425607907, 0.0,
    0.03182901214695571, 0.448607807510995, 0.5999088394930945, 0.443415201652444],
   "tau": [0.012085778962962965, 0.1266102025257744, -0.05877841848904134, -0.09006119856481609,
    0.07254058123274644, 0.012085778962962965, 0.13162514645342874, -0.05230831023674434,
    -0.09296876337676532, 0.06893115038607339, 0.012085778962962965, 0.13632776349969142,
    -0.045611349163886816, -0.09583821235703144, 0.06499706291766907],
   "peak_tip": [0.016283213581274193, 0.016617079918823625, 0.01694472843173257],
  },
  "batch_vectorized": False,
 },
 "gravity_cogging_stiction": {
  "simulate": {
   "theta": [0.0, 0.034528415288050916, 0.45348295137505584, 0.5964466573133865,
    0.43688429650699456],
   "tau": [0.012085778962962965, 0.13213163387609025, -0.05088629046647031, -0.08955914678971273,
    0.06999221229774309],
   "peak_tip": [0.015955201196818158],
  },
  "reference": {
   "theta": [0.0, 0.034528415288050916, 0.45348295137505584, 0.5964466573133865,
    0.43688429650699456],
   "tau": [0.012085778962962965, 0.13213163387609025, -0.05088629046647031, -0.08955914678971273,
    0.06999221229774309],
   "peak_tip": [0.015955201196818158],
  },
  "batch": {
   "theta": [0.0, 0.03732161654019404, 0.45942738336002364, 0.5955011787888905,
    0.43153665096676413, 0.0, 0.034528415288050916, 0.45348295137505584, 0.5964466573133865,
    0.43688429650699456, 0.0, 0.03173565730394664, 0.4475402439676385, 0.597264695139179,
    0.44242710009579317],
   "tau": [0.012085778962962965, 0.1277099168679891, -0.05776403944202664, -0.08646029561299154,
    0.07366007471520984, 0.012085778962962965, 0.13213163387609025, -0.05088629046647031,
    -0.08955914678971273, 0.06999221229774309, 0.012085778962962965, 0.1365520012308284,
    -0.04401161003108649, -0.09249452001243388, 0.0660284453420143],
   "peak_tip": [0.015650047191751844, 0.015955201196818158, 0.016259564147676858],
  },
  "batch_vectorized": True,
 },
 "saturation_encoder": {
  "simulate": {
   "theta": [0.0, 0.03480643386561247, 0.4544778285272029, 0.5992502249946147,
    0.43776646470799263],
   "tau": [0.012085778962962965, 0.13109328125828518, -0.051896767457737705, -0.09381313350381998,
    0.06985597959322448],
   "peak_tip": [0.016611231545754224],
  },
  "reference": {
   "theta": [0.0, 0.03480643386561247, 0.4544778285272029, 0.5992502249946147,
    0.43776646470799263],
   "tau": [0.012085778962962965, 0.13109328125828518, -0.051896767457737705, -0.09381313350381998,
    0.06985597959322448],
   "peak_tip": [0.016611231545754224],
  },
  "batch": {
   "theta": [0.0, 0.038062500712190105, 0.4600221438768389, 0.5982017045528262,
    0.43274908348664765, 0.0, 0.03480643386561247, 0.4544778285272029, 0.5992502249946147,
    0.43776646470799263, 0.0, 0.031941042787878515, 0.4485412145990894, 0.6000879514147137,
    0.44341009588486535],
   "tau": [0.012085778962962965, 0.1263034609103255, -0.05894275851942704, -0.09017746316650099,
    0.07274095149803093, 0.012085778962962965, 0.13109328125828518, -0.051896767457737705,
    -0.09381313350381998, 0.06985597959322448, 0.012085778962962965, 0.13577587069170993,
    -0.04466962381649263, -0.0957363105601917, 0.06523199360819772],
   "peak_tip": [0.016272820335867515, 0.016611231545754224, 0.016891871937964178],
  },
  "batch_vectorized": True,
 },
}
