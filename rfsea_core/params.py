"""Physical parameters of one RFSEA axis, validated and frozen.

The defaults are Table 1 of the thesis ("Estimated parameters"), the encoder
quanta of its Sec. 4.3 simulation and a motor torque constant (which the thesis
does not give, see :data:`DEFAULT_TORQUE_CONSTANT`).

Parameters are read from the same ROS 2 parameter file the nodes use::

    /**:
      ros__parameters:
        x:
          load_mass: 27.0
          ...

so ``load_params("config/rfsea.yaml", axis="x")`` and
``ros2 run rfsea_ros force_estimator --ros-args --params-file config/rfsea.yaml``
agree on every number.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from .errors import ParameterError
from .validation import finite_number

if TYPE_CHECKING:
    from yaml import SafeLoader

AXES = ("x", "y")

#: Motor torque constant [N m/A] used when none is configured.  The thesis names
#: the motor (maxon EC-4pole, 200 W) but not its winding.  13.6 mN m/A is the
#: order of the 24 V windings of that motor family in the maxon catalogue; it is
#: a placeholder to be replaced by the data-sheet value of the motor actually
#: fitted (parameter ``torque_constant``).
DEFAULT_TORQUE_CONSTANT = 13.6e-3


@dataclass(frozen=True)
class ActuatorParams:
    """One RFSEA axis.  All values in SI units; thesis symbols in brackets.

    Attributes
    ----------
    motor_inertia : float
        Rotor + pulley inertia [Jm], kg m^2.
    motor_damping : float
        Motor viscous damping [Bm], N m s/rad.
    load_mass : float
        Load (carriage) mass [Ml], kg.
    load_damping : float
        Load viscous damping to ground [Bl], N s/m.
    spring_mass : float
        Mass of the spring part (motor housing on the spring) [Ms], kg.
    spring_damping : float
        Damping of the spring part to ground [Bs], N s/m.
    spring_stiffness : float
        Total spring stiffness [Ks], N/m.
    transmission_ratio : float
        Motor angle per metre of load travel relative to the housing [Nm], rad/m
        (2.5:1 belt and 2 mm lead: 2*pi*2.5/0.002 = 7854 rad/m).
    torque_constant : float
        Motor torque per ampere [Kt], N m/A.
    motor_angle_quantum : float
        Motor encoder resolution, rad per count.
    spring_deformation_quantum : float
        Spring encoder resolution, m per count.
    motor_coulomb_friction : float
        Coulomb friction torque at the motor (bearings, belt, ball screw), N m;
        0 when unknown.  The observers apply it as a known input opposite to
        the estimated motor velocity.
    load_coulomb_friction : float
        Coulomb friction force at the load (its guides), N; 0 when unknown.
        Without it the load's friction is indistinguishable from an external
        force.
    """

    motor_inertia: float = 0.64e-5
    motor_damping: float = 0.6e-4
    load_mass: float = 27.0
    load_damping: float = 200.0
    spring_mass: float = 10.0
    spring_damping: float = 100.0
    spring_stiffness: float = 141_350.0
    transmission_ratio: float = 7854.0
    torque_constant: float = DEFAULT_TORQUE_CONSTANT
    motor_angle_quantum: float = 3.141592654e-4
    spring_deformation_quantum: float = 9.970875121e-6
    motor_coulomb_friction: float = 0.0
    load_coulomb_friction: float = 0.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            name = field.name
            value = finite_number(
                getattr(self, name),
                name,
                positive=name in _STRICTLY_POSITIVE,
                minimum=0.0 if name in _NON_NEGATIVE else None,
                what=PARAMETER_DOCS[name],
            )
            object.__setattr__(self, name, value)

    def replace(self, **changes: float) -> "ActuatorParams":
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - set(PARAMETER_DOCS)
        if unknown:
            raise ParameterError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    def as_fsea(self) -> "ActuatorParams":
        """The force-sensing SEA counterpart: the spring part massless and undamped.

        Sec. 3.2.1: the FSEA model equals the RFSEA one with Ms = Bs = 0.
        """
        return dataclasses.replace(self, spring_mass=0.0, spring_damping=0.0)


#: Description and unit of every parameter, used by the ROS nodes' parameter
#: descriptors and by error messages.
PARAMETER_DOCS: dict[str, str] = {
    "motor_inertia": "Jm, motor rotor inertia, kg m^2",
    "motor_damping": "Bm, motor viscous damping, N m s/rad",
    "load_mass": "Ml, load mass, kg",
    "load_damping": "Bl, load viscous damping, N s/m",
    "spring_mass": "Ms, spring-part mass, kg",
    "spring_damping": "Bs, spring-part damping, N s/m",
    "spring_stiffness": "Ks, total spring stiffness, N/m",
    "transmission_ratio": "Nm, motor angle per load travel, rad/m",
    "torque_constant": "Kt, motor torque constant, N m/A",
    "motor_angle_quantum": "motor encoder resolution, rad/count",
    "spring_deformation_quantum": "spring encoder resolution, m/count",
    "motor_coulomb_friction": "Coulomb friction at the motor, N m (0: unknown)",
    "load_coulomb_friction": "Coulomb friction at the load, N (0: unknown)",
}

_STRICTLY_POSITIVE = (
    "motor_inertia",
    "load_mass",
    "spring_stiffness",
    "transmission_ratio",
    "torque_constant",
)
_NON_NEGATIVE = (
    "motor_damping",
    "load_damping",
    "spring_mass",
    "spring_damping",
    "motor_angle_quantum",
    "spring_deformation_quantum",
    "motor_coulomb_friction",
    "load_coulomb_friction",
)


#: Sub-blocks an axis block may hold besides the actuator parameters, read by
#: their own loaders (encoder geometry and drive limits, used by the driver
#: and the simulated plant).
AXIS_SUB_BLOCKS = ("encoder", "limits")


def params_from_mapping(values: Mapping[str, Any], *, where: str = "parameters") -> ActuatorParams:
    """Build :class:`ActuatorParams` from a mapping, defaults for missing keys.

    Unknown keys are refused (a typo must not silently fall back to a
    default); the sub-blocks of :data:`AXIS_SUB_BLOCKS` are skipped.
    """
    if not isinstance(values, Mapping):
        raise ParameterError(
            f"{where}: expected a mapping of parameters, got {type(values).__name__}"
        )
    values = {k: v for k, v in values.items() if k not in AXIS_SUB_BLOCKS}
    unknown = sorted(set(values) - set(PARAMETER_DOCS))
    if unknown:
        raise ParameterError(
            f"{where}: unknown parameter(s) {', '.join(unknown)}; "
            f"known: {', '.join(PARAMETER_DOCS)}"
        )
    return ActuatorParams(**dict(values))


def read_parameter_file(path: str | Path) -> dict[str, Any]:
    """Read a ROS 2 parameter file and merge its ``ros__parameters`` sections.

    Sections may be nested under namespaces (``/stage: force_estimator:
    ros__parameters:``) as rcl allows.  Wildcard sections (names with ``*``,
    e.g. ``/**``) are applied first, the others after them in file order, so
    a node section overrides the wildcard as ROS does.  Nested mappings are
    kept nested (``x: {load_mass: 27}``).  Scalars are typed as rcl types
    them: a value that reads as a number is one (``64e-7`` included).
    """
    import yaml  # local: only file-reading users pay for it

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterError(f"parameter file not found: {path}") from None
    except IsADirectoryError:
        raise ParameterError(f"parameter file {path} is a directory") from None
    except UnicodeDecodeError:
        raise ParameterError(
            f"parameter file {path} is not a text file (a ROS 2 parameter file is YAML)"
        ) from None
    except OSError as err:
        raise ParameterError(f"cannot read parameter file {path}: {err.strerror}") from err
    try:
        document = yaml.load(text, Loader=_rcl_like_loader())
    except yaml.YAMLError as err:
        where = getattr(err, "problem_mark", None)
        at = f" (line {where.line + 1}, column {where.column + 1})" if where is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ParameterError(f"{path} is not valid YAML{at}: {problem}") from err
    if not isinstance(document, dict):
        raise ParameterError(f"{path}: expected '<node>: ros__parameters: ...' sections")
    sections: list[tuple[str, Mapping[str, Any]]] = []
    _collect_sections(document, "", sections, path)
    merged: dict[str, Any] = {}
    for _, body in sorted(sections, key=lambda item: "*" not in item[0]):
        _merge(merged, body)
    return merged


def _collect_sections(
    node: Mapping[str, Any], prefix: str, out: list[tuple[str, Mapping[str, Any]]], path: Path
) -> None:
    """Append (name, parameters) of every ``ros__parameters`` section under ``node``."""
    for name, body in node.items():
        full = f"{prefix}/{str(name).strip('/')}" if prefix else str(name)
        if name == "ros__parameters":
            raise ParameterError(
                f"{path}: 'ros__parameters:' must be under '/**:' or a node name "
                "(ROS 2 parameter-file layout)"
            )
        if isinstance(body, Mapping) and "ros__parameters" in body:
            out.append((full, body["ros__parameters"] or {}))
        elif (
            isinstance(body, Mapping)
            and body
            and all(isinstance(v, Mapping) for v in body.values())
            and _has_section(body)
        ):
            _collect_sections(body, full, out, path)  # a namespace holding node sections
        else:
            raise ParameterError(
                f"{path}: section '{full}' has no 'ros__parameters'; the ROS 2 layout is "
                "'/**:' (or a node name), then 'ros__parameters:', then 'x:' and 'y:' blocks"
            )


def _has_section(node: Mapping[str, Any]) -> bool:
    return any(
        isinstance(v, Mapping) and ("ros__parameters" in v or _has_section(v))
        for v in node.values()
    )


@functools.cache
def _rcl_like_loader() -> type[SafeLoader]:
    """The YAML loader, built on first use (``import rfsea_core`` stays free of yaml)."""
    import re

    import yaml

    class Loader(yaml.SafeLoader):
        """SafeLoader that also reads ``1e5``-style numbers as floats, as rcl (strtod) does."""

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:\d+\.?\d*|\.\d+)[eE][-+]?\d+$"),
        list("-+0123456789."),
    )
    return Loader


def load_params(path: str | Path | None = None, axis: str = "x") -> ActuatorParams:
    """Validated parameters of one axis (``"x"`` or ``"y"``).

    Parameters
    ----------
    path : str or Path or None
        A ROS 2 parameter file (see module docstring).  ``None`` gives Table 1.
    axis : str
        Which axis block to read.

    Raises
    ------
    ParameterError
        The file is missing or malformed, the axis is absent, or a value is invalid;
        the message names the file and the parameter.
    """
    if axis not in AXES:
        raise ParameterError(f"axis must be one of {AXES}, got {axis!r}")
    if path is None:
        return ActuatorParams()
    merged = read_parameter_file(path)
    if axis not in merged:
        raise ParameterError(
            f"{path}: no parameters for axis '{axis}' (expected a '{axis}:' block)"
        )
    return params_from_mapping(merged[axis], where=f"{path}, axis '{axis}'")


def _merge(target: dict[str, Any], source: Mapping[str, Any]) -> None:
    """Merge parameters into ``target``, nested.

    ``x.load_mass: 27`` counts as ``x: {load_mass: 27}``: rcl accepts both spellings.
    """
    for raw_key, value in source.items():
        key, dot, rest = str(raw_key).partition(".")
        if dot and rest:
            value = {rest: value}
        if isinstance(value, Mapping) and isinstance(target.get(key), dict):
            _merge(target[key], value)
        elif isinstance(value, Mapping):
            target[key] = {}
            _merge(target[key], value)
        else:
            target[key] = value
