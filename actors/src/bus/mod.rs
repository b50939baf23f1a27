//! The typed bus: one `tokio::sync::broadcast` channel per message type, plus a firehose of every
//! message for the loggers and bridges.
//!
//! Publishing never waits: a subscriber that falls behind loses the oldest messages and counts
//! them (`Subscriber::lagged`), so a slow logger can never slow the control path. Every message is
//! stamped with the daemon's monotonic clock when it is published ([`Stamped`]).
//!
//! The list of topics lives in one place, the `topics!` invocation below: adding a message type
//! is one line there plus its struct in [`messages`].

pub mod messages;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;
use tokio::sync::broadcast;

use crate::clock::{Clock, MonoNs};
pub use messages::*;

/// A message as it travels on the bus: the payload and when it was published.
#[derive(Debug, Clone, Serialize)]
pub struct Stamped<T> {
    /// Monotonic nanoseconds since the daemon started.
    pub stamp_ns: MonoNs,
    pub msg: T,
}

/// A type that travels on the bus.
pub trait Topic: messages::LogJson + Clone + Send + Sync + std::fmt::Debug + 'static {
    /// The type's topic name (MCAP channel, Zenoh key suffix, Rerun entity root).
    const TOPIC: &'static str;
    #[doc(hidden)]
    fn sender(channels: &Channels) -> &broadcast::Sender<Stamped<Self>>;
    #[doc(hidden)]
    fn wrap(stamped: Stamped<Self>) -> AnyMessage;
}

macro_rules! topics {
    ($($field:ident: $ty:ident => $topic:literal),* $(,)?) => {
        /// One broadcast channel per message type.
        #[derive(Debug)]
        pub struct Channels {
            $($field: broadcast::Sender<Stamped<$ty>>,)*
            firehose: broadcast::Sender<AnyMessage>,
        }

        impl Channels {
            fn new(per_topic: usize, firehose: usize) -> Self {
                Self {
                    $($field: broadcast::channel(per_topic).0,)*
                    firehose: broadcast::channel(firehose).0,
                }
            }
        }

        $(impl Topic for $ty {
            const TOPIC: &'static str = $topic;
            fn sender(channels: &Channels) -> &broadcast::Sender<Stamped<Self>> {
                &channels.$field
            }
            fn wrap(stamped: Stamped<Self>) -> AnyMessage {
                AnyMessage::$ty(stamped)
            }
        })*

        /// Any bus message, as the firehose carries it to loggers and bridges.
        #[derive(Debug, Clone)]
        pub enum AnyMessage {
            $($ty(Stamped<$ty>),)*
        }

        impl AnyMessage {
            pub fn stamp_ns(&self) -> MonoNs {
                match self { $(AnyMessage::$ty(m) => m.stamp_ns,)* }
            }
            /// The topic this message is logged under.
            pub fn topic(&self) -> &'static str {
                match self {
                    $(AnyMessage::$ty(m) => messages::LogJson::instance_topic(&m.msg).unwrap_or($topic),)*
                }
            }
            /// The Rust type's name, used as the JSON schema's name where no Foxglove schema fits.
            pub fn type_name(&self) -> &'static str {
                match self { $(AnyMessage::$ty(_) => stringify!($ty),)* }
            }
            /// The payload as JSON, in the layout of its schema ([`AnyMessage::schema`]);
            /// `wall_ns` is the message's stamp as wall time, for schemas that carry one.
            pub fn to_json(&self, wall_ns: u64) -> serde_json::Value {
                match self { $(AnyMessage::$ty(m) => messages::LogJson::log_json(&m.msg, wall_ns),)* }
            }
            /// (schema name, JSON schema) of this message's type.
            pub fn schema(&self) -> (&'static str, String) {
                match self {
                    $(AnyMessage::$ty(_) => (
                        <$ty as messages::LogJson>::schema_name(),
                        <$ty as messages::LogJson>::json_schema(),
                    ),)*
                }
            }
        }

        /// Every topic name, for docs and tests.
        pub const ALL_TOPICS: &[&str] = &[$($topic,)*];
    };
}

topics! {
    link_event: LinkEvent => "/vehicle/link",
    vehicle_state: VehicleState => "/vehicle/state",
    sys_status: SysStatus => "/vehicle/sys_status",
    attitude: Attitude => "/vehicle/attitude",
    local_position: LocalPosition => "/vehicle/local_position",
    global_position: GlobalPosition => "/vehicle/global_position",
    gps_raw: GpsRaw => "/vehicle/gps_raw",
    vehicle_battery: VehicleBattery => "/vehicle/battery",
    status_text: StatusText => "/vehicle/status_text",
    command_ack: CommandAckEvent => "/vehicle/command_ack",
    param_value: ParamValueEvent => "/vehicle/param_value",
    timesync: TimesyncEstimate => "/vehicle/timesync",
    command_outcome: CommandOutcome => "/vehicle/command_outcome",
    link_stats: LinkStats => "/vehicle/link_stats",
    mavlink_frame: MavlinkFrame => "/mavlink/in",
    supervisor_event: SupervisorEvent => "/daemon/supervisor",
    log_line: LogLine => "/daemon/log",
    logger_stats: LoggerStats => "/daemon/logger_stats",
    battery_module: BatteryModule => "/battery/module",
    safety_event: SafetyEvent => "/safety/event",
    can_link_stats: CanLinkStats => "/battery/can_stats",
    mocap_pose: MocapPose => "/mocap/pose",
    mocap_prediction: MocapPrediction => "/mocap/predicted",
    mocap_status: MocapStatus => "/mocap/status",
    mocap_dropout: MocapDropout => "/mocap/dropout",
    rtk_status: RtkStatus => "/rtk/status",
    rtk_event: RtkEvent => "/rtk/event",
    mission_event: MissionEvent => "/mission/event",
    offboard_event: OffboardEvent => "/offboard/event",
    offboard_setpoint: OffboardSetpoint => "/offboard/setpoint",
    preflight_report: PreflightReport => "/offboard/preflight",
    log_download: LogDownloadEvent => "/vehicle/log_download",
    configurator_event: ConfiguratorEvent => "/configurator/event",
    param_upload_result: ParamUploadResult => "/configurator/param",
}

/// The typed bus. Cheap to clone: every clone publishes into the same channels.
#[derive(Debug, Clone)]
pub struct Bus {
    channels: Arc<Channels>,
    clock: Clock,
    firehose_drops: Arc<AtomicU64>,
}

/// Capacities of the bus's channels.
#[derive(Debug, Clone, Copy)]
pub struct BusCapacity {
    /// Messages kept per topic for a lagging typed subscriber.
    pub per_topic: usize,
    /// Messages kept on the firehose for a lagging logger.
    pub firehose: usize,
}

impl Default for BusCapacity {
    fn default() -> Self {
        // 1024 per topic is 1 s of 1 kHz telemetry; the firehose holds about 0.3 s of everything
        // the vehicle link can produce at full rate, which covers an MCAP chunk flush.
        Self {
            per_topic: 1024,
            firehose: 65_536,
        }
    }
}

impl Bus {
    pub fn new(clock: Clock, capacity: BusCapacity) -> Self {
        Self {
            channels: Arc::new(Channels::new(
                capacity.per_topic.max(1),
                capacity.firehose.max(1),
            )),
            clock,
            firehose_drops: Arc::new(AtomicU64::new(0)),
        }
    }

    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// Publishes a message stamped now. Never waits; with no subscriber the message is dropped,
    /// which is not an error.
    pub fn publish<T: Topic>(&self, msg: T) -> MonoNs {
        let stamp_ns = self.clock.now();
        self.publish_stamped(Stamped { stamp_ns, msg });
        stamp_ns
    }

    /// Publishes a message with a stamp the caller took (e.g. a datagram's arrival time).
    pub fn publish_stamped<T: Topic>(&self, stamped: Stamped<T>) {
        let tx = T::sender(&self.channels);
        if self.channels.firehose.receiver_count() > 0 {
            let _ = self.channels.firehose.send(T::wrap(stamped.clone()));
        }
        let _ = tx.send(stamped);
    }

    pub fn subscribe<T: Topic>(&self) -> Subscriber<T> {
        Subscriber {
            rx: T::sender(&self.channels).subscribe(),
            lagged: 0,
        }
    }

    /// Every message of every topic, for loggers and bridges.
    pub fn subscribe_all(&self) -> FirehoseSubscriber {
        FirehoseSubscriber {
            rx: self.channels.firehose.subscribe(),
            lagged: 0,
            shared_drops: self.firehose_drops.clone(),
        }
    }

    /// Messages all firehose subscribers together lost by lagging.
    pub fn firehose_drops(&self) -> u64 {
        self.firehose_drops.load(Ordering::Relaxed)
    }
}

/// Why a receive ended without a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecvEnd {
    /// Every publisher is gone: the bus was dropped.
    Closed,
}

/// A typed subscription that counts what it lost by lagging.
#[derive(Debug)]
pub struct Subscriber<T: Topic> {
    rx: broadcast::Receiver<Stamped<T>>,
    lagged: u64,
}

impl<T: Topic> Subscriber<T> {
    /// The next message; messages lost to lag are counted and skipped.
    pub async fn recv(&mut self) -> Result<Stamped<T>, RecvEnd> {
        loop {
            match self.rx.recv().await {
                Ok(m) => return Ok(m),
                Err(broadcast::error::RecvError::Lagged(n)) => self.lagged += n,
                Err(broadcast::error::RecvError::Closed) => return Err(RecvEnd::Closed),
            }
        }
    }

    /// The next message if one is waiting.
    pub fn try_recv(&mut self) -> Option<Stamped<T>> {
        loop {
            match self.rx.try_recv() {
                Ok(m) => return Some(m),
                Err(broadcast::error::TryRecvError::Lagged(n)) => self.lagged += n,
                Err(_) => return None,
            }
        }
    }

    /// Messages this subscriber lost because it fell behind.
    pub fn lagged(&self) -> u64 {
        self.lagged
    }
}

/// A subscription to every topic.
#[derive(Debug)]
pub struct FirehoseSubscriber {
    rx: broadcast::Receiver<AnyMessage>,
    lagged: u64,
    shared_drops: Arc<AtomicU64>,
}

impl FirehoseSubscriber {
    pub async fn recv(&mut self) -> Result<AnyMessage, RecvEnd> {
        loop {
            match self.rx.recv().await {
                Ok(m) => return Ok(m),
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    self.lagged += n;
                    self.shared_drops.fetch_add(n, Ordering::Relaxed);
                }
                Err(broadcast::error::RecvError::Closed) => return Err(RecvEnd::Closed),
            }
        }
    }

    pub fn try_recv(&mut self) -> Option<AnyMessage> {
        loop {
            match self.rx.try_recv() {
                Ok(m) => return Some(m),
                Err(broadcast::error::TryRecvError::Lagged(n)) => {
                    self.lagged += n;
                    self.shared_drops.fetch_add(n, Ordering::Relaxed);
                }
                Err(_) => return None,
            }
        }
    }

    /// Messages this subscriber lost because it fell behind.
    pub fn lagged(&self) -> u64 {
        self.lagged
    }
}

#[cfg(test)]
mod tests;
