//! dronecan codec (being written).
