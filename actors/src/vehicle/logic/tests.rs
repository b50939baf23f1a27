use super::*;
use parcelgcs_protocols::mav::common::COMMAND_ACK_DATA;
use parcelgcs_protocols::mav::{Encoder, Framer};

fn frame_from(sys: u8, msg: &MavMessage) -> Frame {
    let mut enc = Encoder::new(sys, 1, None);
    let bytes = enc.encode(msg, 0);
    Framer::new(None).decode_datagram(&bytes).remove(0).unwrap()
}

fn px4_heartbeat(custom_mode: u32, armed: bool) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn ack(cmd: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: cmd,
        result,
        ..COMMAND_ACK_DATA::default()
    })
}

fn sends(out: &[Output]) -> Vec<&MavMessage> {
    out.iter()
        .filter_map(|o| {
            if let Output::Send(m) = o {
                Some(m)
            } else {
                None
            }
        })
        .collect()
}

fn arm() -> CommandRequest {
    CommandRequest {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        params: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        requested_by: "test".into(),
    }
}

#[test]
fn heartbeats_go_out_once_a_second() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    let n = |out: Vec<Output>| {
        sends(&out)
            .iter()
            .filter(|m| matches!(m, MavMessage::HEARTBEAT(_)))
            .count()
    };
    assert_eq!(n(l.tick(0)), 1);
    assert_eq!(n(l.tick(500 * MS)), 0);
    assert_eq!(n(l.tick(1000 * MS)), 1);
    let Output::Send(MavMessage::HEARTBEAT(hb)) = &l.tick(2000 * MS)[0] else {
        panic!()
    };
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_GCS);
}

#[test]
fn the_link_comes_up_on_an_autopilot_heartbeat_and_goes_down_after_the_timeout() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    let out = l.on_frame(
        &frame_from(1, &px4_heartbeat(Px4Mode::Offboard.custom_mode(), true)),
        0,
    );
    assert!(matches!(
        &out[0],
        Output::Publish(Publish::Link(LinkEvent { up: true, .. }))
    ));
    let Output::Publish(Publish::State(s)) = &out[1] else {
        panic!("{out:?}")
    };
    assert_eq!(s.mode, "OFFBOARD");
    assert!(s.armed);
    assert_eq!(l.next_deadline(), 0, "heartbeat due now");
    l.tick(0);
    let downs = |out: &[Output]| {
        out.iter().any(|o| {
            matches!(
                o,
                Output::Publish(Publish::Link(LinkEvent { up: false, .. }))
            )
        })
    };
    assert!(!downs(&l.tick(2999 * MS)));
    assert!(downs(&l.tick(3000 * MS)));
    assert!(!downs(&l.tick(4000 * MS)), "down is reported once");
}

#[test]
fn heartbeats_of_other_systems_and_of_gcs_components_do_not_keep_the_link_up() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    assert!(
        l.on_frame(&frame_from(2, &px4_heartbeat(0, false)), 0)
            .is_empty()
    );
    assert!(l.on_frame(&frame_from(1, &gcs_heartbeat()), 0).is_empty());
    assert!(!l.is_up());
}

#[test]
fn a_timesync_request_is_answered_at_once_with_its_ts1() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    let req = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 777,
        ..Default::default()
    });
    let out = l.on_frame(&frame_from(1, &req), 5_000);
    let [Output::Send(MavMessage::TIMESYNC(ts))] = out.as_slice() else {
        panic!("{out:?}")
    };
    assert_eq!((ts.tc1, ts.ts1), (5_000, 777));
}

#[test]
fn our_timesync_exchange_estimates_the_vehicle_offset() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    let out = l.tick(1_000_000);
    let ts1 = sends(&out)
        .iter()
        .find_map(|m| {
            if let MavMessage::TIMESYNC(t) = m {
                Some(t.ts1)
            } else {
                None
            }
        })
        .unwrap();
    // The vehicle's clock is 10 s ahead; 1 ms each way.
    let answer = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: ts1 + 1_000_000 + 10_000_000_000,
        ts1,
        ..Default::default()
    });
    let out = l.on_frame(&frame_from(1, &answer), 3_000_000);
    let Some(Output::Publish(Publish::Timesync(est))) = out.first() else {
        panic!("{out:?}")
    };
    assert_eq!(est.offset_ns, 10_000_000_000);
    assert_eq!(est.rtt_ns, 2_000_000);
    assert!(!est.converged);
}

#[test]
fn a_command_is_retried_until_acked_and_the_outcome_names_the_attempts() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    let out = l.command(7, arm(), 0);
    let [Output::Send(MavMessage::COMMAND_LONG(c))] = out.as_slice() else {
        panic!()
    };
    assert_eq!((c.confirmation, c.param1), (0, 1.0));
    let retry = l.tick(1000 * MS);
    let c = sends(&retry)
        .into_iter()
        .find_map(|m| {
            if let MavMessage::COMMAND_LONG(c) = m {
                Some(c.clone())
            } else {
                None
            }
        })
        .unwrap();
    assert_eq!(c.confirmation, 1, "a re-send increments confirmation");
    let out = l.on_frame(
        &frame_from(
            1,
            &ack(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_ACCEPTED,
            ),
        ),
        1100 * MS,
    );
    let reply = out.iter().find_map(|o| {
        if let Output::Reply(7, r) = o {
            Some(r)
        } else {
            None
        }
    });
    assert_eq!(reply.unwrap().result, "accepted");
    assert_eq!(reply.unwrap().attempts, 2);
}

#[test]
fn a_denied_command_is_reported_as_denied_not_retried() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    l.command(1, arm(), 0);
    let out = l.on_frame(
        &frame_from(
            1,
            &ack(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_DENIED,
            ),
        ),
        10 * MS,
    );
    assert!(
        out.iter()
            .any(|o| matches!(o, Output::Reply(1, r) if r.result == "denied"))
    );
    assert!(
        sends(&l.tick(5000 * MS))
            .iter()
            .all(|m| !matches!(m, MavMessage::COMMAND_LONG(_)))
    );
}

#[test]
fn a_command_never_acked_times_out_after_its_retries() {
    let p = LinkParams {
        command_retries: 2,
        ..LinkParams::default()
    };
    let mut l = LinkLogic::new(p, 0);
    l.command(3, arm(), 0);
    let mut sent = 1;
    let mut outcome = None;
    for k in 1..=5u64 {
        for o in l.tick(k * 1000 * MS) {
            match o {
                Output::Send(MavMessage::COMMAND_LONG(_)) => sent += 1,
                Output::Reply(3, r) => outcome = Some(r),
                _ => {}
            }
        }
    }
    assert_eq!(sent, 3, "one send plus two retries");
    let r = outcome.unwrap();
    assert_eq!((r.result.as_str(), r.attempts), ("timeout", 3));
}

#[test]
fn in_progress_extends_the_wait_without_a_resend() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    l.command(1, arm(), 0);
    l.on_frame(
        &frame_from(
            1,
            &ack(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_IN_PROGRESS,
            ),
        ),
        900 * MS,
    );
    assert!(
        sends(&l.tick(1000 * MS))
            .iter()
            .all(|m| !matches!(m, MavMessage::COMMAND_LONG(_)))
    );
}

#[test]
fn a_second_request_of_the_same_command_waits_for_the_first() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    l.command(1, arm(), 0);
    assert!(l.command(2, arm(), 0).is_empty(), "queued, not sent");
    let out = l.on_frame(
        &frame_from(
            1,
            &ack(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_ACCEPTED,
            ),
        ),
        10 * MS,
    );
    assert!(out.iter().any(|o| matches!(o, Output::Reply(1, _))));
    assert!(
        out.iter()
            .any(|o| matches!(o, Output::Send(MavMessage::COMMAND_LONG(_))))
    );
}

#[test]
fn telemetry_is_converted_to_si_units() {
    let mut l = LinkLogic::new(LinkParams::default(), 0);
    let g = MavMessage::GLOBAL_POSITION_INT(
        parcelgcs_protocols::mav::common::GLOBAL_POSITION_INT_DATA {
            lat: 465_190_000,
            lon: 65_660_000,
            alt: 400_500,
            relative_alt: 5_000,
            hdg: u16::MAX,
            ..Default::default()
        },
    );
    let out = l.on_frame(&frame_from(1, &g), 0);
    let [Output::Publish(Publish::GlobalPosition(p))] = out.as_slice() else {
        panic!()
    };
    assert!((p.lat_deg - 46.519).abs() < 1e-9);
    assert_eq!(p.relative_alt_m, 5.0);
    assert_eq!(p.heading_deg, None);
}
