//! rtcm codec (being written).
