//! Big-endian bit packing as RTCM3 message bodies use it: fields of 1 to 64 bits, most
//! significant bit first, signed fields in two's complement (RTCM 10403.3, section 3.3, data
//! types `bit(n)`, `uint(n)`, `int(n)`).
//!
//! Owns [`BitWriter`] (for the encoders of [`super::messages`] and the simulator's base station)
//! and [`BitReader`] (for decoding). Reading past the end is an error, never a panic.

use thiserror::Error;

/// Why a field could not be read or written.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum BitError {
    /// The body ends before the field does.
    #[error("rtcm body ends at bit {len}, field of {width} bits starts at bit {at}")]
    OutOfData { at: usize, width: u32, len: usize },
    /// A value does not fit its field.
    #[error("value {value} does not fit a {width}-bit {kind} field")]
    OutOfRange {
        value: i128,
        width: u32,
        kind: &'static str,
    },
    /// A field width outside 1..=64.
    #[error("field width {width} is outside 1..=64")]
    BadWidth { width: u32 },
}

fn check_width(width: u32) -> Result<(), BitError> {
    if (1..=64).contains(&width) {
        Ok(())
    } else {
        Err(BitError::BadWidth { width })
    }
}

/// Packs fields MSB first into bytes; the last byte is zero-padded.
#[derive(Debug, Clone, Default)]
pub struct BitWriter {
    bytes: Vec<u8>,
    bits: usize,
}

impl BitWriter {
    /// An empty writer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bits written so far.
    pub fn bit_len(&self) -> usize {
        self.bits
    }

    /// Writes the low `width` bits of `value`, checking that nothing is lost.
    pub fn put_u(&mut self, value: u64, width: u32) -> Result<(), BitError> {
        check_width(width)?;
        if width < 64 && value >> width != 0 {
            return Err(BitError::OutOfRange {
                value: i128::from(value),
                width,
                kind: "unsigned",
            });
        }
        self.put_raw(value, width);
        Ok(())
    }

    /// Writes `value` as a `width`-bit two's-complement field, checking its range.
    pub fn put_i(&mut self, value: i64, width: u32) -> Result<(), BitError> {
        check_width(width)?;
        let min = -(1i128 << (width - 1));
        let max = (1i128 << (width - 1)) - 1;
        if !(min..=max).contains(&i128::from(value)) {
            return Err(BitError::OutOfRange {
                value: i128::from(value),
                width,
                kind: "signed",
            });
        }
        let mask = if width == 64 {
            u64::MAX
        } else {
            (1u64 << width) - 1
        };
        self.put_raw(value as u64 & mask, width);
        Ok(())
    }

    /// Writes one bit.
    pub fn put_bool(&mut self, value: bool) {
        self.put_raw(u64::from(value), 1);
    }

    fn put_raw(&mut self, value: u64, width: u32) {
        for i in (0..width).rev() {
            let bit = (value >> i) & 1;
            if self.bits.is_multiple_of(8) {
                self.bytes.push(0);
            }
            if bit == 1
                && let Some(last) = self.bytes.last_mut()
            {
                *last |= 0x80 >> (self.bits % 8);
            }
            self.bits += 1;
        }
    }

    /// The packed bytes, the last one zero-padded.
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }
}

/// Reads fields MSB first from a byte slice.
#[derive(Debug, Clone)]
pub struct BitReader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> BitReader<'a> {
    /// A reader at the first bit of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, at: 0 }
    }

    /// The bit position of the next field.
    pub fn position(&self) -> usize {
        self.at
    }

    /// Bits left.
    pub fn remaining(&self) -> usize {
        (self.bytes.len() * 8).saturating_sub(self.at)
    }

    /// Reads an unsigned `width`-bit field.
    pub fn get_u(&mut self, width: u32) -> Result<u64, BitError> {
        check_width(width)?;
        if self.remaining() < width as usize {
            return Err(BitError::OutOfData {
                at: self.at,
                width,
                len: self.bytes.len() * 8,
            });
        }
        let mut value = 0u64;
        for _ in 0..width {
            let byte = self.bytes.get(self.at / 8).copied().unwrap_or(0);
            let bit = (byte >> (7 - self.at % 8)) & 1;
            value = (value << 1) | u64::from(bit);
            self.at += 1;
        }
        Ok(value)
    }

    /// Reads a two's-complement `width`-bit field.
    pub fn get_i(&mut self, width: u32) -> Result<i64, BitError> {
        let raw = self.get_u(width)?;
        if width == 64 {
            return Ok(raw as i64);
        }
        let sign = 1u64 << (width - 1);
        Ok(if raw & sign != 0 {
            (raw as i64) - (1i64 << width)
        } else {
            raw as i64
        })
    }

    /// Reads one bit.
    pub fn get_bool(&mut self) -> Result<bool, BitError> {
        Ok(self.get_u(1)? == 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_straddling_bytes_round_trip() {
        let mut w = BitWriter::new();
        w.put_u(1005, 12).unwrap();
        w.put_i(-3, 5).unwrap();
        w.put_bool(true);
        w.put_i(-(1 << 37), 38).unwrap();
        w.put_u(u64::MAX, 64).unwrap();
        assert_eq!(w.bit_len(), 12 + 5 + 1 + 38 + 64);
        let bytes = w.into_bytes();
        assert_eq!(bytes.len(), 15, "120 bits pad to 15 bytes");
        assert_eq!(
            &bytes[..2],
            &[0x3E, 0xDE],
            "1005 then the top bits of -3 (11101)"
        );
        let mut r = BitReader::new(&bytes);
        assert_eq!(r.get_u(12).unwrap(), 1005);
        assert_eq!(r.get_i(5).unwrap(), -3);
        assert!(r.get_bool().unwrap());
        assert_eq!(r.get_i(38).unwrap(), -(1 << 37));
        assert_eq!(r.get_u(64).unwrap(), u64::MAX);
        assert!(matches!(r.get_u(8), Err(BitError::OutOfData { .. })));
    }

    #[test]
    fn values_that_do_not_fit_are_refused() {
        let mut w = BitWriter::new();
        assert!(w.put_u(16, 4).is_err());
        assert!(w.put_i(8, 4).is_err());
        assert!(w.put_i(-9, 4).is_err());
        assert!(w.put_u(1, 0).is_err());
        assert_eq!(w.bit_len(), 0, "a refused field writes nothing");
    }
}
