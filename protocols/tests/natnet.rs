//! natnet tests.
