//! Consistent Overhead Byte Stuffing: a frame's bytes without any zero, so that the zero byte
//! closing each frame is unambiguous and a receiver that lost bytes resynchronises at the next
//! one. No panic path: a write past the end of the buffer is dropped.

use super::FrameError;

/// Stores `v` at `dst[i]` if it is there (callers size `dst` so that it always is; a write
/// past the end is dropped rather than panicking).
pub(super) fn put(dst: &mut [u8], i: usize, v: u8) {
    if let Some(d) = dst.get_mut(i) {
        *d = v;
    }
}

/// COBS-encodes `src` into `dst` (no closing zero); returns the encoded length. `dst` must hold
/// `src.len() + src.len() / 254 + 1` bytes (bytes beyond it are dropped).
pub(super) fn encode(src: &[u8], dst: &mut [u8]) -> usize {
    let mut code_at = 0;
    let mut out = 1;
    let mut code = 1u8;
    for &b in src {
        if b == 0 {
            put(dst, code_at, code);
            code_at = out;
            out += 1;
            code = 1;
        } else {
            put(dst, out, b);
            out += 1;
            code += 1;
            if code == 0xFF {
                put(dst, code_at, code);
                code_at = out;
                out += 1;
                code = 1;
            }
        }
    }
    put(dst, code_at, code);
    out.min(dst.len())
}

/// Decodes COBS in place; returns the decoded length.
pub(super) fn decode_in_place(buf: &mut [u8]) -> Result<usize, FrameError> {
    let mut read = 0;
    let mut write = 0;
    while let Some(&c) = buf.get(read) {
        let code = c as usize;
        if code == 0 || read + code > buf.len() {
            return Err(FrameError::Cobs);
        }
        read += 1;
        for _ in 1..code {
            // write < read <= buf.len() always: the decoded text never outruns the encoded.
            let v = buf.get(read).copied().ok_or(FrameError::Cobs)?;
            put(buf, write, v);
            write += 1;
            read += 1;
        }
        if code != 0xFF && read < buf.len() {
            put(buf, write, 0);
            write += 1;
        }
    }
    Ok(write)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cobs_handles_long_runs_without_zeros() {
        let src: [u8; 600] = core::array::from_fn(|i| (i % 255) as u8 + 1);
        let mut enc = [0u8; 610];
        let n = encode(&src, &mut enc);
        assert!(enc[..n].iter().all(|&b| b != 0));
        let m = decode_in_place(&mut enc[..n]).unwrap();
        assert_eq!(&enc[..m], &src[..]);
    }
}
