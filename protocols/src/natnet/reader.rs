//! A bounded little-endian cursor over one NatNet payload.
//!
//! Every read checks the remaining length first and reports what it was reading and where, so
//! no parser in this module indexes a slice directly or reads past the end of a datagram.

use super::NatNetError;

/// Cursor over a payload; `pos` only ever moves forward and never past `buf.len()`.
#[derive(Debug, Clone)]
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// Offset of the next byte, counted from the start of the payload.
    pub(crate) fn position(&self) -> usize {
        self.pos
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }

    fn truncated(&self, what: &'static str, needed: usize) -> NatNetError {
        NatNetError::Truncated {
            what,
            offset: self.pos,
            needed,
            available: self.remaining(),
        }
    }

    /// The next `n` bytes, or a `Truncated` error naming `what`.
    pub(crate) fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], NatNetError> {
        let end = self
            .pos
            .checked_add(n)
            .ok_or_else(|| self.truncated(what, n))?;
        let bytes = self
            .buf
            .get(self.pos..end)
            .ok_or_else(|| self.truncated(what, n))?;
        self.pos = end;
        Ok(bytes)
    }

    pub(crate) fn skip(&mut self, n: usize, what: &'static str) -> Result<(), NatNetError> {
        self.take(n, what).map(|_| ())
    }

    pub(crate) fn array<const N: usize>(
        &mut self,
        what: &'static str,
    ) -> Result<[u8; N], NatNetError> {
        let bytes = self.take(N, what)?;
        // `take` returned exactly N bytes, so the conversion cannot fail; map it anyway rather
        // than unwrap, to keep this path free of panics by construction.
        bytes.try_into().map_err(|_| self.truncated(what, N))
    }

    pub(crate) fn u8(&mut self, what: &'static str) -> Result<u8, NatNetError> {
        Ok(self.array::<1>(what)?[0])
    }

    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16, NatNetError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, NatNetError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn i32(&mut self, what: &'static str) -> Result<i32, NatNetError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn u64(&mut self, what: &'static str) -> Result<u64, NatNetError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn f32(&mut self, what: &'static str) -> Result<f32, NatNetError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64, NatNetError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn vec3(&mut self, what: &'static str) -> Result<[f32; 3], NatNetError> {
        let b: [u8; 12] = self.array(what)?;
        Ok([le_f32(&b, 0), le_f32(&b, 4), le_f32(&b, 8)])
    }

    pub(crate) fn quat(&mut self, what: &'static str) -> Result<[f32; 4], NatNetError> {
        let b: [u8; 16] = self.array(what)?;
        Ok([le_f32(&b, 0), le_f32(&b, 4), le_f32(&b, 8), le_f32(&b, 12)])
    }

    /// A NUL-terminated string; the cursor moves past the NUL. A string that runs to the end of
    /// the payload without a NUL is an error (OptiTrack's client would silently overrun).
    pub(crate) fn cstr(&mut self, what: &'static str) -> Result<&'a [u8], NatNetError> {
        let rest = self.buf.get(self.pos..).unwrap_or_default();
        let len = rest
            .iter()
            .position(|&b| b == 0)
            .ok_or(NatNetError::UnterminatedString {
                what,
                offset: self.pos,
            })?;
        let s = self.take(len, what)?;
        self.skip(1, what)?;
        Ok(s)
    }

    /// A NUL-terminated string decoded as UTF-8, invalid sequences replaced.
    pub(crate) fn string(&mut self, what: &'static str) -> Result<String, NatNetError> {
        Ok(String::from_utf8_lossy(self.cstr(what)?).into_owned())
    }

    /// An `int32` element count. Negative counts are errors, and so is a count whose elements
    /// (each at least `min_size` bytes) cannot fit in what is left, so a hostile count can never
    /// make us allocate more than the datagram could describe.
    pub(crate) fn count(
        &mut self,
        what: &'static str,
        min_size: usize,
    ) -> Result<usize, NatNetError> {
        let at = self.pos;
        let raw = self.i32(what)?;
        let count = usize::try_from(raw).map_err(|_| NatNetError::NegativeCount {
            what,
            offset: at,
            count: raw,
        })?;
        let needed = count.saturating_mul(min_size);
        if needed > self.remaining() {
            return Err(self.truncated(what, needed));
        }
        Ok(count)
    }
}

/// Little-endian f32 at `at` in a fixed array whose length the caller has already checked.
fn le_f32<const N: usize>(b: &[u8; N], at: usize) -> f32 {
    let mut word = [0u8; 4];
    if let Some(src) = b.get(at..at + 4) {
        word.copy_from_slice(src);
    }
    f32::from_le_bytes(word)
}
