//! MAVLink GPS_RTCM_DATA (message 233): cutting RTCM frames into 180-byte messages for the
//! vehicle, and putting them back together the way PX4 does.
//!
//! The rules (MAVLink common.xml, GPS_RTCM_DATA `flags`; PX4 `src/lib/gnss/rtcm.cpp`,
//! `GpsRtcmMessageAssembler` and `GpsRtcmMessageFragmenter`; QGroundControl
//! `src/GPS/RTCM/RTCMMavlink.cc`, `RTCMMavlink::pack`):
//!
//! - `flags` bit 0: fragmented; bits 1–2: fragment id (0..=3); bits 3–7: sequence id (0..=31).
//! - A frame of at most 180 bytes goes in one message with the fragmented bit clear.
//! - 181 to 720 bytes go in up to four fragments sharing one sequence id. The receiver knows the
//!   buffer is complete when all four fragments are there, or when the first fragment shorter than
//!   180 bytes has arrived with every lower one: so a length that is an exact multiple of 180 and
//!   below 720 (360, 540) ends with a zero-length fragment. MAVROS and MAVSDK omit it, and PX4 then
//!   holds the message until the next sequence id throws it away.
//! - Longer data (only possible when the caller passes more than one frame, or a frame of up to
//!   1029 bytes) goes as QGroundControl sends it: consecutive unfragmented 180-byte chunks, one
//!   sequence id each. PX4 hands each chunk to the GPS driver at once, and the driver's RTCM parser
//!   rebuilds the frame from the byte stream, so the receiver's output must go through a
//!   [`super::Framer`] too (the simulated vehicle does exactly that).
//!
//! The sequence id advances by one per fragmented message and per unfragmented chunk, as in QGC.
//!
//! [`Reassembler`] follows PX4's assembler: unfragmented messages are delivered at once; a fragment
//! with a new sequence id drops any partial buffer; a partial buffer older than 1 s is dropped; a
//! fragment that contradicts the known end of the buffer drops it. One deliberate difference: a
//! `len` above 180 is rejected here, where PX4's MAVLink receiver would silently clip it to 180.

use std::time::Duration;

use mavlink::dialects::common::GPS_RTCM_DATA_DATA;
use thiserror::Error;

/// Payload bytes of one GPS_RTCM_DATA (the `data` field's size in common.xml).
pub const FRAGMENT_LEN: usize = 180;
/// Fragments in one reassembly buffer (the 2-bit fragment id).
pub const MAX_FRAGMENTS: usize = 4;
/// The longest data sent as fragments: 4 x 180.
pub const MAX_FRAGMENTED_LEN: usize = FRAGMENT_LEN * MAX_FRAGMENTS;
/// Sequence ids wrap at 32 (5 bits).
pub const SEQUENCE_MODULUS: u8 = 32;
/// A partial buffer older than this is dropped (PX4 `GPS_RTCM_FRAGMENT_TIMEOUT_US`, 1 s).
pub const FRAGMENT_TIMEOUT: Duration = Duration::from_secs(1);

/// The decoded `flags` byte of a GPS_RTCM_DATA.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flags {
    /// Bit 0.
    pub fragmented: bool,
    /// Bits 1–2, 0..=3.
    pub fragment_id: u8,
    /// Bits 3–7, 0..=31.
    pub sequence: u8,
}

impl Flags {
    /// Splits a `flags` byte.
    pub fn from_byte(flags: u8) -> Self {
        Self {
            fragmented: flags & 1 != 0,
            fragment_id: (flags >> 1) & 0x03,
            sequence: flags >> 3,
        }
    }

    /// Packs the flags; out-of-range ids are masked to their bit widths. An unfragmented message
    /// carries fragment id 0 (as QGC and PX4 send it).
    pub fn to_byte(self) -> u8 {
        let fragment = if self.fragmented {
            ((self.fragment_id & 0x03) << 1) | 1
        } else {
            0
        };
        ((self.sequence & 0x1F) << 3) | fragment
    }
}

fn message(flags: Flags, chunk: &[u8]) -> GPS_RTCM_DATA_DATA {
    let mut data = [0u8; FRAGMENT_LEN];
    let n = chunk.len().min(FRAGMENT_LEN);
    if let (Some(dst), Some(src)) = (data.get_mut(..n), chunk.get(..n)) {
        dst.copy_from_slice(src);
    }
    GPS_RTCM_DATA_DATA {
        flags: flags.to_byte(),
        // n <= 180, always fits a u8.
        len: n as u8,
        data,
    }
}

/// Cuts data into GPS_RTCM_DATA messages and keeps the sequence id between calls.
#[derive(Debug, Clone, Default)]
pub struct Fragmenter {
    next_sequence: u8,
}

impl Fragmenter {
    /// A fragmenter whose first sequence id is 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// A fragmenter whose first sequence id is `sequence` (masked to 5 bits).
    pub fn starting_at(sequence: u8) -> Self {
        Self {
            next_sequence: sequence % SEQUENCE_MODULUS,
        }
    }

    /// The sequence id the next message will carry.
    pub fn next_sequence(&self) -> u8 {
        self.next_sequence
    }

    /// How many messages `len` bytes become: 0 for nothing, 1 up to 180, the fragments plus a
    /// terminator for 360 and 540, 4 for 720, one per 180-byte chunk above 720.
    pub fn message_count(len: usize) -> usize {
        match len {
            0 => 0,
            1..=FRAGMENT_LEN => 1,
            n if n <= MAX_FRAGMENTED_LEN => {
                let full = n.div_ceil(FRAGMENT_LEN);
                if n.is_multiple_of(FRAGMENT_LEN) && n < MAX_FRAGMENTED_LEN {
                    full + 1
                } else {
                    full
                }
            }
            n => n.div_ceil(FRAGMENT_LEN),
        }
    }

    /// The messages carrying `data` (one RTCM frame, normally), in sending order. Nothing is sent
    /// for empty data.
    pub fn fragment<'a>(&mut self, data: &'a [u8]) -> Fragments<'a> {
        let count = Self::message_count(data.len());
        let mode = match data.len() {
            0..=FRAGMENT_LEN => Mode::Single,
            n if n <= MAX_FRAGMENTED_LEN => Mode::Fragmented,
            _ => Mode::Chunked,
        };
        let first_sequence = self.next_sequence;
        let used = match mode {
            Mode::Single | Mode::Fragmented => usize::from(count > 0),
            Mode::Chunked => count,
        };
        self.next_sequence =
            ((usize::from(first_sequence) + used) % usize::from(SEQUENCE_MODULUS)) as u8;
        Fragments {
            data,
            mode,
            first_sequence,
            index: 0,
            count,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Single,
    Fragmented,
    Chunked,
}

/// The messages of one [`Fragmenter::fragment`] call.
#[derive(Debug, Clone)]
pub struct Fragments<'a> {
    data: &'a [u8],
    mode: Mode,
    first_sequence: u8,
    index: usize,
    count: usize,
}

impl Iterator for Fragments<'_> {
    type Item = GPS_RTCM_DATA_DATA;

    fn next(&mut self) -> Option<Self::Item> {
        if self.index >= self.count {
            return None;
        }
        let i = self.index;
        self.index += 1;
        let start = (i * FRAGMENT_LEN).min(self.data.len());
        let end = (start + FRAGMENT_LEN).min(self.data.len());
        let chunk = self.data.get(start..end).unwrap_or_default();
        let flags = match self.mode {
            Mode::Single => Flags {
                fragmented: false,
                fragment_id: 0,
                sequence: self.first_sequence,
            },
            // i < 4 here: at most 4 messages in this mode, the terminator included.
            Mode::Fragmented => Flags {
                fragmented: true,
                fragment_id: i as u8,
                sequence: self.first_sequence,
            },
            Mode::Chunked => Flags {
                fragmented: false,
                fragment_id: 0,
                sequence: ((usize::from(self.first_sequence) + i) % usize::from(SEQUENCE_MODULUS))
                    as u8,
            },
        };
        Some(message(flags, chunk))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = self.count - self.index;
        (left, Some(left))
    }
}

impl ExactSizeIterator for Fragments<'_> {}

/// Why the reassembler dropped a message (and any partial buffer with it).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ReassemblyError {
    /// `len` is larger than the 180-byte data field.
    #[error("gps_rtcm_data len {len} exceeds the {max}-byte data field")]
    LengthTooLong { len: u8, max: usize },
    /// A fragment beyond the fragment already known to be the last.
    #[error("fragment {fragment_id} arrived after fragment {last} ended sequence {sequence}")]
    FragmentAfterEnd {
        sequence: u8,
        fragment_id: u8,
        last: u8,
    },
    /// A short fragment before the known last one, or while a later fragment is buffered: the
    /// buffer's end would be ambiguous.
    #[error("short fragment {fragment_id} contradicts the end of sequence {sequence}")]
    ShortFragmentBeforeEnd { sequence: u8, fragment_id: u8 },
}

/// Counters of a [`Reassembler`], for the simulated vehicle's telemetry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReassemblerStats {
    /// Messages received.
    pub messages: u64,
    /// Buffers delivered (unfragmented messages included).
    pub delivered: u64,
    /// Bytes delivered.
    pub delivered_bytes: u64,
    /// Messages refused with an error.
    pub rejected: u64,
    /// Partial buffers dropped because a new sequence id started, a slot was reused with other
    /// bytes, or an error reset the buffer.
    pub dropped_partials: u64,
    /// Partial buffers dropped for being older than [`FRAGMENT_TIMEOUT`].
    pub timeouts: u64,
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    data: [u8; FRAGMENT_LEN],
    len: usize,
    present: bool,
}

impl Default for Slot {
    fn default() -> Self {
        Self {
            data: [0; FRAGMENT_LEN],
            len: 0,
            present: false,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Active {
    sequence: u8,
    /// The fragment id known to end the buffer: the first short fragment, or 3.
    last: Option<u8>,
    updated: Duration,
}

/// Rebuilds RTCM data from GPS_RTCM_DATA messages by PX4's rules. Time is a parameter: `now` is
/// any monotonic clock reading (the simulation's time).
#[derive(Debug, Clone, Default)]
pub struct Reassembler {
    slots: [Slot; MAX_FRAGMENTS],
    active: Option<Active>,
    out: Vec<u8>,
    stats: ReassemblerStats,
}

impl Reassembler {
    /// An empty reassembler.
    pub fn new() -> Self {
        Self::default()
    }

    /// The counters so far.
    pub fn stats(&self) -> ReassemblerStats {
        self.stats
    }

    /// Takes one message; returns the complete data when this message completes a buffer.
    pub fn push(
        &mut self,
        msg: &GPS_RTCM_DATA_DATA,
        now: Duration,
    ) -> Result<Option<&[u8]>, ReassemblyError> {
        self.stats.messages += 1;
        let len = usize::from(msg.len);
        let flags = Flags::from_byte(msg.flags);
        let Some(data) = msg.data.get(..len) else {
            self.stats.rejected += 1;
            self.drop_partial();
            return Err(ReassemblyError::LengthTooLong {
                len: msg.len,
                max: FRAGMENT_LEN,
            });
        };

        if !flags.fragmented {
            self.drop_partial();
            self.out.clear();
            self.out.extend_from_slice(data);
            return Ok(Some(self.deliver()));
        }

        if let Some(active) = self.active
            && now > active.updated + FRAGMENT_TIMEOUT
        {
            self.stats.timeouts += 1;
            self.clear();
        }
        if self.active.is_none_or(|a| a.sequence != flags.sequence) {
            self.drop_partial();
            self.active = Some(Active {
                sequence: flags.sequence,
                last: None,
                updated: now,
            });
        }
        let id = flags.fragment_id;
        let short = len < FRAGMENT_LEN;
        let last = self.active.and_then(|a| a.last);
        if let Some(last) = last {
            if id > last {
                self.reject();
                return Err(ReassemblyError::FragmentAfterEnd {
                    sequence: flags.sequence,
                    fragment_id: id,
                    last,
                });
            }
            if id < last && short {
                self.reject();
                return Err(ReassemblyError::ShortFragmentBeforeEnd {
                    sequence: flags.sequence,
                    fragment_id: id,
                });
            }
        }
        let later_present = self
            .slots
            .iter()
            .skip(usize::from(id) + 1)
            .any(|s| s.present);
        if short && later_present {
            self.reject();
            return Err(ReassemblyError::ShortFragmentBeforeEnd {
                sequence: flags.sequence,
                fragment_id: id,
            });
        }
        if let Some(slot) = self.slots.get(usize::from(id))
            && slot.present
            && slot.data.get(..slot.len) != Some(data)
        {
            // The same slot with other bytes: the sender restarted this sequence id. Start over
            // with this fragment, as PX4 does.
            self.drop_partial();
            self.active = Some(Active {
                sequence: flags.sequence,
                last: None,
                updated: now,
            });
        }
        if let Some(slot) = self.slots.get_mut(usize::from(id)) {
            if let Some(dst) = slot.data.get_mut(..len) {
                dst.copy_from_slice(data);
            }
            slot.len = len;
            slot.present = true;
        }
        if let Some(active) = self.active.as_mut() {
            active.updated = now;
            if short || usize::from(id) == MAX_FRAGMENTS - 1 {
                active.last = Some(id);
            }
        }
        let end = usize::from(self.active.and_then(|a| a.last).unwrap_or(3));
        let complete = self.slots.iter().take(end + 1).all(|s| s.present);
        if !complete {
            return Ok(None);
        }
        self.out.clear();
        for slot in self.slots.iter().take(end + 1) {
            self.out
                .extend_from_slice(slot.data.get(..slot.len).unwrap_or_default());
        }
        self.clear();
        Ok(Some(self.deliver()))
    }

    fn deliver(&mut self) -> &[u8] {
        self.stats.delivered += 1;
        self.stats.delivered_bytes += self.out.len() as u64;
        &self.out
    }

    fn reject(&mut self) {
        self.stats.rejected += 1;
        self.drop_partial();
    }

    /// Drops the partial buffer, counting it if it held anything.
    fn drop_partial(&mut self) {
        if self.slots.iter().any(|s| s.present) {
            self.stats.dropped_partials += 1;
        }
        self.clear();
    }

    fn clear(&mut self) {
        for slot in &mut self.slots {
            slot.present = false;
            slot.len = 0;
        }
        self.active = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(n: usize) -> Vec<u8> {
        (0..n).map(|i| (i * 7 + 3) as u8).collect()
    }

    #[test]
    fn message_counts_match_px4_at_the_boundaries() {
        let cases = [
            (0, 0),
            (1, 1),
            (179, 1),
            (180, 1),
            (181, 2),
            (360, 3),
            (361, 3),
            (540, 4),
            (719, 4),
            (720, 4),
            (721, 5),
            (1029, 6),
        ];
        for (len, count) in cases {
            assert_eq!(Fragmenter::message_count(len), count, "{len} bytes");
            assert_eq!(Fragmenter::new().fragment(&bytes(len)).len(), count);
        }
    }

    #[test]
    fn a_360_byte_frame_ends_with_an_empty_fragment_2() {
        let data = bytes(360);
        let msgs: Vec<_> = Fragmenter::starting_at(5).fragment(&data).collect();
        let flags: Vec<_> = msgs.iter().map(|m| (m.flags, m.len)).collect();
        // sequence 5 << 3 = 0x28; fragmented bit 1; fragment ids 0, 1, 2 in bits 1-2.
        assert_eq!(flags, vec![(0x29, 180), (0x2B, 180), (0x2D, 0)]);
    }

    #[test]
    fn fragments_in_any_order_reassemble() {
        let data = bytes(500);
        let msgs: Vec<_> = Fragmenter::new().fragment(&data).collect();
        let mut r = Reassembler::new();
        let t = Duration::ZERO;
        assert_eq!(r.push(&msgs[2], t).unwrap(), None);
        assert_eq!(r.push(&msgs[0], t).unwrap(), None);
        assert_eq!(r.push(&msgs[1], t).unwrap(), Some(&data[..]));
    }

    #[test]
    fn a_360_byte_frame_without_terminator_is_held_then_dropped() {
        let data = bytes(360);
        let msgs: Vec<_> = Fragmenter::new().fragment(&data).collect();
        let mut r = Reassembler::new();
        let t = Duration::ZERO;
        assert_eq!(r.push(&msgs[0], t).unwrap(), None);
        assert_eq!(
            r.push(&msgs[1], t).unwrap(),
            None,
            "two full fragments: maybe more"
        );
        let next: Vec<_> = Fragmenter::starting_at(1).fragment(&bytes(10)).collect();
        assert_eq!(r.push(&next[0], t).unwrap(), Some(&bytes(10)[..]));
        assert_eq!(r.stats().dropped_partials, 1);
    }

    #[test]
    fn a_stale_partial_buffer_times_out() {
        let data = bytes(400);
        let msgs: Vec<_> = Fragmenter::new().fragment(&data).collect();
        let mut r = Reassembler::new();
        assert_eq!(r.push(&msgs[0], Duration::ZERO).unwrap(), None);
        let late = FRAGMENT_TIMEOUT + Duration::from_millis(1);
        assert_eq!(r.push(&msgs[1], late).unwrap(), None);
        assert_eq!(r.push(&msgs[2], late).unwrap(), None, "fragment 0 expired");
        assert_eq!(r.stats().timeouts, 1);
    }

    #[test]
    fn a_fragment_past_the_known_end_is_rejected() {
        let data = bytes(200);
        let msgs: Vec<_> = Fragmenter::new().fragment(&data).collect();
        let mut r = Reassembler::new();
        assert_eq!(r.push(&msgs[1], Duration::ZERO).unwrap(), None);
        let mut extra = msgs[1].clone();
        extra.flags = Flags {
            fragmented: true,
            fragment_id: 2,
            sequence: 0,
        }
        .to_byte();
        assert!(matches!(
            r.push(&extra, Duration::ZERO),
            Err(ReassemblyError::FragmentAfterEnd { last: 1, .. })
        ));
    }

    #[test]
    fn an_oversized_len_is_rejected() {
        let mut msg = Fragmenter::new().fragment(&bytes(10)).next().unwrap();
        msg.len = 181;
        assert!(matches!(
            Reassembler::new().push(&msg, Duration::ZERO),
            Err(ReassemblyError::LengthTooLong { len: 181, .. })
        ));
    }
}
