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

mod outdoor_flights {
    use super::super::outdoor::*;
    use super::super::svg;
    use crate::mission::plan::{EARTH_RADIUS_M, Home};
    use std::collections::BTreeMap;

    const HOME: Home = Home {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_msl_m: 488.0,
    };

    fn global(n: f64, e: f64, up: f64) -> serde_json::Value {
        let lat = HOME.lat_deg + (n / EARTH_RADIUS_M).to_degrees();
        let lon =
            HOME.lon_deg + (e / (EARTH_RADIUS_M * HOME.lat_deg.to_radians().cos())).to_degrees();
        serde_json::json!({
            "time_boot_ms": 0, "lat_deg": lat, "lon_deg": lon, "alt_msl_m": 488.0 + up,
            "relative_alt_m": up, "vx_m_s": 0.0, "vy_m_s": 0.0, "vz_m_s": 0.0, "heading_deg": null
        })
    }

    fn state(armed: bool, mode: &str) -> serde_json::Value {
        serde_json::json!({ "system_id": 1, "component_id": 1, "armed": armed, "mode": mode,
            "custom_mode": 0, "base_mode": 0, "system_status": 3, "autopilot": 12, "vehicle_type": 2 })
    }

    /// A synthetic log of `flights` paper missions (each armed in AUTO.MISSION) after one
    /// arming in POSCTL that is not a mission: on the ground at home, a climb straight up, the
    /// outbound leg 0.30 m right of the line with a 0.80 m overshoot past the far waypoint, the
    /// return leg 0.20 m left of it, and a descent to (0.12, −0.05) m from home.
    fn synthetic_outdoor_mcap(flights: usize) -> Vec<u8> {
        let mission = OutdoorMission::default();
        let [fn_, fe] = far_waypoint_ne(&HOME, &mission);
        let len = fn_.hypot(fe);
        let (dn, de) = (fn_ / len, fe / len);
        let (rn, re) = (-de, dn);
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::Writer::new(&mut buf).unwrap();
            let schema = w.add_schema("x", "jsonschema", b"{}").unwrap();
            let meta = BTreeMap::new();
            let gp = w
                .add_channel(schema, "/vehicle/global_position", "json", &meta)
                .unwrap();
            let st = w
                .add_channel(schema, "/vehicle/state", "json", &meta)
                .unwrap();
            let mut t_ns = 1_000_000_000_000u64;
            let mut seq = 0u32;
            let mut put = |w: &mut mcap::Writer<_>, ch: u16, t: &mut u64, v: serde_json::Value| {
                *t += 100_000_000;
                let header = mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: seq,
                    log_time: *t,
                    publish_time: *t,
                };
                seq += 1;
                w.write_to_known_channel(&header, &serde_json::to_vec(&v).unwrap())
                    .unwrap();
            };
            // A hover test in POSCTL: armed, not a mission.
            put(&mut w, st, &mut t_ns, state(true, "POSCTL"));
            put(&mut w, gp, &mut t_ns, global(3.0, 3.0, 1.0));
            put(&mut w, st, &mut t_ns, state(false, "POSCTL"));
            for _ in 0..flights {
                for _ in 0..5 {
                    put(&mut w, gp, &mut t_ns, global(0.0, 0.0, 0.0));
                }
                put(&mut w, st, &mut t_ns, state(true, "AUTO.MISSION"));
                for up in [0.0, 1.0, 2.0, 3.0] {
                    put(&mut w, gp, &mut t_ns, global(0.0, 0.0, up));
                }
                let at = |s: f64, off: f64| (s * dn + off * rn, s * de + off * re);
                for k in 0..=100 {
                    let (n, e) = at(len * f64::from(k) / 100.0, 0.3);
                    put(&mut w, gp, &mut t_ns, global(n, e, 5.0));
                }
                let (n, e) = at(len + 0.8, 0.3);
                put(&mut w, gp, &mut t_ns, global(n, e, 5.0));
                for k in (0..=100).rev() {
                    let (n, e) = at(len * f64::from(k) / 100.0, -0.2);
                    put(&mut w, gp, &mut t_ns, global(n, e, 5.0));
                }
                for up in [3.5, 1.5, 0.0, 0.0] {
                    put(&mut w, gp, &mut t_ns, global(0.12, -0.05, up));
                }
                put(&mut w, st, &mut t_ns, state(false, "AUTO.LAND"));
            }
            w.finish().unwrap();
        }
        buf.into_inner()
    }

    #[test]
    fn cross_track_overshoot_and_landing_error_of_a_synthetic_log_are_exact() {
        let bytes = synthetic_outdoor_mcap(1);
        let flights = flights_from_mcap("outdoor", &bytes, None).unwrap();
        assert_eq!(flights.len(), 1, "the POSCTL hover is not a mission flight");
        let f = &flights[0];
        assert!(
            (f.home.lat_deg - HOME.lat_deg).abs() < 1e-12,
            "home from the vehicle"
        );
        let r = f.analyze(&OutdoorMission::default()).unwrap();
        let (out, back) = (&r.legs[0], &r.legs[1]);
        assert_eq!((out.leg, out.samples), ("out", 102));
        assert_eq!((back.leg, back.samples), ("back", 101));
        for (got, want) in [
            (out.cross_track_rms_m, 0.3),
            (out.cross_track_max_m, 0.3),
            (out.cross_track_mean_m, 0.3),
            (back.cross_track_rms_m, 0.2),
            (back.cross_track_max_m, 0.2),
            (r.overshoot_m, 0.8),
            (r.altitude_rms_m, 0.0),
            (r.landing_error_m, 0.13),
            (r.landing_offset_ne_m[0], 0.12),
            (r.landing_offset_ne_m[1], -0.05),
        ] {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}: {r:?}");
        }
        let [n, e] = far_waypoint_ne(&HOME, &OutdoorMission::default());
        assert!(
            (n.hypot(e) - 50.0).abs() < 1e-4,
            "the far waypoint is 50 m out"
        );
        assert!(
            (r.farthest_m - (n.hypot(e) + 0.8).hypot(0.3)).abs() < 1e-6,
            "{r:?}"
        );
        let rep = analyze_outdoor(&flights, &OutdoorMission::default()).unwrap();
        assert!(
            rep.table()
                .contains("| outdoor | 211 | 30.0 / 30.0 | 20.0 / 20.0 | 80.0 | 0.0 | 13.0 |"),
            "{}",
            rep.table()
        );
        let json = serde_json::to_value(&rep).unwrap();
        assert_eq!(json["flights"][0]["legs"][1]["leg"], "back");
        assert!((json["landing_error_m"]["mean"].as_f64().unwrap() - 0.13).abs() < 1e-6);
    }

    #[test]
    fn every_mission_flight_of_a_log_is_found_and_drawn_over_the_mission() {
        let bytes = synthetic_outdoor_mcap(3);
        let flights = flights_from_mcap("day", &bytes, Some(HOME)).unwrap();
        let names: Vec<_> = flights.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["day#1", "day#2", "day#3"]);
        let rep = analyze_outdoor(&flights, &OutdoorMission::default()).unwrap();
        assert!((rep.landing_error_m.mean - 0.13).abs() < 1e-6);
        assert!(rep.landing_error_m.std.abs() < 1e-6);
        let path = mission_path(&HOME, &OutdoorMission::default());
        let f14 = svg::fig14(&flights, &path, "Fig. 14");
        assert!(f14.starts_with("<svg") && f14.trim_end().ends_with("</svg>"));
        assert_eq!(
            f14.matches("<polyline").count(),
            4,
            "three flights and the mission"
        );
    }

    #[test]
    fn an_indoor_log_has_no_mission_flight() {
        let bytes = super::synthetic_mcap([0.0; 4]);
        assert!(
            flights_from_mcap("indoor", &bytes, None)
                .unwrap()
                .is_empty()
        );
        assert!(matches!(
            analyze_outdoor(&[], &OutdoorMission::default()),
            Err(super::AnalyzeError::NoFlights)
        ));
    }
}
