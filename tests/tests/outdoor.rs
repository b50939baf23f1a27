//! Outdoors end to end, the paper's §IV.B: the simulator's RTK base → TCP → the daemon's RTK
//! relay → GPS_RTCM_DATA over the vehicle link → the SITL vehicle's GPS module (PX4-rule
//! reassembly, RTK float then fixed) → its estimator on GNSS alone (no motion capture). The
//! daemon uploads the paper's mission (take-off, 50 m at 16° at 5 m, back, land at home) from
//! the vehicle's own position and starts it; the wind gusts to 9 km/h. The daemon's MCAP logger
//! records the flight and `analyze`'s outdoor method measures it afterwards.
//!
//! Time: the SITL vehicle runs at [`SPEED`] times real time; the base's 1 Hz epochs are scaled
//! by the same factor so the vehicle sees corrections at 1 Hz of its own time. The random draws
//! of the simulation are seeded; what varies from run to run is only where the UDP and TCP
//! messages fall between the pacer's steps.
//!
//! Also here: the relay reading RTCM from a serial port (a u-blox base on a UART), over a socat
//! pty pair.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::Stdio;
use std::sync::Arc;
use std::time::Duration;

use parcelgcs_actors::analyze::outdoor::{OutdoorMission, analyze_outdoor, read};
use parcelgcs_actors::bus::{GpsRaw, LinkEvent, RtkEvent, RtkStatus, VehicleState};
use parcelgcs_actors::mission::logic::Target;
use parcelgcs_actors::mission::plan::{offset_ne_m, paper_outdoor_mission};
use parcelgcs_actors::mission::{MissionClient, follow, home_from_vehicle};
use parcelgcs_actors::rtk::{RtcmSink, RtkRelay};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::{Bus, BusCapacity, Clock, mcap_log};
use parcelgcs_config::sections::McapConfig;
use parcelgcs_config::{MavAddress, RtkConfig, RtkSource, VehicleConfig};
use parcelgcs_protocols::mav::common::MavMessage;
use parcelgcs_protocols::rtcm::Framer;
use parcelgcs_protocols::rtcm::gps_rtcm::Reassembler;
use parcelgcs_sim::gps::{FixType, GpsConfig};
use parcelgcs_sim::sitl::gps::RtcmCounters;
use parcelgcs_sim::sitl::rtk_base::{BaseConfig, emit, serve_tcp};
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, SitlError, SitlVehicle, serve_observed};
use parcelgcs_tests::{EVENT_TIMEOUT, free_tcp_port};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;

/// Simulated seconds per wall second.
const SPEED: f64 = 4.0;

async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(EVENT_TIMEOUT, f)
        .await
        .expect("event did not come in time")
}

/// The SITL vehicle of `sitl` (a box8) served at `SPEED` on 127.0.0.1, `observe` called after
/// each pacer step: its task, its address, and the sender that stops it.
async fn start_sim(
    sitl: SitlConfig,
    observe: impl FnMut(&SitlVehicle) + Send + 'static,
) -> (
    JoinHandle<Result<(), SitlError>>,
    SocketAddr,
    oneshot::Sender<()>,
) {
    let (addr_tx, addr_rx) = oneshot::channel();
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let sim = tokio::spawn(async move {
        serve_observed(
            &parcelgcs_sim::fixtures::box8(),
            sitl,
            ServeOptions {
                speed: SPEED,
                ..ServeOptions::default()
            },
            move |a| {
                let _ = addr_tx.send(a);
            },
            observe,
            async move {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    (sim, addr_rx.await.unwrap(), stop_tx)
}

/// The simulated RTK base (1005 + four MSM7 per epoch, once a second of simulated time) as a
/// TCP server on 127.0.0.1: its address and the sender that stops it.
async fn start_base() -> (SocketAddr, oneshot::Sender<()>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = listener.local_addr().unwrap();
    let (base_stop_tx, base_stop_rx) = oneshot::channel::<()>();
    tokio::spawn(serve_tcp(
        listener,
        BaseConfig::default(),
        Duration::from_secs_f64(1.0 / SPEED),
        async move {
            let _ = base_stop_rx.await;
        },
    ));
    (base, base_stop_tx)
}

/// What the test watches of the simulated vehicle after each pacer step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Seen {
    truth: [f64; 3],
    armed: bool,
    fix: Option<FixType>,
    rtcm: RtcmCounters,
    gnss_resets: u64,
    estimate_error_m: f64,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sim_flies_the_paper_mission_on_rtk_fixed_from_relayed_corrections_in_gusts_and_lands_within_half_a_metre_of_home()
 {
    use parcelgcs_sim::wind::WindConfig;

    // The vehicle: GNSS and compass, no motion capture, the paper's outdoor day.
    let mut sitl = SitlConfig {
        gps: Some(GpsConfig::default()),
        ..SitlConfig::default()
    };
    sitl.sim.mocap = None;
    sitl.sim.environment.wind = WindConfig::paper_outdoor_day();
    let (seen_tx, mut seen) = watch::channel(None::<Seen>);
    let (sim, sim_addr, stop_tx) = start_sim(sitl, move |v| {
        let t = v.sim().truth().position_ned_m;
        let e = v.sim().estimate().position_ned_m;
        let gps = v.gps();
        seen_tx.send_replace(Some(Seen {
            truth: [t.x, t.y, t.z],
            armed: v.sim().status().armed,
            fix: gps.and_then(|g| g.last_fix()).map(|f| f.fix_type),
            rtcm: gps.map(|g| g.counters()).unwrap_or_default(),
            gnss_resets: v.sim().vehicle().estimator().counters().gnss_resets,
            estimate_error_m: (e - t).norm(),
        }));
    })
    .await;

    // The base: 1005 + four MSM7 per epoch, once a second of simulated time.
    let (base, base_stop_tx) = start_base().await;

    // The daemon: vehicle link, RTK relay, MCAP logger, mission client.
    let logs = tempfile::tempdir().unwrap();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let mcap_cfg = McapConfig {
        dir: logs.path().to_path_buf(),
        ..McapConfig::default()
    };
    sup.spawn("mcap", Stage::Logger, Restart::Never, false, move |ctx| {
        mcap_log::run(ctx, mcap_cfg.clone(), "parcel".into())
    });
    let mut vcfg = VehicleConfig::new(MavAddress::UdpOut(sim_addr));
    vcfg.command_timeout_ms = 500;
    let (link, handle) = VehicleLink::new(vcfg, Vec::new());
    let link = Arc::new(link);
    let mut links = bus.subscribe::<LinkEvent>();
    let mut states = bus.subscribe::<VehicleState>();
    let mut rtk_status = bus.subscribe::<RtkStatus>();
    let mut rtk_events = bus.subscribe::<RtkEvent>();
    let mut gps_raw = bus.subscribe::<GpsRaw>();
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    within(async { while !links.recv().await.unwrap().msg.up {} }).await;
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

    // The relay's telemetry shows the vehicle's fix going to RTK fixed (GPS_RAW_INT 6).
    within(async {
        loop {
            let e = rtk_events.recv().await.unwrap().msg;
            if e.kind == "fix_changed" && e.vehicle_fix_type == Some(6) {
                return;
            }
        }
    })
    .await;
    let s = within(async {
        loop {
            let s = rtk_status.recv().await.unwrap().msg;
            if s.vehicle_fix_type == Some(6) {
                return s;
            }
        }
    })
    .await;
    assert_eq!(s.vehicle_fix, "rtk_fixed");
    assert!(s.connected && s.relayed_frames >= 10, "{s:?}");
    assert!(
        s.mavlink_messages > s.relayed_frames,
        "MSM7 went in fragments"
    );
    // The vehicle link decodes GPS_RAW_INT onto the bus in SI units.
    let g = within(async {
        loop {
            let g = gps_raw.recv().await.unwrap().msg;
            if g.fix_type == 6 {
                return g;
            }
        }
    })
    .await;
    assert!((g.lat_deg - 47.397742).abs() < 1e-5 && (g.lon_deg - 8.545594).abs() < 1e-5);
    assert!((g.alt_msl_m - 488.0).abs() < 1.0, "{g:?}");
    // The estimator took the jump from the 3D solution to the fixed one.
    within(seen.wait_for(|s| s.is_some_and(|s| s.gnss_resets >= 1)))
        .await
        .unwrap();

    // Home from the vehicle, the paper's mission, start.
    let home = within(home_from_vehicle(&bus)).await.unwrap();
    let start_truth = seen.borrow().unwrap().truth;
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
    let stop_follow = tokio_util::sync::CancellationToken::new();
    let follower = tokio::spawn(follow(bus.clone(), 1, 4, stop_follow.clone()));
    within(client.start()).await.expect("armed in AUTO.MISSION");

    // The flight, to the landing (disarm); corrections flow all along.
    let (mut worst_estimate, mut fixed_throughout) = (0.0f64, true);
    let mut farthest = 0.0f64;
    tokio::time::timeout(Duration::from_secs(120), async {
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
                r = seen.changed() => {
                    r.unwrap();
                    if let Some(s) = *seen.borrow()
                        && s.armed
                    {
                        worst_estimate = worst_estimate.max(s.estimate_error_m);
                        fixed_throughout &= s.fix == Some(FixType::RtkFixed);
                        let d = (s.truth[0] - start_truth[0]).hypot(s.truth[1] - start_truth[1]);
                        farthest = farthest.max(d);
                    }
                }
            }
        }
    })
    .await
    .expect("the mission ends with a landing within 2 minutes of wall time");
    stop_follow.cancel();
    let reached = follower.await.unwrap_or_default();
    let end = seen.borrow().unwrap();
    let landing_error = (end.truth[0] - start_truth[0]).hypot(end.truth[1] - start_truth[1]);
    let g = within(gps_raw.recv()).await.unwrap().msg;
    let (gn, ge) = offset_ne_m(&home, g.lat_deg, g.lon_deg);
    eprintln!(
        "outdoor e2e: reached {reached:?}, farthest {farthest:.2} m, landing error {landing_error:.3} m \
         (truth), {:.3} m (GPS_RAW_INT), estimate error worst {worst_estimate:.3} m, rtcm {:?}",
        gn.hypot(ge),
        end.rtcm
    );
    assert!(
        reached.contains(&1) && reached.contains(&2),
        "both waypoints: {reached:?}"
    );
    assert!(farthest > 49.5, "the leg went 50 m out: {farthest}");
    assert!(fixed_throughout, "RTK fixed through the flight");
    assert!(
        landing_error < 0.5,
        "landed {landing_error} m from home (truth)"
    );
    assert!(gn.hypot(ge) < 0.5, "and by the receiver: {gn} {ge}");
    assert!(worst_estimate < 0.3, "GNSS-only estimate: {worst_estimate}");
    assert!(end.rtcm.frames > 20, "{:?}", end.rtcm);
    assert_eq!((end.rtcm.rejected, end.rtcm.crc_failures), (0, 0));

    // The log, analysed as `parcelgcs analyze` does.
    sup.shutdown(Duration::from_secs(5)).await;
    let _ = stop_tx.send(());
    let _ = base_stop_tx.send(());
    let _ = sim.await;
    let files: Vec<PathBuf> = std::fs::read_dir(logs.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    let mut flights = Vec::new();
    for f in &files {
        flights.extend(read(f, None).unwrap());
    }
    assert_eq!(flights.len(), 1, "one mission flight in {files:?}");
    // To look at the flight with `parcelgcs analyze` (Fig. 14), keep the log somewhere.
    if let Some(dir) = std::env::var_os("PARCELGCS_OUTDOOR_LOG_DIR") {
        for f in &files {
            let to = std::path::Path::new(&dir).join(f.file_name().unwrap());
            std::fs::copy(f, &to).unwrap();
            eprintln!("flight log kept: {}", to.display());
        }
    }
    let report = analyze_outdoor(&flights, &OutdoorMission::default()).unwrap();
    eprint!("{}", report.table());
    let r = &report.flights[0];
    assert!(r.landing_error_m < 0.5, "{r:?}");
    for leg in &r.legs {
        assert!(leg.samples > 20, "{leg:?}");
        assert!(leg.cross_track_max_m < 1.0, "{leg:?}");
    }
    assert!((r.farthest_m - 50.0).abs() < 4.0, "{r:?}");
}

struct ChannelSink(mpsc::Sender<MavMessage>);

impl RtcmSink for ChannelSink {
    fn send(&self, msg: MavMessage) -> bool {
        self.0.try_send(msg).is_ok()
    }
}

/// `socat` linking two ptys; returns the child and the two device paths, read from its log.
async fn pty_pair() -> (tokio::process::Child, String, String) {
    let mut child = tokio::process::Command::new("socat")
        .args(["-d", "-d", "pty,raw,echo=0", "pty,raw,echo=0"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("socat (Debian package socat) runs");
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut ptys = Vec::new();
    within(async {
        while ptys.len() < 2 {
            let line = lines
                .next_line()
                .await
                .unwrap()
                .expect("socat reports its ptys");
            if let Some(at) = line.find("PTY is ") {
                ptys.push(line[at + 7..].trim().to_string());
            }
        }
        // Wait for the transfer phase so both ends are open.
        loop {
            let line = lines.next_line().await.unwrap().expect("socat starts");
            if line.contains("starting data transfer loop") {
                break;
            }
        }
    })
    .await;
    tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });
    (child, ptys.remove(0), ptys.remove(0))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_base_on_a_serial_port_is_relayed_frame_by_frame_through_a_socat_pty_pair() {
    let (_socat, base_end, rover_end) = pty_pair().await;
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let (tx, mut out) = mpsc::channel(4096);
    let mut cfg = RtkConfig::new(RtkSource::Serial {
        path: rover_end.clone(),
        baud: 115_200,
    });
    cfg.reconnect_initial_ms = 50;
    let relay = Arc::new(RtkRelay::new(cfg, Arc::new(ChannelSink(tx))));
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let mut events = bus.subscribe::<RtkEvent>();
    let mut status = bus.subscribe::<RtkStatus>();
    sup.spawn("rtk", Stage::Source, Restart::Backoff, false, move |ctx| {
        let r = relay.clone();
        async move { r.run(ctx).await }
    });
    within(async { while events.recv().await.unwrap().msg.kind != "connected" {} }).await;

    // The base writes its epochs into the other end, five a second.
    let mut port = tokio::fs::OpenOptions::new()
        .write(true)
        .open(&base_end)
        .await
        .unwrap();
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let writer = tokio::spawn(async move {
        emit(
            &mut port,
            BaseConfig::default(),
            Duration::from_millis(200),
            async move {
                let _ = stop_rx.await;
            },
        )
        .await
    });

    // PX4's reassembly and an RTCM framer on the receiving side, until 15 frames (3 epochs).
    let mut reassembler = Reassembler::new();
    let mut framer = Framer::new();
    let mut numbers = Vec::new();
    let start = std::time::Instant::now();
    within(async {
        while numbers.len() < 15 {
            let Some(MavMessage::GPS_RTCM_DATA(m)) = out.recv().await else {
                panic!("the relay sends only GPS_RTCM_DATA");
            };
            if let Some(data) = reassembler
                .push(&m, start.elapsed())
                .expect("PX4 accepts it")
            {
                framer.push(data);
            }
            while let Some(f) = framer.next_frame() {
                numbers.push(f.message_number().unwrap_or(0));
            }
        }
    })
    .await;
    assert_eq!(framer.stats().crc_failures, 0);
    for n in [1005, 1077, 1087, 1097, 1127] {
        assert!(
            numbers.contains(&n),
            "{n} came over the serial line: {numbers:?}"
        );
    }
    let s = within(async {
        loop {
            let s = status.recv().await.unwrap().msg;
            if s.relayed_frames >= 15 {
                return s;
            }
        }
    })
    .await;
    assert!(s.connected && s.source.contains(&rover_end), "{s:?}");
    assert_eq!(s.crc_failures, 0);
    let _ = stop_tx.send(());
    let written = writer.await.unwrap().unwrap();
    assert!(written > 0);
    sup.shutdown(Duration::from_secs(2)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corrections_through_str2str_as_an_ntrip_caster_bring_the_sim_vehicle_to_rtk_fixed() {
    let mut sitl = SitlConfig {
        gps: Some(GpsConfig::default()),
        ..SitlConfig::default()
    };
    sitl.sim.mocap = None;
    let (seen_tx, mut seen) = watch::channel(RtcmCounters::default());
    let (sim, sim_addr, stop_tx) = start_sim(sitl, move |v| {
        seen_tx.send_replace(v.gps().map(|g| g.counters()).unwrap_or_default());
    })
    .await;

    // Base → str2str (TCP client in, NTRIP 1 caster out).
    let (base, base_stop_tx) = start_base().await;
    // str2str cannot bind port 0 and report it.
    let port = free_tcp_port();
    let _caster = tokio::process::Command::new("str2str")
        .arg("-in")
        .arg(format!("tcpcli://127.0.0.1:{}", base.port()))
        .arg("-out")
        .arg(format!("ntripc://rover:secret@:{port}/PARCEL"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .expect("str2str (Debian package rtklib) runs");
    within(async {
        // Polling the caster's port: the only event a third-party program offers.
        while tokio::net::TcpStream::connect(("127.0.0.1", port))
            .await
            .is_err()
        {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;

    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let (link, handle) =
        VehicleLink::new(VehicleConfig::new(MavAddress::UdpOut(sim_addr)), Vec::new());
    let link = Arc::new(link);
    let mut links = bus.subscribe::<LinkEvent>();
    let mut events = bus.subscribe::<RtkEvent>();
    let mut status = bus.subscribe::<RtkStatus>();
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    within(async { while !links.recv().await.unwrap().msg.up {} }).await;
    let mut cfg = RtkConfig::new(RtkSource::Ntrip {
        host: "127.0.0.1".into(),
        port,
        mountpoint: "PARCEL".into(),
    });
    cfg.ntrip_version = 1;
    cfg.user = Some("rover".into());
    cfg.password = Some("secret".into());
    cfg.reconnect_initial_ms = 50;
    cfg.reconnect_max_ms = 400;
    let relay = Arc::new(RtkRelay::new(cfg, Arc::new(handle.clone())));
    sup.spawn("rtk", Stage::Source, Restart::Backoff, false, move |ctx| {
        let r = relay.clone();
        async move { r.run(ctx).await }
    });

    // The vehicle's fix, as the relay reports it: 3D, then float, then fixed.
    let mut fixes = Vec::new();
    within(async {
        loop {
            let e = events.recv().await.unwrap().msg;
            if e.kind == "fix_changed" {
                fixes.extend(e.vehicle_fix_type);
                if e.vehicle_fix_type == Some(6) {
                    return;
                }
            }
        }
    })
    .await;
    assert_eq!(fixes, [3, 5, 6], "3D, RTK float, RTK fixed");
    let s = within(async {
        loop {
            let s = status.recv().await.unwrap().msg;
            if s.vehicle_fix_type == Some(6) {
                return s;
            }
        }
    })
    .await;
    assert!(s.source.contains("PARCEL") && s.connected, "{s:?}");
    let counters = *seen.borrow_and_update();
    assert!(counters.frames >= 10, "{counters:?}");
    assert_eq!((counters.rejected, counters.crc_failures), (0, 0));
    sup.shutdown(Duration::from_secs(2)).await;
    let _ = stop_tx.send(());
    let _ = base_stop_tx.send(());
    let _ = sim.await;
}
