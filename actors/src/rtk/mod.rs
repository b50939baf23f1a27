//! The RTK correction relay actor: RTCM3 from a base station (serial, TCP client or server,
//! NTRIP caster, file replay) to the vehicle as GPS_RTCM_DATA, with its telemetry.
//!
//! One `select!` loop over cancellation, the source (or the attempt to open it, or the wait
//! before the next attempt), the vehicle's GPS_RAW_INT, the staleness deadline, the GGA timer and
//! a 1 Hz telemetry tick. Every decision is in [`logic::RelayLogic`]; [`source`] does the I/O.
//!
//! What it publishes: [`RtkStatus`] once a second (bytes, frames and bytes per message type, CRC
//! failures, age of the last correction, the vehicle's fix type) and [`RtkEvent`]s: connected,
//! disconnected, refused (wrong mountpoint or credentials: retried at the longest backoff),
//! corrections stopped and resumed, fix changed.
//!
//! The source reconnects by itself with the configured backoff; `run` returns only when
//! cancelled, or with an error when a `tcpin:` port cannot be bound (then the supervisor's
//! restart policy applies).
//!
//! GPS_RTCM_DATA takes the vehicle link's priority lane (`send_priority`), ahead of the bulk
//! traffic in its mailbox (issue 8): on a UDP link it is written from this task, on a telemetry
//! radio (serial) it is queued in front of the mailbox. Known limit: a full priority queue (the
//! link down for long) loses the message (counted as a send failure) rather than delaying the
//! relay.

pub mod logic;
pub mod source;

use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use parcelgcs_config::{RtkConfig, RtkSource};
use parcelgcs_protocols::mav::common::MavMessage;
use parcelgcs_protocols::ntrip::{GgaFix, GgaQuality, gga_sentence};
use tokio::net::TcpListener;
use tokio::sync::watch;
use tracing::{info, warn};

use crate::bus::{Bus, GpsRaw, RtkEvent};
use crate::supervisor::{ActorCtx, ActorResult};
use crate::vehicle::VehicleHandle;
use logic::{ReconnectBackoff, RelayLogic, RelayParams};
use source::{Source, SourceError};

/// Where relayed messages go: the vehicle link, or (in tests and benches) any sink.
pub trait RtcmSink: Send + Sync + 'static {
    /// Hands one GPS_RTCM_DATA to the link; false when it was refused (a full queue).
    fn send(&self, msg: MavMessage) -> bool;
}

impl RtcmSink for VehicleHandle {
    fn send(&self, msg: MavMessage) -> bool {
        VehicleHandle::send_priority(self, msg).is_ok()
    }
}

/// The actor. Keep it in an `Arc` and call [`RtkRelay::run`] from the supervisor.
pub struct RtkRelay {
    cfg: RtkConfig,
    sink: Arc<dyn RtcmSink>,
    local_addr: watch::Sender<Option<SocketAddr>>,
}

impl std::fmt::Debug for RtkRelay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RtkRelay")
            .field("source", &self.cfg.source.to_string())
            .finish()
    }
}

type Opening = Pin<Box<dyn Future<Output = Result<Source, SourceError>> + Send>>;

async fn opening(f: &mut Option<Opening>) -> Result<Source, SourceError> {
    match f {
        Some(f) => f.await,
        None => std::future::pending().await,
    }
}

async fn reading(s: &mut Option<Source>, out: &mut Vec<u8>) -> Result<(), SourceError> {
    match s {
        Some(s) => s.read(out).await,
        None => std::future::pending().await,
    }
}

async fn until(at: Option<tokio::time::Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

fn event(bus: &Bus, kind: &str, detail: String) {
    bus.publish(RtkEvent {
        kind: kind.into(),
        detail,
        last_correction_age_ms: None,
        vehicle_fix_type: None,
    });
}

/// The GGA sentence of the vehicle's GPS_RAW_INT, for the caster; None without a position.
pub fn gga_of(gps: &GpsRaw) -> Option<String> {
    if gps.fix_type < 2 {
        return None;
    }
    // PX4 stamps GPS_RAW_INT with UNIX time in µs once the receiver knows it; before that (or in
    // a simulator) the host's clock stands in.
    let unix_us = if gps.time_usec > 1_000_000_000_000_000 {
        gps.time_usec
    } else {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0)
    };
    let fix = GgaFix {
        utc_seconds_of_day: (unix_us % 86_400_000_000) as f64 / 1e6,
        lat_deg: gps.lat_deg,
        lon_deg: gps.lon_deg,
        quality: GgaQuality::from_mavlink_fix_type(gps.fix_type),
        satellites: gps.satellites_visible.unwrap_or(0),
        // GPS_RAW_INT's eph is the HDOP (scaled by 100 on the wire); 1.0 when unknown.
        hdop: f64::from(gps.eph_m.unwrap_or(1.0)).clamp(0.0, 99.9),
        altitude_msl_m: f64::from(gps.alt_msl_m),
        geoid_separation_m: 0.0,
    };
    gga_sentence(&fix).ok()
}

impl RtkRelay {
    pub fn new(cfg: RtkConfig, sink: Arc<dyn RtcmSink>) -> Self {
        let (local_addr, _) = watch::channel(None);
        Self {
            cfg,
            sink,
            local_addr,
        }
    }

    /// The bound address of a `tcpin:` source (port 0 in tests), once bound.
    pub async fn local_addr(&self) -> Option<SocketAddr> {
        let mut rx = self.local_addr.subscribe();
        rx.wait_for(|a| a.is_some()).await.ok().and_then(|a| *a)
    }

    /// One run, until cancelled.
    pub async fn run(&self, ctx: ActorCtx) -> ActorResult {
        let bus = ctx.bus.clone();
        let clock = *bus.clock();
        let cfg = self.cfg.clone();
        let source_name = cfg.source.to_string();
        let listener = match &cfg.source {
            RtkSource::TcpServer(addr) => {
                let l = TcpListener::bind(addr)
                    .await
                    .map_err(|e| format!("rtk listen on {addr}: {e}"))?;
                self.local_addr.send_replace(l.local_addr().ok());
                Some(Arc::new(l))
            }
            _ => None,
        };
        let mut logic = RelayLogic::new(RelayParams {
            allow: cfg.allow_message_types.clone(),
            stale_after_ns: cfg.stale_after_ms.saturating_mul(1_000_000),
        });
        let mut backoff = ReconnectBackoff::new(cfg.reconnect_initial_ms, cfg.reconnect_max_ms);
        let mut gps = bus.subscribe::<GpsRaw>();
        let mut last_gps: Option<GpsRaw> = None;
        let mut source: Option<Source> = None;
        let mut connecting: Option<Opening> = None;
        let mut retry_at: Option<tokio::time::Instant> = Some(tokio::time::Instant::now());
        let mut reconnects = 0u32;
        let mut gga_sent = 0u64;
        let mut stats_tick = tokio::time::interval(Duration::from_secs(1));
        let gga_period = Duration::from_secs(u64::from(cfg.gga_interval_s.max(1)));
        let mut gga_tick = tokio::time::interval(gga_period);
        let send_gga = cfg.gga_interval_s > 0 && matches!(cfg.source, RtkSource::Ntrip { .. });
        let mut bytes = Vec::with_capacity(16 * 1024);
        let mut out = Vec::with_capacity(64);
        info!(source = %source_name, "rtk relay starting");

        loop {
            let stale_at = logic.next_deadline().map(|t| clock.instant_of(t));
            tokio::select! {
                _ = ctx.cancel.cancelled() => {
                    info!("rtk relay stopping");
                    return Ok(());
                }
                _ = until(retry_at), if connecting.is_none() && source.is_none() => {
                    retry_at = None;
                    let gga = if send_gga { last_gps.as_ref().and_then(gga_of) } else { None };
                    let (cfg, listener) = (cfg.clone(), listener.clone());
                    connecting = Some(Box::pin(async move { source::open(&cfg, listener, gga).await }));
                }
                opened = opening(&mut connecting) => {
                    connecting = None;
                    match opened {
                        Ok(s) => {
                            backoff.reset();
                            info!(source = %source_name, peer = %s.peer, "rtk source connected");
                            event(&bus, "connected", format!("{source_name} ({})", s.peer));
                            source = Some(s);
                            gga_tick.reset();
                        }
                        Err(e) => {
                            let (kind, wait) = if e.is_refusal() {
                                ("refused", backoff.max_wait_ms())
                            } else {
                                ("disconnected", backoff.next_wait_ms())
                            };
                            warn!(source = %source_name, error = %e, wait_ms = wait, "rtk source failed");
                            event(&bus, kind, format!("{e}; retrying in {wait} ms"));
                            reconnects += 1;
                            retry_at = Some(tokio::time::Instant::now() + Duration::from_millis(wait));
                        }
                    }
                }
                r = reading(&mut source, &mut bytes) => {
                    match r {
                        Ok(()) => {
                            let now = clock.now();
                            out.clear();
                            let resumed = logic.on_bytes(&bytes, now, &mut out);
                            bytes.clear();
                            let mut refused = 0;
                            for m in out.drain(..) {
                                if !self.sink.send(MavMessage::GPS_RTCM_DATA(m)) {
                                    refused += 1;
                                }
                            }
                            logic.on_send_failures(refused);
                            if let Some(e) = resumed {
                                info!(detail = %e.detail, "rtk corrections resumed");
                                bus.publish(e);
                            }
                        }
                        Err(e) => {
                            bytes.clear();
                            logic.on_source_reset();
                            source = None;
                            let wait = backoff.next_wait_ms();
                            warn!(source = %source_name, error = %e, wait_ms = wait, "rtk source lost");
                            event(&bus, "disconnected", format!("{e}; retrying in {wait} ms"));
                            reconnects += 1;
                            retry_at = Some(tokio::time::Instant::now() + Duration::from_millis(wait));
                        }
                    }
                }
                g = gps.recv() => {
                    if let Ok(g) = g {
                        if let Some(e) = logic.on_fix_type(g.msg.fix_type) {
                            info!(detail = %e.detail, "vehicle gps fix changed");
                            bus.publish(e);
                        }
                        last_gps = Some(g.msg);
                    }
                }
                _ = until(stale_at) => {
                    if let Some(e) = logic.tick(clock.now()) {
                        warn!(detail = %e.detail, "rtk corrections stopped");
                        bus.publish(e);
                    }
                }
                _ = gga_tick.tick(), if send_gga && source.is_some() => {
                    if let (Some(s), Some(line)) = (source.as_mut(), last_gps.as_ref().and_then(gga_of))
                    {
                        match s.send_gga(&line).await {
                            Ok(true) => gga_sent += 1,
                            Ok(false) => {}
                            Err(e) => warn!(error = %e, "gga upstream failed"),
                        }
                    }
                }
                _ = stats_tick.tick() => {
                    let mut status = logic.status(clock.now());
                    status.source = source_name.clone();
                    status.connected = source.is_some();
                    status.reconnects = reconnects;
                    status.gga_sent = gga_sent;
                    bus.publish(status);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
