//! A candump log file (`(ts) iface id#data` lines) as replay reads it.
#![no_main]
use libfuzzer_sys::fuzz_target;
use parcelgcs_protocols::candump;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    for _ in candump::parse_log(&text) {}
    let _ = candump::parse_frame(&text);
});
