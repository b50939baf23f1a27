//! Mocap end to end: the simulator's SITL vehicle (taking ODOMETRY over MAVLink/UDP), the Motive
//! emulator streaming its ground truth over NatNet/UDP with 50 ms latency, and the daemon's mocap
//! actor and vehicle link between them, all on 127.0.0.1 with ports the OS picks.
//!
//! The SITL vehicle is driven here by a small loop over its sans-IO logic (the same
//! `handle`/`advance` calls as `sim::sitl::serve`) so that the test can read its truth and
//! estimate and hand the truth to the emulator. Also: Motive's multicast mode (the emulator
//! streaming to a group on the loopback interface, the actor joining it on 127.0.0.1), with the
//! SITL's EKF2 parameters checked; and the emulator's frames parse in OptiTrack's `natnetsdk` and
//! in the PyPI `natnet` package.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};
use parcelgcs_actors::bus::{MocapDropout, MocapPose, MocapStatus, TimesyncEstimate};
use parcelgcs_actors::mocap::MocapActor;
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{MavAddress, MocapConfig, MocapMode, Stamping, VehicleConfig};
use parcelgcs_protocols::mav::{Encoder, Framer};
use parcelgcs_protocols::natnet::{self, Message, Version};
use parcelgcs_sim::sitl::natnet::{self as emulator, BodyPose, EmulatorConfig};
use parcelgcs_sim::sitl::{SitlConfig, SitlVehicle, VisionSource};
use parcelgcs_sim::{FlightMode, Truth};
use parcelgcs_tests::{EVENT_TIMEOUT, python};
use tokio::net::UdpSocket;
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(EVENT_TIMEOUT, f)
        .await
        .expect("event did not come in time")
}

/// The SITL vehicle on a UDP socket, paced in real time; its truth goes to `truth`, the number
/// of ODOMETRY messages it has been sent to `odometry`.
async fn run_sitl(
    vehicle: Arc<Mutex<SitlVehicle>>,
    socket: UdpSocket,
    truth: watch::Sender<Truth>,
    odometry: watch::Sender<u64>,
    cancel: CancellationToken,
) {
    let (sys, comp) = {
        let v = vehicle.lock().unwrap();
        (v.system_id(), v.component_id())
    };
    let mut framer = Framer::new(None);
    let mut encoder = Encoder::new(sys, comp, None);
    let mut peer: Option<SocketAddr> = None;
    let mut buf = vec![0u8; 65_536];
    let mut ticker = tokio::time::interval(Duration::from_millis(2));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let start = tokio::time::Instant::now();
    let sim_start = vehicle.lock().unwrap().sim().time_s();
    loop {
        tokio::select! {
            _ = cancel.cancelled() => return,
            r = socket.recv_from(&mut buf) => {
                let Ok((n, from)) = r else { continue };
                peer = Some(from);
                let mut replies = Vec::new();
                {
                    let mut v = vehicle.lock().unwrap();
                    for frame in framer.decode_datagram(&buf[..n]).into_iter().flatten() {
                        if let Some(msg) = frame.message.as_ref() {
                            if matches!(msg, parcelgcs_protocols::mav::common::MavMessage::ODOMETRY(_)) {
                                odometry.send_modify(|n| *n += 1);
                            }
                            replies.extend(v.handle(frame.system_id, frame.component_id, msg));
                        }
                    }
                }
                for r in replies {
                    let _ = socket.send_to(&encoder.encode(&r, 0), from).await;
                }
            }
            _ = ticker.tick() => {
                let out = {
                    let mut v = vehicle.lock().unwrap();
                    let target = sim_start + start.elapsed().as_secs_f64();
                    let behind = (target - v.sim().time_s()).clamp(0.0, 0.1);
                    let out = if behind > 0.0 { v.advance(behind) } else { Vec::new() };
                    truth.send_replace(v.sim().truth());
                    out
                };
                if let Some(to) = peer {
                    for m in out {
                        let _ = socket.send_to(&encoder.encode(&m, 0), to).await;
                    }
                }
            }
        }
    }
}

/// A box8 SITL vehicle taking vision from outside (ODOMETRY), served by `run_sitl` on a
/// 127.0.0.1 socket until `cancel`: the vehicle, its address, its truth and its ODOMETRY count.
async fn start_sitl(
    cancel: &CancellationToken,
) -> (
    Arc<Mutex<SitlVehicle>>,
    SocketAddr,
    watch::Receiver<Truth>,
    watch::Receiver<u64>,
) {
    let drone = parcelgcs_sim::fixtures::box8();
    let vehicle = SitlVehicle::new(
        &drone,
        SitlConfig {
            vision: VisionSource::External,
            ..SitlConfig::default()
        },
    )
    .unwrap();
    let first_truth = vehicle.sim().truth();
    let vehicle = Arc::new(Mutex::new(vehicle));
    let sitl_socket = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let sitl_addr = sitl_socket.local_addr().unwrap();
    let (truth_tx, truth_rx) = watch::channel(first_truth);
    let (odometry_tx, odometry_rx) = watch::channel(0u64);
    tokio::spawn(run_sitl(
        vehicle.clone(),
        sitl_socket,
        truth_tx,
        odometry_tx,
        cancel.clone(),
    ));
    (vehicle, sitl_addr, truth_rx, odometry_rx)
}

/// What one flight measured.
#[derive(Debug)]
struct Flight {
    /// Mean |estimate − truth| from take-off to the end, metres.
    mean_error_m: f64,
    /// Largest distance of the truth from the hold point over the last 3 s of hover.
    hover_excursion_m: f64,
    hover_altitude_m: f64,
}

/// Take-off to 1.5 m and 3 s of hover, with the daemon's mocap path stamping as `stamping`.
async fn fly(stamping: Stamping) -> Flight {
    let cancel = CancellationToken::new();
    let (vehicle, sitl_addr, truth_rx, _odometry) = start_sitl(&cancel).await;

    // Motive, 60 Hz, 50 ms from exposure to transmit.
    let (emu_tx, emu_rx) = tokio::sync::oneshot::channel();
    let emu_cancel = cancel.clone();
    tokio::spawn(emulator::serve(
        EmulatorConfig::default(),
        move |_| vec![emulator::body_from_truth(1, &truth_rx.borrow())],
        move |a| {
            let _ = emu_tx.send(a);
        },
        async move { emu_cancel.cancelled().await },
    ));
    let motive = emu_rx.await.unwrap();

    // The daemon side.
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let mut vcfg = VehicleConfig::new(MavAddress::UdpOut(sitl_addr));
    // Our estimate of the vehicle clock converges after 500 exchanges (PX4's window): at 50 Hz
    // in 10 s. The SITL's own estimate of ours takes 50 s at PX4's 10 Hz, waited for below.
    vcfg.timesync_rate_hz = 50.0;
    let (link, handle) = VehicleLink::new(vcfg, Vec::new());
    let link = Arc::new(link);
    let mut sync = bus.subscribe::<TimesyncEstimate>();
    let mut poses = bus.subscribe::<MocapPose>();
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    let (actor, _mocap) = MocapActor::new(
        MocapConfig {
            rigid_body: "parcel".into(),
            server: "127.0.0.1".into(),
            command_port: motive.port(),
            mode: MocapMode::Unicast,
            stamping,
            ..MocapConfig::default()
        },
        Some(handle),
        1,
        1,
    );
    let actor = Arc::new(actor);
    sup.spawn(
        "mocap",
        Stage::Source,
        Restart::Backoff,
        false,
        move |ctx| {
            let actor = actor.clone();
            async move { actor.run(ctx).await }
        },
    );

    // Both clocks mapped: ours of the vehicle (the link's estimate) and the vehicle's of ours.
    tokio::time::timeout(Duration::from_secs(60), async {
        while !sync.recv().await.unwrap().msg.converged {}
    })
    .await
    .expect("the link's TIMESYNC converges");
    let p = within(poses.recv()).await.unwrap();
    assert!(
        (p.msg.latency_ns as f64 * 1e-6 - 50.5).abs() < 5.0,
        "the capture time moves back by Motive's 50 ms and the transit estimate: {} ns",
        p.msg.latency_ns
    );
    // PX4's window of 500 samples at its 10 Hz: 50 s, plus a margin for a loaded machine.
    tokio::time::timeout(Duration::from_secs(120), async {
        loop {
            {
                let v = vehicle.lock().unwrap();
                if v.timesync_converged() && v.sim().estimate().position_valid {
                    break;
                }
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .expect("the SITL's TIMESYNC converges");

    {
        let mut v = vehicle.lock().unwrap();
        v.sim_mut().arm().unwrap();
        v.sim_mut().takeoff(Some(1.5)).unwrap();
    }
    let mut err_sum = 0.0;
    let mut n = 0u32;
    let mut hover: Vec<Truth> = Vec::new();
    let mut hover_since: Option<f64> = None;
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    let deadline = tokio::time::Instant::now() + Duration::from_secs(25);
    loop {
        tick.tick().await;
        assert!(
            tokio::time::Instant::now() < deadline,
            "no hover within 25 s"
        );
        let v = vehicle.lock().unwrap();
        let (t, e) = (v.sim().truth(), v.sim().estimate());
        err_sum += (e.position_ned_m - t.position_ned_m).norm();
        n += 1;
        if v.sim().status().mode == FlightMode::Hold {
            let since = *hover_since.get_or_insert(v.sim().time_s());
            if v.sim().time_s() - since > 1.0 {
                hover.push(t);
            }
            if v.sim().time_s() - since > 4.0 {
                break;
            }
        }
    }
    cancel.cancel();
    let _ = sup.shutdown(Duration::from_secs(2)).await;
    let center = hover[0].position_ned_m;
    Flight {
        mean_error_m: err_sum / f64::from(n),
        hover_excursion_m: hover
            .iter()
            .map(|t| (t.position_ned_m - center).norm())
            .fold(0.0, f64::max),
        hover_altitude_m: -center.z,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_capture_stamps_the_estimate_is_at_least_twice_as_close_as_with_arrival_stamps_and_hover_holds()
 {
    // Side by side, each with its own sockets and simulator: the TIMESYNC wait is long.
    let (compensated, uncompensated) = tokio::join!(fly(Stamping::Capture), fly(Stamping::Arrival));
    eprintln!("capture stamps: {compensated:?}\narrival stamps: {uncompensated:?}");
    assert!(
        uncompensated.mean_error_m >= 2.0 * compensated.mean_error_m,
        "estimate error {} m with arrival stamps vs {} m with capture stamps",
        uncompensated.mean_error_m,
        compensated.mean_error_m
    );
    assert!(
        compensated.hover_excursion_m < 0.1,
        "hover holds within 10 cm: {compensated:?}"
    );
    assert!(
        (compensated.hover_altitude_m - 1.5).abs() < 0.2,
        "at the take-off altitude: {compensated:?}"
    );
}

#[tokio::test]
async fn a_dropout_is_announced_within_three_frame_periods_of_the_last_valid_pose() {
    let cancel = CancellationToken::new();
    let (tracked_tx, tracked_rx) = watch::channel(true);
    let (emu_tx, emu_rx) = tokio::sync::oneshot::channel();
    let emu_cancel = cancel.clone();
    tokio::spawn(emulator::serve(
        EmulatorConfig {
            latency: Duration::from_millis(5),
            ..EmulatorConfig::default()
        },
        move |_| {
            vec![BodyPose {
                id: 1,
                position_ned_m: Vector3::new(0.0, 0.0, -1.0),
                attitude: Default::default(),
                tracked: *tracked_rx.borrow(),
            }]
        },
        move |a| {
            let _ = emu_tx.send(a);
        },
        async move { emu_cancel.cancelled().await },
    ));
    let motive = emu_rx.await.unwrap();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut poses = bus.subscribe::<MocapPose>();
    let mut drops = bus.subscribe::<MocapDropout>();
    let (actor, _h) = MocapActor::new(
        MocapConfig {
            rigid_body: "parcel".into(),
            command_port: motive.port(),
            mode: MocapMode::Unicast,
            // Two frame periods at 60 Hz plus a margin for a late frame.
            dropout_ms: 35,
            ..MocapConfig::default()
        },
        None,
        1,
        1,
    );
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let actor = Arc::new(actor);
    sup.spawn(
        "mocap",
        Stage::Source,
        Restart::Backoff,
        false,
        move |ctx| {
            let actor = actor.clone();
            async move { actor.run(ctx).await }
        },
    );
    for _ in 0..10 {
        within(poses.recv()).await.unwrap();
    }
    tracked_tx.send_replace(false);
    let lost = within(async {
        loop {
            let d = drops.recv().await.unwrap();
            if d.msg.lost && d.msg.last_valid_ns.is_some() {
                return d;
            }
        }
    })
    .await;
    let period_ms = 1000.0 / 60.0;
    assert!(
        lost.msg.since_last_valid_ms <= 3.0 * period_ms,
        "dropout {} ms after the last valid pose, more than three frames",
        lost.msg.since_last_valid_ms
    );
    let last_valid = lost.msg.last_valid_ns.unwrap();
    assert!(lost.stamp_ns - last_valid <= (3.0 * period_ms * 1e6) as u64);
    cancel.cancel();
    let _ = sup.shutdown(Duration::from_secs(2)).await;
}

/// Motive's default mode end to end: the emulator streams to the multicast group on loopback
/// (TTL 0), the mocap actor in multicast mode joins it on 127.0.0.1, and its ODOMETRY reaches the
/// SITL vehicle through the vehicle link's priority lane. The SITL holds PX4's defaults, so
/// EKF2_HGT_REF is 1 (GNSS height): the actor reads it and warns that it contradicts vision
/// height, and says nothing about EKF2_EV_DELAY (0) and EKF2_EV_CTRL (15), which are right.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_multicast_mode_poses_come_from_the_emulators_group_and_ekf2_hgt_ref_is_reported() {
    let cancel = CancellationToken::new();
    let (vehicle, sitl_addr, truth_rx, mut odometry) = start_sitl(&cancel).await;

    // Motive's command port is known before anything starts; its data port is the one the
    // actor binds (port 0 here), so the emulator starts once the actor is up.
    let motive_socket = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let motive = motive_socket.local_addr().unwrap();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut poses = bus.subscribe::<MocapPose>();
    let mut status = bus.subscribe::<MocapStatus>();
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let (link, handle) = VehicleLink::new(
        VehicleConfig::new(MavAddress::UdpOut(sitl_addr)),
        Vec::new(),
    );
    let link = Arc::new(link);
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    let group = Ipv4Addr::new(239, 255, 42, 99);
    let (actor, mocap) = MocapActor::new(
        MocapConfig {
            rigid_body: "parcel".into(),
            server: "127.0.0.1".into(),
            command_port: motive.port(),
            mode: MocapMode::Multicast,
            multicast_group: group.to_string(),
            local_address: "127.0.0.1".into(),
            data_port: 0,
            set_ekf2_params: false,
            ..MocapConfig::default()
        },
        Some(handle),
        1,
        1,
    );
    let actor = Arc::new(actor);
    sup.spawn(
        "mocap",
        Stage::Source,
        Restart::Backoff,
        false,
        move |ctx| {
            let actor = actor.clone();
            async move { actor.run(ctx).await }
        },
    );
    let data_port = within(mocap.addrs()).await.unwrap().data.unwrap().port();
    let emu_cancel = cancel.clone();
    tokio::spawn(emulator::serve_on(
        motive_socket,
        EmulatorConfig {
            latency: Duration::from_millis(5),
            multicast: Some(SocketAddrV4::new(group, data_port)),
            ..EmulatorConfig::default()
        },
        move |_| vec![emulator::body_from_truth(1, &truth_rx.borrow())],
        |_| {},
        async move { emu_cancel.cancelled().await },
    ));

    let truth = vehicle.lock().unwrap().sim().truth().position_ned_m;
    for _ in 0..10 {
        let p = within(poses.recv()).await.unwrap().msg;
        let d = (Vector3::from(p.position_ned_m) - truth).norm();
        assert!(
            d < 0.01,
            "the pose is the SITL's truth within the noise: {d} m off"
        );
        // 5 ms exposure to transmit plus the 0.5 ms transit estimate at least; the emulator
        // stamps its real transmit time, so a late timer wake-up on a loaded machine adds to it.
        let ms = p.latency_ns as f64 * 1e-6;
        assert!(
            (5.4..30.0).contains(&ms),
            "5 ms exposure to transmit plus the transit estimate: {} ns",
            p.latency_ns
        );
    }
    within(odometry.wait_for(|n| *n >= 10))
        .await
        .expect("ODOMETRY reaches the SITL");
    let warnings = within(async {
        loop {
            let s = status.recv().await.unwrap().msg;
            if !s.warnings.is_empty() {
                return s.warnings;
            }
        }
    })
    .await;
    assert_eq!(
        warnings.len(),
        1,
        "only EKF2_HGT_REF is wrong: {warnings:?}"
    );
    assert!(
        warnings[0].starts_with("EKF2_HGT_REF is 1, not 3 (vision)"),
        "{warnings:?}"
    );
    cancel.cancel();
    let _ = sup.shutdown(Duration::from_secs(2)).await;
}

const PEERS: &str = r#"
import sys, json, io, contextlib
from natnetsdk.NatNetClient import NatNetClient
from natnet.data_frame import DataFrame
from natnet.packet_buffer import PacketBuffer
from natnet.version import Version
data = sys.stdin.buffer.read()
size = int.from_bytes(data[2:4], 'little')
client = NatNetClient()
with contextlib.redirect_stdout(io.StringIO()):
    consumed, m = client._NatNetClient__unpack_mocap_data(data[4:], size, 4, 1)
s = m.suffix_data
sdk = {"consumed": consumed, "frame_number": m.prefix_data.frame_number,
       "bodies": [{"id": r.id_num, "pos": list(r.pos), "rot": list(r.rot), "error": r.error,
                   "valid": r.tracking_valid} for r in m.rigid_body_data.rigid_body_list],
       "mid_exposure": s.stamp_camera_mid_exposure, "data_received": s.stamp_data_received,
       "transmit": s.stamp_transmit, "timestamp": s.timestamp}
buf = PacketBuffer(data)
buf.pointer = 4
f = DataFrame.read_from_buffer(buf, Version(4, 1))
pkg = {"frame_number": f.prefix.frame_number,
       "bodies": [{"id": r.id_num, "pos": list(r.pos), "rot": list(r.rot), "error": r.marker_error,
                   "valid": r.tracking_valid} for r in f.rigid_bodies],
       "mid_exposure": f.suffix.stamp_camera_mid_exposure, "transmit": f.suffix.stamp_transmit}
print("RESULT " + json.dumps({"sdk": sdk, "pkg": pkg}))
"#;

#[tokio::test]
async fn the_emulators_frames_parse_field_by_field_in_natnetsdk_and_the_natnet_package() {
    let cancel = CancellationToken::new();
    let (emu_tx, emu_rx) = tokio::sync::oneshot::channel();
    let emu_cancel = cancel.clone();
    let attitude = UnitQuaternion::from_euler_angles(0.1, -0.05, 0.8);
    tokio::spawn(emulator::serve(
        EmulatorConfig {
            latency: Duration::from_millis(20),
            jitter: Duration::from_millis(2),
            bodies: vec![(1, "parcel".into()), (2, "other".into())],
            rate_hz: 120.0,
            ..EmulatorConfig::default()
        },
        move |n| {
            vec![
                BodyPose {
                    id: 1,
                    position_ned_m: Vector3::new(1.0, 2.0, -1.5),
                    attitude,
                    tracked: true,
                },
                BodyPose {
                    id: 2,
                    position_ned_m: Vector3::new(0.0, 0.0, 0.0),
                    attitude: Default::default(),
                    tracked: n % 2 == 0,
                },
            ]
        },
        move |a| {
            let _ = emu_tx.send(a);
        },
        async move { emu_cancel.cancelled().await },
    ));
    let motive = emu_rx.await.unwrap();
    let client = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut req = Vec::new();
    natnet::encode_connect(&natnet::ConnectRequest::ping(Version::V4_1), &mut req).unwrap();
    client.send_to(&req, motive).await.unwrap();
    let mut buf = vec![0u8; 65_536];
    let mut got_info = false;
    let datagram = within(async {
        loop {
            let n = client.recv(&mut buf).await.unwrap();
            match natnet::decode(&buf[..n], Version::V4_1).unwrap() {
                Message::ServerInfo(info) => {
                    assert_eq!(info.natnet_version, Version::V4_1);
                    assert_eq!(info.connection.unwrap().clock_frequency_hz, 10_000_000);
                    got_info = true;
                }
                Message::FrameOfData(_) if got_info => return buf[..n].to_vec(),
                _ => {}
            }
        }
    })
    .await;
    cancel.cancel();
    let Message::FrameOfData(ours) = natnet::decode(&datagram, Version::V4_1).unwrap() else {
        unreachable!()
    };
    let latency = ours.exposure_to_transmit_s(10_000_000).unwrap();
    assert!(
        (0.020..0.030).contains(&latency),
        "the stamps report the configured latency and jitter: {latency} s"
    );

    let mut child = Command::new(python())
        .arg("-c")
        .arg(PEERS)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    child.stdin.take().unwrap().write_all(&datagram).unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let json = text
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .expect("the peers print a result");
    let v: serde_json::Value = serde_json::from_str(json).unwrap();
    for peer in ["sdk", "pkg"] {
        let p = &v[peer];
        assert_eq!(p["frame_number"], ours.frame_number, "{peer}");
        assert_eq!(p["mid_exposure"], ours.camera_mid_exposure_ticks, "{peer}");
        assert_eq!(p["transmit"], ours.transmit_ticks, "{peer}");
        let bodies = p["bodies"].as_array().unwrap();
        assert_eq!(bodies.len(), ours.rigid_bodies.len(), "{peer}");
        for (pb, ob) in bodies.iter().zip(&ours.rigid_bodies) {
            assert_eq!(pb["id"], ob.id, "{peer}");
            let f32s = |k: &str| -> Vec<f32> {
                pb[k]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap() as f32)
                    .collect()
            };
            assert_eq!(f32s("pos"), ob.position, "{peer} body {}", ob.id);
            assert_eq!(f32s("rot"), ob.orientation, "{peer} body {}", ob.id);
            assert_eq!(
                pb["error"].as_f64().unwrap() as f32,
                ob.mean_error,
                "{peer}"
            );
            assert_eq!(pb["valid"], ob.tracking_valid(), "{peer}");
        }
    }
    assert_eq!(
        v["sdk"]["consumed"].as_u64().unwrap() as usize,
        datagram.len() - 8,
        "natnetsdk walks the whole payload up to the end-of-data tag"
    );
    assert_eq!(v["sdk"]["data_received"], ours.camera_data_received_ticks);
    assert_eq!(v["sdk"]["timestamp"].as_f64().unwrap(), ours.timestamp_s);
    // The Y-up position of NED (1, 2, −1.5) is (1, 1.5, 2).
    let rb = &ours.rigid_bodies[0];
    assert!((rb.position[1] - 1.5).abs() < 0.01 && (rb.position[2] - 2.0).abs() < 0.01);
}
