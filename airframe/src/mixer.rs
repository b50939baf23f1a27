//! The multirotor mixer as PX4 ≤ 1.13 computes it from a geometry file
//! (`src/lib/mixer/MultirotorMixer/geometries/tools/px_generate_mixers.py`), reimplemented from
//! its description:
//!
//! - the effectiveness matrix A (6 x N): column i is rotor i's (roll, pitch, yaw torque, x, y, z
//!   force) per unit command, torque = Ct·(p × a) − Cm·a·d with a the unit thrust axis and d = +1
//!   for a CCW rotor, −1 for CW; force = Ct·a;
//! - the mix B = pinv(A) (N x 6), via an SVD;
//! - PX4's normalisation of B by column: roll and pitch share one scale, the larger of the two
//!   column norms over sqrt(N/2); yaw and the x/y forces by their largest magnitude; z by minus
//!   the column sum over the number of non-zero entries; scales below 1e-3 become 1;
//! - the 4-dof table PX4 compiles: per rotor (roll, pitch, yaw, thrust) with thrust = −B_z
//!   (upward positive).

use nalgebra::{DMatrix, Vector3};
use serde::{Deserialize, Serialize};

use crate::vehicle::Spin;

/// A rotor as a PX4 geometry file describes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeometryRotor {
    pub name: String,
    /// Position w.r.t. the centre of gravity, body FRD.
    pub position: Vector3<f64>,
    pub axis: Vector3<f64>,
    pub direction: Spin,
    pub ct: f64,
    pub cm: f64,
}

/// Why a mixer could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MixerError {
    #[error("geometry has no rotors")]
    Empty,
    #[error("rotor `{name}` has a zero-length thrust axis")]
    ZeroAxis { name: String },
    #[error("pseudo-inverse failed: {0}")]
    Pinv(String),
}

/// A, B and PX4's normalised B.
#[derive(Debug, Clone, PartialEq)]
pub struct Mix {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub b_px: DMatrix<f64>,
}

impl Mix {
    /// PX4's 4-dof table: per rotor [roll, pitch, yaw, thrust], thrust upward positive.
    pub fn table(&self) -> Vec<[f64; 4]> {
        (0..self.b_px.nrows())
            .map(|i| {
                [
                    self.b_px[(i, 0)],
                    self.b_px[(i, 1)],
                    self.b_px[(i, 2)],
                    -self.b_px[(i, 5)],
                ]
            })
            .collect()
    }
}

/// The effectiveness matrix A (6 x N).
pub fn effectiveness(rotors: &[GeometryRotor]) -> Result<DMatrix<f64>, MixerError> {
    let mut a = DMatrix::zeros(6, rotors.len());
    for (i, r) in rotors.iter().enumerate() {
        let norm = r.axis.norm();
        if norm <= 0.0 || !norm.is_finite() {
            return Err(MixerError::ZeroAxis {
                name: r.name.clone(),
            });
        }
        let ax = r.axis / norm;
        let d = match r.direction {
            Spin::Ccw => 1.0,
            Spin::Cw => -1.0,
        };
        let torque = r.position.cross(&ax) * r.ct - ax * (r.cm * d);
        let force = ax * r.ct;
        for k in 0..3 {
            a[(k, i)] = torque[k];
            a[(k + 3, i)] = force[k];
        }
    }
    Ok(a)
}

/// PX4's normalisation of a mix matrix B (N x 6).
pub fn normalize_px4(b: &DMatrix<f64>) -> DMatrix<f64> {
    let n = b.nrows();
    let col_norm = |j: usize| b.column(j).norm();
    let col_max = |j: usize| b.column(j).iter().fold(0.0, |m: f64, v| m.max(v.abs()));
    let rp = col_norm(0).max(col_norm(1)) / (n as f64 / 2.0).sqrt();
    let xy = col_max(3).max(col_max(4));
    let nonzero_z = b.column(5).iter().filter(|v| **v != 0.0).count();
    let z = if nonzero_z == 0 {
        0.0
    } else {
        -b.column(5).sum() / nonzero_z as f64
    };
    let mut scale = [rp, rp, col_max(2), xy, xy, z];
    for s in &mut scale {
        if s.abs() < 1e-3 {
            *s = 1.0;
        }
    }
    let mut out = b.clone();
    for j in 0..6 {
        for i in 0..n {
            out[(i, j)] /= scale[j];
        }
    }
    out
}

/// A, B = pinv(A) and the PX4-normalised B for a geometry.
pub fn mix(rotors: &[GeometryRotor]) -> Result<Mix, MixerError> {
    if rotors.is_empty() {
        return Err(MixerError::Empty);
    }
    let a = effectiveness(rotors)?;
    // numpy's pinv cuts singular values below 1e-15 x the largest; the same here.
    let smax = a.singular_values().max();
    let b = a
        .clone()
        .pseudo_inverse(1e-15 * smax.max(f64::MIN_POSITIVE))
        .map_err(|e| MixerError::Pinv(e.to_string()))?;
    let b_px = normalize_px4(&b);
    Ok(Mix { a, b, b_px })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotor(name: &str, x: f64, y: f64, direction: Spin) -> GeometryRotor {
        GeometryRotor {
            name: name.into(),
            position: Vector3::new(x, y, 0.0),
            axis: Vector3::new(0.0, 0.0, -1.0),
            direction,
            ct: 1.0,
            cm: 0.05,
        }
    }

    fn close(got: [f64; 4], want: [f64; 4]) -> bool {
        got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-6)
    }

    /// PX4's quad X (`quad_x.toml`): front right CCW, rear left CCW, front left CW, rear right
    /// CW, at (±0.707107, ±0.707107), Ct = 1, Cm = 0.05.
    ///
    /// By hand: with axis (0, 0, −1), p × a = (−y, x, 0), so the roll row of A is −y =
    /// (−s, s, s, −s) with s = 0.707107, the pitch row x = (s, −s, s, −s), the yaw row −Cm·a_z·d =
    /// Cm·d = (0.05, 0.05, −0.05, −0.05), the z row (−1, −1, −1, −1); x and y rows are zero. The
    /// rows are orthogonal, so pinv(A) = Aᵀ·diag(1/|row|²): roll column −y/2 = ∓0.353553, yaw
    /// column d·0.05/0.01 = ±5, z column −1/4. PX4's scales: roll/pitch
    /// |col|/sqrt(4/2) = 0.707107/1.414214 = 0.5, yaw 5, z −(−1)/4 = 0.25. Normalised rows:
    /// (∓0.707107, ±0.707107, ±1, thrust −(−0.25/0.25) = 1) — PX4's `_config_quad_x` table.
    #[test]
    fn the_mixer_matches_the_hand_worked_quad_x() {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let rotors = [
            rotor("front_right", s, s, Spin::Ccw),
            rotor("rear_left", -s, -s, Spin::Ccw),
            rotor("front_left", s, -s, Spin::Cw),
            rotor("rear_right", -s, s, Spin::Cw),
        ];
        let t = mix(&rotors).unwrap().table();
        let want = [
            [-s, s, 1.0, 1.0],
            [s, -s, 1.0, 1.0],
            [s, s, -1.0, 1.0],
            [-s, -s, -1.0, 1.0],
        ];
        for (got, want) in t.into_iter().zip(want) {
            assert!(close(got, want), "{got:?} != {want:?}");
        }
    }

    /// PX4's hexa X (`hexa_x.toml`): rotors on the unit circle at bearings 90° (CW), 270° (CCW),
    /// 330° (CW), 150° (CCW), 30° (CCW), 210° (CW), position (cos θ, sin θ).
    ///
    /// By hand: roll row −sin θ, pitch row cos θ, yaw row 0.05·d, z row −1, again orthogonal
    /// (Σ sin²θ = Σ cos²θ = 3, Σ sin θ cos θ = 0, Σ d = 0). pinv columns: roll −sin θ/3, pitch
    /// cos θ/3 (norms sqrt(3)/3 each), yaw d·0.05/(6·0.0025) = d·3.333, z −1/6. Scales: roll and
    /// pitch (sqrt(3)/3)/sqrt(6/2) = 1/3, yaw 3.333, z 1/6. Normalised: (−sin θ, cos θ, d, 1),
    /// e.g. the 90° rotor (−1, 0, −1, 1) and the 330° rotor (0.5, 0.866025, −1, 1).
    #[test]
    fn the_mixer_matches_the_hand_worked_hexa_x() {
        let bearings = [
            (90.0, Spin::Cw),
            (270.0, Spin::Ccw),
            (330.0, Spin::Cw),
            (150.0, Spin::Ccw),
            (30.0, Spin::Ccw),
            (210.0, Spin::Cw),
        ];
        let rotors: Vec<GeometryRotor> = bearings
            .iter()
            .map(|(deg, d)| {
                let t: f64 = f64::to_radians(*deg);
                rotor("r", t.cos(), t.sin(), *d)
            })
            .collect();
        let table = mix(&rotors).unwrap().table();
        let want = [
            [-1.0, 0.0, -1.0, 1.0],
            [1.0, 0.0, 1.0, 1.0],
            [0.5, 0.866025, -1.0, 1.0],
            [-0.5, -0.866025, 1.0, 1.0],
            [-0.5, 0.866025, 1.0, 1.0],
            [0.5, -0.866025, -1.0, 1.0],
        ];
        for (got, want) in table.into_iter().zip(want) {
            assert!(close(got, want), "{got:?} != {want:?}");
        }
    }

    #[test]
    fn a_zero_axis_is_refused() {
        let mut r = rotor("bad", 1.0, 0.0, Spin::Cw);
        r.axis = Vector3::zeros();
        assert!(matches!(mix(&[r]), Err(MixerError::ZeroAxis { .. })));
        assert!(matches!(mix(&[]), Err(MixerError::Empty)));
    }
}
