"""The CDR codec of the 1 kHz path, where the nodes import it: it lives in :mod:`rfsea_ros.cdr`.

It needs no ROS (struct only), and the bag tools, which must not load the ROS side, read and
write the same bytes with it.
"""

from __future__ import annotations

from ..cdr import (
    JointStateDecoder,
    JointStateEncoder,
    WrenchStampedEncoder,
    decode_float64,
    decode_joint_state,
    decode_wrench_stamped,
    encode_float64,
)

__all__ = [
    "JointStateDecoder",
    "JointStateEncoder",
    "WrenchStampedEncoder",
    "decode_float64",
    "decode_joint_state",
    "decode_wrench_stamped",
    "encode_float64",
]
