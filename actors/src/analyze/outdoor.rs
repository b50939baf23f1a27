//! Post-flight analysis of the outdoor experiment (§IV.B): the point-to-point mission flown on
//! RTK GNSS, take-off, 50 m at a bearing of 16° at 5 m, back, land at home.
//!
//! The paper shows these flights only as 3D trajectories (Fig. 14, every flight grey); this
//! module draws that figure and adds the numbers the paper calls impractical to give as one
//! position error: the cross-track error of each leg and the landing error from home.
//!
//! Input: the daemon's MCAP files. A *mission flight* is an arm-to-disarm interval of
//! `/vehicle/state` during which the vehicle was in `AUTO.MISSION`, or in which a `/mission/event`
//! "started" was logged (the daemon started it). One file may hold several flights. Positions are
//! `/vehicle/global_position` (PX4's estimate, the flight log's view), turned into metres north,
//! east and down about home with the mission generator's projection.
//!
//! Method:
//! - Home: given, or the vehicle's last global position before it armed (the mission generator's
//!   "home from the vehicle").
//! - The mission: [`OutdoorMission`], the paper's by default; the far waypoint is
//!   [`crate::mission::plan::destination`] of home.
//! - Legs: the cruise is the span of samples within [`CRUISE_BAND_M`] of the mission altitude;
//!   it is split at the sample farthest from home into the outbound leg (home → far waypoint)
//!   and the return leg (far waypoint → home). The split is geometric, so it needs no
//!   MISSION_CURRENT in the log.
//! - Cross-track error: the horizontal distance of each sample from the line through the leg's
//!   ends (RMS, mean and maximum per leg). Running past the far waypoint is along the track: it
//!   is reported as the overshoot, the largest along-track distance beyond the far waypoint.
//! - Altitude error: RMS of the height above home minus the mission altitude over the cruise.
//! - Landing error: the horizontal distance from home of the last position of the flight.
//!
//! Known limits: the projection is the equirectangular one of the generator (sub-millimetre over
//! the mission's 50 m); samples are not resampled in time, so the RMS weights the log's rate.

use std::path::Path;

use serde::Serialize;

use super::{AnalyzeError, Stat, stat};
use crate::mission::plan::{
    Home, PAPER_ALTITUDE_M, PAPER_BEARING_DEG, PAPER_DISTANCE_M, destination, offset_ne_m,
};

/// Samples within this of the mission altitude count as cruising, m.
pub const CRUISE_BAND_M: f64 = 1.0;

/// The mission flown: the generator's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OutdoorMission {
    pub distance_m: f64,
    pub bearing_deg: f64,
    pub altitude_m: f64,
}

impl Default for OutdoorMission {
    /// The paper's: 50 m at 16° at 5 m.
    fn default() -> Self {
        Self {
            distance_m: PAPER_DISTANCE_M,
            bearing_deg: PAPER_BEARING_DEG,
            altitude_m: PAPER_ALTITUDE_M,
        }
    }
}

/// One mission flight read from a log.
#[derive(Debug, Clone, PartialEq)]
pub struct OutdoorFlight {
    pub name: String,
    /// Where the mission starts and ends.
    pub home: Home,
    /// (log time s, [north, east, down] m about home).
    pub track: Vec<(f64, [f64; 3])>,
}

/// The errors of one leg.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LegResult {
    /// "out" (home → far waypoint) or "back".
    pub leg: &'static str,
    pub samples: usize,
    pub cross_track_rms_m: f64,
    pub cross_track_mean_m: f64,
    pub cross_track_max_m: f64,
}

/// The analysis of one flight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutdoorResult {
    pub name: String,
    pub home_lat_deg: f64,
    pub home_lon_deg: f64,
    pub samples: usize,
    pub duration_s: f64,
    pub legs: Vec<LegResult>,
    /// Largest along-track distance past the far waypoint, m (0 if it never got there).
    pub overshoot_m: f64,
    /// Farthest horizontal distance from home, m.
    pub farthest_m: f64,
    pub altitude_rms_m: f64,
    /// Horizontal distance of the final position from home, m, and its north/east parts.
    pub landing_error_m: f64,
    pub landing_offset_ne_m: [f64; 2],
}

/// The analysis of a set of outdoor flights (the JSON output).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutdoorReport {
    pub mission: OutdoorMission,
    pub flights: Vec<OutdoorResult>,
    pub cross_track_rms_out_m: Stat,
    pub cross_track_rms_back_m: Stat,
    pub landing_error_m: Stat,
}

#[derive(Debug, Clone, Copy)]
struct Global {
    t: f64,
    lat: f64,
    lon: f64,
    rel_alt: f64,
}

fn num(v: &serde_json::Value, k: &str) -> Option<f64> {
    v.get(k)?.as_f64()
}

/// Reads the mission flights of an MCAP file's bytes. `home` overrides the home taken from the
/// vehicle. A file without a mission flight gives an empty list.
pub fn flights_from_mcap(
    name: &str,
    bytes: &[u8],
    home: Option<Home>,
) -> Result<Vec<OutdoorFlight>, AnalyzeError> {
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        return Err(AnalyzeError::NotMcap {
            path: name.into(),
            detail: "no mcap magic".into(),
        });
    }
    let stream = mcap::MessageStream::new(bytes).map_err(|e| AnalyzeError::NotMcap {
        path: name.into(),
        detail: e.to_string(),
    })?;
    let mut globals = Vec::new();
    // (time, armed, mode) and the times of "started" events.
    let mut states: Vec<(f64, bool, bool)> = Vec::new();
    let mut started = Vec::new();
    for m in stream.map_while(Result::ok) {
        let topic = m.channel.topic.as_str();
        if !matches!(
            topic,
            "/vehicle/global_position" | "/vehicle/state" | "/mission/event"
        ) {
            continue;
        }
        let t = m.log_time as f64 * 1e-9;
        let Ok(v) = serde_json::from_slice::<serde_json::Value>(&m.data) else {
            continue;
        };
        match topic {
            "/vehicle/global_position" => {
                if let (Some(lat), Some(lon), Some(rel_alt)) = (
                    num(&v, "lat_deg"),
                    num(&v, "lon_deg"),
                    num(&v, "relative_alt_m"),
                ) && lat.is_finite()
                    && lon.is_finite()
                    && rel_alt.is_finite()
                {
                    globals.push(Global {
                        t,
                        lat,
                        lon,
                        rel_alt,
                    });
                }
            }
            "/vehicle/state" => {
                if let Some(armed) = v.get("armed").and_then(|a| a.as_bool()) {
                    let mission = v.get("mode").and_then(|m| m.as_str()) == Some("AUTO.MISSION");
                    states.push((t, armed, mission));
                }
            }
            _ => {
                if v.get("kind").and_then(|k| k.as_str()) == Some("started") {
                    started.push(t);
                }
            }
        }
    }
    // Arm-to-disarm intervals; one still armed at the end of the file runs to its end.
    let end_of_log = globals.last().map_or(0.0, |g| g.t);
    let mut intervals: Vec<(f64, f64, bool)> = Vec::new();
    let mut open: Option<(f64, bool)> = None;
    for &(t, armed, mission) in &states {
        match (&mut open, armed) {
            (None, true) => open = Some((t, mission)),
            (Some((_, seen)), true) => *seen |= mission,
            (Some((from, seen)), false) => {
                intervals.push((*from, t, *seen));
                open = None;
            }
            (None, false) => {}
        }
    }
    if let Some((from, seen)) = open {
        intervals.push((from, end_of_log.max(from), seen));
    }
    let mut flights = Vec::new();
    for &(from, to, mission_mode) in &intervals {
        // A "started" event comes with the arming (the client arms, then switches mode).
        let by_event = started.iter().any(|&s| s >= from - 5.0 && s <= to);
        if !(mission_mode || by_event) {
            continue;
        }
        let home = match home {
            Some(h) => h,
            None => {
                let before = globals.iter().rev().find(|g| g.t <= from);
                let Some(g) = before.or_else(|| globals.iter().find(|g| g.t >= from)) else {
                    continue;
                };
                Home {
                    lat_deg: g.lat,
                    lon_deg: g.lon,
                    alt_msl_m: 0.0,
                }
            }
        };
        let track: Vec<_> = globals
            .iter()
            .filter(|g| g.t >= from && g.t <= to)
            .map(|g| {
                let (n, e) = offset_ne_m(&home, g.lat, g.lon);
                (g.t, [n, e, -g.rel_alt])
            })
            .collect();
        if track.is_empty() {
            continue;
        }
        flights.push(OutdoorFlight {
            name: name.to_string(),
            home,
            track,
        });
    }
    // Several mission flights in one file: number them in order.
    if flights.len() > 1 {
        for (k, f) in flights.iter_mut().enumerate() {
            f.name = format!("{name}#{}", k + 1);
        }
    }
    Ok(flights)
}

/// Reads the mission flights of an MCAP file on disk.
pub fn read(path: &Path, home: Option<Home>) -> Result<Vec<OutdoorFlight>, AnalyzeError> {
    let bytes = std::fs::read(path).map_err(|e| AnalyzeError::Read {
        path: path.display().to_string(),
        source: e,
    })?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    flights_from_mcap(&name, &bytes, home)
}

/// The far waypoint of `mission` about its home, [north, east] m.
pub fn far_waypoint_ne(home: &Home, mission: &OutdoorMission) -> [f64; 2] {
    let (lat, lon) = destination(home, mission.distance_m, mission.bearing_deg);
    let (n, e) = offset_ne_m(home, lat, lon);
    [n, e]
}

/// The mission's path, NED about home: home on the ground, up, far waypoint, back, down.
pub fn mission_path(home: &Home, mission: &OutdoorMission) -> Vec<[f64; 3]> {
    let [n, e] = far_waypoint_ne(home, mission);
    let up = -mission.altitude_m;
    vec![
        [0.0, 0.0, 0.0],
        [0.0, 0.0, up],
        [n, e, up],
        [0.0, 0.0, up],
        [0.0, 0.0, 0.0],
    ]
}

fn leg(name: &'static str, d: &[f64]) -> LegResult {
    let n = d.len();
    let (rms, mean, max) = if n == 0 {
        (f64::NAN, f64::NAN, f64::NAN)
    } else {
        (
            (d.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt(),
            d.iter().sum::<f64>() / n as f64,
            d.iter().copied().fold(0.0, f64::max),
        )
    };
    LegResult {
        leg: name,
        samples: n,
        cross_track_rms_m: rms,
        cross_track_mean_m: mean,
        cross_track_max_m: max,
    }
}

impl OutdoorFlight {
    /// This flight's errors against `mission`.
    pub fn analyze(&self, mission: &OutdoorMission) -> Result<OutdoorResult, AnalyzeError> {
        let far = far_waypoint_ne(&self.home, mission);
        let len = far[0].hypot(far[1]);
        let dir = if len > 0.0 {
            [far[0] / len, far[1] / len]
        } else {
            [1.0, 0.0]
        };
        let cruise: Vec<usize> = self
            .track
            .iter()
            .enumerate()
            .filter(|(_, (_, p))| (-p[2] - mission.altitude_m).abs() <= CRUISE_BAND_M)
            .map(|(i, _)| i)
            .collect();
        let (Some(&first), Some(&last)) = (cruise.first(), cruise.last()) else {
            return Err(AnalyzeError::NoSamples {
                name: self.name.clone(),
                what: "positions at the mission altitude",
            });
        };
        let span = self.track.get(first..=last).unwrap_or_default();
        let dist = |p: &[f64; 3]| p[0].hypot(p[1]);
        let split = span
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |(bi, bd), (i, (_, p))| {
                if dist(p) > bd { (i, dist(p)) } else { (bi, bd) }
            })
            .0;
        // Signed distance across the home–far line and distance along it.
        let across = |p: &[f64; 3]| (p[1] * dir[0] - p[0] * dir[1]).abs();
        let along = |p: &[f64; 3]| p[0] * dir[0] + p[1] * dir[1];
        let out: Vec<f64> = span
            .iter()
            .take(split + 1)
            .map(|(_, p)| across(p))
            .collect();
        let back: Vec<f64> = span
            .iter()
            .skip(split + 1)
            .map(|(_, p)| across(p))
            .collect();
        let overshoot = span.iter().map(|(_, p)| along(p) - len).fold(0.0, f64::max);
        let farthest = self.track.iter().map(|(_, p)| dist(p)).fold(0.0, f64::max);
        let alt_rms = (span
            .iter()
            .map(|(_, p)| (-p[2] - mission.altitude_m).powi(2))
            .sum::<f64>()
            / span.len() as f64)
            .sqrt();
        let (t0, t1) = (
            self.track.first().map_or(0.0, |s| s.0),
            self.track.last().map_or(0.0, |s| s.0),
        );
        let end = self.track.last().map_or([0.0; 3], |s| s.1);
        Ok(OutdoorResult {
            name: self.name.clone(),
            home_lat_deg: self.home.lat_deg,
            home_lon_deg: self.home.lon_deg,
            samples: self.track.len(),
            duration_s: t1 - t0,
            legs: vec![leg("out", &out), leg("back", &back)],
            overshoot_m: overshoot,
            farthest_m: farthest,
            altitude_rms_m: alt_rms,
            landing_error_m: end[0].hypot(end[1]),
            landing_offset_ne_m: [end[0], end[1]],
        })
    }
}

/// Analyses several outdoor flights against one mission.
pub fn analyze_outdoor(
    flights: &[OutdoorFlight],
    mission: &OutdoorMission,
) -> Result<OutdoorReport, AnalyzeError> {
    if flights.is_empty() {
        return Err(AnalyzeError::NoFlights);
    }
    let results = flights
        .iter()
        .map(|f| f.analyze(mission))
        .collect::<Result<Vec<_>, _>>()?;
    let leg_rms = |k: usize| {
        results
            .iter()
            .filter_map(move |r| r.legs.get(k).map(|l| l.cross_track_rms_m))
            .filter(|x| x.is_finite())
    };
    Ok(OutdoorReport {
        mission: *mission,
        cross_track_rms_out_m: stat(leg_rms(0)),
        cross_track_rms_back_m: stat(leg_rms(1)),
        landing_error_m: stat(results.iter().map(|r| r.landing_error_m)),
        flights: results,
    })
}

impl OutdoorReport {
    /// The table printed by `parcelgcs analyze` for outdoor flights (Markdown), centimetres.
    pub fn table(&self) -> String {
        let mut s = String::from(
            "| flight | samples | out XTE rms / max cm | back XTE rms / max cm | overshoot cm | \
             altitude rms cm | landing error cm |\n|---|---|---|---|---|---|---|\n",
        );
        let cm = |x: f64| x * 100.0;
        for r in &self.flights {
            let l = |k: usize| {
                r.legs.get(k).map_or("-".to_string(), |l| {
                    format!(
                        "{:.1} / {:.1}",
                        cm(l.cross_track_rms_m),
                        cm(l.cross_track_max_m)
                    )
                })
            };
            s.push_str(&format!(
                "| {} | {} | {} | {} | {:.1} | {:.1} | {:.1} |\n",
                r.name,
                r.samples,
                l(0),
                l(1),
                cm(r.overshoot_m),
                cm(r.altitude_rms_m),
                cm(r.landing_error_m)
            ));
        }
        s.push_str(&format!(
            "| mean ± std | | {:.1} ± {:.1} | {:.1} ± {:.1} | | | {:.1} ± {:.1} |\n",
            cm(self.cross_track_rms_out_m.mean),
            cm(self.cross_track_rms_out_m.std),
            cm(self.cross_track_rms_back_m.mean),
            cm(self.cross_track_rms_back_m.std),
            cm(self.landing_error_m.mean),
            cm(self.landing_error_m.std)
        ));
        s
    }
}
