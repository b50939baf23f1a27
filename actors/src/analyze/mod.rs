//! Post-flight analysis of the indoor experiment: RMSE of position X, Y, Z and of yaw against
//! the setpoint, with the paper's method (§IV.C.3), and the plots of its Fig. 11, 12 and 13.
//!
//! Method: each flight is aligned on the start of its Lissajous (the first streamed setpoint of
//! phase `lissajous` is t = 0), take-off and landing are trimmed, and every measured sample in
//! the window is compared with the setpoint at its time, linearly interpolated between the
//! streamed points (yaw on the circle). The RMSE window is the loop itself by default; with
//! [`Window::WithHolds`] the holds before and after are kept too (the span of the paper's
//! Fig. 11, from −5 s). The paper does not say which; the loop is the default because the paper
//! reports a 20 cm Z deviation at the start of the hold that settles within its 5 s, which alone
//! would make the Z RMSE over the holds about 3.5 cm, not the 1.6 cm it reports. The plots always
//! show the holds. RMSE per axis per flight; over several flights the mean
//! and the sample standard deviation (n − 1; zero for a single flight), Fig. 12's bars and
//! whiskers.
//!
//! Input: MCAP files written by the daemon's logger (JSON channels): `/offboard/setpoint`, and
//! either `/vehicle/local_position` with `/vehicle/attitude` (PX4's own estimate, what the
//! paper's flight logs held; the default) or `/mocap/pose` (the motion capture's view). A file
//! cut short by a kill is read up to its last complete record.
//!
//! Outdoor flights (the point-to-point mission on RTK GNSS, §IV.B) are [`outdoor`]'s: Fig. 14,
//! cross-track error per leg and landing error from home.
//!
//! Plots are hand-written SVG (no plotting dependency): Fig. 11 (X, Y, Z vs time, each flight
//! grey, the setpoint blue), Fig. 12 (mean RMSE bars with ±std whiskers, yaw on the right axis)
//! and Fig. 13 (the 3D path in an isometric view).

pub mod outdoor;
pub mod svg;

use std::f64::consts::{PI, TAU};
use std::path::Path;

use serde::Serialize;

/// Which part of the flight the RMSE covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Window {
    /// The Lissajous loop (the default).
    #[default]
    Loop,
    /// The hold before, the loop and the hold after.
    WithHolds,
}

/// Which measurement is compared with the setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// PX4's LOCAL_POSITION_NED and ATTITUDE (the flight log's view).
    Vehicle,
    /// The mocap rigid body.
    Mocap,
}

/// One streamed setpoint: time (s, log time), phase, position NED and yaw.
#[derive(Debug, Clone, PartialEq)]
pub struct SetpointSample {
    pub t_s: f64,
    pub phase: String,
    pub position_ned_m: [f64; 3],
    pub yaw_rad: f64,
}

/// A flight as the analysis sees it: what was sent and what was measured, log times in s.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Flight {
    pub name: String,
    pub setpoints: Vec<SetpointSample>,
    pub positions: Vec<(f64, [f64; 3])>,
    pub yaws: Vec<(f64, f64)>,
}

/// Why a flight cannot be analysed.
#[derive(Debug, thiserror::Error)]
pub enum AnalyzeError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not an mcap file: {detail}")]
    NotMcap { path: String, detail: String },
    #[error("{name}: no setpoint of phase lissajous (was Table 2 flown?)")]
    NoLissajous { name: String },
    #[error("{name}: no measured {what} inside the analysis window")]
    NoSamples { name: String, what: &'static str },
    #[error("no flights given")]
    NoFlights,
}

/// The RMSE of one flight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlightResult {
    pub name: String,
    pub position_samples: usize,
    pub yaw_samples: usize,
    /// Window kept, s relative to the Lissajous start.
    pub window_s: [f64; 2],
    pub rmse_x_m: f64,
    pub rmse_y_m: f64,
    pub rmse_z_m: f64,
    pub rmse_yaw_rad: f64,
}

/// Mean and standard deviation of one quantity over the flights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
}

/// The analysis of a set of flights (the JSON output).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub source: &'static str,
    /// "loop" or "with_holds".
    pub window: &'static str,
    pub flights: Vec<FlightResult>,
    pub x_m: Stat,
    pub y_m: Stat,
    pub z_m: Stat,
    pub yaw_rad: Stat,
}

fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

fn f(v: &serde_json::Value, path: &[&str]) -> Option<f64> {
    let mut v = v;
    for p in path {
        v = v.get(p)?;
    }
    v.as_f64()
}

/// Yaw of an `[x, y, z, w]` quaternion (FRD body in NED).
fn yaw_of(q: [f64; 4]) -> f64 {
    let [x, y, z, w] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

impl Flight {
    /// Reads a flight from the bytes of an MCAP file.
    pub fn from_mcap(name: &str, bytes: &[u8], source: Source) -> Result<Self, AnalyzeError> {
        // MCAP's magic (spec: 0x89 "MCAP0" CR LF); the stream reader only notices it lazily.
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
        let mut fl = Flight {
            name: name.into(),
            ..Flight::default()
        };
        // A truncated file (a killed daemon) ends in an error: keep what came before it.
        for m in stream.map_while(Result::ok) {
            let t = m.log_time as f64 * 1e-9;
            let topic = m.channel.topic.as_str();
            let wanted = matches!(
                (topic, source),
                ("/offboard/setpoint", _)
                    | (
                        "/vehicle/local_position" | "/vehicle/attitude",
                        Source::Vehicle
                    )
                    | ("/mocap/pose", Source::Mocap)
            );
            if !wanted {
                continue;
            }
            let Ok(v) = serde_json::from_slice::<serde_json::Value>(&m.data) else {
                continue;
            };
            match topic {
                "/offboard/setpoint" => {
                    let p = v.get("position_ned_m").and_then(|p| p.as_array());
                    let xyz = p.and_then(|p| {
                        Some([
                            p.first()?.as_f64()?,
                            p.get(1)?.as_f64()?,
                            p.get(2)?.as_f64()?,
                        ])
                    });
                    if let (Some(xyz), Some(yaw), Some(phase)) = (
                        xyz,
                        f(&v, &["yaw_rad"]),
                        v.get("phase").and_then(|p| p.as_str()),
                    ) {
                        fl.setpoints.push(SetpointSample {
                            t_s: t,
                            phase: phase.into(),
                            position_ned_m: xyz,
                            yaw_rad: yaw,
                        });
                    }
                }
                "/vehicle/local_position" => {
                    if let (Some(x), Some(y), Some(z)) =
                        (f(&v, &["x_m"]), f(&v, &["y_m"]), f(&v, &["z_m"]))
                    {
                        fl.positions.push((t, [x, y, z]));
                    }
                }
                "/vehicle/attitude" => {
                    if let Some(yaw) = f(&v, &["yaw_rad"]) {
                        fl.yaws.push((t, yaw));
                    }
                }
                "/mocap/pose" => {
                    let p = |k: &str| f(&v, &["pose", "position", k]);
                    let q = |k: &str| f(&v, &["pose", "orientation", k]);
                    if let (Some(x), Some(y), Some(z)) = (p("x"), p("y"), p("z")) {
                        fl.positions.push((t, [x, y, z]));
                    }
                    if let (Some(a), Some(b), Some(c), Some(d)) = (q("x"), q("y"), q("z"), q("w")) {
                        fl.yaws.push((t, yaw_of([a, b, c, d])));
                    }
                }
                _ => {}
            }
        }
        Ok(fl)
    }

    /// Reads a flight from an MCAP file on disk.
    pub fn read(path: &Path, source: Source) -> Result<Self, AnalyzeError> {
        let bytes = std::fs::read(path).map_err(|e| AnalyzeError::Read {
            path: path.display().to_string(),
            source: e,
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Self::from_mcap(&name, &bytes, source)
    }

    /// The Lissajous start (log time, s) and the kept window (absolute log times, s): from the
    /// first hold-before setpoint to the last hold-after one.
    pub fn window(&self) -> Result<(f64, f64, f64), AnalyzeError> {
        let start = self
            .setpoints
            .iter()
            .find(|s| s.phase == "lissajous")
            .map(|s| s.t_s)
            .ok_or_else(|| AnalyzeError::NoLissajous {
                name: self.name.clone(),
            })?;
        let first = |ph: &str| self.setpoints.iter().find(|s| s.phase == ph).map(|s| s.t_s);
        let last = |ph: &str| {
            self.setpoints
                .iter()
                .rev()
                .find(|s| s.phase == ph)
                .map(|s| s.t_s)
        };
        let from = first("hold_before").unwrap_or(start);
        let to = last("hold_after")
            .or_else(|| last("lissajous"))
            .unwrap_or(start);
        Ok((start, from, to))
    }

    /// The setpoint at log time `t` (linear between the streamed points; yaw on the circle).
    pub fn setpoint_at(&self, t: f64) -> Option<([f64; 3], f64)> {
        let sp = &self.setpoints;
        let i = sp.partition_point(|s| s.t_s <= t);
        if i == 0 {
            return None;
        }
        let a = sp.get(i - 1)?;
        let Some(b) = sp.get(i) else {
            return (a.t_s == t).then_some((a.position_ned_m, a.yaw_rad));
        };
        let dt = b.t_s - a.t_s;
        let u = if dt > 0.0 { (t - a.t_s) / dt } else { 0.0 };
        let mut p = [0.0; 3];
        for (k, pk) in p.iter_mut().enumerate() {
            *pk = a.position_ned_m[k] + u * (b.position_ned_m[k] - a.position_ned_m[k]);
        }
        Some((p, wrap_pi(a.yaw_rad + u * wrap_pi(b.yaw_rad - a.yaw_rad))))
    }

    /// This flight's RMSE over the loop.
    pub fn rmse(&self) -> Result<FlightResult, AnalyzeError> {
        self.rmse_over(Window::Loop)
    }

    /// This flight's RMSE over `window`.
    pub fn rmse_over(&self, window: Window) -> Result<FlightResult, AnalyzeError> {
        let (start, mut from, mut to) = self.window()?;
        if window == Window::Loop {
            from = start;
            to = self
                .setpoints
                .iter()
                .rev()
                .find(|s| s.phase == "lissajous")
                .map_or(start, |s| s.t_s);
        }
        let inside = |t: f64| t >= from && t <= to;
        let mut sq = [0.0f64; 3];
        let mut n = 0usize;
        for &(t, p) in self.positions.iter().filter(|(t, _)| inside(*t)) {
            if let Some((s, _)) = self.setpoint_at(t) {
                for k in 0..3 {
                    sq[k] += (p[k] - s[k]).powi(2);
                }
                n += 1;
            }
        }
        let mut sy = 0.0;
        let mut ny = 0usize;
        for &(t, y) in self.yaws.iter().filter(|(t, _)| inside(*t)) {
            if let Some((_, s)) = self.setpoint_at(t) {
                sy += wrap_pi(y - s).powi(2);
                ny += 1;
            }
        }
        if n == 0 {
            return Err(AnalyzeError::NoSamples {
                name: self.name.clone(),
                what: "positions",
            });
        }
        if ny == 0 {
            return Err(AnalyzeError::NoSamples {
                name: self.name.clone(),
                what: "headings",
            });
        }
        let r = |s: f64, n: usize| (s / n as f64).sqrt();
        Ok(FlightResult {
            name: self.name.clone(),
            position_samples: n,
            yaw_samples: ny,
            window_s: [from - start, to - start],
            rmse_x_m: r(sq[0], n),
            rmse_y_m: r(sq[1], n),
            rmse_z_m: r(sq[2], n),
            rmse_yaw_rad: r(sy, ny),
        })
    }
}

fn stat(v: impl Iterator<Item = f64> + Clone) -> Stat {
    let n = v.clone().count();
    if n == 0 {
        return Stat {
            mean: f64::NAN,
            std: f64::NAN,
        };
    }
    let mean = v.clone().sum::<f64>() / n as f64;
    let std = if n > 1 {
        (v.map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    Stat { mean, std }
}

/// Analyses several flights.
pub fn analyze(flights: &[Flight], source: Source, window: Window) -> Result<Report, AnalyzeError> {
    if flights.is_empty() {
        return Err(AnalyzeError::NoFlights);
    }
    let results = flights
        .iter()
        .map(|f| f.rmse_over(window))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Report {
        source: match source {
            Source::Vehicle => "vehicle",
            Source::Mocap => "mocap",
        },
        window: match window {
            Window::Loop => "loop",
            Window::WithHolds => "with_holds",
        },
        x_m: stat(results.iter().map(|r| r.rmse_x_m)),
        y_m: stat(results.iter().map(|r| r.rmse_y_m)),
        z_m: stat(results.iter().map(|r| r.rmse_z_m)),
        yaw_rad: stat(results.iter().map(|r| r.rmse_yaw_rad)),
        flights: results,
    })
}

/// The paper's real-flight averages (§IV.C.3, Fig. 12), cm: X, Y, Z.
pub const PAPER_RMSE_CM: [f64; 3] = [4.3, 4.5, 1.6];

impl Report {
    /// The table printed by `parcelgcs analyze` and `parcelgcs demo` (Markdown).
    pub fn table(&self) -> String {
        let mut s = String::from(
            "| flight | samples | X cm | Y cm | Z cm | yaw deg |\n|---|---|---|---|---|---|\n",
        );
        for r in &self.flights {
            s.push_str(&format!(
                "| {} | {} | {:.2} | {:.2} | {:.2} | {:.2} |\n",
                r.name,
                r.position_samples,
                r.rmse_x_m * 100.0,
                r.rmse_y_m * 100.0,
                r.rmse_z_m * 100.0,
                r.rmse_yaw_rad.to_degrees()
            ));
        }
        s.push_str(&format!(
            "| mean ± std | | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.2} ± {:.2} |\n",
            self.x_m.mean * 100.0,
            self.x_m.std * 100.0,
            self.y_m.mean * 100.0,
            self.y_m.std * 100.0,
            self.z_m.mean * 100.0,
            self.z_m.std * 100.0,
            self.yaw_rad.mean.to_degrees(),
            self.yaw_rad.std.to_degrees()
        ));
        s.push_str(&format!(
            "| paper (real flights) | | {:.1} | {:.1} | {:.1} | (figure only) |\n",
            PAPER_RMSE_CM[0], PAPER_RMSE_CM[1], PAPER_RMSE_CM[2]
        ));
        s
    }
}

#[cfg(test)]
mod tests;
