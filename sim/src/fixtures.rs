//! Reference airframes built directly as [`AssembledDrone`]s, for tests, benchmarks and demos
//! that must not depend on the morphology planner: a small quad-X and an 8-module box drone.
//!
//! Mass properties are computed here from parts (a solid parcel box, a point-mass central module,
//! point-mass propulsion modules), so CoG and inertia are consistent with the geometry. The module
//! figures are plausible values for a 10-inch propeller on a 4S pack, not the paper's (which does
//! not list them): max thrust 10 N, km 0.016 m, motor time constant 40 ms, module 0.3 kg.

use nalgebra::{Matrix3, Vector3};
use parcelgcs_airframe::{AssembledDrone, RotorSpec, Spin};

/// A propulsion module's figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModuleSpec {
    pub max_thrust_n: f64,
    pub km_m: f64,
    pub time_constant_s: f64,
    pub prop_diameter_m: f64,
    pub mass_kg: f64,
}

/// The module used by the fixtures.
pub const FIXTURE_MODULE: ModuleSpec = ModuleSpec {
    max_thrust_n: 10.0,
    km_m: 0.016,
    time_constant_s: 0.04,
    prop_diameter_m: 0.254,
    mass_kg: 0.3,
};

/// Central (computation) module mass, kg: Pixhawk 4, Jetson Nano, radios, clips.
pub const CENTRAL_MODULE_KG: f64 = 0.5;

/// Assemble a drone from a parcel (mass, size L×W×H) and module hub positions w.r.t. the IMU with
/// their spins. The parcel is a uniform box hanging below the IMU (top face at z = 0); the
/// central module sits 3 cm above the IMU; modules are point masses at their hubs.
pub fn assemble(
    parcel_mass_kg: f64,
    parcel_size_m: Vector3<f64>,
    module: ModuleSpec,
    hubs: &[(Vector3<f64>, Spin)],
) -> AssembledDrone {
    let parcel_centre = Vector3::new(0.0, 0.0, 0.5 * parcel_size_m.z);
    let central = Vector3::new(0.0, 0.0, -0.03);
    let mut masses: Vec<(f64, Vector3<f64>)> = vec![
        (parcel_mass_kg, parcel_centre),
        (CENTRAL_MODULE_KG, central),
    ];
    for (p, _) in hubs {
        masses.push((module.mass_kg, *p));
    }
    let total: f64 = masses.iter().map(|(m, _)| m).sum();
    let cog = masses
        .iter()
        .fold(Vector3::zeros(), |acc, (m, p)| acc + p * *m)
        / total;
    let (l, w, h) = (parcel_size_m.x, parcel_size_m.y, parcel_size_m.z);
    let box_j = Matrix3::from_diagonal(&Vector3::new(
        parcel_mass_kg * (w * w + h * h) / 12.0,
        parcel_mass_kg * (l * l + h * h) / 12.0,
        parcel_mass_kg * (l * l + w * w) / 12.0,
    ));
    let point =
        |m: f64, r: Vector3<f64>| (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * m;
    let mut j = box_j + point(parcel_mass_kg, parcel_centre - cog);
    for (m, p) in masses.iter().skip(1) {
        j += point(*m, p - cog);
    }
    let rotors = hubs
        .iter()
        .map(|(p, spin)| RotorSpec {
            position_m: *p,
            axis: Vector3::new(0.0, 0.0, -1.0),
            spin: *spin,
            max_thrust_n: module.max_thrust_n,
            km_m: module.km_m,
            time_constant_s: module.time_constant_s,
            prop_diameter_m: module.prop_diameter_m,
            module_mass_kg: module.mass_kg,
        })
        .collect();
    AssembledDrone {
        mass_kg: total,
        cog_m: cog,
        inertia_kg_m2: j,
        parcel_size_m,
        rotors,
    }
}

/// A quad-X on a 0.30 × 0.30 × 0.08 m, 0.4 kg parcel, rotors on the diagonals at 0.25 m, in PX4's
/// quad-X order and spins (1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW).
pub fn quad_x() -> AssembledDrone {
    let d = 0.25 / 2f64.sqrt();
    let z = -0.05;
    assemble(
        0.4,
        Vector3::new(0.30, 0.30, 0.08),
        FIXTURE_MODULE,
        &[
            (Vector3::new(d, d, z), Spin::Ccw),
            (Vector3::new(-d, -d, z), Spin::Ccw),
            (Vector3::new(d, -d, z), Spin::Cw),
            (Vector3::new(-d, d, z), Spin::Cw),
        ],
    )
}

/// Eight modules around a 0.50 × 0.50 × 0.08 m, 0.76 kg parcel (the paper's parcel II): two per
/// side, hubs 0.2 m out from the edge, spins alternating around the ring.
pub fn box8() -> AssembledDrone {
    let z = -0.05;
    let e = 0.25 + 0.2; // half side + reach
    let s = 0.15; // offset along the side
    let ring = [
        Vector3::new(e, s, z),
        Vector3::new(s, e, z),
        Vector3::new(-s, e, z),
        Vector3::new(-e, s, z),
        Vector3::new(-e, -s, z),
        Vector3::new(-s, -e, z),
        Vector3::new(s, -e, z),
        Vector3::new(e, -s, z),
    ];
    let hubs: Vec<(Vector3<f64>, Spin)> = ring
        .iter()
        .enumerate()
        .map(|(i, p)| (*p, if i % 2 == 0 { Spin::Ccw } else { Spin::Cw }))
        .collect();
    assemble(0.76, Vector3::new(0.50, 0.50, 0.08), FIXTURE_MODULE, &hubs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixtures_balance_their_yaw_torques_and_lift_their_weight_with_margin() {
        for d in [quad_x(), box8()] {
            let spin_sum: f64 = d.rotors.iter().map(|r| r.spin.yaw_torque_sign()).sum();
            assert_eq!(spin_sum, 0.0, "spins must alternate");
            let effort = d.mass_kg * crate::math::ONE_G / d.max_total_thrust_n();
            assert!(
                effort < 0.6,
                "hover effort {effort} above the paper's 60 % threshold"
            );
        }
    }
}
