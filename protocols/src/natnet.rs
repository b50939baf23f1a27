//! natnet codec (being written).
