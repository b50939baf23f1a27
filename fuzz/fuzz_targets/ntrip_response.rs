//! A caster's reply to the NTRIP client, in arbitrary chunks: the handshake, then the body
//! decoder (chunked for v2) it hands over to.
#![no_main]
use libfuzzer_sys::fuzz_target;
use parcelgcs_fuzz::chunked;
use parcelgcs_protocols::ntrip::{BodyDecoder, ChunkedDecoder, Handshake};

fuzz_target!(|data: &[u8]| {
    let (chunk, reply) = chunked(data);
    let mut handshake = Handshake::new();
    let mut body: Option<BodyDecoder> = None;
    let mut out = Vec::new();
    for part in reply.chunks(chunk) {
        if let Some(b) = body.as_mut() {
            if b.decode(part, &mut out).is_err() {
                break;
            }
            continue;
        }
        match handshake.push(part) {
            Ok(Some(connected)) => body = Some(connected.body),
            Ok(None) => {}
            Err(_) => break,
        }
    }
    let _ = ChunkedDecoder::default().decode(reply, &mut Vec::new());
});
