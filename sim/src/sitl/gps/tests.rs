use super::*;
use crate::fixtures::box8;
use crate::sitl::logic::{SitlConfig, SitlVehicle};
use crate::sitl::rtk_base::{BaseConfig, BaseStation};
use parcelgcs_protocols::rtcm::gps_rtcm::Fragmenter;

/// An outdoor SITL vehicle: no motion capture, the GPS module on.
fn outdoor() -> SitlVehicle {
    let mut cfg = SitlConfig {
        gps: Some(GpsConfig::default()),
        ..SitlConfig::default()
    };
    cfg.sim.mocap = None;
    SitlVehicle::new(&box8(), cfg).unwrap()
}

fn fixes(out: &[MavMessage]) -> Vec<GPS_RAW_INT_DATA> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::GPS_RAW_INT(g) => Some(g.clone()),
            _ => None,
        })
        .collect()
}

/// One base epoch (1005 + four MSM7) as the relay sends it: fragmented by PX4's rules.
fn send_epoch(v: &mut SitlVehicle, base: &mut BaseStation, frag: &mut Fragmenter) -> usize {
    let mut n = 0;
    for frame in base.epoch().unwrap() {
        for m in frag.fragment(&frame) {
            v.handle(255, 190, &MavMessage::GPS_RTCM_DATA(m));
            n += 1;
        }
    }
    n
}

#[test]
fn without_corrections_the_vehicle_streams_a_3d_fix_at_5_hz_and_can_arm_on_it() {
    let mut v = outdoor();
    let out = v.advance(10.0);
    let g = fixes(&out);
    // First fix at 1 s, reaching the autopilot 110 ms later; 5 Hz after that.
    assert!((44..=46).contains(&g.len()), "{} fixes", g.len());
    assert!(
        g.iter()
            .all(|f| f.fix_type == GpsFixType::GPS_FIX_TYPE_3D_FIX)
    );
    let f = g.last().unwrap();
    // Units per the MAVLink spec: degE7 about PX4 SITL's home, mm, HDOP x 100, mm accuracies.
    assert!((f.lat - 473_977_420).abs() < 500, "lat {}", f.lat);
    assert!((f.lon - 85_455_940).abs() < 500, "lon {}", f.lon);
    assert!((f.alt - 488_000).abs() < 6000, "alt {} mm", f.alt);
    assert_eq!(f.eph, 70);
    assert_eq!(f.epv, 110);
    assert_eq!(f.satellites_visible, 30);
    assert_eq!(f.h_acc, 1005);
    assert_eq!(f.cog, u16::MAX, "standing still: no course");
    let est = v.sim().estimate();
    assert!(est.position_valid, "the estimator uses the GNSS fix");
    assert!(v.sim().vehicle().estimator().counters().gnss_fused > 40);
    assert!(
        (est.position_ned_m - v.sim().truth().position_ned_m)
            .xy()
            .norm()
            < 3.0,
        "within metres on a 3D fix"
    );
    v.sim_mut().arm().expect("arming on a GNSS position");
}

#[test]
fn relayed_corrections_are_reassembled_by_px4_rules_and_bring_rtk_fixed() {
    let mut v = outdoor();
    let mut base = BaseStation::new(BaseConfig::default());
    let mut frag = Fragmenter::new();
    let mut all = Vec::new();
    let mut sent = 0;
    for _ in 0..15 {
        sent += send_epoch(&mut v, &mut base, &mut frag);
        all.extend(v.advance(1.0));
    }
    let c = v.gps().unwrap().counters();
    assert_eq!(c.messages as usize, sent);
    assert_eq!(c.frames, 15 * 5, "every 1005 and MSM7 frame came out whole");
    assert_eq!((c.rejected, c.crc_failures), (0, 0));
    assert!(
        sent > 15 * 5,
        "MSM7 frames above 180 bytes went in fragments"
    );
    let counts = v.gps().unwrap().receiver().counts();
    assert_eq!((counts.station, counts.observations), (15, 60));
    let g = fixes(&all);
    let first = |t: GpsFixType| g.iter().position(|f| f.fix_type == t);
    let (float, fixed) = (
        first(GpsFixType::GPS_FIX_TYPE_RTK_FLOAT).unwrap(),
        first(GpsFixType::GPS_FIX_TYPE_RTK_FIXED).unwrap(),
    );
    assert!(float < fixed);
    let last = g.last().unwrap();
    assert_eq!(last.fix_type, GpsFixType::GPS_FIX_TYPE_RTK_FIXED);
    assert!(last.h_acc < 10, "cm accuracy: {} mm", last.h_acc);
    let est = v.sim().estimate();
    let err = (est.position_ned_m - v.sim().truth().position_ned_m).norm();
    assert!(
        err < 0.05,
        "the estimate follows the fixed solution: {err} m"
    );

    // The corrections stop: fixed is held for 5 s, then float.
    let quiet = fixes(&v.advance(8.0));
    assert_eq!(
        quiet.last().unwrap().fix_type,
        GpsFixType::GPS_FIX_TYPE_RTK_FLOAT
    );
}

#[test]
fn a_corrupted_fragment_is_rejected_or_fails_the_crc_and_is_counted() {
    let mut v = outdoor();
    let mut base = BaseStation::new(BaseConfig::default());
    let mut frag = Fragmenter::new();
    let frames = base.epoch().unwrap();
    let long = frames.iter().find(|f| f.len() > 180).unwrap();
    let mut msgs: Vec<_> = frag.fragment(long).collect();
    // A flipped byte in the data: the frame reassembles but its CRC fails.
    msgs[0].data[10] ^= 0xFF;
    for m in &msgs {
        v.handle(255, 190, &MavMessage::GPS_RTCM_DATA(m.clone()));
    }
    // A length beyond the 180-byte field: PX4's rules reject the message.
    let mut bad = msgs[0].clone();
    bad.len = 200;
    v.handle(255, 190, &MavMessage::GPS_RTCM_DATA(bad));
    let c = v.gps().unwrap().counters();
    assert_eq!(c.frames, 0);
    assert_eq!(c.rejected, 1);
    assert!(c.crc_failures >= 1, "{c:?}");
}

#[test]
fn vision_stays_the_indoor_path_when_both_are_there() {
    let cfg = SitlConfig {
        gps: Some(GpsConfig::default()),
        ..SitlConfig::default()
    };
    let mut v = SitlVehicle::new(&box8(), cfg).unwrap();
    let _ = v.advance(5.0);
    let c = v.sim().vehicle().estimator().counters();
    assert_eq!(c.gnss_fused, 0, "{c:?}");
    assert!(c.gnss_ignored > 15, "{c:?}");
    assert!(c.fused > 200);
}

#[test]
fn without_a_gps_module_there_is_no_gps_raw_int() {
    let mut v = SitlVehicle::new(&box8(), SitlConfig::default()).unwrap();
    assert!(fixes(&v.advance(3.0)).is_empty());
    assert!(v.gps().is_none());
}

/// The paper's outdoor mission (take-off to 5 m, 50 m at 16°, back, land) as QGroundControl
/// writes it, in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT about PX4 SITL's home.
#[allow(deprecated)]
fn paper_mission() -> Vec<parcelgcs_protocols::mav::common::MISSION_ITEM_INT_DATA> {
    use parcelgcs_protocols::mav::common::{
        MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionType,
    };
    let far = nalgebra::Vector3::new(
        50.0 * 16f64.to_radians().cos(),
        50.0 * 16f64.to_radians().sin(),
        0.0,
    );
    let (flat, flon) = global_of(&far);
    let item = |seq: u16, command, lat: f64, lon: f64, z: f32| MISSION_ITEM_INT_DATA {
        param2: 0.5,
        param4: f32::NAN,
        x: (lat * 1e7).round() as i32,
        y: (lon * 1e7).round() as i32,
        z,
        seq,
        command,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        ..Default::default()
    };
    vec![
        item(
            0,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            HOME_LAT_DEG,
            HOME_LON_DEG,
            5.0,
        ),
        item(1, MavCmd::MAV_CMD_NAV_WAYPOINT, flat, flon, 5.0),
        item(
            2,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            HOME_LAT_DEG,
            HOME_LON_DEG,
            5.0,
        ),
        item(3, MavCmd::MAV_CMD_NAV_LAND, HOME_LAT_DEG, HOME_LON_DEG, 0.0),
    ]
}

fn upload(v: &mut SitlVehicle, items: &[parcelgcs_protocols::mav::common::MISSION_ITEM_INT_DATA]) {
    use parcelgcs_protocols::mav::common::{MISSION_COUNT_DATA, MavMissionResult};
    let mut replies = v.handle(
        255,
        190,
        &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    for it in items {
        assert!(matches!(&replies[..], [MavMessage::MISSION_REQUEST_INT(r)] if r.seq == it.seq));
        replies = v.handle(255, 190, &MavMessage::MISSION_ITEM_INT(it.clone()));
    }
    assert!(
        matches!(&replies[..], [MavMessage::MISSION_ACK(a)] if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED),
        "{replies:?}"
    );
}

/// Cross-track error: the horizontal distance of `p` from the line through `a` and `b` (an
/// overshoot past the waypoint is along the track, not across it).
fn cross_track(
    p: nalgebra::Vector2<f64>,
    a: nalgebra::Vector2<f64>,
    b: nalgebra::Vector2<f64>,
) -> f64 {
    let d = b - a;
    let u = (p - a).dot(&d) / d.norm_squared();
    (p - (a + d * u)).norm()
}

#[test]
fn the_paper_mission_in_gusts_on_rtk_fixed_lands_within_half_a_metre_of_home() {
    use crate::vehicle::FlightMode;
    use crate::wind::WindConfig;
    let mut cfg = SitlConfig {
        gps: Some(GpsConfig::default()),
        ..SitlConfig::default()
    };
    cfg.sim.mocap = None;
    cfg.sim.environment.wind = WindConfig::paper_outdoor_day();
    let mut v = SitlVehicle::new(&box8(), cfg).unwrap();
    let mut base = BaseStation::new(BaseConfig::default());
    let mut frag = Fragmenter::new();
    // Corrections at the base's 1 Hz until the rover is fixed.
    let mut fix = GpsFixType::GPS_FIX_TYPE_NO_FIX;
    let mut t = 0.0;
    while fix != GpsFixType::GPS_FIX_TYPE_RTK_FIXED {
        send_epoch(&mut v, &mut base, &mut frag);
        if let Some(g) = fixes(&v.advance(1.0)).last() {
            fix = g.fix_type;
        }
        t += 1.0;
        assert!(t < 30.0, "RTK fixed within 30 s");
    }
    // The fix jumped from the 3D solution to the fixed one: the estimator takes the jump after
    // 2 s of refusing it (see the estimator); the operator waits for a settled fix as on a field.
    for _ in 0..3 {
        send_epoch(&mut v, &mut base, &mut frag);
        let _ = v.advance(1.0);
    }
    assert!(v.sim().vehicle().estimator().counters().gnss_resets >= 1);
    upload(&mut v, &paper_mission());
    let home = v.sim().truth().position_ned_m;
    v.sim_mut().arm().unwrap();
    v.sim_mut().set_mode(FlightMode::Mission).unwrap();
    let far = home.xy()
        + nalgebra::Vector2::new(
            50.0 * 16f64.to_radians().cos(),
            50.0 * 16f64.to_radians().sin(),
        );
    let (mut out_worst, mut back_worst, mut farthest) = (0.0f64, 0.0f64, 0.0f64);
    let mut est_worst = 0.0f64;
    let mut fixed_all_flight = true;
    let mut elapsed = 0.0;
    while v.sim().status().armed {
        // Corrections keep coming once a second, 0.1 s at a time.
        for k in 0..10 {
            if k == 0 {
                send_epoch(&mut v, &mut base, &mut frag);
            }
            for g in fixes(&v.advance(0.1)) {
                fixed_all_flight &= g.fix_type == GpsFixType::GPS_FIX_TYPE_RTK_FIXED;
            }
            let truth = v.sim().truth().position_ned_m;
            let est = v.sim().estimate().position_ned_m;
            est_worst = est_worst.max((est - truth).norm());
            let leg = v.sim().vehicle().mission_current();
            let p = truth.xy();
            farthest = farthest.max((p - home.xy()).norm());
            match leg {
                1 => out_worst = out_worst.max(cross_track(p, home.xy(), far)),
                2 => back_worst = back_worst.max(cross_track(p, far, home.xy())),
                _ => {}
            }
        }
        elapsed += 1.0;
        assert!(elapsed < 180.0, "the mission ends within 3 minutes");
    }
    let landed = v.sim().truth().position_ned_m;
    let landing_error = (landed - home).xy().norm();
    eprintln!(
        "lockstep outdoor mission: {elapsed:.0} s, farthest {farthest:.2} m, cross-track worst \
         out {out_worst:.3} m back {back_worst:.3} m, landing error {landing_error:.3} m, \
         estimate error worst {est_worst:.3} m"
    );
    assert!(fixed_all_flight, "RTK fixed through the flight");
    assert!(farthest > 49.5, "the far waypoint was reached: {farthest}");
    assert!(
        out_worst < 1.0 && back_worst < 1.0,
        "{out_worst} {back_worst}"
    );
    assert!(landing_error < 0.5, "landed {landing_error} m from home");
    assert!(
        est_worst < 0.3,
        "the estimate stays on the truth: {est_worst}"
    );
}

#[test]
fn gps_raw_int_carries_ground_speed_course_and_accuracies_in_mavlink_units() {
    let fix = Fix {
        time_us: 12_345_678,
        fix_type: FixType::RtkFixed,
        // 100 m north, 50 m east, 5 m up of PX4 SITL's home.
        position_ned_m: nalgebra::Vector3::new(100.0, 50.0, -5.0),
        velocity_ned_m_s: nalgebra::Vector3::new(3.0, 3.0, -0.5),
        h_acc_m: 0.0086,
        v_acc_m: 0.0128,
        s_acc_m_s: 0.02,
        satellites: 30,
        hdop: 0.7,
        vdop: 1.1,
        correction_age_s: Some(0.4),
    };
    let MavMessage::GPS_RAW_INT(g) = gps_raw_int(&fix) else {
        panic!("GPS_RAW_INT");
    };
    assert_eq!(g.time_usec, 12_345_678);
    assert_eq!(g.fix_type, GpsFixType::GPS_FIX_TYPE_RTK_FIXED);
    // 100 m of latitude is 100 / 6371000 rad = 8.9932e-4 degrees.
    assert_eq!(g.lat, 473_977_420 + 8_993);
    // 50 m of longitude at 47.4 N: 50 / (6371000 cos 47.397742°) rad = 6.6429e-4 degrees.
    assert_eq!(g.lon, 85_455_940 + 6_643);
    assert_eq!((g.alt, g.alt_ellipsoid), (493_000, 493_000), "mm above MSL");
    assert_eq!(g.vel, 424, "ground speed, cm/s");
    assert_eq!(g.cog, 4500, "course north-east, cdeg");
    assert_eq!((g.h_acc, g.v_acc, g.vel_acc), (9, 13, 20), "mm, mm, mm/s");
    assert_eq!((g.eph, g.epv), (70, 110), "HDOP and VDOP x 100");
    assert_eq!(g.yaw, 0, "no dual-antenna heading");
}
