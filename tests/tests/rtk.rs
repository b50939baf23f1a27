//! Outdoors end to end: the RTK relay against real NTRIP casters (RTKLIB's `str2str` as an NTRIP
//! 1.0 caster, pygnssutils' `gnssserver` as an NTRIP 2.0 caster) fed by the simulator's base
//! station, and missions uploaded to the simulated vehicle and to MAVSDK's MissionRawServer, and
//! the paper's outdoor mission flown by the simulator in gusty wind.
//!
//! Every socket is on 127.0.0.1. Our own listeners bind port 0; the casters are third-party
//! programs that need a port number, so the test asks the system for a free one first and waits
//! for the caster to accept connections before going on.

use std::net::SocketAddr;
use std::process::Stdio;
use std::sync::Arc;
use std::time::Duration;

use parcelgcs_actors::bus::{
    GlobalPosition, LinkEvent, LocalPosition, MissionEvent, RtkEvent, RtkStatus, VehicleState,
};
use parcelgcs_actors::mission::logic::Target;
use parcelgcs_actors::mission::plan::{Home, offset_ne_m, paper_outdoor_mission};
use parcelgcs_actors::mission::{MissionClient, follow, home_from_vehicle};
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sim_flies_the_paper_mission_in_gusts_with_corrections_relayed_and_lands_at_home() {
    use parcelgcs_sim::fixtures::box8;
    use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};
    use parcelgcs_sim::wind::WindConfig;

    let (addr_tx, addr_rx) = oneshot::channel();
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let mut sitl = SitlConfig::default();
    sitl.sim.environment.wind = WindConfig::paper_outdoor_day();
    let sim = tokio::spawn(async move {
        serve(
            &box8(),
            sitl,
            ServeOptions {
                speed: 4.0,
                ..ServeOptions::default()
            },
            move |a| {
                let _ = addr_tx.send(a);
            },
            async move {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    let sim_addr = addr_rx.await.unwrap();
    let (mut sup, handle, bus) = start_link(MavAddress::UdpOut(sim_addr));
    let mut links = bus.subscribe::<LinkEvent>();
    let mut states = bus.subscribe::<VehicleState>();
    let mut local = bus.subscribe::<LocalPosition>();
    let mut globals = bus.subscribe::<GlobalPosition>();
    let mut missions = bus.subscribe::<MissionEvent>();
    within(async { while !links.recv().await.unwrap().msg.up {} }).await;

    // Corrections from the simulated base go to the vehicle during the whole flight.
    let (base, _stop_base) = start_base().await;
    let mut rtk = RtkConfig::new(RtkSource::TcpClient {
        host: "127.0.0.1".into(),
        port: base.port(),
    });
    rtk.reconnect_initial_ms = 50;
    let relay = Arc::new(RtkRelay::new(rtk, Arc::new(handle.clone())));
    sup.spawn("rtk", Stage::Source, Restart::Backoff, false, move |ctx| {
        let r = relay.clone();
        async move { r.run(ctx).await }
    });
    let mut rtk_status = bus.subscribe::<RtkStatus>();

    // Home from the vehicle's own position.
    let home = within(home_from_vehicle(&bus)).await.unwrap();
    let (n, e) = offset_ne_m(&SITL_HOME, home.lat_deg, home.lon_deg);
    assert!(
        n.hypot(e) < 0.5,
        "the vehicle stands at the SITL home: {n} {e}"
    );
    let client = MissionClient::new(
        handle.clone(),
        bus.clone(),
        Target {
            system: 1,
            component: 1,
        },
    );
    within(client.upload(paper_outdoor_mission(&home)))
        .await
        .expect("the sim accepts the mission");
    let start_xy = within(local.recv()).await.unwrap().msg;
    let stop_follow = tokio_util::sync::CancellationToken::new();
    let follower = tokio::spawn(follow(bus.clone(), 1, 4, stop_follow.clone()));
    // The estimator needs a moment after boot before PX4 lets it arm: retry on each refusal.
    within(async {
        loop {
            match client.start().await {
                Ok(()) => return,
                Err(e) => {
                    let _ = local.recv().await;
                    eprintln!("start refused, retrying: {e}");
                }
            }
        }
    })
    .await;

    // The flight: wait for the far waypoint, then for the landing (disarm).
    let (mut farthest, mut farthest_bearing) = (0.0f64, 0.0f64);
    let flight = tokio::time::timeout(Duration::from_secs(240), async {
        let mut armed_seen = false;
        loop {
            tokio::select! {
                s = states.recv() => {
                    let s = s.unwrap().msg;
                    armed_seen |= s.armed;
                    if armed_seen && !s.armed {
                        return;
                    }
                }
                g = globals.recv() => {
                    let g = g.unwrap().msg;
                    let (n, e) = offset_ne_m(&home, g.lat_deg, g.lon_deg);
                    if n.hypot(e) > farthest {
                        farthest = n.hypot(e);
                        farthest_bearing = e.atan2(n).to_degrees();
                    }
                }
                m = missions.recv() => { let _ = m; }
            }
        }
    });
    flight
        .await
        .expect("the mission ends with a landing within 4 minutes");
    stop_follow.cancel();
    let reached = follower.await.unwrap_or_default();
    let end = within(local.recv()).await.unwrap().msg;
    let landing_error = f64::from(end.x_m - start_xy.x_m).hypot(f64::from(end.y_m - start_xy.y_m));
    eprintln!(
        "reached {reached:?}, farthest {farthest:.2} m at {farthest_bearing:.2} deg, landing \
         error {landing_error:.3} m"
    );
    // The simulator's navigator overshoots the far waypoint by a couple of metres in gusts
    // before it turns back (2.2 m measured); the leg itself is the paper's.
    assert!(
        (49.5..53.5).contains(&farthest),
        "the leg reached 50 m out: {farthest}"
    );
    assert!(
        (farthest_bearing - 16.0).abs() < 2.0,
        "along the 16 degree bearing: {farthest_bearing}"
    );
    assert!(
        reached.contains(&1) && reached.contains(&2),
        "both waypoints reached: {reached:?}"
    );
    assert!(
        landing_error < 0.5,
        "landed within 0.5 m of home: {landing_error}"
    );
    let s = within(async {
        loop {
            let s = rtk_status.recv().await.unwrap().msg;
            if s.relayed_frames > 0 {
                return s;
            }
        }
    })
    .await;
    assert!(
        s.mavlink_messages > s.relayed_frames,
        "MSM7 frames went out in fragments"
    );
    sup.shutdown(Duration::from_secs(2)).await;
    let _ = stop_tx.send(());
    let _ = sim.await;
}
