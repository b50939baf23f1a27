//! The human- and machine-readable outputs: the layout CSV (the paper's input to the firmware
//! step, motor positions w.r.t. the IMU), the bench assembly instructions (paper step 6), the
//! `plan.json` with every number, and the summary the CLI prints.

use std::fmt::Write as _;

use serde::Serialize;

use crate::generator::{Candidate, Plan, RatioMode};
use crate::layout::{Edge, Split};
use crate::vehicle::Spin;

fn spin_name(s: Spin) -> &'static str {
    match s {
        Spin::Cw => "CW",
        Spin::Ccw => "CCW",
    }
}

/// `layout.csv`: one motor per line, positions w.r.t. the IMU, body FRD, metres.
pub fn layout_csv(plan: &Plan) -> String {
    let mut out = String::from("motor,x_m,y_m,z_m,direction,edge\n");
    for m in &plan.layout.modules {
        let _ = writeln!(
            out,
            "{},{:.6},{:.6},{:.6},{},{}",
            m.motor,
            m.hub_m.x,
            m.hub_m.y,
            m.hub_m.z,
            spin_name(m.spin),
            m.edge.name()
        );
    }
    out
}

/// `assembly.txt`: what a person does on the bench.
pub fn assembly(plan: &Plan) -> String {
    let p = &plan.parcel;
    let c = &plan.catalog.central;
    let s = plan.layout.split;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "PARCEL DRONE ASSEMBLY - {} propulsion modules\n\nParcel: {:.3} m long x {:.3} m wide x {:.3} m high, {:.3} kg.",
        plan.modules(),
        p.length_m,
        p.width_m,
        p.height_m,
        p.mass_kg
    );
    let front_note = if p.turned {
        " (the parcel was entered wider than long: the side you called the width is the length here)"
    } else {
        ""
    };
    let _ = writeln!(
        out,
        "\n1. Orientation. Lay the parcel flat. Mark one of its two {:.3} m edges FRONT: the drone flies\n   towards it{front_note}. Seen from above with FRONT ahead, the corners are front-left,\n   front-right, rear-left and rear-right; the long edges are LEFT and RIGHT.",
        p.width_m
    );
    if p.cog_offset_m.norm() > 0.0 {
        let o = p.cog_offset_m;
        let _ = writeln!(
            out,
            "   The parcel's centre of gravity is {:.3} m forward, {:.3} m right and {:.3} m down of its\n   centre: keep the FRONT mark where the planner put it.",
            o.x, o.y, o.z
        );
    }
    let _ = writeln!(
        out,
        "\n2. Central module. Place it on the top face, its centre over the parcel's centre (the\n   crossing of the diagonals), its arrow towards FRONT. Strap it with its {} belts.",
        c.belts
    );
    let belts = s.per_long_side + s.per_short_side;
    let _ = writeln!(
        out,
        "\n3. Belts. {belts} module belts, one per pair of opposite modules; where a belt crosses the\n   central module, run it under the module's clips:"
    );
    for k in 0..s.per_long_side {
        let d = p.length_m * (k as f64 + 0.5) / s.per_long_side as f64;
        let _ = writeln!(
            out,
            "   belt {}: around the parcel's girth (over the top, down the left and right edges, under\n           the bottom), {:.3} m from the FRONT edge.",
            k + 1,
            d
        );
    }
    for k in 0..s.per_short_side {
        let d = p.width_m * (k as f64 + 0.5) / s.per_short_side as f64;
        let _ = writeln!(
            out,
            "   belt {}: lengthwise around the parcel (over the top, down the FRONT and rear edges,\n           under the bottom), {:.3} m from the LEFT edge.",
            s.per_long_side + k + 1,
            d
        );
    }
    let _ = writeln!(
        out,
        "\n4. Modules. Clip each module to its belt at the top edge, propeller outwards, at the distance\n   given (measured along the edge from the named corner to the module's centre line). Fit the\n   propeller for the spin given (CW = clockwise seen from above), and connect the modules in\n   motor order on the CAN daisy chain."
    );
    for m in &plan.layout.modules {
        let _ = writeln!(
            out,
            "   motor {:>2}: {:<5} edge, {:.3} m from the {} corner, {:<3} ({}), belt {}",
            m.motor,
            m.edge.name(),
            m.distance_from_corner_m,
            m.corner.name(),
            spin_name(m.spin),
            match m.spin {
                Spin::Cw => "clockwise",
                Spin::Ccw => "counter-clockwise",
            },
            m.belt
        );
    }
    let _ = writeln!(
        out,
        "\n5. Check. Every propeller turns freely, no disc overhangs the parcel, the smallest free space\n   between discs is {:.3} m, and the drone hangs level when lifted by the central module.\n   Expected take-off mass {:.3} kg, hover effort {:.0} %.",
        plan.layout.min_gap_m,
        plan.mass.mass_kg,
        plan.e_h * 100.0
    );
    out
}

#[derive(Debug, Serialize)]
struct MotorReport {
    motor: usize,
    edge: Edge,
    corner: crate::layout::Corner,
    distance_from_corner_m: f64,
    position_from_imu_m: [f64; 3],
    position_from_cog_m: [f64; 3],
    spin: Spin,
    belt: usize,
    hover_thrust_n: f64,
    hover_throttle: f64,
}

#[derive(Debug, Serialize)]
struct PlanReport<'a> {
    modules: usize,
    split: Split,
    ratio_mode: RatioMode,
    weight_effort: f64,
    weight_space_per_m: f64,
    effort_threshold: f64,
    rotor_limit: usize,
    parcel_length_m: f64,
    parcel_width_m: f64,
    parcel_height_m: f64,
    parcel_mass_kg: f64,
    parcel_turned: bool,
    parcel_cog_offset_m: [f64; 3],
    parcel_inertia_diag_kg_m2: [f64; 3],
    e_h: f64,
    peak_motor_effort: f64,
    s_l_m: f64,
    score: f64,
    ratio: f64,
    ratio_target: f64,
    r_size: f64,
    r_inertia: f64,
    mass_kg: f64,
    cog_from_imu_m: [f64; 3],
    /// Rows of the inertia tensor about the CoG, body FRD.
    inertia_kg_m2: [[f64; 3]; 3],
    thrust_to_weight: f64,
    thrust_margin: f64,
    total_max_thrust_n: f64,
    min_free_space_m: f64,
    motors: Vec<MotorReport>,
    candidates: &'a [Candidate],
}

/// `plan.json`.
pub fn plan_json(plan: &Plan) -> Result<String, serde_json::Error> {
    let v3 = |v: &nalgebra::Vector3<f64>| [v.x, v.y, v.z];
    let i = &plan.mass.inertia_kg_m2;
    let pi = &plan.parcel.inertia_kg_m2;
    let cog = plan.mass.cog_m;
    let report = PlanReport {
        modules: plan.modules(),
        split: plan.layout.split,
        ratio_mode: plan.settings.ratio,
        weight_effort: plan.settings.weight_effort,
        weight_space_per_m: plan.settings.weight_space_per_m,
        effort_threshold: plan.settings.effort_threshold,
        rotor_limit: plan.settings.rotor_limit,
        parcel_length_m: plan.parcel.length_m,
        parcel_width_m: plan.parcel.width_m,
        parcel_height_m: plan.parcel.height_m,
        parcel_mass_kg: plan.parcel.mass_kg,
        parcel_turned: plan.parcel.turned,
        parcel_cog_offset_m: v3(&plan.parcel.cog_offset_m),
        parcel_inertia_diag_kg_m2: [pi[(0, 0)], pi[(1, 1)], pi[(2, 2)]],
        e_h: plan.e_h,
        peak_motor_effort: plan.peak_effort(),
        s_l_m: plan.s_l_m,
        score: plan.score,
        ratio: plan.ratio,
        ratio_target: plan.ratio_target,
        r_size: plan.r_size,
        r_inertia: plan.r_inertia,
        mass_kg: plan.mass.mass_kg,
        cog_from_imu_m: v3(&cog),
        inertia_kg_m2: [
            [i[(0, 0)], i[(0, 1)], i[(0, 2)]],
            [i[(1, 0)], i[(1, 1)], i[(1, 2)]],
            [i[(2, 0)], i[(2, 1)], i[(2, 2)]],
        ],
        thrust_to_weight: plan.thrust_to_weight,
        thrust_margin: plan.thrust_margin,
        total_max_thrust_n: plan.modules() as f64 * plan.catalog.propulsion.max_thrust_n,
        min_free_space_m: plan.layout.min_gap_m,
        motors: plan
            .layout
            .modules
            .iter()
            .zip(plan.hover_thrust_n.iter().zip(&plan.hover_throttle))
            .map(|(m, (t, u))| MotorReport {
                motor: m.motor,
                edge: m.edge,
                corner: m.corner,
                distance_from_corner_m: m.distance_from_corner_m,
                position_from_imu_m: v3(&m.hub_m),
                position_from_cog_m: v3(&(m.hub_m - cog)),
                spin: m.spin,
                belt: m.belt,
                hover_thrust_n: *t,
                hover_throttle: *u,
            })
            .collect(),
        candidates: &plan.candidates,
    };
    serde_json::to_string_pretty(&report)
}

/// The summary the CLI prints.
pub fn summary(plan: &Plan) -> String {
    let p = &plan.parcel;
    let s = plan.layout.split;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "parcel {:.3} x {:.3} x {:.3} m, {:.3} kg{}",
        p.length_m,
        p.width_m,
        p.height_m,
        p.mass_kg,
        if p.turned {
            " (turned 90°: x along the longer side)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        out,
        "plan: {} modules ({} per long side, {} per short side), take-off mass {:.3} kg",
        plan.modules(),
        s.per_long_side,
        s.per_short_side,
        plan.mass.mass_kg
    );
    let _ = writeln!(
        out,
        "  e_H {:.1} % (peak motor {:.1} %), thrust/weight {:.2}, margin {:.1} %, s_L {:.3} m, score {:.4}",
        plan.e_h * 100.0,
        plan.peak_effort() * 100.0,
        plan.thrust_to_weight,
        plan.thrust_margin * 100.0,
        plan.s_l_m,
        plan.score
    );
    let _ = writeln!(
        out,
        "  ratio r {:.4} matched to {} {:.4} (r_size {:.4}, r_inertia {:.4})",
        plan.ratio,
        match plan.settings.ratio {
            RatioMode::Size => "r_size",
            RatioMode::Inertia => "r_inertia",
        },
        plan.ratio_target,
        plan.r_size,
        plan.r_inertia
    );
    let c = plan.mass.cog_m;
    let i = &plan.mass.inertia_kg_m2;
    let _ = writeln!(
        out,
        "  CoG from IMU ({:.4}, {:.4}, {:.4}) m, inertia diag ({:.5}, {:.5}, {:.5}) kg m^2",
        c.x,
        c.y,
        c.z,
        i[(0, 0)],
        i[(1, 1)],
        i[(2, 2)]
    );
    let _ = writeln!(
        out,
        "  hover per motor {:.2} N at throttle {:.3}",
        plan.hover_thrust_n.first().copied().unwrap_or(0.0),
        plan.hover_throttle.first().copied().unwrap_or(0.0)
    );
    let _ = writeln!(out, "candidates:");
    for c in &plan.candidates {
        let _ = writeln!(
            out,
            "  {:>3} modules: e_H {:>5.1} %, s_L {:>6.3} m, {}{}",
            c.modules,
            c.e_h * 100.0,
            c.s_l_m,
            match (c.fits, c.within_effort, c.exceeds_rotor_limit) {
                (false, _, _) => "does not fit".to_string(),
                (true, false, _) => "effort over threshold".to_string(),
                (true, true, true) => format!(
                    "above the rotor limit, score {:.4}",
                    c.score.unwrap_or(f64::NAN)
                ),
                (true, true, false) => format!("viable, score {:.4}", c.score.unwrap_or(f64::NAN)),
            },
            if c.modules == plan.modules() {
                "  <- chosen"
            } else {
                ""
            }
        );
    }
    out
}
