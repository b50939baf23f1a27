//! MAVLink helpers.
