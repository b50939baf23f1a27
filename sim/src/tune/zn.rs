//! The Ziegler–Nichols ultimate-gain experiment and its rules (the paper's §III.A and Fig. 7):
//! start the P-only loop at Kp = 0, raise Kp while [`analyse`] watches the response to a small
//! excitation, stop at sustained oscillation, read Ku and Tu, and turn them into PID gains.
//!
//! The search. Kp = 0 is tried first (the open loop: no oscillation), then Kp is raised
//! geometrically from `kp_start` by `growth` per trial until a trial no longer decays; the last
//! decaying and the first non-decaying gain bracket Ku, which is then narrowed by geometric
//! bisection until a trial is sustained *and* the bracket is within `rel_tol`, or the bracket
//! alone is that narrow. Ku is then read where the measured `ln r` (log amplitude ratio per cycle)
//! of the two bracketing trials interpolates to zero, which is sharper than the bracket; Tu is the
//! period of the trial closest to Ku. Raising by a fixed factor and then bisecting gives the same
//! Ku as the paper's manual "raise until it oscillates" in a dozen trials instead of hundreds.
//!
//! The rules (classic ZN 1942 and the two later variants from the same table in most texts):
//!
//! | rule            | Kp      | Ti    | Td    |
//! |-----------------|---------|-------|-------|
//! | classic         | 0.6 Ku  | Tu/2  | Tu/8  |
//! | some overshoot  | Ku/3    | Tu/2  | Tu/3  |
//! | no overshoot    | 0.2 Ku  | Tu/2  | Tu/3  |
//!
//! PX4's rate controller is the parallel form with K = 1: torque = P·e + I·∫e − D·ω̇, so
//! `MC_*RATE_P = Kp`, `MC_*RATE_I = Kp/Ti`, `MC_*RATE_D = Kp·Td` (D acts on the measured rate's
//! derivative, not the error's, which changes the response to setpoint steps but not the loop's
//! stability). The tuner measures Ku in the very units `MC_*RATE_P` has — normalised torque per
//! rad/s, after the allocation's normalisation — because the rig runs the simulator's own rate
//! controller and allocator, so no further scaling is needed.

use crate::tune::analysis::{Analysis, AnalysisConfig, Verdict, analyse};
use crate::tune::plant::{Excitation, LoopPlant};

/// The search's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchConfig {
    /// The first non-zero gain.
    pub kp_start: f64,
    /// Factor between successive gains while raising.
    pub growth: f64,
    /// Relative width of the final bracket on Ku.
    pub rel_tol: f64,
    /// Give up after this many trials.
    pub max_trials: usize,
    /// Give up when Kp passes this without oscillating.
    pub kp_max: f64,
    pub excitation: Excitation,
    pub analysis: AnalysisConfig,
}

impl Default for SearchConfig {
    /// Tuned for a drone's rate loop: Kp in normalised torque per rad/s (PX4's defaults are
    /// 0.15), a 0.02 rad/s (about 1 °/s) pulse of 20 ms — small, so that even at a few times Ku
    /// the pulse itself asks for well under the torque a heavy drone has left above hover — and
    /// 1.5 s of response (10–50 cycles of a rate loop).
    fn default() -> Self {
        Self {
            kp_start: 0.005,
            growth: 2.0,
            rel_tol: 0.01,
            max_trials: 40,
            kp_max: 50.0,
            excitation: Excitation {
                amplitude: 0.02,
                pulse_s: 0.02,
                record_s: 1.5,
            },
            analysis: AnalysisConfig::default(),
        }
    }
}

/// One trial of the search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    pub kp: f64,
    pub analysis: Analysis,
}

/// The experiment's result.
#[derive(Debug, Clone, PartialEq)]
pub struct UltimateGain {
    pub ku: f64,
    pub tu_s: f64,
    /// Every trial in order (the "drone response analysis" log).
    pub trials: Vec<Trial>,
}

/// Why the experiment found no ultimate gain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TuneError {
    #[error("no oscillation up to kp {kp_max}")]
    NoOscillation { kp_max: f64 },
    #[error("the loop is already unstable at kp {kp}")]
    UnstableAtStart { kp: f64 },
    #[error("no sustained oscillation within {trials} trials (bracket {lo}..{hi})")]
    NotConverged { trials: usize, lo: f64, hi: f64 },
    #[error("no oscillation period measured near ku {ku}")]
    NoPeriod { ku: f64 },
    #[error("bad search settings: {what}")]
    BadSettings { what: &'static str },
}

fn below(v: Verdict) -> bool {
    matches!(v, Verdict::Quiet | Verdict::Decaying)
}

/// Run the experiment on `plant`.
pub fn find_ultimate_gain(
    plant: &mut impl LoopPlant,
    cfg: &SearchConfig,
) -> Result<UltimateGain, TuneError> {
    if !(cfg.kp_start > 0.0 && cfg.growth > 1.0 && cfg.rel_tol > 0.0 && cfg.kp_max > cfg.kp_start) {
        return Err(TuneError::BadSettings {
            what: "kp_start > 0, growth > 1, rel_tol > 0 and kp_max > kp_start",
        });
    }
    let mut trials = Vec::new();
    let mut run = |kp: f64, trials: &mut Vec<Trial>| -> Trial {
        let trace = plant.trial(kp, &cfg.excitation);
        let analysis = analyse(&trace.samples, trace.dt_s, trace.saturated, &cfg.analysis);
        let t = Trial { kp, analysis };
        trials.push(t);
        t
    };
    let zero = run(0.0, &mut trials);
    if !below(zero.analysis.verdict) {
        return Err(TuneError::UnstableAtStart { kp: 0.0 });
    }
    // Raise.
    let mut lo: Option<Trial> = None;
    let mut kp = cfg.kp_start;
    let hi = loop {
        if kp > cfg.kp_max {
            return Err(TuneError::NoOscillation { kp_max: cfg.kp_max });
        }
        let t = run(kp, &mut trials);
        if !below(t.analysis.verdict) {
            break t;
        }
        lo = Some(t);
        kp *= cfg.growth;
    };
    let Some(mut lo) = lo else {
        return Err(TuneError::UnstableAtStart { kp: cfg.kp_start });
    };
    let mut hi = hi;
    let mut sustained = (hi.analysis.verdict == Verdict::Sustained).then_some(hi);
    // Narrow.
    while hi.kp / lo.kp - 1.0 > cfg.rel_tol || sustained.is_none() {
        if trials.len() >= cfg.max_trials {
            if sustained.is_some() || hi.kp / lo.kp - 1.0 <= 4.0 * cfg.rel_tol {
                break;
            }
            return Err(TuneError::NotConverged {
                trials: trials.len(),
                lo: lo.kp,
                hi: hi.kp,
            });
        }
        if hi.kp / lo.kp - 1.0 <= 1e-6 {
            break;
        }
        let t = run((lo.kp * hi.kp).sqrt(), &mut trials);
        match t.analysis.verdict {
            Verdict::Quiet | Verdict::Decaying => lo = t,
            Verdict::Sustained => {
                sustained = Some(t);
                // Keep narrowing on the side the fit leans to.
                if t.analysis.log_ratio_per_cycle.unwrap_or(0.0) < 0.0 {
                    lo = t;
                } else {
                    hi = t;
                }
            }
            Verdict::Growing | Verdict::Saturated => hi = t,
        }
    }
    // Ku where ln r interpolates to zero between the bracket's ends (in ln kp), when both ends
    // have a fitted ratio; otherwise the bracket's geometric middle.
    let ku = match (
        lo.analysis.log_ratio_per_cycle,
        hi.analysis.log_ratio_per_cycle,
    ) {
        (Some(a), Some(b)) if b > a && a <= 0.0 && b >= 0.0 => {
            let (la, lb) = (lo.kp.ln(), hi.kp.ln());
            (la + (0.0 - a) / (b - a) * (lb - la)).exp()
        }
        _ => sustained.map_or((lo.kp * hi.kp).sqrt(), |s| s.kp),
    };
    let tu_s = trials
        .iter()
        .filter(|t| t.kp > 0.0)
        .filter_map(|t| t.analysis.period_s.map(|p| (((t.kp / ku).ln()).abs(), p)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, p)| p)
        .ok_or(TuneError::NoPeriod { ku })?;
    Ok(UltimateGain { ku, tu_s, trials })
}

/// Which Ziegler–Nichols rule turns (Ku, Tu) into gains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ZnRule {
    Classic,
    SomeOvershoot,
    NoOvershoot,
}

impl ZnRule {
    pub const ALL: [ZnRule; 3] = [ZnRule::Classic, ZnRule::SomeOvershoot, ZnRule::NoOvershoot];

    pub fn name(self) -> &'static str {
        match self {
            ZnRule::Classic => "classic",
            ZnRule::SomeOvershoot => "some-overshoot",
            ZnRule::NoOvershoot => "no-overshoot",
        }
    }

    pub fn from_name(s: &str) -> Option<ZnRule> {
        ZnRule::ALL.into_iter().find(|r| r.name() == s.trim())
    }

    /// (Kp/Ku, Ti/Tu, Td/Tu) from the table above.
    fn factors(self) -> (f64, f64, f64) {
        match self {
            ZnRule::Classic => (0.6, 0.5, 0.125),
            ZnRule::SomeOvershoot => (1.0 / 3.0, 0.5, 1.0 / 3.0),
            ZnRule::NoOvershoot => (0.2, 0.5, 1.0 / 3.0),
        }
    }
}

/// Rate-loop gains as PX4 stores them, with `MC_*RATE_K` = 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Px4RateGains {
    pub p: f64,
    pub i: f64,
    pub d: f64,
}

/// PX4 gains from the ultimate gain and period by `rule`.
pub fn px4_gains(ku: f64, tu_s: f64, rule: ZnRule) -> Px4RateGains {
    let (kp, ti, td) = rule.factors();
    let kp = kp * ku;
    Px4RateGains {
        p: kp,
        i: kp / (ti * tu_s),
        d: kp * td * tu_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tune::plant::LinearPlant;

    fn check(plant: &mut LinearPlant, cfg: &SearchConfig) {
        let (ku_true, tu_true) = plant.ultimate().unwrap();
        let u = find_ultimate_gain(plant, cfg).unwrap();
        // The acceptance is 5 %; the search does better than 1 % (measured 0.25 % and 0.05 %).
        let err = (u.ku / ku_true - 1.0).abs();
        assert!(
            err < 0.01,
            "ku {} vs analytic {ku_true} ({:.2} %)",
            u.ku,
            err * 100.0
        );
        let terr = (u.tu_s / tu_true - 1.0).abs();
        // Shown with --nocapture: the figures the report quotes.
        println!(
            "ku {:.5} vs analytic {ku_true:.5} ({:+.3} %), tu {:.5} vs {tu_true:.5}, {} trials",
            u.ku,
            (u.ku / ku_true - 1.0) * 100.0,
            u.tu_s,
            u.trials.len()
        );
        assert!(terr < 0.01, "tu {} vs analytic {tu_true}", u.tu_s);
        assert_eq!(u.trials[0].kp, 0.0, "the search starts at kp = 0");
    }

    #[test]
    fn the_detector_finds_the_analytic_ultimate_gain_of_a_first_order_plant_with_dead_time() {
        // Ku = sqrt(1 + (ω τ)²)/K where atan(ω τ) + ω L = π.
        let mut p = LinearPlant::new(2.0, 0.1, 0.02, false);
        let cfg = SearchConfig {
            kp_start: 0.1,
            excitation: Excitation {
                amplitude: 1.0,
                pulse_s: 0.01,
                record_s: 2.0,
            },
            ..SearchConfig::default()
        };
        check(&mut p, &cfg);
    }

    #[test]
    fn the_detector_finds_the_analytic_ultimate_gain_of_an_integrator_with_lag_and_dead_time() {
        // The rate loop's shape: gain 40 (torque → rad/s²), a 30 ms rotor lag, 4 ms of delay.
        let mut p = LinearPlant::new(40.0, 0.03, 0.004, true);
        check(&mut p, &SearchConfig::default());
    }

    #[test]
    fn a_plant_with_no_delay_and_no_lag_never_oscillates_and_the_search_says_so() {
        let mut p = LinearPlant::new(1.0, 0.05, 0.0, false);
        let cfg = SearchConfig {
            kp_max: 5.0,
            excitation: Excitation {
                amplitude: 1.0,
                pulse_s: 0.01,
                record_s: 0.5,
            },
            ..SearchConfig::default()
        };
        let e = find_ultimate_gain(&mut p, &cfg).unwrap_err();
        assert_eq!(e, TuneError::NoOscillation { kp_max: 5.0 });
    }

    #[test]
    fn the_rules_follow_the_ziegler_nichols_table_in_px4_parallel_form() {
        let g = px4_gains(0.5, 0.1, ZnRule::Classic);
        assert!((g.p - 0.3).abs() < 1e-12);
        assert!((g.i - 0.3 / 0.05).abs() < 1e-12);
        assert!((g.d - 0.3 * 0.0125).abs() < 1e-12);
        let s = px4_gains(0.5, 0.1, ZnRule::SomeOvershoot);
        assert!((s.p - 0.5 / 3.0).abs() < 1e-12 && (s.d - 0.5 / 3.0 * 0.1 / 3.0).abs() < 1e-12);
        let n = px4_gains(0.5, 0.1, ZnRule::NoOvershoot);
        assert!((n.p - 0.1).abs() < 1e-12 && (n.i - 0.1 / 0.05).abs() < 1e-12);
        for r in ZnRule::ALL {
            assert_eq!(ZnRule::from_name(r.name()), Some(r));
        }
    }
}
