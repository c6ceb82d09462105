//! The PIL link's wire format: one [`Message`] per frame, COBS-encoded, ending in a zero byte.
//!
//! Frame before COBS: `kind (u8) | payload (little-endian fields) | CRC-32 (IEEE, LE, 4 bytes)`.
//! The CRC covers kind and payload. A zero byte never occurs inside an encoded frame, so a
//! receiver that lost bytes resynchronises at the next zero. [`Deframer`] refuses frames that
//! are too long, badly COBS-coded, of the wrong length for their kind, or with a bad CRC; the
//! caller counts the refusals. Floats travel as their IEEE bits, so both sides see the same bits.
//! No allocation: fixed buffers of [`MAX_FRAME`] bytes.
//!
//! This module owns the codec ([`encode`], [`decode`], [`wire_len`]) and the frame sizes; its
//! parts own one job each: `crc` (the checksum), `cobs` (the byte stuffing), `fields` (the
//! little-endian field readers and writers), [`deframer`] (bytes into frames), [`error`] (why a
//! frame was refused), [`message`] (the message kinds and their dispatch), and one module per
//! kind's payload: [`hello`], [`config`] (`Config`, `ConfigAck`), [`sample`], [`command`],
//! [`status`].

mod cobs;
pub mod command;
pub mod config;
mod crc;
pub mod deframer;
pub mod error;
mod fields;
pub mod hello;
pub mod message;
pub mod sample;
pub mod status;

pub use command::CommandFrame;
pub use config::{settings_flags, ControllerSettings, LinkMode};
pub use crc::crc32;
pub use deframer::Deframer;
pub use error::FrameError;
pub use hello::{board, clock_source, reset_cause, Hello, OutputFullScale};
pub use message::{kind, payload_len, Message};
pub use sample::SampleCompact;
pub use status::FirmwareStats;

use fields::{Reader, Writer};

/// Longest payload (bytes) of any message, without kind and CRC: the `Status` frame's.
pub const MAX_PAYLOAD: usize = status::STATUS_LEN;
/// Longest raw frame (kind + payload + CRC) before COBS.
pub const MAX_RAW: usize = 1 + MAX_PAYLOAD + 4;
/// Longest encoded frame on the wire, with COBS overhead and the closing zero.
pub const MAX_FRAME: usize = MAX_RAW + MAX_RAW / 254 + 2;

/// Bytes of `msg` on the wire, framing included (kind, CRC, COBS, closing zero).
pub fn wire_len(msg: &Message) -> usize {
    let mut out = [0u8; MAX_FRAME];
    encode(msg, &mut out)
}

/// Encodes `msg` as one frame (COBS, closing zero included) into `out`; returns its length.
pub fn encode(msg: &Message, out: &mut [u8; MAX_FRAME]) -> usize {
    let mut raw = [0u8; MAX_RAW];
    let mut w = Writer {
        buf: &mut raw,
        pos: 0,
    };
    message::write_payload(msg, &mut w);
    let n = w.pos.min(MAX_RAW - 4);
    let crc = crc32(raw.get(..n).unwrap_or(&[]));
    w = Writer {
        buf: &mut raw,
        pos: n,
    };
    w.u32(crc);
    let len = cobs::encode(raw.get(..n + 4).unwrap_or(&[]), &mut out[..MAX_FRAME - 1]);
    cobs::put(out, len, 0);
    len + 1
}

/// Decodes one frame's bytes (without the closing zero), checking COBS, CRC and length. The
/// bytes are decoded in place.
pub fn decode(frame: &mut [u8]) -> Result<Message, FrameError> {
    if frame.len() > MAX_FRAME - 1 {
        return Err(FrameError::TooLong);
    }
    let n = cobs::decode_in_place(frame)?;
    let decoded = frame.get(..n).ok_or(FrameError::Cobs)?;
    let Some((&kind, rest)) = decoded.split_first() else {
        return Err(FrameError::TooShort);
    };
    if rest.len() < 4 {
        return Err(FrameError::TooShort);
    }
    let (payload, crc_bytes) = rest.split_at(rest.len() - 4);
    let mut c = [0u8; 4];
    c.copy_from_slice(crc_bytes);
    let body = decoded.get(..n - 4).unwrap_or(&[]);
    if crc32(body) != u32::from_le_bytes(c) {
        return Err(FrameError::Crc);
    }
    let len = payload.len();
    if payload_len(kind)? != len {
        return Err(FrameError::Length { kind, len });
    }
    message::read_payload(
        kind,
        &mut Reader {
            buf: payload,
            pos: 0,
        },
    )
}

#[cfg(test)]
mod tests;
