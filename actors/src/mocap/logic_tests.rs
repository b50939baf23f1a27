use super::*;
use parcelgcs_protocols::natnet::{
    ConnectionInfo, FrameParams, RigidBody, RigidBodyDescription, encode_frame, encode_model_def,
    encode_server_info,
};

const CLOCK_HZ: u64 = 10_000_000;

fn config(rigid_body: &str) -> MocapConfig {
    MocapConfig {
        rigid_body: rigid_body.into(),
        mode: MocapMode::Unicast,
        ..MocapConfig::default()
    }
}

fn logic(rigid_body: &str) -> MocapLogic {
    MocapLogic::new(MocapParams::from_config(&config(rigid_body), 1, 1), 0)
}

fn server_info() -> Vec<u8> {
    let mut b = Vec::new();
    encode_server_info(
        &ServerInfo {
            app_name: "Motive".into(),
            app_version: Version::new(3, 1, 0, 0),
            natnet_version: Version::V4_1,
            connection: Some(ConnectionInfo {
                clock_frequency_hz: CLOCK_HZ,
                data_port: 1511,
                multicast: false,
                multicast_group: Ipv4Addr::new(239, 255, 42, 99),
            }),
        },
        &mut b,
    )
    .unwrap();
    b
}

use std::net::Ipv4Addr;

fn model_def() -> Vec<u8> {
    let mut b = Vec::new();
    let rb = |name: &str, id| RigidBodyDescription {
        name: name.into(),
        id,
        parent_id: -1,
        offset: [0.0; 3],
        orientation: None,
        markers: Vec::new(),
    };
    encode_model_def(
        &ModelDef {
            marker_sets: Vec::new(),
            rigid_bodies: vec![rb("other", 1), rb("parcel", 7)],
            skeletons: Vec::new(),
            skipped: Vec::new(),
        },
        Version::V4_1,
        &mut b,
    )
    .unwrap();
    b
}

/// A 4.1 frame with body 7 at `pos`/`q`, exposure 3 ms before transmit.
fn frame(number: i32, pos: [f32; 3], q: [f32; 4], tracked: bool) -> Vec<u8> {
    let transmit = 1_000_000_000u64;
    let f = FrameOfData {
        frame_number: number,
        rigid_bodies: vec![
            RigidBody {
                id: 1,
                position: [9.0; 3],
                orientation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 0.0,
                params: 1,
            },
            RigidBody {
                id: 7,
                position: pos,
                orientation: q,
                mean_error: 0.0004,
                params: u16::from(tracked),
            },
        ],
        camera_mid_exposure_ticks: transmit - 30_000,
        camera_data_received_ticks: transmit - 10_000,
        transmit_ticks: transmit,
        params: FrameParams(0),
        ..FrameOfData::default()
    };
    let mut b = Vec::new();
    encode_frame(&f, Version::V4_1, &mut b).unwrap();
    b
}

fn connected(name: &str) -> MocapLogic {
    let mut l = logic(name);
    let mut out = Vec::new();
    l.step(Input::Tick, 0, &mut out);
    l.step(Input::Datagram(&server_info()), 1_000, &mut out);
    l.step(Input::Datagram(&model_def()), 2_000, &mut out);
    l
}

fn poses(out: &[Output]) -> Vec<&MocapPose> {
    out.iter()
        .filter_map(|o| match o {
            Output::Pose(p) => Some(p),
            _ => None,
        })
        .collect()
}

fn odometry(out: &[Output]) -> Vec<ODOMETRY_DATA> {
    out.iter()
        .filter_map(|o| match o {
            Output::Vehicle(m) => match &**m {
                MavMessage::ODOMETRY(d) => Some(d.clone()),
                _ => None,
            },
            _ => None,
        })
        .collect()
}

fn close(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
}

#[test]
fn connect_goes_out_first_and_serverinfo_brings_a_model_def_request() {
    let mut l = logic("parcel");
    let mut out = Vec::new();
    l.step(Input::Tick, 0, &mut out);
    let Some(Output::Command(c)) = out.first() else {
        panic!("{out:?}")
    };
    assert_eq!(&c[..2], &[0, 0], "NAT_CONNECT is message 0");
    out.clear();
    l.step(Input::Datagram(&server_info()), 10, &mut out);
    assert!(
        out.iter()
            .any(|o| matches!(o, Output::Command(c) if c[..2] == [4, 0])),
        "NAT_REQUEST_MODELDEF follows SERVERINFO: {out:?}"
    );
    assert_eq!(l.server().map(|s| s.natnet_version), Some(Version::V4_1));
    // Unicast keep-alive once the period has passed.
    out.clear();
    l.step(Input::Tick, 10 + 1_000 * MS, &mut out);
    assert!(
        out.iter()
            .any(|o| matches!(o, Output::Command(c) if c[..2] == [10, 0]))
    );
}

#[test]
fn connect_is_retried_until_serverinfo_answers() {
    let mut l = logic("parcel");
    let mut out = Vec::new();
    l.step(Input::Tick, 0, &mut out);
    out.clear();
    l.step(Input::Tick, CONNECT_RETRY_NS - 1, &mut out);
    assert!(!out.iter().any(|o| matches!(o, Output::Command(_))));
    l.step(Input::Tick, CONNECT_RETRY_NS, &mut out);
    assert!(
        out.iter()
            .any(|o| matches!(o, Output::Command(c) if c[..2] == [0, 0]))
    );
}

#[test]
fn motive_y_up_poses_become_ned_with_a_known_position_and_yaw() {
    let mut l = connected("parcel");
    let mut out = Vec::new();
    // 1 m along Motive x, 2 m up, 3 m along Motive z; yawed 90° about Motive's up axis (+y),
    // which turns the nose from +x towards −z: to the left, a yaw of −90° in NED.
    let s = std::f32::consts::FRAC_1_SQRT_2;
    l.step(
        Input::Datagram(&frame(1, [1.0, 2.0, 3.0], [0.0, s, 0.0, s], true)),
        100 * MS,
        &mut out,
    );
    let p = poses(&out)[0];
    assert!(close(&p.position_ned_m, &[1.0, 3.0, -2.0]), "{p:?}");
    let [x, y, z, w] = p.orientation_xyzw;
    let yaw = 2.0 * z.atan2(w);
    assert!(x.abs() < 1e-6 && y.abs() < 1e-6, "a pure yaw stays one");
    assert!(
        (yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-6,
        "yaw {yaw}"
    );
}

#[test]
fn motive_z_up_poses_become_ned_with_a_known_position_and_roll() {
    let mut c = config("id:7");
    c.up_axis = UpAxis::Z;
    let mut l = MocapLogic::new(MocapParams::from_config(&c, 1, 1), 0);
    let mut out = Vec::new();
    l.step(Input::Datagram(&server_info()), 0, &mut out);
    // Z up: (1, 2, 3) is 1 m forward, 2 m left, 3 m up. Rolled 30° about Motive's x (forward):
    // the left wing rises, so the right wing drops, which is +30° of roll in FRD too.
    let h = 15f32.to_radians();
    l.step(
        Input::Datagram(&frame(
            1,
            [1.0, 2.0, 3.0],
            [h.sin(), 0.0, 0.0, h.cos()],
            true,
        )),
        100 * MS,
        &mut out,
    );
    let p = poses(&out)[0];
    assert!(close(&p.position_ned_m, &[1.0, -2.0, -3.0]), "{p:?}");
    let [x, _, _, w] = p.orientation_xyzw;
    assert!(
        ((2.0 * x.atan2(w)).to_degrees() - 30.0).abs() < 1e-4,
        "roll about x is kept"
    );
    assert_eq!(p.body, "id:7", "selected by id, no MODELDEF needed");
}

#[test]
fn capture_time_is_arrival_minus_motive_latency_minus_transit() {
    let mut l = connected("parcel");
    let mut out = Vec::new();
    let arrival = 500 * MS;
    l.step(
        Input::Datagram(&frame(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0], true)),
        arrival,
        &mut out,
    );
    let p = poses(&out)[0];
    // 30 000 ticks at 10 MHz = 3 ms, plus the default 0.5 ms transit.
    assert_eq!(p.capture_ns, arrival - 3_500_000);
    assert_eq!(p.latency_ns, 3_500_000);
    let o = &odometry(&out)[0];
    assert_eq!(o.time_usec, (arrival - 3_500_000) / 1000);
    assert_eq!(
        o.estimator_type,
        MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION
    );
    assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_FRD);
    assert_eq!(o.q, [1.0, 0.0, 0.0, 0.0], "w first");
    // Mean error 0.4 mm is under the 1 mm floor.
    assert!((o.pose_covariance[0] - 1e-6).abs() < 1e-12);
    assert!(o.vx.is_nan() && o.velocity_covariance[0].is_nan());
}

#[test]
fn odometry_goes_out_before_anything_is_published() {
    let mut l = connected("parcel");
    let mut out = Vec::new();
    l.step(
        Input::Datagram(&frame(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0], true)),
        S + MS,
        &mut out,
    );
    assert!(matches!(out.first(), Some(Output::Vehicle(_))), "{out:?}");
}

#[test]
fn a_pose_captured_before_the_clock_started_is_dropped_and_counted() {
    let mut l = connected("parcel");
    let mut out = Vec::new();
    // 3.5 ms of latency, arriving 1 ms after the daemon's clock started.
    l.step(
        Input::Datagram(&frame(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0], true)),
        MS,
        &mut out,
    );
    assert!(poses(&out).is_empty() && odometry(&out).is_empty());
    assert_eq!(l.counters().before_clock_start, 1);
}

#[test]
fn arrival_stamping_ignores_the_latency() {
    let mut c = config("parcel");
    c.stamping = Stamping::Arrival;
    let mut l = MocapLogic::new(MocapParams::from_config(&c, 1, 1), 0);
    let mut out = Vec::new();
    l.step(Input::Datagram(&server_info()), 0, &mut out);
    l.step(Input::Datagram(&model_def()), 0, &mut out);
    l.step(
        Input::Datagram(&frame(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0], true)),
        500 * MS,
        &mut out,
    );
    assert_eq!(odometry(&out)[0].time_usec, 500_000);
}

#[test]
fn untracked_duplicate_and_out_of_order_frames_are_dropped_and_counted() {
    let mut l = connected("parcel");
    let mut out = Vec::new();
    let q = [0.0, 0.0, 0.0, 1.0];
    l.step(
        Input::Datagram(&frame(10, [0.0; 3], q, true)),
        S + MS,
        &mut out,
    );
    l.step(
        Input::Datagram(&frame(10, [0.0; 3], q, true)),
        S + 2 * MS,
        &mut out,
    );
    l.step(
        Input::Datagram(&frame(9, [0.0; 3], q, true)),
        S + 3 * MS,
        &mut out,
    );
    l.step(
        Input::Datagram(&frame(11, [0.0; 3], q, false)),
        S + 4 * MS,
        &mut out,
    );
    l.step(
        Input::Datagram(&frame(12, [0.0; 3], [0.0; 4], true)),
        S + 5 * MS,
        &mut out,
    );
    l.step(Input::Datagram(&[7, 0, 200, 0, 1]), 6 * MS, &mut out);
    let c = l.counters();
    assert_eq!((c.poses, c.duplicates, c.out_of_order), (1, 1, 1));
    assert_eq!(c.tracking_lost, 2, "untracked, and a zero quaternion");
    assert_eq!(c.decode_errors, 1);
    assert_eq!(odometry(&out).len(), 1);
    // Motive restarting its count (a jump back of RESTART_JUMP or more) is not reordering.
    l.step(
        Input::Datagram(&frame(2000, [0.0; 3], q, true)),
        S + 7 * MS,
        &mut out,
    );
    l.step(
        Input::Datagram(&frame(1, [0.0; 3], q, true)),
        S + 8 * MS,
        &mut out,
    );
    assert_eq!(l.counters().poses, 3);
    assert_eq!(l.counters().out_of_order, 1);
}

#[test]
fn a_body_not_in_the_frame_or_not_yet_named_is_counted_missing() {
    let mut l = logic("parcel");
    let mut out = Vec::new();
    l.step(Input::Datagram(&server_info()), 0, &mut out);
    let q = [0.0, 0.0, 0.0, 1.0];
    l.step(
        Input::Datagram(&frame(1, [0.0; 3], q, true)),
        S + MS,
        &mut out,
    );
    assert_eq!(
        l.counters().body_missing,
        1,
        "no MODELDEF yet: the name is unknown"
    );
    l.step(Input::Datagram(&model_def()), S + 2 * MS, &mut out);
    l.step(
        Input::Datagram(&frame(2, [0.0; 3], q, true)),
        S + 3 * MS,
        &mut out,
    );
    assert_eq!(l.counters().poses, 1);
}

#[test]
fn dropout_fires_once_after_the_configured_time_and_recovery_is_announced() {
    let mut l = connected("parcel");
    let mut out = Vec::new();
    let q = [0.0, 0.0, 0.0, 1.0];
    // The start-up dropout (no pose yet) is drained first.
    l.step(Input::Tick, DEFAULT_DROPOUT_NS, &mut out);
    out.clear();
    let t0 = 100 * MS;
    l.step(Input::Datagram(&frame(1, [0.0; 3], q, true)), t0, &mut out);
    assert!(
        out.iter()
            .any(|o| matches!(o, Output::Dropout(d) if !d.lost))
    );
    assert_eq!(
        l.next_deadline().min(t0 + DEFAULT_DROPOUT_NS),
        t0 + DEFAULT_DROPOUT_NS
    );
    out.clear();
    l.step(
        Input::Datagram(&frame(2, [0.0; 3], q, false)),
        t0 + 10 * MS,
        &mut out,
    );
    l.step(Input::Tick, t0 + DEFAULT_DROPOUT_NS - 1, &mut out);
    assert!(
        !out.iter().any(|o| matches!(o, Output::Dropout(_))),
        "an untracked frame is no pose"
    );
    l.step(Input::Tick, t0 + DEFAULT_DROPOUT_NS, &mut out);
    l.step(Input::Tick, t0 + 2 * DEFAULT_DROPOUT_NS, &mut out);
    let drops: Vec<_> = out
        .iter()
        .filter_map(|o| match o {
            Output::Dropout(d) => Some(d),
            _ => None,
        })
        .collect();
    assert_eq!(drops.len(), 1, "{drops:?}");
    assert!(drops[0].lost);
    assert_eq!(drops[0].last_valid_ns, Some(t0));
    assert!((drops[0].since_last_valid_ms - 50.0).abs() < 1e-9);
}

const DEFAULT_DROPOUT_NS: u64 = parcelgcs_config::sections::mocap::DEFAULT_DROPOUT_MS * MS;

#[test]
fn status_reports_rate_latency_and_whether_timesync_converged() {
    let mut l = connected("parcel");
    let mut out = Vec::new();
    let q = [0.0, 0.0, 0.0, 1.0];
    for i in 0..60 {
        l.step(
            Input::Datagram(&frame(i + 1, [0.0; 3], q, true)),
            S / 60 * i as u64 + 10 * MS,
            &mut out,
        );
    }
    let s = l.status(S);
    assert!((s.rate_hz - 60.0).abs() < 1.5, "{s:?}");
    assert!((s.exposure_to_transmit_ms - 3.0).abs() < 1e-6);
    assert!((s.latency_ms - 3.5).abs() < 1e-6);
    assert_eq!(s.stamping, "capture (timesync not converged)");
    l.step(Input::Timesync { converged: true }, S, &mut out);
    assert_eq!(l.status(S).stamping, "capture");
    assert!(l.status(S).timesync_converged);
}

#[test]
fn ekf2_parameters_are_requested_and_contradictions_warned_and_optionally_fixed() {
    let mut c = config("parcel");
    c.set_ekf2_params = true;
    let mut l = MocapLogic::new(MocapParams::from_config(&c, 1, 1), 0);
    let mut out = Vec::new();
    l.step(Input::Tick, 0, &mut out);
    let requested: Vec<String> = out
        .iter()
        .filter_map(|o| match o {
            Output::Vehicle(m) => match &**m {
                MavMessage::PARAM_REQUEST_READ(r) => {
                    Some(r.param_id.to_str().unwrap_or("").to_owned())
                }
                _ => None,
            },
            _ => None,
        })
        .collect();
    assert_eq!(requested, EKF2_PARAMS);
    out.clear();
    // EV_DELAY 50 ms double-compensates; EV_CTRL 15 is fine; HGT_REF 0 (baro) is not.
    l.step(
        Input::Param {
            name: "EKF2_EV_DELAY",
            value: 50.0,
            param_type: 9,
        },
        1,
        &mut out,
    );
    l.step(
        Input::Param {
            name: "EKF2_EV_CTRL",
            value: f32::from_bits(15),
            param_type: 6,
        },
        2,
        &mut out,
    );
    l.step(
        Input::Param {
            name: "EKF2_HGT_REF",
            value: f32::from_bits(0),
            param_type: 6,
        },
        3,
        &mut out,
    );
    let warns = out.iter().filter(|o| matches!(o, Output::Warn(_))).count();
    assert_eq!(warns, 2, "{out:?}");
    let sets: Vec<(String, f32)> = out
        .iter()
        .filter_map(|o| match o {
            Output::Vehicle(m) => match &**m {
                MavMessage::PARAM_SET(s) => {
                    Some((s.param_id.to_str().unwrap_or("").to_owned(), s.param_value))
                }
                _ => None,
            },
            _ => None,
        })
        .collect();
    assert_eq!(sets.len(), 2);
    assert_eq!(sets[0], ("EKF2_EV_DELAY".to_owned(), 0.0));
    assert_eq!(sets[1].0, "EKF2_HGT_REF");
    assert_eq!(sets[1].1.to_bits(), 3, "INT32 byte-wise");
    assert!(l.ekf2().complete());
    assert_eq!(l.status(4).warnings.len(), 2);
    // All three answered: no more requests.
    out.clear();
    l.step(Input::Tick, 10 * S, &mut out);
    assert!(!out.iter().any(|o| matches!(o, Output::Vehicle(_))));
}

#[test]
fn the_prediction_carries_a_moving_pose_forward_to_now() {
    let mut p = Predictor::default();
    assert!(p.predict(0).is_none());
    // 1 m/s along north, poses every 1/60 s.
    for i in 0..30u64 {
        let t = i * S / 60;
        p.update(t, [t as f64 * 1e-9, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]);
    }
    let last = 29 * S / 60;
    let got = p.predict(last + 50 * MS).unwrap();
    assert_eq!(got.horizon_ns, 50 * MS);
    let v = got.velocity_ned_m_s;
    assert!((v[0] - 1.0).abs() < 1e-6, "{v:?}");
    assert!((got.position_ned_m[0] - (last as f64 * 1e-9 + 0.05)).abs() < 1e-6);
}

#[test]
fn a_pose_logs_as_foxglove_pose_in_frame_stamped_at_its_capture() {
    use crate::bus::LogJson;
    let pose = MocapPose {
        body: "parcel".into(),
        body_id: 7,
        frame_number: 3,
        capture_ns: 0,
        latency_ns: 50 * MS,
        position_ned_m: [1.0, 2.0, -3.0],
        orientation_xyzw: [0.0, 0.0, 0.6, 0.8],
        mean_error_m: 0.0,
    };
    assert_eq!(MocapPose::schema_name(), "foxglove.PoseInFrame");
    // Published (arrived) at wall time 10.030 s: captured 50 ms earlier.
    let j = pose.log_json(10 * S + 30 * MS);
    assert_eq!(j["timestamp"]["sec"], 9);
    assert_eq!(j["timestamp"]["nsec"], 980_000_000);
    assert_eq!(j["frame_id"], "mocap_ned");
    assert_eq!(j["pose"]["position"]["z"], -3.0);
    assert_eq!(j["pose"]["orientation"]["w"], 0.8);
    let schema: serde_json::Value = serde_json::from_str(&MocapPose::json_schema()).unwrap();
    assert_eq!(schema["title"], "foxglove.PoseInFrame");
}
