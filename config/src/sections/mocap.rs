//! `[mocap]`: the OptiTrack Motive stream (NatNet over UDP) that tells an indoor vehicle where it
//! is, and how its poses are relayed to PX4 as ODOMETRY.
//!
//! The section is optional: without it no mocap actor runs. When it is there, `rigid_body` is
//! required (which of Motive's rigid bodies is this vehicle); everything else has the defaults
//! below, each saying where its value comes from.
//!
//! Known limits: one rigid body per daemon (one daemon per vehicle, as the architecture has it);
//! IPv4 only, as NatNet is. In multicast mode the data port is bound on the unspecified address
//! (to receive the group's datagrams), so it claims that port on every interface.

use std::net::{Ipv4Addr, SocketAddr};

use serde::{Deserialize, Serialize};

use crate::address::{Protocol, Resource};
use crate::check::{Above, Scope};

/// Motive's default command port (NatNet SDK samples, Motive's streaming pane).
pub const DEFAULT_COMMAND_PORT: u16 = 1510;
/// Motive's default data port (same sources).
pub const DEFAULT_DATA_PORT: u16 = 1511;
/// Motive's default multicast group (same sources).
pub const DEFAULT_MULTICAST_GROUP: &str = "239.255.42.99";
/// The Motive host; loopback so that a config without it never sends anything off the machine.
pub const DEFAULT_SERVER: &str = "127.0.0.1";
/// 0.5 ms from Motive's transmit to our receipt: a switched gigabit LAN and a kernel's receive
/// path, which Motive's exposure-to-transmit figure does not include (a measured loopback path is
/// ~0.05 ms; a LAN hop a few hundred µs).
pub const DEFAULT_TRANSIT_MS: f64 = 0.5;
/// 50 ms without a valid pose is a dropout: three frame periods at the paper's 60 Hz.
pub const DEFAULT_DROPOUT_MS: u64 = 50;
/// One keep-alive a second: NatNetClient.py sends one per received datagram in unicast; Motive
/// drops a unicast client after a few seconds of silence, so once a second is ample.
pub const DEFAULT_KEEPALIVE_MS: u64 = 1000;
/// 1 mm: the floor of the position standard deviation sent to PX4 when it is derived from
/// Motive's mean marker error (a well-calibrated arena's error is sub-millimetre, and EKF2 should
/// not be told the pose is exact).
pub const DEFAULT_MIN_POSITION_STDDEV_M: f64 = 0.001;
/// 0.05 rad: EKF2_EVA_NOISE's floor (PX4 parameter reference), for the attitude variance.
pub const DEFAULT_ORIENTATION_STDDEV_RAD: f64 = 0.05;

/// How the Motive stream reaches us.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MocapMode {
    /// Motive's default: frames to a multicast group, commands unicast.
    Multicast,
    /// Frames sent to the socket that sent NAT_CONNECT (kept alive by keep-alives).
    Unicast,
}

/// Which axis is up in Motive's streamed frame (Motive's "Up axis" streaming setting).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    /// Motive's default: x, y up, z (right-handed).
    Y,
    /// x, y, z up (right-handed).
    Z,
}

/// How ODOMETRY is stamped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stamping {
    /// The estimated camera mid-exposure time (what PX4 needs).
    Capture,
    /// The arrival time, ignoring the latency (for comparison tests only).
    Arrival,
}

/// The frame ODOMETRY's pose is declared in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OdometryFrame {
    /// MAV_FRAME_LOCAL_FRD: a local frame not aligned with north, which a mocap arena is.
    Frd,
    /// MAV_FRAME_LOCAL_NED: the arena's x axis points north.
    Ned,
}

/// `[mocap]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MocapConfig {
    /// The rigid body that is this vehicle: its name in Motive, or `id:N` for its streaming id.
    pub rigid_body: String,
    /// The Motive host's IPv4 address.
    #[serde(default = "d_server")]
    pub server: String,
    #[serde(default = "d_command_port")]
    pub command_port: u16,
    #[serde(default = "d_mode")]
    pub mode: MocapMode,
    #[serde(default = "d_multicast_group")]
    pub multicast_group: String,
    /// The local interface address to join the group on and send from.
    #[serde(default = "d_local_address")]
    pub local_address: String,
    /// The data port Motive streams multicast frames to.
    #[serde(default = "d_data_port")]
    pub data_port: u16,
    #[serde(default = "d_up_axis")]
    pub up_axis: UpAxis,
    /// Transit from Motive's transmit to our receipt, milliseconds.
    #[serde(default = "d_transit_ms")]
    pub transit_ms: f64,
    /// No valid pose for this long is a dropout.
    #[serde(default = "d_dropout_ms")]
    pub dropout_ms: u64,
    #[serde(default = "d_keepalive_ms")]
    pub keepalive_ms: u64,
    /// Send ODOMETRY to the vehicle.
    #[serde(default = "d_send_odometry")]
    pub send_odometry: bool,
    #[serde(default = "d_stamping")]
    pub stamping: Stamping,
    #[serde(default = "d_odometry_frame")]
    pub odometry_frame: OdometryFrame,
    /// A fixed position standard deviation; from Motive's mean marker error when unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[serde(default)]
    pub position_stddev_m: Option<f64>,
    #[serde(default = "d_min_position_stddev_m")]
    pub min_position_stddev_m: f64,
    #[serde(default = "d_orientation_stddev_rad")]
    pub orientation_stddev_rad: f64,
    /// Set EKF2_EV_DELAY, EKF2_EV_CTRL and EKF2_HGT_REF to what correct stamping needs.
    #[serde(default = "d_set_ekf2_params")]
    pub set_ekf2_params: bool,
}

impl Default for MocapConfig {
    fn default() -> Self {
        MocapConfig {
            rigid_body: String::new(),
            server: DEFAULT_SERVER.to_owned(),
            command_port: DEFAULT_COMMAND_PORT,
            mode: MocapMode::Multicast,
            multicast_group: DEFAULT_MULTICAST_GROUP.to_owned(),
            local_address: "127.0.0.1".to_owned(),
            data_port: DEFAULT_DATA_PORT,
            up_axis: UpAxis::Y,
            transit_ms: DEFAULT_TRANSIT_MS,
            dropout_ms: DEFAULT_DROPOUT_MS,
            keepalive_ms: DEFAULT_KEEPALIVE_MS,
            send_odometry: true,
            stamping: Stamping::Capture,
            odometry_frame: OdometryFrame::Frd,
            position_stddev_m: None,
            min_position_stddev_m: DEFAULT_MIN_POSITION_STDDEV_M,
            orientation_stddev_rad: DEFAULT_ORIENTATION_STDDEV_RAD,
            set_ekf2_params: false,
        }
    }
}

// Serde's per-field defaults, read off `Default` so the two can never disagree.
fn d_server() -> String {
    MocapConfig::default().server
}
fn d_command_port() -> u16 {
    MocapConfig::default().command_port
}
fn d_mode() -> MocapMode {
    MocapConfig::default().mode
}
fn d_multicast_group() -> String {
    MocapConfig::default().multicast_group
}
fn d_local_address() -> String {
    MocapConfig::default().local_address
}
fn d_data_port() -> u16 {
    MocapConfig::default().data_port
}
fn d_up_axis() -> UpAxis {
    MocapConfig::default().up_axis
}
fn d_transit_ms() -> f64 {
    MocapConfig::default().transit_ms
}
fn d_dropout_ms() -> u64 {
    MocapConfig::default().dropout_ms
}
fn d_keepalive_ms() -> u64 {
    MocapConfig::default().keepalive_ms
}
fn d_send_odometry() -> bool {
    MocapConfig::default().send_odometry
}
fn d_stamping() -> Stamping {
    MocapConfig::default().stamping
}
fn d_odometry_frame() -> OdometryFrame {
    MocapConfig::default().odometry_frame
}
fn d_min_position_stddev_m() -> f64 {
    MocapConfig::default().min_position_stddev_m
}
fn d_orientation_stddev_rad() -> f64 {
    MocapConfig::default().orientation_stddev_rad
}
fn d_set_ekf2_params() -> bool {
    MocapConfig::default().set_ekf2_params
}

/// Which rigid body `rigid_body` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BodySelector {
    Name(String),
    Id(i32),
}

impl MocapConfig {
    /// `id:N` selects by streaming id, anything else by name.
    pub fn selector(&self) -> BodySelector {
        match self
            .rigid_body
            .strip_prefix("id:")
            .and_then(|s| s.trim().parse().ok())
        {
            Some(id) => BodySelector::Id(id),
            None => BodySelector::Name(self.rigid_body.clone()),
        }
    }

    pub fn server_ip(&self) -> Option<Ipv4Addr> {
        self.server.parse().ok()
    }

    pub fn group_ip(&self) -> Option<Ipv4Addr> {
        self.multicast_group.parse().ok()
    }

    pub fn local_ip(&self) -> Option<Ipv4Addr> {
        self.local_address.parse().ok()
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        if self.rigid_body.trim().is_empty() {
            scope.fail("rigid_body", "must name a rigid body (its name, or `id:N`)");
        }
        if self.rigid_body.starts_with("id:") && matches!(self.selector(), BodySelector::Name(_)) {
            scope.fail(
                "rigid_body",
                format!("`{}` is not `id:` and an integer", self.rigid_body),
            );
        }
        if self.server_ip().is_none() {
            scope.fail(
                "server",
                format!("`{}` is not an IPv4 address", self.server),
            );
        }
        match self.group_ip() {
            Some(g) if g.is_multicast() => {}
            _ => scope.fail(
                "multicast_group",
                format!(
                    "`{}` is not an IPv4 multicast address (224.0.0.0/4)",
                    self.multicast_group
                ),
            ),
        }
        if self.local_ip().is_none() {
            scope.fail(
                "local_address",
                format!("`{}` is not an IPv4 address", self.local_address),
            );
        }
        if self.command_port == 0 {
            scope.fail(
                "command_port",
                "must not be 0 (it is where NAT_CONNECT is sent)",
            );
        }
        scope.range("transit_ms", self.transit_ms, 0.0..=100.0);
        scope.range("dropout_ms", self.dropout_ms, 5..=10_000);
        scope.range("keepalive_ms", self.keepalive_ms, 100..=10_000);
        if let Some(s) = self.position_stddev_m {
            scope.range("position_stddev_m", s, Above(0.0));
        }
        scope.range(
            "min_position_stddev_m",
            self.min_position_stddev_m,
            Above(0.0),
        );
        scope.range(
            "orientation_stddev_rad",
            self.orientation_stddev_rad,
            Above(0.0),
        );
    }

    /// The data port held in multicast mode; unicast binds an ephemeral port.
    pub(crate) fn resources(&self) -> Vec<Resource> {
        match self.mode {
            MocapMode::Multicast => vec![Resource::Port {
                protocol: Protocol::Udp,
                addr: SocketAddr::from((Ipv4Addr::UNSPECIFIED, self.data_port)),
            }],
            MocapMode::Unicast => Vec::new(),
        }
    }
}
