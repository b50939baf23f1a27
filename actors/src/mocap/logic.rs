//! The mocap actor's decisions, sans-IO: NatNet datagrams, vehicle parameters and timesync state
//! in, with the time they arrived; ODOMETRY for the vehicle, bus messages and NatNet commands for
//! Motive out.
//!
//! What it owns:
//! - The NatNet session: NAT_CONNECT until SERVERINFO answers (its NatNet version decides how
//!   frames are parsed, its clock frequency turns the frame's tick stamps into seconds), then a
//!   MODELDEF request (rigid body names), keep-alives, a fresh MODELDEF when a frame says the
//!   tracked models changed.
//! - Selection of this vehicle's rigid body by name (through MODELDEF) or streaming id.
//! - Filtering: frames whose body is not tracked, missing, duplicated or older than the newest
//!   one are dropped and counted; a frame number more than [`RESTART_JUMP`] behind the newest is
//!   taken as Motive restarting its count, not as reordering.
//! - The capture time: arrival − (transmit − mid-exposure) / clock frequency − transit estimate.
//! - [`Compensation`]: the ODOMETRY that goes to PX4, stamped with the capture time in the
//!   daemon's clock, which the vehicle maps through TIMESYNC.
//! - [`Predictor`]: the pose carried forward to "now" for local consumers, never sent to PX4.
//! - Dropout: an event once no valid pose arrived for the configured time, another when one
//!   comes back; [`MocapLogic::next_deadline`] tells the actor when to look.
//! - The EKF2 parameter check ([`Ekf2Check`]).
//!
//! Axes: Motive streams a right-handed frame with Y up (its default) or Z up. With Y up, NED is
//! (x, z, −y) of Motive's; with Z up, (x, −y, −z). Both are proper rotations R, so a pose's
//! quaternion maps as (w, v) → (w, R·v): the body's axes, defined in Motive's convention when
//! the rigid body was created level and facing +x, become FRD in NED.
//!
//! Known limits: the prediction is constant-velocity in position and holds the attitude; the
//! latency fields are trusted as Motive sends them (a Motive without exposure stamps, such as a
//! playback, gets the transit estimate only, and is counted).

use std::collections::HashMap;

use parcelgcs_config::{BodySelector, MocapConfig, MocapMode, OdometryFrame, Stamping, UpAxis};
use parcelgcs_protocols::mav::common::{
    MavEstimatorType, MavFrame, MavMessage, MavParamType, ODOMETRY_DATA, PARAM_REQUEST_READ_DATA,
    PARAM_SET_DATA,
};
use parcelgcs_protocols::natnet::{
    self, ConnectRequest, FrameOfData, Message, ModelDef, ServerInfo, Version,
};

use crate::bus::{MocapDropout, MocapPose, MocapPrediction, MocapStatus};

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;

/// A frame number this far behind the newest is Motive restarting its count (a new take, a
/// restarted Motive), not a late datagram: 1000 frames is 2.8 s at 360 Hz, far beyond any
/// reordering a LAN does.
pub const RESTART_JUMP: i32 = 1000;
/// NAT_CONNECT is repeated this often until SERVERINFO answers (NatNetClient.py waits as long
/// before it reports the server as absent).
pub const CONNECT_RETRY_NS: u64 = 1000 * MS;
/// Status telemetry once a second.
pub const STATUS_PERIOD_NS: u64 = S;
/// EKF2 parameters are asked for again this often until each has answered.
pub const PARAM_RETRY_NS: u64 = 3 * S;
/// EKF2_EV_DELAY above this, with capture stamping, moves poses earlier than they were taken:
/// 1 ms is well under one 60 Hz frame and under PX4's 1-IMU-sample resolution at 250 Hz (4 ms).
pub const EV_DELAY_TOLERANCE_MS: f32 = 1.0;
/// EKF2_EV_CTRL bits (PX4 parameter reference): 0 horizontal position, 1 vertical position,
/// 2 velocity, 3 yaw. Position and yaw are what a mocap pose gives.
pub const EV_CTRL_NEEDED: i32 = 0b1011;
/// EKF2_HGT_REF = 3: vision is the height reference (PX4 parameter reference: 0 baro, 1 GNSS,
/// 2 range, 3 vision).
pub const HGT_REF_VISION: i32 = 3;
/// The parameters read from the vehicle.
pub const EKF2_PARAMS: [&str; 3] = ["EKF2_EV_DELAY", "EKF2_EV_CTRL", "EKF2_HGT_REF"];
/// The velocity estimate of the predictor follows new poses with this weight (a first-order
/// low-pass of the finite differences: at 60 Hz a time constant of about 2 frames, enough to
/// damp sub-millimetre noise without lagging a manoeuvre by more than a frame or two).
const VELOCITY_GAIN: f64 = 0.5;

/// The mocap settings in the form the logic uses.
#[derive(Debug, Clone, PartialEq)]
pub struct MocapParams {
    pub selector: BodySelector,
    pub mode: MocapMode,
    pub up_axis: UpAxis,
    pub transit_ns: u64,
    pub dropout_ns: u64,
    pub keepalive_ns: u64,
    pub send_odometry: bool,
    pub stamping: Stamping,
    pub frame: OdometryFrame,
    pub position_stddev_m: Option<f64>,
    pub min_position_stddev_m: f64,
    pub orientation_stddev_rad: f64,
    pub set_ekf2_params: bool,
    /// The vehicle that parameter requests address.
    pub target_system: u8,
    pub target_component: u8,
}

impl MocapParams {
    pub fn from_config(c: &MocapConfig, target_system: u8, target_component: u8) -> Self {
        Self {
            selector: c.selector(),
            mode: c.mode,
            up_axis: c.up_axis,
            transit_ns: (c.transit_ms.max(0.0) * 1e6) as u64,
            dropout_ns: c.dropout_ms * MS,
            keepalive_ns: c.keepalive_ms * MS,
            send_odometry: c.send_odometry,
            stamping: c.stamping,
            frame: c.odometry_frame,
            position_stddev_m: c.position_stddev_m,
            min_position_stddev_m: c.min_position_stddev_m,
            orientation_stddev_rad: c.orientation_stddev_rad,
            set_ekf2_params: c.set_ekf2_params,
            target_system,
            target_component,
        }
    }
}

/// What happened, as the actor hands it to the logic.
#[derive(Debug, Clone, Copy)]
pub enum Input<'a> {
    /// A NatNet datagram, on the command or the data socket.
    Datagram(&'a [u8]),
    /// The vehicle link's TIMESYNC state.
    Timesync { converged: bool },
    /// A PARAM_VALUE from the vehicle (raw as it arrived: INT32 byte-wise in the float).
    Param {
        name: &'a str,
        value: f32,
        param_type: u8,
    },
    /// Nothing arrived; time passed (dropout, keep-alive, status).
    Tick,
}

/// What the actor must do.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// A NatNet datagram for Motive's command port.
    Command(Vec<u8>),
    /// A message for the vehicle (ODOMETRY, PARAM_REQUEST_READ, PARAM_SET).
    Vehicle(Box<MavMessage>),
    Pose(MocapPose),
    Prediction(MocapPrediction),
    Dropout(MocapDropout),
    Status(MocapStatus),
    /// A sentence for the operator's log (EKF2 contradictions, reconnections).
    Warn(String),
}

/// Counters since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    pub frames: u64,
    pub poses: u64,
    pub tracking_lost: u64,
    pub duplicates: u64,
    pub out_of_order: u64,
    pub body_missing: u64,
    pub decode_errors: u64,
    pub no_latency_fields: u64,
    /// Poses captured before the daemon's clock started, which no monotonic stamp can carry.
    pub before_clock_start: u64,
    pub odometry: u64,
}

/// Latency and rate over one status window.
#[derive(Debug, Clone, Copy, Default)]
struct Window {
    poses: u64,
    exposure_sum_s: f64,
    exposure_max_s: f64,
    latency_sum_s: f64,
    latency_max_s: f64,
    started: u64,
}

/// Motive's frame to NED, a proper rotation: `ned = R · motive`.
pub fn to_ned(up: UpAxis, v: [f64; 3]) -> [f64; 3] {
    let [x, y, z] = v;
    match up {
        UpAxis::Y => [x, z, -y],
        UpAxis::Z => [x, -y, -z],
    }
}

/// A Motive orientation `[x, y, z, w]` to the body's FRD axes in NED, `[x, y, z, w]`,
/// normalised; `None` for a degenerate quaternion.
pub fn orientation_to_ned(up: UpAxis, q: [f64; 4]) -> Option<[f64; 4]> {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n.is_finite() && n > 1e-6) {
        return None;
    }
    let [x, y, z] = to_ned(up, [q[0] / n, q[1] / n, q[2] / n]);
    Some([x, y, z, q[3] / n])
}

/// The stamp correction: seconds from capture to arrival.
pub fn capture_to_arrival_s(
    frame: &FrameOfData,
    clock_frequency_hz: u64,
    transit_ns: u64,
) -> (f64, bool) {
    let transit = transit_ns as f64 * 1e-9;
    match frame.exposure_to_transmit_s(clock_frequency_hz) {
        Some(e) if e.is_finite() => (e + transit, true),
        _ => (transit, false),
    }
}

/// Delay compensation towards PX4: a pose with its capture time becomes the ODOMETRY message
/// EKF2 wants. Pure: the same pose always gives the same bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Compensation {
    pub stamping: Stamping,
    pub frame: OdometryFrame,
    pub position_stddev_m: Option<f64>,
    pub min_position_stddev_m: f64,
    pub orientation_stddev_rad: f64,
}

impl Compensation {
    /// `time_usec` is the capture time (or, with arrival stamping, the arrival) in the daemon's
    /// monotonic µs; velocities are NaN (unknown), which EKF2 skips.
    pub fn odometry(&self, pose: &MocapPose, arrival_ns: u64) -> ODOMETRY_DATA {
        let stamp_ns = match self.stamping {
            Stamping::Capture => pose.capture_ns,
            Stamping::Arrival => arrival_ns,
        };
        let sigma_p = self
            .position_stddev_m
            .unwrap_or(pose.mean_error_m.max(self.min_position_stddev_m));
        let var_p = (sigma_p * sigma_p) as f32;
        let var_a = (self.orientation_stddev_rad * self.orientation_stddev_rad) as f32;
        // Upper-right triangle of the 6×6 (x, y, z, roll, pitch, yaw) covariance, row-major:
        // the diagonal sits at 0, 6, 11, 15, 18, 20 (MAVLink ODOMETRY's description).
        let mut pose_covariance = [0.0f32; 21];
        for (i, v) in [
            (0, var_p),
            (6, var_p),
            (11, var_p),
            (15, var_a),
            (18, var_a),
            (20, var_a),
        ] {
            pose_covariance[i] = v;
        }
        let mut velocity_covariance = [0.0f32; 21];
        // A NaN first element: velocity covariance unknown (MAVLink ODOMETRY).
        velocity_covariance[0] = f32::NAN;
        let [x, y, z] = pose.position_ned_m;
        let [qx, qy, qz, qw] = pose.orientation_xyzw;
        ODOMETRY_DATA {
            time_usec: stamp_ns / 1000,
            x: x as f32,
            y: y as f32,
            z: z as f32,
            q: [qw as f32, qx as f32, qy as f32, qz as f32],
            vx: f32::NAN,
            vy: f32::NAN,
            vz: f32::NAN,
            rollspeed: f32::NAN,
            pitchspeed: f32::NAN,
            yawspeed: f32::NAN,
            pose_covariance,
            velocity_covariance,
            frame_id: match self.frame {
                OdometryFrame::Frd => MavFrame::MAV_FRAME_LOCAL_FRD,
                OdometryFrame::Ned => MavFrame::MAV_FRAME_LOCAL_NED,
            },
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            reset_counter: 0,
            estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
            // 100: full confidence (MAVLink: -1 failed, 0 unknown, 1 worst … 100 best).
            quality: 100,
        }
    }
}

/// A pose carried forward: where the body is at the time asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Predicted {
    pub position_ned_m: [f64; 3],
    pub velocity_ned_m_s: [f64; 3],
    pub orientation_xyzw: [f64; 4],
    /// How far the newest pose was carried, ns.
    pub horizon_ns: u64,
}

/// The newest pose carried forward in time for local consumers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Predictor {
    last: Option<(u64, [f64; 3], [f64; 4])>,
    velocity: [f64; 3],
}

impl Predictor {
    /// Takes a pose at its capture time; poses not newer than the last are ignored.
    pub fn update(&mut self, capture_ns: u64, p: [f64; 3], q: [f64; 4]) {
        if let Some((t, lp, _)) = self.last {
            if capture_ns <= t {
                return;
            }
            let dt = (capture_ns - t) as f64 * 1e-9;
            // A gap of more than half a second (a dropout) restarts the velocity.
            if dt > 0.5 {
                self.velocity = [0.0; 3];
            } else {
                for i in 0..3 {
                    let v = (p[i] - lp[i]) / dt;
                    self.velocity[i] += VELOCITY_GAIN * (v - self.velocity[i]);
                }
            }
        }
        self.last = Some((capture_ns, p, q));
    }

    /// The pose at `at_ns` (constant velocity, attitude held); `None` before the first pose.
    pub fn predict(&self, at_ns: u64) -> Option<Predicted> {
        let (t, p, q) = self.last?;
        let horizon_ns = at_ns.saturating_sub(t);
        let dt = horizon_ns as f64 * 1e-9;
        let v = self.velocity;
        Some(Predicted {
            position_ned_m: [p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt],
            velocity_ned_m_s: v,
            orientation_xyzw: q,
            horizon_ns,
        })
    }
}

/// What the vehicle's EKF2 parameters say about our stamping.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Ekf2Check {
    pub ev_delay_ms: Option<f32>,
    pub ev_ctrl: Option<i32>,
    pub hgt_ref: Option<i32>,
}

impl Ekf2Check {
    /// Whether every parameter has answered.
    pub fn complete(&self) -> bool {
        self.ev_delay_ms.is_some() && self.ev_ctrl.is_some() && self.hgt_ref.is_some()
    }

    /// Each contradiction with correct stamping, one sentence each, and the value that fixes it.
    pub fn contradictions(&self, stamping: Stamping) -> Vec<(String, &'static str, ParamFix)> {
        let mut out = Vec::new();
        if let Some(d) = self.ev_delay_ms
            && stamping == Stamping::Capture
            && d > EV_DELAY_TOLERANCE_MS
        {
            out.push((
                format!(
                    "EKF2_EV_DELAY is {d} ms, but ODOMETRY is already stamped at capture: EKF2 \
                     moves each pose {d} ms earlier than it was taken; set it to 0"
                ),
                "EKF2_EV_DELAY",
                ParamFix::Real(0.0),
            ));
        }
        if let Some(c) = self.ev_ctrl
            && c & EV_CTRL_NEEDED != EV_CTRL_NEEDED
        {
            out.push((
                format!(
                    "EKF2_EV_CTRL is {c}: EKF2 does not fuse vision position and yaw (bits 0, 1 \
                     and 3 must be set)"
                ),
                "EKF2_EV_CTRL",
                ParamFix::Int(c | EV_CTRL_NEEDED),
            ));
        }
        if let Some(h) = self.hgt_ref
            && h != HGT_REF_VISION
        {
            out.push((
                format!(
                    "EKF2_HGT_REF is {h}, not 3 (vision): EKF2's height follows another sensor \
                     and mocap heights are fused against it"
                ),
                "EKF2_HGT_REF",
                ParamFix::Int(HGT_REF_VISION),
            ));
        }
        out
    }
}

/// The value that resolves a contradiction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamFix {
    Real(f32),
    Int(i32),
}

/// A counter for the status message, saturating.
fn sat(n: u64) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// The mocap actor's state.
#[derive(Debug)]
pub struct MocapLogic {
    p: MocapParams,
    compensation: Compensation,
    server: Option<ServerInfo>,
    version: Version,
    clock_hz: u64,
    names: HashMap<i32, String>,
    body_id: Option<i32>,
    body_name: String,
    newest_frame: Option<i32>,
    last_valid_ns: Option<u64>,
    started_ns: u64,
    in_dropout: bool,
    next_connect: u64,
    next_keepalive: u64,
    next_status: u64,
    next_param_request: u64,
    ekf2: Ekf2Check,
    warned: Vec<&'static str>,
    fixes_sent: Vec<&'static str>,
    timesync_converged: bool,
    predictor: Predictor,
    counters: Counters,
    window: Window,
    odometry_dropped: u64,
}

impl MocapLogic {
    pub fn new(p: MocapParams, now: u64) -> Self {
        let compensation = Compensation {
            stamping: p.stamping,
            frame: p.frame,
            position_stddev_m: p.position_stddev_m,
            min_position_stddev_m: p.min_position_stddev_m,
            orientation_stddev_rad: p.orientation_stddev_rad,
        };
        let (body_id, body_name) = match &p.selector {
            BodySelector::Id(id) => (Some(*id), format!("id:{id}")),
            BodySelector::Name(n) => (None, n.clone()),
        };
        Self {
            p,
            compensation,
            server: None,
            version: Version::V4_1,
            clock_hz: 0,
            names: HashMap::new(),
            body_id,
            body_name,
            newest_frame: None,
            last_valid_ns: None,
            started_ns: now,
            in_dropout: false,
            next_connect: now,
            next_keepalive: now,
            next_status: now + STATUS_PERIOD_NS,
            next_param_request: now,
            ekf2: Ekf2Check::default(),
            warned: Vec::new(),
            fixes_sent: Vec::new(),
            timesync_converged: false,
            predictor: Predictor::default(),
            counters: Counters::default(),
            window: Window {
                started: now,
                ..Window::default()
            },
            odometry_dropped: 0,
        }
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    pub fn server(&self) -> Option<&ServerInfo> {
        self.server.as_ref()
    }

    pub fn predictor(&self) -> &Predictor {
        &self.predictor
    }

    pub fn ekf2(&self) -> &Ekf2Check {
        &self.ekf2
    }

    /// The actor reports an ODOMETRY the vehicle link's mailbox refused.
    pub fn odometry_refused(&mut self) {
        self.odometry_dropped += 1;
    }

    /// The earliest time `step(Tick)` has something to do.
    pub fn next_deadline(&self) -> u64 {
        let mut t = self.next_status.min(self.next_param_request);
        if self.server.is_none() {
            t = t.min(self.next_connect);
        } else if self.p.mode == MocapMode::Unicast {
            t = t.min(self.next_keepalive);
        }
        if !self.in_dropout {
            t = t.min(self.dropout_at());
        }
        t
    }

    fn dropout_at(&self) -> u64 {
        self.last_valid_ns.unwrap_or(self.started_ns) + self.p.dropout_ns
    }

    /// One input at `now` (daemon monotonic ns); what follows goes to `out`.
    pub fn step(&mut self, input: Input<'_>, now: u64, out: &mut Vec<Output>) {
        match input {
            Input::Datagram(d) => self.datagram(d, now, out),
            Input::Timesync { converged } => self.timesync_converged = converged,
            Input::Param {
                name,
                value,
                param_type,
            } => self.param(name, value, param_type, out),
            Input::Tick => {}
        }
        self.timers(now, out);
    }

    fn timers(&mut self, now: u64, out: &mut Vec<Output>) {
        if self.server.is_none() && now >= self.next_connect {
            let mut buf = Vec::with_capacity(natnet::HEADER_LEN + natnet::CONNECT_PAYLOAD_LEN);
            if natnet::encode_connect(&ConnectRequest::ping(Version::V4_1), &mut buf).is_ok() {
                out.push(Output::Command(buf));
            }
            self.next_connect = now + CONNECT_RETRY_NS;
        }
        if self.server.is_some() && self.p.mode == MocapMode::Unicast && now >= self.next_keepalive
        {
            let mut buf = Vec::with_capacity(natnet::HEADER_LEN);
            if natnet::encode_keep_alive(&mut buf).is_ok() {
                out.push(Output::Command(buf));
            }
            self.next_keepalive = now + self.p.keepalive_ns;
        }
        if !self.in_dropout && now >= self.dropout_at() {
            self.in_dropout = true;
            out.push(Output::Dropout(MocapDropout {
                body: self.body_name.clone(),
                lost: true,
                since_last_valid_ms: now
                    .saturating_sub(self.last_valid_ns.unwrap_or(self.started_ns))
                    as f64
                    / 1e6,
                last_valid_ns: self.last_valid_ns,
            }));
        }
        if now >= self.next_param_request && !self.ekf2.complete() {
            for name in EKF2_PARAMS {
                let answered = match name {
                    "EKF2_EV_DELAY" => self.ekf2.ev_delay_ms.is_some(),
                    "EKF2_EV_CTRL" => self.ekf2.ev_ctrl.is_some(),
                    _ => self.ekf2.hgt_ref.is_some(),
                };
                if !answered {
                    out.push(Output::Vehicle(Box::new(MavMessage::PARAM_REQUEST_READ(
                        PARAM_REQUEST_READ_DATA {
                            param_index: -1,
                            target_system: self.p.target_system,
                            target_component: self.p.target_component,
                            param_id: name.into(),
                        },
                    ))));
                }
            }
            self.next_param_request = now + PARAM_RETRY_NS;
        } else if now >= self.next_param_request {
            self.next_param_request = now + PARAM_RETRY_NS;
        }
        if now >= self.next_status {
            out.push(Output::Status(self.status(now)));
            self.window = Window {
                started: now,
                ..Window::default()
            };
            self.next_status = now + STATUS_PERIOD_NS;
        }
    }

    /// The status telemetry as of `now`.
    pub fn status(&self, now: u64) -> MocapStatus {
        let w = &self.window;
        let span_s = (now.saturating_sub(w.started)) as f64 * 1e-9;
        let n = w.poses.max(1) as f64;
        let c = &self.counters;
        let stamping = match (self.p.stamping, self.timesync_converged) {
            (Stamping::Arrival, _) => "arrival",
            (Stamping::Capture, true) => "capture",
            (Stamping::Capture, false) => "capture (timesync not converged)",
        };
        MocapStatus {
            body: self.body_name.clone(),
            connected: self.server.is_some(),
            natnet_version: self.version.to_string(),
            clock_frequency_hz: self.clock_hz,
            rate_hz: if span_s > 0.0 {
                w.poses as f64 / span_s
            } else {
                0.0
            },
            exposure_to_transmit_ms: w.exposure_sum_s / n * 1e3,
            exposure_to_transmit_max_ms: w.exposure_max_s * 1e3,
            latency_ms: w.latency_sum_s / n * 1e3,
            latency_max_ms: w.latency_max_s * 1e3,
            frames: sat(c.frames),
            poses: sat(c.poses),
            tracking_lost: sat(c.tracking_lost),
            duplicates: sat(c.duplicates),
            out_of_order: sat(c.out_of_order),
            body_missing: sat(c.body_missing),
            decode_errors: sat(c.decode_errors),
            odometry_sent: sat(c.odometry),
            odometry_dropped: sat(self.odometry_dropped),
            timesync_converged: self.timesync_converged,
            stamping: stamping.to_owned(),
            warnings: self
                .ekf2
                .contradictions(self.p.stamping)
                .into_iter()
                .map(|(s, _, _)| s)
                .collect(),
        }
    }

    fn datagram(&mut self, d: &[u8], now: u64, out: &mut Vec<Output>) {
        let msg = match natnet::decode(d, self.version) {
            Ok(m) => m,
            Err(_) => {
                self.counters.decode_errors += 1;
                return;
            }
        };
        match msg {
            Message::ServerInfo(info) => self.server_info(info, out),
            Message::ModelDef(def) => self.model_def(&def),
            Message::FrameOfData(frame) => self.frame(&frame, now, out),
            _ => {}
        }
    }

    fn server_info(&mut self, info: ServerInfo, out: &mut Vec<Output>) {
        let first = self.server.is_none();
        self.version = info.natnet_version;
        self.clock_hz = info.connection.map(|c| c.clock_frequency_hz).unwrap_or(0);
        if self.clock_hz == 0 {
            out.push(Output::Warn(format!(
                "{} {} sends no clock frequency: poses get only the transit estimate as latency",
                info.app_name, info.natnet_version
            )));
        }
        self.server = Some(info);
        if first {
            self.request_model_def(out);
        }
    }

    fn request_model_def(&mut self, out: &mut Vec<Output>) {
        let mut buf = Vec::with_capacity(natnet::HEADER_LEN);
        if natnet::encode_request_model_def(&mut buf).is_ok() {
            out.push(Output::Command(buf));
        }
    }

    fn model_def(&mut self, def: &ModelDef) {
        self.names = def
            .rigid_bodies
            .iter()
            .map(|rb| (rb.id, rb.name.clone()))
            .collect();
        if let BodySelector::Name(name) = &self.p.selector
            && let Some(rb) = def.rigid_bodies.iter().find(|rb| &rb.name == name)
        {
            self.body_id = Some(rb.id);
        }
        if let (BodySelector::Id(id), Some(name)) = (
            &self.p.selector,
            self.body_id.and_then(|i| self.names.get(&i)),
        ) {
            self.body_name = format!("{name} (id:{id})");
        }
    }

    fn frame(&mut self, frame: &FrameOfData, now: u64, out: &mut Vec<Output>) {
        self.counters.frames += 1;
        if frame.params.tracked_models_changed() {
            self.request_model_def(out);
        }
        if let Some(newest) = self.newest_frame {
            let n = frame.frame_number;
            if n == newest {
                self.counters.duplicates += 1;
                return;
            }
            if n < newest && newest.saturating_sub(n) < RESTART_JUMP {
                self.counters.out_of_order += 1;
                return;
            }
        }
        self.newest_frame = Some(frame.frame_number);
        let Some(id) = self.body_id else {
            self.counters.body_missing += 1;
            return;
        };
        let Some(rb) = frame.rigid_bodies.iter().find(|rb| rb.id == id) else {
            self.counters.body_missing += 1;
            return;
        };
        let pos = rb.position.map(f64::from);
        let q = rb.orientation.map(f64::from);
        let orientation = orientation_to_ned(self.p.up_axis, q);
        let (true, Some(orientation), true) = (
            rb.tracking_valid(),
            orientation,
            pos.iter().all(|x| x.is_finite()),
        ) else {
            self.counters.tracking_lost += 1;
            return;
        };
        let (latency_s, stamped) = capture_to_arrival_s(frame, self.clock_hz, self.p.transit_ns);
        if !stamped {
            self.counters.no_latency_fields += 1;
        }
        let latency_ns = (latency_s * 1e9) as u64;
        let Some(capture_ns) = now.checked_sub(latency_ns) else {
            self.counters.before_clock_start += 1;
            return;
        };
        let pose = MocapPose {
            body: self.body_name.clone(),
            body_id: id,
            frame_number: frame.frame_number,
            capture_ns,
            latency_ns: now - capture_ns,
            position_ned_m: to_ned(self.p.up_axis, pos),
            orientation_xyzw: orientation,
            mean_error_m: f64::from(rb.mean_error).max(0.0),
        };
        // The control path first: ODOMETRY before anything is published.
        if self.p.send_odometry {
            let odo = self.compensation.odometry(&pose, now);
            out.push(Output::Vehicle(Box::new(MavMessage::ODOMETRY(odo))));
            self.counters.odometry += 1;
        }
        self.counters.poses += 1;
        let w = &mut self.window;
        w.poses += 1;
        let exposure = latency_s - self.p.transit_ns as f64 * 1e-9;
        if stamped {
            w.exposure_sum_s += exposure;
            w.exposure_max_s = w.exposure_max_s.max(exposure);
        }
        w.latency_sum_s += latency_s;
        w.latency_max_s = w.latency_max_s.max(latency_s);
        if self.in_dropout {
            self.in_dropout = false;
            out.push(Output::Dropout(MocapDropout {
                body: self.body_name.clone(),
                lost: false,
                since_last_valid_ms: now
                    .saturating_sub(self.last_valid_ns.unwrap_or(self.started_ns))
                    as f64
                    / 1e6,
                last_valid_ns: self.last_valid_ns,
            }));
        }
        self.last_valid_ns = Some(now);
        self.predictor
            .update(capture_ns, pose.position_ned_m, pose.orientation_xyzw);
        if let Some(p) = self.predictor.predict(now) {
            out.push(Output::Prediction(MocapPrediction {
                body: self.body_name.clone(),
                at_ns: now,
                horizon_ns: p.horizon_ns,
                position_ned_m: p.position_ned_m,
                velocity_ned_m_s: p.velocity_ned_m_s,
                orientation_xyzw: p.orientation_xyzw,
            }));
        }
        out.push(Output::Pose(pose));
    }

    fn param(&mut self, name: &str, value: f32, param_type: u8, out: &mut Vec<Output>) {
        // PX4 sends integers byte-wise in the float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_
        // BYTEWISE); MAV_PARAM_TYPE 1..=8 are the integer types.
        let int = if (1..=8).contains(&param_type) {
            value.to_bits() as i32
        } else {
            value as i32
        };
        match name {
            "EKF2_EV_DELAY" => self.ekf2.ev_delay_ms = Some(value),
            "EKF2_EV_CTRL" => self.ekf2.ev_ctrl = Some(int),
            "EKF2_HGT_REF" => self.ekf2.hgt_ref = Some(int),
            _ => return,
        }
        for (sentence, param, fix) in self.ekf2.contradictions(self.p.stamping) {
            if !self.warned.contains(&param) {
                self.warned.push(param);
                out.push(Output::Warn(sentence));
            }
            if self.p.set_ekf2_params && !self.fixes_sent.contains(&param) {
                self.fixes_sent.push(param);
                let (param_value, param_type) = match fix {
                    ParamFix::Real(v) => (v, MavParamType::MAV_PARAM_TYPE_REAL32),
                    ParamFix::Int(i) => {
                        (f32::from_bits(i as u32), MavParamType::MAV_PARAM_TYPE_INT32)
                    }
                };
                out.push(Output::Vehicle(Box::new(MavMessage::PARAM_SET(
                    PARAM_SET_DATA {
                        param_value,
                        target_system: self.p.target_system,
                        target_component: self.p.target_component,
                        param_id: param.into(),
                        param_type,
                    },
                ))));
            }
        }
        // A parameter that is now right may be wrong again later (someone changes it): forget
        // the warning so it is given again.
        let wrong: Vec<&'static str> = self
            .ekf2
            .contradictions(self.p.stamping)
            .into_iter()
            .map(|(_, p, _)| p)
            .collect();
        self.warned.retain(|p| wrong.contains(p));
        self.fixes_sent.retain(|p| wrong.contains(p));
    }
}

#[cfg(test)]
#[path = "logic_tests.rs"]
mod tests;
