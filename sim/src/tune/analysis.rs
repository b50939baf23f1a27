//! The "drone response analysis" of the paper's Fig. 7: given the free response of a loop after a
//! small excitation, decide whether it oscillates with constant amplitude (sustained), with a
//! growing or a decaying one, or not at all, and measure the period.
//!
//! Definition used by the tuner. The signal is taken relative to its mean over the window and cut
//! into half-cycles at its zero crossings (crossing times interpolated linearly between samples).
//! Each half-cycle contributes its peak magnitude `a_k` at the peak's time `t_k`. A least-squares
//! fit of `ln a_k = α + β·t_k` over the half-cycles after the first `skip_half_cycles` gives the
//! envelope's growth rate β; with the period `T` (twice the mean spacing of the crossings) the
//! amplitude ratio per cycle is `r = exp(β·T)`. The oscillation is *sustained* when
//! `|ln r| ≤ tolerance`, *growing* above, *decaying* below. A loop whose actuators saturated
//! during the window is never "sustained": a saturation limit cycle has constant amplitude too,
//! but says nothing about the linear loop's ultimate gain.
//!
//! Known limits: the signal must be a single dominant oscillation about a steady value (true of a
//! P-only rate loop at its stability limit); a drifting mean biases the crossing times.

/// How the analysis classifies a response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Fewer half-cycles than the analysis needs: no oscillation to speak of (far below Ku).
    Quiet,
    Decaying,
    Sustained,
    Growing,
    /// The actuators hit their limits: the loop is past its linear stability limit.
    Saturated,
}

/// Parameters of the analysis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalysisConfig {
    /// Half-cycles left out at the start (the excitation's own transient).
    pub skip_half_cycles: usize,
    /// Half-cycles needed after the skipped ones for a verdict other than `Quiet`.
    pub min_half_cycles: usize,
    /// Band on `|ln r|` (r = amplitude ratio per cycle) counted as constant amplitude. 0.02 is a
    /// 2 % change per cycle, below what an eye on a Gazebo plot can tell from steady.
    pub tolerance: f64,
    /// Peaks below this fraction of the largest one are numerical noise of a decayed response.
    pub noise_floor: f64,
}

impl Default for AnalysisConfig {
    fn default() -> Self {
        Self {
            skip_half_cycles: 2,
            min_half_cycles: 6,
            tolerance: 0.02,
            noise_floor: 1e-7,
        }
    }
}

/// What the analysis found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Analysis {
    pub verdict: Verdict,
    /// `ln r`, the natural log of the amplitude ratio per cycle (0 = constant amplitude); `None`
    /// when there were too few half-cycles to fit.
    pub log_ratio_per_cycle: Option<f64>,
    /// The oscillation period, s.
    pub period_s: Option<f64>,
    /// The largest peak magnitude in the window (relative to the mean).
    pub peak: f64,
    /// Half-cycles used in the fit.
    pub half_cycles: usize,
}

/// Analyse `samples` taken every `dt_s` seconds; `saturated` says whether the actuators hit their
/// limits while they were taken.
pub fn analyse(samples: &[f64], dt_s: f64, saturated: bool, cfg: &AnalysisConfig) -> Analysis {
    let mut out = Analysis {
        verdict: Verdict::Quiet,
        log_ratio_per_cycle: None,
        period_s: None,
        peak: 0.0,
        half_cycles: 0,
    };
    if samples.iter().any(|x| !x.is_finite()) || !(dt_s.is_finite() && dt_s > 0.0) {
        out.verdict = Verdict::Saturated;
        return out;
    }
    if saturated {
        out.verdict = Verdict::Saturated;
    }
    if samples.len() < 3 {
        return out;
    }
    let mean = samples.iter().sum::<f64>() / samples.len() as f64;
    let y = |i: usize| samples.get(i).map_or(0.0, |v| v - mean);
    out.peak = samples.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
    let floor = out.peak * cfg.noise_floor.max(0.0);

    // Zero crossings, interpolated; then the peak of each complete half-cycle between two.
    let mut crossings = Vec::new();
    for i in 1..samples.len() {
        let (a, b) = (y(i - 1), y(i));
        if (a < 0.0 && b >= 0.0) || (a > 0.0 && b <= 0.0) {
            let frac = if a != b { a / (a - b) } else { 0.0 };
            crossings.push(((i - 1) as f64 + frac) * dt_s);
        }
    }
    let mut peaks: Vec<(f64, f64)> = Vec::new();
    for pair in crossings.windows(2) {
        let (t0, t1) = (pair[0], pair[1]);
        let (i0, i1) = ((t0 / dt_s).ceil() as usize, (t1 / dt_s).floor() as usize);
        let mut best = (0.0, t0);
        for i in i0..=i1.min(samples.len().saturating_sub(1)) {
            let v = y(i).abs();
            if v > best.0 {
                best = (v, i as f64 * dt_s);
            }
        }
        if best.0 <= floor {
            break;
        }
        peaks.push((best.1, best.0));
    }
    let used: Vec<(f64, f64)> = peaks.iter().skip(cfg.skip_half_cycles).copied().collect();
    out.half_cycles = used.len();
    if used.len() < cfg.min_half_cycles.max(2) {
        // A response that died out within a few half-cycles is strongly damped, not quiet, if
        // it rang at all.
        let died_out = match (peaks.first(), peaks.last()) {
            (Some(f), Some(l)) => peaks.len() >= 2 && l.1 < 0.5 * f.1,
            _ => false,
        };
        if !saturated && died_out {
            out.verdict = Verdict::Decaying;
        }
        return out;
    }
    // The period from the crossings that bound the used half-cycles.
    let first = cfg.skip_half_cycles;
    let last = first + used.len();
    let (Some(c0), Some(c1)) = (crossings.get(first), crossings.get(last)) else {
        return out;
    };
    let period = 2.0 * (c1 - c0) / used.len() as f64;
    out.period_s = Some(period);
    // Least squares for ln a = α + β t.
    let n = used.len() as f64;
    let (st, sl) = used
        .iter()
        .fold((0.0, 0.0), |(st, sl), (t, a)| (st + t, sl + a.ln()));
    let (mt, ml) = (st / n, sl / n);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (t, a) in &used {
        sxy += (t - mt) * (a.ln() - ml);
        sxx += (t - mt) * (t - mt);
    }
    if sxx <= 0.0 {
        return out;
    }
    let log_ratio = sxy / sxx * period;
    out.log_ratio_per_cycle = Some(log_ratio);
    if !saturated {
        out.verdict = if log_ratio.abs() <= cfg.tolerance {
            Verdict::Sustained
        } else if log_ratio > 0.0 {
            Verdict::Growing
        } else {
            Verdict::Decaying
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A damped/undamped/growing sinusoid exp(σt)·sin(2πt/T) sampled at 1 kHz for 3 s.
    fn ringing(sigma: f64, period_s: f64) -> Vec<f64> {
        (0..3000)
            .map(|i| {
                let t = i as f64 * 1e-3;
                (sigma * t).exp() * (2.0 * std::f64::consts::PI * t / period_s).sin() + 0.3
            })
            .collect()
    }

    #[test]
    fn a_constant_amplitude_sinusoid_is_sustained_with_its_period() {
        let a = analyse(&ringing(0.0, 0.1), 1e-3, false, &AnalysisConfig::default());
        assert_eq!(a.verdict, Verdict::Sustained, "{a:?}");
        let t = a.period_s.unwrap();
        assert!((t - 0.1).abs() < 1e-3, "period {t}");
        assert!(a.log_ratio_per_cycle.unwrap().abs() < 1e-3, "{a:?}");
    }

    #[test]
    fn a_five_percent_growth_per_cycle_is_growing_and_measured() {
        let period = 0.08;
        let sigma = 1.05f64.ln() / period;
        let a = analyse(
            &ringing(sigma, period),
            1e-3,
            false,
            &AnalysisConfig::default(),
        );
        assert_eq!(a.verdict, Verdict::Growing, "{a:?}");
        let r = a.log_ratio_per_cycle.unwrap();
        assert!((r - 1.05f64.ln()).abs() < 0.005, "ln r {r}");
    }

    #[test]
    fn a_five_percent_decay_per_cycle_is_decaying() {
        let period = 0.08;
        let sigma = 0.95f64.ln() / period;
        let a = analyse(
            &ringing(sigma, period),
            1e-3,
            false,
            &AnalysisConfig::default(),
        );
        assert_eq!(a.verdict, Verdict::Decaying, "{a:?}");
        assert!((a.log_ratio_per_cycle.unwrap() - 0.95f64.ln()).abs() < 0.005);
    }

    #[test]
    fn a_one_percent_change_per_cycle_is_within_the_sustained_band() {
        let period = 0.1;
        for ratio in [0.99f64, 1.01] {
            let a = analyse(
                &ringing(ratio.ln() / period, period),
                1e-3,
                false,
                &AnalysisConfig::default(),
            );
            assert_eq!(a.verdict, Verdict::Sustained, "ratio {ratio}: {a:?}");
        }
    }

    #[test]
    fn a_saturated_limit_cycle_is_never_called_sustained() {
        let a = analyse(&ringing(0.0, 0.1), 1e-3, true, &AnalysisConfig::default());
        assert_eq!(a.verdict, Verdict::Saturated);
    }

    #[test]
    fn a_first_order_settling_without_ringing_is_quiet() {
        let s: Vec<f64> = (0..2000)
            .map(|i| (-(i as f64) * 1e-3 / 0.05).exp())
            .collect();
        let a = analyse(&s, 1e-3, false, &AnalysisConfig::default());
        assert_eq!(a.verdict, Verdict::Quiet, "{a:?}");
    }

    #[test]
    fn a_strongly_damped_ring_that_dies_out_is_decaying() {
        let period = 0.1;
        let sigma = 0.05f64.ln() / period;
        let a = analyse(
            &ringing(sigma, period),
            1e-3,
            false,
            &AnalysisConfig::default(),
        );
        assert_eq!(a.verdict, Verdict::Decaying, "{a:?}");
    }

    #[test]
    fn non_finite_samples_count_as_saturated_and_never_panic() {
        let mut s = ringing(0.0, 0.1);
        s[10] = f64::NAN;
        assert_eq!(
            analyse(&s, 1e-3, false, &AnalysisConfig::default()).verdict,
            Verdict::Saturated
        );
        assert_eq!(
            analyse(&[], 1e-3, false, &AnalysisConfig::default()).verdict,
            Verdict::Quiet
        );
    }
}
