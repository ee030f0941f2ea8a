//! Frames out of a byte stream.

use crate::MAX_WIRE;

/// The longest frame's bytes between two zeros: its COBS encoding without the closing zero.
const MAX_ENCODED: usize = MAX_WIRE - 1;

/// Splits a byte stream into frames at zero bytes, keeping an unfinished frame (in a fixed
/// buffer of the longest frame's size) for the next bytes.
#[derive(Debug, Clone)]
pub struct FrameSplitter {
    partial: [u8; MAX_ENCODED],
    len: usize,
    overflow: bool,
    overlong: u64,
}

impl FrameSplitter {
    /// A splitter waiting for a frame's first byte.
    pub const fn new() -> Self {
        FrameSplitter {
            partial: [0; MAX_ENCODED],
            len: 0,
            overflow: false,
            overlong: 0,
        }
    }

    /// Feeds bytes; calls `frame` with every complete frame's bytes (without the zero). A frame
    /// longer than the longest possible is dropped whole: counted in
    /// [`overlong`](Self::overlong) and reported as an empty slice (which
    /// [`decode`](crate::decode) refuses as [`Short`](crate::DecodeError::Short)).
    pub fn feed(&mut self, bytes: &[u8], mut frame: impl FnMut(&[u8])) {
        for &b in bytes {
            if b == 0 {
                self.end_frame(&mut frame);
            } else if let Some(slot) = self.partial.get_mut(self.len) {
                *slot = b;
                self.len += 1;
            } else {
                self.overflow = true;
            }
        }
    }

    /// How many over-long frames were dropped.
    pub fn overlong(&self) -> u64 {
        self.overlong
    }

    fn end_frame(&mut self, frame: &mut impl FnMut(&[u8])) {
        if self.overflow {
            self.overlong += 1;
            frame(&[]);
        } else if self.len > 0 {
            frame(self.partial.get(..self.len).unwrap_or_default());
        }
        self.len = 0;
        self.overflow = false;
    }
}

impl Default for FrameSplitter {
    fn default() -> Self {
        Self::new()
    }
}
