//! slcan codec (being written).
