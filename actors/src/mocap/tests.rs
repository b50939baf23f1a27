//! The actor over real sockets on loopback: a minimal Motive made of the protocols crate's
//! encoders answers NAT_CONNECT and MODELDEF and sends frames, unicast and multicast (the group
//! joined on the loopback interface, so nothing leaves 127.0.0.1).

use std::net::{Ipv4Addr, SocketAddr};
use std::time::Duration;

use parcelgcs_config::{MocapConfig, MocapMode};
use parcelgcs_protocols::natnet::{
    self, ConnectionInfo, FrameOfData, FrameParams, Message, ModelDef, RigidBody,
    RigidBodyDescription, ServerInfo, Version,
};
use tokio::net::UdpSocket;
use tokio_util::sync::CancellationToken;

use super::*;
use crate::bus::{BusCapacity, MocapDropout, MocapPose, MocapStatus};
use crate::clock::Clock;

const WAIT: Duration = Duration::from_secs(10);

fn server_info(multicast: bool) -> Vec<u8> {
    let mut b = Vec::new();
    natnet::encode_server_info(
        &ServerInfo {
            app_name: "Motive".into(),
            app_version: Version::new(3, 1, 0, 0),
            natnet_version: Version::V4_1,
            connection: Some(ConnectionInfo {
                clock_frequency_hz: 10_000_000,
                data_port: 0,
                multicast,
                multicast_group: Ipv4Addr::new(239, 255, 42, 99),
            }),
        },
        &mut b,
    )
    .unwrap();
    b
}

fn model_def() -> Vec<u8> {
    let mut b = Vec::new();
    natnet::encode_model_def(
        &ModelDef {
            rigid_bodies: vec![RigidBodyDescription {
                name: "parcel".into(),
                id: 3,
                parent_id: -1,
                ..RigidBodyDescription::default()
            }],
            ..ModelDef::default()
        },
        Version::V4_1,
        &mut b,
    )
    .unwrap();
    b
}

fn frame(n: i32) -> Vec<u8> {
    let f = FrameOfData {
        frame_number: n,
        rigid_bodies: vec![RigidBody {
            id: 3,
            position: [0.5, 1.0, 0.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
            mean_error: 0.0002,
            params: 1,
        }],
        camera_mid_exposure_ticks: 1_000_000,
        camera_data_received_ticks: 1_020_000,
        transmit_ticks: 1_050_000,
        params: FrameParams(0),
        ..FrameOfData::default()
    };
    let mut b = Vec::new();
    natnet::encode_frame(&f, Version::V4_1, &mut b).unwrap();
    b
}

/// Answers NAT_CONNECT and NAT_REQUEST_MODELDEF; returns the client's address at connect.
async fn serve_commands(motive: &UdpSocket, multicast: bool) -> SocketAddr {
    let mut buf = vec![0u8; 2048];
    let mut client = None;
    loop {
        let (n, from) = tokio::time::timeout(WAIT, motive.recv_from(&mut buf))
            .await
            .expect("the actor speaks")
            .unwrap();
        match natnet::decode(&buf[..n], Version::V4_1).unwrap() {
            Message::Connect(_) => {
                client = Some(from);
                motive.send_to(&server_info(multicast), from).await.unwrap();
            }
            Message::RequestModelDef => {
                motive.send_to(&model_def(), from).await.unwrap();
                return client.unwrap_or(from);
            }
            _ => {}
        }
    }
}

fn cfg(motive: SocketAddr, mode: MocapMode) -> MocapConfig {
    MocapConfig {
        rigid_body: "parcel".into(),
        server: "127.0.0.1".into(),
        command_port: motive.port(),
        mode,
        local_address: "127.0.0.1".into(),
        data_port: 0,
        ..MocapConfig::default()
    }
}

fn start(cfg: MocapConfig, bus: &Bus) -> (MocapHandle, CancellationToken) {
    let (actor, handle) = MocapActor::new(cfg, None, 1, 1);
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "mocap",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    tokio::spawn(async move { actor.run(ctx).await.map_err(|e| e.to_string()) });
    (handle, cancel)
}

#[tokio::test]
async fn unicast_connects_reads_the_model_and_publishes_poses_in_ned() {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut poses = bus.subscribe::<MocapPose>();
    let motive = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (_h, cancel) = start(cfg(motive.local_addr().unwrap(), MocapMode::Unicast), &bus);
    let client = serve_commands(&motive, false).await;
    // MODELDEF has to arrive before frames name the body: send frames until a pose comes.
    let mut n = 1;
    let pose = loop {
        motive.send_to(&frame(n), client).await.unwrap();
        n += 1;
        if let Ok(Ok(p)) = tokio::time::timeout(Duration::from_millis(50), poses.recv()).await {
            break p.msg;
        }
        assert!(n < 200, "no pose came");
    };
    assert_eq!(pose.body, "parcel");
    assert_eq!(pose.body_id, 3);
    // Y up: (0.5, 1.0, 0.0) is 0.5 m forward, 1 m up.
    assert_eq!(pose.position_ned_m, [0.5, 0.0, -1.0]);
    // 50 000 ticks at 10 MHz = 5 ms, plus the 0.5 ms transit estimate.
    assert_eq!(pose.latency_ns, 5_500_000);
    cancel.cancel();
}

#[tokio::test]
async fn multicast_frames_arrive_through_the_group_joined_on_loopback() {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut poses = bus.subscribe::<MocapPose>();
    let motive = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (h, cancel) = start(
        cfg(motive.local_addr().unwrap(), MocapMode::Multicast),
        &bus,
    );
    let data_port = h.addrs().await.unwrap().data.unwrap().port();
    serve_commands(&motive, true).await;
    // The sender's multicast interface is loopback, TTL 0: the datagrams stay on this host.
    let sender = socket2::Socket::new(
        socket2::Domain::IPV4,
        socket2::Type::DGRAM,
        Some(socket2::Protocol::UDP),
    )
    .unwrap();
    sender.set_multicast_if_v4(&Ipv4Addr::LOCALHOST).unwrap();
    sender.set_multicast_ttl_v4(0).unwrap();
    sender.set_multicast_loop_v4(true).unwrap();
    sender
        .bind(&SocketAddr::from((Ipv4Addr::LOCALHOST, 0)).into())
        .unwrap();
    sender.set_nonblocking(true).unwrap();
    let sender = UdpSocket::from_std(sender.into()).unwrap();
    let group = SocketAddr::from((Ipv4Addr::new(239, 255, 42, 99), data_port));
    let mut n = 1;
    let pose = loop {
        sender.send_to(&frame(n), group).await.unwrap();
        n += 1;
        if let Ok(Ok(p)) = tokio::time::timeout(Duration::from_millis(50), poses.recv()).await {
            break p.msg;
        }
        assert!(n < 200, "no pose came over multicast");
    };
    assert_eq!(pose.frame_number, n - 1);
    cancel.cancel();
}

#[tokio::test]
async fn a_silent_stream_raises_a_dropout_and_status_counts_the_poses() {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut drops = bus.subscribe::<MocapDropout>();
    let mut status = bus.subscribe::<MocapStatus>();
    let motive = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut c = cfg(motive.local_addr().unwrap(), MocapMode::Unicast);
    c.dropout_ms = 30;
    let (_h, cancel) = start(c, &bus);
    let client = serve_commands(&motive, false).await;
    // Drain the start-up dropout (no pose yet), then one pose and silence.
    let mut n = 1;
    loop {
        motive.send_to(&frame(n), client).await.unwrap();
        n += 1;
        let d = tokio::time::timeout(WAIT, drops.recv())
            .await
            .unwrap()
            .unwrap();
        if !d.msg.lost {
            break;
        }
    }
    let lost = tokio::time::timeout(WAIT, drops.recv())
        .await
        .unwrap()
        .unwrap();
    assert!(lost.msg.lost);
    assert!(lost.msg.since_last_valid_ms >= 30.0);
    let s = tokio::time::timeout(WAIT, status.recv())
        .await
        .unwrap()
        .unwrap();
    assert!(s.msg.connected);
    assert!(s.msg.poses >= 1, "{:?}", s.msg);
    cancel.cancel();
}
