//! ntrip codec (being written).
