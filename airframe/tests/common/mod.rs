//! Checks every returned plan must pass, shared by the acceptance and property tests.

use parcelgcs_airframe::Spin;
use parcelgcs_airframe::generator::{GRAVITY_M_S2, Plan};

/// Constraints of steps 1–4 on what the planner returns.
pub fn assert_plan_invariants(pl: &Plan) {
    let p = &pl.catalog.propulsion;
    let n = pl.modules();
    assert!(n >= 4 && n.is_multiple_of(2), "{n} modules");
    assert!(n <= pl.settings.rotor_limit, "{n} > rotor limit");
    assert!(
        pl.e_h <= pl.settings.effort_threshold + 1e-12,
        "e_H {}",
        pl.e_h
    );
    assert!(
        pl.peak_effort() <= pl.settings.effort_threshold + 1e-9,
        "peak {}",
        pl.peak_effort()
    );
    assert!(
        pl.layout.min_gap_m > 0.0,
        "free space {}",
        pl.layout.min_gap_m
    );
    assert!(pl.s_l_m > 0.0);
    // No two propeller discs overlap.
    for (i, a) in pl.layout.modules.iter().enumerate() {
        for b in &pl.layout.modules[i + 1..] {
            assert!(
                (a.hub_m - b.hub_m).norm() >= p.prop_diameter_m,
                "discs overlap"
            );
        }
    }
    // Half the rotors spin each way.
    let ccw = pl
        .layout
        .modules
        .iter()
        .filter(|m| m.spin == Spin::Ccw)
        .count();
    assert_eq!(2 * ccw, n, "spins not balanced");
    // Hover: total thrust is the weight, zero roll, pitch and yaw torque about the CoG.
    let cog = pl.mass.cog_m;
    let (mut f, mut roll, mut pitch, mut yaw) = (0.0, 0.0, 0.0, 0.0);
    for (m, t) in pl.layout.modules.iter().zip(&pl.hover_thrust_n) {
        assert!(*t > 0.0 && *t <= p.max_thrust_n);
        let r = m.hub_m - cog;
        f += t;
        roll -= r.y * t;
        pitch += r.x * t;
        yaw += p.km_m * m.spin.yaw_torque_sign() * t;
    }
    let weight = pl.mass.mass_kg * GRAVITY_M_S2;
    assert!(
        (f - weight).abs() < 1e-9 * weight,
        "thrust {f} != weight {weight}"
    );
    assert!(
        roll.abs() < 1e-9 && pitch.abs() < 1e-9,
        "roll {roll} pitch {pitch}"
    );
    assert!(yaw.abs() < 1e-9, "net yaw torque {yaw}");
    // Centred parcels: the layout is symmetric about both body axes.
    if pl.parcel.cog_offset_m.x == 0.0 && pl.parcel.cog_offset_m.y == 0.0 {
        for m in &pl.layout.modules {
            let mirror = |sx: f64, sy: f64| {
                pl.layout.modules.iter().any(|o| {
                    (o.hub_m.x - sx * m.hub_m.x).abs() < 1e-9
                        && (o.hub_m.y - sy * m.hub_m.y).abs() < 1e-9
                })
            };
            assert!(
                mirror(-1.0, 1.0) && mirror(1.0, -1.0),
                "layout not symmetric"
            );
        }
    }
}
