use super::*;
use parcelgcs_protocols::mav::Encoder;
use parcelgcs_protocols::mav::common::TIMESYNC_DATA;

/// A TIMESYNC frame as system 1 encodes it: `tc1 = 0` is a request, `tc1 > 0` an answer.
fn timesync(tc1: i64) -> Vec<u8> {
    Encoder::new(1, 1, None).encode(
        &MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1,
            ts1: 5_000_000,
            ..Default::default()
        }),
        0,
    )
}

fn frame(direction: Direction, link: &str, bytes: Vec<u8>) -> MavlinkFrame {
    MavlinkFrame {
        link: link.into(),
        direction,
        system_id: 1,
        component_id: 1,
        msg_id: TIMESYNC_ID,
        bytes,
    }
}

#[test]
fn only_the_vehicles_timesync_requests_count_towards_its_window() {
    let mut framer = Framer::new(None);
    assert!(is_vehicle_timesync_request(
        &mut framer,
        &frame(Direction::In, "vehicle", timesync(0))
    ));
    // The vehicle's answer to our own request is not one of its samples.
    assert!(!is_vehicle_timesync_request(
        &mut framer,
        &frame(Direction::In, "vehicle", timesync(7_000_000))
    ));
    // Our own request going out, and a request from a routed ground station, neither.
    assert!(!is_vehicle_timesync_request(
        &mut framer,
        &frame(Direction::Out, "vehicle", timesync(0))
    ));
    assert!(!is_vehicle_timesync_request(
        &mut framer,
        &frame(Direction::In, "qgc", timesync(0))
    ));
    // Bytes that are no frame at all are not counted (and do not panic).
    assert!(!is_vehicle_timesync_request(
        &mut framer,
        &frame(Direction::In, "vehicle", vec![0xfd, 9, 0])
    ));
    // ... nor leave anything behind that spoils the next one.
    assert!(is_vehicle_timesync_request(
        &mut framer,
        &frame(Direction::In, "vehicle", timesync(0))
    ));
}
