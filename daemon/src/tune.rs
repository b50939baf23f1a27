//! `parcelgcs tune`: one parcel, offline — plan the drone, find roll's and pitch's ultimate gain
//! and period on the simulated one-axis rig (Ziegler–Nichols, paper §III.A), turn them into PX4
//! rate gains, validate them in the full simulator and print (or write) the result. Only maps
//! arguments: the work is `parcelgcs_sim::tune`'s. Also home of the parcel arguments that
//! `parcelgcs db lookup` shares.

use std::path::PathBuf;

pub use crate::parcel::ParcelArgs;
use anyhow::{Context, bail};
use parcelgcs_airframe::AssembledDrone;
use parcelgcs_sim::params::{ParamStore, ParamValue};
use parcelgcs_sim::tune::validate::{Validation, ValidationConfig, validate};
use parcelgcs_sim::tune::zn::{SearchConfig, ZnRule};
use parcelgcs_sim::tune::{DroneTune, tune_drone};

/// The Ziegler–Nichols rule.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RuleArg {
    /// Kp = 0.6 Ku, Ti = Tu/2, Td = Tu/8.
    Classic,
    /// Kp = Ku/3, Ti = Tu/2, Td = Tu/3.
    SomeOvershoot,
    /// Kp = 0.2 Ku, Ti = Tu/2, Td = Tu/3.
    NoOvershoot,
}

impl RuleArg {
    pub fn rule(self) -> ZnRule {
        match self {
            RuleArg::Classic => ZnRule::Classic,
            RuleArg::SomeOvershoot => ZnRule::SomeOvershoot,
            RuleArg::NoOvershoot => ZnRule::NoOvershoot,
        }
    }
}

/// Tune a parcel drone's roll and pitch rate loops by Ziegler–Nichols on the simulated rig.
#[derive(clap::Args, Debug)]
pub struct TuneArgs {
    #[command(flatten)]
    pub parcel: ParcelArgs,
    /// The rule that turns Ku and Tu into gains.
    #[arg(long, value_enum, default_value_t = RuleArg::Classic)]
    pub rule: RuleArg,
    /// Skip the validation flight in the full simulator.
    #[arg(long)]
    pub no_validate: bool,
    /// Write the gains and the control-allocation geometry as a QGroundControl parameter file
    /// (.params) here.
    #[arg(long)]
    pub params_out: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

fn report_json(t: &DroneTune, v: Option<&Validation>) -> serde_json::Value {
    let axis = |a: &parcelgcs_sim::tune::AxisTune| {
        serde_json::json!({
            "ku": a.ku, "tu_s": a.tu_s, "trials": a.trials,
            "p": a.gains.p, "i": a.gains.i, "d": a.gains.d, "k": 1.0,
        })
    };
    let validation = v.map(|v| {
        serde_json::json!({
            "stable": v.stable,
            "took_off": v.took_off,
            "min_height_m": v.min_height_m,
            "roll_step": {"overshoot_pct": v.roll_step.overshoot_pct, "settling_s": v.roll_step.settling_s},
            "pitch_step": {"overshoot_pct": v.pitch_step.overshoot_pct, "settling_s": v.pitch_step.settling_s},
            "kick": {
                "peak_tilt_deg": v.disturbance.peak_tilt_deg,
                "settling_s": v.disturbance.settling_s,
                "max_position_error_m": v.disturbance.max_position_error_m,
            },
        })
    });
    serde_json::json!({
        "rule": t.rule.name(),
        "roll": axis(&t.roll),
        "pitch": axis(&t.pitch),
        "yaw": "PX4 default",
        "validation": validation,
    })
}

/// QGC's parameter file (`.params`): `vehicle-id component-id name value type` per line,
/// tab-separated, type 9 = MAV_PARAM_TYPE_REAL32, 6 = MAV_PARAM_TYPE_INT32. It holds what the
/// vehicle needs for this parcel: the tuned roll/pitch rate gains and the control-allocation
/// geometry (`CA_*`); everything else stays at the vehicle's values.
pub fn qgc_params(t: &DroneTune, drone: &AssembledDrone) -> anyhow::Result<String> {
    let store = t.params(drone).context("building the parameter set")?;
    let mut s = String::from(
        "# Onboard parameters for Vehicle 1\n#\n# Vehicle-Id\tComponent-Id\tName\tValue\tType\n",
    );
    let wanted = |name: &str| {
        name.starts_with("CA_")
            || ["MC_ROLLRATE_", "MC_PITCHRATE_"].iter().any(|p| {
                name.starts_with(p)
                    && ["P", "I", "D", "K"]
                        .iter()
                        .any(|x| name == format!("{p}{x}"))
            })
    };
    let rotors = drone.rotors.len();
    for p in store.iter().filter(|p| wanted(&p.name)) {
        // Only the geometry of the rotors this drone has (CA_ROTORn with n < count).
        if let Some(rest) = p.name.strip_prefix("CA_ROTOR") {
            let idx: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
            if idx.parse::<usize>().is_ok_and(|i| i >= rotors) {
                continue;
            }
        }
        match p.value {
            ParamValue::Float(v) => s.push_str(&format!("1\t1\t{}\t{v}\t9\n", p.name)),
            ParamValue::Int32(v) => s.push_str(&format!("1\t1\t{}\t{v}\t6\n", p.name)),
        }
    }
    Ok(s)
}

pub fn run(args: &TuneArgs) -> anyhow::Result<()> {
    let drone = args.parcel.drone()?;
    let tune = tune_drone(&drone, args.rule.rule(), &SearchConfig::default())
        .context("tuning on the rig")?;
    let validation = if args.no_validate {
        None
    } else {
        Some(
            validate(
                &drone,
                &tune.roll.gains,
                &tune.pitch.gains,
                &ValidationConfig::default(),
            )
            .context("validating in the full simulator")?,
        )
    };
    if let Some(path) = &args.params_out {
        std::fs::write(path, qgc_params(&tune, &drone)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{}", report_json(&tune, validation.as_ref()));
    } else {
        let yaw = ParamStore::new();
        println!(
            "drone: {} modules, {:.3} kg, Ixx {:.4} Iyy {:.4} kg·m²; rule {}",
            drone.rotors.len(),
            drone.mass_kg,
            drone.inertia_kg_m2[(0, 0)],
            drone.inertia_kg_m2[(1, 1)],
            tune.rule.name()
        );
        println!("axis   Ku      Tu_s    P       I       D        trials");
        for (name, a) in [("roll", &tune.roll), ("pitch", &tune.pitch)] {
            println!(
                "{name:<6} {:<7.4} {:<7.4} {:<7.4} {:<7.3} {:<8.5} {}",
                a.ku, a.tu_s, a.gains.p, a.gains.i, a.gains.d, a.trials
            );
        }
        println!(
            "yaw    (PX4 default) P {:.3} I {:.3} D {:.3}",
            yaw.f("MC_YAWRATE_P"),
            yaw.f("MC_YAWRATE_I"),
            yaw.f("MC_YAWRATE_D")
        );
        if let Some(v) = &validation {
            let s = |x: Option<f64>| x.map_or("never".to_string(), |t| format!("{t:.2} s"));
            println!(
                "validation: {}; roll step {:.1} % overshoot, settles {}; pitch step {:.1} %, {}; \
                 kick peak tilt {:.1}°, settles {}, drift {:.2} m; took off {}, lowest {:.2} m",
                if v.stable { "stable" } else { "NOT STABLE" },
                v.roll_step.overshoot_pct,
                s(v.roll_step.settling_s),
                v.pitch_step.overshoot_pct,
                s(v.pitch_step.settling_s),
                v.disturbance.peak_tilt_deg,
                s(v.disturbance.settling_s),
                v.disturbance.max_position_error_m,
                v.took_off,
                v.min_height_m
            );
        }
    }
    if validation.as_ref().is_some_and(|v| !v.stable) {
        bail!("the tuned gains did not pass validation");
    }
    Ok(())
}
