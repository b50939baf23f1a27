//! Acceptance of the autotuner: Ziegler–Nichols gains tuned on the rig for each of the paper's
//! Table 1 platforms stabilise it in the full 6-DoF simulator (attitude steps and a kicked
//! hover), under each rule. The test prints the figures (run with `--nocapture`).

#![allow(clippy::expect_used, clippy::unwrap_used)]

use parcelgcs_airframe::{AssembledDrone, Catalog, PlanSettings, Platform, plan};
use parcelgcs_sim::tune::tune_drone;
use parcelgcs_sim::tune::validate::{ValidationConfig, validate};
use parcelgcs_sim::tune::zn::{SearchConfig, ZnRule};

fn platform_drone(p: Platform) -> AssembledDrone {
    let catalog = Catalog::default_catalog().expect("the default catalog loads");
    plan(&p.parcel(), &catalog, &PlanSettings::default())
        .unwrap_or_else(|e| panic!("platform {} does not plan: {e}", p.name()))
        .drone()
}

#[test]
fn tuned_gains_stabilise_all_four_paper_platforms_in_the_full_simulator() {
    println!(
        "platform rule ku_roll tu_roll P I D | ku_pitch tu_pitch | step os% roll/pitch settle_s | kick tilt_deg settle_s"
    );
    for p in Platform::ALL {
        let drone = platform_drone(p);
        let tune = tune_drone(&drone, ZnRule::Classic, &SearchConfig::default())
            .unwrap_or_else(|e| panic!("platform {}: {e}", p.name()));
        for rule in ZnRule::ALL {
            let t = tune.with_rule(rule);
            let v = validate(
                &drone,
                &t.roll.gains,
                &t.pitch.gains,
                &ValidationConfig::default(),
            )
            .unwrap();
            println!(
                "{} {:>14} {:.3} {:.3} {:.3} {:.2} {:.4} | {:.3} {:.3} | {:.1}/{:.1} {:?}/{:?} | {:.1} {:?} stable={}",
                p.name(),
                rule.name(),
                t.roll.ku,
                t.roll.tu_s,
                t.roll.gains.p,
                t.roll.gains.i,
                t.roll.gains.d,
                t.pitch.ku,
                t.pitch.tu_s,
                v.roll_step.overshoot_pct,
                v.pitch_step.overshoot_pct,
                v.roll_step.settling_s,
                v.pitch_step.settling_s,
                v.disturbance.peak_tilt_deg,
                v.disturbance.settling_s,
                v.stable
            );
            assert!(
                v.stable,
                "platform {} rule {}: {v:?}",
                p.name(),
                rule.name()
            );
        }
    }
}
