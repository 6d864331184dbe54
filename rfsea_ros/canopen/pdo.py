"""PDO mappings: which objects a PDO carries, their mapping entries and how their bytes pack.

Pure: the backend writes a mapping over SDO and reads it back with these
entries, and both it and the simulated drive pack and unpack PDO data with
:class:`PdoLayout` (little endian, as CANopen sends numbers).
"""

from __future__ import annotations

import re
import struct
from typing import NamedTuple, Sequence

from rfsea_core.errors import ParameterError

#: Communication and mapping parameter indices of PDO 1 (PDO n is at + n - 1).
RPDO_COMMUNICATION = 0x1400
RPDO_MAPPING = 0x1600
TPDO_COMMUNICATION = 0x1800
TPDO_MAPPING = 0x1A00

#: Default COB-IDs of PDOs 1-4 (add the node id).
RPDO_COB_BASE = (0x200, 0x300, 0x400, 0x500)
TPDO_COB_BASE = (0x180, 0x280, 0x380, 0x480)

#: COB-ID bit 31: the PDO is not valid (disabled while its mapping is written).
PDO_INVALID = 0x8000_0000

#: Transmission type: once every SYNC.
ON_EVERY_SYNC = 1


class ObjectAddress(NamedTuple):
    """An object dictionary entry: index and subindex."""

    index: int
    subindex: int = 0

    def __str__(self) -> str:
        return f"0x{self.index:04X}:{self.subindex:02X}"


def parse_address(text: str, parameter: str) -> ObjectAddress:
    """``"0x6064"`` or ``"0x60E4:01"`` (the subindex in hex) as an address.

    ParameterError naming ``parameter`` if it is neither.
    """
    match = re.fullmatch(
        r"\s*(0x[0-9a-fA-F]{1,4}|\d{1,5})(?::(?:0x)?([0-9a-fA-F]{1,2}))?\s*", str(text)
    )
    if match is None:
        raise ParameterError(
            f"parameter '{parameter}' must be an object index such as 0x6064 or 0x60E4:01, "
            f"got {text!r}"
        )
    index = int(match.group(1), 0)
    subindex = int(match.group(2), 16) if match.group(2) else 0  # written in hex, as in EDS
    if not 0x1000 <= index <= 0xFFFF or subindex > 0xFF:
        raise ParameterError(
            f"parameter '{parameter}': object {text!r} is outside 0x1000-0xFFFF:FF"
        )
    return ObjectAddress(index, subindex)


class MappedObject(NamedTuple):
    """One object in a PDO: where it is, its size in bits and whether it is signed."""

    address: ObjectAddress
    bits: int
    signed: bool

    @property
    def entry(self) -> int:
        """The mapping entry (0x1A00:n): index << 16 | subindex << 8 | bits."""
        return self.address.index << 16 | self.address.subindex << 8 | self.bits


def entry_address(entry: int) -> tuple[ObjectAddress, int]:
    """The object and its size in bits from a mapping entry."""
    return ObjectAddress(entry >> 16, (entry >> 8) & 0xFF), entry & 0xFF


_FORMATS = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h"}
_FORMATS.update({(32, False): "I", (32, True): "i"})


class PdoLayout:
    """How the objects of one PDO pack into its (at most 8) data bytes."""

    def __init__(self, objects: Sequence[MappedObject]) -> None:
        self.objects = tuple(objects)
        try:
            fmt = "<" + "".join(_FORMATS[(o.bits, o.signed)] for o in self.objects)
        except KeyError:
            sizes = [o.bits for o in self.objects]
            raise ParameterError(
                f"PDO objects of {sizes} bits: only 8, 16 and 32 are mapped"
            ) from None
        self._struct = struct.Struct(fmt)
        if self._struct.size > 8:
            names = ", ".join(str(o.address) for o in self.objects)
            raise ParameterError(f"objects {names} take {self._struct.size} bytes: a PDO holds 8")

    @property
    def size(self) -> int:
        """Data bytes of the PDO."""
        return self._struct.size

    def pack(self, values: Sequence[int]) -> bytes:
        """The PDO's data from one integer per object (wrapped to the object's size)."""
        wrapped = []
        for obj, value in zip(self.objects, values):
            value = int(value) & ((1 << obj.bits) - 1)
            if obj.signed and value >= 1 << (obj.bits - 1):
                value -= 1 << obj.bits
            wrapped.append(value)
        return self._struct.pack(*wrapped)

    def unpack(self, data: bytes | bytearray) -> tuple[int, ...]:
        """One integer per object from the PDO's data; ValueError if the length differs."""
        if len(data) != self._struct.size:
            raise ValueError(f"PDO of {len(data)} bytes, mapped {self._struct.size}")
        return self._struct.unpack(bytes(data))
