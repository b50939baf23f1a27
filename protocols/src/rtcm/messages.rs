//! RTCM3 message bodies that an RTK base sends and that parcelgcs needs to build or read:
//! 1005/1006 (the base's antenna position) and MSM4/MSM7 observations.
//!
//! Why: the simulator's base station must emit bodies that real decoders accept (pyrtcm checks
//! every one in the tests), with realistic sizes — an MSM7 of a dozen satellites is well over the
//! 180 bytes of one GPS_RTCM_DATA. The relay reads 1005/1006 to report where the base is.
//!
//! Field layouts follow RTCM 10403.3: 1005 and 1006 in section 3.5.3 (data fields DF002, DF003,
//! DF021–DF028, DF141, DF142, DF364), the MSM header, satellite and signal data in section 3.5.12
//! (DF393–DF420). MSM values are given in their raw integer units (the caller scales them), so an
//! encoder never rounds; every value is range-checked against its field.
//!
//! Known limits: MSM bodies are encoded, not decoded (nothing in parcelgcs reads observations);
//! MSM levels other than 4 and 7 are not encoded.

use super::bits::{BitError, BitReader, BitWriter};
use super::{Constellation, MessageType};
use thiserror::Error;

/// Why a message body could not be built or read.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum MessageError {
    /// A field does not fit or the body is short.
    #[error(transparent)]
    Bits(#[from] BitError),
    /// The body carries another message number.
    #[error("expected message {expected}, body carries {found}")]
    WrongMessage { expected: &'static str, found: u16 },
    /// An MSM satellite or signal id outside its mask.
    #[error("msm {what} id {id} is outside 1..={max}")]
    BadId { what: &'static str, id: u8, max: u8 },
    /// Satellite or signal ids not strictly increasing, or a cell for an absent satellite or
    /// signal, or cells out of order.
    #[error("msm {what} list is not strictly increasing or names an absent id")]
    Unordered { what: &'static str },
    /// More cells than the MSM cell mask can hold (RTCM 10403.3 caps satellites x signals at 64).
    #[error("msm with {satellites} satellites and {signals} signals exceeds 64 cells")]
    TooManyCells { satellites: usize, signals: usize },
    /// MSM level not supported by this encoder.
    #[error("msm level {level} is not supported (only 4 and 7)")]
    UnsupportedLevel { level: u8 },
}

/// Resolution of the ECEF coordinates and antenna height of 1005/1006 (DF025–DF028): 0.1 mm.
const ARP_UNIT_M: f64 = 0.0001;

/// Messages 1005 and 1006: the base station's antenna reference point in ECEF.
#[derive(Debug, Clone, PartialEq)]
pub struct StationArp {
    /// DF003, 12 bits.
    pub station_id: u16,
    /// DF021: ITRF realisation year, 6 bits (0 when unused, as most receivers send).
    pub itrf_year: u8,
    /// DF022–DF024: the constellations the station serves.
    pub gps: bool,
    pub glonass: bool,
    pub galileo: bool,
    /// DF141: false for a physical station, true for a non-physical (VRS) one.
    pub non_physical: bool,
    /// DF142.
    pub single_receiver_oscillator: bool,
    /// DF364, 2 bits.
    pub quarter_cycle: u8,
    /// DF025–DF027 in metres; encoded to 0.1 mm.
    pub ecef_m: [f64; 3],
    /// DF028 in metres; `Some` makes it a 1006.
    pub antenna_height_m: Option<f64>,
}

fn to_units(m: f64) -> Result<i64, BitError> {
    let units = (m / ARP_UNIT_M).round();
    // 38-bit signed range; anything beyond (or a NaN) is refused by the writer's range check.
    if units.is_finite() && units.abs() < 9.3e18 {
        Ok(units as i64)
    } else {
        Err(BitError::OutOfRange {
            value: i128::MAX,
            width: 38,
            kind: "signed",
        })
    }
}

impl StationArp {
    /// The message number this value encodes to.
    pub fn message_number(&self) -> u16 {
        if self.antenna_height_m.is_some() {
            1006
        } else {
            1005
        }
    }

    /// The message body (to be framed with [`super::encode_frame`]): 19 bytes for 1005, 21 for
    /// 1006.
    pub fn encode(&self) -> Result<Vec<u8>, MessageError> {
        let mut w = BitWriter::new();
        w.put_u(u64::from(self.message_number()), 12)?;
        w.put_u(u64::from(self.station_id), 12)?;
        w.put_u(u64::from(self.itrf_year), 6)?;
        w.put_bool(self.gps);
        w.put_bool(self.glonass);
        w.put_bool(self.galileo);
        w.put_bool(self.non_physical);
        w.put_i(to_units(self.ecef_m[0])?, 38)?;
        w.put_bool(self.single_receiver_oscillator);
        w.put_bool(false); // DF001: reserved
        w.put_i(to_units(self.ecef_m[1])?, 38)?;
        w.put_u(u64::from(self.quarter_cycle), 2)?;
        w.put_i(to_units(self.ecef_m[2])?, 38)?;
        if let Some(h) = self.antenna_height_m {
            let units = to_units(h)?;
            let units = u64::try_from(units).map_err(|_| BitError::OutOfRange {
                value: i128::from(units),
                width: 16,
                kind: "unsigned",
            })?;
            w.put_u(units, 16)?;
        }
        Ok(w.into_bytes())
    }

    /// Reads a 1005 or 1006 body.
    pub fn decode(payload: &[u8]) -> Result<Self, MessageError> {
        let mut r = BitReader::new(payload);
        let number = r.get_u(12)? as u16;
        let with_height = match MessageType::from_number(number) {
            MessageType::StationArp => false,
            MessageType::StationArpWithHeight => true,
            _ => {
                return Err(MessageError::WrongMessage {
                    expected: "1005 or 1006",
                    found: number,
                });
            }
        };
        let station_id = r.get_u(12)? as u16;
        let itrf_year = r.get_u(6)? as u8;
        let gps = r.get_bool()?;
        let glonass = r.get_bool()?;
        let galileo = r.get_bool()?;
        let non_physical = r.get_bool()?;
        let x = r.get_i(38)?;
        let single_receiver_oscillator = r.get_bool()?;
        let _reserved = r.get_bool()?;
        let y = r.get_i(38)?;
        let quarter_cycle = r.get_u(2)? as u8;
        let z = r.get_i(38)?;
        let antenna_height_m = if with_height {
            Some(r.get_u(16)? as f64 * ARP_UNIT_M)
        } else {
            None
        };
        Ok(Self {
            station_id,
            itrf_year,
            gps,
            glonass,
            galileo,
            non_physical,
            single_receiver_oscillator,
            quarter_cycle,
            ecef_m: [
                x as f64 * ARP_UNIT_M,
                y as f64 * ARP_UNIT_M,
                z as f64 * ARP_UNIT_M,
            ],
            antenna_height_m,
        })
    }
}

/// Satellite data of an MSM (RTCM 10403.3, table 3.5-79), raw units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MsmSatellite {
    /// Position in the satellite mask, 1..=64 (the PRN for GPS).
    pub id: u8,
    /// DF397: integer milliseconds of the rough range, 8 bits (255 = invalid).
    pub rough_range_ms: u8,
    /// DF419 / extended satellite information, 4 bits (MSM7 only; the GLONASS frequency
    /// channel + 7 for GLONASS).
    pub extended_info: u8,
    /// DF398: rough range modulo 1 ms in 2^-10 ms, 10 bits.
    pub rough_range_mod_ms: u16,
    /// DF399: rough phase-range rate in m/s, 14-bit signed (MSM7 only).
    pub rough_phase_range_rate: i16,
}

/// Signal data of one cell of an MSM (RTCM 10403.3, tables 3.5-86 and 3.5-91), raw units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MsmCell {
    /// The satellite id of the cell.
    pub satellite: u8,
    /// The signal id of the cell, 1..=32.
    pub signal: u8,
    /// MSM4 DF400 (15-bit signed, 2^-24 ms) or MSM7 DF405 (20-bit signed, 2^-29 ms).
    pub fine_pseudorange: i32,
    /// MSM4 DF401 (22-bit signed, 2^-29 ms) or MSM7 DF406 (24-bit signed, 2^-31 ms).
    pub fine_phase_range: i32,
    /// MSM4 DF402 (4 bits) or MSM7 DF407 (10 bits).
    pub lock_time: u16,
    /// DF420.
    pub half_cycle: bool,
    /// MSM4 DF403 (6 bits, dB-Hz) or MSM7 DF408 (10 bits, 2^-4 dB-Hz).
    pub cnr: u16,
    /// MSM7 DF404: fine phase-range rate, 15-bit signed, 0.0001 m/s.
    pub fine_phase_range_rate: i16,
}

/// A multiple signal message (MSM4 or MSM7) of one constellation, in raw units.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Msm {
    pub constellation: Constellation,
    /// 4 or 7.
    pub level: u8,
    /// DF003, 12 bits.
    pub station_id: u16,
    /// The 30-bit epoch time: time of week in ms for GPS (DF004), Galileo (DF248) and BeiDou
    /// (DF427); for GLONASS the day of week (DF416, 3 bits) above the 27-bit time of day in ms
    /// (DF034).
    pub epoch_time: u32,
    /// DF393: more MSMs of the same epoch follow.
    pub multiple_message: bool,
    /// DF409, 3 bits.
    pub iods: u8,
    /// DF411, 2 bits.
    pub clock_steering: u8,
    /// DF412, 2 bits.
    pub external_clock: u8,
    /// DF417.
    pub smoothing: bool,
    /// DF418, 3 bits.
    pub smoothing_interval: u8,
    /// Satellites in increasing id order.
    pub satellites: Vec<MsmSatellite>,
    /// Signal ids (1..=32) in increasing order: the signal mask.
    pub signals: Vec<u8>,
    /// Cells in satellite-major, then signal order; a satellite may lack some signals.
    pub cells: Vec<MsmCell>,
}

fn strictly_increasing(ids: impl Iterator<Item = u8>) -> bool {
    let mut last = 0u8;
    for id in ids {
        if id <= last {
            return false;
        }
        last = id;
    }
    true
}

impl Msm {
    /// The message number this value encodes to.
    pub fn message_number(&self) -> u16 {
        self.constellation.msm_base() + u16::from(self.level)
    }

    /// The message body (to be framed with [`super::encode_frame`]).
    pub fn encode(&self) -> Result<Vec<u8>, MessageError> {
        let msm7 = match self.level {
            4 => false,
            7 => true,
            level => return Err(MessageError::UnsupportedLevel { level }),
        };
        for s in &self.satellites {
            if !(1..=64).contains(&s.id) {
                return Err(MessageError::BadId {
                    what: "satellite",
                    id: s.id,
                    max: 64,
                });
            }
        }
        for &sig in &self.signals {
            if !(1..=32).contains(&sig) {
                return Err(MessageError::BadId {
                    what: "signal",
                    id: sig,
                    max: 32,
                });
            }
        }
        if !strictly_increasing(self.satellites.iter().map(|s| s.id)) {
            return Err(MessageError::Unordered { what: "satellite" });
        }
        if !strictly_increasing(self.signals.iter().copied()) {
            return Err(MessageError::Unordered { what: "signal" });
        }
        let (nsat, nsig) = (self.satellites.len(), self.signals.len());
        if nsat * nsig > 64 {
            return Err(MessageError::TooManyCells {
                satellites: nsat,
                signals: nsig,
            });
        }
        // The cell mask, satellite-major; cells must come in the same order.
        let mut cell_mask = vec![false; nsat * nsig];
        let mut last_index: Option<usize> = None;
        for c in &self.cells {
            let si = self.satellites.iter().position(|s| s.id == c.satellite);
            let gi = self.signals.iter().position(|&g| g == c.signal);
            let (Some(si), Some(gi)) = (si, gi) else {
                return Err(MessageError::Unordered { what: "cell" });
            };
            let index = si * nsig + gi;
            if last_index.is_some_and(|l| index <= l) {
                return Err(MessageError::Unordered { what: "cell" });
            }
            last_index = Some(index);
            if let Some(slot) = cell_mask.get_mut(index) {
                *slot = true;
            }
        }

        let mut w = BitWriter::new();
        w.put_u(u64::from(self.message_number()), 12)?;
        w.put_u(u64::from(self.station_id), 12)?;
        w.put_u(u64::from(self.epoch_time), 30)?;
        w.put_bool(self.multiple_message);
        w.put_u(u64::from(self.iods), 3)?;
        w.put_u(0, 7)?; // DF001: reserved
        w.put_u(u64::from(self.clock_steering), 2)?;
        w.put_u(u64::from(self.external_clock), 2)?;
        w.put_bool(self.smoothing);
        w.put_u(u64::from(self.smoothing_interval), 3)?;
        let sat_mask = self
            .satellites
            .iter()
            .fold(0u64, |m, s| m | (1u64 << (64 - u32::from(s.id))));
        w.put_u(sat_mask, 64)?;
        let sig_mask = self
            .signals
            .iter()
            .fold(0u64, |m, &g| m | (1u64 << (32 - u32::from(g))));
        w.put_u(sig_mask, 32)?;
        for &bit in &cell_mask {
            w.put_bool(bit);
        }
        // Satellite data, field by field across all satellites.
        for s in &self.satellites {
            w.put_u(u64::from(s.rough_range_ms), 8)?;
        }
        if msm7 {
            for s in &self.satellites {
                w.put_u(u64::from(s.extended_info), 4)?;
            }
        }
        for s in &self.satellites {
            w.put_u(u64::from(s.rough_range_mod_ms), 10)?;
        }
        if msm7 {
            for s in &self.satellites {
                w.put_i(i64::from(s.rough_phase_range_rate), 14)?;
            }
        }
        // Signal data, field by field across all cells.
        let (pr, ph, lock, cnr) = if msm7 {
            (20, 24, 10, 10)
        } else {
            (15, 22, 4, 6)
        };
        for c in &self.cells {
            w.put_i(i64::from(c.fine_pseudorange), pr)?;
        }
        for c in &self.cells {
            w.put_i(i64::from(c.fine_phase_range), ph)?;
        }
        for c in &self.cells {
            w.put_u(u64::from(c.lock_time), lock)?;
        }
        for c in &self.cells {
            w.put_bool(c.half_cycle);
        }
        for c in &self.cells {
            w.put_u(u64::from(c.cnr), cnr)?;
        }
        if msm7 {
            for c in &self.cells {
                w.put_i(i64::from(c.fine_phase_range_rate), 15)?;
            }
        }
        Ok(w.into_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> StationArp {
        StationArp {
            station_id: 2003,
            itrf_year: 0,
            gps: true,
            glonass: true,
            galileo: true,
            non_physical: false,
            single_receiver_oscillator: true,
            quarter_cycle: 0,
            ecef_m: [4_027_893.671_9, 307_045.906_4, 4_919_475.170_4],
            antenna_height_m: None,
        }
    }

    #[test]
    fn a_1005_body_is_19_bytes_and_decodes_to_itself() {
        let arp = base();
        let body = arp.encode().unwrap();
        assert_eq!(body.len(), 19, "152 bits");
        let back = StationArp::decode(&body).unwrap();
        for (a, b) in back.ecef_m.iter().zip(arp.ecef_m) {
            assert!((a - b).abs() < 0.5e-4, "0.1 mm resolution");
        }
        assert_eq!(back.station_id, 2003);
    }

    #[test]
    fn a_1006_carries_the_antenna_height() {
        let arp = StationArp {
            antenna_height_m: Some(1.5),
            ..base()
        };
        let body = arp.encode().unwrap();
        assert_eq!(body.len(), 21, "168 bits");
        let back = StationArp::decode(&body).unwrap();
        assert_eq!(back.antenna_height_m, Some(1.5));
    }

    #[test]
    fn an_msm_with_a_cell_for_an_absent_signal_is_refused() {
        let msm = Msm {
            constellation: Constellation::Gps,
            level: 7,
            station_id: 1,
            epoch_time: 0,
            multiple_message: false,
            iods: 0,
            clock_steering: 0,
            external_clock: 0,
            smoothing: false,
            smoothing_interval: 0,
            satellites: vec![MsmSatellite {
                id: 3,
                ..Default::default()
            }],
            signals: vec![2],
            cells: vec![MsmCell {
                satellite: 3,
                signal: 9,
                ..Default::default()
            }],
        };
        assert_eq!(msm.encode(), Err(MessageError::Unordered { what: "cell" }));
    }
}
