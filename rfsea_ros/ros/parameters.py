"""Node parameters: declared with a description and unit, validated by building core objects.

Parameters follow one pattern: declared up front with a descriptor (text and
unit); run-time changes go through :class:`ValidatedParameters`, which builds
the core objects from the candidate values first and refuses the change with
the core's reason if that fails, so a node never runs on invalid settings.
Numbers go through :mod:`rfsea_core.validation` like every other setting.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Iterable, Mapping, NamedTuple, Sequence

from rfsea_core.command_guard import LIMIT_DOCS, DriveLimits
from rfsea_core.encoders import ENCODER_DOCS, EncoderGeometry
from rfsea_core.errors import ParameterError, RfseaError
from rfsea_core.params import PARAMETER_DOCS, ActuatorParams, params_from_mapping
from rfsea_core.validation import finite_number


def _descriptor(text: str, *, read_only: bool = False, dynamic_typing: bool = False) -> Any:
    from rcl_interfaces.msg import ParameterDescriptor

    return ParameterDescriptor(description=text, read_only=read_only, dynamic_typing=dynamic_typing)


def declare(
    node: Any,
    name: str,
    default: Any,
    text: str,
    *,
    read_only: bool = False,
    dynamic_typing: bool = False,
) -> None:
    """Declare a parameter with its description.

    Numbers are declared with dynamic typing, so that ``-p rate_hz:=1000``
    (an integer to YAML) is accepted for a double; the node's own validation
    then checks the value (:func:`number`).
    """
    dynamic = dynamic_typing or isinstance(default, float)
    node.declare_parameter(
        name, default, _descriptor(text, read_only=read_only, dynamic_typing=dynamic)
    )


class Setting(NamedTuple):
    """One node parameter: its name, default, description (with the unit) and constraints.

    Every node lists its parameters as a tuple of these; the same tuple
    declares them (:func:`declare_settings`) and prints ``--help``
    (:func:`help_rows`), so the two cannot disagree.
    """

    name: str
    default: Any
    text: str
    read_only: bool = True
    dynamic_typing: bool = False
    choices: tuple[str, ...] = ()
    note: str = ""  # added to the error for a value outside the choices


def declare_settings(
    node: Any, settings: Iterable[Setting], *, defaults: Mapping[str, Any] | None = None
) -> None:
    """Declare every setting (``defaults`` overriding some defaults); check the choices.

    A value outside a setting's ``choices`` is a ParameterError naming the
    parameter, raised here, when the node starts, not later at configure time.
    """
    for setting in settings:
        default = (defaults or {}).get(setting.name, setting.default)
        declare(
            node,
            setting.name,
            default,
            setting.text,
            read_only=setting.read_only,
            dynamic_typing=setting.dynamic_typing,
        )
        if setting.choices:
            value = node.get_parameter(setting.name).value
            choice(value, setting.name, setting.choices, note=setting.note)


def choice(value: Any, name: str, choices: Sequence[str], *, note: str = "") -> str:
    """``value`` if it is one of ``choices``, else ParameterError naming the parameter."""
    if value not in choices:
        raise ParameterError(
            f"parameter '{name}' must be one of {', '.join(choices)}, got {value!r}"
            + (f" ({note})" if note else "")
        )
    return str(value)


def help_rows(settings: Iterable[Setting]) -> list[tuple[str, str]]:
    """``--help`` lines of settings: the name, then the description and the default."""
    return [(s.name, f"{s.text} (default {_shown(s.default)})") for s in settings]


def axis_help_rows(*, encoder: bool = False, limits: bool = False) -> list[tuple[str, str]]:
    """``--help`` lines of the per-axis blocks a node declares (``<axis>.<name>``)."""
    return [
        (f"<axis>.{prefix}{name}", f"{text} (default {_shown(getattr(defaults, name))})")
        for prefix, docs, defaults in _axis_blocks(encoder, limits)
        for name, text in docs.items()
    ]


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(str(v) for v in value if v != "") + "]"
    if isinstance(value, str):
        return repr(value) if value else "''"
    return f"{value:g}" if isinstance(value, float) else str(value)


def number(value: Any, name: str, *, minimum: float | None = None, positive: bool = False) -> float:
    """A finite float from a parameter value, or ParameterError naming the parameter."""
    return finite_number(value, name, minimum=minimum, positive=positive)


def axis_list(value: Any, parameter: str = "axes") -> list[str]:
    """A list of distinct axes from a parameter value (see :func:`axis_name` for YAML's ``y``)."""
    if not isinstance(value, (list, tuple)) or not value:
        raise ParameterError(f"parameter '{parameter}' must list x and/or y, got {value!r}")
    axes = [axis_name(v, parameter) for v in value]
    if len(set(axes)) != len(axes):
        raise ParameterError(f"parameter '{parameter}' lists an axis twice: {axes}")
    return axes


def axis_name(value: Any, parameter: str = "axis") -> str:
    """``x`` or ``y`` from a parameter value.

    YAML 1.1, which rcl and launch use to type ``-p axis:=y`` and parameter
    files, reads a bare ``y`` as the boolean true; that is taken as ``y``.
    """
    if value is True:
        return "y"
    if isinstance(value, str) and value.strip().lower() in ("x", "y"):
        return value.strip().lower()
    raise ParameterError(f"parameter '{parameter}' must be 'x' or 'y', got {value!r}")


def declare_axis_parameters(
    node: Any, axis: str, *, encoder: bool = False, limits: bool = False, read_only: bool = True
) -> None:
    """Declare ``<axis>.<name>`` for every actuator parameter (and optional sub-blocks).

    Read-only unless the node applies changes at run time (the estimator does).
    """
    for prefix, docs, defaults in _axis_blocks(encoder, limits):
        for name, text in docs.items():
            declare(
                node,
                f"{axis}.{prefix}{name}",
                getattr(defaults, name),
                f"axis {axis}: {text}",
                read_only=read_only or bool(prefix),
            )


def _axis_blocks(encoder: bool, limits: bool) -> list[tuple[str, Mapping[str, str], Any]]:
    """The per-axis parameter blocks: prefix, descriptions, defaults."""
    blocks: list[tuple[str, Mapping[str, str], Any]] = [("", PARAMETER_DOCS, ActuatorParams())]
    if encoder:
        blocks.append(("encoder.", ENCODER_DOCS, EncoderGeometry()))
    if limits:
        blocks.append(("limits.", LIMIT_DOCS, DriveLimits()))
    return blocks


#: Parameters rclpy itself may be given (``use_sim_time``, QoS overrides, ...).
ROS_OWN = ("use_sim_time", "start_type_description_service", "qos_overrides.")

#: Parameters that were renamed: an old name gets the new one in its error.
RENAMED = {"estimator": "observer"}


def reject_unknown_overrides(node: Any, known: Iterable[str]) -> None:
    """ParameterError if ``-p`` or ``--params-file`` set a parameter no rfsea_ros node has.

    ``known`` is every parameter name of the package's nodes: a parameter
    file shared by all nodes (``/**:``) holds blocks for several of them, so
    only a name none of them has is a mistake (a typo such as
    ``x.spring_stifness``, which would otherwise run on the default).
    """
    known = set(known)
    given = getattr(node, "_parameter_overrides", {})  # what rcl parsed for this node
    for name in sorted(given):
        if name in known or name.startswith(ROS_OWN):
            continue
        if name in RENAMED:
            hint = f"; it is now '{RENAMED[name]}'"
        else:
            close = difflib.get_close_matches(name, known, n=1, cutoff=0.75)
            hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ParameterError(
            f"unknown parameter '{name}' (from -p or a parameter file) for node "
            f"'{node.get_name()}'{hint} (--help lists the parameters)"
        )


def axis_parameter_names(axis: str, *, encoder: bool = True, limits: bool = True) -> list[str]:
    """Every ``<axis>.<name>`` parameter of the per-axis blocks."""
    return [
        f"{axis}.{prefix}{name}"
        for prefix, docs, _ in _axis_blocks(encoder, limits)
        for name in docs
    ]


def current_values(node: Any) -> dict[str, Any]:
    """Every declared parameter's value by name."""
    return {name: param.value for name, param in node.get_parameters_by_prefix("").items()}


def axis_params(values: Mapping[str, Any], axis: str) -> ActuatorParams:
    """ActuatorParams of one axis from flat parameter values (``x.load_mass`` ...)."""
    prefix = f"{axis}."
    block = {
        k[len(prefix) :]: v
        for k, v in values.items()
        if k.startswith(prefix) and k[len(prefix) :] in PARAMETER_DOCS
    }
    return params_from_mapping(block, where=f"axis '{axis}'")


def _block(values: Mapping[str, Any], prefix: str, cls: type) -> Any:
    fields = {f.name for f in dataclasses.fields(cls)}
    return cls(
        **{
            k[len(prefix) :]: v
            for k, v in values.items()
            if k.startswith(prefix) and k[len(prefix) :] in fields
        }
    )


def encoder_geometry(values: Mapping[str, Any], axis: str) -> EncoderGeometry:
    """EncoderGeometry of one axis from flat parameter values (``x.encoder.<name>`` ...)."""
    return _block(values, f"{axis}.encoder.", EncoderGeometry)


def drive_limits(values: Mapping[str, Any], axis: str) -> DriveLimits:
    """DriveLimits of one axis from flat parameter values (``x.limits.<name>`` ...)."""
    return _block(values, f"{axis}.limits.", DriveLimits)


class ValidatedParameters:
    """Mixin: run-time parameter changes are validated by building the node's settings.

    A node defines ``build_settings(values) -> settings`` (raising
    :class:`RfseaError` on bad values) and ``apply_settings(settings)``.  A
    change that does not build is refused with the reason.
    """

    def enable_parameter_validation(self) -> None:
        """From now on, validate run-time parameter changes and apply those that build."""
        self._pending_settings = None
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

    def _validate_parameters(self, parameters: Sequence[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        values = current_values(self)
        values.update({p.name: p.value for p in parameters})
        try:
            self._pending_settings = self.build_settings(values)
        except RfseaError as err:
            self._pending_settings = None
            return SetParametersResult(successful=False, reason=str(err))
        except (TypeError, ValueError) as err:
            self._pending_settings = None
            return SetParametersResult(successful=False, reason=f"invalid value: {err}")
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: Sequence[Any]) -> None:
        if self._pending_settings is not None:
            settings, self._pending_settings = self._pending_settings, None
            self.apply_settings(settings)
