//! The daemon's configuration: one TOML file with a section per actor.
//!
//! Owns the serde structs (every one `deny_unknown_fields`, units in key names), the typed values
//! that strings become when loaded (MAVLink addresses, durations), and `validate()`, which reports
//! every bad field by its key path and its line in the file before anything starts. Example files
//! live in `config/examples/`; the reference of every key is `docs/config.md`, kept in sync with
//! these structs by a test.
