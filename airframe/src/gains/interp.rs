//! Gains for a parcel between the grid points: a Gaussian-kernel (Nadaraya–Watson) average of
//! the tuned rows, weighted by their distance in a normalised morphology space.
//!
//! Features: ln(mass), ln(Ixx), ln(Iyy) and the module count, each scaled by its standard
//! deviation over the database (logs, because gains scale with ratios of mass and inertia, and a
//! 0.2 kg step matters more at 0.4 kg than at 3 kg). Each row is one Gaussian of width `h`
//! (the bandwidth, in those units) centred on its morphology; the estimate of a gain is the
//! weighted mean of the rows' ln(gain), weights `exp(−d²/2h²)`, which makes it a mixture of
//! equal-width kernels. The bandwidth is picked when the interpolator is built by leave-one-out
//! cross-validation over a fixed ladder of widths (the one that best predicts each row from the
//! others), so the stated error of the lookup is measured, not assumed.
//!
//! Confidence: `exp(−d_min²/2h²)`, the weight of the nearest tuned row — 1 on a grid point,
//! about 0.6 one bandwidth away, near 0 far from every row. Coverage: a query outside the
//! axis-aligned bounds of the rows' features is reported as [`Coverage::OutsideHull`] with the
//! feature that is out (the estimate is still returned: the kernel extrapolates flat, which is
//! what "outside the hull, tune this parcel instead" warns about).
//!
//! Stated error (measured on the shipped database by `sim/tests/gains_database.rs`, each stable
//! row predicted from all the others): the P gains are within 5 % at the median and within 15 %
//! for 90 % of the rows (measured 3.5 % and 12 % over 179 rows; the worst, 47 %, are rows at the
//! grid's edge next to a different module count). I and D follow P, since Tu hardly varies.
//!
//! Known limits: the hull is the bounding box of the features, not their convex hull, so a point
//! inside the box but in an empty corner of it is "inside" with a low confidence rather than
//! "outside"; only rows whose validation was stable take part.

use crate::gains::{AxisGains, Morphology, TunedRecord};

/// Bandwidths tried by the cross-validation, in standard deviations of each feature.
const BANDWIDTHS: [f64; 10] = [0.08, 0.12, 0.18, 0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0];

const FEATURES: usize = 4;
/// Gains interpolated per row: roll ku, tu, p, i, d, pitch ku, tu, p, i, d (as logs).
const TARGETS: usize = 10;

/// Why an interpolator cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InterpError {
    #[error("the database has {found} stable tuned rows, interpolation needs at least {needed}")]
    TooFewRows { found: usize, needed: usize },
    #[error("row {index} has a non-positive or non-finite feature or gain")]
    BadRow { index: usize },
    #[error("the query has a non-positive or non-finite feature")]
    BadQuery,
}

/// Whether a query lies within the database's coverage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Coverage {
    Inside,
    /// `feature` (`mass`, `ixx`, `iyy`, `modules`) is outside the rows' range.
    OutsideHull {
        feature: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
}

/// The result of a lookup.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lookup {
    pub roll: AxisGains,
    pub pitch: AxisGains,
    /// In [0, 1], see the module docs.
    pub confidence: f64,
    pub coverage: Coverage,
    /// Distance to the nearest tuned row, normalised units.
    pub nearest_distance: f64,
    /// Rows with weight above 1 % of the total.
    pub contributing_rows: usize,
}

/// The interpolator over one database's rows.
#[derive(Debug, Clone)]
pub struct Interpolator {
    /// Normalised features per row.
    x: Vec<[f64; FEATURES]>,
    /// ln(target) per row.
    y: Vec<[f64; TARGETS]>,
    mean: [f64; FEATURES],
    scale: [f64; FEATURES],
    raw_min: [f64; FEATURES],
    raw_max: [f64; FEATURES],
    bandwidth: f64,
    /// Leave-one-out relative error of P at the chosen bandwidth: (median, max) over rows and
    /// the two axes.
    loo_error: (f64, f64),
}

const NAMES: [&str; FEATURES] = ["mass", "ixx", "iyy", "modules"];

fn raw_features(m: &Morphology) -> Option<[f64; FEATURES]> {
    let f = [m.mass_kg, m.ixx_kg_m2, m.iyy_kg_m2, m.modules as f64];
    f.iter().all(|v| v.is_finite() && *v > 0.0).then_some(f)
}

fn transform(raw: &[f64; FEATURES]) -> [f64; FEATURES] {
    [raw[0].ln(), raw[1].ln(), raw[2].ln(), raw[3]]
}

fn targets(r: &TunedRecord) -> Option<[f64; TARGETS]> {
    let (a, b) = (&r.roll, &r.pitch);
    let t = [a.ku, a.tu_s, a.p, a.i, a.d, b.ku, b.tu_s, b.p, b.i, b.d];
    if t.iter().all(|v| v.is_finite() && *v > 0.0) {
        Some(t.map(f64::ln))
    } else {
        None
    }
}

impl Interpolator {
    /// Build from the stable tuned rows of `records` (unstable ones are left out).
    pub fn new(records: &[TunedRecord]) -> Result<Self, InterpError> {
        let mut raw = Vec::new();
        let mut y = Vec::new();
        for (index, r) in records.iter().enumerate() {
            if !r.validation.stable {
                continue;
            }
            let (Some(f), Some(t)) = (raw_features(&r.morphology), targets(r)) else {
                return Err(InterpError::BadRow { index });
            };
            raw.push(f);
            y.push(t);
        }
        let n = raw.len();
        if n < 3 {
            return Err(InterpError::TooFewRows {
                found: n,
                needed: 3,
            });
        }
        let tx: Vec<[f64; FEATURES]> = raw.iter().map(transform).collect();
        let mut mean = [0.0; FEATURES];
        let mut scale = [1.0; FEATURES];
        let mut raw_min = [f64::INFINITY; FEATURES];
        let mut raw_max = [f64::NEG_INFINITY; FEATURES];
        for k in 0..FEATURES {
            mean[k] = tx.iter().map(|v| v[k]).sum::<f64>() / n as f64;
            let var = tx.iter().map(|v| (v[k] - mean[k]).powi(2)).sum::<f64>() / n as f64;
            // A feature that does not vary (e.g. every row has 4 modules) gets unit scale.
            scale[k] = if var.sqrt() > 1e-9 { var.sqrt() } else { 1.0 };
            for r in &raw {
                raw_min[k] = raw_min[k].min(r[k]);
                raw_max[k] = raw_max[k].max(r[k]);
            }
        }
        let x: Vec<[f64; FEATURES]> = tx
            .iter()
            .map(|v| std::array::from_fn(|k| (v[k] - mean[k]) / scale[k]))
            .collect();
        let mut me = Self {
            x,
            y,
            mean,
            scale,
            raw_min,
            raw_max,
            bandwidth: 1.0,
            loo_error: (0.0, 0.0),
        };
        let mut best = (f64::INFINITY, 1.0, (0.0, 0.0));
        for h in BANDWIDTHS {
            let (mse, errs) = me.leave_one_out(h);
            if mse < best.0 {
                best = (mse, h, errs);
            }
        }
        me.bandwidth = best.1;
        me.loo_error = best.2;
        Ok(me)
    }

    /// Mean squared ln error of P (both axes) predicting each row from the others, and the
    /// (median, max) relative error of P.
    fn leave_one_out(&self, h: f64) -> (f64, (f64, f64)) {
        let mut sq = 0.0;
        let mut rel = Vec::with_capacity(2 * self.x.len());
        for i in 0..self.x.len() {
            let Some(est) = self.estimate(&self.x[i], h, Some(i)).map(|e| e.0) else {
                continue;
            };
            for t in [2, 7] {
                let e = est[t] - self.y[i][t];
                sq += e * e;
                rel.push((e.exp() - 1.0).abs());
            }
        }
        rel.sort_by(f64::total_cmp);
        let median = rel.get(rel.len() / 2).copied().unwrap_or(f64::INFINITY);
        let max = rel.last().copied().unwrap_or(f64::INFINITY);
        (sq / rel.len().max(1) as f64, (median, max))
    }

    /// Weighted mean of ln targets at normalised point `q`, leaving row `skip` out; with the
    /// nearest distance and the count of contributing rows.
    fn estimate(
        &self,
        q: &[f64; FEATURES],
        h: f64,
        skip: Option<usize>,
    ) -> Option<([f64; TARGETS], f64, usize)> {
        let inv = 1.0 / (2.0 * h * h);
        let mut d2s = Vec::with_capacity(self.x.len());
        let mut d2_min = f64::INFINITY;
        for (i, xi) in self.x.iter().enumerate() {
            if Some(i) == skip {
                continue;
            }
            let d2: f64 = (0..FEATURES).map(|k| (xi[k] - q[k]).powi(2)).sum();
            d2_min = d2_min.min(d2);
            d2s.push((i, d2));
        }
        if !d2_min.is_finite() {
            return None;
        }
        // Weights relative to the nearest row, so far-away queries do not underflow to 0/0.
        let mut acc = [0.0; TARGETS];
        let mut wsum = 0.0;
        let mut weights = Vec::with_capacity(d2s.len());
        for &(i, d2) in &d2s {
            let w = (-(d2 - d2_min) * inv).exp();
            wsum += w;
            weights.push(w);
            for (a, yv) in acc.iter_mut().zip(self.y[i].iter()) {
                *a += w * yv;
            }
        }
        let contributing = weights.iter().filter(|&&w| w > 0.01 * wsum).count();
        for a in &mut acc {
            *a /= wsum;
        }
        Some((acc, d2_min.sqrt(), contributing))
    }

    /// Gains for `morphology`.
    pub fn lookup(&self, morphology: &Morphology) -> Result<Lookup, InterpError> {
        let raw = raw_features(morphology).ok_or(InterpError::BadQuery)?;
        let t = transform(&raw);
        let q: [f64; FEATURES] = std::array::from_fn(|k| (t[k] - self.mean[k]) / self.scale[k]);
        let (est, d_min, contributing) = self
            .estimate(&q, self.bandwidth, None)
            .ok_or(InterpError::BadQuery)?;
        let g = est.map(f64::exp);
        let axis = |o: usize| AxisGains {
            ku: g[o],
            tu_s: g[o + 1],
            p: g[o + 2],
            i: g[o + 3],
            d: g[o + 4],
        };
        let mut coverage = Coverage::Inside;
        for k in 0..FEATURES {
            // A relative slack of 1e-9 so a grid point's own features count as inside.
            let slack = 1e-9 * self.raw_max[k].abs().max(1.0);
            if raw[k] < self.raw_min[k] - slack || raw[k] > self.raw_max[k] + slack {
                coverage = Coverage::OutsideHull {
                    feature: NAMES[k],
                    value: raw[k],
                    min: self.raw_min[k],
                    max: self.raw_max[k],
                };
                break;
            }
        }
        let h = self.bandwidth;
        Ok(Lookup {
            roll: axis(0),
            pitch: axis(5),
            confidence: (-(d_min * d_min) / (2.0 * h * h)).exp(),
            coverage,
            nearest_distance: d_min,
            contributing_rows: contributing,
        })
    }

    /// The bandwidth the cross-validation chose.
    pub fn bandwidth(&self) -> f64 {
        self.bandwidth
    }

    /// Rows taking part.
    pub fn rows(&self) -> usize {
        self.x.len()
    }

    /// Leave-one-out relative error of the P gains at the chosen bandwidth: (median, max).
    pub fn leave_one_out_error(&self) -> (f64, f64) {
        self.loo_error
    }

    /// Relative error of P for each row predicted from all the others (roll, pitch), in row
    /// order: the held-out check.
    pub fn held_out_errors(&self) -> Vec<(f64, f64)> {
        (0..self.x.len())
            .filter_map(|i| {
                let (est, _, _) = self.estimate(&self.x[i], self.bandwidth, Some(i))?;
                let rel = |t: usize| ((est[t] - self.y[i][t]).exp() - 1.0).abs();
                Some((rel(2), rel(7)))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gains::{ParcelKey, ValidationFigures};

    /// Rows whose gains follow a smooth law of the features (Ku ∝ √(Ixx·modules)/mass^0.2).
    fn smooth_rows() -> Vec<TunedRecord> {
        let mut v = Vec::new();
        for (a, m) in [0.3f64, 0.5, 0.8, 1.3, 2.0, 3.2].iter().enumerate() {
            for (b, ixx) in [0.01f64, 0.02, 0.04, 0.08, 0.16].iter().enumerate() {
                for modules in [4usize, 6, 8] {
                    let iyy = ixx * 1.5;
                    let ku = (ixx * modules as f64).sqrt() / m.powf(0.2) * 3.0;
                    let kp = 0.6 * ku;
                    let axis = |ku: f64| AxisGains {
                        ku,
                        tu_s: 0.063,
                        p: 0.6 * ku,
                        i: kp / 0.0315,
                        d: kp * 0.063 / 8.0,
                    };
                    v.push(TunedRecord {
                        key: ParcelKey {
                            length_mm: a as u32,
                            width_mm: b as u32,
                            height_mm: modules as u32,
                            mass_g: 0,
                        },
                        morphology: Morphology {
                            mass_kg: *m,
                            ixx_kg_m2: *ixx,
                            iyy_kg_m2: iyy,
                            modules,
                        },
                        rule: "classic".into(),
                        roll: axis(ku),
                        pitch: axis(ku * 1.2),
                        validation: ValidationFigures {
                            roll_overshoot_pct: 0.0,
                            roll_settling_s: Some(0.5),
                            pitch_overshoot_pct: 0.0,
                            pitch_settling_s: Some(0.5),
                            kick_peak_tilt_deg: 9.0,
                            kick_settling_s: Some(2.0),
                            kick_max_position_error_m: 0.2,
                            stable: true,
                        },
                    });
                }
            }
        }
        v
    }

    #[test]
    fn a_grid_point_is_returned_nearly_exactly_with_full_confidence() {
        let rows = smooth_rows();
        let ip = Interpolator::new(&rows).unwrap();
        let r = &rows[17];
        let l = ip.lookup(&r.morphology).unwrap();
        assert!((l.confidence - 1.0).abs() < 1e-12);
        assert_eq!(l.coverage, Coverage::Inside);
        assert!(
            (l.roll.p / r.roll.p - 1.0).abs() < 0.2,
            "{l:?} vs {:?}",
            r.roll
        );
    }

    #[test]
    fn between_grid_points_the_smooth_law_is_recovered_within_ten_percent() {
        let ip = Interpolator::new(&smooth_rows()).unwrap();
        let (m, ixx, modules) = (1.0f64, 0.05f64, 6usize);
        let truth = 0.6 * (ixx * modules as f64).sqrt() / m.powf(0.2) * 3.0;
        let l = ip
            .lookup(&Morphology {
                mass_kg: m,
                ixx_kg_m2: ixx,
                iyy_kg_m2: ixx * 1.5,
                modules,
            })
            .unwrap();
        let err = (l.roll.p / truth - 1.0).abs();
        assert!(
            err < 0.10,
            "p {} vs {truth}: {:.1} %",
            l.roll.p,
            err * 100.0
        );
        assert!(l.confidence > 0.0 && l.confidence < 1.0);
        let (median, _) = ip.leave_one_out_error();
        assert!(median < 0.2, "leave-one-out median {median}");
    }

    #[test]
    fn a_parcel_outside_the_database_says_so() {
        let ip = Interpolator::new(&smooth_rows()).unwrap();
        let l = ip
            .lookup(&Morphology {
                mass_kg: 12.0,
                ixx_kg_m2: 0.05,
                iyy_kg_m2: 0.075,
                modules: 6,
            })
            .unwrap();
        match l.coverage {
            Coverage::OutsideHull { feature, .. } => assert_eq!(feature, "mass"),
            Coverage::Inside => panic!("12 kg is outside a 0.3–3.2 kg database"),
        }
        assert!(l.confidence < 0.05, "{l:?}");
        assert!(l.roll.p.is_finite());
    }

    #[test]
    fn bad_queries_and_too_small_databases_are_errors_not_panics() {
        let ip = Interpolator::new(&smooth_rows()).unwrap();
        let bad = Morphology {
            mass_kg: f64::NAN,
            ixx_kg_m2: 0.0,
            iyy_kg_m2: -1.0,
            modules: 0,
        };
        assert_eq!(ip.lookup(&bad), Err(InterpError::BadQuery));
        let rows = smooth_rows();
        assert_eq!(
            Interpolator::new(&rows[..2]).unwrap_err(),
            InterpError::TooFewRows {
                found: 2,
                needed: 3
            }
        );
    }
}
