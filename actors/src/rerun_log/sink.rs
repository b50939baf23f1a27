//! The Rerun writer side: logged messages into archetypes on a `RecordingStream`. Runs on the
//! logger's blocking thread (live) or the replay's thread.
//!
//! Every message goes through [`RerunSink::log_json`]: its topic, the wall time of its bus stamp
//! and its JSON as the MCAP log holds it, decoded by [`super::record::decode`]. The live logger
//! builds that JSON from the bus message; `replay` reads it from the MCAP file. So both draw the
//! same entities with the same values at the same times.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use parcelgcs_airframe::AssembledDrone;
use rerun::external::re_uri::ProxyUri;
use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder};
use serde_json::Value;
use tracing::{info, warn};

use super::airframe::{AirframeShape, PARCEL_RGB, spin_rgb};
use super::record::{self, Record};
use super::{APPLICATION_ID, FLUSH_TIMEOUT};
use crate::bus::AnyMessage;
use crate::clock::Clock;
use crate::mcap_log::pipe::Sink;
use crate::mcap_log::{WriterCounters, naming};

/// The timeline every message is logged on: the wall time of its bus stamp, and for a mocap
/// pose its capture time (camera mid-exposure).
pub const TIMELINE: &str = "capture_time";
/// Time since the vehicle armed (its heartbeat's armed flag), while it is armed: the paper's
/// flight time. Messages before arming and after disarming are not on it.
pub const FLIGHT_TIMELINE: &str = "flight_time";

/// The flown and commanded paths are re-logged as whole line strips once per second of log time
/// (and at the end): a viewer shows the path so far without a strip per sample.
pub const STRIP_PERIOD_NS: u64 = 1_000_000_000;
/// A point joins a path only when it is this far from the previous one: 1 cm, the paper's
/// tracking error scale (RMSE of a few cm), so the drawn path loses nothing visible.
pub const STRIP_MIN_STEP_M: f32 = 0.01;
/// At most this many points per path; past it the oldest are let go. 100 000 points are 28 min
/// of flight at 60 points a second, far beyond the paper's flights, and 1.2 MB per strip.
pub const STRIP_MAX_POINTS: usize = 100_000;

/// Entity paths.
pub mod paths {
    pub const WORLD: &str = "world";
    pub const VEHICLE: &str = "world/vehicle";
    pub const PARCEL: &str = "world/vehicle/parcel";
    pub const MODULES: &str = "world/vehicle/modules";
    pub const PROPELLERS: &str = "world/vehicle/propellers";
    pub const POSITION: &str = "world/position";
    pub const TRAJECTORY: &str = "world/trajectory";
    pub const SETPOINT: &str = "world/setpoint";
    pub const SETPOINT_PATH: &str = "world/setpoint_path";
    pub const MOCAP: &str = "world/mocap";
}

/// Where a recording goes and how it is named.
#[derive(Debug, Clone, Default)]
pub struct SinkOptions<'a> {
    /// The `.rrd` file, which must not exist yet.
    pub rrd: Option<&'a Path>,
    /// A live viewer or server, `rerun+http://HOST:PORT/proxy`.
    pub connect_url: Option<&'a str>,
    pub recording_name: String,
    /// Whether Rerun adds its own `log_time` and `log_tick` timelines (the moment of each log
    /// call). Live: yes; a replay's log calls happen now, which says nothing about the flight.
    pub log_call_timelines: bool,
}

/// A path being drawn as a line strip.
#[derive(Debug, Default)]
struct Strip {
    points: Vec<[f32; 3]>,
    /// Points added since the strip was last logged.
    dirty: bool,
}

impl Strip {
    fn push(&mut self, p: [f32; 3]) {
        let far = self.points.last().is_none_or(|q| {
            let d2: f32 = p.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum();
            d2 >= STRIP_MIN_STEP_M * STRIP_MIN_STEP_M
        });
        if far && p.iter().all(|c| c.is_finite()) {
            if self.points.len() >= STRIP_MAX_POINTS {
                // Rare (half an hour of flight): one shift per point past the cap.
                self.points.remove(0);
            }
            self.points.push(p);
            self.dirty = true;
        }
    }
}

/// A recording being written.
pub struct RerunSink {
    rec: RecordingStream,
    clock: Clock,
    counters: Arc<WriterCounters>,
    position: Option<[f32; 3]>,
    rotation: Option<[f32; 4]>,
    /// Wall ns of arming while the vehicle is armed.
    armed_at_ns: Option<u64>,
    trajectory: Strip,
    setpoints: Strip,
    /// Wall ns of the last time the strips were logged.
    strips_logged_ns: Option<u64>,
    /// Wall ns of the latest message that added to a path.
    strip_time_ns: Option<u64>,
    /// Scalar values of the message being logged: (field path, value).
    scalars: Vec<(String, f64)>,
}

impl std::fmt::Debug for RerunSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RerunSink").finish_non_exhaustive()
    }
}

impl RerunSink {
    /// Creates the live recording: the file at `path` (which must not exist) and, with
    /// `connect_url`, a gRPC connection to a viewer.
    pub fn create(
        path: &Path,
        connect_url: Option<&str>,
        vehicle: &str,
        run_start_wall_ns: u64,
        clock: Clock,
        counters: Arc<WriterCounters>,
    ) -> Result<Self, crate::supervisor::ActorError> {
        let opts = SinkOptions {
            rrd: Some(path),
            connect_url,
            recording_name: format!(
                "{} {}",
                naming::sanitize(vehicle),
                naming::utc_rfc3339(run_start_wall_ns)
            ),
            log_call_timelines: true,
        };
        Self::create_with(&opts, clock, counters)
    }

    /// Creates a recording to the file and/or viewer of `opts` (at least one).
    pub fn create_with(
        opts: &SinkOptions<'_>,
        clock: Clock,
        counters: Arc<WriterCounters>,
    ) -> Result<Self, crate::supervisor::ActorError> {
        let mut sinks: Vec<Box<dyn LogSink>> = Vec::new();
        if let Some(path) = opts.rrd {
            if path.exists() {
                return Err(format!("rerun recording {} exists already", path.display()).into());
            }
            let file = FileSink::new(path)
                .map_err(|e| format!("cannot create rerun recording {}: {e}", path.display()))?;
            sinks.push(Box::new(file));
        }
        if let Some(url) = opts.connect_url {
            let uri: ProxyUri = url
                .parse()
                .map_err(|e| format!("rerun connect_url `{url}` is not a proxy url: {e}"))?;
            sinks.push(Box::new(GrpcSink::new(uri)));
        }
        if sinks.is_empty() {
            return Err("a rerun recording needs a file or a viewer to go to".into());
        }
        let rec = RecordingStreamBuilder::new(APPLICATION_ID)
            .recording_name(opts.recording_name.clone())
            .set_sinks(sinks)
            .map_err(|e| format!("cannot start rerun recording: {e}"))?;
        if !opts.log_call_timelines {
            rec.set_log_time_enabled(false);
            rec.set_log_tick_enabled(false);
        }
        if opts.rrd.is_some() {
            WriterCounters::add_u32(&counters.files, 1);
        }
        info!(
            path = %opts.rrd.map(|p| p.display().to_string()).unwrap_or_else(|| "none".into()),
            live = opts.connect_url.unwrap_or("none"),
            "rerun recording started"
        );
        let sink = Self {
            rec,
            clock,
            counters,
            position: None,
            rotation: None,
            armed_at_ns: None,
            trajectory: Strip::default(),
            setpoints: Strip::default(),
            strips_logged_ns: None,
            strip_time_ns: None,
            scalars: Vec::new(),
        };
        sink.count(
            sink.rec
                .log_static(paths::WORLD, &rerun::ViewCoordinates::FRD()),
        );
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

    /// The planned drone as static children of `world/vehicle`: the parcel box, the module hubs
    /// (labelled `M<n> CW|CCW`) and their propeller discs, coloured by spin as in Fig. 10.
    pub fn log_airframe(&self, drone: &AssembledDrone) {
        let shape = AirframeShape::of(drone);
        let rgb = |c: [u8; 3]| rerun::Color::from_rgb(c[0], c[1], c[2]);
        let parcel = rerun::Boxes3D::from_centers_and_half_sizes(
            [shape.parcel_center_m],
            [shape.parcel_half_size_m],
        )
        .with_colors([rgb(PARCEL_RGB)])
        .with_labels(["parcel"]);
        self.count(self.rec.log_static(paths::PARCEL, &parcel));
        let spin_name = |s| match s {
            parcelgcs_airframe::Spin::Cw => "CW",
            parcelgcs_airframe::Spin::Ccw => "CCW",
        };
        let modules = rerun::Points3D::new(shape.modules.iter().map(|m| m.hub_m))
            .with_colors(shape.modules.iter().map(|m| rgb(spin_rgb(m.spin))))
            .with_labels(
                shape
                    .modules
                    .iter()
                    .map(|m| format!("M{} {}", m.motor, spin_name(m.spin))),
            )
            .with_radii([0.015]);
        self.count(self.rec.log_static(paths::MODULES, &modules));
        let discs = rerun::LineStrips3D::new(shape.modules.iter().map(|m| m.disc.clone()))
            .with_colors(shape.modules.iter().map(|m| rgb(spin_rgb(m.spin))));
        self.count(self.rec.log_static(paths::PROPELLERS, &discs));
    }

    fn log_pose(&self) {
        let t = self.position.unwrap_or([0.0; 3]);
        let q = self.rotation.unwrap_or([0.0, 0.0, 0.0, 1.0]);
        let transform =
            rerun::Transform3D::from_translation_rotation(t, rerun::Quaternion::from_xyzw(q));
        self.count(self.rec.log(paths::VEHICLE, &transform));
    }

    fn text(&self, topic: &str, level: &str, text: String) {
        let log = rerun::TextLog::new(text).with_level(level);
        self.count(self.rec.log(topic, &log));
    }

    fn log_scalars(&mut self, root: &str, json: &Value) {
        self.scalars.clear();
        flatten("", json, &mut self.scalars);
        for (field, value) in &self.scalars {
            let path = format!("{root}/{field}");
            self.count(self.rec.log(path, &rerun::Scalars::single(*value)));
        }
    }

    /// Puts the recording's clock at `wall_ns` on the capture-time timeline and, while armed,
    /// on the flight-time timeline.
    fn set_times(&self, wall_ns: u64) {
        self.rec
            .set_timestamp_nanos_since_epoch(TIMELINE, wall_ns.min(i64::MAX as u64) as i64);
        match self.armed_at_ns {
            Some(t0) if wall_ns >= t0 => self
                .rec
                .set_duration_secs(FLIGHT_TIMELINE, (wall_ns - t0) as f64 * 1e-9),
            _ => self.rec.disable_timeline(FLIGHT_TIMELINE),
        }
    }

    /// Logs the flown and commanded paths that grew since they were last logged.
    fn log_strips(&mut self) {
        let color = |c: [u8; 3]| rerun::Color::from_rgb(c[0], c[1], c[2]);
        if self.trajectory.dirty {
            let strip = rerun::LineStrips3D::new([self.trajectory.points.clone()])
                .with_colors([color([0xff, 0x7f, 0x0e])])
                .with_labels(["flown"]);
            self.count(self.rec.log(paths::TRAJECTORY, &strip));
            self.trajectory.dirty = false;
        }
        if self.setpoints.dirty {
            let strip = rerun::LineStrips3D::new([self.setpoints.points.clone()])
                .with_colors([color([0x1f, 0x77, 0xb4])])
                .with_labels(["setpoint"]);
            self.count(self.rec.log(paths::SETPOINT_PATH, &strip));
            self.setpoints.dirty = false;
        }
    }

    /// Logs one message: `topic` as the bus names it, `wall_ns` the wall time of its bus stamp
    /// (the MCAP log time), `json` its logged JSON.
    pub fn log_json(&mut self, topic: &str, wall_ns: u64, json: &Value) {
        let record = record::decode(topic, json);
        if record == Record::Skip {
            return;
        }
        if let Record::Armed(armed) = record {
            match (armed, self.armed_at_ns) {
                (true, None) => self.armed_at_ns = Some(wall_ns),
                (false, Some(_)) => self.armed_at_ns = None,
                _ => {}
            }
        }
        self.set_times(wall_ns);
        let mut scalar_root = topic.to_string();
        match &record {
            Record::Skip | Record::Scalars | Record::Armed(_) => {}
            Record::Position(p) => {
                self.position = Some(*p);
                self.log_pose();
                self.count(self.rec.log(paths::POSITION, &rerun::Points3D::new([*p])));
                self.trajectory.push(*p);
            }
            Record::Attitude(q) => {
                self.rotation = Some(*q);
                self.log_pose();
            }
            Record::MocapPose {
                capture_wall_ns,
                position,
                ..
            } => {
                self.set_times(*capture_wall_ns);
                self.count(
                    self.rec
                        .log(paths::MOCAP, &rerun::Points3D::new([*position])),
                );
            }
            Record::Setpoint(p) => {
                self.count(self.rec.log(
                    paths::SETPOINT,
                    &rerun::Points3D::new([*p]).with_radii([0.02]),
                ));
                self.setpoints.push(*p);
            }
            Record::Battery { motor } => scalar_root = format!("{topic}/{motor}"),
            Record::Text { level, text } => self.text(topic, level, text.clone()),
        }
        if record::with_scalars(&record) {
            self.log_scalars(&scalar_root, json);
        }
        // Only the messages that grow a path decide when it is logged, so a replay (whose file
        // holds the loggers' own counters at other moments) logs the paths at the same times.
        if matches!(record, Record::Position(_) | Record::Setpoint(_)) {
            self.strip_time_ns = Some(wall_ns);
            let due = self
                .strips_logged_ns
                .is_none_or(|t| wall_ns.saturating_sub(t) >= STRIP_PERIOD_NS);
            if due {
                self.log_strips();
                self.strips_logged_ns = Some(wall_ns);
            }
        }
        WriterCounters::add(&self.counters.written, 1);
    }

    /// Logs what is not yet logged of the paths, at the time of their last point.
    fn close_strips(&mut self) {
        if let Some(t) = self.strip_time_ns {
            self.set_times(t);
            self.log_strips();
        }
    }

    /// Flushes and closes the recording (at most [`FLUSH_TIMEOUT`] for a viewer).
    pub fn close(mut self) {
        self.close_strips();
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

impl Sink for RerunSink {
    fn handle(&mut self, msg: AnyMessage) {
        if matches!(msg, AnyMessage::MavlinkFrame(_)) {
            // Not drawn: skip building its JSON (base64 of every frame) at all.
            return;
        }
        let wall_ns = self.clock.wall_ns(msg.stamp_ns());
        let json = msg.to_json(wall_ns);
        self.log_json(msg.topic(), wall_ns, &json);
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
        self.close();
    }
}
