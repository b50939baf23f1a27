//! The upload state machine without a runtime: time is a number, the vehicle is this file.

use parcelgcs_airframe::export::px4::ParamValue;
use parcelgcs_protocols::mav::common::{MavMessage, MavParamType};

use super::upload::*;
use crate::bus::{ParamValueEvent, StatusText};

const MS: u64 = 1_000_000;

fn settings() -> UploadSettings {
    UploadSettings {
        timeout_ns: 100 * MS,
        retries: 2,
        window: 2,
        read_back: true,
        float_tolerance: DEFAULT_FLOAT_TOLERANCE,
    }
}

fn list(items: &[(&str, ParamValue)]) -> Vec<(String, ParamValue)> {
    items
        .iter()
        .map(|(n, v)| (n.to_string(), v.clone()))
        .collect()
}

fn name_of(m: &MavMessage) -> String {
    let id = match m {
        MavMessage::PARAM_SET(s) => &s.param_id,
        MavMessage::PARAM_REQUEST_READ(r) => &r.param_id,
        other => panic!("unexpected {other:?}"),
    };
    id.to_str().unwrap().trim_end_matches('\0').to_string()
}

fn value(name: &str, raw: f32, param_type: u8) -> ParamValueEvent {
    ParamValueEvent {
        name: name.into(),
        value: raw,
        param_type,
        index: 0,
        count: 1,
    }
}

/// A PX4-like vehicle: echoes what it holds for a set of the right type, answers reads of
/// names it has, ignores everything else.
struct Vehicle {
    params: Vec<(String, ParamValue)>,
}

impl Vehicle {
    fn answer(&mut self, m: &MavMessage) -> Option<ParamValueEvent> {
        let name = name_of(m);
        let idx = self.params.iter().position(|(n, _)| *n == name)?;
        if let MavMessage::PARAM_SET(s) = m {
            let held = &self.params[idx].1;
            let same_type = matches!(
                (held, s.param_type),
                (ParamValue::Int(_), MavParamType::MAV_PARAM_TYPE_INT32)
                    | (ParamValue::Real(_), MavParamType::MAV_PARAM_TYPE_REAL32)
            );
            if !same_type {
                return None;
            }
            self.params[idx].1 = decode(s.param_value, s.param_type as u8).unwrap();
        }
        let (raw, t) = encode(&self.params[idx].1);
        Some(value(&name, raw, t as u8))
    }
}

/// Runs an upload against `vehicle`; `lose` decides which outgoing messages are lost.
fn run(
    vehicle: &mut Vehicle,
    params: &[(String, ParamValue)],
    mut lose: impl FnMut(&MavMessage) -> bool,
) -> UploadReport {
    let mut now = 0;
    let (mut up, mut out) = ParamUpload::new(Target::default(), params, settings(), now);
    let mut guard = 0;
    while !up.is_done() {
        guard += 1;
        assert!(guard < 10_000, "the upload must finish");
        let mut next = Vec::new();
        for m in out.drain(..) {
            if lose(&m) {
                continue;
            }
            if let Some(v) = vehicle.answer(&m) {
                next.extend(up.on_param_value(&v, now));
            }
        }
        if next.is_empty() {
            match up.deadline() {
                Some(d) => {
                    now = d;
                    next = up.tick(now);
                }
                None => break,
            }
        }
        out = next;
    }
    up.report()
}

#[test]
fn int32_travels_byte_wise_in_the_float_field_as_px4_sends_it() {
    // CA_ROTOR_COUNT = 4: bytes 04 00 00 00 in the float's place, a denormal 5.6e-45, not 4.0.
    let (raw, t) = encode(&ParamValue::Int(4));
    assert_eq!(t, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(raw.to_le_bytes(), [0x04, 0x00, 0x00, 0x00]);
    // -1: ff ff ff ff, a NaN pattern that must survive untouched.
    let (raw, _) = encode(&ParamValue::Int(-1));
    assert_eq!(raw.to_le_bytes(), [0xff, 0xff, 0xff, 0xff]);
    assert_eq!(decode(raw, 6), Some(ParamValue::Int(-1)));
    // 0.15 as REAL32: 9a 99 19 3e.
    let (raw, t) = encode(&ParamValue::Real(0.15));
    assert_eq!(t, MavParamType::MAV_PARAM_TYPE_REAL32);
    assert_eq!(raw.to_le_bytes(), [0x9a, 0x99, 0x19, 0x3e]);
    // Smaller integer types: value in the low bytes (UINT8 200 = c8, INT16 -2 = fe ff).
    assert_eq!(
        decode(f32::from_le_bytes([0xc8, 0, 0, 0]), 1),
        Some(ParamValue::Int(200))
    );
    assert_eq!(
        decode(f32::from_le_bytes([0xfe, 0xff, 0, 0]), 4),
        Some(ParamValue::Int(-2))
    );
    assert_eq!(decode(1.0, 10), None, "REAL64 is not decoded");
}

#[test]
fn floats_compare_within_the_relative_tolerance_and_ints_exactly() {
    let t = DEFAULT_FLOAT_TOLERANCE;
    assert!(compare(&ParamValue::Real(0.15), &ParamValue::Real(0.15), t).is_ok());
    assert!(compare(&ParamValue::Real(100.0), &ParamValue::Real(100.00001), t).is_ok());
    assert!(compare(&ParamValue::Real(0.15), &ParamValue::Real(0.1501), t).is_err());
    assert!(compare(&ParamValue::Int(4), &ParamValue::Int(4), t).is_ok());
    assert!(compare(&ParamValue::Int(4), &ParamValue::Int(5), t).is_err());
    let e = compare(&ParamValue::Real(4.0), &ParamValue::Int(4), t).unwrap_err();
    assert!(e.contains("INT32") && e.contains("REAL32"), "{e}");
}

#[test]
fn every_parameter_a_vehicle_accepts_is_ok_after_echo_and_read_back() {
    let mut v = Vehicle {
        params: list(&[
            ("MC_ROLLRATE_P", ParamValue::Real(0.15)),
            ("MC_ROLLRATE_I", ParamValue::Real(0.2)),
            ("CA_ROTOR_COUNT", ParamValue::Int(0)),
        ]),
    };
    let want = list(&[
        ("MC_ROLLRATE_P", ParamValue::Real(0.07)),
        ("MC_ROLLRATE_I", ParamValue::Real(0.5)),
        ("CA_ROTOR_COUNT", ParamValue::Int(6)),
    ]);
    let r = run(&mut v, &want, |_| false);
    assert!(r.all_ok(), "{r:#?}");
    for p in &r.params {
        assert_eq!((p.sets_sent, p.reads_sent), (1, 1), "{p:?}");
        assert_eq!(p.vehicle_value.as_ref(), Some(&p.requested));
        assert_eq!(p.detail, "echo and read-back matched");
    }
    assert_eq!(v.params, want, "the vehicle holds what was sent");
}

#[test]
fn the_window_bounds_the_parameters_in_flight() {
    let (up, first) = ParamUpload::new(
        Target::default(),
        &list(&[
            ("A", ParamValue::Int(1)),
            ("B", ParamValue::Int(1)),
            ("C", ParamValue::Int(1)),
        ]),
        settings(),
        0,
    );
    assert_eq!(first.len(), 2, "window of 2");
    assert_eq!(up.deadline(), Some(100 * MS));
    for m in &first {
        let MavMessage::PARAM_SET(s) = m else {
            panic!("{m:?}")
        };
        assert_eq!((s.target_system, s.target_component), (1, 1));
    }
}

#[test]
fn a_lost_echo_is_repeated_and_a_set_never_echoed_is_still_verified_by_reading() {
    let mut v = Vehicle {
        params: list(&[("MC_PITCHRATE_D", ParamValue::Real(0.003))]),
    };
    let want = list(&[("MC_PITCHRATE_D", ParamValue::Real(0.004))]);
    // Every PARAM_SET is lost before the last retry's: the vehicle applies only that one, and
    // its echo is lost too, so only the read-back tells.
    let mut sets = 0;
    let r = run(&mut v, &want, |m| {
        if matches!(m, MavMessage::PARAM_SET(_)) {
            sets += 1;
            sets < 3
        } else {
            false
        }
    });
    let p = &r.params[0];
    assert_eq!(p.status, ParamStatus::Ok, "{p:?}");
    assert_eq!(p.sets_sent, 3, "one send and two retries");
    assert!(p.reads_sent >= 1);
}

#[test]
fn a_set_of_the_wrong_type_is_refused_with_what_the_vehicle_holds() {
    // PX4 ignores a PARAM_SET whose type differs from the parameter's; the read-back then shows
    // the untouched INT32.
    let mut v = Vehicle {
        params: list(&[
            ("CA_AIRFRAME", ParamValue::Int(0)),
            ("MC_ROLLRATE_P", ParamValue::Real(0.15)),
        ]),
    };
    let want = list(&[
        ("CA_AIRFRAME", ParamValue::Real(1.0)),
        ("MC_ROLLRATE_P", ParamValue::Real(0.1)),
    ]);
    let r = run(&mut v, &want, |_| false);
    let p = &r.params[0];
    assert_eq!(p.status, ParamStatus::Refused, "{p:?}");
    assert_eq!(p.vehicle_value, Some(ParamValue::Int(0)));
    assert!(p.detail.contains("INT32"), "{}", p.detail);
    assert_eq!(p.sets_sent, 3);
    assert_eq!(r.params[1].status, ParamStatus::Ok);
    assert!(!r.all_ok());
    assert_eq!(r.failures().count(), 1);
}

#[test]
fn a_name_the_vehicle_ignores_while_it_answers_others_is_unknown() {
    let mut v = Vehicle {
        params: list(&[("MC_ROLLRATE_P", ParamValue::Real(0.15))]),
    };
    let want = list(&[
        ("CA_ROTOR15_PX", ParamValue::Real(0.1)),
        ("MC_ROLLRATE_P", ParamValue::Real(0.1)),
    ]);
    let r = run(&mut v, &want, |_| false);
    let p = &r.params[0];
    assert_eq!(p.status, ParamStatus::Unknown, "{p:?}");
    assert_eq!((p.sets_sent, p.reads_sent), (3, 3));
    assert_eq!(r.params[1].status, ParamStatus::Ok);
}

#[test]
fn a_silent_vehicle_times_out_and_the_rest_is_not_sent_into_the_void() {
    let mut v = Vehicle { params: Vec::new() };
    let want = list(&[
        ("MC_ROLLRATE_P", ParamValue::Real(0.1)),
        ("MC_ROLLRATE_I", ParamValue::Real(0.1)),
        ("MC_ROLLRATE_D", ParamValue::Real(0.001)),
    ]);
    let r = run(&mut v, &want, |_| true);
    assert_eq!(r.count(ParamStatus::TimedOut), 3, "{r:#?}");
    assert_eq!(r.params[0].sets_sent, 3);
    assert_eq!(r.params[2].sets_sent, 0, "after a silent window: not sent");
    assert!(r.params[2].detail.starts_with("not sent"));
}

#[test]
fn a_statustext_naming_the_parameter_refuses_it_and_one_saying_unknown_marks_it_unknown() {
    let want = list(&[
        ("MC_ROLLRATE_P", ParamValue::Real(9.0)),
        ("MC_ROLLRATE_PX", ParamValue::Real(1.0)),
    ]);
    let (mut up, _) = ParamUpload::new(Target::default(), &want, settings(), 0);
    // Names only as whole words: "MC_ROLLRATE_PX" does not name MC_ROLLRATE_P.
    up.on_status_text(
        &StatusText {
            severity: 4,
            text: "[pm] unknown param: MC_ROLLRATE_PX".into(),
        },
        MS,
    );
    up.on_status_text(
        &StatusText {
            severity: 3,
            text: "param MC_ROLLRATE_P: out of range".into(),
        },
        2 * MS,
    );
    assert!(up.is_done());
    let r = up.report();
    assert_eq!(r.params[0].status, ParamStatus::Refused);
    assert_eq!(
        r.params[0].detail,
        "vehicle said: param MC_ROLLRATE_P: out of range"
    );
    assert_eq!(r.params[1].status, ParamStatus::Unknown);
}

#[test]
fn a_differing_echo_is_confirmed_by_a_read_before_it_is_refused() {
    let want = list(&[("MC_ROLLRATE_D", ParamValue::Real(0.02))]);
    let (mut up, _) = ParamUpload::new(Target::default(), &want, settings(), 0);
    // A vehicle that clamps to its maximum 0.01 echoes 0.01.
    let out = up.on_param_value(&value("MC_ROLLRATE_D", 0.01, 9), MS);
    assert_eq!(out.len(), 1);
    assert!(matches!(out[0], MavMessage::PARAM_REQUEST_READ(_)));
    assert!(!up.is_done());
    up.on_param_value(&value("MC_ROLLRATE_D", 0.01, 9), 2 * MS);
    let p = &up.report().params[0];
    assert_eq!(p.status, ParamStatus::Refused);
    assert_eq!(p.vehicle_value, Some(ParamValue::Real(0.01)));
    assert!(p.detail.contains("0.01"), "{}", p.detail);
}

#[test]
fn a_stale_echo_followed_by_a_matching_read_back_is_ok() {
    let want = list(&[("MC_ROLLRATE_D", ParamValue::Real(0.004))]);
    let (mut up, _) = ParamUpload::new(Target::default(), &want, settings(), 0);
    up.on_param_value(&value("MC_ROLLRATE_D", 0.003, 9), MS);
    up.on_param_value(&value("MC_ROLLRATE_D", 0.004, 9), 2 * MS);
    let p = &up.report().params[0];
    assert_eq!(p.status, ParamStatus::Ok);
    assert_eq!(p.detail, "echo differed, read-back matched");
}

#[test]
fn without_read_back_the_matching_echo_is_the_verification() {
    let want = list(&[("MPC_XY_P", ParamValue::Real(1.0))]);
    let s = UploadSettings {
        read_back: false,
        ..settings()
    };
    let (mut up, _) = ParamUpload::new(Target::default(), &want, s, 0);
    assert!(up.on_param_value(&value("MPC_XY_P", 1.0, 9), MS).is_empty());
    assert!(up.is_done());
    assert!(up.report().all_ok());
}

#[test]
fn names_no_vehicle_can_hold_are_reported_without_sending() {
    let want = list(&[
        ("THIS_NAME_IS_TOO_LONG", ParamValue::Int(1)),
        ("", ParamValue::Int(1)),
    ]);
    let (up, first) = ParamUpload::new(Target::default(), &want, settings(), 0);
    assert!(first.is_empty());
    assert!(up.is_done());
    assert_eq!(up.report().count(ParamStatus::Unknown), 2);
}

#[test]
fn the_qgc_file_is_tab_separated_with_types_6_and_9() {
    let text = qgc_params_file(
        Target {
            system: 1,
            component: 1,
        },
        &list(&[
            ("CA_ROTOR_COUNT", ParamValue::Int(6)),
            ("MC_ROLLRATE_P", ParamValue::Real(0.15)),
        ]),
        "test",
    );
    let rows: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(
        rows,
        ["1\t1\tCA_ROTOR_COUNT\t6\t6", "1\t1\tMC_ROLLRATE_P\t0.15\t9"]
    );
}
