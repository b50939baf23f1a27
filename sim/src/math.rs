//! Small numerical building blocks shared by the dynamics, the sensors and the controllers: a
//! seeded Gaussian source, PX4's second-order Butterworth low-pass (the filter PX4 applies to the
//! gyro and to its derivative), a first-order low-pass, and quaternion helpers in PX4's
//! conventions (Hamilton, body → NED).
//!
//! Everything here is deterministic: the random source is ChaCha8 from a seed, and no result
//! depends on iteration order of a hash map or on the wall clock.

use nalgebra::{UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use std::f64::consts::PI;

/// Standard gravity, m/s² (PX4's `CONSTANTS_ONE_G`).
pub const ONE_G: f64 = 9.806_65;

/// A seeded source of uniform and normal variates.
#[derive(Debug, Clone)]
pub struct Noise {
    rng: ChaCha8Rng,
    /// The second value of the last Box–Muller pair, kept so every draw costs one half-pair.
    spare: Option<f64>,
}

impl Noise {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            spare: None,
        }
    }

    /// Uniform in [0, 1): the top 53 bits of one 64-bit draw.
    pub fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        // 1 - u keeps the logarithm's argument in (0, 1].
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    pub fn normal3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(
            self.normal() * sigma,
            self.normal() * sigma,
            self.normal() * sigma,
        )
    }
}

/// PX4's `math::LowPassFilter2p`: a second-order Butterworth biquad, direct form II, designed by
/// the bilinear transform. A cutoff of zero or at/above Nyquist disables it (output = input), as
/// in PX4.
#[derive(Debug, Clone, Copy)]
pub struct LowPass2p {
    b: [f64; 3],
    a: [f64; 2],
    delay: [Vector3<f64>; 2],
    enabled: bool,
    initialised: bool,
}

impl LowPass2p {
    pub fn new(sample_hz: f64, cutoff_hz: f64) -> Self {
        let mut f = Self {
            b: [1.0, 0.0, 0.0],
            a: [0.0, 0.0],
            delay: [Vector3::zeros(); 2],
            enabled: false,
            initialised: false,
        };
        if cutoff_hz > 0.0 && sample_hz > 0.0 && cutoff_hz < 0.5 * sample_hz {
            let fr = sample_hz / cutoff_hz;
            let ohm = (PI / fr).tan();
            let c = 1.0 + 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm;
            let b0 = ohm * ohm / c;
            f.b = [b0, 2.0 * b0, b0];
            f.a = [
                2.0 * (ohm * ohm - 1.0) / c,
                (1.0 - 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm) / c,
            ];
            f.enabled = true;
        }
        f
    }

    pub fn apply(&mut self, x: Vector3<f64>) -> Vector3<f64> {
        if !self.enabled {
            return x;
        }
        if !self.initialised {
            // Start at steady state on the first sample, as PX4's reset(sample) does.
            let dval = x / (self.b[0] + self.b[1] + self.b[2]);
            self.delay = [dval, dval];
            self.initialised = true;
        }
        let d0 = x - self.delay[0] * self.a[0] - self.delay[1] * self.a[1];
        let y = d0 * self.b[0] + self.delay[0] * self.b[1] + self.delay[1] * self.b[2];
        self.delay[1] = self.delay[0];
        self.delay[0] = d0;
        y
    }

    pub fn reset(&mut self) {
        self.initialised = false;
    }
}

/// A first-order low-pass (PX4's `AlphaFilter` with alpha from a cutoff).
#[derive(Debug, Clone, Copy)]
pub struct LowPass1 {
    alpha: f64,
    state: Option<Vector3<f64>>,
}

impl LowPass1 {
    pub fn new(sample_hz: f64, cutoff_hz: f64) -> Self {
        let alpha = if cutoff_hz > 0.0 && sample_hz > 0.0 {
            let dt = 1.0 / sample_hz;
            let rc = 1.0 / (2.0 * PI * cutoff_hz);
            dt / (dt + rc)
        } else {
            1.0
        };
        Self { alpha, state: None }
    }

    pub fn apply(&mut self, x: Vector3<f64>) -> Vector3<f64> {
        let y = match self.state {
            None => x,
            Some(s) => s + (x - s) * self.alpha,
        };
        self.state = Some(y);
        y
    }

    pub fn reset(&mut self) {
        self.state = None;
    }
}

/// Yaw (rotation about NED down) of a body → NED attitude, radians in (-π, π].
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Wrap an angle to (-π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let mut r = (a + PI) % (2.0 * PI);
    if r < 0.0 {
        r += 2.0 * PI;
    }
    r - PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_sequence() {
        let mut a = Noise::new(7);
        let mut b = Noise::new(7);
        for _ in 0..100 {
            assert_eq!(a.normal().to_bits(), b.normal().to_bits());
        }
    }

    #[test]
    fn normal_variates_have_unit_variance() {
        let mut n = Noise::new(1);
        let k = 20_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..k {
            let x = n.normal();
            s += x;
            s2 += x * x;
        }
        let mean = s / k as f64;
        let var = s2 / k as f64 - mean * mean;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
    }

    #[test]
    fn the_butterworth_filter_passes_dc_and_attenuates_above_cutoff() {
        let mut f = LowPass2p::new(1000.0, 30.0);
        let mut y = Vector3::zeros();
        for _ in 0..500 {
            y = f.apply(Vector3::new(1.0, 1.0, 1.0));
        }
        assert!((y.x - 1.0).abs() < 1e-9);
        let mut f = LowPass2p::new(1000.0, 30.0);
        let mut peak: f64 = 0.0;
        for i in 0..2000 {
            let x = (2.0 * PI * 200.0 * i as f64 / 1000.0).sin();
            let y = f.apply(Vector3::new(x, 0.0, 0.0));
            if i > 1000 {
                peak = peak.max(y.x.abs());
            }
        }
        // A second-order filter is -40 dB/decade: at 200 Hz vs 30 Hz about 1/44.
        assert!(peak < 0.05, "200 Hz gain {peak}");
    }

    #[test]
    fn yaw_is_recovered_from_a_pure_heading_rotation() {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 1.2);
        assert!((yaw_of(&q) - 1.2).abs() < 1e-12);
        assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    }
}
