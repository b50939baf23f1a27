//! The SITL vehicle's protocol logic, sans-IO: what PX4 SITL says and how it answers.
//!
//! Streams (PX4's default rates on a UDP link, rounded): HEARTBEAT, SYS_STATUS and BATTERY_STATUS
//! at 1 Hz, ATTITUDE at 50 Hz, LOCAL_POSITION_NED, ODOMETRY and GLOBAL_POSITION_INT (the estimate;
//! global about the simulated home) at 30 Hz, TIMESYNC
//! requests at 10 Hz once a peer has spoken, STATUSTEXT for the vehicle's messages,
//! MISSION_CURRENT at 1 Hz and MISSION_ITEM_REACHED as items complete.
//!
//! Commands (COMMAND_LONG → COMMAND_ACK): COMPONENT_ARM_DISARM (with pre-arm checks; 21196 in
//! param2 forces a disarm), DO_SET_MODE (PX4 custom modes: POSCTL/LOITER → hold, TAKEOFF, LAND,
//! RTL, MISSION, OFFBOARD), NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH; others are answered
//! UNSUPPORTED. A refused command is TEMPORARILY_REJECTED with a STATUSTEXT saying why, as PX4.
//!
//! Offboard: SET_ATTITUDE_TARGET (attitude + thrust, or body rates + thrust with the attitude
//! ignored) and SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (1) or MAV_FRAME_BODY_NED (8;
//! velocity/acceleration rotated by the current heading, position as an offset from the current
//! position), with PX4's `type_mask` grouping: the position, velocity and acceleration triples are
//! each used only when none of their three ignore bits is set, yaw and yaw rate separately.
//!
//! Parameters: PARAM_REQUEST_LIST/READ/SET/VALUE over the [`crate::params::ParamStore`]; INT32
//! values travel byte-wise in the float field (PX4's `MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_
//! BYTEWISE`); a PARAM_SET with the wrong type is refused with a STATUSTEXT.
//!
//! Missions: upload (MISSION_COUNT → MISSION_REQUEST_INT … → MISSION_ACK), download, clear, with
//! NAV_TAKEOFF, NAV_WAYPOINT, NAV_LAND and NAV_RETURN_TO_LAUNCH items in MAV_FRAME_LOCAL_NED
//! (x, y in 1e-4 m) or the global frames (converted about the simulated home, PX4 SITL's default
//! 47.397742 N, 8.545594 E, 488 m).
//!
//! Vision: either the simulator's own motion capture ([`VisionSource::Internal`]) or ODOMETRY
//! from the peer ([`VisionSource::External`]), stamped through the TIMESYNC offset once converged
//! and at arrival before, as PX4's `Timesync::sync_stamp`.
//!
//! GNSS: with a GPS module configured ([`SitlConfig::gps`]; none by default, as the paper's indoor
//! drone), [`super::gps`] takes GPS_RTCM_DATA, streams GPS_RAW_INT and feeds the estimator;
//! GLOBAL_POSITION_INT is the estimate projected about home either way (PX4 projects its local
//! position about the EKF origin).
//!
//! Known limits: no MAVLink signing towards the peer, no COMMAND_INT,
//! no MISSION_SET_CURRENT, no geofence/rally. The batteries (one per propulsion module, their
//! UAVCAN power boards, PX4's four BATTERY_STATUS instances) are [`super::power`]'s.

// PX4 still speaks several messages and frames the common dialect marks deprecated
// (MAV_FRAME_BODY_NED = 8 for offboard, MISSION_REQUEST from older ground stations, the
// *_INT global frames in mission items), so this module must too.
#![allow(deprecated)]

use super::power::{Power, PowerConfig};
use super::runner::SitlError;
use crate::control::position::TrajectorySetpoint;
use crate::lockstep::{Sim, SimConfig};
use crate::math::yaw_of;
use crate::params::{ParamKind, ParamValue};
use crate::vehicle::{CommandError, FlightMode, MissionItem, OffboardSetpoint};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use parcelgcs_airframe::AssembledDrone;
use parcelgcs_protocols::mav::common::*;
use parcelgcs_protocols::mav::{Px4Mode, TimesyncEstimator};

/// Where the estimator's vision comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VisionSource {
    /// The simulator's motion-capture model (standalone use, interop tests).
    Internal,
    /// ODOMETRY messages from the peer (the daemon relays mocap as PX4 expects).
    External,
}

/// SITL settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SitlConfig {
    pub sim: SimConfig,
    pub vision: VisionSource,
    pub system_id: u8,
    pub component_id: u8,
    /// The GPS module (an RTK rover with a compass); `None`: no GNSS.
    pub gps: Option<crate::gps::GpsConfig>,
    /// The modules' batteries and power boards.
    pub power: PowerConfig,
}

impl Default for SitlConfig {
    fn default() -> Self {
        Self {
            sim: SimConfig::default(),
            vision: VisionSource::Internal,
            system_id: 1,
            component_id: 1,
            gps: None,
            power: PowerConfig::default(),
        }
    }
}

/// PX4 SITL's default home, used to convert global mission items.
pub(crate) const HOME_LAT_DEG: f64 = 47.397742;
pub(crate) const HOME_LON_DEG: f64 = 8.545594;
pub(crate) const HOME_ALT_M: f64 = 488.0;
pub(crate) const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// PX4's magic number in COMPONENT_ARM_DISARM param2 that forces the action.
const FORCE_MAGIC: f32 = 21196.0;

/// A stream: period and next due time, µs.
#[derive(Debug, Clone, Copy)]
struct Stream {
    period_us: u64,
    next_us: u64,
}

impl Stream {
    fn hz(hz: u64) -> Self {
        Self {
            period_us: 1_000_000 / hz.max(1),
            next_us: 0,
        }
    }

    fn due(&mut self, now: u64) -> bool {
        if now >= self.next_us {
            self.next_us = now.max(self.next_us) + self.period_us;
            true
        } else {
            false
        }
    }
}

#[derive(Debug, Clone)]
enum MissionTransfer {
    Idle,
    /// Receiving `count` items from the peer.
    Uploading {
        count: u16,
        items: Vec<MISSION_ITEM_INT_DATA>,
    },
}

/// The SITL vehicle.
#[derive(Debug)]
pub struct SitlVehicle {
    sim: Sim,
    config: SitlConfig,
    timesync: TimesyncEstimator,
    peer_seen: bool,
    param_stream: Option<usize>,
    heartbeat: Stream,
    sys_status: Stream,
    attitude: Stream,
    position: Stream,
    timesync_req: Stream,
    mission_current: Stream,
    mission_raw: Vec<MISSION_ITEM_INT_DATA>,
    transfer: MissionTransfer,
    power: Power,
    last_time_us: u64,
    gps: Option<super::gps::GpsModule>,
    logs: super::logs::LogServer,
}

/// The longest prefix of `s` that fits STATUSTEXT's 50 bytes without splitting a character
/// (a parameter name from outside may hold any UTF-8).
pub(crate) fn fit50(s: &str) -> &str {
    let mut end = s.len().min(50);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s.get(..end).unwrap_or("")
}

fn statustext(severity: MavSeverity, s: &str) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: fit50(s).into(),
        ..Default::default()
    })
}

fn text(s: &str) -> MavMessage {
    statustext(MavSeverity::MAV_SEVERITY_INFO, s)
}

fn warn(s: &str) -> MavMessage {
    statustext(MavSeverity::MAV_SEVERITY_CRITICAL, s)
}

fn param_id_str(id: &mavlink::types::CharArray<16>) -> String {
    id.to_str().unwrap_or("").trim_end_matches('\0').to_string()
}

impl SitlVehicle {
    pub fn new(drone: &AssembledDrone, mut config: SitlConfig) -> Result<Self, SitlError> {
        if config.vision == VisionSource::External {
            config.sim.mocap = None;
        }
        let sim = Sim::new(drone, config.sim.clone())?;
        let gps = config.gps.clone().map(super::gps::GpsModule::new);
        let power = Power::new(drone, &config.power)?;
        Ok(Self {
            sim,
            config,
            timesync: TimesyncEstimator::default(),
            peer_seen: false,
            param_stream: None,
            heartbeat: Stream::hz(1),
            sys_status: Stream::hz(1),
            attitude: Stream::hz(50),
            position: Stream::hz(30),
            timesync_req: Stream::hz(10),
            mission_current: Stream::hz(1),
            mission_raw: Vec::new(),
            transfer: MissionTransfer::Idle,
            power,
            last_time_us: 0,
            gps,
            logs: super::logs::LogServer::new(),
        })
    }

    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    pub fn sim_mut(&mut self) -> &mut Sim {
        &mut self.sim
    }

    /// The GPS module, when one is configured.
    pub fn gps(&self) -> Option<&super::gps::GpsModule> {
        self.gps.as_ref()
    }

    pub fn power(&self) -> &Power {
        &self.power
    }

    pub fn power_mut(&mut self) -> &mut Power {
        &mut self.power
    }

    /// Whether the TIMESYNC filter has converged (ODOMETRY stamps are mapped from then on).
    pub fn timesync_converged(&self) -> bool {
        self.timesync.converged()
    }

    pub fn system_id(&self) -> u8 {
        self.config.system_id
    }

    pub fn component_id(&self) -> u8 {
        self.config.component_id
    }

    fn now_us(&self) -> u64 {
        self.sim.time_us()
    }

    fn mav_type(&self) -> MavType {
        match self.sim.physics().airframe().rotor_count() {
            4 => MavType::MAV_TYPE_QUADROTOR,
            6 => MavType::MAV_TYPE_HEXAROTOR,
            8 => MavType::MAV_TYPE_OCTOROTOR,
            _ => MavType::MAV_TYPE_GENERIC_MULTIROTOR,
        }
    }

    /// PX4's custom mode for the vehicle's flight mode.
    pub fn px4_mode(&self) -> Px4Mode {
        match self.sim.status().mode {
            FlightMode::Hold => Px4Mode::AutoLoiter,
            FlightMode::Takeoff => Px4Mode::AutoTakeoff,
            FlightMode::Land => Px4Mode::AutoLand,
            FlightMode::ReturnToLaunch => Px4Mode::AutoRtl,
            FlightMode::Offboard => Px4Mode::Offboard,
            FlightMode::Mission => Px4Mode::AutoMission,
        }
    }

    fn heartbeat_msg(&self) -> MavMessage {
        let st = self.sim.status();
        // PX4's get_mavlink_mode_state: custom mode always, armed flag, and for auto/offboard
        // modes AUTO | GUIDED | STABILIZE.
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        if st.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.px4_mode().custom_mode(),
            mavtype: self.mav_type(),
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: base,
            system_status: if st.armed {
                MavState::MAV_STATE_ACTIVE
            } else {
                MavState::MAV_STATE_STANDBY
            },
            mavlink_version: 3,
        })
    }

    fn attitude_msg(&self) -> MavMessage {
        let e = self.sim.estimate();
        let (roll, pitch, yaw) = e.attitude.euler_angles();
        let w = self.sim.truth().rate_frd_rad_s - e.gyro_bias_rad_s;
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: (self.now_us() / 1000) as u32,
            roll: roll as f32,
            pitch: pitch as f32,
            yaw: yaw as f32,
            rollspeed: w.x as f32,
            pitchspeed: w.y as f32,
            yawspeed: w.z as f32,
        })
    }

    /// GLOBAL_POSITION_INT from the local estimate about the simulated home (no GNSS is
    /// simulated; the origin is PX4 SITL's default home).
    fn global_position_msg(&self) -> MavMessage {
        let e = self.sim.estimate();
        let p = e.position_ned_m;
        let v = e.velocity_ned_m_s;
        let ground_z = self.sim.vehicle().home().z;
        let lat = HOME_LAT_DEG + (p.x / EARTH_RADIUS_M).to_degrees();
        let lon =
            HOME_LON_DEG + (p.y / (EARTH_RADIUS_M * HOME_LAT_DEG.to_radians().cos())).to_degrees();
        let yaw = yaw_of(&e.attitude).to_degrees().rem_euclid(360.0);
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: (self.now_us() / 1000) as u32,
            lat: (lat * 1e7) as i32,
            lon: (lon * 1e7) as i32,
            alt: ((HOME_ALT_M - (p.z - ground_z)) * 1000.0) as i32,
            relative_alt: (-(p.z - ground_z) * 1000.0) as i32,
            vx: (v.x * 100.0) as i16,
            vy: (v.y * 100.0) as i16,
            vz: (v.z * 100.0) as i16,
            hdg: (yaw * 100.0) as u16,
        })
    }

    fn position_msgs(&self) -> [MavMessage; 2] {
        let e = self.sim.estimate();
        let p = e.position_ned_m;
        let v = e.velocity_ned_m_s;
        let q = e.attitude;
        let w = self.sim.truth().rate_frd_rad_s - e.gyro_bias_rad_s;
        [
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: (self.now_us() / 1000) as u32,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: v.z as f32,
            }),
            MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: self.now_us(),
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                vx: v.x as f32,
                vy: v.y as f32,
                vz: v.z as f32,
                rollspeed: w.x as f32,
                pitchspeed: w.y as f32,
                yawspeed: w.z as f32,
                pose_covariance: [f32::NAN; 21],
                velocity_covariance: [f32::NAN; 21],
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO,
                ..Default::default()
            }),
        ]
    }

    fn param_value(&self, index: usize) -> Option<MavMessage> {
        let store = self.sim.params();
        let p = store.by_index(index)?;
        let (value, kind) = match p.value {
            ParamValue::Float(f) => (f, MavParamType::MAV_PARAM_TYPE_REAL32),
            ParamValue::Int32(i) => (
                f32::from_ne_bytes(i.to_ne_bytes()),
                MavParamType::MAV_PARAM_TYPE_INT32,
            ),
        };
        Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: value,
            param_count: store.len().min(u16::MAX as usize) as u16,
            param_index: index.min(u16::MAX as usize) as u16,
            param_id: p.name.as_str().into(),
            param_type: kind,
        }))
    }

    fn ack(&self, command: MavCmd, result: MavResult, sys: u8, comp: u8) -> MavMessage {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            target_system: sys,
            target_component: comp,
            ..Default::default()
        })
    }

    fn refused(&self, command: MavCmd, why: &CommandError, sys: u8, comp: u8) -> Vec<MavMessage> {
        vec![
            warn(&format!("Preflight Fail: {why}")),
            self.ack(
                command,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                sys,
                comp,
            ),
        ]
    }

    fn command(&mut self, c: &COMMAND_LONG_DATA, sys: u8, comp: u8) -> Vec<MavMessage> {
        let cmd = c.command;
        let outcome: Result<(), CommandError> = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if c.param1 >= 0.5 {
                    self.sim.arm()
                } else {
                    // PX4 refuses a disarm in the air unless forced.
                    let st = self.sim.status();
                    if st.landed || c.param2 == FORCE_MAGIC {
                        self.sim.disarm();
                        Ok(())
                    } else {
                        return vec![
                            warn("Disarming denied: not landed"),
                            self.ack(cmd, MavResult::MAV_RESULT_TEMPORARILY_REJECTED, sys, comp),
                        ];
                    }
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let custom = (c.param1 as u32) & 1 != 0;
                if !custom {
                    return vec![self.ack(cmd, MavResult::MAV_RESULT_UNSUPPORTED, sys, comp)];
                }
                let mode = Px4Mode::from_numbers(c.param2 as u8, c.param3 as u8);
                let target = match mode {
                    Px4Mode::Posctl | Px4Mode::AutoLoiter | Px4Mode::Altctl => FlightMode::Hold,
                    Px4Mode::AutoTakeoff => FlightMode::Takeoff,
                    Px4Mode::AutoLand => FlightMode::Land,
                    Px4Mode::AutoRtl => FlightMode::ReturnToLaunch,
                    Px4Mode::AutoMission => FlightMode::Mission,
                    Px4Mode::Offboard => FlightMode::Offboard,
                    _ => {
                        return vec![self.ack(cmd, MavResult::MAV_RESULT_UNSUPPORTED, sys, comp)];
                    }
                };
                self.sim.set_mode(target)
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                // param7 is AMSL on PX4; without a global position here a finite value is taken
                // as height above the current position, NaN as MIS_TAKEOFF_ALT.
                let alt = f64::from(c.param7);
                self.sim.takeoff(alt.is_finite().then_some(alt))
            }
            MavCmd::MAV_CMD_NAV_LAND => self.sim.set_mode(FlightMode::Land),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => self.sim.set_mode(FlightMode::ReturnToLaunch),
            _ => return vec![self.ack(cmd, MavResult::MAV_RESULT_UNSUPPORTED, sys, comp)],
        };
        match outcome {
            Ok(()) => vec![self.ack(cmd, MavResult::MAV_RESULT_ACCEPTED, sys, comp)],
            Err(e) => self.refused(cmd, &e, sys, comp),
        }
    }

    fn position_target(&mut self, m: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> Vec<MavMessage> {
        use PositionTargetTypemask as T;
        let mask = m.type_mask;
        let group = |a: T, b: T, c: T| !(mask.contains(a) || mask.contains(b) || mask.contains(c));
        let use_pos = group(
            T::POSITION_TARGET_TYPEMASK_X_IGNORE,
            T::POSITION_TARGET_TYPEMASK_Y_IGNORE,
            T::POSITION_TARGET_TYPEMASK_Z_IGNORE,
        );
        let use_vel = group(
            T::POSITION_TARGET_TYPEMASK_VX_IGNORE,
            T::POSITION_TARGET_TYPEMASK_VY_IGNORE,
            T::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
        );
        let use_acc = group(
            T::POSITION_TARGET_TYPEMASK_AX_IGNORE,
            T::POSITION_TARGET_TYPEMASK_AY_IGNORE,
            T::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
        );
        let use_yaw = !mask.contains(T::POSITION_TARGET_TYPEMASK_YAW_IGNORE);
        let use_yaw_rate = !mask.contains(T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE);
        if mask.contains(T::POSITION_TARGET_TYPEMASK_FORCE_SET) || !(use_pos || use_vel || use_acc)
        {
            // Force setpoints are not supported by PX4 either; nothing usable is not a setpoint.
            return Vec::new();
        }
        // A used field that is not finite makes the whole message unusable: it is dropped (and
        // so is not proof of life) rather than letting an infinity reach the controllers.
        let finite = |v: [f32; 3]| v.iter().all(|x| x.is_finite());
        if (use_pos && !finite([m.x, m.y, m.z]))
            || (use_vel && !finite([m.vx, m.vy, m.vz]))
            || (use_acc && !finite([m.afx, m.afy, m.afz]))
            || (use_yaw && !m.yaw.is_finite())
            || (use_yaw_rate && !m.yaw_rate.is_finite())
        {
            return vec![warn("offboard: setpoint with non-finite values dropped")];
        }
        let est = self.sim.estimate();
        let yaw_now = yaw_of(&est.attitude);
        let f = |x: f32| f64::from(x);
        let (mut p, mut v, mut a) = (
            Vector3::new(f(m.x), f(m.y), f(m.z)),
            Vector3::new(f(m.vx), f(m.vy), f(m.vz)),
            Vector3::new(f(m.afx), f(m.afy), f(m.afz)),
        );
        match m.coordinate_frame {
            MavFrame::MAV_FRAME_LOCAL_NED => {}
            MavFrame::MAV_FRAME_BODY_NED => {
                let r = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_now);
                p = est.position_ned_m + r * p;
                v = r * v;
                a = r * a;
            }
            _ => return vec![warn("offboard: unsupported coordinate frame")],
        }
        let nan = Vector3::repeat(f64::NAN);
        let mut yaw = if use_yaw { f(m.yaw) } else { f64::NAN };
        if m.coordinate_frame == MavFrame::MAV_FRAME_BODY_NED && yaw.is_finite() {
            yaw += yaw_now;
        }
        let sp = TrajectorySetpoint {
            position_ned_m: if use_pos { p } else { nan },
            velocity_ned_m_s: if use_vel { v } else { nan },
            acceleration_ned_m_s2: if use_acc { a } else { nan },
            yaw_rad: yaw,
            yawspeed_rad_s: if use_yaw_rate {
                f(m.yaw_rate)
            } else {
                f64::NAN
            },
        };
        self.sim
            .set_offboard_setpoint(OffboardSetpoint::Trajectory(sp));
        Vec::new()
    }

    /// SET_ATTITUDE_TARGET: an attitude with collective thrust, or (attitude ignored) body rates
    /// with thrust, as PX4's offboard attitude/rate control. Thrust is PX4's normalised collective
    /// in [0, 1]; `thrust_body` (bit 32) and a message that ignores the throttle are not
    /// supported.
    fn attitude_target(&mut self, m: &SET_ATTITUDE_TARGET_DATA) -> Vec<MavMessage> {
        use AttitudeTargetTypemask as A;
        let mask = m.type_mask;
        if mask.contains(A::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET)
            || mask.contains(A::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
            || !m.thrust.is_finite()
        {
            return vec![warn(
                "offboard: attitude target without collective thrust dropped",
            )];
        }
        let thrust = f64::from(m.thrust).clamp(0.0, 1.0);
        let sp = if mask.contains(A::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
            let rates = [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate];
            let ignore = [
                A::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
                A::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                A::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            ];
            let mut r = Vector3::zeros();
            for i in 0..3 {
                if !mask.contains(ignore[i]) {
                    if !rates[i].is_finite() {
                        return vec![warn("offboard: non-finite rate target dropped")];
                    }
                    r[i] = f64::from(rates[i]);
                }
            }
            OffboardSetpoint::Rates {
                rates_frd_rad_s: r,
                thrust,
            }
        } else {
            let q = m.q.map(f64::from);
            let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(norm.is_finite() && norm > 1e-3) {
                return vec![warn("offboard: invalid attitude quaternion dropped")];
            }
            let attitude = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
            OffboardSetpoint::Attitude { attitude, thrust }
        };
        self.sim.set_offboard_setpoint(sp);
        Vec::new()
    }

    fn param_set(&mut self, m: &PARAM_SET_DATA) -> Vec<MavMessage> {
        let name = param_id_str(&m.param_id);
        let Some((index, p)) = self.sim.params().lookup(&name) else {
            return vec![warn(&format!("param {name} unknown"))];
        };
        let kind = p.value.kind();
        let value = match (kind, m.param_type) {
            (ParamKind::Float, MavParamType::MAV_PARAM_TYPE_REAL32) => {
                ParamValue::Float(m.param_value)
            }
            (ParamKind::Int32, MavParamType::MAV_PARAM_TYPE_INT32) => {
                ParamValue::Int32(i32::from_ne_bytes(m.param_value.to_ne_bytes()))
            }
            _ => return vec![warn(&format!("param {name}: type mismatch"))],
        };
        match self.sim.params_mut().set(&name, value) {
            Ok(_) => self.param_value(index).into_iter().collect(),
            Err(e) => vec![warn(&format!("param {name}: {e}"))],
        }
    }

    fn mission_ack(&self, sys: u8, comp: u8, result: MavMissionResult) -> MavMessage {
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: sys,
            target_component: comp,
            mavtype: result,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            ..Default::default()
        })
    }

    fn request_item(&self, seq: u16, sys: u8, comp: u8) -> MavMessage {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: sys,
            target_component: comp,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        })
    }

    /// Convert received items to the navigator's, or say which one is unusable.
    fn convert_mission(
        items: &[MISSION_ITEM_INT_DATA],
        ground_z: f64,
    ) -> Result<Vec<MissionItem>, MavMissionResult> {
        let mut out = Vec::with_capacity(items.len());
        for it in items {
            let local = |it: &MISSION_ITEM_INT_DATA| -> Result<Vector3<f64>, MavMissionResult> {
                match it.frame {
                    MavFrame::MAV_FRAME_LOCAL_NED => Ok(Vector3::new(
                        f64::from(it.x) * 1e-4,
                        f64::from(it.y) * 1e-4,
                        f64::from(it.z),
                    )),
                    MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                    | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                    | MavFrame::MAV_FRAME_GLOBAL_INT
                    | MavFrame::MAV_FRAME_GLOBAL => {
                        let lat = f64::from(it.x) * 1e-7;
                        let lon = f64::from(it.y) * 1e-7;
                        let n = (lat - HOME_LAT_DEG).to_radians() * EARTH_RADIUS_M;
                        let e = (lon - HOME_LON_DEG).to_radians()
                            * EARTH_RADIUS_M
                            * HOME_LAT_DEG.to_radians().cos();
                        let relative = matches!(
                            it.frame,
                            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                        );
                        let up = if relative {
                            f64::from(it.z)
                        } else {
                            f64::from(it.z) - HOME_ALT_M
                        };
                        Ok(Vector3::new(n, e, ground_z - up))
                    }
                    _ => Err(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME),
                }
            };
            let item = match it.command {
                MavCmd::MAV_CMD_NAV_WAYPOINT => MissionItem::Waypoint {
                    position_ned_m: local(it)?,
                    acceptance_m: if it.param2 > 0.0 {
                        f64::from(it.param2)
                    } else {
                        0.5
                    },
                    hold_s: f64::from(it.param1.max(0.0)),
                },
                MavCmd::MAV_CMD_NAV_TAKEOFF => {
                    let up = ground_z - local(it)?.z;
                    MissionItem::Takeoff {
                        altitude_m: if up > 0.1 { up } else { 2.5 },
                    }
                }
                MavCmd::MAV_CMD_NAV_LAND => MissionItem::Land,
                MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => MissionItem::ReturnToLaunch,
                _ => return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED),
            };
            if let MissionItem::Waypoint { position_ned_m, .. } = item
                && !position_ned_m.iter().all(|x| x.is_finite())
            {
                return Err(MavMissionResult::MAV_MISSION_INVALID);
            }
            out.push(item);
        }
        Ok(out)
    }

    fn mission_message(&mut self, msg: &MavMessage, sys: u8, comp: u8) -> Vec<MavMessage> {
        match msg {
            MavMessage::MISSION_COUNT(m) => {
                if m.mission_type != MavMissionType::MAV_MISSION_TYPE_MISSION {
                    return vec![self.mission_ack(
                        sys,
                        comp,
                        MavMissionResult::MAV_MISSION_UNSUPPORTED,
                    )];
                }
                if m.count == 0 {
                    self.mission_raw.clear();
                    self.sim.vehicle_mut().set_mission(Vec::new());
                    return vec![self.mission_ack(
                        sys,
                        comp,
                        MavMissionResult::MAV_MISSION_ACCEPTED,
                    )];
                }
                self.transfer = MissionTransfer::Uploading {
                    count: m.count,
                    items: Vec::new(),
                };
                vec![self.request_item(0, sys, comp)]
            }
            MavMessage::MISSION_ITEM_INT(it) => {
                let MissionTransfer::Uploading { count, items } = &mut self.transfer else {
                    return Vec::new();
                };
                let expected = items.len() as u16;
                if it.seq != expected {
                    // Out of sequence: ask again for the one we need.
                    let (c, e) = (*count, expected);
                    let _ = c;
                    return vec![self.request_item(e, sys, comp)];
                }
                items.push(it.clone());
                if (items.len() as u16) < *count {
                    let next = items.len() as u16;
                    return vec![self.request_item(next, sys, comp)];
                }
                let items = std::mem::take(items);
                self.transfer = MissionTransfer::Idle;
                let ground_z = self.sim.vehicle().home().z;
                match Self::convert_mission(&items, ground_z) {
                    Ok(converted) => {
                        self.sim.vehicle_mut().set_mission(converted);
                        self.mission_raw = items;
                        vec![self.mission_ack(sys, comp, MavMissionResult::MAV_MISSION_ACCEPTED)]
                    }
                    Err(r) => vec![self.mission_ack(sys, comp, r)],
                }
            }
            MavMessage::MISSION_REQUEST_LIST(_) => {
                vec![MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: self.mission_raw.len().min(u16::MAX as usize) as u16,
                    target_system: sys,
                    target_component: comp,
                    mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
                    ..Default::default()
                })]
            }
            MavMessage::MISSION_REQUEST_INT(r) => self.mission_item_reply(r.seq, sys, comp),
            MavMessage::MISSION_REQUEST(r) => self.mission_item_reply(r.seq, sys, comp),
            MavMessage::MISSION_CLEAR_ALL(_) => {
                self.mission_raw.clear();
                self.sim.vehicle_mut().set_mission(Vec::new());
                vec![self.mission_ack(sys, comp, MavMissionResult::MAV_MISSION_ACCEPTED)]
            }
            _ => Vec::new(),
        }
    }

    fn mission_item_reply(&self, seq: u16, sys: u8, comp: u8) -> Vec<MavMessage> {
        match self.mission_raw.get(usize::from(seq)) {
            Some(it) => {
                let mut it = it.clone();
                it.target_system = sys;
                it.target_component = comp;
                it.current = u8::from(usize::from(seq) == self.sim.vehicle().mission_current());
                vec![MavMessage::MISSION_ITEM_INT(it)]
            }
            None => {
                vec![self.mission_ack(sys, comp, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)]
            }
        }
    }

    /// Handle one message from a peer (`sys`, `comp`); returns the replies.
    pub fn handle(&mut self, sys: u8, comp: u8, msg: &MavMessage) -> Vec<MavMessage> {
        self.peer_seen = true;
        let targets_us = |ts: u8, tc: u8| {
            (ts == 0 || ts == self.config.system_id) && (tc == 0 || tc == self.config.component_id)
        };
        match msg {
            MavMessage::HEARTBEAT(_) => Vec::new(),
            MavMessage::TIMESYNC(t) => {
                let now_ns = self.now_us() * 1000;
                if let Some((tc1, ts1)) = TimesyncEstimator::answer(t.tc1, t.ts1, now_ns) {
                    vec![MavMessage::TIMESYNC(TIMESYNC_DATA {
                        tc1,
                        ts1,
                        target_system: sys,
                        target_component: comp,
                    })]
                } else {
                    let _ = self.timesync.update(t.tc1, t.ts1, now_ns);
                    Vec::new()
                }
            }
            MavMessage::COMMAND_LONG(c) if targets_us(c.target_system, c.target_component) => {
                self.command(c, sys, comp)
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) if targets_us(m.target_system, 0) => {
                self.position_target(m)
            }
            MavMessage::SET_ATTITUDE_TARGET(m) if targets_us(m.target_system, 0) => {
                self.attitude_target(m)
            }
            MavMessage::ODOMETRY(o) if self.config.vision == VisionSource::External => {
                self.logs.odometry(self.now_us(), o);
                let q = UnitQuaternion::from_quaternion(Quaternion::new(
                    f64::from(o.q[0]),
                    f64::from(o.q[1]),
                    f64::from(o.q[2]),
                    f64::from(o.q[3]),
                ));
                let p = Vector3::new(f64::from(o.x), f64::from(o.y), f64::from(o.z));
                if p.iter().all(|x| x.is_finite()) && q.coords.iter().all(|x| x.is_finite()) {
                    // local = remote + offset; the estimator's offset is remote − local.
                    let offset = self
                        .timesync
                        .converged()
                        .then(|| -self.timesync.offset_ns() / 1000);
                    self.sim.push_odometry(o.time_usec, p, q, offset);
                }
                Vec::new()
            }
            MavMessage::PARAM_REQUEST_LIST(m)
                if targets_us(m.target_system, m.target_component) =>
            {
                self.param_stream = Some(0);
                Vec::new()
            }
            MavMessage::PARAM_REQUEST_READ(m)
                if targets_us(m.target_system, m.target_component) =>
            {
                let index = if m.param_index >= 0 {
                    Some(m.param_index as usize)
                } else {
                    self.sim
                        .params()
                        .lookup(&param_id_str(&m.param_id))
                        .map(|(i, _)| i)
                };
                index
                    .and_then(|i| self.param_value(i))
                    .into_iter()
                    .collect()
            }
            MavMessage::PARAM_SET(m) if targets_us(m.target_system, m.target_component) => {
                self.param_set(m)
            }
            MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_CLEAR_ALL(_) => self.mission_message(msg, sys, comp),
            MavMessage::GPS_RTCM_DATA(m) => {
                let now = self.now_us();
                if let Some(gps) = self.gps.as_mut() {
                    gps.on_rtcm(m, now);
                }
                Vec::new()
            }
            MavMessage::LOG_REQUEST_LIST(_)
            | MavMessage::LOG_REQUEST_DATA(_)
            | MavMessage::LOG_REQUEST_END(_)
            | MavMessage::LOG_ERASE(_) => {
                let (system, component) = (self.config.system_id, self.config.component_id);
                self.logs.handle(msg, system, component)
            }
            _ => Vec::new(),
        }
    }

    /// Advance simulated time by `dt_s` and return the telemetry that fell due, in time order.
    pub fn advance(&mut self, dt_s: f64) -> Vec<MavMessage> {
        let mut out = Vec::new();
        let end = self.now_us() + (dt_s.max(0.0) * 1e6) as u64;
        // Step in 1 ms slices so streams go out at their own rates even in big steps.
        while self.now_us() < end {
            let slice = ((end - self.now_us()) as f64 * 1e-6).min(0.001);
            self.sim.step(slice);
            if self.now_us() == self.last_time_us {
                break;
            }
            let dt_s = (self.now_us() - self.last_time_us) as f64 * 1e-6;
            self.power.step(&self.sim, dt_s);
            self.last_time_us = self.now_us();
            let mark = out.len();
            self.emit(&mut out);
            self.logs
                .record(&self.sim, out.get(mark..).unwrap_or_default());
            self.logs.poll(&mut out);
        }
        // TIMESYNC requests last, stamped with the time the step ends: the runner sends a step's
        // messages when the step is done, and PX4 stamps ts1 as it sends. A stamp from inside a
        // long catch-up step would make the round trip look that long, and the filter drop it.
        let now = self.now_us();
        if self.peer_seen && self.timesync_req.due(now) {
            let (tc1, ts1) = TimesyncEstimator::request(now * 1000);
            out.push(MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1,
                ts1,
                target_system: 0,
                target_component: 0,
            }));
        }
        out
    }

    fn emit(&mut self, out: &mut Vec<MavMessage>) {
        let now = self.now_us();
        if let Some(gps) = self.gps.as_mut() {
            out.extend(gps.step(&mut self.sim));
        }
        if self.heartbeat.due(now) {
            out.push(self.heartbeat_msg());
        }
        if self.sys_status.due(now) {
            out.push(self.power.sys_status_msg());
            out.extend(self.power.battery_status_msgs());
        }
        if self.attitude.due(now) {
            out.push(self.attitude_msg());
        }
        if self.position.due(now) {
            out.extend(self.position_msgs());
            out.push(self.global_position_msg());
        }
        if self.mission_current.due(now) && !self.mission_raw.is_empty() {
            out.push(MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq: self.sim.vehicle().mission_current().min(u16::MAX as usize) as u16,
                total: self.mission_raw.len().min(u16::MAX as usize) as u16,
                ..Default::default()
            }));
        }
        for seq in self.sim.vehicle_mut().take_reached() {
            out.push(MavMessage::MISSION_ITEM_REACHED(
                MISSION_ITEM_REACHED_DATA { seq },
            ));
        }
        for m in self.sim.vehicle_mut().take_messages() {
            out.push(text(&m));
        }
        if let Some(next) = self.param_stream {
            // 20 values per millisecond slice: the whole list in well under a second.
            let n = self.sim.params().len();
            let end = (next + 20).min(n);
            for i in next..end {
                out.extend(self.param_value(i));
            }
            self.param_stream = (end < n).then_some(end);
        }
    }
}
