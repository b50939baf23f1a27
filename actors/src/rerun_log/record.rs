//! What the Rerun logger makes of one logged message: its topic and its JSON as the MCAP log
//! holds it ([`crate::bus::AnyMessage::to_json`]) decoded into a [`Record`]. Live messages and
//! a replayed MCAP file both go through [`decode`], so a replay draws what the live recording
//! drew. Pure: no Rerun calls here.
//!
//! JSON that does not have the fields a topic's record needs (a file of another version) falls
//! back to plain scalars, so nothing in a file is lost, only drawn less richly.

use serde::Deserialize;
use serde_json::Value;

/// The topics the logger draws specially (the bus's names, which are also the MCAP channels).
pub mod topics {
    pub const LOCAL_POSITION: &str = "/vehicle/local_position";
    pub const ATTITUDE: &str = "/vehicle/attitude";
    pub const STATE: &str = "/vehicle/state";
    pub const MOCAP_POSE: &str = "/mocap/pose";
    pub const SETPOINT: &str = "/offboard/setpoint";
    pub const BATTERY_MODULE: &str = "/battery/module";
    pub const LINK: &str = "/vehicle/link";
    pub const STATUS_TEXT: &str = "/vehicle/status_text";
    pub const SUPERVISOR: &str = "/daemon/supervisor";
    pub const COMMAND_OUTCOME: &str = "/vehicle/command_outcome";
    pub const LOG: &str = "/daemon/log";
    pub const SAFETY: &str = "/safety/event";
    pub const MISSION: &str = "/mission/event";
    pub const OFFBOARD: &str = "/offboard/event";
    pub const RTK: &str = "/rtk/event";
    pub const MOCAP_DROPOUT: &str = "/mocap/dropout";
    pub const PREFLIGHT: &str = "/offboard/preflight";
    /// Raw frames: bytes are no use in a plot, they stay in the MCAP log.
    pub const MAVLINK_IN: &str = "/mavlink/in";
    pub const MAVLINK_OUT: &str = "/mavlink/out";
    /// The MCAP logger's derived Foxglove pose: the same data as position and attitude.
    pub const DERIVED_POSE: &str = crate::mcap_log::foxglove::POSE_TOPIC;
}

/// Rerun's text-log levels, as the `TextLogLevel` constants spell them.
pub mod level {
    pub const CRITICAL: &str = "CRITICAL";
    pub const ERROR: &str = "ERROR";
    pub const WARN: &str = "WARN";
    pub const INFO: &str = "INFO";
    pub const DEBUG: &str = "DEBUG";
    pub const TRACE: &str = "TRACE";
}

/// One message, as the Rerun logger draws it.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// Nothing to draw.
    Skip,
    /// Each numeric or boolean field as a scalar at `<topic>/<field>`.
    Scalars,
    /// The vehicle's position (LOCAL_POSITION_NED), NED metres; also drawn as scalars.
    Position([f32; 3]),
    /// The vehicle's attitude as `[x, y, z, w]`; also drawn as scalars.
    Attitude([f32; 4]),
    /// Whether the vehicle is armed (the flight-time timeline runs while it is); also scalars.
    Armed(bool),
    /// A mocap pose at its capture time (wall ns); also scalars.
    MocapPose {
        capture_wall_ns: u64,
        position: [f32; 3],
        orientation: [f32; 4],
    },
    /// A trajectory point streamed to the vehicle; also scalars.
    Setpoint([f32; 3]),
    /// A propulsion module's battery: scalars at `/battery/module/<motor>/<field>`.
    Battery { motor: u32 },
    /// An event as a text log at the topic's path.
    Text { level: &'static str, text: String },
}

#[derive(Deserialize)]
struct Position {
    x_m: f32,
    y_m: f32,
    z_m: f32,
}

#[derive(Deserialize)]
struct Attitude {
    roll_rad: f32,
    pitch_rad: f32,
    yaw_rad: f32,
}

#[derive(Deserialize)]
struct Armed {
    armed: bool,
}

#[derive(Deserialize)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Deserialize)]
struct Xyzw {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Deserialize)]
struct Stamp {
    sec: u64,
    nsec: u64,
}

#[derive(Deserialize)]
struct PoseInner {
    position: Xyz,
    orientation: Xyzw,
}

/// Foxglove's `PoseInFrame`, as the mocap pose is logged.
#[derive(Deserialize)]
struct PoseInFrame {
    timestamp: Stamp,
    pose: PoseInner,
}

#[derive(Deserialize)]
struct Setpoint {
    position_ned_m: [f64; 3],
}

#[derive(Deserialize)]
struct Motor {
    motor: u32,
}

#[derive(Deserialize)]
struct Link {
    up: bool,
    system_id: u8,
    reason: String,
}

#[derive(Deserialize)]
struct StatusText {
    severity: u8,
    text: String,
}

#[derive(Deserialize)]
struct Supervisor {
    actor: String,
    kind: String,
    detail: String,
}

#[derive(Deserialize)]
struct Outcome {
    /// MAV_CMD number.
    command: u16,
    result: String,
    attempts: u32,
    requested_by: String,
}

/// Foxglove's `Log`, as daemon log lines are logged.
#[derive(Deserialize)]
struct FoxgloveLog {
    level: u8,
    message: String,
    name: String,
}

#[derive(Deserialize)]
struct Safety {
    source: String,
    kind: String,
    action: String,
    message: String,
}

#[derive(Deserialize)]
struct KindDetail {
    kind: String,
    detail: String,
}

#[derive(Deserialize)]
struct Phase {
    phase: String,
    t_s: f64,
    detail: String,
}

#[derive(Deserialize)]
struct Dropout {
    body: String,
    lost: bool,
    since_last_valid_ms: f64,
}

#[derive(Deserialize)]
struct PreflightItem {
    name: String,
    status: String,
    detail: String,
}

#[derive(Deserialize)]
struct Preflight {
    passed: bool,
    items: Vec<PreflightItem>,
}

fn parse<'a, T: Deserialize<'a>>(json: &'a Value) -> Option<T> {
    T::deserialize(json).ok()
}

fn f32s<const N: usize>(v: [f64; N]) -> [f32; N] {
    v.map(|x| x as f32)
}

/// Rerun's text-log level of a MAVLink MAV_SEVERITY (0 emergency … 7 debug).
pub fn severity_level(severity: u8) -> &'static str {
    match severity {
        0..=2 => level::CRITICAL,
        3 => level::ERROR,
        4 => level::WARN,
        5 | 6 => level::INFO,
        _ => level::DEBUG,
    }
}

/// The record of a message of `topic` whose logged JSON is `json`.
pub fn decode(topic: &str, json: &Value) -> Record {
    use topics::*;
    let decoded = match topic {
        MAVLINK_IN | MAVLINK_OUT | DERIVED_POSE => Some(Record::Skip),
        LOCAL_POSITION => parse::<Position>(json).map(|p| Record::Position([p.x_m, p.y_m, p.z_m])),
        ATTITUDE => parse::<Attitude>(json).map(|a| {
            Record::Attitude(super::pose::quaternion_from_euler(
                a.roll_rad,
                a.pitch_rad,
                a.yaw_rad,
            ))
        }),
        STATE => parse::<Armed>(json).map(|a| Record::Armed(a.armed)),
        MOCAP_POSE => parse::<PoseInFrame>(json).map(|p| {
            let (pos, q) = (p.pose.position, p.pose.orientation);
            Record::MocapPose {
                capture_wall_ns: p
                    .timestamp
                    .sec
                    .saturating_mul(1_000_000_000)
                    .saturating_add(p.timestamp.nsec),
                position: f32s([pos.x, pos.y, pos.z]),
                orientation: f32s([q.x, q.y, q.z, q.w]),
            }
        }),
        SETPOINT => parse::<Setpoint>(json).map(|s| Record::Setpoint(f32s(s.position_ned_m))),
        BATTERY_MODULE => parse::<Motor>(json).map(|m| Record::Battery { motor: m.motor }),
        LINK => parse::<Link>(json).map(|e| {
            let (level, state) = if e.up {
                (level::INFO, "up")
            } else {
                (level::WARN, "down")
            };
            Record::Text {
                level,
                text: format!("link {state} (system {}): {}", e.system_id, e.reason),
            }
        }),
        STATUS_TEXT => parse::<StatusText>(json).map(|s| Record::Text {
            level: severity_level(s.severity),
            text: s.text,
        }),
        SUPERVISOR => parse::<Supervisor>(json).map(|e| Record::Text {
            level: match e.kind.as_str() {
                "failed" | "escalated" => level::ERROR,
                "restarting" | "straggler" => level::WARN,
                _ => level::INFO,
            },
            text: format!("{} {}: {}", e.actor, e.kind, e.detail),
        }),
        COMMAND_OUTCOME => parse::<Outcome>(json).map(|o| Record::Text {
            level: if o.result == "accepted" {
                level::INFO
            } else {
                level::WARN
            },
            text: format!(
                "command {} {} after {} attempt(s), for {}",
                o.command, o.result, o.attempts, o.requested_by
            ),
        }),
        LOG => parse::<FoxgloveLog>(json).map(|l| Record::Text {
            // foxglove.Log levels as the bus writes them: 1 debug (and trace), 2 info,
            // 3 warning, 4 error.
            level: match l.level {
                4 | 5 => level::ERROR,
                3 => level::WARN,
                2 => level::INFO,
                1 => level::DEBUG,
                _ => level::TRACE,
            },
            text: format!("{}: {}", l.name, l.message),
        }),
        SAFETY => parse::<Safety>(json).map(|s| Record::Text {
            level: match s.action.as_str() {
                "land" | "return" => level::CRITICAL,
                "warn" => level::WARN,
                _ => level::INFO,
            },
            text: format!("{} {} ({}): {}", s.source, s.kind, s.action, s.message),
        }),
        MISSION | RTK => parse::<KindDetail>(json).map(|e| Record::Text {
            level: match e.kind.as_str() {
                "upload_failed" | "refused" | "disconnected" | "corrections_stopped" => level::WARN,
                _ => level::INFO,
            },
            text: format!("{}: {}", e.kind, e.detail),
        }),
        OFFBOARD => parse::<Phase>(json).map(|p| Record::Text {
            level: if p.phase == "aborted" {
                level::ERROR
            } else {
                level::INFO
            },
            text: format!("{} at t = {:.2} s: {}", p.phase, p.t_s, p.detail),
        }),
        MOCAP_DROPOUT => parse::<Dropout>(json).map(|d| Record::Text {
            level: if d.lost { level::WARN } else { level::INFO },
            text: if d.lost {
                format!(
                    "{} lost: no valid pose for {:.0} ms",
                    d.body, d.since_last_valid_ms
                )
            } else {
                format!("{} back", d.body)
            },
        }),
        PREFLIGHT => parse::<Preflight>(json).map(|p| {
            let items: Vec<String> = p
                .items
                .iter()
                .map(|i| format!("{} {}: {}", i.name, i.status, i.detail))
                .collect();
            Record::Text {
                level: if p.passed { level::INFO } else { level::ERROR },
                text: format!(
                    "pre-flight {}; {}",
                    if p.passed { "passed" } else { "failed" },
                    items.join("; ")
                ),
            }
        }),
        _ => None,
    };
    decoded.unwrap_or(Record::Scalars)
}

/// Whether a record is also drawn as the scalars of its fields.
pub fn with_scalars(record: &Record) -> bool {
    matches!(
        record,
        Record::Scalars
            | Record::Position(_)
            | Record::Attitude(_)
            | Record::Armed(_)
            | Record::MocapPose { .. }
            | Record::Setpoint(_)
            | Record::Battery { .. }
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_mocap_pose_is_drawn_at_its_capture_time_from_its_foxglove_pose() {
        let json = json!({
            "timestamp": {"sec": 1_700_000_000u64, "nsec": 250_000_000u64},
            "frame_id": "mocap_ned",
            "pose": {"position": {"x": 1.0, "y": -2.0, "z": -0.5},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
        });
        assert_eq!(
            decode(topics::MOCAP_POSE, &json),
            Record::MocapPose {
                capture_wall_ns: 1_700_000_000_250_000_000,
                position: [1.0, -2.0, -0.5],
                orientation: [0.0, 0.0, 0.0, 1.0],
            }
        );
    }

    #[test]
    fn json_without_the_fields_a_topic_needs_falls_back_to_scalars() {
        assert_eq!(
            decode(topics::LOCAL_POSITION, &json!({"x": 1.0})),
            Record::Scalars
        );
        assert_eq!(decode("/something/new", &json!({"a": 1})), Record::Scalars);
    }

    #[test]
    fn raw_frames_and_the_derived_pose_are_not_drawn() {
        for t in [
            topics::MAVLINK_IN,
            topics::MAVLINK_OUT,
            topics::DERIVED_POSE,
        ] {
            assert_eq!(decode(t, &json!({})), Record::Skip, "{t}");
        }
    }

    #[test]
    fn daemon_log_lines_keep_their_level_and_target() {
        let json = json!({"timestamp": {"sec": 1, "nsec": 0}, "level": 3,
                          "message": "slow", "name": "parcelgcs::x", "file": "", "line": 0});
        assert_eq!(
            decode(topics::LOG, &json),
            Record::Text {
                level: level::WARN,
                text: "parcelgcs::x: slow".into()
            }
        );
    }

    #[test]
    fn a_battery_report_is_drawn_under_its_motor() {
        assert_eq!(
            decode(
                topics::BATTERY_MODULE,
                &json!({"motor": 3, "voltage_v": 15.1})
            ),
            Record::Battery { motor: 3 }
        );
    }
}
