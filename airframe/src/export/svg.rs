//! The SVG top view of the layout, like the paper's Fig. 10: the parcel, the central module, each
//! propeller disc coloured by spin (green clockwise, cyan counter-clockwise, as in the paper) with
//! a spin arrow and its motor number, the free spaces between discs dimensioned along each edge,
//! and the flight direction. Seen from above with the front at the top of the page: body x points
//! up the page and body y to the right, so the page's clockwise is the drone's clockwise.

use std::fmt::Write as _;

use crate::generator::Plan;
use crate::vehicle::Spin;

const CW_COLOUR: &str = "#2ca02c";
const CCW_COLOUR: &str = "#17becf";
/// Page pixels per metre are chosen so the drone spans this many pixels.
const DRAWING_PX: f64 = 600.0;
const MARGIN_PX: f64 = 70.0;

/// `top_view.svg`.
pub fn top_view(plan: &Plan) -> String {
    let p = &plan.parcel;
    let m = &plan.catalog.propulsion;
    let c = &plan.catalog.central;
    let reach = m.hub_offset_m + m.prop_diameter_m / 2.0;
    let span_x = p.length_m + 2.0 * reach;
    let span_y = p.width_m + 2.0 * reach;
    let s = DRAWING_PX / span_x.max(span_y);
    let width = span_y * s + 2.0 * MARGIN_PX;
    let height = span_x * s + 2.0 * MARGIN_PX;
    let (cx, cy) = (width / 2.0, height / 2.0);
    // Body (x, y) to page (u, v).
    let page = |x: f64, y: f64| (cx + y * s, cy - x * s);

    let mut out = String::new();
    let _ = writeln!(
        out,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width:.0}\" height=\"{height:.0}\" viewBox=\"0 0 {width:.1} {height:.1}\" font-family=\"sans-serif\" font-size=\"12\">"
    );
    let _ = writeln!(
        out,
        "  <title>Parcel drone, {} modules, top view (front up)</title>\n  <defs>\n    <marker id=\"arrow\" viewBox=\"0 0 10 10\" refX=\"5\" refY=\"5\" markerWidth=\"6\" markerHeight=\"6\" orient=\"auto-start-reverse\">\n      <path d=\"M 0 0 L 10 5 L 0 10 z\" fill=\"#333\"/>\n    </marker>\n  </defs>",
        plan.modules()
    );
    let (u0, v0) = page(p.length_m / 2.0, -p.width_m / 2.0);
    let _ = writeln!(
        out,
        "  <rect x=\"{u0:.1}\" y=\"{v0:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#e8d8b0\" stroke=\"#8a6d3b\" stroke-width=\"2\"/>",
        p.width_m * s,
        p.length_m * s
    );
    let (u1, v1) = page(c.length_m / 2.0, -c.width_m / 2.0);
    let _ = writeln!(
        out,
        "  <rect x=\"{u1:.1}\" y=\"{v1:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#444\"/>\n  <text x=\"{cx:.1}\" y=\"{:.1}\" fill=\"#fff\" text-anchor=\"middle\">IMU</text>",
        c.width_m * s,
        c.length_m * s,
        cy + 4.0
    );
    // Flight direction.
    let (_, va) = page(p.length_m / 2.0 + reach, 0.0);
    let _ = writeln!(
        out,
        "  <line x1=\"{cx:.1}\" y1=\"{:.1}\" x2=\"{cx:.1}\" y2=\"{:.1}\" stroke=\"#333\" stroke-width=\"2\" marker-end=\"url(#arrow)\"/>\n  <text x=\"{cx:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-weight=\"bold\">FRONT (x)</text>",
        cy - c.length_m * s / 2.0 - 8.0,
        v0 + 0.25 * (cy - v0),
        (va - 30.0).max(14.0),
    );
    let r = m.prop_diameter_m / 2.0 * s;
    for md in &plan.layout.modules {
        let (u, v) = page(md.hub_m.x, md.hub_m.y);
        let (colour, sweep, turn) = match md.spin {
            Spin::Cw => (CW_COLOUR, 1, 1.0),
            Spin::Ccw => (CCW_COLOUR, 0, -1.0),
        };
        let ra = 0.6 * r;
        let a0: f64 = -std::f64::consts::FRAC_PI_2;
        let a1 = a0 + turn * 1.5 * std::f64::consts::PI;
        let _ = writeln!(
            out,
            "  <circle cx=\"{u:.1}\" cy=\"{v:.1}\" r=\"{r:.1}\" fill=\"{colour}\" fill-opacity=\"0.35\" stroke=\"{colour}\" stroke-width=\"2\"/>\n  <path d=\"M {:.1} {:.1} A {ra:.1} {ra:.1} 0 1 {sweep} {:.1} {:.1}\" fill=\"none\" stroke=\"#333\" stroke-width=\"1.5\" marker-end=\"url(#arrow)\"/>\n  <text x=\"{u:.1}\" y=\"{:.1}\" text-anchor=\"middle\" font-weight=\"bold\">{}</text>",
            u + ra * a0.cos(),
            v + ra * a0.sin(),
            u + ra * a1.cos(),
            v + ra * a1.sin(),
            v + 4.0,
            md.motor
        );
    }
    // Free spaces along each edge, on the line through the hubs.
    for g in &plan.layout.gaps {
        if g.modules == 0 {
            continue;
        }
        let mut hubs: Vec<(f64, f64)> = plan
            .layout
            .modules
            .iter()
            .filter(|md| md.edge == g.edge)
            .map(|md| (md.hub_m.x, md.hub_m.y))
            .collect();
        let along_x = matches!(
            g.edge,
            crate::layout::Edge::Left | crate::layout::Edge::Right
        );
        hubs.sort_by(|a, b| {
            let (ka, kb) = if along_x { (a.0, b.0) } else { (a.1, b.1) };
            ka.total_cmp(&kb)
        });
        let half = m.edge_length_m / 2.0;
        let (lo, hi) = if along_x {
            (-p.length_m / 2.0, p.length_m / 2.0)
        } else {
            (-p.width_m / 2.0, p.width_m / 2.0)
        };
        let fixed = if along_x {
            hubs.first().map_or(0.0, |h| h.1)
        } else {
            hubs.first().map_or(0.0, |h| h.0)
        };
        // The free intervals between the occupied ones, corner to corner.
        let mut free = Vec::with_capacity(hubs.len() + 1);
        let mut start = lo;
        for h in &hubs {
            let k = if along_x { h.0 } else { h.1 };
            free.push((start, k - half));
            start = k + half;
        }
        free.push((start, hi));
        for (a, b) in free {
            if b - a <= 1e-9 {
                continue;
            }
            let (pa, pb) = if along_x {
                (page(a, fixed), page(b, fixed))
            } else {
                (page(fixed, a), page(fixed, b))
            };
            let (mu, mv) = ((pa.0 + pb.0) / 2.0, (pa.1 + pb.1) / 2.0);
            let _ = writeln!(
                out,
                "  <line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#c00\" stroke-width=\"1\" marker-start=\"url(#arrow)\" marker-end=\"url(#arrow)\"/>\n  <text x=\"{mu:.1}\" y=\"{:.1}\" fill=\"#c00\" text-anchor=\"middle\" font-size=\"10\">{:.1} cm</text>",
                pa.0,
                pa.1,
                pb.0,
                pb.1,
                mv - 3.0,
                (b - a) * 100.0
            );
        }
    }
    let _ = writeln!(
        out,
        "  <text x=\"10\" y=\"{:.1}\">{} modules, e_H {:.0} %, s_L {:.2} m; green CW, cyan CCW (seen from above)</text>\n</svg>",
        height - 12.0,
        plan.modules(),
        plan.e_h * 100.0,
        plan.s_l_m
    );
    out
}
