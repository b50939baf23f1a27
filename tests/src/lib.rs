//! Shared helpers of the end-to-end and interop tests: the Python venv with the third-party
//! peers (pymavlink, mcap, rerun-sdk, ...), spawning the daemon binary, loopback ports.
