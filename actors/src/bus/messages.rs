//! The message types of the bus. Each is plain data: what an actor received or decided.
//!
//! Every type can describe itself for the logs ([`LogJson`]): a JSON schema and a JSON encoding.
//! Types with a Foxglove schema that fits use its name and field layout (`foxglove.Log`); the
//! rest use a schema generated from the Rust type, named `parcelgcs.<Type>`.

use base64::Engine as _;
use schemars::JsonSchema;
use serde::Serialize;

/// How a message is written to the logs.
pub trait LogJson: Serialize + JsonSchema {
    fn schema_name() -> &'static str;
    fn json_schema() -> String {
        serde_json::to_string(&schemars::schema_for!(Self)).unwrap_or_else(|_| "{}".into())
    }
    fn log_json(&self, _wall_ns: u64) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
    /// The topic of this one message where a type splits into several (raw MAVLink frames by
    /// direction); `None` for the type's own topic.
    fn instance_topic(&self) -> Option<&'static str> {
        None
    }
}

macro_rules! plain_schema {
    ($($ty:ident),* $(,)?) => {
        $(impl LogJson for $ty {
            fn schema_name() -> &'static str {
                concat!("parcelgcs.", stringify!($ty))
            }
        })*
    };
}

plain_schema!(
    LinkEvent,
    VehicleState,
    SysStatus,
    Attitude,
    LocalPosition,
    GlobalPosition,
    GpsRaw,
    VehicleBattery,
    StatusText,
    CommandAckEvent,
    ParamValueEvent,
    TimesyncEstimate,
    CommandOutcome,
    LinkStats,
    SupervisorEvent,
    LoggerStats,
    BatteryModule,
    SafetyEvent,
    CanLinkStats,
    MocapPrediction,
    MocapStatus,
    MocapDropout,
    RtkStatus,
    RtkEvent,
    MissionEvent,
    OffboardEvent,
    OffboardSetpoint,
    PreflightReport,
    LogDownloadEvent,
    ConfiguratorEvent,
    ParamUploadResult,
);

/// The vehicle's heartbeat came or went.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LinkEvent {
    pub up: bool,
    pub system_id: u8,
    /// Why the state changed ("heartbeat received", "no heartbeat for 3000 ms", ...).
    pub reason: String,
}

/// The vehicle's state from its HEARTBEAT.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct VehicleState {
    pub system_id: u8,
    pub component_id: u8,
    pub armed: bool,
    /// PX4 flight mode decoded from `custom_mode` ("POSCTL", "OFFBOARD", "AUTO.MISSION", ...).
    pub mode: String,
    pub custom_mode: u32,
    pub base_mode: u8,
    /// MAV_STATE as its number (3 standby, 4 active, ...).
    pub system_status: u8,
    pub autopilot: u8,
    pub vehicle_type: u8,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SysStatus {
    pub voltage_battery_v: f32,
    /// Negative when the autopilot does not measure it.
    pub current_battery_a: f32,
    /// -1 when unknown.
    pub battery_remaining_pct: i8,
    pub load_pct: f32,
    pub drop_rate_comm_pct: f32,
    pub errors_comm: u16,
    pub sensors_present: u32,
    pub sensors_enabled: u32,
    pub sensors_health: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Attitude {
    pub time_boot_ms: u32,
    pub roll_rad: f32,
    pub pitch_rad: f32,
    pub yaw_rad: f32,
    pub rollspeed_rad_s: f32,
    pub pitchspeed_rad_s: f32,
    pub yawspeed_rad_s: f32,
}

/// LOCAL_POSITION_NED.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LocalPosition {
    pub time_boot_ms: u32,
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    pub vx_m_s: f32,
    pub vy_m_s: f32,
    pub vz_m_s: f32,
}

/// GLOBAL_POSITION_INT, in SI units.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct GlobalPosition {
    pub time_boot_ms: u32,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_msl_m: f32,
    pub relative_alt_m: f32,
    pub vx_m_s: f32,
    pub vy_m_s: f32,
    pub vz_m_s: f32,
    /// None when the vehicle does not know it (65535 on the wire).
    pub heading_deg: Option<f32>,
}

/// GPS_RAW_INT.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct GpsRaw {
    pub time_usec: u64,
    /// GPS_FIX_TYPE: 3 = 3D, 5 = RTK float, 6 = RTK fixed.
    pub fix_type: u8,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_msl_m: f32,
    pub eph_m: Option<f32>,
    pub epv_m: Option<f32>,
    pub satellites_visible: Option<u8>,
}

/// BATTERY_STATUS of one battery instance the autopilot reports.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct VehicleBattery {
    pub id: u8,
    /// Cell voltages that the autopilot reports (cells 1–14), volts.
    pub cell_voltages_v: Vec<f32>,
    pub current_a: Option<f32>,
    pub remaining_pct: Option<i8>,
    pub temperature_c: Option<f32>,
    pub current_consumed_mah: Option<i32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct StatusText {
    /// MAV_SEVERITY: 0 emergency … 7 debug.
    pub severity: u8,
    pub text: String,
}

/// A COMMAND_ACK as it arrived.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CommandAckEvent {
    pub command: u16,
    /// MAV_RESULT as its number (0 accepted, 2 denied, 4 failed, ...).
    pub result: u8,
    pub progress: u8,
}

/// A PARAM_VALUE as it arrived.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ParamValueEvent {
    pub name: String,
    pub value: f32,
    /// MAV_PARAM_TYPE as its number.
    pub param_type: u8,
    pub index: u16,
    pub count: u16,
}

/// The vehicle link's estimate of the vehicle clock, from its own TIMESYNC exchange.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct TimesyncEstimate {
    /// Vehicle clock minus our clock, nanoseconds.
    pub offset_ns: i64,
    pub rtt_ns: u64,
    pub converged: bool,
    /// Exchanges whose round trip exceeded the limit and were discarded.
    pub discarded_high_rtt: u64,
}

/// What became of a command the daemon sent.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CommandOutcome {
    pub command: u16,
    /// "accepted", "denied", "failed", "unsupported", "temporarily_rejected", "cancelled",
    /// "timeout", "link_down".
    pub result: String,
    pub attempts: u32,
    pub requested_by: String,
}

/// Counters of a MAVLink link, published once a second.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LinkStats {
    pub link: String,
    pub frames_in: u64,
    pub frames_out: u64,
    pub bytes_in: u64,
    pub bytes_out: u64,
    pub bad_crc: u64,
    pub bad_signature: u64,
    pub unknown_message: u64,
    pub garbage_bytes: u64,
    pub filtered: u64,
    pub send_errors: u64,
}

/// Which way a raw MAVLink frame went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Received from the link.
    In,
    /// Sent on the link.
    Out,
}

/// A raw MAVLink frame, exactly as it crossed a link: what lets a flight replay losslessly.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MavlinkFrame {
    /// The link's name: "vehicle" or a route's name.
    pub link: String,
    pub direction: Direction,
    pub system_id: u8,
    pub component_id: u8,
    pub msg_id: u32,
    /// The whole frame, header to signature.
    #[serde(serialize_with = "as_base64")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub bytes: Vec<u8>,
}

fn as_base64<S: serde::Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&base64::engine::general_purpose::STANDARD.encode(bytes))
}

impl LogJson for MavlinkFrame {
    fn schema_name() -> &'static str {
        "parcelgcs.MavlinkFrame"
    }
    fn instance_topic(&self) -> Option<&'static str> {
        Some(match self.direction {
            Direction::In => "/mavlink/in",
            Direction::Out => "/mavlink/out",
        })
    }
}

/// What the supervisor did.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SupervisorEvent {
    pub actor: String,
    /// "started", "stopped", "failed", "restarting", "escalated", "straggler".
    pub kind: String,
    pub detail: String,
    pub restarts: u32,
    pub backoff_ms: Option<u64>,
}

/// A log line of the daemon (from tracing).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LogLine {
    /// "TRACE", "DEBUG", "INFO", "WARN", "ERROR".
    pub level: String,
    pub target: String,
    pub message: String,
    pub file: Option<String>,
    pub line: Option<u32>,
}

impl LogJson for LogLine {
    /// Foxglove's `foxglove.Log`: timestamp, level (1 debug … 5 fatal), message, name, file, line.
    fn schema_name() -> &'static str {
        "foxglove.Log"
    }
    fn json_schema() -> String {
        serde_json::json!({
            "title": "foxglove.Log",
            "description": "A log message",
            "type": "object",
            "properties": {
                "timestamp": {
                    "type": "object",
                    "properties": { "sec": { "type": "integer", "minimum": 0 },
                                    "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 } }
                },
                "level": { "type": "integer",
                           "description": "0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal" },
                "message": { "type": "string" },
                "name": { "type": "string" },
                "file": { "type": "string" },
                "line": { "type": "integer", "minimum": 0 }
            }
        })
        .to_string()
    }
    fn log_json(&self, wall_ns: u64) -> serde_json::Value {
        let level = match self.level.as_str() {
            "TRACE" | "DEBUG" => 1,
            "INFO" => 2,
            "WARN" => 3,
            "ERROR" => 4,
            _ => 0,
        };
        serde_json::json!({
            "timestamp": { "sec": wall_ns / 1_000_000_000, "nsec": wall_ns % 1_000_000_000 },
            "level": level,
            "message": self.message,
            "name": self.target,
            "file": self.file.clone().unwrap_or_default(),
            "line": self.line.unwrap_or(0),
        })
    }
}

/// Counters of a logger, published periodically and at the end of a run.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LoggerStats {
    pub logger: String,
    pub written: u64,
    /// Messages lost because the logger fell behind the bus.
    pub dropped: u64,
    pub bytes: u64,
    pub files: u32,
    pub errors: u64,
}

/// One propulsion module's battery as the battery actor last knew it (published on every report
/// and on every change of its discharged or lost state).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct BatteryModule {
    /// Motor number in the plan, 1-based.
    pub motor: u32,
    /// The belt of its opposite pair.
    pub belt: u32,
    /// The power board's DroneCAN node id.
    pub node_id: u8,
    /// Where the last reading came from: "dronecan" or "mavlink"; "none" before any.
    pub source: String,
    /// Pack voltage under load, volts (NaN: unknown).
    pub voltage_v: f32,
    /// Pack voltage over the cells in series (NaN: unknown).
    pub cell_voltage_v: f32,
    /// Current drawn, amperes (NaN: unknown).
    pub current_a: f32,
    /// Pack temperature, degrees Celsius (NaN: unknown).
    pub temperature_c: f32,
    pub state_of_charge_pct: Option<u8>,
    /// Points of charge used since the first report.
    pub used_pct: Option<f32>,
    /// BatteryInfo status flags (DSDL bits).
    pub status_flags: u16,
    /// NodeStatus health of the board: "ok", "warning", "error", "critical"; None before one.
    pub health: Option<String>,
    pub discharged: bool,
    /// Why it is discharged ("cell 3.41 V < 3.50 V for 2000 ms", "flags bad_battery", ...).
    pub discharged_reason: Option<String>,
    pub lost: bool,
    /// When the last report came, daemon monotonic ns; None if never heard.
    pub last_seen_ns: Option<u64>,
}

/// A decision of a safety actor, latched: each cause is published once, with the numbers that
/// caused it.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SafetyEvent {
    /// The deciding actor: "battery".
    pub source: String,
    /// "discharged", "lost", "imbalance", "command_failed".
    pub kind: String,
    /// What the cause asks for: "none", "warn", "return", "land".
    pub action: String,
    /// The command sent to the vehicle because of it ("return", "land"); None when a stronger
    /// one was already sent or the cause asks for none.
    pub commanded: Option<String>,
    pub message: String,
    pub discharged: u32,
    pub lost: u32,
    pub modules_total: u32,
    /// The modules whose numbers caused it.
    pub modules: Vec<BatteryModule>,
}

/// Counters of a CAN link (frames, transfers, faults, reopenings), published once a second.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CanLinkStats {
    /// The CAN address as configured (`slcan:/dev/ttyACM0:115200`).
    pub link: String,
    pub open: bool,
    pub frames: u64,
    pub transfers: u64,
    /// Reassembly faults (toggle, CRC, missed start, timeouts, ...).
    pub transfer_errors: u64,
    /// Malformed SLCAN or candump lines.
    pub line_errors: u64,
    /// BatteryInfo / NodeStatus payloads that did not decode.
    pub decode_errors: u64,
    /// Reports from node ids that no `[[battery.module]]` names.
    pub unknown_nodes: u64,
    pub reopens: u32,
}

/// One rigid body pose from motion capture, in the arena's NED frame (x forward, y right, z down
/// in metres), at its estimated capture time. Logged as Foxglove's `foxglove.PoseInFrame`.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MocapPose {
    /// The rigid body's name in Motive (or `id:N` when MODELDEF did not name it).
    pub body: String,
    pub body_id: i32,
    pub frame_number: i32,
    /// Estimated camera mid-exposure time, daemon monotonic ns.
    pub capture_ns: u64,
    /// Arrival minus capture, ns: what the stamp was moved back by.
    pub latency_ns: u64,
    pub position_ned_m: [f64; 3],
    /// Orientation of the body's FRD axes in the arena's NED frame, `[x, y, z, w]`.
    pub orientation_xyzw: [f64; 4],
    /// Motive's mean marker error, metres.
    pub mean_error_m: f64,
}

/// The Foxglove frame id of mocap poses.
pub const MOCAP_FRAME_ID: &str = "mocap_ned";

impl LogJson for MocapPose {
    /// Foxglove's `foxglove.PoseInFrame`: timestamp, frame_id, pose {position, orientation}.
    fn schema_name() -> &'static str {
        crate::mcap_log::foxglove::POSE_SCHEMA_NAME
    }
    /// The same schema text as the MCAP logger's derived `/vehicle/pose`, so a file holds it once.
    fn json_schema() -> String {
        crate::mcap_log::foxglove::pose_schema()
    }
    /// Stamped with the capture time: the message's wall stamp (its arrival) minus the latency.
    fn log_json(&self, wall_ns: u64) -> serde_json::Value {
        let t = wall_ns.saturating_sub(self.latency_ns);
        let [x, y, z] = self.position_ned_m;
        let [qx, qy, qz, qw] = self.orientation_xyzw;
        serde_json::json!({
            "timestamp": { "sec": t / 1_000_000_000, "nsec": t % 1_000_000_000 },
            "frame_id": MOCAP_FRAME_ID,
            "pose": {
                "position": { "x": x, "y": y, "z": z },
                "orientation": { "x": qx, "y": qy, "z": qz, "w": qw }
            }
        })
    }
}

/// The latest mocap pose carried forward to the moment it was published, for local consumers
/// that need the present (setpoints, displays); never what is sent to the vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MocapPrediction {
    pub body: String,
    /// The time predicted to, daemon monotonic ns.
    pub at_ns: u64,
    /// How far the pose was carried forward, ns.
    pub horizon_ns: u64,
    pub position_ned_m: [f64; 3],
    pub velocity_ned_m_s: [f64; 3],
    pub orientation_xyzw: [f64; 4],
}

/// Counters and measurements of the mocap stream, published once a second.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MocapStatus {
    pub body: String,
    /// SERVERINFO received (the NatNet version and clock are known).
    pub connected: bool,
    pub natnet_version: String,
    pub clock_frequency_hz: u64,
    /// Valid poses of the body per second over the last window.
    pub rate_hz: f64,
    /// Motive's camera mid-exposure → transmit, last window, ms (mean and max).
    pub exposure_to_transmit_ms: f64,
    pub exposure_to_transmit_max_ms: f64,
    /// Capture → our arrival (the stamp correction), last window, ms (mean and max).
    pub latency_ms: f64,
    pub latency_max_ms: f64,
    /// Counters since start, saturating at u32::MAX (828 days at 60 Hz; 32 bits keep every bus
    /// message small).
    pub frames: u32,
    pub poses: u32,
    pub tracking_lost: u32,
    pub duplicates: u32,
    pub out_of_order: u32,
    pub body_missing: u32,
    pub decode_errors: u32,
    pub odometry_sent: u32,
    /// ODOMETRY the vehicle link's mailbox refused (full or not running).
    pub odometry_dropped: u32,
    /// Whether the vehicle link's TIMESYNC has converged; until then PX4 stamps our poses at
    /// their arrival, not their capture.
    pub timesync_converged: bool,
    /// "capture", "capture (timesync not converged)", "arrival".
    pub stamping: String,
    /// EKF2 parameters that contradict correct stamping, one sentence each.
    pub warnings: Vec<String>,
}

/// The body's pose was lost (no valid pose for the configured time) or came back.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MocapDropout {
    pub body: String,
    /// true: the dropout began; false: a valid pose came back.
    pub lost: bool,
    /// Time since the last valid pose's arrival, ms.
    pub since_last_valid_ms: f64,
    /// Daemon monotonic ns of the last valid pose's arrival; None if there never was one.
    pub last_valid_ns: Option<u64>,
}

/// Counters of one RTCM message number the relay saw.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct RtkTypeCount {
    pub number: u16,
    /// "1005", "GPS MSM7", ...
    pub name: String,
    pub messages: u64,
    pub bytes: u64,
    /// Frames of this number dropped by the allow list.
    pub filtered: u64,
}

/// The RTK relay's telemetry, published once a second.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct RtkStatus {
    /// The source as configured (`ntrip:caster:2101/MOUNT`).
    pub source: String,
    pub connected: bool,
    pub bytes_in: u64,
    /// Frames with a good CRC-24Q.
    pub frames: u64,
    pub crc_failures: u64,
    pub discarded_bytes: u64,
    /// Frames relayed to the vehicle (after the allow list).
    pub relayed_frames: u64,
    /// GPS_RTCM_DATA messages handed to the vehicle link.
    pub mavlink_messages: u64,
    /// GPS_RTCM_DATA messages the vehicle link's full mailbox refused.
    pub send_failures: u64,
    pub per_type: Vec<RtkTypeCount>,
    /// Since the last relayed frame; None before the first.
    pub last_correction_age_ms: Option<u64>,
    /// GPS_RAW_INT.fix_type of the vehicle (5 RTK float, 6 RTK fixed); None before one came.
    pub vehicle_fix_type: Option<u8>,
    /// "no_fix", "2d", "3d", "dgps", "rtk_float", "rtk_fixed", "unknown".
    pub vehicle_fix: String,
    pub reconnects: u32,
    pub gga_sent: u64,
}

/// Something the RTK relay wants the operator to know.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct RtkEvent {
    /// "connected", "disconnected", "refused", "corrections_stopped", "corrections_resumed",
    /// "fix_changed".
    pub kind: String,
    pub detail: String,
    pub last_correction_age_ms: Option<u64>,
    pub vehicle_fix_type: Option<u8>,
}

/// Progress of a mission: upload, start and the vehicle's MISSION_CURRENT / ITEM_REACHED.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MissionEvent {
    /// "uploaded", "upload_failed", "cleared", "started", "current", "reached", "finished".
    pub kind: String,
    /// The item concerned (current or reached), or the item count for "uploaded".
    pub seq: u16,
    pub total: u16,
    pub detail: String,
}

/// A phase change of the offboard experiment (Table 2): "warmup", "engage", "offboard",
/// "takeoff", "hold_before", "lissajous", "hold_after", "land", "done", "aborted".
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct OffboardEvent {
    pub phase: String,
    /// Flight time, s from arming (0 before).
    pub t_s: f64,
    pub detail: String,
}

/// A trajectory point as streamed to the vehicle (SET_POSITION_TARGET_LOCAL_NED), NED frame.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct OffboardSetpoint {
    /// Flight time, s from arming (0 while streaming the ground point before it).
    pub t_s: f64,
    /// The Table 2 phase: "ground", "takeoff", "hold_before", "lissajous", "hold_after", "land".
    pub phase: String,
    pub position_ned_m: [f64; 3],
    pub velocity_ned_m_s: [f64; 3],
    pub acceleration_ned_m_s2: [f64; 3],
    pub yaw_rad: f64,
    pub yaw_rate_rad_s: f64,
}

/// One pre-flight check item's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PreflightStatus {
    Pass,
    Fail,
    /// Its source is not running: fails.
    Unavailable,
    /// Skipped by the operator's config: does not block, is reported.
    Skipped,
}

/// One line of the pre-flight check.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct PreflightItem {
    /// "link", "mocap", "estimator", "params", "batteries", "geofence".
    pub name: String,
    pub status: PreflightStatus,
    pub detail: String,
}

/// The pre-flight check before arming; `passed` false refuses the flight.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct PreflightReport {
    pub passed: bool,
    pub items: Vec<PreflightItem>,
}

/// What the configurator decided for a parcel: its plan, its gains (from the database or a fresh
/// autotune), the files written, an upload's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ConfiguratorEvent {
    /// "plan", "gains", "autotune", "files", "upload", "failed".
    pub kind: String,
    /// The parcel's folder name (`parcel_500x500x80mm_420g_A`).
    pub parcel: String,
    /// One line on what was decided (modules, gains and confidence, files, upload counts, error).
    pub detail: String,
}

/// One parameter's verdict after an upload to the vehicle (PARAM_SET, echo, read-back).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ParamUploadResult {
    pub name: String,
    /// The value sent, as a number.
    pub requested: f64,
    /// MAV_PARAM_TYPE of the value sent (6 INT32, 9 REAL32).
    pub param_type: u8,
    /// "ok", "refused", "timed_out", "unknown".
    pub status: String,
    /// The value the vehicle last said it holds.
    pub vehicle_value: Option<f64>,
    pub sets_sent: u32,
    pub reads_sent: u32,
    pub detail: String,
}

/// Progress of a flight-log download over MAVLink's log protocol: "listed", "progress", "done"
/// (with the archived file's path in `detail`), "failed" (with why).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LogDownloadEvent {
    pub kind: String,
    /// The log's id on the vehicle (the newest id for "listed").
    pub id: u16,
    /// The log's size, bytes.
    pub size: u32,
    /// Bytes received so far.
    pub received: u32,
    /// Requests after the first (lost chunks re-requested, timeouts).
    pub rerequests: u32,
    pub detail: String,
}
