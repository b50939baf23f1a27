//! GPS_RTCM_DATA messages (flags, len, 180 data bytes) into the reassembler that plays PX4's
//! rules, as the sim vehicle and the tests use it. Each record is flags, len, elapsed ms, then
//! up to 180 data bytes.
#![no_main]
use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use parcelgcs_protocols::mav::common::GPS_RTCM_DATA_DATA;
use parcelgcs_protocols::rtcm::gps_rtcm::Reassembler;

fuzz_target!(|data: &[u8]| {
    let mut r = Reassembler::new();
    let mut now = Duration::ZERO;
    let mut rest = data;
    while rest.len() >= 3 {
        let (flags, len) = (rest[0], rest[1]);
        now += Duration::from_millis(u64::from(rest[2]));
        let body = &rest[3..];
        let take = usize::from(len).min(180).min(body.len());
        let mut msg = GPS_RTCM_DATA_DATA {
            flags,
            len,
            data: [0; 180],
        };
        msg.data[..take].copy_from_slice(&body[..take]);
        let _ = r.push(&msg, now);
        rest = &body[take..];
    }
});
