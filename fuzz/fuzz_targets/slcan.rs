//! Bytes from a CANable-style adapter into the SLCAN decoder, in arbitrary chunks.
#![no_main]
use libfuzzer_sys::fuzz_target;
use parcelgcs_fuzz::chunked;
use parcelgcs_protocols::slcan::{self, SlcanDecoder};

fuzz_target!(|data: &[u8]| {
    let (chunk, stream) = chunked(data);
    let mut dec = SlcanDecoder::new();
    for part in stream.chunks(chunk) {
        for _ in dec.feed(part) {}
    }
    let _ = slcan::parse_line(stream);
});
