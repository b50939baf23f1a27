//! Validation of tuned gains in the full 6-DoF simulator (lockstep, estimator, mocap, the whole
//! cascade): the drone takes off to 2 m, flies an attitude step in roll and one in pitch
//! (offboard attitude setpoints), returns to a position hold and is hit by a disturbance — an
//! instantaneous body-rate kick, as from a bump or a gust front — and must recover.
//!
//! Figures: for each step the overshoot (peak beyond the step, % of the step) and the settling
//! time (after which the angle stays within `settle_band` of the step, 5 % by default); for the
//! disturbance the peak tilt, the time until the tilt stays below `tilt_settled_deg`, and the
//! largest position excursion. "Stable" means both steps settled within their window with
//! overshoot below 100 %, the kick was recovered within its window, and the drone kept
//! [`MIN_HEIGHT_M`] above the ground and a finite state throughout.

use crate::lockstep::{Sim, SimConfig, SimError};
use crate::params::{ParamError, ParamStore};
use crate::tune::zn::Px4RateGains;
use crate::vehicle::{CommandError, FlightMode, OffboardSetpoint};
use nalgebra::{UnitQuaternion, Vector3};
use parcelgcs_airframe::AssembledDrone;

/// Height above the ground the drone must keep after its 2 m take-off, m: half a metre of
/// clearance means no ground strike; the 10° steps of a large parcel drift and sink by up to a
/// metre through drag, which is the manoeuvre's doing, not instability.
pub const MIN_HEIGHT_M: f64 = 0.5;

/// How the validation flies.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationConfig {
    pub sim: SimConfig,
    pub step_deg: f64,
    pub step_window_s: f64,
    /// Fraction of the step that counts as settled.
    pub settle_band: f64,
    /// The body-rate kick about roll and pitch, rad/s.
    pub kick_rad_s: f64,
    pub disturbance_window_s: f64,
    pub tilt_settled_deg: f64,
}

impl Default for ValidationConfig {
    fn default() -> Self {
        Self {
            sim: SimConfig::default(),
            step_deg: 10.0,
            step_window_s: 2.0,
            settle_band: 0.05,
            kick_rad_s: 1.5,
            disturbance_window_s: 4.0,
            tilt_settled_deg: 2.0,
        }
    }
}

/// One attitude step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepFigures {
    pub overshoot_pct: f64,
    /// `None`: never settled within the window.
    pub settling_s: Option<f64>,
}

/// The disturbed hover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceFigures {
    pub peak_tilt_deg: f64,
    pub settling_s: Option<f64>,
    pub max_position_error_m: f64,
}

/// The validation's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Validation {
    pub roll_step: StepFigures,
    pub pitch_step: StepFigures,
    pub disturbance: DisturbanceFigures,
    /// Whether the take-off to 2 m finished (Hold reached within 15 s).
    pub took_off: bool,
    /// The lowest height above the ground after take-off, m (below [`MIN_HEIGHT_M`] fails).
    pub min_height_m: f64,
    pub stable: bool,
}

/// Why the validation could not be flown at all (an unstable drone is a result, not an error).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error(transparent)]
    Command(#[from] CommandError),
    #[error("the estimator never reported a valid position")]
    NoPosition,
}

/// Write roll/pitch rate gains (K = 1) into `params`; yaw stays at PX4's default.
pub fn apply_gains(
    params: &mut ParamStore,
    roll: &Px4RateGains,
    pitch: &Px4RateGains,
) -> Result<(), ParamError> {
    for (prefix, g) in [("MC_ROLLRATE", roll), ("MC_PITCHRATE", pitch)] {
        params.set_f(&format!("{prefix}_P"), g.p)?;
        params.set_f(&format!("{prefix}_I"), g.i)?;
        params.set_f(&format!("{prefix}_D"), g.d)?;
        params.set_f(&format!("{prefix}_K"), 1.0)?;
    }
    Ok(())
}

fn tilt_of(q: &UnitQuaternion<f64>) -> f64 {
    (q * Vector3::z()).z.clamp(-1.0, 1.0).acos()
}

/// Fly one attitude step about `axis` (0 roll, 1 pitch) in offboard, then back to level.
fn step(
    sim: &mut Sim,
    axis: usize,
    cfg: &ValidationConfig,
    hover: f64,
    yaw: f64,
) -> (StepFigures, bool) {
    let a = cfg.step_deg.to_radians();
    let (r, p) = if axis == 0 { (a, 0.0) } else { (0.0, a) };
    let target = UnitQuaternion::from_euler_angles(r, p, yaw);
    let sp = OffboardSetpoint::Attitude {
        attitude: target,
        thrust: (hover / a.cos()).min(1.0),
    };
    let start = sim.time_s();
    let (mut peak, mut last_out) = (0.0f64, 0.0);
    let mut finite = true;
    let mut next_sp = 0.0;
    while sim.time_s() - start < cfg.step_window_s {
        let t = sim.time_s() - start;
        if t >= next_sp {
            sim.set_offboard_setpoint(sp);
            next_sp += 0.02;
        }
        sim.step_ticks(1);
        let (er, ep, _) = sim.truth().attitude.euler_angles();
        let angle = if axis == 0 { er } else { ep };
        finite &= angle.is_finite();
        peak = peak.max(angle);
        if (angle - a).abs() > cfg.settle_band * a {
            last_out = sim.time_s() - start;
        }
    }
    let settled = last_out < cfg.step_window_s - 0.25;
    // Back to level before the next manoeuvre.
    let level = OffboardSetpoint::Attitude {
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        thrust: hover,
    };
    for _ in 0..75 {
        sim.set_offboard_setpoint(level);
        sim.step(0.02);
    }
    (
        StepFigures {
            overshoot_pct: ((peak - a) / a * 100.0).max(0.0),
            settling_s: settled.then_some(last_out),
        },
        finite,
    )
}

/// Validate `roll`/`pitch` gains on `drone`.
pub fn validate(
    drone: &AssembledDrone,
    roll: &Px4RateGains,
    pitch: &Px4RateGains,
    cfg: &ValidationConfig,
) -> Result<Validation, ValidationError> {
    let mut params = ParamStore::new();
    params.apply_geometry(drone)?;
    apply_gains(&mut params, roll, pitch)?;
    let mut sim = Sim::with_params(drone, cfg.sim.clone(), params)?;
    let ground_z = sim.truth().position_ned_m.z;
    if !sim.run_until(3.0, |s| s.estimate().position_valid) {
        return Err(ValidationError::NoPosition);
    }
    sim.arm()?;
    sim.takeoff(Some(2.0))?;
    let up = sim.run_until(15.0, |s| {
        s.status().mode == FlightMode::Hold && !s.status().landed
    });
    sim.step(2.0);
    let hover = sim.status().collective_thrust;
    let yaw = sim.truth().attitude.euler_angles().2;
    let mut lowest_z = sim.truth().position_ned_m.z;

    // Offboard needs proof of life before the switch.
    let level = OffboardSetpoint::Attitude {
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        thrust: hover,
    };
    for _ in 0..10 {
        sim.set_offboard_setpoint(level);
        sim.step(0.02);
    }
    sim.set_mode(FlightMode::Offboard)?;
    let (roll_step, f1) = step(&mut sim, 0, cfg, hover, yaw);
    let (pitch_step, f2) = step(&mut sim, 1, cfg, hover, yaw);
    lowest_z = lowest_z.max(sim.truth().position_ned_m.z);
    sim.set_mode(FlightMode::Hold)?;
    sim.step(2.0);

    // The kick.
    let hold = sim.truth().position_ned_m;
    let mut s = *sim.physics().state();
    s.rate_frd_rad_s += Vector3::new(cfg.kick_rad_s, cfg.kick_rad_s, 0.0);
    sim.physics_mut().set_state(s);
    let start = sim.time_s();
    let (mut peak_tilt, mut last_out, mut max_err) = (0.0f64, 0.0, 0.0f64);
    let mut finite = f1 && f2;
    let settled_rad = cfg.tilt_settled_deg.to_radians();
    while sim.time_s() - start < cfg.disturbance_window_s {
        sim.step_ticks(1);
        let t = sim.truth();
        let tilt = tilt_of(&t.attitude);
        finite &= tilt.is_finite() && t.position_ned_m.iter().all(|v| v.is_finite());
        peak_tilt = peak_tilt.max(tilt);
        max_err = max_err.max((t.position_ned_m - hold).norm());
        lowest_z = lowest_z.max(t.position_ned_m.z);
        if tilt > settled_rad {
            last_out = sim.time_s() - start;
        }
    }
    let recovered = last_out < cfg.disturbance_window_s - 0.5;
    let disturbance = DisturbanceFigures {
        peak_tilt_deg: peak_tilt.to_degrees(),
        settling_s: recovered.then_some(last_out),
        max_position_error_m: max_err,
    };
    // Height lost below the take-off altitude (NED z grows downwards).
    let min_height_m = ground_z - lowest_z;
    let flew = up && min_height_m > MIN_HEIGHT_M;
    let stable = finite
        && flew
        && roll_step.settling_s.is_some()
        && pitch_step.settling_s.is_some()
        && roll_step.overshoot_pct < 100.0
        && pitch_step.overshoot_pct < 100.0
        && recovered;
    Ok(Validation {
        roll_step,
        pitch_step,
        disturbance,
        took_off: up,
        min_height_m,
        stable,
    })
}
