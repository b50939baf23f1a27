//! Refusals say what stood in the way, with the numbers.

// Test helpers outside #[test] functions unwrap too: a failure there is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use parcelgcs_airframe::generator::GRAVITY_M_S2;
use parcelgcs_airframe::{Catalog, Parcel, PlanError, PlanSettings, plan};

fn catalog() -> Catalog {
    Catalog::default_catalog().unwrap()
}

#[test]
fn a_parcel_too_heavy_for_any_layout_is_refused_with_the_best_effort_and_count() {
    let c = catalog();
    // 0.5 x 0.5 m takes at most 8 modules (two per edge); with 5 kg they hover at
    // (5 + 0.6 + 8 x 0.27) kg x g / (8 x 8.34 N) = 114 %.
    let err = plan(
        &Parcel::uniform(0.5, 0.5, 0.1, 5.0),
        &c,
        &PlanSettings::default(),
    )
    .unwrap_err();
    let e_h = (5.0 + 0.6 + 8.0 * 0.27) * GRAVITY_M_S2 / (8.0 * 8.34) * 100.0;
    assert_eq!(
        err.to_string(),
        format!(
            "no layout: lightest viable needs e_H {e_h:.0} % > 60 % with 8 modules; use stronger modules or a lighter parcel"
        )
    );
    assert!(matches!(err, PlanError::TooHeavy { modules: 8, .. }));
}

#[test]
fn a_parcel_too_small_for_four_modules_is_refused_naming_the_edge_each_takes() {
    let err = plan(
        &Parcel::uniform(0.2, 0.2, 0.1, 0.2),
        &catalog(),
        &PlanSettings::default(),
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "no layout: 4 modules do not fit on a 0.20 x 0.20 m parcel (each takes 0.239 m of edge); use a bigger parcel or smaller modules"
    );
}

#[test]
fn a_layout_above_the_autopilot_s_rotor_limit_is_flagged_not_produced() {
    let c = catalog();
    // 1.0 x 0.5 m, 1.5 kg: eight modules hover at 62.6 %, ten at 52 %.
    let parcel = Parcel::uniform(1.0, 0.5, 0.1, 1.5);
    let err = plan(&parcel, &c, &PlanSettings::default()).unwrap_err();
    assert_eq!(
        err,
        PlanError::AboveRotorLimit {
            modules: 10,
            limit: 8
        }
    );
    assert!(
        err.to_string()
            .contains("10 > the autopilot's rotor limit 8"),
        "{err}"
    );
    let twelve = PlanSettings {
        rotor_limit: 12,
        ..PlanSettings::default()
    };
    assert_eq!(plan(&parcel, &c, &twelve).unwrap().modules(), 10);
}

#[test]
fn a_centre_of_gravity_far_off_centre_is_refused_with_the_peak_motor_effort() {
    let mut p = Parcel::uniform(1.0, 0.5, 0.1, 1.2);
    p.cog_offset_m.x = 0.45;
    let s = PlanSettings {
        rotor_limit: 12,
        ..PlanSettings::default()
    };
    let err = plan(&p, &catalog(), &s).unwrap_err();
    let PlanError::OffCentre {
        effort_pct,
        threshold_pct,
        ..
    } = err
    else {
        panic!("expected an off-centre refusal, got {err}");
    };
    assert!(effort_pct > threshold_pct);
}

#[test]
fn a_modest_cog_offset_is_honoured_with_unequal_but_feasible_hover_thrusts() {
    let mut p = Parcel::uniform(1.0, 0.25, 0.08, 0.42);
    p.cog_offset_m.x = 0.1;
    let pl = plan(&p, &catalog(), &PlanSettings::default()).unwrap();
    let (front, rear) = (pl.hover_thrust_n[0], pl.hover_thrust_n[2]);
    // Motor 1 is at the front of the right edge, motor 3 at its rear: the front works harder.
    assert!(front > rear, "front {front} N, rear {rear} N");
    assert!(pl.peak_effort() <= 0.60);
    assert!(pl.mass.cog_m.x > 0.0);
}

#[test]
fn bad_settings_are_refused_with_the_field_named() {
    let c = catalog();
    let p = Parcel::uniform(0.5, 0.5, 0.1, 0.4);
    for (s, field) in [
        (
            PlanSettings {
                effort_threshold: 0.0,
                ..PlanSettings::default()
            },
            "effort_threshold",
        ),
        (
            PlanSettings {
                effort_threshold: 1.5,
                ..PlanSettings::default()
            },
            "effort_threshold",
        ),
        (
            PlanSettings {
                rotor_limit: 3,
                ..PlanSettings::default()
            },
            "rotor_limit",
        ),
        (
            PlanSettings {
                weight_effort: f64::INFINITY,
                ..PlanSettings::default()
            },
            "weight_effort",
        ),
    ] {
        let err = plan(&p, &c, &s).unwrap_err();
        assert!(err.to_string().contains(field), "{err} should name {field}");
    }
    let err = plan(
        &Parcel::uniform(-0.5, 0.5, 0.1, 0.4),
        &c,
        &PlanSettings::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("length_m"), "{err}");
}
