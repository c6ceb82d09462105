//! Little-endian fields of a payload. No panic path: an access past the buffer writes nothing
//! or reads zero; the callers size the buffers for the longest message and check the payload
//! length before reading.

use super::{FrameError, LinkMode};
use crate::ControllerMode;

/// Writes fields one after the other.
pub(super) struct Writer<'a> {
    pub(super) buf: &'a mut [u8],
    pub(super) pos: usize,
}

impl Writer<'_> {
    fn bytes<const N: usize>(&mut self, v: [u8; N]) {
        if let Some(d) = self.buf.get_mut(self.pos..self.pos + N) {
            d.copy_from_slice(&v);
        }
        self.pos += N;
    }
    pub(super) fn u8(&mut self, v: u8) {
        self.bytes([v]);
    }
    pub(super) fn u32(&mut self, v: u32) {
        self.bytes(v.to_le_bytes());
    }
    pub(super) fn u64(&mut self, v: u64) {
        self.bytes(v.to_le_bytes());
    }
    pub(super) fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
}

/// Reads fields one after the other.
pub(super) struct Reader<'a> {
    pub(super) buf: &'a [u8],
    pub(super) pos: usize,
}

impl Reader<'_> {
    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut b = [0u8; N];
        if let Some(s) = self.buf.get(self.pos..self.pos + N) {
            b.copy_from_slice(s);
        }
        self.pos += N;
        b
    }
    pub(super) fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    pub(super) fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }
    pub(super) fn f32(&mut self) -> f32 {
        f32::from_bits(self.u32())
    }
    pub(super) fn mode(&mut self) -> Result<ControllerMode, FrameError> {
        let code = self.u32();
        ControllerMode::from_code(code).ok_or(FrameError::BadMode(code))
    }
    pub(super) fn link_mode(&mut self) -> Result<LinkMode, FrameError> {
        let code = self.u32();
        LinkMode::from_code(code).ok_or(FrameError::BadLinkMode(code))
    }
}
