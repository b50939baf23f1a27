//! Control allocation as PX4 v1.14's `control_allocator` does it for a multicopter
//! (`CA_AIRFRAME` 0): an effectiveness matrix from the `CA_ROTORn_*` parameters, its pseudo-inverse
//! normalised as `ControlAllocationPseudoInverse` does (roll and pitch columns by a common scale,
//! yaw by its largest entry, thrust by the mean magnitude, so that full collective thrust gives
//! every motor 1 and unit torque is comparable across airframes), then PX4's sequential
//! desaturation (`ControlAllocationSequentialDesaturation`, selected by `MC_AIRMODE`), clipping to
//! [0, 1], and the unallocated torque the rate controller uses for anti-windup.
//!
//! Inputs are PX4's normalised setpoints: torque in [-1, 1] per axis and thrust as a body FRD
//! vector (for a multicopter (0, 0, -T), T in [0, 1]). Outputs are motor commands in [0, 1] in
//! PX4's linear thrust units; the thrust model (`THR_MDL_FAC`) is applied after.

use crate::params::{CA_NAMES, MAX_CA_ROTORS, ParamStore};
use nalgebra::{DMatrix, Vector3};

/// Why the allocation cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AllocationError {
    #[error("CA_ROTOR_COUNT is {count}, must be 1 to {max}")]
    BadRotorCount { count: i32, max: usize },
    #[error("the effectiveness matrix has no pseudo-inverse")]
    Singular,
}

/// The allocation matrices for one geometry.
#[derive(Debug, Clone)]
pub struct Allocator {
    n: usize,
    /// Normalised mix: actuator i = Σ_j mix[i][j]·control[j]; axes roll, pitch, yaw, Fx, Fy, Fz.
    mix: [[f64; 6]; MAX_CA_ROTORS],
    /// Effectiveness: control j = Σ_i eff[j][i]·actuator[i].
    eff: [[f64; MAX_CA_ROTORS]; 6],
    scale: [f64; 6],
    airmode: i32,
}

/// What one allocation produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    pub actuators: [f64; MAX_CA_ROTORS],
    /// Torque asked for minus torque achieved, normalised units.
    pub unallocated_torque: Vector3<f64>,
}

const ROLL: usize = 0;
const PITCH: usize = 1;
const YAW: usize = 2;
const THRUST_Z: usize = 5;

impl Allocator {
    pub fn from_params(params: &ParamStore) -> Result<Self, AllocationError> {
        let count = params.int("CA_ROTOR_COUNT");
        if count < 1 || count as usize > MAX_CA_ROTORS {
            return Err(AllocationError::BadRotorCount {
                count,
                max: MAX_CA_ROTORS,
            });
        }
        let n = count as usize;
        let mut b = DMatrix::<f64>::zeros(6, n);
        for (i, names) in CA_NAMES.iter().take(n).enumerate() {
            let g = |k: usize| params.f(names[k]);
            let pos = Vector3::new(g(0), g(1), g(2));
            let mut axis = Vector3::new(g(3), g(4), g(5));
            let norm = axis.norm();
            if norm > 1e-6 {
                axis /= norm;
            }
            let (ct, km) = (g(6), g(7));
            // PX4 ActuatorEffectivenessRotors: thrust = ct·axis, moment = ct·(p × axis) − ct·km·axis.
            let thrust = axis * ct;
            let moment = pos.cross(&axis) * ct - axis * (ct * km);
            for k in 0..3 {
                b[(k, i)] = moment[k];
                b[(3 + k, i)] = thrust[k];
            }
        }
        let pinv = b
            .clone()
            .pseudo_inverse(1e-9)
            .map_err(|_| AllocationError::Singular)?;
        if pinv.iter().any(|x| !x.is_finite()) {
            return Err(AllocationError::Singular);
        }
        // pinv is n × 6. Normalisation scales as PX4's updateControlAllocationMatrixScale().
        let count_nonzero = |col: usize| (0..n).filter(|&i| pinv[(i, col)].abs() > 1e-3).count();
        let col_norm2 = |col: usize| (0..n).map(|i| pinv[(i, col)].powi(2)).sum::<f64>();
        let mut scale = [1.0; 6];
        let nr = count_nonzero(ROLL);
        let np = count_nonzero(PITCH);
        let roll_s = if nr > 0 {
            (col_norm2(ROLL) / (nr as f64 / 2.0)).sqrt()
        } else {
            1.0
        };
        let pitch_s = if np > 0 {
            (col_norm2(PITCH) / (np as f64 / 2.0)).sqrt()
        } else {
            1.0
        };
        scale[ROLL] = roll_s.max(pitch_s);
        scale[PITCH] = scale[ROLL];
        scale[YAW] = (0..n)
            .map(|i| pinv[(i, YAW)])
            .fold(f64::NEG_INFINITY, f64::max);
        scale[THRUST_Z] = 1.0;
        for axis in (0..3).rev() {
            let col = 3 + axis;
            let mags: Vec<f64> = (0..n).map(|i| pinv[(i, col)].abs()).collect();
            let nz = mags.iter().filter(|m| **m > f32::EPSILON as f64).count();
            scale[col] = if nz > 0 {
                mags.iter().sum::<f64>() / nz as f64
            } else {
                scale[THRUST_Z]
            };
        }
        let mut mix = [[0.0; 6]; MAX_CA_ROTORS];
        let eps = f32::EPSILON as f64;
        for (i, row) in mix.iter_mut().enumerate().take(n) {
            for (j, m) in row.iter_mut().enumerate() {
                let s = match j {
                    0 | 1 if scale[0] > eps => scale[j],
                    2 if scale[2] > eps => scale[2],
                    3..=5 if scale[3] > eps => scale[j],
                    _ => 1.0,
                };
                let v = pinv[(i, j)] / s;
                // PX4 zeroes tiny entries so desaturation ignores them.
                *m = if v.abs() < 1e-3 { 0.0 } else { v };
            }
        }
        let mut eff = [[0.0; MAX_CA_ROTORS]; 6];
        for (j, row) in eff.iter_mut().enumerate() {
            for (i, e) in row.iter_mut().enumerate().take(n) {
                *e = b[(j, i)];
            }
        }
        Ok(Self {
            n,
            mix,
            eff,
            scale,
            airmode: params.int("MC_AIRMODE"),
        })
    }

    pub fn rotor_count(&self) -> usize {
        self.n
    }

    /// The normalised mix row of one actuator.
    pub fn mix_row(&self, i: usize) -> Option<&[f64; 6]> {
        self.mix.get(i).filter(|_| i < self.n)
    }

    fn column(&self, j: usize) -> [f64; MAX_CA_ROTORS] {
        let mut c = [0.0; MAX_CA_ROTORS];
        for (i, ci) in c.iter_mut().enumerate().take(self.n) {
            *ci = self.mix[i][j];
        }
        c
    }

    fn gain(&self, v: &[f64; MAX_CA_ROTORS], sp: &[f64; MAX_CA_ROTORS], max: f64) -> f64 {
        let (mut k_min, mut k_max) = (0.0f64, 0.0f64);
        for i in 0..self.n {
            // PX4 skips weakly effective actuators to avoid huge desaturation gains.
            if v[i].abs() < 0.2 {
                continue;
            }
            if sp[i] < 0.0 {
                let k = -sp[i] / v[i];
                k_min = k_min.min(k);
                k_max = k_max.max(k);
            }
            if sp[i] > max {
                let k = (max - sp[i]) / v[i];
                k_min = k_min.min(k);
                k_max = k_max.max(k);
            }
        }
        k_min + k_max
    }

    fn desaturate(
        &self,
        sp: &mut [f64; MAX_CA_ROTORS],
        v: &[f64; MAX_CA_ROTORS],
        increase_only: bool,
        max: f64,
    ) {
        let g = self.gain(v, sp, max);
        if increase_only && g < 0.0 {
            return;
        }
        for i in 0..self.n {
            sp[i] += g * v[i];
        }
        let g = 0.5 * self.gain(v, sp, max);
        for i in 0..self.n {
            sp[i] += g * v[i];
        }
    }

    fn mix_axes(&self, c: &[f64; 6], axes: &[usize]) -> [f64; MAX_CA_ROTORS] {
        let mut sp = [0.0; MAX_CA_ROTORS];
        for (i, s) in sp.iter_mut().enumerate().take(self.n) {
            *s = axes.iter().map(|&j| self.mix[i][j] * c[j]).sum();
        }
        sp
    }

    fn mix_yaw(&self, sp: &mut [f64; MAX_CA_ROTORS], c: &[f64; 6]) {
        let yaw = self.column(YAW);
        for i in 0..self.n {
            sp[i] += yaw[i] * c[YAW];
        }
        // Allow some yaw response at full thrust: desaturate yaw against a 15 % higher ceiling.
        self.desaturate(sp, &yaw, false, 1.15);
        self.desaturate(sp, &self.column(THRUST_Z), true, 1.0);
    }

    /// Allocate torque (normalised) and thrust (normalised body vector) to motor commands.
    pub fn allocate(&self, torque: Vector3<f64>, thrust: Vector3<f64>) -> Allocation {
        let c = [torque.x, torque.y, torque.z, thrust.x, thrust.y, thrust.z];
        let thrust_z = self.column(THRUST_Z);
        let mut sp;
        match self.airmode {
            1 => {
                sp = self.mix_axes(&c, &[ROLL, PITCH, 3, 4, 5]);
                self.desaturate(&mut sp, &thrust_z, false, 1.0);
                self.mix_yaw(&mut sp, &c);
            }
            2 => {
                sp = self.mix_axes(&c, &[ROLL, PITCH, YAW, 3, 4, 5]);
                self.desaturate(&mut sp, &thrust_z, false, 1.0);
                self.desaturate(&mut sp, &self.column(YAW), false, 1.0);
            }
            _ => {
                // MC_AIRMODE 0: never raise thrust to unsaturate a motor.
                sp = self.mix_axes(&c, &[ROLL, PITCH, 3, 4, 5]);
                self.desaturate(&mut sp, &thrust_z, true, 1.0);
                self.desaturate(&mut sp, &self.column(ROLL), false, 1.0);
                self.desaturate(&mut sp, &self.column(PITCH), false, 1.0);
                self.mix_yaw(&mut sp, &c);
            }
        }
        for s in sp.iter_mut().take(self.n) {
            *s = if s.is_finite() {
                s.clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
        let mut achieved = Vector3::zeros();
        for k in 0..3 {
            let e: f64 = (0..self.n).map(|i| self.eff[k][i] * sp[i]).sum();
            achieved[k] = e * self.scale[k];
        }
        Allocation {
            actuators: sp,
            unallocated_torque: torque - achieved,
        }
    }
}

/// PX4's thrust model: the allocator's linear thrust x becomes the command u with
/// x = f·u² + (1 − f)·u (`THR_MDL_FAC` = f); f = 0 passes x through.
pub fn apply_thrust_model(x: f64, factor: f64) -> f64 {
    if factor <= 1e-6 {
        return x;
    }
    let b = 1.0 - factor;
    ((-b + (b * b + 4.0 * factor * x.max(0.0)).sqrt()) / (2.0 * factor)).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{box8, quad_x};

    fn alloc_for(d: &parcelgcs_airframe::AssembledDrone) -> Allocator {
        let mut p = ParamStore::new();
        p.apply_geometry(d).unwrap();
        Allocator::from_params(&p).unwrap()
    }

    #[test]
    fn full_collective_thrust_drives_every_motor_to_one() {
        for d in [quad_x(), box8()] {
            let a = alloc_for(&d);
            let out = a.allocate(Vector3::zeros(), Vector3::new(0.0, 0.0, -1.0));
            for u in out.actuators.iter().take(d.rotors.len()) {
                assert!((u - 1.0).abs() < 1e-9, "motor at {u}");
            }
            let half = a.allocate(Vector3::zeros(), Vector3::new(0.0, 0.0, -0.5));
            assert!((half.actuators[0] - 0.5).abs() < 1e-9);
        }
    }

    #[test]
    fn a_positive_roll_torque_speeds_up_the_left_rotors() {
        let d = quad_x();
        let a = alloc_for(&d);
        let out = a.allocate(Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.0, -0.5));
        for (i, r) in d.rotors.iter().enumerate() {
            // Positive roll (right side down) needs more thrust on the left (negative y).
            let left = r.position_m.y < 0.0;
            assert_eq!(
                out.actuators[i] > 0.5,
                left,
                "rotor {i}: {}",
                out.actuators[i]
            );
        }
        assert!(out.unallocated_torque.norm() < 1e-9);
    }

    #[test]
    fn a_positive_yaw_torque_speeds_up_the_ccw_rotors() {
        let d = quad_x();
        let a = alloc_for(&d);
        let out = a.allocate(Vector3::new(0.0, 0.0, 0.1), Vector3::new(0.0, 0.0, -0.5));
        for (i, r) in d.rotors.iter().enumerate() {
            let ccw = r.spin.yaw_torque_sign() > 0.0;
            assert_eq!(out.actuators[i] > 0.5, ccw);
        }
    }

    #[test]
    fn saturation_is_reported_as_unallocated_torque_and_outputs_stay_in_range() {
        let a = alloc_for(&box8());
        let out = a.allocate(Vector3::new(3.0, 0.0, 1.0), Vector3::new(0.0, 0.0, -0.9));
        assert!(out.actuators.iter().all(|u| (0.0..=1.0).contains(u)));
        assert!(
            out.unallocated_torque.x > 0.0,
            "roll asked beyond reach must be unallocated"
        );
    }

    #[test]
    fn the_thrust_model_inverts_a_quadratic_curve() {
        assert_eq!(apply_thrust_model(0.3, 0.0), 0.3);
        let u = apply_thrust_model(0.25, 1.0);
        assert!((u - 0.5).abs() < 1e-12);
    }
}
