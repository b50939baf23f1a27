//! Mission generators: the paper's outdoor flight as MISSION_ITEM_INTs.
//!
//! The paper's outdoor experiment: take off, fly 50 m at a bearing of 16° at 5 m altitude, come
//! back, land at home. [`point_to_point`] builds that flight for any distance, bearing and
//! altitude; [`paper_outdoor_mission`] with the paper's numbers. Items are in
//! MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (latitude and longitude in 1e-7 degrees, altitude above
//! home), the frame QGroundControl writes, so the mission means the same on any autopilot.
//!
//! Known limits: the destination is computed on a sphere of the WGS-84 mean radius; over 50 m
//! the difference to the ellipsoid is below a millimetre.

#![allow(deprecated)]

use parcelgcs_protocols::mav::common::{MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionType};

/// The paper's outdoor leg: 50 m.
pub const PAPER_DISTANCE_M: f64 = 50.0;
/// ... at a bearing of 16° from north.
pub const PAPER_BEARING_DEG: f64 = 16.0;
/// ... at 5 m above home.
pub const PAPER_ALTITUDE_M: f64 = 5.0;
/// Waypoint acceptance radius: 0.5 m, the landing accuracy the outdoor flights are judged by
/// (PX4's default NAV_ACC_RAD is 2 m, too loose for a 50 m leg flown in RTK).
pub const ACCEPTANCE_M: f32 = 0.5;
/// WGS-84 mean Earth radius (IUGG R1), metres.
pub const EARTH_RADIUS_M: f64 = 6_371_008.8;

/// Where the mission starts and ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Above mean sea level (for reference; items are relative to home).
    pub alt_msl_m: f64,
}

/// The point `distance_m` from `home` along `bearing_deg` (great circle).
pub fn destination(home: &Home, distance_m: f64, bearing_deg: f64) -> (f64, f64) {
    let (lat1, lon1) = (home.lat_deg.to_radians(), home.lon_deg.to_radians());
    let d = distance_m / EARTH_RADIUS_M;
    let b = bearing_deg.to_radians();
    let lat2 = (lat1.sin() * d.cos() + lat1.cos() * d.sin() * b.cos()).asin();
    let lon2 = lon1 + (b.sin() * d.sin() * lat1.cos()).atan2(d.cos() - lat1.sin() * lat2.sin());
    (lat2.to_degrees(), lon2.to_degrees())
}

fn deg_e7(deg: f64) -> i32 {
    (deg * 1e7).round() as i32
}

fn item(seq: u16, command: MavCmd, lat: f64, lon: f64, alt: f32, p2: f32) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: 0.0,
        param2: p2,
        param3: 0.0,
        // NaN yaw: keep the current heading (PX4 and QGC).
        param4: f32::NAN,
        x: deg_e7(lat),
        y: deg_e7(lon),
        z: alt,
        seq,
        command,
        target_system: 0,
        target_component: 0,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        current: u8::from(seq == 0),
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

/// Take-off at home to `altitude_m`, a waypoint `distance_m` along `bearing_deg`, a waypoint
/// back over home, land at home. Sequence numbers 0..=3; targets are filled in on upload.
pub fn point_to_point(
    home: &Home,
    distance_m: f64,
    bearing_deg: f64,
    altitude_m: f64,
) -> Vec<MISSION_ITEM_INT_DATA> {
    let (lat, lon) = destination(home, distance_m, bearing_deg);
    let alt = altitude_m as f32;
    vec![
        item(
            0,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            home.lat_deg,
            home.lon_deg,
            alt,
            0.0,
        ),
        item(1, MavCmd::MAV_CMD_NAV_WAYPOINT, lat, lon, alt, ACCEPTANCE_M),
        item(
            2,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            home.lat_deg,
            home.lon_deg,
            alt,
            ACCEPTANCE_M,
        ),
        item(
            3,
            MavCmd::MAV_CMD_NAV_LAND,
            home.lat_deg,
            home.lon_deg,
            0.0,
            0.0,
        ),
    ]
}

/// The paper's outdoor flight from `home`.
pub fn paper_outdoor_mission(home: &Home) -> Vec<MISSION_ITEM_INT_DATA> {
    point_to_point(home, PAPER_DISTANCE_M, PAPER_BEARING_DEG, PAPER_ALTITUDE_M)
}

/// North and east offsets of (lat, lon) from home, metres (flat Earth, for checking legs).
pub fn offset_ne_m(home: &Home, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
    let n = (lat_deg - home.lat_deg).to_radians() * EARTH_RADIUS_M;
    let e =
        (lon_deg - home.lon_deg).to_radians() * EARTH_RADIUS_M * home.lat_deg.to_radians().cos();
    (n, e)
}
