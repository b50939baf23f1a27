//! Property tests over random parcels and settings: what the planner returns always meets the
//! constraints, and nothing viable is missed (an independent brute force over every split).

// Test helpers outside #[test] functions unwrap too: a failure there is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use parcelgcs_airframe::generator::{GRAVITY_M_S2, MAX_MODULES};
use parcelgcs_airframe::{Catalog, Parcel, PlanError, PlanSettings, RatioMode, plan};
use proptest::prelude::*;

/// The best (modules, score) over every (per long side, per short side) pair, written straight
/// from the paper's criteria without the planner's code: fits (each populated edge has positive
/// free space ℓ/n − e and no two discs overlap), e_H ≤ threshold, N ≤ rotor limit; then the
/// highest score w_e·e_H + w_s·s_L, ties to fewer modules.
fn brute_force(
    length: f64,
    width: f64,
    mass: f64,
    c: &Catalog,
    s: &PlanSettings,
) -> Option<(usize, f64)> {
    let (l, w) = if width > length {
        (width, length)
    } else {
        (length, width)
    };
    let p = &c.propulsion;
    let e = p.edge_length_m;
    let o = p.hub_offset_m;
    let mut best: Option<(usize, f64)> = None;
    for nl in 0..=40usize {
        for ns in 0..=40usize {
            let n = 2 * (nl + ns);
            if n < 4 || n > s.rotor_limit || n > MAX_MODULES {
                continue;
            }
            if (nl > 0 && l / nl as f64 - e <= 0.0) || (ns > 0 && w / ns as f64 - e <= 0.0) {
                continue;
            }
            let mut hubs = Vec::new();
            for k in 0..nl {
                let x = l / 2.0 - l * (k as f64 + 0.5) / nl as f64;
                hubs.push((x, w / 2.0 + o));
                hubs.push((x, -w / 2.0 - o));
            }
            for k in 0..ns {
                let y = -w / 2.0 + w * (k as f64 + 0.5) / ns as f64;
                hubs.push((l / 2.0 + o, y));
                hubs.push((-l / 2.0 - o, y));
            }
            let overlap = hubs.iter().enumerate().any(|(i, a)| {
                hubs[i + 1..]
                    .iter()
                    .any(|b| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt() < p.prop_diameter_m)
            });
            if overlap {
                continue;
            }
            let total = mass + c.central.mass_kg + n as f64 * p.mass_kg;
            let e_h = total * GRAVITY_M_S2 / (n as f64 * p.max_thrust_n);
            if e_h > s.effort_threshold {
                continue;
            }
            let score =
                s.weight_effort * e_h + s.weight_space_per_m * (2.0 * (l + w) - n as f64 * e);
            let better = match best {
                None => true,
                Some((bn, bs)) => score > bs + 1e-12 || ((score - bs).abs() <= 1e-12 && n < bn),
            };
            if better {
                best = Some((n, score));
            }
        }
    }
    best
}

fn settings() -> impl Strategy<Value = PlanSettings> {
    (
        -20.0..5.0f64,
        -2.0..5.0f64,
        prop::bool::ANY,
        0.3..0.95f64,
        prop::sample::select(vec![8usize, 12, 16]),
    )
        .prop_map(|(we, ws, size, th, limit)| PlanSettings {
            weight_effort: we,
            weight_space_per_m: ws,
            ratio: if size {
                RatioMode::Size
            } else {
                RatioMode::Inertia
            },
            effort_threshold: th,
            rotor_limit: limit,
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn what_the_planner_returns_meets_every_constraint_and_nothing_viable_is_missed(
        l in 0.15..2.5f64, w in 0.15..2.5f64, h in 0.02..0.5f64, m in 0.05..8.0f64,
        s in settings(),
    ) {
        let c = Catalog::default_catalog().unwrap();
        let got = plan(&Parcel::uniform(l, w, h, m), &c, &s);
        let want = brute_force(l, w, m, &c, &s);
        match (got, want) {
            (Ok(pl), Some((n, score))) => {
                common::assert_plan_invariants(&pl);
                prop_assert_eq!(pl.modules(), n, "planner chose a different count");
                prop_assert!((pl.score - score).abs() < 1e-9);
            }
            (Err(e), None) => {
                prop_assert!(
                    matches!(e, PlanError::NothingFits { .. } | PlanError::TooHeavy { .. } | PlanError::AboveRotorLimit { .. }),
                    "unexpected refusal {e}"
                );
            }
            (Ok(pl), None) => prop_assert!(false, "planner returned {} modules the brute force rejects", pl.modules()),
            (Err(e), Some((n, _))) => prop_assert!(false, "planner refused ({e}) but {n} modules are viable"),
        }
    }

    #[test]
    fn with_effort_as_a_cost_a_heavier_parcel_never_gets_fewer_modules(
        l in 0.3..2.0f64, w in 0.3..2.0f64, m in 0.05..5.0f64, dm in 0.0..3.0f64,
        we in -20.0..0.0f64, ws in -2.0..5.0f64,
    ) {
        let c = Catalog::default_catalog().unwrap();
        let s = PlanSettings { weight_effort: we, weight_space_per_m: ws, rotor_limit: 16, ..PlanSettings::default() };
        let light = plan(&Parcel::uniform(l, w, 0.1, m), &c, &s);
        let heavy = plan(&Parcel::uniform(l, w, 0.1, m + dm), &c, &s);
        match (light, heavy) {
            (Ok(a), Ok(b)) => prop_assert!(b.modules() >= a.modules(), "{} kg: {} > {} kg: {}", m, a.modules(), m + dm, b.modules()),
            (Err(_), Ok(b)) => prop_assert!(false, "the lighter parcel was refused, the heavier got {}", b.modules()),
            _ => {}
        }
    }

    #[test]
    fn an_off_centre_parcel_gets_a_feasible_hover_allocation_or_a_refusal_with_numbers(
        m in 0.1..1.5f64, fx in -0.45..0.45f64, fy in -0.45..0.45f64,
    ) {
        let c = Catalog::default_catalog().unwrap();
        let mut p = Parcel::uniform(1.0, 0.5, 0.1, m);
        p.cog_offset_m = nalgebra::Vector3::new(fx * 1.0, fy * 0.5, 0.0);
        let s = PlanSettings { rotor_limit: 12, ..PlanSettings::default() };
        match plan(&p, &c, &s) {
            Ok(pl) => common::assert_plan_invariants(&pl),
            Err(e) => prop_assert!(
                matches!(e, PlanError::OffCentre { .. } | PlanError::TooHeavy { .. }),
                "unexpected refusal {e}"
            ),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Nothing from outside panics: any catalog that validates and any parcel give a plan or a
    /// refusal, and every file of a plan can be produced.
    #[test]
    fn any_valid_catalog_and_parcel_give_a_plan_or_a_refusal_and_files(
        diameter in 0.02..0.8f64, extra_edge in 0.0..0.2f64, extra_hub in 0.0..0.3f64,
        module_mass in 0.01..3.0f64, thrust in 0.1..200.0f64, central_mass in 0.01..5.0f64,
        l in 0.01..5.0f64, w in 0.01..5.0f64, h in 0.011..5.0f64, m in 0.001..200.0f64,
    ) {
        let mut c = Catalog::default_catalog().unwrap();
        c.propulsion.prop_diameter_m = diameter;
        c.propulsion.edge_length_m = diameter + extra_edge;
        c.propulsion.hub_offset_m = diameter / 2.0 + extra_hub;
        c.propulsion.mass_kg = module_mass;
        c.propulsion.rotor_mass_kg = module_mass / 100.0;
        c.propulsion.max_thrust_n = thrust;
        c.central.mass_kg = central_mass;
        prop_assume!(c.validate().is_ok());
        let s = PlanSettings { rotor_limit: 128, ..PlanSettings::default() };
        if let Ok(pl) = plan(&Parcel::uniform(l, w, h, m), &c, &s) {
            common::assert_plan_invariants(&pl);
            prop_assert!(parcelgcs_airframe::export::files(&pl).is_ok());
        }
    }
}
