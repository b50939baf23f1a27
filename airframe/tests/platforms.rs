//! Acceptance: the paper's Table 1 platforms plan with the default catalog, and every plan has
//! the properties the paper asks of it (symmetric, zero net yaw torque, equal hover thrust).

// Test helpers outside #[test] functions unwrap too: a failure there is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use parcelgcs_airframe::layout::Split;
use parcelgcs_airframe::{Catalog, Parcel, PlanSettings, Platform, RatioMode, plan};

fn catalog() -> Catalog {
    Catalog::default_catalog().unwrap()
}

#[test]
fn every_platform_of_table_1_plans_with_the_default_catalog() {
    let c = catalog();
    for p in Platform::ALL {
        let pl = plan(&p.parcel(), &c, &PlanSettings::default())
            .unwrap_or_else(|e| panic!("platform {} did not plan: {e}", p.name()));
        common::assert_plan_invariants(&pl);
        assert!(pl.e_h <= 0.60, "platform {} e_H {}", p.name(), pl.e_h);
    }
}

#[test]
fn platform_c_comes_out_with_six_modules_as_in_the_paper() {
    let pl = plan(&Platform::C.parcel(), &catalog(), &PlanSettings::default()).unwrap();
    assert_eq!(pl.modules(), 6, "paper §IV.A: platform C has six modules");
    // Four would be over the 60 % effort threshold with the default modules.
    let four = &pl.candidates[0];
    assert_eq!(four.modules, 4);
    assert!(four.e_h > 0.60 && !four.viable);
}

#[test]
fn every_plan_is_symmetric_with_zero_net_yaw_torque_and_equal_hover_thrust() {
    let c = catalog();
    for (l, w, m) in [
        (0.5, 0.5, 0.42),
        (1.0, 0.25, 0.76),
        (1.0, 0.5, 1.5),
        (0.8, 0.6, 0.3),
        (1.5, 0.4, 1.2),
    ] {
        for ratio in [RatioMode::Size, RatioMode::Inertia] {
            let s = PlanSettings {
                ratio,
                rotor_limit: 12,
                ..PlanSettings::default()
            };
            let pl = plan(&Parcel::uniform(l, w, 0.1, m), &c, &s).unwrap();
            common::assert_plan_invariants(&pl);
            let t0 = pl.hover_thrust_n[0];
            for t in &pl.hover_thrust_n {
                assert!(
                    (t - t0).abs() < 1e-9,
                    "unequal hover thrust {:?}",
                    pl.hover_thrust_n
                );
            }
        }
    }
}

#[test]
fn heavier_parcels_never_get_fewer_modules() {
    let c = catalog();
    for (l, w) in [(0.5, 0.5), (1.0, 0.25), (1.0, 0.5), (1.4, 0.7)] {
        let mut last = 0;
        let mut refused = false;
        for step in 1..=60 {
            let m = 0.05 * step as f64;
            let s = PlanSettings {
                rotor_limit: 16,
                ..PlanSettings::default()
            };
            match plan(&Parcel::uniform(l, w, 0.1, m), &c, &s) {
                Ok(pl) => {
                    assert!(
                        !refused,
                        "{l}x{w}: {m} kg planned after a lighter parcel was refused"
                    );
                    assert!(
                        pl.modules() >= last,
                        "{l}x{w}: {m} kg got {} < {last}",
                        pl.modules()
                    );
                    last = pl.modules();
                }
                Err(_) => refused = true,
            }
        }
        assert!(
            last >= 6,
            "{l}x{w}: the sweep should reach six modules or more"
        );
    }
}

/// The documented splits: on a 1.00 x 0.50 x 0.10 m parcel of 0.42 kg (six modules),
/// r_size = 0.5/1.5 = 1/3 is met exactly by one module on each long side and two on each short
/// side (Σ|y| = 2·0.38 + 4·0.125 = 1.26 m, Σ|x| = 4·0.63 = 2.52 m, r = 1/3), while the whole
/// drone's r_inertia (0.28) is closest to two per long side and one per short side (r = 0.40).
#[test]
fn r_size_and_r_inertia_give_the_documented_splits() {
    let c = catalog();
    let parcel = Parcel::uniform(1.0, 0.5, 0.1, 0.42);
    let size = plan(
        &parcel,
        &c,
        &PlanSettings {
            ratio: RatioMode::Size,
            ..PlanSettings::default()
        },
    )
    .unwrap();
    let inertia = plan(&parcel, &c, &PlanSettings::default()).unwrap();
    assert_eq!(size.modules(), 6);
    assert_eq!(
        size.layout.split,
        Split {
            per_long_side: 1,
            per_short_side: 2
        }
    );
    assert!((size.ratio - 1.0 / 3.0).abs() < 1e-9, "r = {}", size.ratio);
    assert_eq!(
        inertia.layout.split,
        Split {
            per_long_side: 2,
            per_short_side: 1
        }
    );
    assert!(
        (inertia.ratio - 0.402).abs() < 1e-3,
        "r = {}",
        inertia.ratio
    );
    assert!(
        (inertia.ratio_target - 0.280).abs() < 1e-3,
        "target = {}",
        inertia.ratio_target
    );
}

/// On a 1.00 x 0.50 x 0.10 m parcel of 1.5 kg with a 12-rotor autopilot (ten modules), r_size
/// picks three per long side and two per short side, r_inertia four and one.
#[test]
fn r_size_and_r_inertia_split_ten_modules_differently() {
    let c = catalog();
    let parcel = Parcel::uniform(1.0, 0.5, 0.1, 1.5);
    let s = |ratio| PlanSettings {
        ratio,
        rotor_limit: 12,
        ..PlanSettings::default()
    };
    let size = plan(&parcel, &c, &s(RatioMode::Size)).unwrap();
    let inertia = plan(&parcel, &c, &s(RatioMode::Inertia)).unwrap();
    assert_eq!((size.modules(), inertia.modules()), (10, 10));
    assert_eq!(
        (
            size.layout.split.per_long_side,
            size.layout.split.per_short_side
        ),
        (3, 2)
    );
    assert_eq!(
        (
            inertia.layout.split.per_long_side,
            inertia.layout.split.per_short_side
        ),
        (4, 1)
    );
}

#[test]
fn the_assembled_drone_carries_the_plan_s_mass_properties_and_rotors() {
    let pl = plan(&Platform::D.parcel(), &catalog(), &PlanSettings::default()).unwrap();
    let d = pl.drone();
    assert_eq!(d.rotors.len(), pl.modules());
    assert!((d.mass_kg - (0.76 + 0.60 + 6.0 * 0.27)).abs() < 1e-12);
    assert_eq!(d.parcel_size_m.x, 1.0);
    // Hover at e_H of the total thrust.
    let weight = d.mass_kg * parcelgcs_airframe::generator::GRAVITY_M_S2;
    assert!((weight / d.max_total_thrust_n() - pl.e_h).abs() < 1e-12);
    // The CoG lies below the IMU (the parcel hangs under the central module), on the z axis.
    assert!(d.cog_m.z > 0.0 && d.cog_m.x.abs() < 1e-12 && d.cog_m.y.abs() < 1e-12);
    // Inertia symmetric and, for a layout symmetric about both axes, diagonal.
    let i = d.inertia_kg_m2;
    assert!((i - i.transpose()).norm() < 1e-15);
    assert!(i[(0, 1)].abs() < 1e-12 && i[(0, 2)].abs() < 1e-12 && i[(1, 2)].abs() < 1e-12);
    assert!(
        i[(1, 1)] > i[(0, 0)],
        "a long parcel pitches harder than it rolls"
    );
}

/// Where the IMU sits (a documented choice): at the central module's centre, which rests on the
/// top face over the parcel's centre. For platform C the top face is then h_c/2 = 0.035 m below
/// the IMU, the rotors 3 cm above the top face (z = 0.005 m), and the CoG at
/// (0.42 x 0.075 + 6 x 0.27 x 0.045) / 2.64 = 0.03955 m below the IMU (parcel centre 0.075 m,
/// module centres of mass 0.045 m, central module 0).
#[test]
fn the_imu_sits_at_the_central_module_s_centre_on_the_top_face() {
    let pl = plan(&Platform::C.parcel(), &catalog(), &PlanSettings::default()).unwrap();
    for m in &pl.layout.modules {
        assert!((m.hub_m.z - 0.005).abs() < 1e-12, "rotor z {}", m.hub_m.z);
    }
    let want = (0.42 * 0.075 + 6.0 * 0.27 * 0.045) / 2.64;
    assert!(
        (pl.mass.cog_m.z - want).abs() < 1e-12,
        "CoG z {}",
        pl.mass.cog_m.z
    );
}
