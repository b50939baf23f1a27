use super::*;

fn state(mode: &str) -> VehicleState {
    VehicleState {
        system_id: 1,
        component_id: 1,
        armed: false,
        mode: mode.into(),
        custom_mode: 0,
        base_mode: 0,
        system_status: 3,
        autopilot: 12,
        vehicle_type: 2,
    }
}

#[tokio::test(start_paused = true)]
async fn a_typed_subscriber_receives_what_is_published_with_its_stamp() {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut sub = bus.subscribe::<VehicleState>();
    tokio::time::advance(std::time::Duration::from_millis(5)).await;
    let stamp = bus.publish(state("POSCTL"));
    let got = sub.recv().await.unwrap();
    assert_eq!(got.msg.mode, "POSCTL");
    assert_eq!(got.stamp_ns, stamp);
    assert!(
        stamp >= 5_000_000,
        "the stamp follows the (paused) tokio clock"
    );
}

#[tokio::test]
async fn topics_are_separate_channels() {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut states = bus.subscribe::<VehicleState>();
    bus.publish(StatusText {
        severity: 6,
        text: "hello".into(),
    });
    assert!(
        states.try_recv().is_none(),
        "a status text must not reach the state channel"
    );
}

#[tokio::test]
async fn a_lagging_subscriber_loses_the_oldest_and_counts_them_while_publish_never_waits() {
    let bus = Bus::new(
        Clock::new(),
        BusCapacity {
            per_topic: 4,
            firehose: 4,
        },
    );
    let mut sub = bus.subscribe::<StatusText>();
    let mut all = bus.subscribe_all();
    for i in 0..10 {
        bus.publish(StatusText {
            severity: 6,
            text: format!("{i}"),
        });
    }
    let first = sub.recv().await.unwrap();
    assert_eq!(
        first.msg.text, "6",
        "the 6 oldest of 10 were dropped with capacity 4"
    );
    assert_eq!(sub.lagged(), 6);
    let first_all = all.recv().await.unwrap();
    assert_eq!(first_all.topic(), "/vehicle/status_text");
    assert_eq!(all.lagged(), 6);
    assert_eq!(bus.firehose_drops(), 6);
}

#[tokio::test]
async fn the_firehose_carries_every_topic_with_its_schema() {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut all = bus.subscribe_all();
    bus.publish(state("OFFBOARD"));
    bus.publish(LogLine {
        level: "WARN".into(),
        target: "t".into(),
        message: "m".into(),
        file: None,
        line: None,
    });
    bus.publish(MavlinkFrame {
        link: "vehicle".into(),
        direction: Direction::Out,
        system_id: 255,
        component_id: 190,
        msg_id: 0,
        bytes: vec![0xfd, 1, 2],
    });
    let a = all.recv().await.unwrap();
    assert_eq!(a.topic(), "/vehicle/state");
    assert_eq!(a.schema().0, "parcelgcs.VehicleState");
    assert_eq!(a.to_json(0)["mode"], "OFFBOARD");
    let b = all.recv().await.unwrap();
    assert_eq!(b.schema().0, "foxglove.Log");
    assert_eq!(b.to_json(1_500_000_000)["timestamp"]["sec"], 1);
    assert_eq!(b.to_json(0)["level"], 3, "WARN is foxglove level 3");
    let c = all.recv().await.unwrap();
    assert_eq!(c.topic(), "/mavlink/out", "raw frames split by direction");
    assert_eq!(c.to_json(0)["bytes"], "/QEC");
    let schema: serde_json::Value = serde_json::from_str(&c.schema().1).unwrap();
    assert_eq!(schema["properties"]["bytes"]["contentEncoding"], "base64");
}

#[test]
fn every_topic_name_is_unique() {
    let mut names: Vec<_> = ALL_TOPICS.to_vec();
    names.sort();
    let n = names.len();
    names.dedup();
    assert_eq!(names.len(), n);
}
