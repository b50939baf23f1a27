//! Tests of the iceoryx2 publisher: bus messages arrive as samples at a Rust iceoryx2 subscriber
//! in this process (the Python reader of another process is tests/tests/iox.rs), the conversions
//! keep every field, and a service that exists with settings the daemon cannot meet fails the
//! start with its name.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use parcelgcs_config::Iceoryx2Config;
use tokio_util::sync::CancellationToken;

use super::samples::*;
use super::*;
use crate::bus::{BatteryModule, LoggerStats, MocapPose, VehicleState};
use crate::supervisor::ActorCtx;
use crate::{Bus, BusCapacity, Clock};

/// A prefix no other test (or daemon) uses: tests of one binary run in parallel and share
/// `/dev/shm`.
fn prefix(test: &str) -> String {
    format!("parcelgcs-test/{}-{test}", std::process::id())
}

fn pose(i: i32) -> MocapPose {
    MocapPose {
        body: "parcel".into(),
        body_id: 7,
        frame_number: 1000 + i,
        capture_ns: 5_000_000 + i as u64,
        latency_ns: 4_200_000,
        position_ned_m: [0.5 * i as f64, -1.25, -0.75],
        orientation_xyzw: [0.0, 0.0, 0.382_683_432, 0.923_879_533],
        mean_error_m: 0.0004,
    }
}

fn state() -> VehicleState {
    VehicleState {
        system_id: 1,
        component_id: 1,
        armed: true,
        mode: "OFFBOARD".into(),
        custom_mode: 393_216,
        base_mode: 157,
        system_status: 4,
        autopilot: 12,
        vehicle_type: 2,
    }
}

fn battery(motor: u32) -> BatteryModule {
    BatteryModule {
        motor,
        belt: 1,
        node_id: 20 + motor as u8,
        source: "dronecan".into(),
        voltage_v: 15.9,
        cell_voltage_v: 3.975,
        current_a: f32::NAN,
        temperature_c: 31.5,
        state_of_charge_pct: Some(72),
        used_pct: None,
        status_flags: 0x0003,
        health: Some("warning".into()),
        discharged: false,
        discharged_reason: None,
        lost: true,
        last_seen_ns: Some(123_456_789),
    }
}

/// Receives from `sub` until `n` samples came, polling (iceoryx2's publish-subscribe has no
/// wake-up); a deadline turns a hang into a failure.
fn receive_n<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    sub: &iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    n: usize,
) -> Vec<T> {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut out = Vec::new();
    while out.len() < n {
        match sub.receive().expect("receive") {
            Some(s) => out.push(*s.payload()),
            None => {
                assert!(
                    Instant::now() < deadline,
                    "only {} of {n} samples came",
                    out.len()
                );
                std::thread::yield_now();
            }
        }
    }
    out
}

/// The service as a reader opens it: the daemon's settings, or less.
fn reader<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    node: &Node<ipc::Service>,
    cfg: &Iceoryx2Config,
    name: &str,
) -> iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()> {
    let name: ServiceName = name.try_into().expect("service name");
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .history_size(cfg.history_size)
        .subscriber_max_buffer_size(cfg.subscriber_buffer)
        .max_subscribers(cfg.max_subscribers)
        .max_publishers(MAX_PUBLISHERS)
        .enable_safe_overflow(true)
        .open_or_create()
        .expect("open the service")
        .subscriber_builder()
        .create()
        .expect("subscriber")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poses_states_and_batteries_on_the_bus_arrive_as_samples_at_an_iceoryx2_subscriber() {
    let cfg = Iceoryx2Config {
        service_prefix: prefix("flow"),
        ..Iceoryx2Config::default()
    };
    let vehicle = "craft 7";
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .expect("test node");
    let poses = reader::<PoseSample>(
        &node,
        &cfg,
        &service_name(&cfg.service_prefix, vehicle, POSE_SERVICE),
    );
    let states = reader::<VehicleStateSample>(
        &node,
        &cfg,
        &service_name(&cfg.service_prefix, vehicle, STATE_SERVICE),
    );
    let batteries = reader::<BatterySample>(
        &node,
        &cfg,
        &service_name(&cfg.service_prefix, vehicle, BATTERY_SERVICE),
    );

    let clock = Clock::new();
    let bus = Bus::new(clock, BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: NAME,
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let mut stats = bus.subscribe::<LoggerStats>();
    let actor = tokio::spawn(run(ctx, cfg.clone(), vehicle.into()));
    for i in 0..10 {
        bus.publish(pose(i));
    }
    let state_stamp = bus.publish(state());
    let battery_stamps = [bus.publish(battery(1)), bus.publish(battery(2))];

    let got = tokio::task::block_in_place(|| receive_n(&poses, 10));
    for (i, s) in got.iter().enumerate() {
        let want = pose(i as i32);
        assert_eq!(s.capture_mono_ns, want.capture_ns, "pose {i}");
        assert_eq!(
            s.capture_wall_ns,
            clock.wall_ns(want.capture_ns),
            "capture time as wall time"
        );
        assert_eq!(s.latency_ns, want.latency_ns);
        assert_eq!(s.position_ned_m, want.position_ned_m);
        assert_eq!(s.orientation_xyzw, want.orientation_xyzw);
        assert_eq!(s.mean_error_m, want.mean_error_m);
        assert_eq!(s.frame_number, 1000 + i as i32, "in order, none lost");
        assert_eq!(s.body_id, 7);
    }
    let st = tokio::task::block_in_place(|| receive_n(&states, 1))[0];
    assert_eq!(
        st,
        VehicleStateSample::from_state(&state(), state_stamp, &clock)
    );
    assert_eq!(st.mode_str(), "OFFBOARD");
    assert_eq!(st.armed, 1);
    let bs = tokio::task::block_in_place(|| receive_n(&batteries, 2));
    assert_eq!(bs[0].motor, 1);
    assert_eq!(bs[1].motor, 2);
    assert_eq!(bs[1].stamp_wall_ns, clock.wall_ns(battery_stamps[1]));

    cancel.cancel();
    actor.await.expect("actor task").expect("actor ran");
    let mut last = None;
    while let Some(s) = stats.try_recv() {
        if s.msg.logger == NAME {
            last = Some(s.msg);
        }
    }
    let last = last.expect("counters published at the end");
    assert_eq!(
        (last.written, last.dropped, last.errors),
        (13, 0, 0),
        "{last:?}"
    );
}

#[test]
fn a_battery_sample_keeps_every_figure_and_marks_the_unknown_ones() {
    let clock = Clock::new();
    let s = BatterySample::from_module(&battery(3), 42, &clock);
    assert_eq!(s.stamp_wall_ns, clock.wall_ns(42));
    assert_eq!(s.last_seen_mono_ns, 123_456_789);
    assert_eq!((s.motor, s.belt, s.node_id), (3, 1, 23));
    assert_eq!(s.voltage_v, 15.9);
    assert_eq!(s.cell_voltage_v, 3.975);
    assert!(s.current_a.is_nan(), "unknown current stays NaN");
    assert_eq!(s.temperature_c, 31.5);
    assert!(s.used_pct.is_nan(), "no used figure: NaN");
    assert_eq!(s.state_of_charge_pct, 72);
    assert_eq!(s.status_flags, 3);
    assert_eq!(s.health, HEALTH_WARNING);
    assert_eq!(s.source, SOURCE_DRONECAN);
    assert_eq!((s.discharged, s.lost), (0, 1));
    let never = BatteryModule {
        state_of_charge_pct: None,
        health: None,
        source: "none".into(),
        last_seen_ns: None,
        ..battery(1)
    };
    let s = BatterySample::from_module(&never, 0, &clock);
    assert_eq!(
        (
            s.state_of_charge_pct,
            s.health,
            s.source,
            s.last_seen_mono_ns
        ),
        (UNKNOWN_U8, HEALTH_UNKNOWN, SOURCE_NONE, 0)
    );
}

#[test]
fn a_mode_name_longer_than_its_field_is_cut_and_stays_nul_terminated() {
    let clock = Clock::new();
    let long = VehicleState {
        mode: "AUTO.A_VERY_LONG_MODE_NAME_INDEED".into(),
        ..state()
    };
    let s = VehicleStateSample::from_state(&long, 0, &clock);
    assert_eq!(s.mode_str(), "AUTO.A_VERY_LONG_MODE_N");
    assert_eq!(s.mode[MODE_LEN - 1], 0, "the last byte is always NUL");
    let odd = VehicleState {
        mode: "MANUAL\u{e9}".into(),
        ..state()
    };
    assert_eq!(
        VehicleStateSample::from_state(&odd, 0, &clock).mode_str(),
        "MANUAL",
        "non-ASCII bytes are left out"
    );
}

#[tokio::test]
async fn a_service_that_admits_fewer_subscribers_than_configured_fails_the_start_by_name() {
    let cfg = Iceoryx2Config {
        service_prefix: prefix("clash"),
        ..Iceoryx2Config::default()
    };
    let name = service_name(&cfg.service_prefix, "v", POSE_SERVICE);
    // Another process made the pose service first, for one subscriber only.
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .expect("test node");
    let sn: ServiceName = name.as_str().try_into().expect("name");
    let _other = node
        .service_builder(&sn)
        .publish_subscribe::<PoseSample>()
        .max_subscribers(1)
        .create()
        .expect("the other service");
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let ctx = ActorCtx {
        name: NAME,
        bus,
        cancel: CancellationToken::new(),
        restarts: 0,
    };
    let err = run(ctx, cfg, "v".into()).await.expect_err("refused");
    let text = err.to_string();
    assert!(
        text.contains(&format!("cannot create or open iceoryx2 service `{name}`")),
        "{text}"
    );
}

#[test]
fn service_names_put_the_vehicle_between_prefix_and_kind() {
    assert_eq!(
        service_name("parcelgcs", "parcel1", POSE_SERVICE),
        "parcelgcs/parcel1/pose"
    );
    assert_eq!(
        service_name("lab/gcs", "craft 7", BATTERY_SERVICE),
        "lab/gcs/craft_7/battery"
    );
}
