"""The parameter schemas: one per node, the one source of the defaults, validation of every kind of value."""

from __future__ import annotations

import re

import numpy as np
import pytest
import yaml
from helpers.ros import CONFIG

from dcreact_ros.nodes.schemas import node_schemas
from dcreact_ros.schema import Param, ParameterError, Schema, defaults_yaml

SCHEMAS = node_schemas()


def test_config_file_is_generated_from_the_schemas() -> None:
    """config/dcreact.yaml is exactly what the schemas generate (`dcreact info --write-config`), for all nodes."""
    assert CONFIG.read_text() == defaults_yaml(SCHEMAS)


def test_generated_config_holds_every_default() -> None:
    loaded = yaml.safe_load(defaults_yaml(SCHEMAS))
    assert list(loaded) == ["lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller", "bag_recorder"]
    for schema in SCHEMAS:
        block = loaded[schema.node_name]["ros__parameters"]
        assert list(block) == list(schema.names)
        for spec in schema:
            value = block[spec.name]
            if spec.kind == "float[]":
                np.testing.assert_array_equal(spec.validate(value), spec.validate(spec.default))
            else:
                assert spec.validate(value) == spec.validate(spec.default), spec.name
            assert type(value) is type(spec.default) or spec.kind == "float[]", spec.name


@pytest.mark.parametrize("schema", SCHEMAS, ids=lambda s: s.node_name)
def test_every_parameter_is_described_with_its_unit(schema: Schema) -> None:
    """Name, type, description; a number has its unit (or is a count: ints, and the unitless direction)."""
    schema.validate({})
    for spec in schema:
        assert spec.description, spec.name
        assert not re.search(r"\[[^\]]*\]\s*$", spec.description), f"{spec.name}: the unit belongs in Param.unit"
        if spec.kind in (float, "float[]") and spec.name != "direction":
            assert spec.unit, f"{schema.node_name}.{spec.name} has no unit"


def test_arrays_are_checked_in_length_type_and_range() -> None:
    """rclpy never range-checks arrays: the schema does."""
    spec = Param("gains", [1.0, 2.0], "gains", unit="1/s", min=0.0, exclusive_min=True, max=10.0, length=2)
    assert spec.validate([3, 4.5]).tolist() == [3.0, 4.5]
    for bad, reason in [
        ([1.0], "must have 2 values"),
        ([1.0, 0.0], r"gains\[1\]' must be > 0"),
        ([1.0, 11.0], r"gains\[1\]' must be <= 10"),
        ([1.0, float("nan")], "must be finite"),
        ([1.0, True], "array of numbers"),
        ("12", "must be an array"),
    ]:
        with pytest.raises(ParameterError, match=reason):
            spec.validate(bad)


def test_scalars_strings_and_choices() -> None:
    assert Param("x", 1.0, "x", unit="m", max=2.0).validate(2) == 2.0
    with pytest.raises(ParameterError, match="must be a number"):
        Param("x", 1.0, "x").validate("1")
    with pytest.raises(ParameterError, match="must be an integer"):
        Param("n", 1, "n").validate(1.5)
    with pytest.raises(ParameterError, match="one of"):
        Param("mode", "a", "mode", choices=("a", "b")).validate("c")
    with pytest.raises(ParameterError, match="true or false"):
        Param("flag", True, "flag").validate(1)


def test_schema_validation_names_the_parameter_and_runs_the_cross_check() -> None:
    calls = []

    def check(values, model):
        calls.append(model)
        if values["low"] > values["high"]:
            raise ParameterError("parameter 'low' must not exceed 'high'")

    schema = Schema("node", [Param("low", 0.0, "low", unit="m"), Param("high", 1.0, "high", unit="m")], check)
    assert schema.validate({"low": 0.5}) == {"low": 0.5, "high": 1.0}
    with pytest.raises(ParameterError, match="'low' must not exceed"):
        schema.validate({"low": 2.0}, model="the model")
    assert calls == [None, "the model"]
    with pytest.raises(ParameterError, match="no parameter 'nope'"):
        schema.validate({"nope": 1})
    with pytest.raises(ParameterError, match="'high' is missing"):
        schema.validate({"low": 0.0}, partial=False)
    with pytest.raises(ValueError, match="declared twice"):
        Schema("node", [Param("a", 1, "a"), Param("a", 2, "a")])


def test_controller_checks_that_need_the_model(model) -> None:
    """direction_frame must be a frame of the URDF: checked with the model, at start-up and at run time."""
    schema = next(s for s in SCHEMAS if s.node_name == "reaction_controller")
    schema.validate({"direction_frame": "no_such_frame"})  # without the model nothing can tell
    with pytest.raises(ParameterError, match="'no_such_frame' is not a frame of the URDF"):
        schema.validate({"direction_frame": "no_such_frame"}, model)
    assert schema.validate({"direction_frame": "lwr_link_3"}, model)["direction_frame"] == "lwr_link_3"


def test_every_node_with_a_model_declares_the_same_model_parameters() -> None:
    """urdf_path, ee_frame and base_frame: one definition each (dcreact_ros.schema), read-only, on every node that
    loads the robot model; the recorder loads none."""
    by_node = {schema.node_name: schema for schema in SCHEMAS}
    for node in ("lwr_sim", "momentum_observer", "collision_monitor", "reaction_controller"):
        for name, default in (("urdf_path", ""), ("ee_frame", "lwr_flange"), ("base_frame", "")):
            spec = by_node[node][name]
            assert spec.read_only and spec.default == default, (node, name)
        assert by_node[node]["ee_frame"] == by_node["reaction_controller"]["ee_frame"]
        assert by_node[node]["base_frame"] == by_node["reaction_controller"]["base_frame"]
    assert "ee_frame" not in by_node["bag_recorder"]
    # The description topic: on the nodes that may take the model from it; lwr_sim (the robot) loads its file.
    for node in ("momentum_observer", "collision_monitor", "reaction_controller"):
        assert by_node[node]["robot_description_topic"].default == ""
        assert by_node[node]["robot_description_topic"].read_only
    assert "robot_description_topic" not in by_node["lwr_sim"]


@pytest.mark.parametrize(
    ("values", "name", "message"),
    [
        ({"ee_frame": "tool0"}, "ee_frame", r"no frame 'tool0'; frames are \[.*'lwr_flange'"),
        ({"base_frame": "world"}, "base_frame", r"no frame 'world'; frames are \[.*'lwr_link_0'"),
        ({"base_frame": "lwr_link_2"}, "base_frame", r"not the URDF's root"),
        ({"urdf_path": "/no/such.urdf"}, "urdf_path", "not found"),
    ],
)
def test_a_bad_model_parameter_is_a_parameter_error_naming_it(values: dict, name: str, message: str) -> None:
    from dcreact_ros.ros.params import model_from_parameters

    with pytest.raises(ParameterError, match=rf"^parameter '{name}': .*{message}"):
        model_from_parameters({"urdf_path": "", "ee_frame": "lwr_flange", "base_frame": "", **values})


def test_the_model_parameters_make_the_model() -> None:
    from dcreact_ros.ros.params import model_from_parameters

    model = model_from_parameters({"urdf_path": "", "ee_frame": "lwr_link_6", "base_frame": "universe"})
    assert (model.ee_frame, model.base_frame) == ("lwr_link_6", "universe")
    assert model_from_parameters(SCHEMAS[1].defaults()).ee_frame == "lwr_flange"
