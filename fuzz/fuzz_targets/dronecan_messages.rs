//! Transfer payloads straight into the BatteryInfo and NodeStatus decoders.
#![no_main]
use libfuzzer_sys::fuzz_target;
use parcelgcs_protocols::dronecan::{BatteryInfo, NodeStatus};

fuzz_target!(|payload: &[u8]| {
    let _ = BatteryInfo::decode(payload);
    let _ = NodeStatus::decode(payload);
});
