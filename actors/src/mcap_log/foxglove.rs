//! A channel derived for Foxglove: the vehicle pose as `foxglove.PoseInFrame` on
//! `/vehicle/pose`, so Foxglove's 3D panel shows the vehicle without a user script.
//!
//! The bus carries position (LOCAL_POSITION_NED) and attitude (ATTITUDE) as separate messages;
//! one pose is written per position message, with the latest attitude (identity before the
//! first). The frame is `ned` (x north, y east, z down), as PX4 reports it. The field layout is
//! Foxglove's published `PoseInFrame` schema (timestamp, frame_id, pose.position,
//! pose.orientation).

use serde::Serialize;

use crate::bus::{Attitude, LocalPosition};
use crate::rerun_log::pose::quaternion_from_euler;

/// The derived topic.
pub const POSE_TOPIC: &str = "/vehicle/pose";
pub const POSE_SCHEMA_NAME: &str = "foxglove.PoseInFrame";
/// The frame the pose is given in.
pub const FRAME_ID: &str = "ned";

/// Foxglove's `PoseInFrame` as JSON schema.
pub fn pose_schema() -> String {
    let xyz = serde_json::json!({
        "type": "object",
        "properties": { "x": { "type": "number" }, "y": { "type": "number" },
                        "z": { "type": "number" } }
    });
    serde_json::json!({
        "title": POSE_SCHEMA_NAME,
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": {
                "type": "object",
                "properties": { "sec": { "type": "integer", "minimum": 0 },
                                "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 } }
            },
            "frame_id": { "type": "string" },
            "pose": {
                "type": "object",
                "properties": {
                    "position": xyz,
                    "orientation": {
                        "type": "object",
                        "properties": { "x": { "type": "number" }, "y": { "type": "number" },
                                        "z": { "type": "number" }, "w": { "type": "number" } }
                    }
                }
            }
        }
    })
    .to_string()
}

/// Keeps the latest attitude to pair with the next position.
#[derive(Debug, Default)]
pub struct PoseTracker {
    orientation: Option<[f32; 4]>,
}

impl PoseTracker {
    pub fn attitude(&mut self, a: &Attitude) {
        self.orientation = Some(quaternion_from_euler(a.roll_rad, a.pitch_rad, a.yaw_rad));
    }

    /// The pose message of a position, stamped `wall_ns`: a struct with the schema's layout,
    /// serialized directly (no JSON value in between: this runs at the telemetry rate).
    pub fn pose(&self, p: &LocalPosition, wall_ns: u64) -> PoseInFrame {
        let [x, y, z, w] = self.orientation.unwrap_or([0.0, 0.0, 0.0, 1.0]);
        PoseInFrame {
            timestamp: Time {
                sec: wall_ns / 1_000_000_000,
                nsec: (wall_ns % 1_000_000_000) as u32,
            },
            frame_id: FRAME_ID,
            pose: Pose {
                position: Vector3 {
                    x: p.x_m,
                    y: p.y_m,
                    z: p.z_m,
                },
                orientation: Quaternion { x, y, z, w },
            },
        }
    }
}

/// `foxglove.PoseInFrame`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseInFrame {
    pub timestamp: Time,
    pub frame_id: &'static str,
    pub pose: Pose,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Vector3 {
    pub x: f32,
    pub y: f32,
    pub z: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quaternion {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub w: f32,
}
