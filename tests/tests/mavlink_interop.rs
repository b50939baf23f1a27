//! The vehicle link against pymavlink: pymavlink plays PX4 (and QGroundControl for routing) on
//! 127.0.0.1, on ports the peers bind with port 0.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use parcelgcs_actors::bus::{CommandOutcome, Direction, LinkEvent, MavlinkFrame, TimesyncEstimate};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::logic::CommandRequest;
use parcelgcs_actors::vehicle::{VehicleHandle, VehicleLink};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{MavAddress, RouteConfig, VehicleConfig};
use parcelgcs_protocols::mav::common::MavCmd;
use parcelgcs_tests::{EVENT_TIMEOUT, Peer};

fn start_link(vehicle_port: u16, routes: Vec<RouteConfig>) -> (Supervisor, VehicleHandle, Bus) {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let addr: SocketAddr = ([127, 0, 0, 1], vehicle_port).into();
    let mut cfg = VehicleConfig::new(MavAddress::UdpOut(addr));
    cfg.command_timeout_ms = 300;
    let (link, handle) = VehicleLink::new(cfg, routes);
    let link = Arc::new(link);
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    (sup, handle, bus)
}

async fn peer_port(peer: &mut Peer) -> u16 {
    peer.next().await["port"].as_u64().unwrap() as u16
}

async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(EVENT_TIMEOUT, f)
        .await
        .expect("event did not come in time")
}

#[tokio::test]
async fn heartbeats_flow_both_ways_timesync_is_answered_and_a_command_is_retried_until_acked() {
    let mut px4 = Peer::start("fake_px4.py", &["vehicle", "60", "1"]);
    let port = peer_port(&mut px4).await;
    let (sup, handle, bus) = start_link(port, Vec::new());
    let mut links = bus.subscribe::<LinkEvent>();
    let mut sync = bus.subscribe::<TimesyncEstimate>();

    let hb = px4.wait_event("gcs_heartbeat").await;
    assert_eq!(hb["type"], 6, "we announce ourselves as MAV_TYPE_GCS");
    assert_eq!(hb["autopilot"], 8, "with MAV_AUTOPILOT_INVALID");
    let up = within(links.recv()).await.unwrap();
    assert!(up.msg.up, "pymavlink's PX4 heartbeat brings the link up");

    // pymavlink's TIMESYNC request came back with its own ts1 (the script checks equality).
    let answered = px4.wait_event("timesync_answered").await;
    assert!(answered["tc1"].as_i64().unwrap() > 0);
    // And our own exchange, answered by pymavlink, gives an estimate with a short round trip.
    let est = within(sync.recv()).await.unwrap();
    assert!(
        est.msg.rtt_ns < 10_000_000,
        "loopback round trip under 10 ms: {}",
        est.msg.rtt_ns
    );

    let outcome: CommandOutcome = handle
        .command(CommandRequest {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            params: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            requested_by: "test".into(),
        })
        .await
        .unwrap();
    assert_eq!(outcome.result, "accepted");
    assert_eq!(
        outcome.attempts, 2,
        "the first COMMAND_LONG was ignored, the retry ACKed"
    );
    assert_eq!(px4.wait_event("command_ignored").await["confirmation"], 0);
    assert_eq!(px4.wait_event("command_acked").await["confirmation"], 1);

    px4.finish().await;
    assert!(
        sup.shutdown(Duration::from_secs(2))
            .await
            .stragglers
            .is_empty()
    );
}

#[tokio::test]
async fn a_denied_or_unanswered_command_is_reported_to_the_caller() {
    // The peer ignores every command: the caller hears "timeout" after the retries.
    let mut px4 = Peer::start("fake_px4.py", &["vehicle", "60", "1000"]);
    let port = peer_port(&mut px4).await;
    let (sup, handle, _bus) = start_link(port, Vec::new());
    px4.wait_event("gcs_heartbeat").await;
    let outcome = handle
        .command(CommandRequest {
            command: MavCmd::MAV_CMD_NAV_LAND,
            params: [0.0; 7],
            requested_by: "test".into(),
        })
        .await
        .unwrap();
    assert_eq!((outcome.result.as_str(), outcome.attempts), ("timeout", 4));
    px4.finish().await;
    sup.shutdown(Duration::from_secs(2)).await;
}

#[tokio::test]
async fn a_gcs_route_shares_the_link_both_ways_and_its_deny_list_holds() {
    let mut px4 = Peer::start("fake_px4.py", &["vehicle", "60"]);
    let mut qgc = Peer::start("fake_px4.py", &["gcs", "60"]);
    let vport = peer_port(&mut px4).await;
    let qport = peer_port(&mut qgc).await;
    let route = RouteConfig {
        name: "qgc".into(),
        address: MavAddress::UdpOut(([127, 0, 0, 1], qport).into()),
        allow_msg_ids: Vec::new(),
        // PARAM_REQUEST_LIST (21) from this GCS must not reach the vehicle.
        deny_msg_ids: vec![21],
    };
    let (sup, _handle, bus) = start_link(vport, vec![route]);
    let mut frames = bus.subscribe::<MavlinkFrame>();

    // The vehicle's heartbeat reaches QGC through the daemon...
    qgc.wait_event("vehicle_heartbeat").await;
    // ...and QGC's heartbeat reaches the vehicle.
    assert_eq!(px4.wait_event("from_gcs").await["type"], "HEARTBEAT");

    // The GCS sends PARAM_REQUEST_LIST right after each heartbeat: after five of its heartbeats
    // went out to the vehicle, none of its PARAM_REQUEST_LISTs may have.
    let (mut heartbeats, mut param_requests) = (0, 0);
    while heartbeats < 5 {
        let f = within(frames.recv()).await.unwrap().msg;
        if f.direction == Direction::Out && f.system_id == 250 {
            match f.msg_id {
                0 => heartbeats += 1,
                21 => param_requests += 1,
                _ => {}
            }
        }
    }
    assert_eq!(
        param_requests, 0,
        "the route's deny list filters message 21"
    );

    px4.finish().await;
    qgc.finish().await;
    sup.shutdown(Duration::from_secs(2)).await;
}

/// A pty pair made by socat, standing in for a telemetry radio's USB serial port.
struct PtyPair {
    child: std::process::Child,
    a: String,
    b: String,
}

impl PtyPair {
    fn new(dir: &std::path::Path) -> Self {
        let (a, b) = (dir.join("pty-a"), dir.join("pty-b"));
        let child = std::process::Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", b.display()))
            .spawn()
            .expect("socat (tests/run-all.sh installs it)");
        // socat creates the links once both ptys exist: wait for that event.
        let t0 = std::time::Instant::now();
        while !(a.exists() && b.exists()) {
            assert!(t0.elapsed() < EVENT_TIMEOUT, "socat made no pty pair");
            std::thread::yield_now();
        }
        Self {
            child,
            a: a.display().to_string(),
            b: b.display().to_string(),
        }
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[tokio::test]
async fn the_link_runs_over_a_serial_port_too() {
    let dir = tempfile::tempdir().unwrap();
    let pty = PtyPair::new(dir.path());
    let mut px4 = Peer::start("fake_px4.py", &["vehicle", "60", "0", &pty.a]);
    px4.next().await;
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cfg = VehicleConfig::new(MavAddress::Serial {
        path: pty.b.clone(),
        baud: 57600,
    });
    let (link, handle) = VehicleLink::new(cfg, Vec::new());
    let link = Arc::new(link);
    let mut links = bus.subscribe::<LinkEvent>();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    assert!(
        within(links.recv()).await.unwrap().msg.up,
        "heartbeat over the pty"
    );
    px4.wait_event("gcs_heartbeat").await;
    let outcome = handle
        .command(CommandRequest {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            params: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            requested_by: "test".into(),
        })
        .await
        .unwrap();
    assert_eq!((outcome.result.as_str(), outcome.attempts), ("accepted", 1));
    px4.finish().await;
    sup.shutdown(Duration::from_secs(2)).await;
}
