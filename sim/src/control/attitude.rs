//! PX4's quaternion attitude controller (`AttitudeControl`, v1.14, without the newer reference
//! model): the tilt error is corrected first and the yaw error only at `MC_YAW_WEIGHT` of its
//! share (roll/pitch priority), the error is 2·sin(α/2)·axis of the error quaternion, times
//! `MC_ROLL_P`/`MC_PITCH_P`/`MC_YAW_P` (yaw gain divided by the weight to compensate), plus the
//! yaw-rate feed-forward about world down, limited by `MC_*RATE_MAX`.

use crate::params::ParamStore;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeGains {
    pub p: Vector3<f64>,
    pub yaw_weight: f64,
    pub rate_limit: Vector3<f64>,
}

impl AttitudeGains {
    pub fn from_params(p: &ParamStore) -> Self {
        let yaw_weight = p.f("MC_YAW_WEIGHT").clamp(0.0, 1.0);
        let mut gain = Vector3::new(p.f("MC_ROLL_P"), p.f("MC_PITCH_P"), p.f("MC_YAW_P"));
        if yaw_weight > 1e-4 {
            gain.z /= yaw_weight;
        }
        Self {
            p: gain,
            yaw_weight,
            rate_limit: Vector3::new(
                p.f("MC_ROLLRATE_MAX").to_radians(),
                p.f("MC_PITCHRATE_MAX").to_radians(),
                p.f("MC_YAWRATE_MAX").to_radians(),
            ),
        }
    }
}

fn canonical(q: UnitQuaternion<f64>) -> Quaternion<f64> {
    let q = *q.quaternion();
    if q.w < 0.0 { -q } else { q }
}

/// The body-rate setpoint that turns `q` towards `qd`.
pub fn attitude_control(
    g: &AttitudeGains,
    q: &UnitQuaternion<f64>,
    qd: &UnitQuaternion<f64>,
    yawspeed_sp: f64,
) -> Vector3<f64> {
    let e_z = q * Vector3::z();
    let e_z_d = qd * Vector3::z();
    // Reduced attitude: the shortest rotation taking the current thrust axis onto the desired one.
    let qd_red = match UnitQuaternion::rotation_between(&e_z, &e_z_d) {
        Some(r) if r.i.abs() <= 1.0 - 1e-5 && r.j.abs() <= 1.0 - 1e-5 => r * q,
        _ => *qd,
    };
    let mut dyaw = canonical(qd_red.inverse() * qd);
    dyaw.w = dyaw.w.clamp(-1.0, 1.0);
    dyaw.k = dyaw.k.clamp(-1.0, 1.0);
    let w = g.yaw_weight;
    let qd_mix = qd_red
        * UnitQuaternion::new_normalize(Quaternion::new(
            (w * dyaw.w.acos()).cos(),
            0.0,
            0.0,
            (w * dyaw.k.asin()).sin(),
        ));
    let qe = canonical(q.inverse() * qd_mix);
    let eq = Vector3::new(qe.i, qe.j, qe.k) * 2.0;
    let mut rate_sp = eq.component_mul(&g.p);
    if yawspeed_sp.is_finite() {
        rate_sp += (q.inverse() * Vector3::z()) * yawspeed_sp;
    }
    for i in 0..3 {
        rate_sp[i] = rate_sp[i].clamp(-g.rate_limit[i], g.rate_limit[i]);
    }
    rate_sp
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_roll_error_asks_for_a_roll_rate_of_p_times_the_angle() {
        let g = AttitudeGains::from_params(&ParamStore::new());
        let q = UnitQuaternion::identity();
        let qd = UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0);
        let r = attitude_control(&g, &q, &qd, 0.0);
        assert!((r.x - 6.5 * 2.0 * (0.05f64).sin()).abs() < 1e-9, "{r:?}");
        assert!(r.y.abs() < 1e-12 && r.z.abs() < 1e-12);
    }

    #[test]
    fn large_errors_are_limited_to_the_max_rates() {
        let g = AttitudeGains::from_params(&ParamStore::new());
        let q = UnitQuaternion::identity();
        let qd = UnitQuaternion::from_euler_angles(0.0, 0.0, 3.0);
        let r = attitude_control(&g, &q, &qd, 0.0);
        assert!(r.z.abs() <= 200f64.to_radians() + 1e-12);
        assert!(r.z > 0.0);
    }
}
