//! candump codec (being written).
