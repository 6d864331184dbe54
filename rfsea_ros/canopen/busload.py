"""The length on the wire of classic CAN frames, bit stuffing included, and the load of a bus.

A base-format (11-bit identifier) data frame is SOF, identifier, RTR, IDE, r0, DLC, the data
and the CRC-15 (all bit-stuffed: after five equal bits the transmitter inserts one of the other
level), then the CRC delimiter, the ACK slot and delimiter, seven EOF bits and the three bits
of intermission before the next frame: 47 + 8 n bits before stuffing (ISO 11898-1).
"""

from __future__ import annotations

from typing import Iterable

#: Bits after the CRC, never stuffed: CRC delimiter, ACK slot, ACK delimiter, EOF, intermission.
TRAILER_BITS = 1 + 1 + 1 + 7 + 3

#: CRC-15/CAN generator polynomial x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1.
CRC15_POLYNOMIAL = 0x4599


def crc15(bits: Iterable[int]) -> int:
    """The CAN CRC-15 of a bit sequence (most significant first, initial value 0)."""
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= CRC15_POLYNOMIAL
    return crc


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def stuffed_length(bits: Iterable[int]) -> int:
    """The number of bits a sequence takes once stuffed (a stuff bit after five equal ones)."""
    count, run, last = 0, 0, -1
    for bit in bits:
        count += 1
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            count += 1  # the stuff bit, of the other level, starts a new run
            last, run = 1 - bit, 1
    return count


def frame_bits(can_id: int, data: bytes | bytearray) -> int:
    """Bits a base-format data frame with ``data`` (0-8 bytes) takes on the bus, intermission in."""
    if not 0 <= can_id <= 0x7FF or len(data) > 8:
        raise ValueError(f"not a classic base-format frame: id 0x{can_id:X}, {len(data)} bytes")
    head = [0, *_bits(can_id, 11), 0, 0, 0, *_bits(len(data), 4)]
    for byte in data:
        head += _bits(byte, 8)
    protected = head + _bits(crc15(head), 15)
    return stuffed_length(protected) + TRAILER_BITS


def nominal_bits(data_bytes: int) -> int:
    """A frame's bits before stuffing, intermission in: 47 + 8 n."""
    return 47 + 8 * data_bytes


def worst_case_bits(data_bytes: int) -> int:
    """A frame's most bits with stuffing: 47 + 8 n + floor((34 + 8 n - 1) / 4)."""
    return nominal_bits(data_bytes) + (34 + 8 * data_bytes - 1) // 4
