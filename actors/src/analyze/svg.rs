//! The analysis plots as hand-written SVG: Fig. 11 (X, Y, Z vs time; flights grey, setpoint
//! blue), Fig. 12 (mean RMSE with ±std whiskers; position on the left axis in cm, yaw on the
//! right in degrees), Fig. 13 (3D paths in an isometric view; flights grey, setpoint blue) and
//! Fig. 14 (the outdoor flights over the mission's path, the same view).
//!
//! Hand-written so the analysis needs no plotting or font dependency; the files open in any
//! browser. Known limits: no tick labels beyond the axis ends, one fixed size.

use std::fmt::Write as _;

use super::outdoor::OutdoorFlight;
use super::{Flight, Report};

const W: f64 = 900.0;
const GREY: &str = "#9a9a9a";
const BLUE: &str = "#1f5fd0";

/// A data range with a margin, never empty.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

fn polyline(out: &mut String, pts: &[(f64, f64)], color: &str, width: f64) {
    if pts.is_empty() {
        return;
    }
    let _ = write!(
        out,
        r#"<polyline fill="none" stroke="{color}" stroke-width="{width}" points=""#
    );
    for (x, y) in pts {
        let _ = write!(out, "{x:.1},{y:.1} ");
    }
    out.push_str("\"/>\n");
}

fn text(out: &mut String, x: f64, y: f64, s: &str, anchor: &str) {
    let _ = writeln!(
        out,
        r#"<text x="{x:.1}" y="{y:.1}" font-family="sans-serif" font-size="12" text-anchor="{anchor}">{s}</text>"#
    );
}

/// Per flight: (time relative to the Lissajous start, position) inside the analysis window.
/// Time-stamped positions.
type Track = Vec<(f64, [f64; 3])>;

fn windowed(fl: &Flight) -> Option<(Track, Track)> {
    let (start, from, to) = fl.window().ok()?;
    let pos = fl
        .positions
        .iter()
        .filter(|(t, _)| *t >= from && *t <= to)
        .map(|(t, p)| (t - start, *p))
        .collect();
    let sp = fl
        .setpoints
        .iter()
        .filter(|s| s.t_s >= from && s.t_s <= to)
        .map(|s| (s.t_s - start, s.position_ned_m))
        .collect();
    Some((pos, sp))
}

/// Fig. 11: X, Y, Z vs time (Z as height up, as the paper plots it).
pub fn fig11(flights: &[Flight], title: &str) -> String {
    let panels = ["X (m)", "Y (m)", "Z up (m)"];
    let ph = 220.0;
    let h = ph * 3.0 + 60.0;
    let mut out = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{h}" viewBox="0 0 {W} {h}">"#
    );
    out.push_str("\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n");
    text(&mut out, W / 2.0, 20.0, title, "middle");
    let data: Vec<_> = flights.iter().filter_map(windowed).collect();
    let value = |p: &[f64; 3], k: usize| if k == 2 { -p[2] } else { p[k] };
    let (t0, t1) = range(
        data.iter()
            .flat_map(|(p, s)| p.iter().chain(s.iter()).map(|x| x.0)),
    );
    for (k, name) in panels.iter().enumerate() {
        let top = 40.0 + ph * k as f64;
        let (lo, hi) = range(
            data.iter()
                .flat_map(|(p, s)| p.iter().chain(s.iter()).map(move |x| value(&x.1, k))),
        );
        let (x0, x1, y0, y1) = (70.0, W - 20.0, top + ph - 30.0, top + 10.0);
        let sx = |t: f64| x0 + (t - t0) / (t1 - t0) * (x1 - x0);
        let sy = |v: f64| y0 + (v - lo) / (hi - lo) * (y1 - y0);
        let _ = writeln!(
            out,
            r#"<rect x="{x0}" y="{y1}" width="{:.1}" height="{:.1}" fill="none" stroke="black"/>"#,
            x1 - x0,
            y0 - y1
        );
        text(&mut out, 10.0, (y0 + y1) / 2.0, name, "start");
        text(&mut out, x0 - 4.0, y1 + 10.0, &format!("{hi:.2}"), "end");
        text(&mut out, x0 - 4.0, y0, &format!("{lo:.2}"), "end");
        text(&mut out, x0, y0 + 16.0, &format!("{t0:.0} s"), "start");
        text(&mut out, x1, y0 + 16.0, &format!("{t1:.0} s"), "end");
        for (p, _) in &data {
            let pts: Vec<_> = p.iter().map(|(t, q)| (sx(*t), sy(value(q, k)))).collect();
            polyline(&mut out, &pts, GREY, 1.0);
        }
        if let Some((_, s)) = data.first() {
            let pts: Vec<_> = s.iter().map(|(t, q)| (sx(*t), sy(value(q, k)))).collect();
            polyline(&mut out, &pts, BLUE, 1.5);
        }
    }
    out.push_str("</svg>\n");
    out
}

/// Fig. 12: mean RMSE bars with ±std whiskers.
pub fn fig12(report: &Report, title: &str) -> String {
    let h = 420.0;
    let mut out = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{h}" viewBox="0 0 {W} {h}">"#
    );
    out.push_str("\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n");
    text(&mut out, W / 2.0, 20.0, title, "middle");
    let cm = [report.x_m, report.y_m, report.z_m].map(|s| (s.mean * 100.0, s.std * 100.0));
    let deg = (
        report.yaw_rad.mean.to_degrees(),
        report.yaw_rad.std.to_degrees(),
    );
    let top_cm = cm.iter().map(|(m, s)| m + s).fold(1.0, f64::max) * 1.15;
    let top_deg = (deg.0 + deg.1).max(1.0) * 1.15;
    let (x0, x1, y0, y1) = (80.0, W - 80.0, h - 50.0, 50.0);
    let _ = writeln!(
        out,
        r#"<rect x="{x0}" y="{y1}" width="{:.1}" height="{:.1}" fill="none" stroke="black"/>"#,
        x1 - x0,
        y0 - y1
    );
    text(
        &mut out,
        x0 - 6.0,
        y1 + 10.0,
        &format!("{top_cm:.1} cm"),
        "end",
    );
    text(
        &mut out,
        x1 + 6.0,
        y1 + 10.0,
        &format!("{top_deg:.1}°"),
        "start",
    );
    let bars = [
        ("X", cm[0], top_cm, BLUE),
        ("Y", cm[1], top_cm, BLUE),
        ("Z", cm[2], top_cm, BLUE),
        ("yaw", deg, top_deg, "#d07a1f"),
    ];
    let slot = (x1 - x0) / bars.len() as f64;
    for (i, (name, (mean, std), top, color)) in bars.iter().enumerate() {
        let cx = x0 + slot * (i as f64 + 0.5);
        let sy = |v: f64| y0 - v / top * (y0 - y1);
        let bw = slot * 0.4;
        let _ = writeln!(
            out,
            r#"<rect x="{:.1}" y="{:.1}" width="{bw:.1}" height="{:.1}" fill="{color}"/>"#,
            cx - bw / 2.0,
            sy(*mean),
            (y0 - sy(*mean)).max(0.0)
        );
        let (a, b) = (sy(mean + std), sy((mean - std).max(0.0)));
        let _ = writeln!(
            out,
            r#"<path d="M{cx:.1},{a:.1} V{b:.1} M{:.1},{a:.1} H{:.1} M{:.1},{b:.1} H{:.1}" stroke="black"/>"#,
            cx - 8.0,
            cx + 8.0,
            cx - 8.0,
            cx + 8.0
        );
        let unit = if *name == "yaw" { "°" } else { " cm" };
        text(&mut out, cx, y0 + 18.0, name, "middle");
        text(
            &mut out,
            cx,
            a - 6.0,
            &format!("{mean:.2} ± {std:.2}{unit}"),
            "middle",
        );
    }
    out.push_str("</svg>\n");
    out
}

/// Fig. 13: 3D paths, isometric (North right-down, East left-down, up is up).
pub fn fig13(flights: &[Flight], title: &str) -> String {
    let data: Vec<_> = flights.iter().filter_map(windowed).collect();
    let traces: Vec<Vec<[f64; 3]>> = data
        .iter()
        .map(|(p, _)| p.iter().map(|x| x.1).collect())
        .collect();
    let reference: Vec<[f64; 3]> = data
        .first()
        .map(|(_, sp)| sp.iter().map(|x| x.1).collect())
        .unwrap_or_default();
    iso_paths(&traces, &reference, title)
}

/// Fig. 14: the outdoor flights' 3D trajectories over the mission (flights grey, the mission's
/// path blue: up at home, out to the far waypoint, back, down), isometric as Fig. 13. The paper
/// draws one panel per platform; call once per platform.
pub fn fig14(flights: &[OutdoorFlight], mission_path: &[[f64; 3]], title: &str) -> String {
    let traces: Vec<Vec<[f64; 3]>> = flights
        .iter()
        .map(|f| f.track.iter().map(|x| x.1).collect())
        .collect();
    iso_paths(&traces, mission_path, title)
}

/// NED paths in an isometric view: each trace grey, the reference blue.
fn iso_paths(traces: &[Vec<[f64; 3]>], reference: &[[f64; 3]], title: &str) -> String {
    let h = 640.0;
    let mut out = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{h}" viewBox="0 0 {W} {h}">"#
    );
    out.push_str("\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n");
    text(&mut out, W / 2.0, 20.0, title, "middle");
    let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let iso = |p: &[f64; 3]| ((p[0] - p[1]) * c, (p[0] + p[1]) * s + p[2]);
    let all: Vec<(f64, f64)> = traces
        .iter()
        .flatten()
        .chain(reference.iter())
        .map(iso)
        .collect();
    let (ulo, uhi) = range(all.iter().map(|a| a.0));
    let (vlo, vhi) = range(all.iter().map(|a| a.1));
    let scale = ((W - 80.0) / (uhi - ulo)).min((h - 80.0) / (vhi - vlo));
    let map = |p: &[f64; 3]| {
        let (u, v) = iso(p);
        (40.0 + (u - ulo) * scale, 50.0 + (v - vlo) * scale)
    };
    for t in traces {
        let pts: Vec<_> = t.iter().map(map).collect();
        polyline(&mut out, &pts, GREY, 1.0);
    }
    let pts: Vec<_> = reference.iter().map(map).collect();
    polyline(&mut out, &pts, BLUE, 2.0);
    out.push_str("</svg>\n");
    out
}
