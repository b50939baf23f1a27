//! The planned drone in the vehicle's body frame, for Rerun: the parcel as a box, each
//! propulsion module's hub as a labelled point and its propeller disc as a circle, coloured by
//! spin as in the paper's Fig. 10 (green clockwise, cyan counter-clockwise, seen from above; the
//! same colours as the SVG top view, `airframe/src/export/svg.rs`). Pure geometry here; the sink
//! logs it as static children of `world/vehicle`, so it moves with the vehicle's transform.
//!
//! Known limit: the body origin is the IMU on the central module, on the parcel's top face;
//! [`AssembledDrone`] does not carry the central module's height, so the parcel box is drawn
//! with its top face at the origin (the module's few centimetres above it are left out).

use parcelgcs_airframe::{AssembledDrone, Spin};

/// Clockwise propellers: Fig. 10's green (`#2ca02c`, as the SVG export draws it).
pub const CW_RGB: [u8; 3] = [0x2c, 0xa0, 0x2c];
/// Counter-clockwise propellers: Fig. 10's cyan (`#17becf`).
pub const CCW_RGB: [u8; 3] = [0x17, 0xbe, 0xcf];
/// The parcel: cardboard brown.
pub const PARCEL_RGB: [u8; 3] = [0xb0, 0x8d, 0x57];
/// Segments of each propeller circle: smooth at any zoom a viewer is likely to use.
pub const CIRCLE_SEGMENTS: usize = 32;

/// The colour of a spin direction.
pub fn spin_rgb(spin: Spin) -> [u8; 3] {
    match spin {
        Spin::Cw => CW_RGB,
        Spin::Ccw => CCW_RGB,
    }
}

/// One module as drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct ModuleShape {
    /// 1-based, in the plan's order (the motor number).
    pub motor: usize,
    pub hub_m: [f32; 3],
    pub spin: Spin,
    /// The propeller disc's rim, closed (first point repeated).
    pub disc: Vec<[f32; 3]>,
}

/// The whole drone as drawn, body FRD metres.
#[derive(Debug, Clone, PartialEq)]
pub struct AirframeShape {
    pub parcel_center_m: [f32; 3],
    pub parcel_half_size_m: [f32; 3],
    pub modules: Vec<ModuleShape>,
}

impl AirframeShape {
    pub fn of(drone: &AssembledDrone) -> Self {
        let s = drone.parcel_size_m;
        let half = [0.5 * s.x as f32, 0.5 * s.y as f32, 0.5 * s.z as f32];
        let modules = drone
            .rotors
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let hub = [
                    r.position_m.x as f32,
                    r.position_m.y as f32,
                    r.position_m.z as f32,
                ];
                let radius = 0.5 * r.prop_diameter_m as f32;
                ModuleShape {
                    motor: i + 1,
                    hub_m: hub,
                    spin: r.spin,
                    disc: circle(hub, radius),
                }
            })
            .collect();
        AirframeShape {
            // Top face at the origin, the box below it (z down).
            parcel_center_m: [0.0, 0.0, half[2]],
            parcel_half_size_m: half,
            modules,
        }
    }
}

/// A closed circle of `radius` about `center` in the body's horizontal plane (the propeller
/// plane of an upright rotor).
fn circle(center: [f32; 3], radius: f32) -> Vec<[f32; 3]> {
    let mut rim: Vec<[f32; 3]> = (0..CIRCLE_SEGMENTS)
        .map(|k| {
            let a = std::f32::consts::TAU * k as f32 / CIRCLE_SEGMENTS as f32;
            let (s, c) = a.sin_cos();
            [center[0] + radius * c, center[1] + radius * s, center[2]]
        })
        .collect();
    // Closed exactly: sin(2π) in f32 is not 0.
    if let Some(first) = rim.first().copied() {
        rim.push(first);
    }
    rim
}

#[cfg(test)]
mod tests {
    use super::*;
    use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};

    #[test]
    fn platform_a_draws_its_parcel_and_one_disc_per_rotor_in_fig_10_colours() {
        let catalog = Catalog::default_catalog().expect("catalog");
        let drone = plan(&Platform::A.parcel(), &catalog, &PlanSettings::default())
            .expect("plan")
            .drone();
        let shape = AirframeShape::of(&drone);
        let s = drone.parcel_size_m;
        assert_eq!(
            shape.parcel_half_size_m,
            [0.5 * s.x as f32, 0.5 * s.y as f32, 0.5 * s.z as f32]
        );
        assert_eq!(
            shape.parcel_center_m[2], shape.parcel_half_size_m[2],
            "top face at the IMU"
        );
        assert_eq!(shape.modules.len(), drone.rotors.len());
        let cw = shape.modules.iter().filter(|m| m.spin == Spin::Cw).count();
        assert_eq!(2 * cw, shape.modules.len(), "as many CW as CCW rotors");
        for (m, r) in shape.modules.iter().zip(&drone.rotors) {
            assert_eq!(m.disc.len(), CIRCLE_SEGMENTS + 1);
            assert_eq!(m.disc.first(), m.disc.last(), "closed");
            let radius =
                ((m.disc[0][0] - m.hub_m[0]).powi(2) + (m.disc[0][1] - m.hub_m[1]).powi(2)).sqrt();
            assert!((radius - 0.5 * r.prop_diameter_m as f32).abs() < 1e-5);
        }
        assert_eq!(spin_rgb(Spin::Cw), [44, 160, 44]);
        assert_eq!(spin_rgb(Spin::Ccw), [23, 190, 207]);
    }
}
