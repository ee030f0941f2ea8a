//! Consistent Overhead Byte Stuffing: a frame without zero bytes, ended by one.

use crate::{DecodeError, EncodeError, RawFrame};

/// COBS written as the bytes come, into a caller's buffer, refusing to run past its end.
pub(crate) struct CobsWriter<'a> {
    buf: &'a mut [u8],
    len: usize,
    /// Where the present block's code byte goes, filled in when the block ends.
    code_at: usize,
    /// The present block's length + 1.
    code: u8,
}

impl<'a> CobsWriter<'a> {
    /// A frame begun in `buf`: the first block's code byte reserved.
    pub(crate) fn new(buf: &'a mut [u8]) -> Result<Self, EncodeError> {
        let mut w = CobsWriter {
            buf,
            len: 0,
            code_at: 0,
            code: 1,
        };
        w.put(0)?;
        Ok(w)
    }

    /// The frame's next byte.
    pub(crate) fn byte(&mut self, b: u8) -> Result<(), EncodeError> {
        if b != 0 {
            self.put(b)?;
            self.code += 1;
        }
        // A zero ends a block; so does the 254th byte of a run (code 0xFF, no implied zero).
        if b == 0 || self.code == 0xff {
            self.set_code();
            self.code_at = self.put(0)?;
            self.code = 1;
        }
        Ok(())
    }

    /// Ends the last block and the frame (its zero); the number of bytes written.
    pub(crate) fn finish(mut self) -> Result<usize, EncodeError> {
        self.set_code();
        self.put(0)?;
        Ok(self.len)
    }

    /// Appends `b`; its index.
    fn put(&mut self, b: u8) -> Result<usize, EncodeError> {
        let at = self.len;
        *self.buf.get_mut(at).ok_or(EncodeError::BufferTooSmall)? = b;
        self.len += 1;
        Ok(at)
    }

    /// Fills in the present block's code byte (at an index already written).
    fn set_code(&mut self) {
        if let Some(slot) = self.buf.get_mut(self.code_at) {
            *slot = self.code;
        }
    }
}

/// COBS encoding of `data` (no zero byte in the result), with the closing zero, into `out`;
/// the number of bytes written. `data.len() + data.len() / 254 + 2` bytes always suffice
/// ([`MAX_WIRE`](crate::MAX_WIRE) for a frame).
pub fn cobs_encode(data: &[u8], out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut w = CobsWriter::new(out)?;
    for &b in data {
        w.byte(b)?;
    }
    w.finish()
}

/// COBS decoding of one frame's bytes (without its closing zero); more than
/// [`MAX_FRAME`](crate::MAX_FRAME) decoded bytes are [`DecodeError::Long`].
pub fn cobs_decode(data: &[u8]) -> Result<RawFrame, DecodeError> {
    let mut out = RawFrame::new();
    let mut i = 0;
    while i < data.len() {
        let code = usize::from(data[i]);
        let block = data.get(i + 1..i + code).ok_or(DecodeError::Cobs)?;
        if code == 0 || block.contains(&0) {
            return Err(DecodeError::Cobs);
        }
        out.extend_from_slice(block)
            .map_err(|_| DecodeError::Long)?;
        i += code;
        // A block shorter than 254 bytes stands for its bytes and a zero, but for the last.
        if code < 0xff && i < data.len() {
            out.push(0).map_err(|_| DecodeError::Long)?;
        }
    }
    Ok(out)
}
