//! The Rerun writer side: bus messages into archetypes on a `RecordingStream`. Runs on the
//! logger's blocking thread.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use rerun::external::re_uri::ProxyUri;
use rerun::sink::{FileSink, GrpcSink};
use rerun::{RecordingStream, RecordingStreamBuilder};
use tracing::{info, warn};

use super::pose::quaternion_from_euler;
use super::{APPLICATION_ID, FLUSH_TIMEOUT};
use crate::bus::AnyMessage;
use crate::clock::Clock;
use crate::mcap_log::pipe::Sink;
use crate::mcap_log::{WriterCounters, naming};

/// The timeline every message is logged on: the wall time of its bus stamp.
pub const TIMELINE: &str = "capture_time";

/// A recording being written.
pub struct RerunSink {
    rec: RecordingStream,
    clock: Clock,
    counters: Arc<WriterCounters>,
    position: Option<[f32; 3]>,
    rotation: Option<[f32; 4]>,
    /// Scalar values of the message being logged: (field path, value).
    scalars: Vec<(String, f64)>,
}

impl std::fmt::Debug for RerunSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RerunSink").finish_non_exhaustive()
    }
}

impl RerunSink {
    /// Creates the recording: the file at `path` (which must not exist) and, with `connect_url`,
    /// a gRPC connection to a viewer.
    pub fn create(
        path: &Path,
        connect_url: Option<&str>,
        vehicle: &str,
        run_start_wall_ns: u64,
        clock: Clock,
        counters: Arc<WriterCounters>,
    ) -> Result<Self, crate::supervisor::ActorError> {
        if path.exists() {
            return Err(format!("rerun recording {} exists already", path.display()).into());
        }
        let builder = RecordingStreamBuilder::new(APPLICATION_ID).recording_name(format!(
            "{} {}",
            naming::sanitize(vehicle),
            naming::utc_rfc3339(run_start_wall_ns)
        ));
        let file = FileSink::new(path)
            .map_err(|e| format!("cannot create rerun recording {}: {e}", path.display()))?;
        let rec = match connect_url {
            None => builder.set_sinks((file,)),
            Some(url) => {
                let uri: ProxyUri = url
                    .parse()
                    .map_err(|e| format!("rerun connect_url `{url}` is not a proxy url: {e}"))?;
                builder.set_sinks((file, GrpcSink::new(uri)))
            }
        }
        .map_err(|e| format!("cannot start rerun recording: {e}"))?;
        WriterCounters::add_u32(&counters.files, 1);
        info!(path = %path.display(), live = connect_url.unwrap_or("none"), "rerun recording started");
        let sink = Self {
            rec,
            clock,
            counters,
            position: None,
            rotation: None,
            scalars: Vec::new(),
        };
        sink.count(sink.rec.log_static("world", &rerun::ViewCoordinates::FRD()));
        Ok(sink)
    }

    fn count(&self, result: rerun::RecordingStreamResult<()>) {
        match result {
            Ok(()) => {}
            Err(e) => {
                WriterCounters::add(&self.counters.errors, 1);
                warn!(error = %e, "rerun log call failed");
            }
        }
    }

    fn log_pose(&self) {
        let t = self.position.unwrap_or([0.0; 3]);
        let q = self.rotation.unwrap_or([0.0, 0.0, 0.0, 1.0]);
        let transform =
            rerun::Transform3D::from_translation_rotation(t, rerun::Quaternion::from_xyzw(q));
        self.count(self.rec.log("world/vehicle", &transform));
    }

    fn text(&self, topic: &str, level: &str, text: String) {
        let log = rerun::TextLog::new(text).with_level(level);
        self.count(self.rec.log(topic, &log));
    }

    fn log_scalars(&mut self, msg: &AnyMessage, wall_ns: u64) {
        self.scalars.clear();
        flatten("", &msg.to_json(wall_ns), &mut self.scalars);
        let topic = msg.topic();
        for (field, value) in &self.scalars {
            let path = format!("{topic}/{field}");
            self.count(self.rec.log(path, &rerun::Scalars::single(*value)));
        }
    }
}

/// The numeric and boolean leaves of a JSON value as (`a/b/0`, value) pairs; strings and nulls
/// have no place in a plot.
pub(super) fn flatten(prefix: &str, value: &serde_json::Value, out: &mut Vec<(String, f64)>) {
    use serde_json::Value;
    let join = |key: &str| {
        if prefix.is_empty() {
            key.to_string()
        } else {
            format!("{prefix}/{key}")
        }
    };
    match value {
        Value::Number(n) => {
            if let Some(v) = n.as_f64() {
                out.push((prefix.to_string(), v));
            }
        }
        Value::Bool(b) => out.push((prefix.to_string(), f64::from(u8::from(*b)))),
        Value::Object(map) => {
            for (k, v) in map {
                flatten(&join(k), v, out);
            }
        }
        Value::Array(items) => {
            for (i, v) in items.iter().enumerate() {
                flatten(&join(&i.to_string()), v, out);
            }
        }
        Value::String(_) | Value::Null => {}
    }
}

/// Rerun's text-log level of a MAVLink MAV_SEVERITY (0 emergency … 7 debug).
fn severity_level(severity: u8) -> &'static str {
    match severity {
        0..=2 => rerun::TextLogLevel::CRITICAL,
        3 => rerun::TextLogLevel::ERROR,
        4 => rerun::TextLogLevel::WARN,
        5 | 6 => rerun::TextLogLevel::INFO,
        _ => rerun::TextLogLevel::DEBUG,
    }
}

impl Sink for RerunSink {
    fn handle(&mut self, msg: AnyMessage) {
        let wall_ns = self.clock.wall_ns(msg.stamp_ns());
        self.rec
            .set_timestamp_nanos_since_epoch(TIMELINE, wall_ns.min(i64::MAX as u64) as i64);
        let topic = msg.topic();
        match &msg {
            AnyMessage::MavlinkFrame(_) => return,
            AnyMessage::LocalPosition(m) => {
                let p = [m.msg.x_m, m.msg.y_m, m.msg.z_m];
                self.position = Some(p);
                self.log_pose();
                self.count(self.rec.log("world/position", &rerun::Points3D::new([p])));
                self.log_scalars(&msg, wall_ns);
            }
            AnyMessage::Attitude(m) => {
                let a = &m.msg;
                self.rotation = Some(quaternion_from_euler(a.roll_rad, a.pitch_rad, a.yaw_rad));
                self.log_pose();
                self.log_scalars(&msg, wall_ns);
            }
            AnyMessage::LinkEvent(m) => {
                let e = &m.msg;
                let (level, state) = if e.up {
                    (rerun::TextLogLevel::INFO, "up")
                } else {
                    (rerun::TextLogLevel::WARN, "down")
                };
                self.text(
                    topic,
                    level,
                    format!("link {state} (system {}): {}", e.system_id, e.reason),
                );
            }
            AnyMessage::StatusText(m) => {
                self.text(topic, severity_level(m.msg.severity), m.msg.text.clone());
            }
            AnyMessage::SupervisorEvent(m) => {
                let e = &m.msg;
                let level = match e.kind.as_str() {
                    "failed" | "escalated" => rerun::TextLogLevel::ERROR,
                    "restarting" | "straggler" => rerun::TextLogLevel::WARN,
                    _ => rerun::TextLogLevel::INFO,
                };
                self.text(
                    topic,
                    level,
                    format!("{} {}: {}", e.actor, e.kind, e.detail),
                );
            }
            AnyMessage::CommandOutcome(m) => {
                let o = &m.msg;
                let level = if o.result == "accepted" {
                    rerun::TextLogLevel::INFO
                } else {
                    rerun::TextLogLevel::WARN
                };
                self.text(
                    topic,
                    level,
                    format!(
                        "command {} {} after {} attempt(s), for {}",
                        o.command, o.result, o.attempts, o.requested_by
                    ),
                );
            }
            AnyMessage::LogLine(m) => {
                let l = &m.msg;
                let level = match l.level.as_str() {
                    "ERROR" => rerun::TextLogLevel::ERROR,
                    "WARN" => rerun::TextLogLevel::WARN,
                    "INFO" => rerun::TextLogLevel::INFO,
                    "DEBUG" => rerun::TextLogLevel::DEBUG,
                    _ => rerun::TextLogLevel::TRACE,
                };
                self.text(topic, level, format!("{}: {}", l.target, l.message));
            }
            _ => self.log_scalars(&msg, wall_ns),
        }
        WriterCounters::add(&self.counters.written, 1);
    }

    fn tick(&mut self) {
        // Hand what is batched to the sinks now (without waiting), so the file and a live viewer
        // are at most about a second behind at low rates.
        if let Err(e) = self.rec.flush_async() {
            WriterCounters::add(&self.counters.errors, 1);
            warn!(error = %e, "rerun flush failed");
        }
    }

    fn finish(self) {
        if let Err(e) = self.rec.flush_with_timeout(FLUSH_TIMEOUT) {
            WriterCounters::add(&self.counters.errors, 1);
            warn!(error = %e, "rerun recording not fully flushed");
        }
        // Drops the sinks: the file sink's thread writes the footer and ends.
        self.rec.disconnect();
        info!(
            written = self.counters.written.load(Ordering::Relaxed),
            "rerun recording finished"
        );
    }
}
