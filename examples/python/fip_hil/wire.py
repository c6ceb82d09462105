"""The HIL rig's frames as ctypes structures, byte for byte the Rust `#[repr(C)]` types.

docs/protocol.md is the specification; host-sim/tests/protocol_layout.rs checks that document
against the Rust types, and `python -m fip_hil.selftest` checks these structures against it.
"""

import ctypes
import struct

# "FIP2", little-endian: the magic word of every frame.
FRAME_MAGIC = 0x32504946

FLAG_WAKE_EVENT = 1 << 0
FLAG_RESYNC = 1 << 1
FLAG_END = 1 << 2
FLAG_REJECT = 1 << 3
FLAG_REALTIME = 1 << 4
FLAG_HELLO = 1 << 5
FLAG_REFUSED = 1 << 6

# Reject / refusal reasons (FrameHeader.reason).
REASON_CORRUPT = 1
REASON_OUT_OF_ORDER = 2
REASON_DUPLICATE = 3
REASON_WRONG_SESSION = 4
REASON_SPEC_MISMATCH = 5
REASON_NO_HELLO = 6

REASONS = {
    REASON_CORRUPT: "corrupt frame (magic or checksum)",
    REASON_OUT_OF_ORDER: "out-of-order sequence number",
    REASON_DUPLICATE: "duplicated or replayed sequence number",
    REASON_WRONG_SESSION: "the controller belongs to another run (session mismatch)",
    REASON_SPEC_MISMATCH: "the controller's mode, limits, coefficients or origin differ",
    REASON_NO_HELLO: "sample of a session that did not complete the hello",
}

# WireSpec.origin: who implements the controller.
ORIGIN_FIRMWARE = 0
ORIGIN_EXTERNAL = 1

# ControllerMode wire codes.
MODES = {"lqg": 0, "decentralized": 1, "coordinated": 2, "integral": 3}

# ActuatorCommand.status bits.
STATUS_SAFE_HOLD = 1 << 0
STATUS_SATURATED = 1 << 1
STATUS_WEIGHTS_CLIPPED = 1 << 2


class _Named(ctypes.Structure):
    """A structure with an iceoryx2 type name (what the Rust side's `ZeroCopySend` says)."""

    TYPE_NAME = ""

    @classmethod
    def type_name(cls) -> str:
        return cls.TYPE_NAME


class FrameHeader(_Named):
    TYPE_NAME = "fip::hil::FrameHeader/v2"
    _fields_ = [
        ("magic", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("session", ctypes.c_uint64),
        ("seq", ctypes.c_uint32),
        ("reason", ctypes.c_uint32),
        ("checksum", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
    ]


class WireSpec(_Named):
    TYPE_NAME = "fip::hil::WireSpec/v1"
    _fields_ = [
        ("bound_session", ctypes.c_uint64),
        ("coefficients_hash", ctypes.c_uint64),
        ("mode", ctypes.c_uint32),
        ("u1_max_v_bits", ctypes.c_uint32),
        ("u2_max_n_bits", ctypes.c_uint32),
        ("origin", ctypes.c_uint32),
    ]


class SensorSample(_Named):
    TYPE_NAME = "fip::SensorSample/v2"
    _fields_ = [
        ("seq", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("t_us", ctypes.c_uint64),
        ("y1_m", ctypes.c_float),
        ("y2_rad", ctypes.c_float),
        ("y3_m_s2", ctypes.c_float),
        ("cart_setpoint_m", ctypes.c_float),
    ]


class FaultCounters(_Named):
    TYPE_NAME = "fip::FaultCounters/v1"
    _fields_ = [
        ("non_finite", ctypes.c_uint32),
        ("out_of_range", ctypes.c_uint32),
        ("time_jump", ctypes.c_uint32),
        ("time_repeat", ctypes.c_uint32),
    ]


class Telemetry(_Named):
    TYPE_NAME = "fip::Telemetry/v1"
    _fields_ = [
        ("x_ref_m", ctypes.c_float),
        ("theta_ref_rad", ctypes.c_float),
        ("y3_ref_m_s2", ctypes.c_float),
        ("u_ad1", ctypes.c_float),
        ("u_ad2", ctypes.c_float),
        ("norm_m", ctypes.c_float),
        ("norm_n", ctypes.c_float),
        ("reserved", ctypes.c_float),
        ("faults", FaultCounters),
    ]


class ActuatorCommand(_Named):
    TYPE_NAME = "fip::ActuatorCommand/v1"
    _fields_ = [
        ("seq", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("t_us", ctypes.c_uint64),
        ("u1_v", ctypes.c_float),
        ("u2_n", ctypes.c_float),
        ("telemetry", Telemetry),
    ]


class SampleFrame(_Named):
    """Plant -> controller, service NAME/sample."""

    TYPE_NAME = "fip::hil::SampleFrame/v3"
    _fields_ = [("header", FrameHeader), ("spec", WireSpec), ("sample", SensorSample)]


class CommandFrame(_Named):
    """Controller -> plant, service NAME/command."""

    TYPE_NAME = "fip::hil::CommandFrame/v2"
    _fields_ = [("header", FrameHeader), ("spec", WireSpec), ("command", ActuatorCommand)]


def checksum(data: bytes) -> int:
    """FNV-1a over 32-bit little-endian words (docs/protocol.md, "Checksum")."""
    if len(data) % 4:
        raise ValueError("frames are a multiple of 4 bytes long")
    h = 0x811C9DC5
    for w in struct.unpack("<%dI" % (len(data) // 4), data):
        h = ((h ^ w) * 0x01000193) & 0xFFFFFFFF
    return h


def seal(frame) -> None:
    """Sets magic and checksum (last, after every other field)."""
    frame.header.magic = FRAME_MAGIC
    frame.header.checksum = 0
    frame.header.checksum = checksum(bytes(frame))


def verify(frame) -> bool:
    """Whether magic and checksum hold."""
    if frame.header.magic != FRAME_MAGIC:
        return False
    copy = type(frame).from_buffer_copy(bytes(frame))
    copy.header.checksum = 0
    return checksum(bytes(copy)) == frame.header.checksum


def f32_bits(v: float) -> int:
    return ctypes.c_uint32.from_buffer_copy(ctypes.c_float(v)).value


def bits_f32(b: int) -> float:
    return ctypes.c_float.from_buffer_copy(ctypes.c_uint32(b)).value
