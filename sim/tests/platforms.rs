//! The paper's Table 1 platforms A–D, as the morphology planner builds them with its default
//! catalog, take off, hold position and land in lockstep with PX4's default gains. The test
//! prints a table (run with `--nocapture`) with what each platform did.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::Vector3;
use parcelgcs_airframe::{AssembledDrone, Catalog, PlanSettings, Platform, plan};
use parcelgcs_sim::{FlightMode, Sim, SimConfig};

fn platform_drone(p: Platform) -> AssembledDrone {
    let catalog = Catalog::default_catalog().expect("the default catalog loads");
    plan(&p.parcel(), &catalog, &PlanSettings::default())
        .unwrap_or_else(|e| panic!("platform {} does not plan: {e}", p.name()))
        .drone()
}

#[derive(Debug)]
struct Outcome {
    modules: usize,
    mass_kg: f64,
    took_off: bool,
    hold_error_max_m: f64,
    tilt_max_deg: f64,
    landed: bool,
}

fn fly(drone: &AssembledDrone) -> Outcome {
    let mut sim = Sim::new(drone, SimConfig::default()).expect("a planned drone simulates");
    let ground_z = sim.truth().position_ned_m.z;
    assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
    sim.arm().expect("armed");
    sim.takeoff(Some(2.0)).expect("takeoff accepted");
    let took_off = sim.run_until(20.0, |s| s.status().mode == FlightMode::Hold);
    sim.step(3.0);
    let target = Vector3::new(0.0, 0.0, ground_z - 2.0);
    let (mut hold, mut tilt): (f64, f64) = (0.0, 0.0);
    for _ in 0..500 {
        sim.step(0.01);
        let t = sim.truth();
        hold = hold.max((t.position_ned_m - target).norm());
        let up = t.attitude * Vector3::z();
        tilt = tilt.max(up.z.clamp(-1.0, 1.0).acos());
    }
    let _ = sim.set_mode(FlightMode::Land);
    let landed = sim.run_until(30.0, |s| !s.status().armed)
        && (sim.truth().position_ned_m.z - ground_z).abs() < 0.02;
    Outcome {
        modules: drone.rotors.len(),
        mass_kg: drone.mass_kg,
        took_off,
        hold_error_max_m: hold,
        tilt_max_deg: tilt.to_degrees(),
        landed,
    }
}

#[test]
fn every_table_1_platform_takes_off_holds_and_lands_with_px4_default_gains() {
    println!("platform modules mass_kg took_off hold_err_max_m tilt_max_deg landed");
    let mut failures = Vec::new();
    for p in Platform::ALL {
        let o = fly(&platform_drone(p));
        println!(
            "{:<8} {:>7} {:>7.3} {:>8} {:>14.3} {:>12.2} {:>6}",
            p.name(),
            o.modules,
            o.mass_kg,
            o.took_off,
            o.hold_error_max_m,
            o.tilt_max_deg,
            o.landed
        );
        if !(o.took_off && o.hold_error_max_m < 0.1 && o.landed) {
            failures.push((p.name(), o));
        }
    }
    assert!(
        failures.is_empty(),
        "unstable with PX4 defaults: {failures:?}"
    );
}

#[test]
fn every_platform_holds_within_a_metre_in_the_papers_outdoor_gusts() {
    use parcelgcs_sim::dynamics::Environment;
    use parcelgcs_sim::wind::WindConfig;
    println!("platform hold_err_max_m (gusts up to 9 km/h)");
    for p in Platform::ALL {
        let config = SimConfig {
            environment: Environment {
                wind: WindConfig::paper_outdoor_day(),
                ..Environment::default()
            },
            ..SimConfig::default()
        };
        let mut sim = Sim::new(&platform_drone(p), config).unwrap();
        assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
        sim.arm().unwrap();
        sim.takeoff(Some(2.0)).unwrap();
        assert!(sim.run_until(20.0, |s| s.status().mode == FlightMode::Hold));
        sim.step(3.0);
        let target = sim.estimate().position_ned_m;
        let mut worst: f64 = 0.0;
        for _ in 0..1000 {
            sim.step(0.02);
            worst = worst.max((sim.truth().position_ned_m - target).norm());
        }
        println!("{:<8} {:>14.3}", p.name(), worst);
        assert!(
            worst < 1.0,
            "platform {} drifted {worst} m in gusts",
            p.name()
        );
    }
}
