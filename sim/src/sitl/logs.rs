//! The SITL vehicle's flight logs: a ULog per arm cycle, and PX4's MAVLink log protocol to fetch
//! them — sans-IO, like the rest of [`super::logic`].
//!
//! Recording follows PX4's logger with its default `SDLOG_MODE` 0 ("from arming until
//! disarm"): arming opens a log (header, info, every parameter, the formats), disarming closes it
//! and files it with the finished ones. The topics and intervals are PX4's default set
//! (`logged_topics.cpp`, v1.14): `vehicle_attitude` 50 ms, `vehicle_local_position`,
//! `vehicle_local_position_setpoint`, `actuator_motors` and `vehicle_visual_odometry` 100 ms,
//! `trajectory_setpoint` 200 ms, `vehicle_status` on change and at 1 Hz; `battery_status`, one
//! instance per BATTERY_STATUS id, each time the vehicle sends one (1 Hz). Field
//! names and types are PX4's (a subset of each message's fields); the vehicle's text messages
//! (its STATUSTEXT) are logged as `L` strings. Logs are kept in memory, the newest [`MAX_LOGS`].
//!
//! Serving behaves like PX4's `mavlink_log_handler`: LOG_REQUEST_LIST answers one LOG_ENTRY per
//! finished log in the requested id range (ids from 0, oldest first; with no log, a single entry
//! with `num_logs` 0); LOG_REQUEST_DATA starts (or replaces) a transfer of `count` bytes from
//! `ofs`, clamped to the file, sent as LOG_DATA of up to 90 bytes at [`CHUNKS_PER_MS`] per
//! millisecond of simulated time; a request at or past the end answers one LOG_DATA with
//! `count` 0; LOG_REQUEST_END stops the transfer; LOG_ERASE deletes every finished log.
//!
//! Known limits: no `time_utc` (the simulator has no real-time clock: 0, "not available" in the
//! MAVLink spec); the log being written is not listed; `vehicle_visual_odometry` is logged only
//! from ODOMETRY received from the peer (the internal mocap model's samples are inside the
//! simulator); `trajectory_setpoint` is the offboard setpoint (the auto modes' internal setpoints
//! are not exposed by the vehicle model).

use crate::lockstep::Sim;
use crate::params::ParamValue;
use crate::ulog::{LogLevel, Record, ULogError, ULogWriter};
use crate::vehicle::{FlightMode, OffboardSetpoint};
use nalgebra::UnitQuaternion;
use parcelgcs_protocols::mav::common::*;

/// Finished logs kept in memory; the oldest is dropped beyond this (a flight of Table 2 is about
/// 250 kB, so 16 logs stay under 5 MB).
pub const MAX_LOGS: usize = 16;
/// LOG_DATA messages per millisecond of simulated time: 360 kB/s, about what PX4 SITL reaches
/// on a loopback UDP link.
pub const CHUNKS_PER_MS: usize = 4;
/// LOG_DATA's payload size (MAVLink common.xml: `uint8_t data[90]`).
pub const CHUNK: usize = 90;

/// Interval of each logged topic, µs (PX4 `logged_topics.cpp` defaults).
const ATTITUDE_US: u64 = 50_000;
const LOCAL_POSITION_US: u64 = 100_000;
const SETPOINT_US: u64 = 100_000;
const MOTORS_US: u64 = 100_000;
const TRAJECTORY_US: u64 = 200_000;
const STATUS_US: u64 = 1_000_000;
const ODOMETRY_US: u64 = 100_000;

/// Formats: PX4's topic names with (a subset of) their message's fields, PX4's names and types.
const FORMATS: &[(&str, &str)] = &[
    (
        "vehicle_attitude",
        "uint64_t timestamp;uint64_t timestamp_sample;float[4] q;float[4] delta_q_reset;\
         uint8_t quat_reset_counter",
    ),
    (
        "vehicle_local_position",
        "uint64_t timestamp;uint64_t timestamp_sample;float x;float y;float z;float vx;float vy;\
         float vz;float ax;float ay;float az;float heading;bool xy_valid;bool z_valid;\
         bool v_xy_valid;bool v_z_valid",
    ),
    (
        "vehicle_local_position_setpoint",
        "uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;\
         float[3] acceleration;float[3] thrust;float yaw;float yawspeed",
    ),
    (
        "trajectory_setpoint",
        "uint64_t timestamp;float[3] position;float[3] velocity;float[3] acceleration;\
         float[3] jerk;float yaw;float yawspeed",
    ),
    (
        "actuator_motors",
        "uint64_t timestamp;uint64_t timestamp_sample;float[12] control;uint16_t reversible_flags",
    ),
    (
        "battery_status",
        "uint64_t timestamp;float voltage_v;float current_a;float discharged_mah;float remaining;\
         uint8_t cell_count;bool connected;uint8_t id",
    ),
    (
        "vehicle_status",
        "uint64_t timestamp;uint64_t armed_time;uint8_t arming_state;uint8_t nav_state;\
         uint8_t vehicle_type;bool failsafe",
    ),
    (
        "vehicle_visual_odometry",
        "uint64_t timestamp;uint64_t timestamp_sample;float[3] position;float[4] q;\
         float[3] velocity;float[3] angular_velocity;uint8_t pose_frame;uint8_t velocity_frame",
    ),
];

/// A finished log.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredLog {
    pub bytes: Vec<u8>,
    /// Seconds since 1970, 0 when not known.
    pub time_utc: u32,
}

#[derive(Debug, Clone, Copy)]
struct Due {
    period_us: u64,
    next_us: u64,
}

impl Due {
    fn every(period_us: u64, now: u64) -> Self {
        Self {
            period_us,
            next_us: now,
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

/// The log being written during one arm cycle.
#[derive(Debug)]
struct Recording {
    writer: ULogWriter,
    /// msg_id of each FORMATS entry, in order.
    ids: [u16; 8],
    /// msg_id of each battery_status instance subscribed so far (BATTERY_STATUS id → multi_id).
    batteries: Vec<(u8, u16)>,
    attitude: Due,
    local_position: Due,
    setpoint: Due,
    motors: Due,
    trajectory: Due,
    status: Due,
    odometry: Due,
    last_status: Option<(u8, u8)>,
    armed_at_us: u64,
    errors: u64,
}

/// PX4's `vehicle_status` nav_state for a flight mode (uORB vehicle_status.msg).
fn nav_state(mode: FlightMode) -> u8 {
    match mode {
        FlightMode::Mission => 3,
        FlightMode::Hold => 4,
        FlightMode::ReturnToLaunch => 5,
        FlightMode::Offboard => 14,
        FlightMode::Takeoff => 17,
        FlightMode::Land => 18,
    }
}

/// vehicle_status arming_state: 1 STANDBY (disarmed), 2 ARMED.
fn arming_state(armed: bool) -> u8 {
    if armed { 2 } else { 1 }
}

fn q4(q: &UnitQuaternion<f64>) -> [f32; 4] {
    [q.w as f32, q.i as f32, q.j as f32, q.k as f32]
}

fn v3(v: &nalgebra::Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

impl Recording {
    fn open(sim: &Sim) -> Result<Self, ULogError> {
        let now = sim.time_us();
        let mut w = ULogWriter::new(now);
        for (name, fields) in FORMATS {
            w.format(name, fields)?;
        }
        w.info_str("sys_name", "PX4")?;
        w.info_str("ver_hw", "PX4_SITL")?;
        w.info_str(
            "ver_sw",
            concat!("parcelgcs-sim ", env!("CARGO_PKG_VERSION")),
        )?;
        w.info_str("sys_toolchain", "rustc")?;
        w.info_str("sys_os_name", "parcelgcs-sim")?;
        w.info_i32("time_ref_utc", 0)?;
        let params = sim.params();
        for i in 0..params.len() {
            if let Some(p) = params.by_index(i) {
                match p.value {
                    crate::params::ParamValue::Float(f) => w.param_f32(&p.name, f)?,
                    crate::params::ParamValue::Int32(v) => w.param_i32(&p.name, v)?,
                }
            }
        }
        let mut ids = [0u16; 8];
        for (slot, (name, _)) in ids.iter_mut().zip(FORMATS) {
            // battery_status is subscribed per instance as BATTERY_STATUS messages show them.
            if *name != "battery_status" {
                *slot = w.add_logged(name, 0)?;
            }
        }
        w.log(
            LogLevel::Info,
            now,
            "[logger] logging started (SDLOG_MODE 0: arm to disarm)",
        )?;
        Ok(Self {
            writer: w,
            ids,
            attitude: Due::every(ATTITUDE_US, now),
            local_position: Due::every(LOCAL_POSITION_US, now),
            setpoint: Due::every(SETPOINT_US, now),
            motors: Due::every(MOTORS_US, now),
            trajectory: Due::every(TRAJECTORY_US, now),
            batteries: Vec::new(),
            status: Due::every(STATUS_US, now),
            odometry: Due::every(ODOMETRY_US, now),
            last_status: None,
            armed_at_us: now,
            errors: 0,
        })
    }

    fn put(&mut self, index: usize, r: &Record) {
        let id = self.ids.get(index).copied().unwrap_or(u16::MAX);
        if self.writer.data(id, r).is_err() {
            self.errors += 1;
        }
    }

    fn status(&mut self, sim: &Sim, now: u64, force: bool) {
        let st = sim.status();
        let key = (arming_state(st.armed), nav_state(st.mode));
        let changed = self.last_status != Some(key);
        if self.status.due(now) || changed || force {
            self.last_status = Some(key);
            let r = Record::new()
                .u64(now)
                .u64(self.armed_at_us)
                .u8(key.0)
                .u8(key.1)
                // VEHICLE_TYPE_ROTARY_WING.
                .u8(1)
                .bool(false);
            self.put(6, &r);
        }
    }

    fn sample(&mut self, sim: &Sim) {
        let now = sim.time_us();
        let e = sim.estimate();
        if self.attitude.due(now) {
            let r = Record::new()
                .u64(now)
                .u64(e.time_us)
                .f32s(&q4(&e.attitude))
                .f32s(&[f32::NAN; 4])
                .u8(0);
            self.put(0, &r);
        }
        if self.local_position.due(now) {
            let p = v3(&e.position_ned_m);
            let v = v3(&e.velocity_ned_m_s);
            let heading = crate::math::yaw_of(&e.attitude) as f32;
            let r = Record::new()
                .u64(now)
                .u64(e.time_us)
                .f32s(&p)
                .f32s(&v)
                // No acceleration estimate in the EKF stand-in.
                .f32s(&[f32::NAN; 3])
                .f32(heading)
                .bool(e.position_valid)
                .bool(e.position_valid)
                .bool(e.position_valid)
                .bool(e.position_valid);
            self.put(1, &r);
        }
        let traj = match sim.vehicle().offboard_setpoint() {
            Some(OffboardSetpoint::Trajectory(t)) if sim.status().mode == FlightMode::Offboard => {
                Some(t)
            }
            _ => None,
        };
        if self.setpoint.due(now) {
            let thrust = sim.status().collective_thrust as f32;
            let (p, v, a, yaw, yawspeed) = match traj {
                Some(t) => (
                    v3(&t.position_ned_m),
                    v3(&t.velocity_ned_m_s),
                    v3(&t.acceleration_ned_m_s2),
                    t.yaw_rad as f32,
                    t.yawspeed_rad_s as f32,
                ),
                None => (
                    [f32::NAN; 3],
                    [f32::NAN; 3],
                    [f32::NAN; 3],
                    f32::NAN,
                    f32::NAN,
                ),
            };
            let r = Record::new()
                .u64(now)
                .f32s(&p)
                .f32s(&v)
                .f32s(&a)
                // Collective thrust along body -z, in the NED frame's z as PX4 logs at hover.
                .f32s(&[0.0, 0.0, -thrust])
                .f32(yaw)
                .f32(yawspeed);
            self.put(2, &r);
        }
        if let Some(t) = traj
            && self.trajectory.due(now)
        {
            let r = Record::new()
                .u64(now)
                .f32s(&v3(&t.position_ned_m))
                .f32s(&v3(&t.velocity_ned_m_s))
                .f32s(&v3(&t.acceleration_ned_m_s2))
                .f32s(&[f32::NAN; 3])
                .f32(t.yaw_rad as f32)
                .f32(t.yawspeed_rad_s as f32);
            self.put(3, &r);
        }
        if self.motors.due(now) {
            let n = sim.physics().airframe().rotor_count();
            let mut control = [f32::NAN; 12];
            for (i, (c, u)) in control
                .iter_mut()
                .zip(sim.vehicle().motors().iter())
                .enumerate()
            {
                if i < n {
                    *c = *u as f32;
                }
            }
            let r = Record::new().u64(now).u64(now).f32s(&control).u16(0);
            self.put(4, &r);
        }
        self.status(sim, now, false);
    }

    /// One BATTERY_STATUS the vehicle sent: its `battery_status` instance (PX4 publishes
    /// BATTERY_STATUS from `battery_status`, one MAVLink id per uORB instance).
    fn battery(&mut self, now: u64, b: &BATTERY_STATUS_DATA) {
        let msg_id = match self.batteries.iter().find(|(id, _)| *id == b.id) {
            Some((_, m)) => *m,
            None => match self.writer.add_logged("battery_status", b.id) {
                Ok(m) => {
                    self.batteries.push((b.id, m));
                    m
                }
                Err(_) => {
                    self.errors += 1;
                    return;
                }
            },
        };
        // Cells: UINT16_MAX marks an unused one (common.xml).
        let cells: Vec<u16> = b
            .voltages
            .iter()
            .copied()
            .filter(|v| *v != u16::MAX)
            .collect();
        let voltage_v = cells.iter().map(|v| f32::from(*v)).sum::<f32>() / 1000.0;
        let current_a = if b.current_battery < 0 {
            f32::NAN
        } else {
            f32::from(b.current_battery) / 100.0
        };
        let remaining = if b.battery_remaining < 0 {
            f32::NAN
        } else {
            f32::from(b.battery_remaining) / 100.0
        };
        let r = Record::new()
            .u64(now)
            .f32(voltage_v)
            .f32(current_a)
            .f32(b.current_consumed as f32)
            .f32(remaining)
            .u8(u8::try_from(cells.len()).unwrap_or(u8::MAX))
            .bool(true)
            .u8(b.id);
        if self.writer.data(msg_id, &r).is_err() {
            self.errors += 1;
        }
    }

    fn odometry(&mut self, now: u64, o: &ODOMETRY_DATA) {
        let finite = [o.x, o.y, o.z, o.q[0], o.q[1], o.q[2], o.q[3]]
            .iter()
            .all(|v| v.is_finite());
        if finite && self.odometry.due(now) {
            let r = Record::new()
                .u64(now)
                .u64(o.time_usec)
                .f32s(&[o.x, o.y, o.z])
                .f32s(&o.q)
                .f32s(&[o.vx, o.vy, o.vz])
                .f32s(&[o.rollspeed, o.pitchspeed, o.yawspeed])
                // POSE_FRAME_NED, VELOCITY_FRAME_NED (uORB vehicle_odometry.msg).
                .u8(1)
                .u8(1);
            self.put(7, &r);
        }
    }
}

/// A STATUSTEXT severity as a ULog level (both are syslog's scale).
fn level(s: MavSeverity) -> LogLevel {
    match s {
        MavSeverity::MAV_SEVERITY_EMERGENCY => LogLevel::Emerg,
        MavSeverity::MAV_SEVERITY_ALERT => LogLevel::Alert,
        MavSeverity::MAV_SEVERITY_CRITICAL => LogLevel::Crit,
        MavSeverity::MAV_SEVERITY_ERROR => LogLevel::Err,
        MavSeverity::MAV_SEVERITY_WARNING => LogLevel::Warning,
        MavSeverity::MAV_SEVERITY_NOTICE => LogLevel::Notice,
        MavSeverity::MAV_SEVERITY_INFO => LogLevel::Info,
        MavSeverity::MAV_SEVERITY_DEBUG => LogLevel::Debug,
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Transfer {
    id: u16,
    next: u32,
    end: u32,
}

/// Logs and the log protocol of one SITL vehicle.
#[derive(Debug, Default)]
pub struct LogServer {
    logs: Vec<StoredLog>,
    recording: Option<Recording>,
    transfer: Option<Transfer>,
    /// Logs that could not be opened (a ULog error; should not happen with the fixed formats).
    pub open_errors: u64,
}

impl LogServer {
    pub fn new() -> Self {
        Self::default()
    }

    /// The finished logs, oldest first (index = log id).
    pub fn logs(&self) -> &[StoredLog] {
        &self.logs
    }

    /// Whether a log is being written (the vehicle is armed).
    pub fn recording(&self) -> bool {
        self.recording.is_some()
    }

    /// After every simulation slice, with what the vehicle sent in it: opens a log at arming,
    /// samples the topics that are due (battery_status and the text messages from the
    /// BATTERY_STATUS and STATUSTEXT among `emitted`), closes the log at disarming.
    pub fn record(&mut self, sim: &Sim, emitted: &[MavMessage]) {
        // SDLOG_MODE -1 is PX4's "logging disabled": nothing opens (a log already open still
        // closes at disarm, as PX4's logger reads the mode only when it would start one).
        let disabled =
            matches!(sim.params().get("SDLOG_MODE"), Some(ParamValue::Int32(m)) if m < 0);
        let armed = sim.status().armed && !(disabled && self.recording.is_none());
        let now = sim.time_us();
        if armed && self.recording.is_none() {
            match Recording::open(sim) {
                Ok(r) => self.recording = Some(r),
                Err(_) => self.open_errors += 1,
            }
        }
        let Some(r) = &mut self.recording else {
            return;
        };
        if armed {
            r.sample(sim);
        }
        for m in emitted {
            match m {
                MavMessage::BATTERY_STATUS(b) => r.battery(now, b),
                MavMessage::STATUSTEXT(t) => {
                    let text = t.text.to_str().unwrap_or("").trim_end_matches('\0');
                    let _ = r.writer.log(level(t.severity), now, text);
                }
                _ => {}
            }
        }
        if !armed {
            r.status(sim, now, true);
            let _ = r
                .writer
                .log(LogLevel::Info, now, "[logger] logging stopped (disarmed)");
            if let Some(r) = self.recording.take() {
                if self.logs.len() >= MAX_LOGS {
                    self.logs.remove(0);
                    // Ids shift with the list, as in PX4 after a file is deleted.
                    self.transfer = None;
                }
                self.logs.push(StoredLog {
                    bytes: r.writer.into_bytes(),
                    time_utc: 0,
                });
            }
        }
    }

    /// An ODOMETRY from the peer (external vision), logged as `vehicle_visual_odometry` while
    /// recording; non-finite poses are skipped, as the vehicle drops them.
    pub fn odometry(&mut self, now_us: u64, o: &ODOMETRY_DATA) {
        if let Some(r) = &mut self.recording {
            r.odometry(now_us, o);
        }
    }

    fn entry(&self, id: usize) -> MavMessage {
        let n = self.logs.len().min(usize::from(u16::MAX));
        let log = self.logs.get(id);
        MavMessage::LOG_ENTRY(LOG_ENTRY_DATA {
            time_utc: log.map_or(0, |l| l.time_utc),
            size: log.map_or(0, |l| u32::try_from(l.bytes.len()).unwrap_or(u32::MAX)),
            id: u16::try_from(id).unwrap_or(u16::MAX),
            num_logs: n as u16,
            last_log_num: n.saturating_sub(1) as u16,
        })
    }

    /// Handle one log-protocol message; those addressed to another system or component (0 is
    /// everyone) are ignored. Returns the replies.
    pub fn handle(&mut self, msg: &MavMessage, system: u8, component: u8) -> Vec<MavMessage> {
        let (ts, tc) = match msg {
            MavMessage::LOG_REQUEST_LIST(m) => (m.target_system, m.target_component),
            MavMessage::LOG_REQUEST_DATA(m) => (m.target_system, m.target_component),
            MavMessage::LOG_REQUEST_END(m) => (m.target_system, m.target_component),
            MavMessage::LOG_ERASE(m) => (m.target_system, m.target_component),
            _ => return Vec::new(),
        };
        if !((ts == 0 || ts == system) && (tc == 0 || tc == component)) {
            return Vec::new();
        }
        match msg {
            MavMessage::LOG_REQUEST_LIST(m) => {
                if self.logs.is_empty() {
                    return vec![self.entry(0)];
                }
                let last = usize::from(m.end).min(self.logs.len() - 1);
                (usize::from(m.start)..=last)
                    .map(|id| self.entry(id))
                    .collect()
            }
            MavMessage::LOG_REQUEST_DATA(m) => {
                let Some(log) = self.logs.get(usize::from(m.id)) else {
                    // PX4 ignores a request for a log it does not have.
                    self.transfer = None;
                    return Vec::new();
                };
                let size = u32::try_from(log.bytes.len()).unwrap_or(u32::MAX);
                if m.ofs >= size {
                    self.transfer = None;
                    return vec![MavMessage::LOG_DATA(LOG_DATA_DATA {
                        ofs: m.ofs,
                        id: m.id,
                        count: 0,
                        data: [0; CHUNK],
                    })];
                }
                let end = m.ofs.saturating_add(m.count).min(size);
                // A request for nothing (count 0) starts nothing.
                self.transfer = (end > m.ofs).then_some(Transfer {
                    id: m.id,
                    next: m.ofs,
                    end,
                });
                Vec::new()
            }
            MavMessage::LOG_REQUEST_END(_) => {
                self.transfer = None;
                Vec::new()
            }
            MavMessage::LOG_ERASE(_) => {
                self.logs.clear();
                self.transfer = None;
                Vec::new()
            }
            _ => Vec::new(),
        }
    }

    /// Once per millisecond slice: the LOG_DATA chunks of the running transfer.
    pub fn poll(&mut self, out: &mut Vec<MavMessage>) {
        for _ in 0..CHUNKS_PER_MS {
            let Some(t) = self.transfer else { return };
            let Some(log) = self.logs.get(usize::from(t.id)) else {
                self.transfer = None;
                return;
            };
            let n = (t.end - t.next).min(CHUNK as u32);
            let from = t.next as usize;
            let Some(bytes) = log.bytes.get(from..from + n as usize) else {
                self.transfer = None;
                return;
            };
            let mut data = [0u8; CHUNK];
            if let Some(dst) = data.get_mut(..bytes.len()) {
                dst.copy_from_slice(bytes);
            }
            out.push(MavMessage::LOG_DATA(LOG_DATA_DATA {
                ofs: t.next,
                id: t.id,
                count: n as u8,
                data,
            }));
            let next = t.next + n;
            self.transfer = (next < t.end).then_some(Transfer { next, ..t });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SimConfig;
    use crate::fixtures;

    impl LogServer {
        fn handle_all(&mut self, m: &MavMessage) -> Vec<MavMessage> {
            self.handle(m, 1, 1)
        }
    }

    fn server_with(bytes: Vec<u8>) -> LogServer {
        let mut s = LogServer::new();
        s.logs.push(StoredLog { bytes, time_utc: 0 });
        s
    }

    fn collect(s: &mut LogServer) -> Vec<LOG_DATA_DATA> {
        let mut out = Vec::new();
        for _ in 0..10_000 {
            let before = out.len();
            s.poll(&mut out);
            if out.len() == before {
                break;
            }
        }
        out.into_iter()
            .filter_map(|m| match m {
                MavMessage::LOG_DATA(d) => Some(d),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn an_empty_vehicle_lists_one_entry_with_no_logs() {
        let mut s = LogServer::new();
        let r = s.handle_all(&MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
            start: 0,
            end: 0xffff,
            ..Default::default()
        }));
        assert_eq!(r.len(), 1);
        let MavMessage::LOG_ENTRY(e) = &r[0] else {
            panic!("{r:?}")
        };
        assert_eq!((e.num_logs, e.size), (0, 0));
    }

    #[test]
    fn a_request_streams_ninety_byte_chunks_up_to_the_clamped_end() {
        let bytes: Vec<u8> = (0..200u32).map(|i| i as u8).collect();
        let mut s = server_with(bytes.clone());
        let r = s.handle_all(&MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs: 0,
            count: u32::MAX,
            id: 0,
            ..Default::default()
        }));
        assert!(r.is_empty());
        let chunks = collect(&mut s);
        let got: Vec<(u32, u8)> = chunks.iter().map(|c| (c.ofs, c.count)).collect();
        assert_eq!(got, vec![(0, 90), (90, 90), (180, 20)]);
        let mut joined = Vec::new();
        for c in &chunks {
            joined.extend_from_slice(&c.data[..usize::from(c.count)]);
        }
        assert_eq!(joined, bytes);
        // Past the end: one empty LOG_DATA.
        let r = s.handle_all(&MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs: 200,
            count: 90,
            id: 0,
            ..Default::default()
        }));
        assert!(matches!(&r[..], [MavMessage::LOG_DATA(d)] if d.count == 0 && d.ofs == 200));
        // A request for no bytes: nothing.
        s.handle_all(&MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs: 10,
            count: 0,
            id: 0,
            ..Default::default()
        }));
        assert!(collect(&mut s).is_empty());
        // Unknown id: nothing.
        let r = s.handle_all(&MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs: 0,
            count: 90,
            id: 3,
            ..Default::default()
        }));
        assert!(r.is_empty());
        assert!(collect(&mut s).is_empty());
    }

    #[test]
    fn requests_for_another_vehicle_are_ignored() {
        let mut s = server_with(vec![1; 100]);
        let r = s.handle(
            &MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
                start: 0,
                end: 0xffff,
                target_system: 9,
                target_component: 1,
            }),
            1,
            1,
        );
        assert!(r.is_empty());
    }

    #[test]
    fn request_end_stops_and_erase_forgets_the_logs() {
        let mut s = server_with(vec![7; 10_000]);
        s.handle_all(&MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs: 0,
            count: u32::MAX,
            id: 0,
            ..Default::default()
        }));
        let mut out = Vec::new();
        s.poll(&mut out);
        assert_eq!(out.len(), CHUNKS_PER_MS);
        s.handle_all(&MavMessage::LOG_REQUEST_END(Default::default()));
        assert!(collect(&mut s).is_empty());
        s.handle_all(&MavMessage::LOG_ERASE(Default::default()));
        assert!(s.logs().is_empty());
    }

    #[test]
    fn each_arm_cycle_is_its_own_log_and_the_oldest_go_beyond_the_limit() {
        let drone = fixtures::quad_x();
        let mut sim = Sim::new(&drone, SimConfig::default()).unwrap();
        let mut s = LogServer::new();
        sim.step(2.0);
        for cycle in 0..MAX_LOGS + 2 {
            sim.arm().unwrap();
            for _ in 0..(10 + cycle) {
                sim.step(0.001);
                s.record(&sim, &[]);
            }
            sim.disarm();
            sim.step(0.001);
            s.record(&sim, &[]);
        }
        assert_eq!(s.logs().len(), MAX_LOGS);
        let r = s.handle_all(&MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
            start: 0,
            end: 0xffff,
            ..Default::default()
        }));
        let ids: Vec<u16> = r
            .iter()
            .filter_map(|m| match m {
                MavMessage::LOG_ENTRY(e) => Some(e.id),
                _ => None,
            })
            .collect();
        assert_eq!(ids, (0..MAX_LOGS as u16).collect::<Vec<_>>());
        // The two oldest (the shortest flights) were dropped: sizes grow with the cycle.
        let sizes: Vec<usize> = s.logs().iter().map(|l| l.bytes.len()).collect();
        assert!(sizes.windows(2).all(|w| w[0] <= w[1]), "{sizes:?}");
        // A sub-range of the list.
        let r = s.handle_all(&MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
            start: 3,
            end: 4,
            ..Default::default()
        }));
        assert_eq!(r.len(), 2);
    }

    #[test]
    fn with_sdlog_mode_minus_one_an_arm_cycle_logs_nothing() {
        let drone = fixtures::quad_x();
        let mut sim = Sim::new(&drone, SimConfig::default()).unwrap();
        sim.params_mut()
            .set("SDLOG_MODE", ParamValue::Int32(-1))
            .unwrap();
        let mut s = LogServer::new();
        sim.step(2.0);
        sim.arm().unwrap();
        sim.takeoff(Some(2.0)).unwrap();
        for _ in 0..500 {
            sim.step(0.001);
            s.record(&sim, &[]);
        }
        assert!(!s.recording());
        sim.disarm();
        sim.step(0.001);
        s.record(&sim, &[]);
        assert!(s.logs().is_empty());
    }

    #[test]
    fn one_arm_cycle_writes_one_ulog_with_the_px4_topics() {
        let drone = fixtures::quad_x();
        let mut sim = Sim::new(&drone, SimConfig::default()).unwrap();
        let mut s = LogServer::new();
        // Let the estimator converge on the internal vision, then arm and hover a little.
        sim.step(2.0);
        s.record(&sim, &[]);
        assert!(!s.recording());
        sim.arm().unwrap();
        sim.takeoff(Some(2.0)).unwrap();
        let battery = MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
            voltages: [
                4000,
                4000,
                4000,
                4000,
                u16::MAX,
                u16::MAX,
                u16::MAX,
                u16::MAX,
                u16::MAX,
                u16::MAX,
            ],
            current_battery: 1250,
            battery_remaining: 90,
            id: 2,
            ..Default::default()
        });
        for i in 0..3000 {
            sim.step(0.001);
            let emitted = if i % 1000 == 0 {
                std::slice::from_ref(&battery)
            } else {
                &[]
            };
            s.record(&sim, emitted);
        }
        assert!(s.recording());
        sim.disarm();
        sim.step(0.001);
        s.record(&sim, &[]);
        assert!(!s.recording());
        assert_eq!(s.logs().len(), 1);
        let b = s.logs()[0].bytes.clone();
        let b = &b;
        assert_eq!(&b[..7], &crate::ulog::MAGIC);
        let text = String::from_utf8_lossy(b);
        for (name, _) in FORMATS {
            assert!(
                text.contains(&format!("{name}:uint64_t timestamp;")),
                "{name}"
            );
        }
        assert!(text.contains("float MC_ROLLRATE_P"));
        // battery_status is subscribed as instance 2, the BATTERY_STATUS id.
        let add = b
            .windows(b"battery_status".len() + 3)
            .any(|w| w.first() == Some(&2) && w.get(3..) == Some(&b"battery_status"[..]));
        assert!(add, "no battery_status subscription with multi_id 2");
        // The list now has it.
        let r = s.handle_all(&MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
            start: 0,
            end: 0xffff,
            ..Default::default()
        }));
        assert!(
            matches!(&r[..], [MavMessage::LOG_ENTRY(e)] if e.num_logs == 1 && e.id == 0 && e.size as usize == b.len())
        );
    }
}
