//! What the tuner drives: a loop closed by a proportional gain around some plant, excited by a
//! short setpoint pulse, returning the free response after it. Two implementations: the drone on
//! the one-axis rig ([`crate::tune::rig::Rig`]) and [`LinearPlant`], a known linear plant with
//! dead time whose ultimate gain is known in closed form, which is how the detector is tested.

/// The excitation of one trial: the setpoint is `amplitude` for `pulse_s`, then 0 while the
/// response is recorded for `record_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excitation {
    pub amplitude: f64,
    pub pulse_s: f64,
    pub record_s: f64,
}

/// The response of one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Sample interval of `samples`, s.
    pub dt_s: f64,
    /// The measured output after the pulse ended.
    pub samples: Vec<f64>,
    /// Whether an actuator hit a limit (or the state blew up) during the trial.
    pub saturated: bool,
}

/// A loop the tuner can close with a proportional gain.
pub trait LoopPlant {
    /// Run one trial from rest with the P-only controller `u = kp·(setpoint − y)`.
    fn trial(&mut self, kp: f64, excitation: &Excitation) -> Trace;
}

/// `G(s) = K·e^(−L·s) / (s^m·(τ·s + 1))` with m = 0 (first order plus dead time) or m = 1
/// (an integrator, a lag and dead time: the shape of a rate loop on a rig), simulated with a fine
/// fixed step; the controller samples every step and holds its output (the hold adds dt/2 of delay,
/// negligible at the default 20 µs).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearPlant {
    pub gain: f64,
    pub lag_s: f64,
    pub delay_s: f64,
    pub integrating: bool,
    pub dt_s: f64,
    /// |u| beyond this counts as actuator saturation (the actuator is clipped there).
    pub u_limit: f64,
}

impl LinearPlant {
    pub fn new(gain: f64, lag_s: f64, delay_s: f64, integrating: bool) -> Self {
        Self {
            gain,
            lag_s,
            delay_s,
            integrating,
            dt_s: 2e-5,
            u_limit: 1e6,
        }
    }

    fn phase(&self, w: f64) -> f64 {
        let int = if self.integrating {
            std::f64::consts::FRAC_PI_2
        } else {
            0.0
        };
        -int - (w * self.lag_s).atan() - w * self.delay_s
    }

    fn magnitude(&self, w: f64) -> f64 {
        let int = if self.integrating { w } else { 1.0 };
        self.gain / (int * (1.0 + (w * self.lag_s).powi(2)).sqrt())
    }

    /// The ultimate gain and period from the Nyquist condition arg G(jω) = −π, |Ku·G(jω)| = 1
    /// (the phase is monotonic in ω, so bisection finds the one crossing to machine precision).
    pub fn ultimate(&self) -> Option<(f64, f64)> {
        if !(self.delay_s > 0.0 || (self.integrating && self.lag_s > 0.0)) {
            return None;
        }
        let (mut lo, mut hi) = (1e-9, 1.0);
        while self.phase(hi) > -std::f64::consts::PI {
            hi *= 2.0;
            if hi > 1e12 {
                return None;
            }
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if self.phase(mid) > -std::f64::consts::PI {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let w = 0.5 * (lo + hi);
        Some((1.0 / self.magnitude(w), 2.0 * std::f64::consts::PI / w))
    }
}

impl LoopPlant for LinearPlant {
    fn trial(&mut self, kp: f64, excitation: &Excitation) -> Trace {
        let dt = self.dt_s.max(1e-7);
        let delay_n = (self.delay_s.max(0.0) / dt).round() as usize;
        let mut line = std::collections::VecDeque::from(vec![0.0; delay_n]);
        let alpha = if self.lag_s > 0.0 {
            (-dt / self.lag_s).exp()
        } else {
            0.0
        };
        let (mut x, mut y) = (0.0, 0.0);
        let pulse_n = (excitation.pulse_s.max(0.0) / dt).round() as usize;
        let record_n = (excitation.record_s.max(0.0) / dt).round() as usize;
        // Record at most ~20 k samples: decimate the fine integration step.
        let decimate = (record_n / 20_000).max(1);
        let mut samples = Vec::with_capacity(record_n / decimate + 1);
        let mut saturated = false;
        for k in 0..pulse_n + record_n {
            let sp = if k < pulse_n {
                excitation.amplitude
            } else {
                0.0
            };
            let mut u = kp * (sp - y);
            if u.abs() > self.u_limit {
                saturated = true;
                u = u.clamp(-self.u_limit, self.u_limit);
            }
            line.push_back(u);
            let ud = line.pop_front().unwrap_or(u);
            // The lag with its input held over the step (exact), then the integrator (trapezoid).
            let x_next = alpha * x + (1.0 - alpha) * self.gain * ud;
            if self.integrating {
                y += 0.5 * (x + x_next) * dt;
            } else {
                y = x_next;
            }
            x = x_next;
            if !y.is_finite() {
                saturated = true;
                break;
            }
            if k >= pulse_n && (k - pulse_n).is_multiple_of(decimate) {
                samples.push(y);
            }
        }
        Trace {
            dt_s: dt * decimate as f64,
            samples,
            saturated,
        }
    }
}
