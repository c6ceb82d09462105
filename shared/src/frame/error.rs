//! Why a frame was refused ([`FrameError`]): the deframer's, the decoder's and the field
//! readers' one answer; the receiver counts every refusal.

use super::MAX_FRAME;

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FrameError {
    /// More bytes than [`MAX_FRAME`] before the closing zero.
    TooLong,
    /// The COBS code bytes do not fit the frame.
    Cobs,
    /// Shorter than kind + CRC.
    TooShort,
    /// The CRC does not match.
    Crc,
    /// A kind code no message has.
    UnknownKind(u8),
    /// The payload's length does not fit the kind.
    Length {
        /// The kind code.
        kind: u8,
        /// The payload length received (bytes).
        len: usize,
    },
    /// A controller mode code no mode has.
    BadMode(u32),
    /// A link mode code no mode has.
    BadLinkMode(u32),
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::TooLong => write!(f, "frame longer than {MAX_FRAME} bytes"),
            FrameError::Cobs => write!(f, "bad COBS coding"),
            FrameError::TooShort => write!(f, "frame shorter than kind and CRC"),
            FrameError::Crc => write!(f, "CRC mismatch"),
            FrameError::UnknownKind(k) => write!(f, "unknown message kind {k}"),
            FrameError::Length { kind, len } => {
                write!(f, "payload of {len} bytes does not fit kind {kind}")
            }
            FrameError::BadMode(m) => write!(f, "unknown controller mode code {m}"),
            FrameError::BadLinkMode(m) => write!(f, "unknown link mode code {m}"),
        }
    }
}
