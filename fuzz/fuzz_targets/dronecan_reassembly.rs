//! CAN frames from the bus into the DroneCAN reassembler (per-source sessions, tail bytes,
//! transfer CRC, timeouts) and the message decoders on what it completes. Each record of the
//! input is 4 bytes of identifier, 1 byte of length/flags, 1 byte of elapsed milliseconds and up
//! to 8 data bytes.
#![no_main]
use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use parcelgcs_protocols::dronecan::{
    CanFrame, Message, Reassembler, ReassemblerConfig, known_signature,
};

fuzz_target!(|data: &[u8]| {
    let mut r = Reassembler::new(
        ReassemblerConfig {
            max_sessions: 16,
            ..ReassemblerConfig::default()
        },
        known_signature,
    );
    let mut now = Duration::ZERO;
    let mut rest = data;
    while rest.len() >= 6 {
        let id = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]) & 0x1FFF_FFFF;
        let len = usize::from(rest[4] & 0x0F).min(8);
        now += Duration::from_millis(u64::from(rest[5]));
        let body = &rest[6..];
        let take = len.min(body.len());
        if let Ok(frame) = CanFrame::new(id, rest[4] & 0x80 == 0, &body[..take]) {
            if let Ok(Some(transfer)) = r.push(&frame, now) {
                let _ = Message::decode(&transfer);
            }
        }
        rest = &body[take..];
    }
});
