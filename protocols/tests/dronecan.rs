//! dronecan tests.
