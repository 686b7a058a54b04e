"""CRC-16/CCITT-FALSE: the check of every serial frame format of the station (IMU modem,
gripper). Polynomial 0x1021, init 0xFFFF, no reflection, no final xor; check value of
b"123456789" is 0x29B1. `binascii.crc_hqx` computes exactly this, in C."""

from __future__ import annotations

import binascii


def crc16(data, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of `data` (bytes-like), continuing from `crc`."""
    return binascii.crc_hqx(data, crc)
