"""The formats' one definition (ptm_drake/formats.py): the loaders and the JSON Schema agree.

Every bundled scenario and experiment file validates against the schema; a set of bad
files is refused by the loader (one error naming the key) and by the schema; the schema's
property names are the keys the loaders accept (documents using every key pass both, and
an unknown key anywhere in them fails both); docs/scenario-format.md lists every key with
the definition's default, and the defaults it states are the ones the code uses.
"""

from __future__ import annotations

import ast
import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest

from ptm_drake.bench.experiment import ExperimentError, parse_experiment
from ptm_drake.cli import main
from ptm_drake.config import read_yaml_file
from ptm_drake.formats import EXPERIMENT, FORMATS, ROBOT_SCENE, SCENARIO, Context, json_schema, key_table, \
    schema_keys
from ptm_drake.scenario import ScenarioError, load_scenario, parse_scenario

jsonschema = pytest.importorskip("jsonschema")

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "ptm_drake" / "bench" / "suite"
DOC = ROOT / "docs" / "scenario-format.md"
SCENARIO_FILES = sorted((ROOT / "ptm_drake" / "scenarios").glob("*.yaml")) + sorted(
    p for p in SUITE.glob("*.yaml") if p.name != "suite.yaml")
EXPERIMENT_FILES = sorted((ROOT / "benchmarks" / "experiments").glob("*.yaml")) + [SUITE / "suite.yaml"]


@pytest.fixture(scope="module")
def validator():
    out = {}
    for name in FORMATS:
        schema = json_schema(name)
        jsonschema.Draft202012Validator.check_schema(schema)
        out[name] = jsonschema.Draft202012Validator(schema)
    return out


def test_the_schemas_are_draft_2020_12_and_printed_by_the_command(validator, capsys, tmp_path):
    for name in FORMATS:
        dut = json_schema(name)
        assert dut["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert main(["schema", name]) == 0
        assert json.loads(capsys.readouterr().out) == dut
        out = tmp_path / f"{name}.schema.json"
        assert main(["schema", name, "--out", str(out)]) == 0
        assert str(out) in capsys.readouterr().out
        assert json.loads(out.read_text()) == dut


def test_schema_keys_prints_the_key_tables_the_docs_hold(capsys, tmp_path):
    docs = (Path(__file__).resolve().parents[1] / "docs" / "scenario-format.md").read_text()
    for name in FORMATS:
        assert main(["schema", name, "--keys"]) == 0
        table = capsys.readouterr().out.strip()
        assert table.startswith("| key | for | default | value |") and table in docs
        out = tmp_path / f"{name}.md"
        assert main(["schema", name, "--keys", "--out", str(out)]) == 0
        assert out.read_text().strip() == table
        assert main(["schema", name, "--keys", "--out", str(tmp_path / "keys.json")]) == 1
        assert "expected a .md file name" in capsys.readouterr().err


@pytest.mark.parametrize("case", ["directory", "suffix", "model"])
def test_schema_out_is_refused_in_one_line_where_the_command_line_refuses_outputs(tmp_path, capsys, case):
    if case == "directory":
        out = tmp_path / "d.json"
        out.mkdir()
    elif case == "suffix":
        out = tmp_path / "schema.txt"
    else:  # a saved model's metadata file
        (tmp_path / "m.safetensors").write_bytes(b"x")
        out = tmp_path / "m.json"
        out.write_text("{}")
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["schema", "scenario", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ptm-drake: error: --out") and str(out) in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    if case == "model":
        assert out.read_text() == "{}"


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.name)
def test_every_bundled_scenario_validates_against_the_schema(validator, path):
    errors = [e.message for e in validator["scenario"].iter_errors(read_yaml_file(path))]
    assert not errors, errors[:3]
    load_scenario(path)


@pytest.mark.parametrize("path", EXPERIMENT_FILES, ids=lambda p: p.name)
def test_every_experiment_file_validates_against_the_schema(validator, path):
    data = read_yaml_file(path)
    errors = [e.message for e in validator["experiment"].iter_errors(data)]
    assert not errors, errors[:3]

    def fail(key, reason):
        raise AssertionError(f"{key}: {reason}")

    EXPERIMENT.check(data, "", Context(fail))  # the loader's check (resolving is test_bench's)


# --------------------------------------------------------------------------- bad files, both refuse

BASE = {
    "name": "t", "dim": 2, "bounds": [[0, 10], [0, 10]], "start": [1, 1], "goal": [9, 9], "safe_distance": 0.5,
    "obstacles": [{"type": "circle", "center": [5, 5], "radius": 1}, {"type": "box", "min": [2, 6], "max": [3, 8]}],
    "dynamic_obstacles": [{"type": "circle", "center": [5, 8], "radius": 0.5, "velocity": [1, 0]}],
    "sensors": {"count": 3, "radius": 2},
}


def _set(tree, path, value):
    """``tree`` with ``path`` (a list of keys and indices) set to ``value``, or deleted for ``DEL``."""
    tree = copy.deepcopy(tree)
    node = tree
    for k in path[:-1]:
        node = node[k]
    if value is DEL:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return tree


DEL = object()

BAD_SCENARIOS = [
    (["colour"], "red", "colour"),
    (["obstacles", 1, "colour"], "red", "obstacles[1].colour"),
    (["obstacles", 0, "center"], [7, 2, 0], "obstacles[0].center"),
    (["obstacles", 0, "radius"], -1, "obstacles[0].radius"),
    (["obstacles", 0, "radius"], "big", "obstacles[0].radius"),
    (["obstacles", 0, "radius"], DEL, "obstacles[0].radius"),
    (["obstacles", 1, "type"], "triangle", "obstacles[1].type"),
    (["obstacles", 1, "type"], DEL, "obstacles[1].type"),
    (["obstacles"], "none", "obstacles"),
    (["start"], DEL, "start"),
    (["start"], [1, "one"], "start[1]"),
    (["dim"], 4, "dim"),
    (["dim"], "two", "dim"),
    (["dim"], True, "dim"),
    (["bounds", 0], [0, 1, 2], "bounds[0]"),
    (["bounds"], [[0, 10]], "bounds"),
    (["goal_tolerance"], -0.1, "goal_tolerance"),
    (["safe_distance"], True, "safe_distance"),
    (["name"], "", "name"),
    (["description"], 3, "description"),
    (["dynamic_obstacles", 0, "waypoints"], [[5, 8], [6, 8]], "dynamic_obstacles[0].velocity"),
    (["dynamic_obstacles", 0, "velocity"], DEL, "dynamic_obstacles[0]"),
    (["dynamic_obstacles", 0, "speed"], 1, "dynamic_obstacles[0].speed"),
    (["dynamic_obstacles", 0], {"type": "box", "min": [1, 6], "max": [2, 7], "waypoints": [[1, 6]]},
     "dynamic_obstacles[0].speed"),
    (["dynamic_obstacles", 0], {"type": "circle", "radius": 1, "waypoints": [], "speed": 1},
     "dynamic_obstacles[0].waypoints"),
    (["dynamic_obstacles", 0], {"type": "circle", "radius": 1, "center": [1, 6], "waypoints": [[1, 6]], "speed": 1},
     "dynamic_obstacles[0].center"),
    (["sensors", "count"], -1, "sensors.count"),
    (["sensors", "radius"], DEL, "sensors.radius"),
    (["sensors", "resolution"], 0, "sensors.resolution"),
    (["sensors"], "many", "sensors"),
    (["sensors"], [{"position": [1, 1]}], "sensors[0].radius"),
]


@pytest.mark.parametrize("path, value, key", BAD_SCENARIOS, ids=[c[2] + "=" + repr(c[1])[:20] for c in BAD_SCENARIOS])
def test_a_bad_scenario_is_refused_by_the_loader_and_by_the_schema(validator, path, value, key):
    data = _set(BASE, path, value)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "bad.yaml")
    assert info.value.key == key and "\n" not in str(info.value) and str(info.value).startswith("bad.yaml: ")
    assert not validator["scenario"].is_valid(data)


EXP = {"name": "x", "seed": 1, "runs": 1, "termination": {"time_limit": 1}, "scenarios": ["paper-2d"],
       "planners": ["irpa", {"name": "rrt", "label": "plain", "options": {"goal_bias": 0.2}}]}

BAD_EXPERIMENTS = [
    (["bogus"], 1, "bogus"),
    (["runs"], 0, "runs"),
    (["seed"], -1, "seed"),
    (["seed"], "one", "seed"),
    (["name"], " ", "name"),
    (["mode"], "fast", "mode"),
    (["termination"], {}, "termination"),
    (["termination"], DEL, "termination"),
    (["termination", "time_limit"], 0, "termination.time_limit"),
    (["termination", "steps"], 3, "termination.steps"),
    (["times"], [0.5], "times"),
    (["mode"], "anytime", "times"),
    (["scenarios"], [], "scenarios"),
    (["scenarios", 0], 3, "scenarios[0]"),
    (["scenarios", 0], {"movingai": "a.map"}, "scenarios[0].scen"),
    (["scenarios", 0], {"movingai": "a.map", "scen": "a.scen", "per_bucket": 0}, "scenarios[0].per_bucket"),
    (["scenarios", 0], {"ros_map": "m.yaml", "start": [1], "goal": [1, 2]}, "scenarios[0].start"),
    (["scenarios", 0], {"scenario": "paper-2d", "robot": {"joints": "legs"}}, "scenarios[0].robot.joints"),
    (["scenarios", 0], {"scenario": "paper-2d", "robot": {"joint": "arm"}}, "scenarios[0].robot.joint"),
    (["scenarios", 0], {"scenario": "paper-2d", "robott": {}}, "scenarios[0].robott"),
    (["scenarios", 0], {"map": "paper-2d"}, "scenarios[0]"),
    (["planners"], [], "planners"),
    (["planners", 0], "astar", "planners[0]"),
    (["planners", 1, "name"], DEL, "planners[1].name"),
    (["planners", 1, "label"], "", "planners[1].label"),
    (["planners", 1, "colour"], "red", "planners[1].colour"),
    (["planners", 1, "options"], {"goal_biass": 0.2}, "planners[1]"),
    (["planners", 1, "options"], {"goal_bias": "often"}, "planners[1]"),
]


@pytest.mark.parametrize("path, value, key", BAD_EXPERIMENTS,
                         ids=[c[2] + "=" + repr(c[1])[:20] for c in BAD_EXPERIMENTS])
def test_a_bad_experiment_is_refused_by_the_loader_and_by_the_schema(validator, path, value, key):
    data = _set(EXP, path, value)
    with pytest.raises(ExperimentError) as info:
        parse_experiment(data, source="bad.yaml", base=SUITE)
    assert info.value.key == key and "\n" not in str(info.value) and str(info.value).startswith("bad.yaml: ")
    assert not validator["experiment"].is_valid(data)


@pytest.mark.parametrize("value", [None, [], "", 0, False, {}])
def test_planner_options_that_meant_none_before_still_do(validator, value):
    data = _set(EXP, ["planners", 1, "options"], value)
    assert validator["experiment"].is_valid(data)
    dut = parse_experiment(data, source="x.yaml", base=SUITE)
    assert dut.planners[1].explicit == () and dut.planners[1].options == parse_experiment(
        _set(EXP, ["planners", 1, "options"], DEL), source="x.yaml", base=SUITE).planners[1].options


# --------------------------------------------------------------------------- the one-definition property

def _schema_properties(schema: dict, root: dict, prefix: str = "", skip: tuple[str, ...] = ()) -> set[str]:
    """Every property path a JSON Schema names (``obstacles[].radius``), through $ref and combinators."""
    out: set[str] = set()
    if "$ref" in schema:
        ref = schema["$ref"].removeprefix("#/")
        target = root
        for part in ref.split("/"):
            target = target[part]
        out |= _schema_properties(target, root, prefix, skip)
    for name, sub in schema.get("properties", {}).items():
        path = f"{prefix}.{name}" if prefix else name
        if path in skip:
            continue
        out.add(path)
        out |= _schema_properties(sub, root, path, skip)
    if isinstance(schema.get("items"), dict):
        out |= _schema_properties(schema["items"], root, prefix + "[]", skip)
    for word in ("anyOf", "oneOf", "allOf"):
        for sub in schema.get(word, []):
            out |= _schema_properties(sub, root, prefix, skip)
    for word in ("if", "then", "else"):
        if isinstance(schema.get(word), dict):
            out |= _schema_properties(schema[word], root, prefix, skip)
    return out


def test_the_schemas_property_names_are_the_keys_the_definition_accepts():
    scen = json_schema("scenario")
    for dim in (2, 3):
        assert _schema_properties(scen["$defs"][f"scenario-{dim}d"], scen) == schema_keys(SCENARIO)
    assert _schema_properties(scen, scen) == schema_keys(SCENARIO)
    exp = json_schema("experiment")
    # A planner's options are its options dataclass's fields (checked below), not the format's keys.
    assert _schema_properties(exp, exp, skip=("planners[].options",)) | {"planners[].options"} == \
        schema_keys(EXPERIMENT)


def test_the_planner_options_in_the_schema_are_the_options_dataclasses_fields():
    import dataclasses

    from ptm_drake.planners import PLANNERS

    planner = json_schema("experiment")["properties"]["planners"]["items"]["anyOf"][1]
    cases = {c["if"]["properties"]["name"]["const"]: c["then"]["properties"]["options"]["anyOf"][0]["properties"]
             for c in planner["allOf"]}
    assert set(cases) == set(PLANNERS)
    for name, cls in PLANNERS.items():
        assert set(cases[name]) == {f.name for f in dataclasses.fields(cls.default_options())}, name


def _key_paths(tree, prefix: str = "") -> set[str]:
    """The key paths a document uses, in the definition's spelling (``obstacles[].radius``)."""
    out: set[str] = set()
    if isinstance(tree, dict):
        for k, v in tree.items():
            path = f"{prefix}.{k}" if prefix else k
            out.add(path)
            out |= _key_paths(v, path)
    elif isinstance(tree, list):
        for v in tree:
            if isinstance(v, (dict, list)):
                out |= _key_paths(v, prefix + "[]")
    return out


def _mappings(tree, path=(), key=""):
    """(path, key) of every mapping in a document."""
    if isinstance(tree, dict):
        yield path, key
        for k, v in tree.items():
            yield from _mappings(v, path + (k,), f"{key}.{k}" if key else k)
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _mappings(v, path + (i,), f"{key}[{i}]")


FULL_SCENARIOS = [
    {"name": "full", "description": "every key", "dim": 2, "bounds": [[0, 20], [0, 20]], "start": [1, 1],
     "goal": [19, 19], "goal_tolerance": 0.4, "safe_distance": 0.2,
     "obstacles": [{"type": "circle", "center": [5, 5], "radius": 1}, {"type": "box", "min": [8, 8], "max": [9, 9]}],
     "dynamic_obstacles": [
         {"type": "sphere", "center": [12, 5], "radius": 1, "velocity": [0.5, 0]},
         {"type": "circle", "radius": 1, "waypoints": [[3, 15], [6, 15]], "speed": 1},
         {"type": "box", "min": [14, 14], "max": [15, 15], "velocity": [0, 0.1]},
         {"type": "box", "min": [0, 0], "max": [1, 1], "waypoints": [[16, 3], [16, 6]], "speed": 0.5}],
     "sensors": [{"position": [10, 10], "radius": 5}]},
    {"dim": 3, "bounds": [[0, 10], [0, 10], [0, 5]], "start": [1, 1, 1], "goal": [9, 9, 4],
     "sensors": {"count": 4, "radius": 3, "resolution": 0.5}},
]


def test_documents_with_every_key_pass_both_and_an_unknown_key_anywhere_fails_both(validator):
    used = set()
    for data in FULL_SCENARIOS:
        assert validator["scenario"].is_valid(data), list(validator["scenario"].iter_errors(data))[:2]
        parse_scenario(data, "full.yaml")
        used |= _key_paths(data)
        for path, key in _mappings(data):
            bad = copy.deepcopy(data)
            node = bad
            for k in path:
                node = node[k]
            node["bogus"] = 1
            with pytest.raises(ScenarioError) as info:
                parse_scenario(bad, "full.yaml")
            assert info.value.key == (f"{key}.bogus" if key else "bogus") and "unknown key" in info.value.reason
            assert not validator["scenario"].is_valid(bad), key
    assert used == schema_keys(SCENARIO)


def _ros_map(folder: Path) -> Path:
    img = np.full((40, 40), 254, dtype=np.uint8)
    img[[0, -1], :] = img[:, [0, -1]] = 0
    (folder / "room.pgm").write_bytes(b"P5\n40 40\n255\n" + img.tobytes())
    path = folder / "room.yaml"
    path.write_text("image: room.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return path


def test_an_experiment_with_every_key_passes_both_and_an_unknown_key_anywhere_fails_both(validator, tmp_path):
    ros = _ros_map(tmp_path)
    robot = {"scenario": "paper-2d", "name": "arm", "robot": {
        "joints": "all", "start": [3.0, 8.0, 0.0, 1.57, 1.3, 0.3, 0.0, 0.0, 0.0],
        "goal": [11.0, 16.0, 1.0, -1.57, 1.3, 0.3, 0.0, 0.0, 0.0], "base_pose": [18.0, 11.5, 1.57],
        "arm_configuration": [0, 0, 0, 0, 0, 0], "padding": 0.05, "edge_step_size": 0.05, "goal_tolerance": 0.1}}
    data = {
        "name": "full", "description": "every key", "seed": 3, "runs": 2, "mode": "anytime", "times": [0.1, 0.2],
        "termination": {"time_limit": 0.5, "max_iterations": 1000},
        "scenarios": ["paper-2d", {"scenario": str(SUITE / "maze-8x8.yaml"), "name": "maze"},
                      {"movingai": str(SUITE / "maps" / "arena.map"), "scen": str(SUITE / "maps" / "arena.map.scen"),
                       "buckets": [2], "per_bucket": 1, "safe_distance": 0.1, "goal_tolerance": 0.4},
                      {"ros_map": str(ros), "start": [0.5, 0.5], "goal": [1.5, 1.5], "safe_distance": 0.05,
                       "goal_tolerance": 0.1, "name": "room"}],
        "planners": ["rrt", {"name": "irpa", "label": "irpa-plain", "options": {"use_sensors": False}}],
    }
    full = {**data, "scenarios": data["scenarios"] + [robot]}
    assert validator["experiment"].is_valid(full), list(validator["experiment"].iter_errors(full))[:2]
    EXPERIMENT.check(full, "", Context(lambda key, reason: pytest.fail(f"{key}: {reason}")))
    dut = parse_experiment(data, source="full.yaml", base=tmp_path)  # the robot scene needs Drake: checked above
    assert [s.name for s in dut.scenes][1:] == ["maze", "arena-b2-0", "room"]
    used = _key_paths(full) - {p for p in _key_paths(full) if p.startswith("planners[].options.")}
    assert used == schema_keys(EXPERIMENT)
    for path, key in _mappings(full):
        if key.endswith(".options"):
            continue  # a planner's options: the dataclass refuses an unknown field (below)
        bad = copy.deepcopy(full)
        node = bad
        for k in path:
            node = node[k]
        node["bogus"] = 1
        with pytest.raises(ExperimentError) as info:
            parse_experiment(bad, source="full.yaml", base=tmp_path)
        assert info.value.key == (f"{key}.bogus" if key else "bogus") and "unknown key" in info.value.reason
        assert not validator["experiment"].is_valid(bad), key


# --------------------------------------------------------------------------- the docs say the same

def _doc_table(heading: str) -> list[tuple[str, str, str]]:
    """The (key, for, default) rows of the first key table after ``heading`` in the page."""
    text = DOC.read_text(encoding="utf-8")
    at = text.index(heading)
    rows = []
    for line in text[at:].splitlines()[1:]:
        if rows and not line.startswith("|"):
            break
        m = re.match(r"\| `([^`]+)` \| ([^|]*) \| ([^|]*) \|", line)
        if m:
            rows.append((m[1], m[2].strip(), m[3].strip().strip("`")))
    return rows


@pytest.mark.parametrize("name, heading", [("scenario", "### Every key"), ("experiment", "## Experiment file (YAML)")])
def test_the_docs_list_every_key_with_the_definitions_default(name, heading):
    rows = _doc_table(heading)
    assert rows == key_table(FORMATS[name])
    schema = json_schema(name)
    assert _schema_properties(schema, schema, skip=("planners[].options",)) <= {key for key, _, _ in rows}


def test_the_defaults_in_the_docs_example_are_the_loaders():
    """The example's "optional, default X" comments, and the defaults a minimal file gets."""
    text = DOC.read_text(encoding="utf-8")
    example = text[text.index("```yaml"):text.index("```", text.index("```yaml") + 3)]
    stated = dict(re.findall(r"^(\w+):.*#.*default ([\w.]+)", example, flags=re.M))
    assert stated.keys() == {"goal_tolerance", "safe_distance", "obstacles"}
    dut = parse_scenario({"dim": 2, "bounds": [[0, 10], [0, 10]], "start": [1, 1], "goal": [9, 9]}, "min.yaml")
    for key, value in stated.items():
        if value == "none":
            assert SCENARIO.keys[key].default_doc == "none" and getattr(dut, key) == []
        else:
            assert float(value) == SCENARIO.keys[key].default == getattr(dut, key)
    assert dut.name == "min" and dut.description == SCENARIO.keys["description"].default
    assert dut.obstacles == [] and dut.dynamic_obstacles == [] and dut.sensors is None
    exp = parse_experiment({k: v for k, v in EXP.items()}, source="x.yaml", base=SUITE)
    assert exp.mode == EXPERIMENT.keys["mode"].default and exp.description == EXPERIMENT.keys["description"].default
    assert exp.planners[0].label == "irpa"


def test_the_robot_entrys_defaults_are_make_scenario_drake_problems():
    """Read from systems/scene.py's source (importing it loads pydrake)."""
    tree = ast.parse((ROOT / "systems" / "scene.py").read_text(encoding="utf-8"))
    fn = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == "make_scenario_drake_problem")
    defaults = {a.arg: ast.literal_eval(d) for a, d in zip(fn.args.kwonlyargs, fn.args.kw_defaults) if d is not None}
    for name, key in ROBOT_SCENE.keys.items():
        assert name in defaults or name in {a.arg for a in fn.args.kwonlyargs}, name
        if key.default is not None:
            assert defaults[name] == key.default, name
        elif name in defaults:
            assert defaults[name] is None, name  # "the scenario's ...", "folded": chosen inside


def test_the_schema_accepts_every_mutated_scenario_the_loader_accepts(validator):
    """The fuzzer's mutated trees (ptm_drake.bench.fuzz): the loader accepting a tree the schema
    refuses would be a key or range the two do not share. The loader may refuse more (geometry)."""
    from ptm_drake.bench.fuzz import Mutator

    mutator = Mutator(seed=7, max_list=50)
    accepted = refused = 0
    for i in range(400):
        case = mutator.case(i)
        if case.tree is None:
            continue  # a raw-bytes case: the YAML reader's, not the format's
        try:
            parse_scenario(case.tree, "fuzz.yaml")
        except ScenarioError:
            refused += 1
            continue
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            pytest.fail(f"case {i} ({case.label[:100]}): {type(exc).__name__}: {exc}")
        accepted += 1
        errors = [e.message[:100] for e in validator["scenario"].iter_errors(case.tree)]
        assert not errors, f"case {i} ({case.label[:100]}): the loader accepts it, the schema says {errors[:2]}"
    assert accepted > 20 and refused > 20, (accepted, refused)
