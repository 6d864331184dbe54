"""What the encoders speak: counts, and how they turn into SI through the drivetrain.

:class:`EncoderGeometry` turns raw counts into SI through the encoders'
resolution and the drivetrain (motor encoder on the motor shaft; spring
encoder on a spur gear driven by a timing belt over a pulley), and back for
the simulator.  :data:`ENCODER_DOCS` describes its fields as parameters
(``<axis>.encoder.<name>`` of the driver and the simulated plant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .params import ActuatorParams
from .validation import positive_integer, positive_number

#: Description and unit of every encoder-geometry parameter.
ENCODER_DOCS: dict[str, str] = {
    "motor_counts_per_rev": "motor encoder counts per motor revolution",
    "spring_counts_per_rev": "spring encoder counts per encoder revolution",
    "spring_gear_ratio": "spur gear ratio between spring pulley and spring encoder",
    "spring_pulley_radius": "pitch radius of the spring timing pulley, m",
}


@dataclass(frozen=True)
class EncoderGeometry:
    """Encoder resolutions and the spring encoder's drivetrain.

    Attributes
    ----------
    motor_counts_per_rev : int
        Motor encoder counts per motor revolution (quadrature), counts.
    spring_counts_per_rev : int
        Spring encoder counts per encoder revolution, counts (13 bits: 8192).
    spring_gear_ratio : float
        Spur gear between the spring pulley and the spring encoder (4:1).
    spring_pulley_radius : float
        Pitch radius of the timing pulley that turns spring travel into
        rotation, m.  0.052 m reproduces the thesis's simulation quantum
        (9.97e-6 m); its hardware text gives 5.1 mm (see README).
    """

    motor_counts_per_rev: int = 20000
    spring_counts_per_rev: int = 8192
    spring_gear_ratio: float = 4.0
    spring_pulley_radius: float = 0.052

    def __post_init__(self) -> None:
        for name in ("motor_counts_per_rev", "spring_counts_per_rev"):
            positive_integer(getattr(self, name), name)
        for name in ("spring_gear_ratio", "spring_pulley_radius"):
            positive_number(getattr(self, name), name)

    @property
    def motor_angle_per_count(self) -> float:
        """Rad per motor encoder count."""
        return 2.0 * math.pi / self.motor_counts_per_rev

    @property
    def spring_deformation_per_count(self) -> float:
        """M of spring deformation per spring encoder count."""
        return (
            2.0
            * math.pi
            * self.spring_pulley_radius
            / (self.spring_counts_per_rev * self.spring_gear_ratio)
        )

    def to_si(self, motor_counts: int, spring_counts: int) -> tuple[float, float]:
        """(theta_m rad, x_s m) from raw counts."""
        return (
            motor_counts * self.motor_angle_per_count,
            spring_counts * self.spring_deformation_per_count,
        )

    def to_counts(self, motor_angle: float, spring_deformation: float) -> tuple[int, int]:
        """Raw counts of an ideal encoder (rounded) at the given SI positions."""
        return (
            int(round(motor_angle / self.motor_angle_per_count)),
            int(round(spring_deformation / self.spring_deformation_per_count)),
        )

    def matches(self, params: ActuatorParams, rel_tol: float = 1e-6) -> bool:
        """Whether the quanta the observers assume equal this geometry's."""
        return math.isclose(
            self.motor_angle_per_count, params.motor_angle_quantum, rel_tol=rel_tol
        ) and math.isclose(
            self.spring_deformation_per_count, params.spring_deformation_quantum, rel_tol=rel_tol
        )
