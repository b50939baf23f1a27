//! NatNet datagrams as the mocap actor decodes them; the first byte picks the stream version.
#![no_main]
use libfuzzer_sys::fuzz_target;
use parcelgcs_protocols::natnet::{self, Version};

const VERSIONS: [Version; 6] = [
    Version::new(2, 9, 0, 0),
    Version::new(3, 0, 0, 0),
    Version::V3_1,
    Version::new(4, 0, 0, 0),
    Version::V4_1,
    Version::new(4, 2, 0, 0),
];

fuzz_target!(|data: &[u8]| {
    let Some((&v, datagram)) = data.split_first() else {
        return;
    };
    let version = VERSIONS[usize::from(v) % VERSIONS.len()];
    let _ = natnet::decode(datagram, version);
});
