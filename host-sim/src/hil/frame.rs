//! The frames on the wire: a header (magic, session, sequence number, flags, checksum) and the
//! controller's spec in front of each record, so that a corrupted, foreign, lost, duplicated or
//! reordered frame is detected on the receiving side, and the hello that binds a controller to
//! its run ([`FLAG_HELLO`], see [`super::handshake`]).

use fip_shared::{ActuatorCommand, SensorSample};
use iceoryx2::prelude::ZeroCopySend;

/// Magic word of every frame ("FIP2": the header with the 64-bit session and the spec).
pub const FRAME_MAGIC: u32 = 0x3250_4946;

/// Header flag: the sender waits on the event service for the answer (notify it).
pub const FLAG_WAKE_EVENT: u32 = 1 << 0;
/// Header flag (sample): first sample after a (re)connection; the controller accepts its seq.
pub const FLAG_RESYNC: u32 = 1 << 1;
/// Header flag (sample): the session is over; the controller answers nothing.
pub const FLAG_END: u32 = 1 << 2;
/// Header flag (command): the controller refused the sample; `reason` says why.
pub const FLAG_REJECT: u32 = 1 << 3;
/// Header flag (sample): the plant runs in real time; samples the controller did not take in
/// time may be overwritten in its queue, so a forward gap in seq is a counted loss, not an error.
pub const FLAG_REALTIME: u32 = 1 << 4;
/// Header flag. Sample: the plant's hello (its session, and in `spec` the controller it needs).
/// Command: the controller's answer (its own spec; with [`FLAG_REJECT`] a refusal).
pub const FLAG_HELLO: u32 = 1 << 5;
/// Header flag (sample): the plant refuses the controller that answered its hello (`reason`).
pub const FLAG_REFUSED: u32 = 1 << 6;

/// Reject reasons carried in [`FrameHeader::reason`].
pub mod reason {
    /// Bad magic word or checksum.
    pub const CORRUPT: u32 = 1;
    /// Sequence number other than the one expected (lost or reordered sample).
    pub const OUT_OF_ORDER: u32 = 2;
    /// Sequence number repeated or older than the last one (duplicate, replay).
    pub const DUPLICATE: u32 = 3;
    /// The hello's session is not the one the controller was started for.
    pub const WRONG_SESSION: u32 = 4;
    /// The controller's mode, limits, coefficients or origin are not the ones the plant asked for.
    pub const SPEC_MISMATCH: u32 = 5;
    /// A sample of a session that did not say hello (or was refused).
    pub const NO_HELLO: u32 = 6;

    /// The reason in words.
    pub fn describe(code: u32) -> &'static str {
        match code {
            CORRUPT => "corrupt frame (magic or checksum)",
            OUT_OF_ORDER => "out-of-order sequence number (sample lost or reordered)",
            DUPLICATE => "duplicated or replayed sequence number",
            WRONG_SESSION => "the controller belongs to another run (session mismatch)",
            SPEC_MISMATCH => "the controller's mode, limits, coefficients or origin differ",
            NO_HELLO => "sample of a session that did not complete the hello",
            _ => "unknown reason",
        }
    }
}

/// Frame header, in front of each record (32 bytes, no padding).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("fip::hil::FrameHeader/v2")]
pub struct FrameHeader {
    /// [`FRAME_MAGIC`].
    pub magic: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// The run's session token (random, 64 bits, never 0): frames of another session are
    /// foreign; a command carries the session of the sample it answers.
    pub session: u64,
    /// Sample number k (a command answers the sample with the same number).
    pub seq: u32,
    /// With [`FLAG_REJECT`] or [`FLAG_REFUSED`]: a [`reason`] code.
    pub reason: u32,
    /// Checksum over the other header fields, the spec and the record (see [`checksum`]).
    pub checksum: u32,
    /// The sender's process id (for the messages of the other side).
    pub pid: u32,
}

/// The controller a hello asks for (sample) or offers (command): what both ends compare.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("fip::hil::WireSpec/v1")]
pub struct WireSpec {
    /// Command: the session the controller was started for (0: any run). Sample: unused.
    pub bound_session: u64,
    /// [`crate::sim::link::coefficients_hash`] of the coefficients.
    pub coefficients_hash: u64,
    /// `ControllerMode as u32`.
    pub mode: u32,
    /// |u1| limit (V), as f32 bits.
    pub u1_max_v_bits: u32,
    /// |u2| limit (N), as f32 bits.
    pub u2_max_n_bits: u32,
    /// Who implements the controller: [`ORIGIN_FIRMWARE`] (0, `fip_firmware` in the node or
    /// the PIL bridge) or [`ORIGIN_EXTERNAL`] (1, any other implementation, e.g. the Python
    /// controllers of `examples/python`). A hello asks for one origin; only that one is accepted
    /// (docs/protocol.md, "Foreign controllers").
    pub origin: u32,
}

/// [`WireSpec::origin`]: the `fip_firmware` controller (node or PIL bridge).
pub const ORIGIN_FIRMWARE: u32 = 0;
/// [`WireSpec::origin`]: an external implementation (not `fip_firmware`); the plant accepts it
/// only when asked (`hil --attach --external`). With a coefficient hash of 0 it declares that it
/// runs its own law, not this design.
pub const ORIGIN_EXTERNAL: u32 = 1;

/// A sensor sample on the wire.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("fip::hil::SampleFrame/v3")]
pub struct SampleFrame {
    /// Framing.
    pub header: FrameHeader,
    /// With [`FLAG_HELLO`]: the controller the plant needs.
    pub spec: WireSpec,
    /// The record.
    pub sample: SensorSample,
}

/// An actuator command on the wire.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("fip::hil::CommandFrame/v2")]
pub struct CommandFrame {
    /// Framing.
    pub header: FrameHeader,
    /// With [`FLAG_HELLO`]: the controller that answers.
    pub spec: WireSpec,
    /// The record.
    pub command: ActuatorCommand,
}

/// A frame type: plain data with a header, checkable and viewable as bytes.
///
/// # Safety
/// Implementors are `#[repr(C)]`, contain only integers and `f32` (every bit pattern is a valid
/// value) and have no padding bytes (asserted in the tests below).
pub unsafe trait Frame: Copy + Default {
    /// The header.
    fn header(&self) -> &FrameHeader;
    /// The header, to fill in.
    fn header_mut(&mut self) -> &mut FrameHeader;

    /// The frame's bytes (for the checksum and the UDP twin).
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: no padding (trait contract), so every byte is initialised.
        unsafe {
            core::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>())
        }
    }

    /// The frame in `bytes`, if the length fits (values are not checked: see [`Frame::verify`]).
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != size_of::<Self>() {
            return None;
        }
        // SAFETY: length checked; every bit pattern is a valid value (trait contract).
        Some(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<Self>()) })
    }

    /// Fills in magic and checksum (call last, after every other field is set).
    fn seal(&mut self) {
        self.header_mut().magic = FRAME_MAGIC;
        self.header_mut().checksum = 0;
        let sum = checksum(self.as_bytes());
        self.header_mut().checksum = sum;
    }

    /// Whether magic and checksum hold.
    fn verify(&self) -> bool {
        let mut copy = *self;
        copy.header_mut().checksum = 0;
        self.header().magic == FRAME_MAGIC && checksum(copy.as_bytes()) == self.header().checksum
    }
}

// SAFETY: repr(C), u32/u64/f32 fields only, no padding (test `frames_have_no_padding`).
unsafe impl Frame for SampleFrame {
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

// SAFETY: as above.
unsafe impl Frame for CommandFrame {
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

/// The iceoryx2 type name of every frame and record type, as its `ZeroCopySend` declares it
/// (what a foreign side must declare: docs/protocol.md, checked by `tests/protocol_layout.rs`).
pub fn iceoryx2_type_names() -> [(&'static str, &'static str); 8] {
    fn name<T: ZeroCopySend>() -> &'static str {
        // SAFETY: only reads the name.
        unsafe { <T as ZeroCopySend>::type_name() }
    }
    use fip_shared::{FaultCounters, Telemetry};
    [
        ("SampleFrame", name::<SampleFrame>()),
        ("CommandFrame", name::<CommandFrame>()),
        ("FrameHeader", name::<FrameHeader>()),
        ("WireSpec", name::<WireSpec>()),
        ("SensorSample", name::<SensorSample>()),
        ("ActuatorCommand", name::<ActuatorCommand>()),
        ("Telemetry", name::<Telemetry>()),
        ("FaultCounters", name::<FaultCounters>()),
    ]
}

/// FNV-1a over 32-bit little-endian words (frames are multiples of 4 bytes). Each step is a
/// bijection of the state, so any change confined to one word always changes the sum.
pub fn checksum(bytes: &[u8]) -> u32 {
    const OFFSET: u32 = 0x811c_9dc5;
    const PRIME: u32 = 0x0100_0193;
    let mut h = OFFSET;
    for w in bytes.chunks_exact(4) {
        h = (h ^ u32::from_le_bytes([w[0], w[1], w[2], w[3]])).wrapping_mul(PRIME);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_have_no_padding() {
        assert_eq!(size_of::<FrameHeader>(), 32);
        assert_eq!(size_of::<WireSpec>(), 32);
        assert_eq!(size_of::<SampleFrame>(), 64 + size_of::<SensorSample>());
        assert_eq!(size_of::<CommandFrame>(), 64 + size_of::<ActuatorCommand>());
        assert_eq!(size_of::<SampleFrame>() % 4, 0);
        assert_eq!(size_of::<CommandFrame>() % 4, 0);
    }

    #[test]
    fn checksum_detects_every_single_bit_flip() {
        let mut f = SampleFrame::default();
        f.header.seq = 7;
        f.sample.seq = 7;
        f.sample.y2_rad = 0.1;
        f.seal();
        assert!(f.verify());
        let bytes = f.as_bytes().to_vec();
        for i in 0..bytes.len() {
            for bit in 0..8 {
                let mut b = bytes.clone();
                b[i] ^= 1 << bit;
                let g = SampleFrame::from_bytes(&b).unwrap();
                assert!(!g.verify(), "flip of byte {i} bit {bit} not detected");
            }
        }
    }

    #[test]
    fn bytes_round_trip() {
        let mut f = CommandFrame::default();
        f.command.u1_v = -1.5;
        f.header.seq = 3;
        f.seal();
        let g = CommandFrame::from_bytes(f.as_bytes()).unwrap();
        assert_eq!(f, g);
        assert!(CommandFrame::from_bytes(&f.as_bytes()[1..]).is_none());
    }
}
