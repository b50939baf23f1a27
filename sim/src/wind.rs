//! Wind: a steady mean plus gusts.
//!
//! Gusts are a first-order Gauss–Markov (Ornstein–Uhlenbeck) process per NED axis, updated once
//! per physics step with the exact discretisation, so the wind is constant across the four RK4
//! stages of a step and the whole run is reproducible from the seed. The process's standard
//! deviation is a third of the configured peak gust and the sample is clipped at the peak, so
//! "gusts up to 9 km/h" (the paper's outdoor day, §IV.B) means `peak_gust_m_s = 2.5`.
//!
//! Known limits: no spatial structure (the whole airframe sees one wind vector), no vertical
//! shear, no Dryden/von Kármán spectrum shaping beyond the first-order filter.

use crate::math::Noise;
use nalgebra::Vector3;

/// Wind configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct WindConfig {
    /// Steady wind, NED, m/s (the velocity of the air, so "from SW" is +N +E).
    pub mean_ned_m_s: Vector3<f64>,
    /// Peak gust magnitude per axis, m/s (0 disables gusts).
    pub peak_gust_m_s: f64,
    /// Correlation time of the gust process, seconds.
    pub correlation_time_s: f64,
    /// Vertical gusts as a fraction of horizontal ones (near the ground they are weaker).
    pub vertical_fraction: f64,
}

impl WindConfig {
    /// Still air.
    pub fn calm() -> Self {
        Self {
            mean_ned_m_s: Vector3::zeros(),
            peak_gust_m_s: 0.0,
            correlation_time_s: 2.0,
            vertical_fraction: 0.3,
        }
    }

    /// The paper's outdoor day: calm wind with gusts up to 9 km/h (2.5 m/s) from the south-west.
    pub fn paper_outdoor_day() -> Self {
        // 9 km/h = 2.5 m/s; a light mean of 1 m/s blowing towards the north-east.
        let towards_ne = Vector3::new(1.0, 1.0, 0.0).normalize();
        Self {
            mean_ned_m_s: towards_ne * 1.0,
            peak_gust_m_s: 2.5,
            correlation_time_s: 2.0,
            vertical_fraction: 0.3,
        }
    }
}

/// The wind process.
#[derive(Debug, Clone)]
pub struct Wind {
    config: WindConfig,
    gust: Vector3<f64>,
    noise: Noise,
}

impl Wind {
    pub fn new(config: WindConfig, seed: u64) -> Self {
        Self {
            config,
            gust: Vector3::zeros(),
            noise: Noise::new(seed),
        }
    }

    /// The air velocity now, NED, m/s.
    pub fn velocity(&self) -> Vector3<f64> {
        self.config.mean_ned_m_s + self.gust
    }

    /// Advance the gust process by `dt` seconds.
    pub fn advance(&mut self, dt: f64) {
        let peak = self.config.peak_gust_m_s;
        if peak <= 0.0 || self.config.correlation_time_s <= 0.0 {
            return;
        }
        let sigma = peak / 3.0;
        let phi = (-dt / self.config.correlation_time_s).exp();
        let drive = sigma * (1.0 - phi * phi).sqrt();
        let scale = [1.0, 1.0, self.config.vertical_fraction];
        for (i, s) in scale.iter().enumerate() {
            let g = phi * self.gust[i] + drive * s * self.noise.normal();
            self.gust[i] = g.clamp(-peak * s, peak * s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gusts_stay_within_the_configured_peak() {
        let mut w = Wind::new(WindConfig::paper_outdoor_day(), 3);
        let mean = WindConfig::paper_outdoor_day().mean_ned_m_s;
        let mut max_dev: f64 = 0.0;
        for _ in 0..100_000 {
            w.advance(0.001);
            let d = w.velocity() - mean;
            max_dev = max_dev.max(d.x.abs()).max(d.y.abs());
        }
        assert!(
            max_dev <= 2.5 + 1e-12,
            "gust {max_dev} exceeds the 9 km/h peak"
        );
        assert!(max_dev > 0.5, "gusts should be noticeable, got {max_dev}");
    }

    #[test]
    fn calm_air_does_not_move() {
        let mut w = Wind::new(WindConfig::calm(), 3);
        w.advance(1.0);
        assert_eq!(w.velocity(), Vector3::zeros());
    }
}
