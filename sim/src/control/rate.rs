//! PX4's multicopter rate controller (`RateControl`, v1.14): a PID per body axis on the angular
//! rate with the D term on the measured angular acceleration (not on the error, so setpoint steps
//! do not kick), feed-forward on the setpoint, `MC_*RATE_K` scaling P, I and D, the integrator
//! clamped to `MC_*_INT_LIM`, frozen on the ground, shrunk for large errors (PX4's 400 °/s
//! i-factor) and stopped from growing into an axis the allocation reports saturated. Output is
//! normalised torque.

use crate::params::ParamStore;
use nalgebra::Vector3;

/// Gains as PX4 applies them (K already folded into P, I, D).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateGains {
    pub p: Vector3<f64>,
    pub i: Vector3<f64>,
    pub d: Vector3<f64>,
    pub ff: Vector3<f64>,
    pub int_lim: Vector3<f64>,
}

impl RateGains {
    pub fn from_params(p: &ParamStore) -> Self {
        let k = Vector3::new(
            p.f("MC_ROLLRATE_K"),
            p.f("MC_PITCHRATE_K"),
            p.f("MC_YAWRATE_K"),
        );
        let v = |a: &str, b: &str, c: &str| Vector3::new(p.f(a), p.f(b), p.f(c));
        Self {
            p: k.component_mul(&v("MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P")),
            i: k.component_mul(&v("MC_ROLLRATE_I", "MC_PITCHRATE_I", "MC_YAWRATE_I")),
            d: k.component_mul(&v("MC_ROLLRATE_D", "MC_PITCHRATE_D", "MC_YAWRATE_D")),
            ff: v("MC_ROLLRATE_FF", "MC_PITCHRATE_FF", "MC_YAWRATE_FF"),
            int_lim: v("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"),
        }
    }
}

#[derive(Debug, Clone)]
pub struct RateController {
    pub gains: RateGains,
    integral: Vector3<f64>,
    sat_pos: [bool; 3],
    sat_neg: [bool; 3],
}

impl RateController {
    pub fn new(gains: RateGains) -> Self {
        Self {
            gains,
            integral: Vector3::zeros(),
            sat_pos: [false; 3],
            sat_neg: [false; 3],
        }
    }

    pub fn reset_integral(&mut self) {
        self.integral = Vector3::zeros();
    }

    pub fn integral(&self) -> Vector3<f64> {
        self.integral
    }

    /// From the allocation's unallocated torque, as `MulticopterRateControl` derives it.
    pub fn set_saturation(&mut self, unallocated: Vector3<f64>) {
        let achieved = unallocated.norm_squared() < 1e-6;
        let eps = f32::EPSILON as f64;
        for i in 0..3 {
            self.sat_pos[i] = !achieved && unallocated[i] > eps;
            self.sat_neg[i] = !achieved && unallocated[i] < -eps;
        }
    }

    pub fn update(
        &mut self,
        rate: Vector3<f64>,
        rate_sp: Vector3<f64>,
        angular_accel: Vector3<f64>,
        dt: f64,
        landed: bool,
    ) -> Vector3<f64> {
        let g = &self.gains;
        let err = rate_sp - rate;
        let torque = g.p.component_mul(&err) + self.integral - g.d.component_mul(&angular_accel)
            + g.ff.component_mul(&rate_sp);
        if !landed {
            for i in 0..3 {
                let mut e = err[i];
                if self.sat_pos[i] {
                    e = e.min(0.0);
                }
                if self.sat_neg[i] {
                    e = e.max(0.0);
                }
                let f = e / 400f64.to_radians();
                let i_factor = (1.0 - f * f).max(0.0);
                let next = self.integral[i] + i_factor * g.i[i] * e * dt;
                if next.is_finite() {
                    self.integral[i] = next.clamp(-g.int_lim[i], g.int_lim[i]);
                }
            }
        }
        torque
    }
}
