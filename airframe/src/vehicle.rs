//! The assembled drone as the rest of the system sees it: what the planner produces and what the
//! simulator, the exporters and the configurator consume.
//!
//! Frames: body FRD (x forward along the flight direction the planner chose, y right, z down), in
//! metres, with the origin at the IMU (the centre of the central module, on the parcel's top face
//! above the parcel's geometric centre). Rotor positions are given w.r.t. the IMU, as the paper's
//! layout file has them; [`AssembledDrone::rotor_position_from_cog`] gives them w.r.t. the centre
//! of gravity, as PX4's control allocation (`CA_ROTORn_P*`) wants them.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Propeller spin direction, viewed from above (from -z in FRD).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Spin {
    /// Clockwise seen from above.
    Cw,
    /// Counter-clockwise seen from above.
    Ccw,
}

impl Spin {
    /// The sign of the yaw reaction torque a rotor of this spin exerts on the body about +z (FRD,
    /// down): a CCW propeller (seen from above) pushes the body clockwise seen from above, which
    /// is a positive rotation about the down axis.
    pub fn yaw_torque_sign(self) -> f64 {
        match self {
            Spin::Ccw => 1.0,
            Spin::Cw => -1.0,
        }
    }
}

/// One propulsion module's rotor as mounted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RotorSpec {
    /// Rotor hub position w.r.t. the IMU, body FRD, metres.
    pub position_m: Vector3<f64>,
    /// Thrust axis in body FRD (unit vector; (0, 0, -1) for an upright rotor).
    pub axis: Vector3<f64>,
    pub spin: Spin,
    /// Thrust at full command, newtons (thrust = max_thrust_n * u^2 for command u in [0, 1]).
    pub max_thrust_n: f64,
    /// Yaw moment per unit thrust, metres (PX4's `CA_ROTORn_KM` magnitude).
    pub km_m: f64,
    /// First-order motor time constant, seconds.
    pub time_constant_s: f64,
    pub prop_diameter_m: f64,
    /// The propulsion module's mass (motor, ESC, battery, board, mount), kg.
    pub module_mass_kg: f64,
}

/// The whole drone: parcel, central module and propulsion modules, as one rigid body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AssembledDrone {
    pub mass_kg: f64,
    /// Centre of gravity w.r.t. the IMU, body FRD, metres.
    pub cog_m: Vector3<f64>,
    /// Inertia tensor about the centre of gravity, body FRD axes, kg·m².
    pub inertia_kg_m2: Matrix3<f64>,
    /// Parcel length (along body x), width (along y) and height (along z), metres: the body the
    /// air sees, for drag.
    pub parcel_size_m: Vector3<f64>,
    pub rotors: Vec<RotorSpec>,
}

impl AssembledDrone {
    /// A rotor's position w.r.t. the centre of gravity (what `CA_ROTORn_PX/PY/PZ` hold).
    pub fn rotor_position_from_cog(&self, rotor: &RotorSpec) -> Vector3<f64> {
        rotor.position_m - self.cog_m
    }

    /// Total thrust at full command, newtons.
    pub fn max_total_thrust_n(&self) -> f64 {
        self.rotors.iter().map(|r| r.max_thrust_n).sum()
    }
}
