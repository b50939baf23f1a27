//! The RTK relay against real NTRIP casters (RTKLIB's `str2str` as an NTRIP 1.0 caster,
//! pygnssutils' `gnssserver` as an NTRIP 2.0 caster) fed by the simulator's base station, and the
//! paper's mission uploaded to MAVSDK's MissionRawServer (a third-party autopilot stand-in; the
//! mavsdk wheel's in-process C library, no mavsdk_server process). The outdoor flight itself, on
//! GNSS with the relayed corrections, and the serial source are in `outdoor.rs`.
//!
//! Every socket is on 127.0.0.1. Our own listeners bind port 0; the casters are third-party
//! programs that need a port number, so the test asks the system for a free one first and waits
//! for the caster to accept connections before going on.

use std::net::SocketAddr;
use std::process::Stdio;
use std::sync::Arc;
use std::time::Duration;

use parcelgcs_actors::bus::{LinkEvent, RtkEvent, RtkStatus};
use parcelgcs_actors::mission::MissionClient;
use parcelgcs_actors::mission::logic::Target;
use parcelgcs_actors::mission::plan::{Home, paper_outdoor_mission};
use parcelgcs_actors::rtk::{RtcmSink, RtkRelay};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::{VehicleHandle, VehicleLink};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{MavAddress, RtkConfig, RtkSource, VehicleConfig};
use parcelgcs_protocols::mav::common::MavMessage;
use parcelgcs_protocols::rtcm::Framer;
use parcelgcs_protocols::rtcm::gps_rtcm::Reassembler;
use parcelgcs_sim::sitl::rtk_base::{BaseConfig, serve_tcp};
use parcelgcs_tests::{EVENT_TIMEOUT, Peer, root};
use tokio::process::{Child, Command};
use tokio::sync::{mpsc, oneshot};

async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(EVENT_TIMEOUT, f)
        .await
        .expect("event did not come in time")
}

/// A port the system says is free now (for third-party casters that cannot bind port 0).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Waits until something accepts TCP connections on `port`.
async fn wait_listening(port: u16) {
    within(async {
        loop {
            if tokio::net::TcpStream::connect(("127.0.0.1", port))
                .await
                .is_ok()
            {
                return;
            }
            // Polling the caster's port: the only event a third-party program offers.
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
}

/// The simulated base station on a port-0 TCP server, 5 epochs a second.
async fn start_base() -> (SocketAddr, oneshot::Sender<()>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (tx, rx) = oneshot::channel::<()>();
    tokio::spawn(serve_tcp(
        listener,
        BaseConfig::default(),
        Duration::from_millis(200),
        async move {
            let _ = rx.await;
        },
    ));
    (addr, tx)
}

struct ChannelSink(mpsc::Sender<MavMessage>);

impl RtcmSink for ChannelSink {
    fn send(&self, msg: MavMessage) -> bool {
        self.0.try_send(msg).is_ok()
    }
}

struct Relay {
    sup: Supervisor,
    bus: Bus,
    out: mpsc::Receiver<MavMessage>,
}

fn start_relay(cfg: RtkConfig) -> Relay {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let (tx, out) = mpsc::channel(4096);
    let relay = Arc::new(RtkRelay::new(cfg, Arc::new(ChannelSink(tx))));
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    sup.spawn("rtk", Stage::Source, Restart::Backoff, false, move |ctx| {
        let r = relay.clone();
        async move { r.run(ctx).await }
    });
    Relay { sup, bus, out }
}

fn ntrip_cfg(port: u16, mount: &str, password: &str, version: u8) -> RtkConfig {
    let mut cfg = RtkConfig::new(RtkSource::Ntrip {
        host: "127.0.0.1".into(),
        port,
        mountpoint: mount.into(),
    });
    cfg.ntrip_version = version;
    cfg.user = Some("rover".into());
    cfg.password = Some(password.into());
    cfg.reconnect_initial_ms = 50;
    cfg.reconnect_max_ms = 400;
    cfg
}

async fn event(rx: &mut parcelgcs_actors::bus::Subscriber<RtkEvent>, kind: &str) -> RtkEvent {
    within(async {
        loop {
            let e = rx.recv().await.unwrap().msg;
            if e.kind == kind {
                return e;
            }
        }
    })
    .await
}

/// Reassembles GPS_RTCM_DATA by PX4's rules and reframes the bytes, until `n` good frames came;
/// returns their message numbers.
async fn frames(out: &mut mpsc::Receiver<MavMessage>, n: usize) -> Vec<u16> {
    let mut reassembler = Reassembler::new();
    let mut framer = Framer::new();
    let mut numbers = Vec::new();
    let start = std::time::Instant::now();
    within(async {
        while numbers.len() < n {
            let Some(MavMessage::GPS_RTCM_DATA(m)) = out.recv().await else {
                panic!("the relay sends only GPS_RTCM_DATA");
            };
            let now = start.elapsed();
            if let Some(data) = reassembler
                .push(&m, now)
                .expect("PX4 accepts every message")
            {
                framer.push(data);
            }
            while let Some(f) = framer.next_frame() {
                numbers.push(f.message_number().unwrap_or(0));
            }
        }
    })
    .await;
    assert_eq!(framer.stats().crc_failures, 0, "every relayed frame checks");
    numbers
}

/// Wrong mountpoint and wrong password are refusals; the right ones stream the base's frames
/// through PX4's reassembly intact; a caster restart is a disconnection and a reconnection.
async fn caster_scenario(spawn: impl Fn() -> Child, port: u16, mount: &str, version: u8) {
    let mut caster = spawn();
    wait_listening(port).await;

    let r = start_relay(ntrip_cfg(port, "NOPE", "secret", version));
    let mut ev = r.bus.subscribe::<RtkEvent>();
    let e = event(&mut ev, "refused").await;
    assert!(e.detail.contains("wrong mountpoint"), "{}", e.detail);
    r.sup.shutdown(Duration::from_secs(2)).await;

    let mut r = start_relay(ntrip_cfg(port, mount, "wrong", version));
    let mut ev = r.bus.subscribe::<RtkEvent>();
    let e = event(&mut ev, "refused").await;
    assert!(e.detail.contains("bad credentials"), "{}", e.detail);
    assert!(
        r.out.try_recv().is_err(),
        "nothing is relayed from a refused caster"
    );
    r.sup.shutdown(Duration::from_secs(2)).await;

    let mut r = start_relay(ntrip_cfg(port, mount, "secret", version));
    let mut ev = r.bus.subscribe::<RtkEvent>();
    let mut status = r.bus.subscribe::<RtkStatus>();
    event(&mut ev, "connected").await;
    let got = frames(&mut r.out, 10).await;
    for n in [1005, 1077, 1087, 1097, 1127] {
        assert!(got.contains(&n), "message {n} came through: {got:?}");
    }

    // The caster goes away and comes back on the same port.
    caster.kill().await.unwrap();
    let _ = caster.wait().await;
    event(&mut ev, "disconnected").await;
    let _caster = spawn();
    event(&mut ev, "connected").await;
    // Frames in flight when the caster died may be cut; count only complete ones after.
    let again = frames(&mut r.out, 10).await;
    assert!(again.contains(&1077), "corrections flow again: {again:?}");
    let s = within(async {
        loop {
            let s = status.recv().await.unwrap().msg;
            if s.reconnects >= 1 && s.connected {
                return s;
            }
        }
    })
    .await;
    let msm7 = s.per_type.iter().find(|t| t.number == 1077).unwrap();
    assert_eq!(msm7.name, "GPS MSM7");
    assert!(msm7.messages >= 2 && msm7.bytes > 180 * msm7.messages);
    r.sup.shutdown(Duration::from_secs(2)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn str2str_as_an_ntrip_1_caster_refuses_wrong_mountpoint_and_password_and_survives_a_restart()
{
    let (base, _stop) = start_base().await;
    let port = free_port();
    let spawn = move || {
        Command::new("str2str")
            .arg("-in")
            .arg(format!("tcpcli://127.0.0.1:{}", base.port()))
            .arg("-out")
            .arg(format!("ntripc://rover:secret@:{port}/PARCEL"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .kill_on_drop(true)
            .spawn()
            .expect("str2str (Debian package rtklib) runs")
    };
    caster_scenario(spawn, port, "PARCEL", 1).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gnssserver_as_an_ntrip_2_caster_refuses_wrong_mountpoint_and_password_and_survives_a_restart()
 {
    let (base, _stop) = start_base().await;
    let port = free_port();
    let exe = root().join(".venv/bin/gnssserver");
    let spawn = move || {
        Command::new(&exe)
            .args(["--socket", &format!("127.0.0.1:{}", base.port())])
            .args(["--outport", &port.to_string(), "--hostip", "127.0.0.1"])
            .args(["--ntripmode", "1", "--ntripversion", "2.0"])
            .args(["--ntripuser", "rover", "--ntrippassword", "secret"])
            .args(["--format", "2", "--verbosity", "0"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .kill_on_drop(true)
            .spawn()
            .expect("gnssserver from the venv runs")
    };
    caster_scenario(spawn, port, "pygnssutils", 2).await;
}

fn start_link(address: MavAddress) -> (Supervisor, VehicleHandle, Bus) {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut cfg = VehicleConfig::new(address);
    cfg.command_timeout_ms = 500;
    let (link, handle) = VehicleLink::new(cfg, Vec::new());
    let link = Arc::new(link);
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    (sup, handle, bus)
}

/// PX4 SITL's default home, where the simulated vehicle stands.
const SITL_HOME: Home = Home {
    lat_deg: 47.397742,
    lon_deg: 8.545594,
    alt_msl_m: 488.0,
};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavsdk_mission_raw_server_accepts_the_paper_mission_and_a_clear() {
    let (sup, handle, bus) = start_link(MavAddress::UdpIn("127.0.0.1:0".parse().unwrap()));
    let port = within(handle.local_addr()).await.unwrap().port();
    let mut links = bus.subscribe::<LinkEvent>();
    let mut peer = Peer::start("mission_raw_server.py", &[&port.to_string()]);
    peer.wait_event("ready").await;
    within(async { while !links.recv().await.unwrap().msg.up {} }).await;

    let client = MissionClient::new(
        handle.clone(),
        bus.clone(),
        Target {
            system: 1,
            component: 1,
        },
    );
    let items = paper_outdoor_mission(&SITL_HOME);
    within(client.upload(items.clone()))
        .await
        .expect("MAVSDK acknowledges the upload");
    let got = peer.wait_event("incoming_mission").await;
    assert_eq!(got["result"], "SUCCESS");
    let list = got["items"].as_array().unwrap();
    assert_eq!(list.len(), 4);
    for (ours, theirs) in items.iter().zip(list) {
        assert_eq!(theirs["command"], ours.command as u32);
        assert_eq!(theirs["frame"], ours.frame as u32);
        assert_eq!(theirs["x"], ours.x);
        assert_eq!(theirs["y"], ours.y);
        assert_eq!(theirs["z"].as_f64().unwrap() as f32, ours.z);
    }
    within(client.clear())
        .await
        .expect("MAVSDK acknowledges the clear");
    peer.wait_event("clear_all").await;
    peer.finish().await;
    sup.shutdown(Duration::from_secs(2)).await;
}
