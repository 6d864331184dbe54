"""Parameters: Table 1 defaults, validation, and the ROS 2 parameter-file reader."""

from __future__ import annotations

import dataclasses
import math
import textwrap
from pathlib import Path

import pytest

from rfsea_core import ActuatorParams, ParameterError, RfseaError, load_params
from rfsea_core.params import DEFAULT_TORQUE_CONSTANT, PARAMETER_DOCS
from test.core.core_support import ENCODER_QUANTA, TABLE_1

REPO = Path(__file__).resolve().parents[2]
FIELDS = [f.name for f in dataclasses.fields(ActuatorParams)]
STRICTLY_POSITIVE = [
    "motor_inertia",
    "load_mass",
    "spring_stiffness",
    "transmission_ratio",
    "torque_constant",
]
NON_NEGATIVE = [name for name in FIELDS if name not in STRICTLY_POSITIVE]


def write_parameter_file(tmp_path: Path, text: str, name: str = "rfsea.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


# -- defaults ------------------------------------------------------------------


def test_defaults_are_table_1_and_the_sec_4_3_quanta():
    p = ActuatorParams()
    for name, value in {**TABLE_1, **ENCODER_QUANTA}.items():
        assert getattr(p, name) == value, name
    assert p.torque_constant == DEFAULT_TORQUE_CONSTANT == 13.6e-3


def test_transmission_ratio_follows_from_belt_and_lead():
    # 2.5:1 belt, 2 mm lead: 2 pi rad of screw per 2 mm, times 2.5 at the motor.
    assert ActuatorParams().transmission_ratio == pytest.approx(2 * math.pi * 2.5 / 0.002, rel=1e-4)


def test_every_field_is_documented():
    assert set(PARAMETER_DOCS) == set(FIELDS)
    assert set(STRICTLY_POSITIVE) | set(NON_NEGATIVE) == set(FIELDS)


def test_params_are_frozen():
    p = ActuatorParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.load_mass = 1.0  # type: ignore[misc]


def test_integers_are_stored_as_floats():
    p = ActuatorParams(load_mass=27, spring_stiffness=141350)
    assert type(p.load_mass) is float and type(p.spring_stiffness) is float
    assert p == ActuatorParams()


# -- validation ----------------------------------------------------------------


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("value", ["27", None, [1.0], True, False])
def test_non_numbers_are_refused_by_name(name, value):
    with pytest.raises(ParameterError, match=f"parameter '{name}' must be a number"):
        ActuatorParams(**{name: value})


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_refused_by_name(name, value):
    with pytest.raises(ParameterError, match=f"parameter '{name}' must be finite"):
        ActuatorParams(**{name: value})


@pytest.mark.parametrize("name", FIELDS)
def test_negative_values_are_refused_by_name(name):
    expected = ">" if name in STRICTLY_POSITIVE else ">="
    with pytest.raises(ParameterError, match=f"parameter '{name}' must be {expected} 0"):
        ActuatorParams(**{name: -1.0})


@pytest.mark.parametrize("name", STRICTLY_POSITIVE)
def test_zero_is_refused_for_strictly_positive_parameters(name):
    with pytest.raises(ParameterError, match=f"parameter '{name}' must be > 0"):
        ActuatorParams(**{name: 0.0})


@pytest.mark.parametrize("name", NON_NEGATIVE)
def test_zero_is_accepted_for_non_negative_parameters(name):
    assert getattr(ActuatorParams(**{name: 0.0}), name) == 0.0


def test_messages_carry_the_unit_and_errors_are_rfsea_errors():
    with pytest.raises(RfseaError, match=r"'spring_stiffness' must be > 0 \(Ks, .*N/m\)"):
        ActuatorParams(spring_stiffness=0.0)
    assert issubclass(ParameterError, ValueError)


def test_replace_validates_and_refuses_unknown_names():
    p = ActuatorParams()
    assert p.replace(load_mass=30.0).load_mass == 30.0
    assert p.load_mass == 27.0
    with pytest.raises(ParameterError, match="parameter 'load_mass' must be > 0"):
        p.replace(load_mass=-3.0)
    with pytest.raises(ParameterError, match="unknown parameter.*load_mas"):
        p.replace(load_mas=30.0)


def test_as_fsea_zeroes_only_the_spring_part():
    p = ActuatorParams(load_mass=20.0)
    fsea = p.as_fsea()
    assert fsea.spring_mass == 0.0 and fsea.spring_damping == 0.0
    for name in FIELDS:
        if name not in ("spring_mass", "spring_damping"):
            assert getattr(fsea, name) == getattr(p, name), name


# -- parameter files -----------------------------------------------------------


def test_none_gives_table_1_for_both_axes():
    assert load_params(None) == ActuatorParams()
    assert load_params(None, axis="y") == ActuatorParams()


@pytest.mark.parametrize("axis", ["x", "y"])
def test_shipped_config_is_table_1(axis):
    assert load_params(REPO / "config" / "rfsea.yaml", axis=axis) == ActuatorParams()


def test_wildcard_section_gives_the_axis_block(tmp_path):
    path = write_parameter_file(
        tmp_path,
        """\
        /**:
          ros__parameters:
            x: {load_mass: 30.0, spring_stiffness: 100000}
            y: {load_damping: 150.0}
        """,
    )
    x = load_params(path, axis="x")
    assert x == ActuatorParams(load_mass=30.0, spring_stiffness=100000.0)
    assert load_params(str(path), axis="y") == ActuatorParams(load_damping=150.0)


@pytest.mark.parametrize("node_first", [False, True])
def test_node_section_overrides_the_wildcard_whatever_the_order(tmp_path, node_first):
    # rclcpp applies "/**" before the node's own section (resolve_parameter_overrides.cpp).
    wildcard = """\
        /**:
          ros__parameters:
            x: {load_mass: 30.0, load_damping: 150.0}
        """
    node = """\
        /stage/force_estimator:
          ros__parameters:
            observer: kalman
            x: {load_mass: 25.0}
        """
    text = (
        textwrap.dedent(node) + textwrap.dedent(wildcard)
        if node_first
        else textwrap.dedent(wildcard) + textwrap.dedent(node)
    )
    p = load_params(write_parameter_file(tmp_path, text), axis="x")
    assert p.load_mass == 25.0  # the node's value wins
    assert p.load_damping == 150.0  # the wildcard's other keys are kept (nested merge)
    assert p.spring_mass == TABLE_1["spring_mass"]


def test_nested_namespace_layout_is_read(tmp_path):
    # A layout rcl_yaml_param_parser accepts: "<namespace>: <node>: ros__parameters:".
    path = write_parameter_file(
        tmp_path,
        """\
        /stage:
          force_estimator:
            ros__parameters:
              x: {load_mass: 25.0}
        """,
    )
    assert load_params(path, axis="x").load_mass == 25.0


def test_dotted_names_read_as_the_nested_block(tmp_path):
    # rcl reads "x.load_mass: 30" under ros__parameters as the parameter x.load_mass, the
    # same as "x: {load_mass: 30}"; the offline reader must take both spellings alike.
    dotted = write_parameter_file(
        tmp_path,
        name="dotted.yaml",
        text="""\
        /**:
          ros__parameters:
            x.load_mass: 30.0
            x.spring_stiffness: 120000.0
            x:
              load_damping: 150.0
        """,
    )
    nested = write_parameter_file(
        tmp_path,
        name="nested.yaml",
        text="""\
        /**:
          ros__parameters:
            x: {load_mass: 30.0, spring_stiffness: 120000.0, load_damping: 150.0}
        """,
    )
    assert load_params(dotted, axis="x") == load_params(nested, axis="x")
    assert load_params(dotted, axis="x").load_mass == 30.0


def test_ros_parameters_at_the_top_is_explained(tmp_path):
    path = write_parameter_file(tmp_path, "ros__parameters:\n  x: {load_mass: 27.0}\n")
    with pytest.raises(ParameterError, match="must be under '/\\*\\*:' or a node name"):
        load_params(path)


def test_exponent_without_decimal_point_is_a_number(tmp_path):
    # rcl reads values with strtod, so "64e-7" is a double for --params-file; the
    # offline reader must agree (CONTRACT: one file serves both).
    path = write_parameter_file(
        tmp_path,
        """\
        /**:
          ros__parameters:
            x: {motor_inertia: 64e-7, motor_angle_quantum: 3e-4}
        """,
    )
    p = load_params(path, axis="x")
    assert p.motor_inertia == pytest.approx(6.4e-6, rel=1e-15)
    assert p.motor_angle_quantum == pytest.approx(3e-4, rel=1e-15)


def test_missing_file_is_named(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ParameterError, match="parameter file not found: .*nope.yaml"):
        load_params(missing)


def test_unreadable_path_is_named(tmp_path):
    with pytest.raises(ParameterError, match="parameter file .* is a directory"):
        load_params(tmp_path)
    binary = tmp_path / "params.bin"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(ParameterError, match="is not a text file"):
        load_params(binary)


def test_invalid_yaml_is_refused(tmp_path):
    path = write_parameter_file(tmp_path, "/**:\n  ros__parameters:\n    x: {load_mass: [27\n")
    with pytest.raises(ParameterError, match="is not valid YAML"):
        load_params(path)


@pytest.mark.parametrize("text", ["", "- 1\n- 2\n", "just a string\n"])
def test_non_mapping_document_is_refused(tmp_path, text):
    with pytest.raises(ParameterError, match="expected '<node>: ros__parameters"):
        load_params(write_parameter_file(tmp_path, text))


def test_section_without_ros_parameters_is_refused(tmp_path):
    path = write_parameter_file(tmp_path, "/**:\n  x: {load_mass: 27.0}\n")
    with pytest.raises(ParameterError, match="section '/\\*\\*' has no 'ros__parameters'"):
        load_params(path)


def test_missing_axis_is_named(tmp_path):
    path = write_parameter_file(tmp_path, "/**:\n  ros__parameters:\n    x: {load_mass: 27.0}\n")
    with pytest.raises(ParameterError, match="no parameters for axis 'y'"):
        load_params(path, axis="y")


def test_empty_ros_parameters_has_no_axis(tmp_path):
    path = write_parameter_file(tmp_path, "/**:\n  ros__parameters:\n")
    with pytest.raises(ParameterError, match="no parameters for axis 'x'"):
        load_params(path)


def test_unknown_key_is_refused_not_defaulted(tmp_path):
    path = write_parameter_file(tmp_path, "/**:\n  ros__parameters:\n    x: {load_mas: 30.0}\n")
    with pytest.raises(
        ParameterError, match=r"rfsea.yaml, axis 'x': unknown parameter\(s\) load_mas"
    ):
        load_params(path)


def test_axis_block_must_be_a_mapping(tmp_path):
    path = write_parameter_file(tmp_path, "/**:\n  ros__parameters:\n    x: 27.0\n")
    with pytest.raises(ParameterError, match="expected a mapping of parameters, got float"):
        load_params(path)


@pytest.mark.parametrize(
    "value, message",
    [
        ("-27.0", "parameter 'load_mass' must be > 0"),
        ("true", "parameter 'load_mass' must be a number"),
        ("'27.0'", "parameter 'load_mass' must be a number"),
        (".nan", "parameter 'load_mass' must be finite"),
        (".inf", "parameter 'load_mass' must be finite"),
    ],
)
def test_bad_values_in_a_file_name_the_parameter(tmp_path, value, message):
    path = write_parameter_file(
        tmp_path, f"/**:\n  ros__parameters:\n    x: {{load_mass: {value}}}\n"
    )
    with pytest.raises(ParameterError, match=message):
        load_params(path)


@pytest.mark.parametrize("axis", ["z", "X", "", None])
def test_bad_axis_name_is_refused(axis):
    with pytest.raises(ParameterError, match="axis must be one of"):
        load_params(REPO / "config" / "rfsea.yaml", axis=axis)
    with pytest.raises(ParameterError, match="axis must be one of"):
        load_params(None, axis=axis)
