//! Sans-IO tests of the SITL logic: messages in, messages out, simulated time as a parameter.

// PX4 offboard frame 8 (MAV_FRAME_BODY_NED) is deprecated in the common dialect but still used.
#![allow(deprecated)]

use super::logic::{SitlConfig, SitlVehicle, VisionSource};
use crate::fixtures::quad_x;
use crate::vehicle::FlightMode;
use parcelgcs_protocols::mav::common::*;

const GCS: (u8, u8) = (255, 190);

fn vehicle() -> SitlVehicle {
    SitlVehicle::new(&quad_x(), SitlConfig::default()).unwrap()
}

fn send(v: &mut SitlVehicle, m: MavMessage) -> Vec<MavMessage> {
    v.handle(GCS.0, GCS.1, &m)
}

fn command(v: &mut SitlVehicle, cmd: MavCmd, p: [f32; 7]) -> MavResult {
    let out = send(
        v,
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: cmd,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }),
    );
    out.iter()
        .find_map(|m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.result),
            _ => None,
        })
        .expect("every COMMAND_LONG is acknowledged")
}

fn target(mask: u16, x: f32, vx: f32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x,
        y: 0.0,
        z: -2.0,
        vx,
        vy: 0.0,
        vz: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

#[test]
fn the_heartbeat_carries_px4s_custom_mode_and_armed_flag() {
    let mut v = vehicle();
    let out = v.advance(0.01);
    let hb = out
        .iter()
        .find_map(|m| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
        .unwrap();
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    // AUTO.LOITER: main mode 4 in bits 16..24, sub mode 3 in bits 24..32.
    assert_eq!(hb.custom_mode, 0x0304_0000);
    assert!(
        hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );
    assert!(
        !hb.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    );
    assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);
}

#[test]
fn global_position_is_the_local_estimate_projected_about_the_simulated_home() {
    let mut v = vehicle();
    let out = v.advance(1.0);
    let g = out
        .iter()
        .rev()
        .find_map(|m| match m {
            MavMessage::GLOBAL_POSITION_INT(g) => Some(g.clone()),
            _ => None,
        })
        .expect("GLOBAL_POSITION_INT is streamed");
    // On the ground at the origin: home's latitude/longitude, 488 m AMSL; before arming home is
    // the local origin on the ground, and the IMU sits on the 8 cm parcel.
    assert!((g.lat - 473_977_420).abs() <= 2, "lat {}", g.lat);
    assert!((g.lon - 85_455_940).abs() <= 2, "lon {}", g.lon);
    assert!(
        (g.relative_alt - 78).abs() < 10,
        "relative_alt {} mm",
        g.relative_alt
    );
    assert_eq!(g.alt - g.relative_alt, 488_000);
}

#[test]
fn arming_before_a_local_position_is_temporarily_rejected_with_a_reason() {
    let mut v = vehicle();
    let out = send(
        &mut v,
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    assert!(out.iter().any(|m| matches!(m, MavMessage::STATUSTEXT(_))));
    assert!(out.iter().any(|m| matches!(m,
        MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_TEMPORARILY_REJECTED)));
    v.advance(1.0);
    assert_eq!(
        command(
            &mut v,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(v.sim().status().armed);
}

#[test]
fn do_set_mode_maps_px4_main_and_sub_modes() {
    let mut v = vehicle();
    v.advance(1.0);
    // AUTO.LAND (4, 6) and back to POSCTL (3, 0), which holds.
    assert_eq!(
        command(
            &mut v,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 6.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(v.sim().status().mode, FlightMode::Land);
    assert_eq!(
        command(
            &mut v,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(v.sim().status().mode, FlightMode::Hold);
    // ACRO (5) is not flown here.
    assert_eq!(
        command(
            &mut v,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    // AUTO.MISSION without a mission is refused.
    assert_eq!(
        command(
            &mut v,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
}

#[test]
fn offboard_needs_a_stream_faster_than_two_hertz() {
    let mut v = vehicle();
    v.advance(1.0);
    let offboard = [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    // One setpoint per second: 1 Hz is not proof of life.
    for _ in 0..3 {
        send(&mut v, target(0b1101_1111_1000, 0.0, 0.0));
        v.advance(1.0);
    }
    assert_eq!(
        command(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, offboard),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    for _ in 0..5 {
        send(&mut v, target(0b1101_1111_1000, 0.0, 0.0));
        v.advance(0.1);
    }
    assert_eq!(
        command(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, offboard),
        MavResult::MAV_RESULT_ACCEPTED
    );
}

#[test]
fn type_mask_groups_select_position_velocity_or_neither() {
    use crate::vehicle::OffboardSetpoint;
    let mut v = vehicle();
    v.advance(0.1);
    let last = |v: &SitlVehicle| v.sim().vehicle().offboard_setpoint();
    // Position only (velocity, acceleration, yaw rate ignored).
    send(&mut v, target(0b1101_1111_1000, 3.0, 9.0));
    let Some(OffboardSetpoint::Trajectory(t)) = last(&v) else {
        panic!("no setpoint")
    };
    assert_eq!(t.position_ned_m.x, 3.0);
    assert!(
        t.velocity_ned_m_s.x.is_nan(),
        "ignored velocity must be unset"
    );
    // Velocity only.
    send(&mut v, target(0b1101_1100_0111, 3.0, 9.0));
    let Some(OffboardSetpoint::Trajectory(t)) = last(&v) else {
        panic!("no setpoint")
    };
    assert!(t.position_ned_m.x.is_nan());
    assert_eq!(t.velocity_ned_m_s.x, 9.0);
    // One ignored bit in a triple drops the whole triple, as PX4 does: x ignored → no position.
    send(&mut v, target(0b1101_1111_1001, 3.0, 9.0));
    // Everything ignored is not a setpoint: the previous one (velocity) stays.
    let Some(OffboardSetpoint::Trajectory(t)) = last(&v) else {
        panic!("no setpoint")
    };
    assert_eq!(t.velocity_ned_m_s.x, 9.0);
}

#[test]
fn set_attitude_target_gives_attitude_or_rate_setpoints() {
    use crate::vehicle::OffboardSetpoint;
    let mut v = vehicle();
    v.advance(0.1);
    let msg = |mask: u8, q: [f32; 4], thrust: f32| {
        MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            q,
            body_roll_rate: 0.5,
            body_pitch_rate: -0.25,
            body_yaw_rate: 0.1,
            thrust,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(mask),
            ..Default::default()
        })
    };
    // Attitude (rates ignored).
    send(&mut v, msg(0b0000_0111, [1.0, 0.0, 0.0, 0.0], 0.6));
    assert!(matches!(
        v.sim().vehicle().offboard_setpoint(),
        Some(OffboardSetpoint::Attitude { thrust, .. }) if (thrust - 0.6).abs() < 1e-6
    ));
    // Rates (attitude ignored, yaw rate ignored too).
    send(&mut v, msg(0b1000_0100, [0.0; 4], 0.5));
    let Some(OffboardSetpoint::Rates {
        rates_frd_rad_s: r,
        thrust,
    }) = v.sim().vehicle().offboard_setpoint()
    else {
        panic!("expected a rate setpoint")
    };
    assert_eq!((r.x, r.y, r.z), (0.5, -0.25, 0.0));
    assert!((thrust - 0.5).abs() < 1e-6);
    // A zero quaternion is not an attitude.
    let out = send(&mut v, msg(0b0000_0111, [0.0; 4], 0.5));
    assert!(matches!(out.first(), Some(MavMessage::STATUSTEXT(_))));
}

#[test]
fn int32_parameters_travel_bytewise_and_wrong_types_are_refused() {
    let mut v = vehicle();
    let set = |name: &str, value: f32, kind: MavParamType| {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: kind,
        })
    };
    let four = f32::from_ne_bytes(4i32.to_ne_bytes());
    let out = send(
        &mut v,
        set("COM_OBL_RC_ACT", four, MavParamType::MAV_PARAM_TYPE_INT32),
    );
    let MavMessage::PARAM_VALUE(pv) = &out[0] else {
        panic!("expected PARAM_VALUE, got {out:?}")
    };
    assert_eq!(i32::from_ne_bytes(pv.param_value.to_ne_bytes()), 4);
    assert_eq!(pv.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(v.sim().params().int("COM_OBL_RC_ACT"), 4);
    let out = send(
        &mut v,
        set("COM_OBL_RC_ACT", 3.0, MavParamType::MAV_PARAM_TYPE_REAL32),
    );
    assert!(
        matches!(out[0], MavMessage::STATUSTEXT(_)),
        "type mismatch must be refused"
    );
    assert_eq!(v.sim().params().int("COM_OBL_RC_ACT"), 4);
}

#[test]
fn timesync_requests_are_answered_with_the_vehicle_clock() {
    let mut v = vehicle();
    v.advance(0.5);
    let out = send(
        &mut v,
        MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: 123_456,
            target_system: 1,
            target_component: 1,
        }),
    );
    let MavMessage::TIMESYNC(t) = &out[0] else {
        panic!("no answer")
    };
    assert_eq!(t.ts1, 123_456);
    assert_eq!(t.tc1, 500_000_000, "tc1 is the vehicle's boot time in ns");
}

#[test]
fn external_odometry_before_timesync_converges_is_stamped_on_arrival() {
    let config = SitlConfig {
        vision: VisionSource::External,
        ..SitlConfig::default()
    };
    let mut v = SitlVehicle::new(&quad_x(), config).unwrap();
    v.advance(0.2);
    assert!(!v.sim().estimate().position_valid);
    for k in 0..30u64 {
        // The sender's clock is wildly off (1e12 µs): without a converged TIMESYNC PX4 uses the
        // arrival time, so the samples are still fused.
        send(
            &mut v,
            MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: 1_000_000_000_000 + k * 20_000,
                x: 1.0,
                y: 2.0,
                z: -0.078,
                q: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            }),
        );
        v.advance(0.02);
    }
    let e = v.sim().estimate();
    assert!(e.position_valid);
    assert!((e.position_ned_m.x - 1.0).abs() < 0.05 && (e.position_ned_m.y - 2.0).abs() < 0.05);
}

#[test]
fn a_mission_upload_is_requested_item_by_item_and_acknowledged() {
    let mut v = vehicle();
    let out = send(
        &mut v,
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 2,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    assert!(matches!(&out[0], MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0));
    let item = |seq: u16, cmd: MavCmd| {
        MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            seq,
            command: cmd,
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            x: 10_000,
            y: 0,
            z: -2.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    // Out of order: the vehicle asks for item 0 again.
    let out = send(&mut v, item(1, MavCmd::MAV_CMD_NAV_WAYPOINT));
    assert!(matches!(&out[0], MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0));
    let out = send(&mut v, item(0, MavCmd::MAV_CMD_NAV_WAYPOINT));
    assert!(matches!(&out[0], MavMessage::MISSION_REQUEST_INT(r) if r.seq == 1));
    let out = send(&mut v, item(1, MavCmd::MAV_CMD_NAV_LAND));
    assert!(matches!(&out[0],
        MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED));
    assert_eq!(v.sim().vehicle().mission().len(), 2);
    // An unsupported command refuses the whole upload.
    send(
        &mut v,
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 1,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    let out = send(&mut v, item(0, MavCmd::MAV_CMD_DO_SET_SERVO));
    assert!(matches!(&out[0],
        MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_UNSUPPORTED));
    assert_eq!(
        v.sim().vehicle().mission().len(),
        2,
        "a refused upload keeps the old mission"
    );
}

#[test]
fn once_timesync_converges_odometry_stamps_are_mapped_into_the_vehicle_clock() {
    let config = SitlConfig {
        vision: VisionSource::External,
        ..SitlConfig::default()
    };
    let mut v = SitlVehicle::new(&quad_x(), config).unwrap();
    // The companion's clock runs 5 s ahead of the vehicle's.
    let offset_us: u64 = 5_000_000;
    send(&mut v, MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    let mut answered = 0;
    let mut fused_before = 0;
    // 1 ms steps so each answer comes back well inside PX4's 10 ms round-trip limit.
    for step in 0..70_000u64 {
        for m in v.advance(0.001) {
            if let MavMessage::TIMESYNC(t) = m
                && t.tc1 == 0
            {
                // Answer at once: tc1 is the companion's clock in ns.
                let tc1 = t.ts1 + (offset_us as i64) * 1000;
                send(
                    &mut v,
                    MavMessage::TIMESYNC(TIMESYNC_DATA {
                        tc1,
                        ts1: t.ts1,
                        target_system: 1,
                        target_component: 1,
                    }),
                );
                answered += 1;
            }
        }
        if step == 69_000 {
            fused_before = v.sim().vehicle().estimator().counters().fused;
        }
        if step >= 69_000 && step % 20 == 0 {
            // A pose sampled now, stamped in the companion's clock.
            let now = v.sim().time_us();
            send(
                &mut v,
                MavMessage::ODOMETRY(ODOMETRY_DATA {
                    time_usec: now + offset_us,
                    x: 0.5,
                    y: -0.5,
                    z: -0.078,
                    q: [1.0, 0.0, 0.0, 0.0],
                    ..Default::default()
                }),
            );
        }
    }
    assert!(
        answered >= 500,
        "PX4 converges after 500 samples; only {answered} exchanged"
    );
    let c = v.sim().vehicle().estimator().counters();
    assert!(
        c.fused > fused_before,
        "mapped samples must be fused: {c:?}"
    );
    assert_eq!(
        c.dropped_stale, 0,
        "a correctly mapped stamp is never stale: {c:?}"
    );
    let e = v.sim().estimate();
    assert!(e.position_valid);
    assert!(
        (e.position_ned_m.x - 0.5).abs() < 0.05,
        "{:?}",
        e.position_ned_m
    );
    assert!(v.timesync_converged());
    // The mapping is really in use: a pose stamped 300 ms in the past lands 190 ms behind the
    // 110 ms horizon and is never fused (on arrival time it would have been).
    let now = v.sim().time_us();
    send(
        &mut v,
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: now + offset_us - 300_000,
            x: 0.5,
            y: -0.5,
            z: -0.078,
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }),
    );
    v.advance(0.2);
    assert_eq!(v.sim().vehicle().estimator().counters().dropped_stale, 1);
}

#[test]
fn a_long_non_ascii_parameter_name_is_refused_without_panicking() {
    let mut v = vehicle();
    let name = "ÄÖÜ_ÄÖÜ_ÄÖÜ_ÄÖÜ_ÄÖÜ_ÄÖÜ_ÄÖÜ_ÄÖÜ";
    let mut id = [0u8; 16];
    for (d, b) in id.iter_mut().zip(name.as_bytes()) {
        *d = *b;
    }
    let out = send(
        &mut v,
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 1.0,
            target_system: 1,
            target_component: 1,
            param_id: id.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }),
    );
    assert!(matches!(out.first(), Some(MavMessage::STATUSTEXT(_))));
    assert_eq!(super::logic::fit50("é".repeat(30).as_str()).len(), 50);
}

mod robustness {
    use super::*;
    use proptest::prelude::*;

    fn any_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            Just(f32::NAN),
            Just(f32::INFINITY),
            Just(f32::NEG_INFINITY),
            Just(f32::MAX),
            -1e6f32..1e6f32,
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Any numbers in commands, setpoints, parameters and mission items: no panic, and the
        /// simulation keeps a finite state.
        #[test]
        fn hostile_values_never_panic_or_poison_the_state(
            p in proptest::array::uniform7(any_f32()),
            sp in proptest::array::uniform6(any_f32()),
            mask in any::<u16>(),
            cmd in 0usize..6,
            index in any::<i16>(),
            seq in any::<u16>(),
        ) {
            let mut v = vehicle();
            v.advance(0.5);
            let command = [
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                MavCmd::MAV_CMD_NAV_LAND,
                MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
                MavCmd::MAV_CMD_DO_SET_SERVO,
            ][cmd];
            v.handle(255, 190, &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p[0], param2: p[1], param3: p[2], param4: p[3],
                param5: p[4], param6: p[5], param7: p[6],
                command, target_system: 1, target_component: 1, confirmation: 0,
            }));
            for _ in 0..5 {
                v.handle(255, 190, &MavMessage::SET_POSITION_TARGET_LOCAL_NED(
                    SET_POSITION_TARGET_LOCAL_NED_DATA {
                        x: sp[0], y: sp[1], z: sp[2], vx: sp[3], vy: sp[4], vz: sp[5],
                        yaw: p[0], yaw_rate: p[1],
                        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
                        target_system: 1, target_component: 1,
                        coordinate_frame: if mask & 1 == 0 {
                            MavFrame::MAV_FRAME_LOCAL_NED
                        } else {
                            MavFrame::MAV_FRAME_BODY_NED
                        },
                        ..Default::default()
                    }));
                v.advance(0.05);
            }
            v.handle(255, 190, &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: 1.0, param2: 6.0, command: MavCmd::MAV_CMD_DO_SET_MODE,
                target_system: 1, target_component: 1, ..Default::default()
            }));
            v.handle(255, 190, &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: index, target_system: 1, target_component: 1, param_id: "MPC_XY_P".into(),
            }));
            v.handle(255, 190, &MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: p[2], target_system: 1, target_component: 1,
                param_id: "MPC_XY_P".into(), param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }));
            v.handle(255, 190, &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq, target_system: 1, target_component: 1, ..Default::default()
            }));
            v.advance(1.0);
            let t = v.sim().truth();
            prop_assert!(t.position_ned_m.iter().all(|x| x.is_finite()));
            prop_assert!(t.attitude.coords.iter().all(|x| x.is_finite()));
        }
    }
}
