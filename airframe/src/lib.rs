//! The parcel drone's airframe: parcel and module models, whole-drone mass properties, the
//! morphology generator of the paper's §III.B, and the exporters of every file the vehicle needs
//! (layout CSV, PX4 geometry TOML and mixer, control-allocation parameters, Gazebo SDF, ROS
//! launch file, assembly instructions, SVG top view); also the gains database's storage and its
//! weighted-Gaussian interpolation.

pub mod vehicle;

pub use vehicle::{AssembledDrone, RotorSpec, Spin};
