"""CAN frame lengths: the CRC against the CRC-15/CAN check value, stuffing by hand, bounds."""

from __future__ import annotations

import random

import pytest

from rfsea_ros.canopen.busload import (
    crc15,
    frame_bits,
    nominal_bits,
    stuffed_length,
    worst_case_bits,
)


def bits_of(data: bytes) -> list[int]:
    return [(byte >> (7 - i)) & 1 for byte in data for i in range(8)]


def test_crc15_has_the_catalogued_check_value():
    assert crc15(bits_of(b"123456789")) == 0x059E  # CRC-15/CAN


@pytest.mark.parametrize(
    "bits,length",
    [
        ("0101", 4),
        ("00000", 6),  # 00000 [1]
        ("000000", 7),  # 00000 [1] 0
        ("0000011111", 12),  # 00000 [1] 1111 [0]: the stuff bit counts in the next run
        ("1111100000", 12),
        ("0000100001", 10),
    ],
)
def test_stuffing_by_hand(bits, length):
    assert stuffed_length(int(b) for b in bits) == length


def test_frames_lie_between_no_stuffing_and_the_worst_case():
    rng = random.Random(7)
    for n in range(9):
        for _ in range(50):
            data = bytes(rng.randrange(256) for _ in range(n))
            bits = frame_bits(rng.randrange(0x800), data)
            assert nominal_bits(n) <= bits <= worst_case_bits(n)
    assert worst_case_bits(8) == 111 + 24  # the textbook 135 bits of an 8-byte frame


def test_zeros_stuff_more_than_alternating_bits():
    assert frame_bits(0x000, bytes(8)) > frame_bits(0x555, b"\x55" * 8)


def test_not_a_classic_frame():
    with pytest.raises(ValueError, match="id 0x800"):
        frame_bits(0x800, b"")
    with pytest.raises(ValueError, match="9 bytes"):
        frame_bits(0x181, bytes(9))
