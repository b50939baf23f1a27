//! rtcm tests.
