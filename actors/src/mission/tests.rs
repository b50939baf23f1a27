#![allow(deprecated)]

use parcelgcs_protocols::mav::common::{
    MISSION_ACK_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_REACHED_DATA, MISSION_REQUEST_INT_DATA,
    MavCmd, MavFrame, MavMessage, MavMissionResult, MavMissionType,
};

use super::logic::{Follower, MissionError, Progress, Target, Transaction};
use super::plan::{Home, destination, offset_ne_m, paper_outdoor_mission};

const MS: u64 = 1_000_000;
const TARGET: Target = Target {
    system: 1,
    component: 1,
};
const HOME: Home = Home {
    lat_deg: 47.397742,
    lon_deg: 8.545594,
    alt_msl_m: 488.0,
};

fn request(seq: u16) -> MavMessage {
    MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
        seq,
        target_system: 255,
        target_component: 190,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    })
}

fn ack(result: MavMissionResult) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 255,
        target_component: 190,
        mavtype: result,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        ..Default::default()
    })
}

#[test]
fn the_paper_mission_is_takeoff_50_m_at_16_degrees_back_and_land_at_home() {
    let items = paper_outdoor_mission(&HOME);
    let commands: Vec<MavCmd> = items.iter().map(|i| i.command).collect();
    assert_eq!(
        commands,
        vec![
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            MavCmd::MAV_CMD_NAV_LAND
        ]
    );
    assert!(
        items
            .iter()
            .all(|i| i.frame == MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    );
    assert_eq!(items[1].z, 5.0, "the leg is flown at 5 m");
    let (n, e) = offset_ne_m(
        &HOME,
        f64::from(items[1].x) * 1e-7,
        f64::from(items[1].y) * 1e-7,
    );
    let dist = n.hypot(e);
    let bearing = e.atan2(n).to_degrees();
    assert!((dist - 50.0).abs() < 0.02, "50 m out: {dist}");
    assert!((bearing - 16.0).abs() < 0.01, "bearing 16°: {bearing}");
    // Back and land over home, to the 1e-7° resolution of the frame (1 cm).
    for i in &items[2..] {
        let (n, e) = offset_ne_m(&HOME, f64::from(i.x) * 1e-7, f64::from(i.y) * 1e-7);
        assert!(n.hypot(e) < 0.02);
    }
    let (lat, lon) = destination(&HOME, 0.0, 123.0);
    assert!((lat - HOME.lat_deg).abs() < 1e-12 && (lon - HOME.lon_deg).abs() < 1e-12);
}

#[test]
fn an_upload_answers_each_request_and_ends_with_the_accepted_ack() {
    let (mut t, first) =
        Transaction::upload(TARGET, paper_outdoor_mission(&HOME), 1500 * MS, 5, 0).unwrap();
    let MavMessage::MISSION_COUNT(c) = first else {
        panic!("the upload opens with MISSION_COUNT")
    };
    assert_eq!((c.count, c.target_system), (4, 1));
    for seq in 0..4 {
        let Some(MavMessage::MISSION_ITEM_INT(it)) = t.on_message(&request(seq), 10 * MS) else {
            panic!("item {seq} is sent when asked")
        };
        assert_eq!((it.seq, it.target_system, it.target_component), (seq, 1, 1));
    }
    assert!(t.result().is_none());
    t.on_message(&ack(MavMissionResult::MAV_MISSION_ACCEPTED), 20 * MS);
    assert_eq!(t.result(), Some(&Ok(())));
    assert_eq!(
        t.deadline(),
        None,
        "a finished transaction waits for nothing"
    );
}

#[test]
fn silence_repeats_the_last_message_then_gives_up_after_the_retries() {
    let (mut t, _) =
        Transaction::upload(TARGET, paper_outdoor_mission(&HOME), 1000 * MS, 2, 0).unwrap();
    assert!(t.tick(999 * MS).is_none(), "not before the timeout");
    assert!(matches!(
        t.tick(1000 * MS),
        Some(MavMessage::MISSION_COUNT(_))
    ));
    t.on_message(&request(0), 1500 * MS);
    // The item asked for is what is repeated now, with a fresh retry budget.
    assert!(matches!(t.tick(2500 * MS), Some(MavMessage::MISSION_ITEM_INT(i)) if i.seq == 0));
    assert!(matches!(t.tick(3500 * MS), Some(MavMessage::MISSION_ITEM_INT(i)) if i.seq == 0));
    assert!(t.tick(4500 * MS).is_none());
    assert_eq!(
        t.result(),
        Some(&Err(MissionError::Timeout { attempts: 3 }))
    );
}

#[test]
fn a_refusing_ack_or_an_out_of_range_request_ends_the_upload_with_the_reason() {
    let (mut t, _) = Transaction::upload(TARGET, paper_outdoor_mission(&HOME), MS, 5, 0).unwrap();
    t.on_message(&ack(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME), 0);
    assert_eq!(
        t.result(),
        Some(&Err(MissionError::Refused {
            result: "MAV_MISSION_UNSUPPORTED_FRAME".into()
        }))
    );
    let (mut t, _) = Transaction::upload(TARGET, paper_outdoor_mission(&HOME), MS, 5, 0).unwrap();
    assert!(t.on_message(&request(7), 0).is_none());
    assert_eq!(
        t.result(),
        Some(&Err(MissionError::BadRequest { seq: 7, count: 4 }))
    );
}

#[test]
fn a_clear_is_retried_until_acked() {
    let (mut t, first) = Transaction::clear(TARGET, 100 * MS, 3, 0);
    assert!(matches!(first, MavMessage::MISSION_CLEAR_ALL(_)));
    assert!(matches!(
        t.tick(100 * MS),
        Some(MavMessage::MISSION_CLEAR_ALL(_))
    ));
    t.on_message(&ack(MavMissionResult::MAV_MISSION_ACCEPTED), 150 * MS);
    assert_eq!(t.result(), Some(&Ok(())));
}

#[test]
fn the_follower_reports_changes_of_current_and_each_reached_item_once() {
    let mut f = Follower::new(4);
    let cur = |seq| {
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq,
            ..Default::default()
        })
    };
    let reached = |seq| MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq });
    assert_eq!(f.on_message(&cur(0)), vec![Progress::Current(0)]);
    assert!(
        f.on_message(&cur(0)).is_empty(),
        "1 Hz repeats are not news"
    );
    assert_eq!(f.on_message(&reached(0)), vec![Progress::Reached(0)]);
    assert!(f.on_message(&reached(0)).is_empty());
    assert_eq!(
        f.on_message(&reached(3)),
        vec![Progress::Reached(3), Progress::Finished]
    );
    assert_eq!(f.reached(), &[0, 3]);
}
