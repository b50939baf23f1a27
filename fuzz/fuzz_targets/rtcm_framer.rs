//! The RTCM3 framer over a byte stream read in arbitrary chunks, and the station-position decoder on
//! every frame it yields.
#![no_main]
use libfuzzer_sys::fuzz_target;
use parcelgcs_fuzz::chunked;
use parcelgcs_protocols::rtcm::Framer;
use parcelgcs_protocols::rtcm::messages::StationArp;

fuzz_target!(|data: &[u8]| {
    let (chunk, stream) = chunked(data);
    let mut framer = Framer::new();
    for part in stream.chunks(chunk) {
        framer.push(part);
        while let Some(frame) = framer.next_frame() {
            let _ = frame.message_type();
            let _ = StationArp::decode(frame.payload());
        }
    }
});
