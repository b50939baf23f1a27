//! The DSDL bit stream: fields packed back to back with no padding.
//!
//! DroneCAN's serialisation (DSDL v0, as libuavcan and pydronecan implement it) writes each
//! field of `n` bits as its little-endian bytes, the last byte holding only the `n % 8` high
//! bits of the value, and feeds those chunks into the stream most significant bit first. So an
//! `uint11` of value `0x5A3` becomes the 8 bits `0xA3` followed by the 3 bits `0b101`.

use super::messages::DecodeError;

/// Writes DSDL fields into bytes; the last byte is zero-padded.
#[derive(Debug, Default)]
pub(crate) struct BitWriter {
    buf: Vec<u8>,
    bits: usize,
}

impl BitWriter {
    pub(crate) fn with_capacity(bytes: usize) -> Self {
        Self {
            buf: Vec::with_capacity(bytes),
            bits: 0,
        }
    }

    /// Appends the `n` (≤ 8) low bits of `chunk`, most significant first.
    fn put_chunk(&mut self, chunk: u8, n: u32) {
        debug_assert!(n <= 8);
        if n == 0 {
            return;
        }
        let chunk = u16::from(chunk) & ((1u16 << n) - 1);
        let offset = (self.bits % 8) as u32;
        if offset == 0 {
            self.buf.push(0);
        }
        // Left-align the chunk in a 16-bit window starting at the current byte.
        let window = chunk << (16 - offset - n);
        let hi = (window >> 8) as u8;
        let lo = (window & 0xFF) as u8;
        if let Some(last) = self.buf.last_mut() {
            *last |= hi;
        }
        if offset + n > 8 {
            self.buf.push(lo);
        }
        self.bits += n as usize;
    }

    /// Appends an unsigned field of `n` (≤ 64) bits.
    pub(crate) fn put_unsigned(&mut self, value: u64, n: u32) {
        let mut left = n.min(64);
        let mut v = value;
        while left > 0 {
            let take = left.min(8);
            self.put_chunk((v & 0xFF) as u8, take);
            v >>= 8;
            left -= take;
        }
    }

    pub(crate) fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads DSDL fields from bytes.
#[derive(Debug)]
pub(crate) struct BitReader<'a> {
    data: &'a [u8],
    bit: usize,
}

impl<'a> BitReader<'a> {
    pub(crate) fn new(data: &'a [u8]) -> Self {
        Self { data, bit: 0 }
    }

    pub(crate) fn remaining_bits(&self) -> usize {
        (self.data.len() * 8).saturating_sub(self.bit)
    }

    /// Reads `n` (≤ 8) bits, most significant first.
    fn take_chunk(&mut self, n: u32) -> Result<u8, DecodeError> {
        if (n as usize) > self.remaining_bits() {
            return Err(DecodeError::Truncated {
                needed_bits: self.bit + n as usize,
                available_bits: self.data.len() * 8,
            });
        }
        let byte = self.bit / 8;
        let offset = (self.bit % 8) as u32;
        let hi = u16::from(self.data.get(byte).copied().unwrap_or(0));
        let lo = u16::from(self.data.get(byte + 1).copied().unwrap_or(0));
        let window = (hi << 8) | lo;
        let chunk = (window >> (16 - offset - n)) & ((1u16 << n) - 1);
        self.bit += n as usize;
        Ok(chunk as u8)
    }

    /// Reads an unsigned field of `n` (≤ 64) bits.
    pub(crate) fn take_unsigned(&mut self, n: u32) -> Result<u64, DecodeError> {
        let mut left = n.min(64);
        let mut value = 0u64;
        let mut shift = 0u32;
        while left > 0 {
            let take = left.min(8);
            value |= u64::from(self.take_chunk(take)?) << shift;
            shift += 8;
            left -= take;
        }
        Ok(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_eleven_bit_field_puts_its_low_byte_first_and_its_high_bits_after() {
        let mut w = BitWriter::default();
        w.put_unsigned(0x5A3, 11);
        // 0xA3, then 0b101 left-aligned in the next byte.
        assert_eq!(w.into_bytes(), vec![0xA3, 0b1010_0000]);
    }

    #[test]
    fn unaligned_fields_read_back_as_written() {
        let fields = [
            (0x5A3u64, 11u32),
            (0x55, 7),
            (0x1, 1),
            (0xDEAD_BEEF, 32),
            (0x3, 2),
        ];
        let mut w = BitWriter::default();
        for (v, n) in fields {
            w.put_unsigned(v, n);
        }
        let bytes = w.into_bytes();
        let mut r = BitReader::new(&bytes);
        for (v, n) in fields {
            assert_eq!(r.take_unsigned(n).unwrap(), v);
        }
        assert!(
            r.take_unsigned(8).is_err(),
            "reading past the end is an error"
        );
    }
}
