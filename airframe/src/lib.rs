//! The parcel drone's airframe: parcel and module models, whole-drone mass properties, the
//! morphology generator of the paper's §III.B, and the exporters of every file the vehicle needs
//! (layout CSV, PX4 geometry TOML and mixer, control-allocation parameters, Gazebo SDF, ROS
//! launch file, assembly instructions, SVG top view); also the gains database's storage and its
//! weighted-Gaussian interpolation.
//!
//! Map: [`catalog`] (module figures, from `catalog/default.toml`), [`parcel`] (the parcel, its
//! body frame and inertia), [`layout`] (placing modules, mass properties), [`generator`] (steps
//! 1–4: [`plan`]), [`mixer`] (px_generate_mixers.py's computation), [`export`] (the files),
//! [`platforms`] (the paper's Table 1), [`vehicle`] (the assembled drone the simulator flies).

pub mod catalog;
pub mod export;
pub mod gains;
pub mod generator;
pub mod layout;
pub mod mixer;
pub mod parcel;
pub mod platforms;
pub mod trajectory;
pub mod vehicle;

pub use catalog::{Catalog, CatalogError};
pub use generator::{Candidate, Plan, PlanError, PlanSettings, RatioMode, plan};
pub use parcel::{Density, Parcel, ParcelError};
pub use platforms::Platform;
pub use vehicle::{AssembledDrone, RotorSpec, Spin};
