"""Node parameters: declared with a description and unit, validated by building core objects.

Parameters follow one pattern: declared up front with a descriptor (text and
unit); run-time changes go through :class:`ValidatedParameters`, which builds
the core objects from the candidate values first and refuses the change with
the core's reason if that fails, so a node never runs on invalid settings.
Numbers go through :mod:`rfsea_core.validation` like every other setting.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Sequence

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
    blocks = [("", PARAMETER_DOCS, ActuatorParams(), read_only)]
    if encoder:
        blocks.append(("encoder.", ENCODER_DOCS, EncoderGeometry(), True))
    if limits:
        blocks.append(("limits.", LIMIT_DOCS, DriveLimits(), True))
    for prefix, docs, defaults, fixed in blocks:
        for name, text in docs.items():
            declare(
                node,
                f"{axis}.{prefix}{name}",
                getattr(defaults, name),
                f"axis {axis}: {text}",
                read_only=fixed,
            )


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
