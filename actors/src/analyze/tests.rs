use super::*;
use crate::offboard::bus_setpoint;
use parcelgcs_airframe::trajectory::{Phase, Table2, Trajectory};
use std::collections::BTreeMap;

/// A synthetic flight log: Table 2's setpoints every 20 ms from a wall time of 1000 s, the
/// vehicle exactly `offset` (X, Y, Z m, yaw rad) off the setpoint between take-off and landing,
/// and a metre off during take-off and landing (which the analysis must trim).
fn synthetic_mcap(offset: [f64; 4]) -> Vec<u8> {
    let traj = Trajectory::new(Table2::default()).unwrap();
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::Writer::new(&mut buf).unwrap();
        let schema = w.add_schema("x", "jsonschema", b"{}").unwrap();
        let meta = BTreeMap::new();
        let sp_ch = w
            .add_channel(schema, "/offboard/setpoint", "json", &meta)
            .unwrap();
        let lp_ch = w
            .add_channel(schema, "/vehicle/local_position", "json", &meta)
            .unwrap();
        let att_ch = w
            .add_channel(schema, "/vehicle/attitude", "json", &meta)
            .unwrap();
        let mut seq = 0u32;
        let mut put = |w: &mut mcap::Writer<_>, ch: u16, t_ns: u64, v: serde_json::Value| {
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: seq,
                log_time: t_ns,
                publish_time: t_ns,
            };
            seq += 1;
            w.write_to_known_channel(&header, &serde_json::to_vec(&v).unwrap())
                .unwrap();
        };
        for k in 0..=3000u64 {
            let t_ns = 1_000_000_000_000 + k * 20_000_000;
            let sp = traj.sample(k as f64 * 0.02);
            put(
                &mut w,
                sp_ch,
                t_ns,
                serde_json::to_value(bus_setpoint(&sp)).unwrap(),
            );
            let trimmed = matches!(sp.phase, Phase::Takeoff | Phase::Land | Phase::Done);
            let off = if trimmed {
                [1.0, 1.0, 1.0, 1.0]
            } else {
                offset
            };
            let p = sp.position_ned_m;
            put(
                &mut w,
                lp_ch,
                t_ns,
                serde_json::json!({ "x_m": p[0] + off[0], "y_m": p[1] + off[1], "z_m": p[2] + off[2] }),
            );
            put(
                &mut w,
                att_ch,
                t_ns,
                serde_json::json!({ "yaw_rad": sp.yaw_rad + off[3] }),
            );
        }
        w.finish().unwrap();
    }
    buf.into_inner()
}

#[test]
fn analyze_reproduces_the_rmse_of_a_synthetic_log_with_a_known_offset_exactly() {
    let bytes = synthetic_mcap([0.03, -0.04, 0.012, 0.05]);
    let flight = Flight::from_mcap("synthetic", &bytes, Source::Vehicle).unwrap();
    let r = flight.rmse().unwrap();
    assert!((r.rmse_x_m - 0.03).abs() < 1e-9, "{r:?}");
    assert!((r.rmse_y_m - 0.04).abs() < 1e-9, "{r:?}");
    assert!((r.rmse_z_m - 0.012).abs() < 1e-9, "{r:?}");
    assert!((r.rmse_yaw_rad - 0.05).abs() < 1e-9, "{r:?}");
    // Aligned on the Lissajous start; the loop alone by default: 40 s at 50 Hz.
    assert!(
        r.window_s[0].abs() < 1e-9 && (r.window_s[1] - 40.0).abs() < 0.03,
        "{r:?}"
    );
    assert_eq!(r.position_samples, 2000);
    // With the holds: 5 + 40 + 5 s, take-off and landing still trimmed.
    let h = flight.rmse_over(Window::WithHolds).unwrap();
    assert!(
        (h.window_s[0] + 5.0).abs() < 1e-6 && (h.window_s[1] - 45.0).abs() < 0.03,
        "{h:?}"
    );
    assert_eq!(h.position_samples, 2500);
    assert!((h.rmse_z_m - 0.012).abs() < 1e-9, "{h:?}");
}

#[test]
fn mean_and_std_over_flights_follow_the_sample_statistics() {
    let a =
        Flight::from_mcap("a", &synthetic_mcap([0.02, 0.0, 0.0, 0.0]), Source::Vehicle).unwrap();
    let b =
        Flight::from_mcap("b", &synthetic_mcap([0.04, 0.0, 0.0, 0.0]), Source::Vehicle).unwrap();
    let rep = analyze(&[a, b], Source::Vehicle, Window::Loop).unwrap();
    assert!((rep.x_m.mean - 0.03).abs() < 1e-9);
    assert!(
        (rep.x_m.std - 0.02f64.hypot(0.0) / 2f64.sqrt()).abs() < 1e-9,
        "{:?}",
        rep.x_m
    );
    assert!(rep.table().contains("| mean ± std |"));
    let json = serde_json::to_value(&rep).unwrap();
    assert_eq!(json["flights"].as_array().map(Vec::len), Some(2));
}

#[test]
fn a_log_without_a_lissajous_is_refused() {
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let w = mcap::Writer::new(&mut buf).unwrap();
        let mut w = w;
        w.finish().unwrap();
    }
    let fl = Flight::from_mcap("empty", buf.get_ref(), Source::Vehicle).unwrap();
    assert!(matches!(fl.rmse(), Err(AnalyzeError::NoLissajous { .. })));
    assert!(matches!(
        Flight::from_mcap("junk", b"not an mcap", Source::Vehicle),
        Err(AnalyzeError::NotMcap { .. })
    ));
}

#[test]
fn a_log_cut_short_is_read_up_to_its_last_complete_record() {
    let bytes = synthetic_mcap([0.0; 4]);
    let cut = &bytes[..bytes.len() * 2 / 3];
    let fl = Flight::from_mcap("cut", cut, Source::Vehicle).unwrap();
    assert!(
        !fl.setpoints.is_empty() && fl.setpoints.len() < 3001,
        "{}",
        fl.setpoints.len()
    );
}

#[test]
fn the_plots_are_svg_with_a_trace_per_flight_and_the_setpoint() {
    let fl =
        Flight::from_mcap("a", &synthetic_mcap([0.02, 0.0, 0.0, 0.0]), Source::Vehicle).unwrap();
    let flights = vec![fl.clone(), fl];
    let f11 = svg::fig11(&flights, "Fig. 11");
    assert!(f11.starts_with("<svg") && f11.trim_end().ends_with("</svg>"));
    // Three panels, each with two grey traces and one blue.
    assert_eq!(f11.matches("<polyline").count(), 9);
    let f13 = svg::fig13(&flights, "Fig. 13");
    assert_eq!(f13.matches("<polyline").count(), 3);
    let rep = analyze(&flights, Source::Vehicle, Window::Loop).unwrap();
    let f12 = svg::fig12(&rep, "Fig. 12");
    assert_eq!(f12.matches("<path").count(), 4, "four whiskers");
}
