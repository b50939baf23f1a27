//! The MAVLink byte stream as the vehicle link reads it (a serial port in arbitrary chunks, with
//! and without a signing key), and the same bytes as one UDP datagram.
#![no_main]
use libfuzzer_sys::fuzz_target;
use parcelgcs_fuzz::chunked;
use parcelgcs_protocols::mav::{Framer, SigningKey};

fuzz_target!(|data: &[u8]| {
    let (chunk, stream) = chunked(data);
    let signing = (chunk % 2 == 0).then(|| SigningKey {
        key: [0x5A; 32],
        link_id: 1,
        accept_unsigned: chunk % 4 == 0,
    });
    let mut framer = Framer::new(signing);
    for part in stream.chunks(chunk) {
        framer.push(part);
        while framer.next_frame().is_some() {}
    }
    let _ = Framer::new(None).decode_datagram(stream);
});
