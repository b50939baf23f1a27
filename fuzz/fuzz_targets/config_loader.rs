//! The TOML config loader: parse, validate, and name the key and line of every error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = parcelgcs_config::parse(text, "fuzz");
    }
});
