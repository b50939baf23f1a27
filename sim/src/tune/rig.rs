//! The drone on the one-axis rig, closed by a P-only rate loop: the tuner's plant.
//!
//! The paper tunes in Gazebo with the drone on a rig that leaves one axis free. Here the same
//! physics ([`Physics`] with [`Physics::set_rig`]) is driven by the same rate-loop path the
//! simulated flight controller runs, assembled from the simulator's public parts so that the
//! gain found here means the same thing in flight: the gyro at the IMU rate through PX4's
//! 2-pole `IMU_GYRO_CUTOFF` filter, [`RateController`] (P only), [`Allocator`] at the hover
//! collective thrust with PX4's normalisation, `THR_MDL_FAC`, and the rotors' lag and saturation
//! in the physics. It leaves out what a P-only loop on a rig never uses: the estimator (no gyro
//! bias on a noiseless gyro), the attitude and position loops and the commander.
//!
//! Each trial starts in the air, level, at rest, rotors spinning at the hover command (as a drone
//! on a rig with its motors running), so the response contains only the loop's dynamics. The
//! gyro is noiseless: the ultimate gain is a property of the loop, and noise would only blur the
//! amplitude fit.

use crate::control::allocation::{AllocationError, Allocator, apply_thrust_model};
use crate::control::rate::{RateController, RateGains};
use crate::dynamics::{
    Airframe, AirframeError, BodyState, Environment, MAX_ROTORS, Physics, RigAxis,
};
use crate::math::LowPass2p;
use crate::params::{MAX_CA_ROTORS, ParamError, ParamStore};
use crate::tune::plant::{Excitation, LoopPlant, Trace};
use nalgebra::Vector3;
use parcelgcs_airframe::AssembledDrone;

/// Why a drone cannot go on the rig.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    #[error(transparent)]
    Airframe(#[from] AirframeError),
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error(transparent)]
    Allocation(#[from] AllocationError),
    #[error("the drone cannot hover: hover command {command} is outside (0, 1)")]
    CannotHover { command: f64 },
}

/// A drone on the rig.
#[derive(Debug, Clone)]
pub struct Rig {
    airframe: Airframe,
    environment: Environment,
    allocator: Allocator,
    axis: RigAxis,
    /// Physics rate, Hz (the lockstep simulator's default).
    physics_hz: u32,
    /// IMU and rate-loop rate, Hz (the lockstep simulator's default).
    imu_hz: u32,
    gyro_cutoff_hz: f64,
    thr_mdl_fac: f64,
    hover_thrust: f64,
}

impl Rig {
    /// The drone with PX4's default parameters and its own geometry, on the rig about `axis`.
    pub fn new(drone: &AssembledDrone, axis: RigAxis) -> Result<Self, RigError> {
        let mut params = ParamStore::new();
        params.apply_geometry(drone)?;
        Self::with_params(drone, axis, &params)
    }

    pub fn with_params(
        drone: &AssembledDrone,
        axis: RigAxis,
        params: &ParamStore,
    ) -> Result<Self, RigError> {
        let airframe = Airframe::from_drone(drone)?;
        let environment = Environment {
            ground: None,
            ..Environment::default()
        };
        let hover = airframe.hover_command(environment.gravity_m_s2);
        if !(hover.is_finite() && hover > 0.0 && hover < 1.0) {
            return Err(RigError::CannotHover { command: hover });
        }
        let thr_mdl_fac = params.f("THR_MDL_FAC");
        // The allocator works in PX4's linear thrust units; the command the physics needs for
        // hover is `hover` after the thrust model, so invert the model for the setpoint.
        let hover_thrust = thr_mdl_fac * hover * hover + (1.0 - thr_mdl_fac) * hover;
        Ok(Self {
            allocator: Allocator::from_params(params)?,
            airframe,
            environment,
            axis,
            physics_hz: 1000,
            imu_hz: 500,
            gyro_cutoff_hz: params.f("IMU_GYRO_CUTOFF"),
            thr_mdl_fac,
            hover_thrust,
        })
    }

    pub fn axis(&self) -> RigAxis {
        self.axis
    }

    /// The collective thrust setpoint that hovers, PX4 units.
    pub fn hover_thrust(&self) -> f64 {
        self.hover_thrust
    }

    fn motors(&self, torque: Vector3<f64>) -> ([f64; MAX_ROTORS], bool) {
        let out = self
            .allocator
            .allocate(torque, Vector3::new(0.0, 0.0, -self.hover_thrust));
        let n = self.allocator.rotor_count().min(MAX_CA_ROTORS);
        let mut motors = [0.0; MAX_ROTORS];
        let mut saturated = out.unallocated_torque.norm_squared() > 1e-12;
        for (m, a) in motors.iter_mut().zip(out.actuators.iter()).take(n) {
            saturated |= *a <= 0.0 || *a >= 1.0;
            *m = apply_thrust_model(*a, self.thr_mdl_fac);
        }
        (motors, saturated)
    }
}

impl LoopPlant for Rig {
    fn trial(&mut self, kp: f64, excitation: &Excitation) -> Trace {
        let (hover_motors, _) = self.motors(Vector3::zeros());
        let mut initial = BodyState::at_rest(Vector3::new(0.0, 0.0, -10.0));
        initial.rotor_speed = hover_motors;
        let mut physics = Physics::new(self.airframe.clone(), self.environment.clone(), initial, 0);
        physics.set_rig(Some(self.axis));
        let k = self.axis.index();
        let mut p = Vector3::zeros();
        p[k] = kp;
        let mut rate_ctrl = RateController::new(RateGains {
            p,
            i: Vector3::zeros(),
            d: Vector3::zeros(),
            ff: Vector3::zeros(),
            int_lim: Vector3::zeros(),
        });
        let imu_hz = f64::from(self.imu_hz);
        let mut gyro_lpf = LowPass2p::new(imu_hz, self.gyro_cutoff_hz);
        let divider = (self.physics_hz / self.imu_hz.max(1)).max(1);
        let tick_s = 1.0 / f64::from(self.physics_hz);
        let imu_dt = 1.0 / imu_hz;
        let pulse_n = (excitation.pulse_s.max(0.0) * imu_hz).round() as usize;
        let record_n = (excitation.record_s.max(0.0) * imu_hz).round() as usize;
        let mut samples = Vec::with_capacity(record_n);
        let mut saturated = false;
        let mut motors = hover_motors;
        for n in 0..pulse_n + record_n {
            let sp = if n < pulse_n {
                excitation.amplitude
            } else {
                0.0
            };
            let gyro = physics.state().rate_frd_rad_s;
            if n >= pulse_n {
                samples.push(gyro[k]);
            }
            let rate = gyro_lpf.apply(gyro);
            let mut sp_v = Vector3::zeros();
            sp_v[k] = sp;
            let torque = rate_ctrl.update(rate, sp_v, Vector3::zeros(), imu_dt, false);
            let (m, sat) = self.motors(torque);
            motors = m;
            saturated |= sat;
            for _ in 0..divider {
                physics.step(tick_s, &motors);
            }
            if saturated || !physics.state().rate_frd_rad_s[k].is_finite() {
                // Past the linear limit: the rest of the window says nothing more.
                saturated = true;
                break;
            }
        }
        let _ = motors;
        Trace {
            dt_s: imu_dt,
            samples,
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{box8, quad_x};
    use crate::tune::zn::{SearchConfig, find_ultimate_gain};

    #[test]
    fn a_quad_on_the_roll_rig_has_an_ultimate_gain_and_the_search_starts_from_zero() {
        let mut rig = Rig::new(&quad_x(), RigAxis::Roll).unwrap();
        let u = find_ultimate_gain(&mut rig, &SearchConfig::default()).unwrap();
        println!(
            "quad roll: ku {} tu {} in {} trials",
            u.ku,
            u.tu_s,
            u.trials.len()
        );
        assert_eq!(u.trials[0].kp, 0.0);
        assert!(u.ku > 0.01 && u.ku < 10.0, "ku {}", u.ku);
        assert!(u.tu_s > 0.005 && u.tu_s < 1.0, "tu {}", u.tu_s);
    }

    #[test]
    fn just_below_ku_the_rig_decays_and_just_above_it_grows() {
        let mut rig = Rig::new(&box8(), RigAxis::Pitch).unwrap();
        let cfg = SearchConfig::default();
        let u = find_ultimate_gain(&mut rig, &cfg).unwrap();
        let look = |rig: &mut Rig, kp: f64| {
            let t = rig.trial(kp, &cfg.excitation);
            crate::tune::analysis::analyse(&t.samples, t.dt_s, t.saturated, &cfg.analysis)
        };
        let below = look(&mut rig, 0.8 * u.ku);
        let above = look(&mut rig, 1.25 * u.ku);
        assert!(below.log_ratio_per_cycle.unwrap() < -0.02, "{below:?}");
        assert!(
            above.log_ratio_per_cycle.is_some_and(|r| r > 0.02)
                || above.verdict == crate::tune::analysis::Verdict::Saturated,
            "{above:?}"
        );
    }
}
