//! The morphology generator, paper §III.B steps 1–4 (step 6, the instructions, is
//! [`crate::export::assembly`]; step 5, the gains, is the gains database's).
//!
//! - Step 1: every module count N = 2·pairs from 4 (two pairs: the fewest that control roll,
//!   pitch and yaw) up to what fits or the CAN bus's 128 modules (paper §II). A count is viable
//!   when some split of it fits (`layout.rs`), its hover effort is within the threshold, and it
//!   does not exceed the autopilot's rotor limit. The paper writes the effort criterion as
//!   "e_H > e_Hth" but explains it as "at least 40 % of the thrust left": the criterion used is
//!   e_H ≤ e_Hth. With a centre-of-gravity offset the hover thrusts differ, and the criterion is
//!   applied to the most loaded motor (which equals e_H when the CoG is centred).
//! - Step 2: s = w_e·e_H + w_s·s_L, e_H as a fraction and s_L in metres, and the highest s wins
//!   as the paper says. The sign is the user's: the defaults are w_e = −1 (effort is a cost: less
//!   effort, more control authority) and w_s = +1 per metre (free edge is a benefit). With them,
//!   dropping a pair frees about half a metre of edge, which outweighs the few per cent of effort
//!   it costs, so the defaults choose the fewest modules that keep the 40 % margin; raise |w_e|
//!   (say to 10) to buy margin with modules. Ties go to fewer modules. With w_e ≤ 0 a heavier
//!   parcel never gets fewer modules (tested).
//! - Step 3: among the splits of N that fit, the one whose moment ratio
//!   r = Σ|y_i| / (Σ|y_i| + Σ|x_i|) (roll over roll-plus-pitch lever arms of equal-thrust rotors
//!   about the CoG) is closest to r_size = p_W/(p_W + p_L) or to r_inertia = I_xx/(I_xx + I_yy).
//!   For r_inertia the paper says the software "computes the inertia of the whole drone", so
//!   I_xx, I_yy are the whole drone's for that split (parcel, central module and modules):
//!   matching r to it equalises the angular acceleration available in roll and in pitch. Ties go
//!   to the larger smallest free space, then to more modules on the long sides.
//! - Step 4: `layout.rs` places them (alternating spins); here the hover allocation is the
//!   minimum-norm thrust vector giving zero roll, pitch and yaw torque about the CoG and the
//!   weight in total (the pseudo-inverse, as PX4's allocator does): equal thrusts when the CoG is
//!   centred, the feasible unequal ones when it is not.

use nalgebra::{Matrix4, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::catalog::Catalog;
use crate::layout::{self, Layout, MassProperties, Split};
use crate::parcel::{BodyParcel, Parcel, ParcelError};
use crate::vehicle::{AssembledDrone, RotorSpec};

/// Standard gravity, m/s² (ISO 80000-3).
pub const GRAVITY_M_S2: f64 = 9.80665;
/// Most modules the CAN bus can address (paper §II: "theoretically the CAN interface allows us
/// to connect 128 modules").
pub const MAX_MODULES: usize = 128;
/// Hover-effort threshold of the paper's experiments (§III.B step 1): 60 %.
pub const DEFAULT_EFFORT_THRESHOLD: f64 = 0.60;
/// PX4's control allocation takes 8 rotors in its default builds (12 in newer ones).
pub const DEFAULT_ROTOR_LIMIT: usize = 8;

/// Which ratio step 3 matches the layout's moment ratio to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RatioMode {
    /// r_size = p_W / (p_W + p_L): modules spread evenly by edge length.
    Size,
    /// r_inertia = I_xx / (I_xx + I_yy) of the whole drone (the paper's experiments).
    Inertia,
}

/// The user's choices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanSettings {
    /// w_e, per unit of hover effort (a fraction).
    pub weight_effort: f64,
    /// w_s, per metre of free edge.
    pub weight_space_per_m: f64,
    pub ratio: RatioMode,
    /// e_Hth as a fraction in (0, 1].
    pub effort_threshold: f64,
    /// Most rotors the autopilot's control allocation takes.
    pub rotor_limit: usize,
}

impl Default for PlanSettings {
    fn default() -> Self {
        PlanSettings {
            weight_effort: -1.0,
            weight_space_per_m: 1.0,
            ratio: RatioMode::Inertia,
            effort_threshold: DEFAULT_EFFORT_THRESHOLD,
            rotor_limit: DEFAULT_ROTOR_LIMIT,
        }
    }
}

/// Why no plan was made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Parcel(#[from] ParcelError),
    #[error("catalog: {0}")]
    Catalog(String),
    #[error("setting `{field}` is {value}, expected {expected}")]
    BadSetting {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("internal error: {0}")]
    Internal(&'static str),
    #[error(
        "no layout: 4 modules do not fit on a {length_m:.2} x {width_m:.2} m parcel (each takes {edge_length_m:.3} m of edge); use a bigger parcel or smaller modules"
    )]
    NothingFits {
        length_m: f64,
        width_m: f64,
        edge_length_m: f64,
    },
    #[error(
        "no layout: lightest viable needs e_H {effort_pct:.0} % > {threshold_pct:.0} % with {modules} modules; use stronger modules or a lighter parcel"
    )]
    TooHeavy {
        effort_pct: f64,
        threshold_pct: f64,
        modules: usize,
    },
    #[error(
        "no layout: with the centre of gravity {offset_m:?} m off centre the best hover allocation loads a motor to {effort_pct:.0} % > {threshold_pct:.0} % with {modules} modules; move the load towards the centre or use stronger modules"
    )]
    OffCentre {
        offset_m: [f64; 3],
        effort_pct: f64,
        threshold_pct: f64,
        modules: usize,
    },
    #[error(
        "no layout: the fewest viable modules are {modules} > the autopilot's rotor limit {limit} (PX4 control allocation); raise the limit if your PX4 build takes more rotors"
    )]
    AboveRotorLimit { modules: usize, limit: usize },
}

/// One module count as step 1 and 2 saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub modules: usize,
    pub mass_kg: f64,
    /// Hover effort: weight over total maximum thrust, a fraction.
    pub e_h: f64,
    /// Free edge space s_L, metres.
    pub s_l_m: f64,
    /// Some split fits.
    pub fits: bool,
    /// The most loaded motor's hover effort with the best split (None when nothing fits or e_H
    /// alone already exceeds the threshold).
    pub peak_effort: Option<f64>,
    pub within_effort: bool,
    pub exceeds_rotor_limit: bool,
    pub viable: bool,
    /// s = w_e·e_H + w_s·s_L, for every count that fits and is within effort (also those above
    /// the rotor limit, to show what a bigger autopilot would get).
    pub score: Option<f64>,
    /// The split step 3 chose for this count.
    pub split: Option<Split>,
    pub ratio: Option<f64>,
}

/// A finished plan: the chosen morphology and every number behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub parcel: BodyParcel,
    pub catalog: Catalog,
    pub settings: PlanSettings,
    pub candidates: Vec<Candidate>,
    /// Index of the chosen candidate.
    pub chosen: usize,
    pub layout: Layout,
    pub mass: MassProperties,
    pub e_h: f64,
    pub s_l_m: f64,
    pub score: f64,
    /// The layout's moment ratio r and the target it was matched to.
    pub ratio: f64,
    pub ratio_target: f64,
    pub r_size: f64,
    /// r_inertia of the chosen layout's whole drone.
    pub r_inertia: f64,
    /// Hover thrust per motor (motor order), newtons.
    pub hover_thrust_n: Vec<f64>,
    /// Hover command per motor in [0, 1] (thrust = max_thrust·u²).
    pub hover_throttle: Vec<f64>,
    /// Total maximum thrust over weight.
    pub thrust_to_weight: f64,
    /// Fraction of the total thrust left for control at hover, 1 − e_H.
    pub thrust_margin: f64,
}

impl Plan {
    /// The assembled drone the simulator and the exporters consume.
    pub fn drone(&self) -> AssembledDrone {
        let p = &self.catalog.propulsion;
        AssembledDrone {
            mass_kg: self.mass.mass_kg,
            cog_m: self.mass.cog_m,
            inertia_kg_m2: self.mass.inertia_kg_m2,
            parcel_size_m: Vector3::new(
                self.parcel.length_m,
                self.parcel.width_m,
                self.parcel.height_m,
            ),
            rotors: self
                .layout
                .modules
                .iter()
                .map(|m| RotorSpec {
                    position_m: m.hub_m,
                    axis: Vector3::new(0.0, 0.0, -1.0),
                    spin: m.spin,
                    max_thrust_n: p.max_thrust_n,
                    km_m: p.km_m,
                    time_constant_s: p.time_constant_up_s,
                    prop_diameter_m: p.prop_diameter_m,
                    module_mass_kg: p.mass_kg,
                })
                .collect(),
        }
    }

    pub fn modules(&self) -> usize {
        self.layout.modules.len()
    }

    /// The chosen candidate.
    pub fn candidate(&self) -> Option<&Candidate> {
        self.candidates.get(self.chosen)
    }

    /// The most loaded motor's hover effort, a fraction.
    pub fn peak_effort(&self) -> f64 {
        self.hover_thrust_n.iter().fold(0.0, |a: f64, t| a.max(*t))
            / self.catalog.propulsion.max_thrust_n
    }
}

/// r = Σ|y_i| / (Σ|y_i| + Σ|x_i|) about the centre of gravity.
pub fn moment_ratio(layout: &Layout, cog_m: &Vector3<f64>) -> f64 {
    let (mx, my) = layout.modules.iter().fold((0.0, 0.0), |(mx, my), m| {
        (
            mx + (m.hub_m.y - cog_m.y).abs(),
            my + (m.hub_m.x - cog_m.x).abs(),
        )
    });
    mx / (mx + my)
}

/// Minimum-norm hover thrusts: zero roll, pitch and yaw torque about the CoG, total = weight.
/// None when the 4 x N effectiveness matrix is rank-deficient.
pub fn hover_allocation(
    layout: &Layout,
    cog_m: &Vector3<f64>,
    km_m: f64,
    weight_n: f64,
) -> Option<Vec<f64>> {
    // Column i of A: the (roll, pitch, yaw, upward thrust) a unit thrust of rotor i gives. For
    // an upright rotor at r = p − c with thrust along −z, r × (0, 0, −1) = (−r_y, r_x, 0).
    let cols: Vec<Vector4<f64>> = layout
        .modules
        .iter()
        .map(|m| {
            let r = m.hub_m - cog_m;
            Vector4::new(-r.y, r.x, km_m * m.spin.yaw_torque_sign(), 1.0)
        })
        .collect();
    let aat = cols
        .iter()
        .fold(Matrix4::zeros(), |acc, c| acc + c * c.transpose());
    let y = aat.try_inverse()? * Vector4::new(0.0, 0.0, 0.0, weight_n);
    Some(cols.iter().map(|c| c.dot(&y)).collect())
}

struct SplitEval {
    layout: Layout,
    mass: MassProperties,
    ratio: f64,
    target: f64,
    thrusts: Vec<f64>,
    peak: f64,
}

fn check_settings(s: &PlanSettings) -> Result<(), PlanError> {
    let bad = |field, value, expected| PlanError::BadSetting {
        field,
        value,
        expected,
    };
    if !(s.effort_threshold.is_finite() && s.effort_threshold > 0.0 && s.effort_threshold <= 1.0) {
        return Err(bad(
            "effort_threshold",
            s.effort_threshold,
            "a fraction in (0, 1]",
        ));
    }
    if !s.weight_effort.is_finite() {
        return Err(bad("weight_effort", s.weight_effort, "a finite number"));
    }
    if !s.weight_space_per_m.is_finite() {
        return Err(bad(
            "weight_space_per_m",
            s.weight_space_per_m,
            "a finite number",
        ));
    }
    if s.rotor_limit < 4 {
        return Err(bad(
            "rotor_limit",
            s.rotor_limit as f64,
            "at least 4 rotors",
        ));
    }
    Ok(())
}

/// Plans the drone for a parcel: steps 1–4.
pub fn plan(
    parcel: &Parcel,
    catalog: &Catalog,
    settings: &PlanSettings,
) -> Result<Plan, PlanError> {
    catalog
        .validate()
        .map_err(|e| PlanError::Catalog(e.to_string()))?;
    check_settings(settings)?;
    let body = parcel.to_body(catalog)?;
    let (central, module) = (&catalog.central, &catalog.propulsion);
    let e = module.edge_length_m;
    let (l, w) = (body.length_m, body.width_m);
    // Strictly positive free space: n < ℓ/e modules fit on an edge of length ℓ.
    let fit_on = |len: f64| -> usize {
        let n = (len / e).ceil() as usize;
        if n > 0 && len / n as f64 - e <= 0.0 {
            n - 1
        } else {
            n
        }
    };
    let (max_long, max_short) = (fit_on(l), fit_on(w));
    let max_pairs = max_long.saturating_add(max_short).min(MAX_MODULES / 2);
    let perimeter = 2.0 * (l + w);
    let r_size = w / (w + l);
    let centred = body.cog_offset_m.x == 0.0 && body.cog_offset_m.y == 0.0;

    let mut candidates = Vec::new();
    let mut evals: Vec<Option<SplitEval>> = Vec::new();
    for pairs in 2..=max_pairs.max(2) {
        let n = 2 * pairs;
        let mass_kg = body.mass_kg + central.mass_kg + n as f64 * module.mass_kg;
        let weight_n = mass_kg * GRAVITY_M_S2;
        let e_h = weight_n / (n as f64 * module.max_thrust_n);
        let s_l_m = perimeter - n as f64 * e;
        let mut fits = false;
        let mut best: Option<SplitEval> = None;
        let mut best_feasible: Option<f64> = None;
        for per_short_side in 0..=pairs {
            let per_long_side = pairs - per_short_side;
            if per_long_side > max_long || per_short_side > max_short {
                continue;
            }
            let split = Split {
                per_long_side,
                per_short_side,
            };
            let lay = layout::place(&body, central, module, split);
            if !lay.fits(module.prop_diameter_m) {
                continue;
            }
            fits = true;
            // The mean motor effort is e_H, so no split can hover a count whose e_H is over.
            if e_h > settings.effort_threshold {
                continue;
            }
            let mass = layout::mass_properties(&body, central, module, &lay.modules);
            let Some(thrusts) = hover_allocation(&lay, &mass.cog_m, module.km_m, weight_n) else {
                continue;
            };
            let peak = thrusts.iter().fold(0.0, |a: f64, t| a.max(*t)) / module.max_thrust_n;
            let min_t = thrusts.iter().fold(f64::INFINITY, |a: f64, t| a.min(*t));
            best_feasible = Some(best_feasible.map_or(peak, |b: f64| b.min(peak)));
            if min_t <= 0.0 || peak > settings.effort_threshold + 1e-12 {
                continue;
            }
            let ratio = moment_ratio(&lay, &mass.cog_m);
            let target = match settings.ratio {
                RatioMode::Size => r_size,
                RatioMode::Inertia => {
                    let i = &mass.inertia_kg_m2;
                    i[(0, 0)] / (i[(0, 0)] + i[(1, 1)])
                }
            };
            let cand = SplitEval {
                layout: lay,
                mass,
                ratio,
                target,
                thrusts,
                peak,
            };
            let better = match &best {
                None => true,
                Some(b) => {
                    let (dc, db) = ((cand.ratio - cand.target).abs(), (b.ratio - b.target).abs());
                    if (dc - db).abs() > 1e-12 {
                        dc < db
                    } else if (cand.layout.min_gap_m - b.layout.min_gap_m).abs() > 1e-12 {
                        cand.layout.min_gap_m > b.layout.min_gap_m
                    } else {
                        cand.layout.split.per_long_side > b.layout.split.per_long_side
                    }
                }
            };
            if better {
                best = Some(cand);
            }
        }
        let within_effort = best.is_some();
        let exceeds_rotor_limit = n > settings.rotor_limit;
        let score = within_effort
            .then_some(settings.weight_effort * e_h + settings.weight_space_per_m * s_l_m);
        candidates.push(Candidate {
            modules: n,
            mass_kg,
            e_h,
            s_l_m,
            fits,
            peak_effort: best.as_ref().map(|b| b.peak).or(best_feasible),
            within_effort,
            exceeds_rotor_limit,
            viable: within_effort && !exceeds_rotor_limit,
            score,
            split: best.as_ref().map(|b| b.layout.split),
            ratio: best.as_ref().map(|b| b.ratio),
        });
        evals.push(best);
    }

    // Step 2: the highest score among the viable counts; ties to fewer modules.
    let mut chosen: Option<usize> = None;
    for (i, c) in candidates.iter().enumerate() {
        if let (true, Some(s)) = (c.viable, c.score) {
            let better = match chosen.and_then(|j| candidates.get(j)).and_then(|b| b.score) {
                None => true,
                Some(bs) => s > bs + 1e-12,
            };
            if better {
                chosen = Some(i);
            }
        }
    }
    let Some(chosen) = chosen else {
        return Err(refusal(&body, catalog, settings, &candidates, centred));
    };
    let Some(Some(eval)) = evals.into_iter().nth(chosen) else {
        return Err(PlanError::Internal("chosen candidate lost its layout"));
    };
    let Some(c) = candidates.get(chosen) else {
        return Err(PlanError::Internal("chosen candidate out of range"));
    };
    let (e_h, s_l_m) = (c.e_h, c.s_l_m);
    let score = c.score.unwrap_or(f64::NAN);
    let i = &eval.mass.inertia_kg_m2;
    let r_inertia = i[(0, 0)] / (i[(0, 0)] + i[(1, 1)]);
    let hover_throttle = eval
        .thrusts
        .iter()
        .map(|t| (t / module.max_thrust_n).sqrt())
        .collect();
    Ok(Plan {
        parcel: body,
        catalog: catalog.clone(),
        settings: settings.clone(),
        chosen,
        layout: eval.layout,
        e_h,
        s_l_m,
        score,
        ratio: eval.ratio,
        ratio_target: eval.target,
        r_size,
        r_inertia,
        hover_throttle,
        hover_thrust_n: eval.thrusts,
        thrust_to_weight: 1.0 / e_h,
        thrust_margin: 1.0 - e_h,
        mass: eval.mass,
        candidates,
    })
}

/// The refusal with the numbers: what stood in the way of the most promising count.
fn refusal(
    body: &BodyParcel,
    catalog: &Catalog,
    settings: &PlanSettings,
    candidates: &[Candidate],
    centred: bool,
) -> PlanError {
    let threshold_pct = settings.effort_threshold * 100.0;
    if !candidates.iter().any(|c| c.fits) {
        return PlanError::NothingFits {
            length_m: body.length_m,
            width_m: body.width_m,
            edge_length_m: catalog.propulsion.edge_length_m,
        };
    }
    if let Some(c) = candidates.iter().find(|c| c.within_effort) {
        return PlanError::AboveRotorLimit {
            modules: c.modules,
            limit: settings.rotor_limit,
        };
    }
    // The lightest-effort count that fits: the most modules the parcel takes (e_H falls with
    // every pair added).
    let Some(best) = candidates
        .iter()
        .filter(|c| c.fits)
        .min_by(|a, b| a.e_h.total_cmp(&b.e_h))
    else {
        return PlanError::Internal("no candidate fits after all");
    };
    if !centred && best.e_h <= settings.effort_threshold {
        let o = body.cog_offset_m;
        return PlanError::OffCentre {
            offset_m: [o.x, o.y, o.z],
            effort_pct: best.peak_effort.unwrap_or(best.e_h) * 100.0,
            threshold_pct,
            modules: best.modules,
        };
    }
    PlanError::TooHeavy {
        effort_pct: best.e_h * 100.0,
        threshold_pct,
        modules: best.modules,
    }
}
