//! The simulated flight controller: PX4's parameter store, the EKF2 stand-in, the controller
//! cascade and a small commander/navigator (arming with pre-arm checks, flight modes, takeoff,
//! land with a land detector, return, offboard with proof-of-life and loss failsafe).
//!
//! It is driven by IMU samples ([`Vehicle::on_imu`]) and vision samples
//! ([`Vehicle::push_vision`]), and produces motor commands; it never sees the true state. Loop
//! rates (PX4 defaults on a Pixhawk-class board are close to these): IMU, rate loop and allocation
//! at the IMU rate (500 Hz by default), attitude at half that, position and navigation at 100 Hz.
//!
//! Known limits: no hover-thrust estimator, no yaw-torque low-pass (`MC_YAW_TQ_CUTOFF`, PX4 ≥
//! 1.15), no motor idle speed (disarmed and idle both give 0), RTL returns at the current altitude
//! (no `RTL_RETURN_ALT` climb), no RC, no battery failsafes, manual/altitude failsafe actions of
//! `COM_OBL_RC_ACT` fall back to Hold (there is no RC to fly them).

use crate::control::allocation::{AllocationError, Allocator, apply_thrust_model};
use crate::control::attitude::{AttitudeGains, attitude_control};
use crate::control::position::{
    PositionController, PositionGains, TrajectorySetpoint, thrust_to_attitude,
};
use crate::control::rate::{RateController, RateGains};
use crate::dynamics::MAX_ROTORS;
use crate::estimator::{Estimate, Estimator, EstimatorConfig, GnssSample, ImuSample, VisionSample};
use crate::math::{LowPass1, LowPass2p, yaw_of};
use crate::params::{MAX_CA_ROTORS, ParamStore};
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::VecDeque;

/// Flight modes (PX4's names in the comments).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightMode {
    /// POSCTL / AUTO.LOITER: hold the position captured on entry.
    Hold,
    /// AUTO.TAKEOFF.
    Takeoff,
    /// AUTO.LAND.
    Land,
    /// AUTO.RTL.
    ReturnToLaunch,
    /// OFFBOARD.
    Offboard,
    /// AUTO.MISSION: fly the uploaded mission items in order.
    Mission,
}

/// One mission step, already in the local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MissionItem {
    /// Fly to a point and (optionally) wait there.
    Waypoint {
        position_ned_m: Vector3<f64>,
        acceptance_m: f64,
        hold_s: f64,
    },
    /// Climb to this height above the current position.
    Takeoff {
        altitude_m: f64,
    },
    Land,
    ReturnToLaunch,
}

/// An offboard setpoint (what SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET carry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffboardSetpoint {
    Trajectory(TrajectorySetpoint),
    Attitude {
        attitude: UnitQuaternion<f64>,
        thrust: f64,
    },
    Rates {
        rates_frd_rad_s: Vector3<f64>,
        thrust: f64,
    },
}

/// Why arming or a mode switch was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error("no valid local position")]
    NoLocalPosition,
    #[error("control allocation unavailable: {0}")]
    Allocation(#[from] AllocationError),
    #[error("offboard setpoints are not streaming (need > 2 Hz within COM_OF_LOSS_T)")]
    OffboardNotAvailable,
    #[error("not armed")]
    NotArmed,
    #[error("no mission uploaded")]
    NoMission,
}

/// Loop rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopRates {
    pub imu_hz: f64,
    pub attitude_divider: u32,
    pub position_divider: u32,
}

impl Default for LoopRates {
    fn default() -> Self {
        Self {
            imu_hz: 500.0,
            attitude_divider: 2,
            position_divider: 5,
        }
    }
}

/// What the vehicle reports about itself (heartbeat/sys-status material).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleStatus {
    pub armed: bool,
    pub mode: FlightMode,
    pub landed: bool,
    pub collective_thrust: f64,
    pub offboard_available: bool,
}

/// Commander/navigator parameters, cached so the 100 Hz loop does no name look-ups.
#[derive(Debug, Clone, Copy, PartialEq)]
struct NavParams {
    of_loss_us: u64,
    obl_rc_act: i32,
    takeoff_alt: f64,
    tko_speed: f64,
    land_speed: f64,
    xy_cruise: f64,
    low_thrust: f64,
    lnd_z_vel: f64,
    lnd_xy_vel: f64,
    lnd_trig_us: u64,
    disarm_land_s: f64,
    disarm_preflight_s: f64,
}

impl NavParams {
    fn from_params(p: &ParamStore) -> Self {
        let thr_min = p.f("MPC_THR_MIN");
        Self {
            of_loss_us: (p.f("COM_OF_LOSS_T").max(0.0) * 1e6) as u64,
            obl_rc_act: p.int("COM_OBL_RC_ACT"),
            takeoff_alt: p.f("MIS_TAKEOFF_ALT"),
            tko_speed: p.f("MPC_TKO_SPEED"),
            land_speed: p.f("MPC_LAND_SPEED"),
            xy_cruise: p.f("MPC_XY_CRUISE"),
            low_thrust: thr_min + p.f("LNDMC_LOW_T_THR") * (p.f("MPC_THR_HOVER") - thr_min),
            lnd_z_vel: p.f("LNDMC_Z_VEL_MAX"),
            lnd_xy_vel: p.f("LNDMC_XY_VEL_MAX"),
            lnd_trig_us: (p.f("LNDMC_TRIG_TIME").max(0.0) * 1e6) as u64,
            disarm_land_s: p.f("COM_DISARM_LAND"),
            disarm_preflight_s: p.f("COM_DISARM_PRFLT"),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Vehicle {
    nav: NavParams,
    params: ParamStore,
    params_revision: u64,
    rates: LoopRates,
    estimator: Estimator,
    rate: RateController,
    att_gains: AttitudeGains,
    pos: PositionController,
    alloc: Result<Allocator, AllocationError>,
    thr_mdl_fac: f64,
    gyro_lpf: LowPass2p,
    dgyro_lpf: LowPass2p,
    prev_rate: Option<Vector3<f64>>,
    veld_lpf: LowPass1,
    prev_vel: Option<Vector3<f64>>,
    vel_dot: Vector3<f64>,
    imu_count: u64,
    now_us: u64,
    armed: bool,
    armed_at_us: u64,
    mode: FlightMode,
    landed: bool,
    maybe_landed_since: Option<u64>,
    landed_since: Option<u64>,
    home: Vector3<f64>,
    hold: TrajectorySetpoint,
    takeoff_target_z: f64,
    takeoff_sp_z: f64,
    rtl_sp: Vector3<f64>,
    offboard: Option<OffboardSetpoint>,
    offboard_times: VecDeque<u64>,
    att_sp: UnitQuaternion<f64>,
    yawspeed_sp: f64,
    thrust_sp: f64,
    rate_sp: Vector3<f64>,
    motors: [f64; MAX_ROTORS],
    messages: VecDeque<String>,
    mission: Vec<MissionItem>,
    mission_current: usize,
    mission_sub: Option<FlightMode>,
    mission_hold_until_us: Option<u64>,
    mission_reached: VecDeque<u16>,
}

const MAX_MESSAGES: usize = 32;

impl Vehicle {
    pub fn new(params: ParamStore, rates: LoopRates) -> Self {
        let imu_hz = rates.imu_hz;
        let mut v = Self {
            nav: NavParams::from_params(&params),
            estimator: Estimator::new(EstimatorConfig::from_params(&params)),
            rate: RateController::new(RateGains::from_params(&params)),
            att_gains: AttitudeGains::from_params(&params),
            pos: PositionController::new(PositionGains::from_params(&params)),
            alloc: Allocator::from_params(&params),
            thr_mdl_fac: params.f("THR_MDL_FAC"),
            gyro_lpf: LowPass2p::new(imu_hz, params.f("IMU_GYRO_CUTOFF")),
            dgyro_lpf: LowPass2p::new(imu_hz, params.f("IMU_DGYRO_CUTOFF")),
            prev_rate: None,
            veld_lpf: LowPass1::new(
                imu_hz / f64::from(rates.position_divider.max(1)),
                params.f("MPC_VELD_LP"),
            ),
            prev_vel: None,
            vel_dot: Vector3::zeros(),
            params_revision: params.revision(),
            params,
            rates,
            imu_count: 0,
            now_us: 0,
            armed: false,
            armed_at_us: 0,
            mode: FlightMode::Hold,
            landed: true,
            maybe_landed_since: None,
            landed_since: None,
            home: Vector3::zeros(),
            hold: TrajectorySetpoint::unset(),
            takeoff_target_z: 0.0,
            takeoff_sp_z: 0.0,
            rtl_sp: Vector3::zeros(),
            offboard: None,
            offboard_times: VecDeque::with_capacity(8),
            att_sp: UnitQuaternion::identity(),
            yawspeed_sp: 0.0,
            thrust_sp: 0.0,
            rate_sp: Vector3::zeros(),
            motors: [0.0; MAX_ROTORS],
            messages: VecDeque::with_capacity(MAX_MESSAGES),
            mission: Vec::new(),
            mission_current: 0,
            mission_sub: None,
            mission_hold_until_us: None,
            mission_reached: VecDeque::with_capacity(16),
        };
        v.hold = TrajectorySetpoint::position(Vector3::zeros(), 0.0);
        v
    }

    pub fn params(&self) -> &ParamStore {
        &self.params
    }

    /// Mutable access to the store; the controllers pick changes up on the next IMU sample.
    pub fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.params
    }

    fn refresh_params(&mut self) {
        if self.params.revision() == self.params_revision {
            return;
        }
        self.params_revision = self.params.revision();
        let p = &self.params;
        self.rate.gains = RateGains::from_params(p);
        self.att_gains = AttitudeGains::from_params(p);
        self.pos.gains = PositionGains::from_params(p);
        self.estimator.set_config(EstimatorConfig::from_params(p));
        self.thr_mdl_fac = p.f("THR_MDL_FAC");
        self.nav = NavParams::from_params(p);
        let imu_hz = self.rates.imu_hz;
        self.gyro_lpf = LowPass2p::new(imu_hz, p.f("IMU_GYRO_CUTOFF"));
        self.dgyro_lpf = LowPass2p::new(imu_hz, p.f("IMU_DGYRO_CUTOFF"));
        // Geometry changes take effect only while disarmed, as PX4 applies CA_* on the ground.
        if !self.armed {
            self.alloc = Allocator::from_params(p);
        }
    }

    fn say(&mut self, text: String) {
        if self.messages.len() == MAX_MESSAGES {
            self.messages.pop_front();
        }
        self.messages.push_back(text);
    }

    /// Drain the status messages (STATUSTEXT material).
    pub fn take_messages(&mut self) -> Vec<String> {
        self.messages.drain(..).collect()
    }

    pub fn estimate(&self) -> Estimate {
        self.estimator.estimate()
    }

    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    pub fn status(&self) -> VehicleStatus {
        VehicleStatus {
            armed: self.armed,
            mode: self.mode,
            landed: self.landed,
            collective_thrust: self.thrust_sp,
            offboard_available: self.offboard_available(),
        }
    }

    /// Motor commands, [0, 1], one per rotor.
    pub fn motors(&self) -> &[f64; MAX_ROTORS] {
        &self.motors
    }

    pub fn rate_setpoint(&self) -> Vector3<f64> {
        self.rate_sp
    }

    pub fn attitude_setpoint(&self) -> UnitQuaternion<f64> {
        self.att_sp
    }

    pub fn home(&self) -> Vector3<f64> {
        self.home
    }

    /// Replace the mission (MISSION protocol upload); the current item restarts at 0.
    pub fn set_mission(&mut self, items: Vec<MissionItem>) {
        self.mission = items;
        self.mission_current = 0;
        self.mission_sub = None;
        self.mission_hold_until_us = None;
    }

    pub fn mission(&self) -> &[MissionItem] {
        &self.mission
    }

    /// The mission item being flown (MISSION_CURRENT).
    pub fn mission_current(&self) -> usize {
        self.mission_current
    }

    /// Items reached since the last call (MISSION_ITEM_REACHED).
    pub fn take_reached(&mut self) -> Vec<u16> {
        self.mission_reached.drain(..).collect()
    }

    pub fn push_vision(&mut self, s: VisionSample) {
        self.estimator.push_vision(s);
    }

    /// A GNSS fix for the estimator (the SITL GPS module, `sitl::gps`).
    pub fn push_gnss(&mut self, s: GnssSample) {
        self.estimator.push_gnss(s);
    }

    fn offboard_available(&self) -> bool {
        // PX4 needs the offboard stream alive (within COM_OF_LOSS_T) at more than 2 Hz.
        let loss_us = self.nav.of_loss_us;
        let Some(&last) = self.offboard_times.back() else {
            return false;
        };
        if self.now_us.saturating_sub(last) > loss_us {
            return false;
        }
        let n = self.offboard_times.len();
        if n < 2 {
            return false;
        }
        let first = self.offboard_times.front().copied().unwrap_or(last);
        let mean_interval = (last - first) / (n as u64 - 1);
        mean_interval < 500_000
    }

    /// The last offboard setpoint received.
    pub fn offboard_setpoint(&self) -> Option<OffboardSetpoint> {
        self.offboard
    }

    /// A new offboard setpoint (proof of life).
    pub fn set_offboard_setpoint(&mut self, sp: OffboardSetpoint) {
        self.offboard = Some(sp);
        if self.offboard_times.len() == 5 {
            self.offboard_times.pop_front();
        }
        self.offboard_times.push_back(self.now_us);
    }

    pub fn arm(&mut self) -> Result<(), CommandError> {
        if self.armed {
            return Ok(());
        }
        self.refresh_params();
        if !self.estimate().position_valid {
            return Err(CommandError::NoLocalPosition);
        }
        if let Err(e) = &self.alloc {
            return Err(CommandError::Allocation(e.clone()));
        }
        if self.mode == FlightMode::Offboard && !self.offboard_available() {
            return Err(CommandError::OffboardNotAvailable);
        }
        self.armed = true;
        self.armed_at_us = self.now_us;
        self.landed = true;
        self.home = self.estimate().position_ned_m;
        self.rate.reset_integral();
        self.pos.reset_integral();
        self.enter_mode(self.mode);
        self.say("armed".into());
        Ok(())
    }

    pub fn disarm(&mut self) {
        if self.armed {
            self.say("disarmed".into());
        }
        self.armed = false;
        self.motors = [0.0; MAX_ROTORS];
        self.landed = true;
        self.rate.reset_integral();
        self.pos.reset_integral();
    }

    pub fn set_mode(&mut self, mode: FlightMode) -> Result<(), CommandError> {
        if mode == FlightMode::Offboard && !self.offboard_available() {
            return Err(CommandError::OffboardNotAvailable);
        }
        if mode == FlightMode::Mission && self.mission.is_empty() {
            return Err(CommandError::NoMission);
        }
        if matches!(
            mode,
            FlightMode::Mission
                | FlightMode::Takeoff
                | FlightMode::ReturnToLaunch
                | FlightMode::Land
        ) && !self.estimate().position_valid
        {
            return Err(CommandError::NoLocalPosition);
        }
        self.enter_mode(mode);
        Ok(())
    }

    /// Take off to `altitude_m` above the current position (NAV_TAKEOFF).
    pub fn takeoff(&mut self, altitude_m: Option<f64>) -> Result<(), CommandError> {
        if !self.armed {
            return Err(CommandError::NotArmed);
        }
        self.set_mode(FlightMode::Takeoff)?;
        if let Some(a) = altitude_m.filter(|a| a.is_finite() && *a > 0.0) {
            self.takeoff_target_z = self.estimate().position_ned_m.z - a;
        }
        Ok(())
    }

    fn enter_mode(&mut self, mode: FlightMode) {
        let est = self.estimate();
        let yaw = yaw_of(&est.attitude);
        match mode {
            FlightMode::Hold => {
                self.hold = TrajectorySetpoint::position(est.position_ned_m, yaw);
            }
            FlightMode::Takeoff => {
                self.takeoff_target_z = est.position_ned_m.z - self.nav.takeoff_alt;
                self.takeoff_sp_z = est.position_ned_m.z;
                self.hold = TrajectorySetpoint::position(est.position_ned_m, yaw);
            }
            FlightMode::Land => {
                self.hold = TrajectorySetpoint::position(est.position_ned_m, yaw);
            }
            FlightMode::ReturnToLaunch => {
                self.rtl_sp = est.position_ned_m;
                self.hold = TrajectorySetpoint::position(est.position_ned_m, yaw);
            }
            FlightMode::Offboard => {}
            FlightMode::Mission => {
                self.hold = TrajectorySetpoint::position(est.position_ned_m, yaw);
                self.rtl_sp = est.position_ned_m;
                self.mission_sub = None;
                self.mission_hold_until_us = None;
            }
        }
        if mode != self.mode {
            self.say(format!("mode {mode:?}"));
        }
        self.mode = mode;
    }

    /// Offboard loss (COM_OF_LOSS_T) → COM_OBL_RC_ACT.
    fn check_offboard_loss(&mut self) {
        if self.mode != FlightMode::Offboard || self.offboard_available() {
            return;
        }
        let action = self.nav.obl_rc_act;
        self.say(format!("offboard lost, failsafe action {action}"));
        match action {
            3 => self.enter_mode(FlightMode::ReturnToLaunch),
            4 => self.enter_mode(FlightMode::Land),
            6 | 7 => self.disarm(),
            // 0 position, 1 altitude, 2 manual, 5 hold: without RC all of them hold position.
            _ => self.enter_mode(FlightMode::Hold),
        }
    }

    /// The trajectory setpoint the navigator wants now, or an attitude/rate setpoint.
    fn navigate(&mut self, dt: f64) -> OffboardSetpoint {
        let est = self.estimate();
        match self.mode {
            FlightMode::Hold => OffboardSetpoint::Trajectory(self.hold),
            FlightMode::Takeoff => {
                let speed = self.nav.tko_speed;
                self.takeoff_sp_z = (self.takeoff_sp_z - speed * dt).max(self.takeoff_target_z);
                let climbing = self.takeoff_sp_z > self.takeoff_target_z;
                let mut sp = self.hold;
                sp.position_ned_m.z = self.takeoff_sp_z;
                sp.velocity_ned_m_s = Vector3::new(0.0, 0.0, if climbing { -speed } else { 0.0 });
                if !climbing && (est.position_ned_m.z - self.takeoff_target_z).abs() < 0.15 {
                    let mut h = self.hold;
                    h.position_ned_m.z = self.takeoff_target_z;
                    self.enter_mode(FlightMode::Hold);
                    self.hold = h;
                }
                OffboardSetpoint::Trajectory(sp)
            }
            FlightMode::Land => {
                let mut sp = self.hold;
                sp.position_ned_m.z = f64::NAN;
                sp.velocity_ned_m_s = Vector3::new(f64::NAN, f64::NAN, self.nav.land_speed);
                OffboardSetpoint::Trajectory(sp)
            }
            FlightMode::ReturnToLaunch => {
                let cruise = self.nav.xy_cruise;
                let target = Vector3::new(self.home.x, self.home.y, self.rtl_sp.z);
                let d = target - self.rtl_sp;
                let step = cruise * dt;
                if d.norm() <= step {
                    self.rtl_sp = target;
                } else {
                    self.rtl_sp += d.normalize() * step;
                }
                let arrived = (est.position_ned_m.xy() - target.xy()).norm() < 0.1
                    && est.velocity_ned_m_s.xy().norm() < 0.2;
                if arrived && self.rtl_sp == target {
                    self.enter_mode(FlightMode::Land);
                    // Land on the home point, not wherever the arrival check fired.
                    self.hold.position_ned_m.x = target.x;
                    self.hold.position_ned_m.y = target.y;
                }
                let mut sp = TrajectorySetpoint::position(self.rtl_sp, self.hold.yaw_rad);
                if self.rtl_sp != target {
                    sp.velocity_ned_m_s = d.normalize() * cruise;
                }
                OffboardSetpoint::Trajectory(sp)
            }
            FlightMode::Offboard => self
                .offboard
                .unwrap_or(OffboardSetpoint::Trajectory(self.hold)),
            FlightMode::Mission => self.navigate_mission(dt),
        }
    }

    /// Move the carrot `rtl_sp` towards `target` at MPC_XY_CRUISE; true once it is there.
    fn carrot(&mut self, target: Vector3<f64>, dt: f64) -> (TrajectorySetpoint, bool) {
        let cruise = self.nav.xy_cruise;
        let d = target - self.rtl_sp;
        let step = cruise * dt;
        let arrived = d.norm() <= step;
        if arrived {
            self.rtl_sp = target;
        } else {
            self.rtl_sp += d.normalize() * step;
        }
        let mut sp = TrajectorySetpoint::position(self.rtl_sp, self.hold.yaw_rad);
        if !arrived {
            sp.velocity_ned_m_s = d.normalize() * cruise;
        }
        (sp, arrived)
    }

    fn mission_item_done(&mut self) {
        self.mission_reached
            .push_back(self.mission_current.min(u16::MAX as usize) as u16);
        self.mission_current += 1;
        self.mission_sub = None;
        self.mission_hold_until_us = None;
        let est = self.estimate();
        self.rtl_sp = est.position_ned_m;
        self.hold = TrajectorySetpoint::position(est.position_ned_m, yaw_of(&est.attitude));
    }

    fn navigate_mission(&mut self, dt: f64) -> OffboardSetpoint {
        let est = self.estimate();
        let Some(item) = self.mission.get(self.mission_current).copied() else {
            // Mission complete: PX4 loiters at the last point.
            self.say("mission finished".into());
            self.enter_mode(FlightMode::Hold);
            return OffboardSetpoint::Trajectory(self.hold);
        };
        match item {
            MissionItem::Waypoint {
                position_ned_m,
                acceptance_m,
                hold_s,
            } => {
                let (sp, at_carrot) = self.carrot(position_ned_m, dt);
                let close = (est.position_ned_m - position_ned_m).norm() <= acceptance_m.max(0.05);
                if at_carrot && close {
                    let until = *self
                        .mission_hold_until_us
                        .get_or_insert(self.now_us + (hold_s.max(0.0) * 1e6) as u64);
                    if self.now_us >= until {
                        self.mission_item_done();
                    }
                }
                OffboardSetpoint::Trajectory(sp)
            }
            MissionItem::Takeoff { altitude_m } => {
                if self.mission_sub.is_none() {
                    self.landed = false;
                    self.takeoff_sp_z = est.position_ned_m.z;
                    self.takeoff_target_z = est.position_ned_m.z - altitude_m.max(0.1);
                    self.mission_sub = Some(FlightMode::Takeoff);
                }
                let speed = self.nav.tko_speed;
                self.takeoff_sp_z = (self.takeoff_sp_z - speed * dt).max(self.takeoff_target_z);
                let mut sp = self.hold;
                sp.position_ned_m.z = self.takeoff_sp_z;
                if (est.position_ned_m.z - self.takeoff_target_z).abs() < 0.15
                    && self.takeoff_sp_z <= self.takeoff_target_z
                {
                    self.mission_item_done();
                }
                OffboardSetpoint::Trajectory(sp)
            }
            MissionItem::Land => {
                // The land detector ends the mission by disarming.
                let mut sp = self.hold;
                sp.position_ned_m.z = f64::NAN;
                sp.velocity_ned_m_s = Vector3::new(f64::NAN, f64::NAN, self.nav.land_speed);
                OffboardSetpoint::Trajectory(sp)
            }
            MissionItem::ReturnToLaunch => {
                self.enter_mode(FlightMode::ReturnToLaunch);
                OffboardSetpoint::Trajectory(self.hold)
            }
        }
    }

    /// PX4's multicopter land detector, reduced: low vertical and horizontal speed and low thrust
    /// (below MPC_THR_MIN + LNDMC_LOW_T_THR·(hover − min)) held for LNDMC_TRIG_TIME.
    fn detect_landing(&mut self, est: &Estimate) {
        if !self.armed || self.mode == FlightMode::Takeoff {
            self.maybe_landed_since = None;
            return;
        }
        let p = self.nav;
        let still = est.velocity_ned_m_s.z.abs() < p.lnd_z_vel
            && est.velocity_ned_m_s.xy().norm() < p.lnd_xy_vel;
        let quiet = still && self.thrust_sp <= p.low_thrust;
        let trig_us = p.lnd_trig_us;
        let after_land = p.disarm_land_s;
        let preflight = p.disarm_preflight_s;
        if quiet {
            let since = *self.maybe_landed_since.get_or_insert(self.now_us);
            if !self.landed && self.now_us - since >= trig_us {
                self.landed = true;
                self.landed_since = Some(self.now_us);
                self.say("landing detected".into());
            }
        } else {
            // Leaving "landed" is a take-off decision (Takeoff or Offboard), not the detector's:
            // on the ground in Hold or Land the motors idle and nothing here raises thrust.
            self.maybe_landed_since = None;
        }
        // Auto-disarm after landing (COM_DISARM_LAND) or when never taking off (COM_DISARM_PRFLT).
        if self.landed {
            let landed_for = self.landed_since.map(|t| self.now_us - t);
            let after_landing =
                after_land > 0.0 && landed_for.is_some_and(|d| d as f64 >= after_land * 1e6);
            let never_took_off = preflight > 0.0
                && self.landed_since.is_none()
                && matches!(self.mode, FlightMode::Hold | FlightMode::Land)
                && (self.now_us - self.armed_at_us) as f64 >= preflight * 1e6;
            if after_landing || never_took_off {
                self.disarm();
            }
        }
    }

    /// One IMU sample: estimator, then whichever loops are due, then the motor outputs.
    pub fn on_imu(&mut self, s: ImuSample) {
        self.refresh_params();
        self.now_us = s.time_us;
        self.estimator.push_imu(s);
        let est = self.estimator.estimate();
        let dt = s.dt_s;

        // vehicle_angular_velocity: bias-corrected, low-passed gyro and its filtered derivative.
        let raw = s.gyro_rad_s - est.gyro_bias_rad_s;
        let rate = self.gyro_lpf.apply(raw);
        let accel_raw = match self.prev_rate {
            Some(p) if dt > 0.0 => (rate - p) / dt,
            _ => Vector3::zeros(),
        };
        self.prev_rate = Some(rate);
        let ang_accel = self.dgyro_lpf.apply(accel_raw);

        let pos_div = u64::from(self.rates.position_divider.max(1));
        let att_div = u64::from(self.rates.attitude_divider.max(1));
        let count = self.imu_count;
        self.imu_count += 1;

        if count.is_multiple_of(pos_div) {
            let pdt = dt * pos_div as f64;
            let vel_dot_raw = match self.prev_vel {
                Some(v) => (est.velocity_ned_m_s - v) / pdt,
                None => Vector3::zeros(),
            };
            self.prev_vel = Some(est.velocity_ned_m_s);
            self.vel_dot = self.veld_lpf.apply(vel_dot_raw);
            self.check_offboard_loss();
            if self.armed && self.mode == FlightMode::Takeoff {
                self.landed = false;
            }
            let sp = self.navigate(pdt);
            let yaw = yaw_of(&est.attitude);
            match sp {
                OffboardSetpoint::Trajectory(t) => {
                    if self.armed && self.mode == FlightMode::Offboard {
                        self.landed = false;
                    }
                    let out = self.pos.update(
                        &t,
                        est.position_ned_m,
                        est.velocity_ned_m_s,
                        self.vel_dot,
                        yaw,
                        pdt,
                    );
                    let out = out.filter(|o| {
                        o.thrust_ned.iter().all(|x| x.is_finite()) && o.yaw_sp_rad.is_finite()
                    });
                    match out {
                        Some(o) => {
                            let (q, thr) = thrust_to_attitude(o.thrust_ned, o.yaw_sp_rad);
                            self.att_sp = q;
                            self.thrust_sp = thr;
                            self.yawspeed_sp = o.yawspeed_sp_rad_s;
                        }
                        None => {
                            // An unusable setpoint (or a non-finite result): level, hover
                            // thrust, as PX4's failsafe setpoint does until the commander reacts.
                            let (q, _) = thrust_to_attitude(Vector3::new(0.0, 0.0, -1.0), yaw);
                            self.att_sp = q;
                            self.thrust_sp = self.pos.gains.hover_thrust;
                            self.yawspeed_sp = 0.0;
                        }
                    }
                }
                OffboardSetpoint::Attitude { attitude, thrust } => {
                    self.landed = false;
                    self.att_sp = attitude;
                    self.thrust_sp = thrust.clamp(0.0, 1.0);
                    self.yawspeed_sp = 0.0;
                }
                OffboardSetpoint::Rates { thrust, .. } => {
                    self.landed = false;
                    self.thrust_sp = thrust.clamp(0.0, 1.0);
                }
            }
            self.detect_landing(&est);
        }

        let rates_mode = matches!(
            (self.mode, self.offboard),
            (FlightMode::Offboard, Some(OffboardSetpoint::Rates { .. }))
        );
        if rates_mode {
            if let Some(OffboardSetpoint::Rates {
                rates_frd_rad_s, ..
            }) = self.offboard
            {
                self.rate_sp = rates_frd_rad_s;
            }
        } else if count.is_multiple_of(att_div) {
            self.rate_sp = attitude_control(
                &self.att_gains,
                &est.attitude,
                &self.att_sp,
                self.yawspeed_sp,
            );
        }

        let on_ground_idle =
            self.landed && matches!(self.mode, FlightMode::Hold | FlightMode::Land);
        if !self.armed || on_ground_idle {
            self.motors = [0.0; MAX_ROTORS];
            self.rate.reset_integral();
            self.pos.reset_integral();
            return;
        }
        let torque = self
            .rate
            .update(rate, self.rate_sp, ang_accel, dt, self.landed);
        let Ok(alloc) = &self.alloc else {
            self.motors = [0.0; MAX_ROTORS];
            return;
        };
        let out = alloc.allocate(torque, Vector3::new(0.0, 0.0, -self.thrust_sp));
        self.rate.set_saturation(out.unallocated_torque);
        let n = alloc.rotor_count().min(MAX_CA_ROTORS);
        let mut motors = [0.0; MAX_ROTORS];
        for (m, a) in motors.iter_mut().zip(out.actuators.iter()).take(n) {
            *m = apply_thrust_model(*a, self.thr_mdl_fac);
        }
        self.motors = motors;
    }
}
