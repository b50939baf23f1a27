//! iceoryx2 interop: the daemon's iceoryx2 actor publishes mocap poses from the bus, and the
//! Python iceoryx2 0.10 binding in another process (tests/python/iox_subscriber.py, its
//! `ctypes` layout written from the table in actors/src/iox/samples.rs) reads them field by
//! field. The reader's layout is also compared with the Rust struct's offsets, so the doc, the
//! Rust type and a foreign reader agree.

use std::mem::{align_of, offset_of, size_of};

use parcelgcs_actors::bus::MocapPose;
use parcelgcs_actors::iox::{self, PoseSample};
use parcelgcs_actors::supervisor::ActorCtx;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::Iceoryx2Config;
use parcelgcs_tests::Peer;
use tokio_util::sync::CancellationToken;

fn pose(i: i32) -> MocapPose {
    MocapPose {
        body: "parcel".into(),
        body_id: 3,
        frame_number: 500 + i,
        capture_ns: 1_000_000_000 + 16_666_667 * i as u64,
        latency_ns: 3_500_000 + i as u64,
        position_ned_m: [0.1 * i as f64, -0.5, -1.25 - 0.01 * i as f64],
        orientation_xyzw: [0.0, 0.0, 0.199_367_934, 0.979_924_705],
        mean_error_m: 0.000_25,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_python_iceoryx2_subscriber_reads_the_daemons_pose_samples_with_the_same_layout() {
    let cfg = Iceoryx2Config {
        // A name no other test run uses: /dev/shm is shared by every process of the machine.
        service_prefix: format!("parcelgcs-it/{}", std::process::id()),
        ..Iceoryx2Config::default()
    };
    let service = iox::service_name(&cfg.service_prefix, "parcel1", iox::POSE_SERVICE);
    let count = 5;
    let mut reader = Peer::start(
        "iox_subscriber.py",
        &[
            &service,
            &count.to_string(),
            &cfg.history_size.to_string(),
            &cfg.subscriber_buffer.to_string(),
            &cfg.max_subscribers.to_string(),
            &iox::MAX_PUBLISHERS.to_string(),
        ],
    );
    let layout = reader.wait_event("layout").await;
    assert_eq!(layout["size"], size_of::<PoseSample>());
    assert_eq!(layout["align"], align_of::<PoseSample>());
    let offsets = &layout["offsets"];
    for (field, offset) in [
        ("capture_wall_ns", offset_of!(PoseSample, capture_wall_ns)),
        ("capture_mono_ns", offset_of!(PoseSample, capture_mono_ns)),
        ("latency_ns", offset_of!(PoseSample, latency_ns)),
        ("position_ned_m", offset_of!(PoseSample, position_ned_m)),
        ("orientation_xyzw", offset_of!(PoseSample, orientation_xyzw)),
        ("mean_error_m", offset_of!(PoseSample, mean_error_m)),
        ("frame_number", offset_of!(PoseSample, frame_number)),
        ("body_id", offset_of!(PoseSample, body_id)),
    ] {
        assert_eq!(offsets[field], offset, "{field}");
    }
    reader.wait_event("ready").await;

    let clock = Clock::new();
    let bus = Bus::new(clock, BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: iox::NAME,
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let actor = tokio::spawn(iox::run(ctx, cfg, "parcel1".into()));
    for i in 0..count {
        bus.publish(pose(i));
    }
    let mut poses = Vec::new();
    while poses.len() < count as usize {
        let event = reader.next().await;
        assert_ne!(event["event"], "timeout", "the reader gave up: {event}");
        if event["event"] == "pose" {
            poses.push(event);
        }
    }
    for (i, got) in poses.iter().enumerate() {
        let want = pose(i as i32);
        assert_eq!(got["frame_number"], want.frame_number, "in order");
        assert_eq!(got["body_id"], want.body_id);
        assert_eq!(got["capture_mono_ns"], want.capture_ns);
        assert_eq!(got["capture_wall_ns"], clock.wall_ns(want.capture_ns));
        assert_eq!(got["latency_ns"], want.latency_ns);
        assert_eq!(
            got["position_ned_m"],
            serde_json::json!(want.position_ned_m)
        );
        assert_eq!(
            got["orientation_xyzw"],
            serde_json::json!(want.orientation_xyzw)
        );
        assert_eq!(got["mean_error_m"], want.mean_error_m);
    }
    reader.wait_event("done").await;
    reader.finish().await;
    cancel.cancel();
    actor.await.expect("actor task").expect("actor ran");
}
