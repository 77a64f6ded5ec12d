"""The reference wheel-encoder ECU's CAN protocol: its DBC, checksum and wrap arithmetic.

The frame layout lives in ``drivers/dbc/encoder_ecu.dbc`` (one CAN FD frame ``WHEEL_ENCODERS``,
id 0x1A0, 16 bytes: four 16-bit tick counters, a 32-bit microsecond ECU clock, an 8-bit rolling
counter, fault bits and a CRC-8). Encoding and decoding go through ``cantools`` with that DBC;
this module adds only what a DBC cannot say: how the checksum is computed and how wrapping
counters are differenced. The emulator in ``hil_mocks`` and the driver share these functions, so
they cannot drift apart.

Why CAN FD: four 16-bit counters already fill a classic 8-byte frame, leaving no room for the
rolling counter, checksum and ECU timestamp the ECU must send; one 16-byte FD frame keeps all four
wheels latched at one instant (one ``WheelTicks`` per frame).
"""
from __future__ import annotations

from functools import cache
from importlib import resources
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

ENCODER_DBC: Path = Path(str(resources.files("drivers") / "dbc" / "encoder_ecu.dbc"))
ENCODER_MESSAGE = "WHEEL_ENCODERS"
TICK_SIGNALS = ("TICKS_FL", "TICKS_FR", "TICKS_RL", "TICKS_RR")
FAULT_SIGNALS = ("FAULT_FL", "FAULT_FR", "FAULT_RL", "FAULT_RR")
TICK_MODULUS = 1 << 16
ECU_TIME_MODULUS = 1 << 32  # microseconds
COUNTER_MODULUS = 1 << 8


@cache
def load_dbc(path: str | Path = ENCODER_DBC, strict: bool = True) -> Database:
    """Load (once per path) a DBC with cantools; ``strict=False`` for opendbc fragments."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"DBC file not found: {path}")
    db = cantools.database.load_file(str(path), database_format="dbc", strict=strict)
    assert isinstance(db, Database)  # a DBC loads as a CAN database (the annotation also covers diagnostics)
    return db


def encoder_message(db: Database | None = None) -> Message:
    """The ``WHEEL_ENCODERS`` message definition of the reference ECU's DBC."""
    return (db or load_dbc()).get_message_by_name(ENCODER_MESSAGE)


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_J1850_TABLE = _crc8_table(0x1D)


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (AUTOSAR E2E Profile 1/2): poly 0x1D, init 0xFF, xor-out 0xFF.

    Written here because no CRC package is a project dependency and it is ten lines; the
    AUTOSAR check value ``crc8_j1850(b"123456789") == 0x4B`` pins it (see the tests).
    """
    crc = 0xFF
    for b in data:
        crc = _J1850_TABLE[crc ^ b]
    return crc ^ 0xFF


def encoder_checksum(frame_id: int, data: bytes | bytearray) -> int:
    """The ECU's CHECKSUM: CRC-8 over the id (2 bytes, little-endian) and data bytes 0..14.

    Covering the id (AUTOSAR's "data ID") means a payload that arrives under the wrong
    identifier fails the check too.
    """
    return crc8_j1850(frame_id.to_bytes(2, "little") + bytes(data[:15]))


def wrap_delta(new: int, old: int, modulus: int) -> int:
    """Signed difference ``new - old`` of a counter that wraps at ``modulus``.

    The result lies in ``[-modulus/2, modulus/2)``: a wheel may turn backwards, and a forward
    step across the wrap (65535 -> 3) is +4, not -65532. Valid as long as the true change between
    two frames is below half the modulus.
    """
    half = modulus // 2
    return (new - old + half) % modulus - half


def encode_encoder_frame(
    ticks: tuple[int, int, int, int],
    ecu_time_us: int,
    counter: int,
    faults: tuple[int, int, int, int] = (0, 0, 0, 0),
    message: Message | None = None,
) -> bytes:
    """The 16 data bytes of one ``WHEEL_ENCODERS`` frame, checksum filled in (cantools encode).

    Tick counters, the clock and the counter are reduced modulo their width, as the ECU's
    registers would be.
    """
    message = message or encoder_message()
    values = {name: int(t) % TICK_MODULUS for name, t in zip(TICK_SIGNALS, ticks)}
    values |= {name: int(bool(f)) for name, f in zip(FAULT_SIGNALS, faults)}
    values |= {
        "ECU_TIME": int(ecu_time_us) % ECU_TIME_MODULUS,
        "COUNTER": int(counter) % COUNTER_MODULUS,
        "CHECKSUM": 0,
    }
    data = bytearray(message.encode(values, scaling=False, strict=True))
    data[15] = encoder_checksum(message.frame_id, data)
    return bytes(data)
