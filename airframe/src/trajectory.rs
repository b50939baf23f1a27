//! The paper's indoor trajectory (Table 2): take-off to 2 m in 5 s, hold 5 s, one loop of a 3D
//! Lissajous "eight with a single crossing" inside a 4 × 2 × 2 m volume in 40 s with the heading
//! tangent to the curve, hold 5 s, land 5 s.
//!
//! It owns the closed-form reference — position, velocity, acceleration, yaw and yaw rate at any
//! time, all continuous, in PX4's local NED frame — and the geofence check of the whole flight
//! before anything is streamed. It is pure (no clock, no I/O): the offboard actor samples it at
//! its stream rate, the simulator and the post-flight analysis sample it too.
//!
//! The curve. The paper gives the volume and the single crossing, not the formula; parcelgcs
//! uses the 1:2:3 Lissajous `x = A sin θ`, `y = B sin 2θ`, `z = C sin 3θ` about the hold point.
//! Its XY shadow is a figure eight; the only pair of phases that meet in 3D is θ = 0 and θ = π
//! (x equal forces θ₂ = π − θ₁, then y equal forces sin 2θ₁ = 0, and z(0) = z(π)), so the loop
//! crosses itself once, at the hold point where it starts and ends. The phase θ runs 0 → 2π
//! along a time warp whose rate ramps up and down smoothly over [`Table2::ramp_s`] at each end,
//! so velocity and acceleration are zero where the loop joins the holds (no step in the
//! feed-forward). The heading follows the geometric tangent `atan2(y′(θ), x′(θ))`, which is
//! defined everywhere on this curve (x′ and y′ never vanish together), even while the phase
//! rate is zero; take-off turns the vehicle smoothly from its initial heading to the loop's
//! starting tangent so yaw is continuous as well.
//!
//! Known limits: jerk steps at the ends of the ramps (acceleration is continuous, its derivative
//! is not); yaw is reported wrapped to (−π, π], so "continuous" means continuous on the circle.

use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// The parameters of a Table 2 flight. Durations in seconds, lengths in metres, NED frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Table2 {
    /// Where the flight starts and lands (the paper's local position [0, 0, 0]), NED metres.
    pub origin_ned_m: [f64; 3],
    /// Take-off altitude above the origin (paper: 2 m).
    pub altitude_m: f64,
    /// Step 1, take-off (paper: 5 s).
    pub takeoff_s: f64,
    /// Step 2, hold before the loop (paper: 5 s).
    pub hold_before_s: f64,
    /// Step 3, one loop of the Lissajous eight (paper: 40 s).
    pub lissajous_s: f64,
    /// Step 4, hold after the loop, 2 m above home (paper: 5 s).
    pub hold_after_s: f64,
    /// Step 5, land (paper: 5 s).
    pub land_s: f64,
    /// Half-extents of the loop along North, East and Down: the defaults fill the paper's
    /// 4 × 2 m footprint and use ±0.5 m of its 2 m height (the paper gives the box, not the
    /// vertical amplitude; ±0.5 m keeps the loop clear of the floor with margin).
    pub amplitude_m: [f64; 3],
    /// Duration of the smooth speed-up at the loop's start and slow-down at its end. 4 s is a
    /// choice: long enough that the peak acceleration stays under 1 m/s² on the default loop.
    pub ramp_s: f64,
    /// The vehicle's heading on the ground, rad from North towards East.
    pub initial_yaw_rad: f64,
}

impl Default for Table2 {
    fn default() -> Self {
        Self {
            origin_ned_m: [0.0, 0.0, 0.0],
            altitude_m: 2.0,
            takeoff_s: 5.0,
            hold_before_s: 5.0,
            lissajous_s: 40.0,
            hold_after_s: 5.0,
            land_s: 5.0,
            amplitude_m: [2.0, 1.0, 0.5],
            ramp_s: 4.0,
            initial_yaw_rad: 0.0,
        }
    }
}

/// Which step of Table 2 a time falls in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Before the flight's time zero: on the ground at the origin.
    Ground,
    Takeoff,
    HoldBefore,
    Lissajous,
    HoldAfter,
    Land,
    /// After the landing: on the ground at the origin.
    Done,
}

impl Phase {
    /// The name used on the bus and in logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Ground => "ground",
            Phase::Takeoff => "takeoff",
            Phase::HoldBefore => "hold_before",
            Phase::Lissajous => "lissajous",
            Phase::HoldAfter => "hold_after",
            Phase::Land => "land",
            Phase::Done => "done",
        }
    }
}

/// One sample of the reference: what SET_POSITION_TARGET_LOCAL_NED carries.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Setpoint {
    /// Flight time, s from the start of the take-off.
    pub t_s: f64,
    pub phase: Phase,
    pub position_ned_m: [f64; 3],
    pub velocity_ned_m_s: [f64; 3],
    pub acceleration_ned_m_s2: [f64; 3],
    /// Wrapped to (−π, π].
    pub yaw_rad: f64,
    pub yaw_rate_rad_s: f64,
}

/// Why a parameter set does not make a flyable trajectory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("{field} must be finite and positive, got {value}")]
    NotPositive { field: &'static str, value: f64 },
    #[error("{field} must be finite and not negative, got {value}")]
    Negative { field: &'static str, value: f64 },
    #[error("{field} must be finite, got {value}")]
    NotFinite { field: &'static str, value: f64 },
    #[error("ramp_s ({ramp_s} s) must be at most half of lissajous_s ({lissajous_s} s)")]
    RampTooLong { ramp_s: f64, lissajous_s: f64 },
}

/// The Table 2 reference, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trajectory {
    p: Table2,
    /// Phase rate in the constant-rate middle of the loop, rad/s.
    w: f64,
    /// Heading at the loop's start (and end): its tangent at θ = 0.
    loop_yaw: f64,
}

/// Minimum-jerk blend 10u³ − 15u⁴ + 6u⁵ and its first two derivatives in u (zero velocity and
/// acceleration at both ends: the classic take-off/landing profile).
fn quintic(u: f64) -> (f64, f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let u2 = u * u;
    let u3 = u2 * u;
    (
        u3 * (10.0 - 15.0 * u + 6.0 * u2),
        30.0 * u2 * (1.0 - u) * (1.0 - u),
        60.0 * u * (1.0 - u) * (1.0 - 2.0 * u),
    )
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

impl Trajectory {
    pub fn new(p: Table2) -> Result<Self, TrajectoryError> {
        for (field, value) in [
            ("altitude_m", p.altitude_m),
            ("takeoff_s", p.takeoff_s),
            ("lissajous_s", p.lissajous_s),
            ("land_s", p.land_s),
            ("ramp_s", p.ramp_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(TrajectoryError::NotPositive { field, value });
            }
        }
        for (field, value) in [
            ("hold_before_s", p.hold_before_s),
            ("hold_after_s", p.hold_after_s),
            ("amplitude_m[0]", p.amplitude_m[0]),
            ("amplitude_m[1]", p.amplitude_m[1]),
            ("amplitude_m[2]", p.amplitude_m[2]),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(TrajectoryError::Negative { field, value });
            }
        }
        for (field, value) in [
            ("origin_ned_m[0]", p.origin_ned_m[0]),
            ("origin_ned_m[1]", p.origin_ned_m[1]),
            ("origin_ned_m[2]", p.origin_ned_m[2]),
            ("initial_yaw_rad", p.initial_yaw_rad),
        ] {
            if !value.is_finite() {
                return Err(TrajectoryError::NotFinite { field, value });
            }
        }
        if p.ramp_s > p.lissajous_s / 2.0 {
            return Err(TrajectoryError::RampTooLong {
                ramp_s: p.ramp_s,
                lissajous_s: p.lissajous_s,
            });
        }
        // The ramps each cover half of what a constant rate would: θ(T) = w (T − r) = 2π.
        let w = TAU / (p.lissajous_s - p.ramp_s);
        let mut t = Self {
            p,
            w,
            loop_yaw: 0.0,
        };
        let (d1, _) = t.curve_derivs(0.0);
        t.loop_yaw = Self::tangent_yaw(d1, p.initial_yaw_rad);
        Ok(t)
    }

    pub fn params(&self) -> &Table2 {
        &self.p
    }

    /// Start of the loop, s of flight time (the paper's alignment point).
    pub fn lissajous_start_s(&self) -> f64 {
        self.p.takeoff_s + self.p.hold_before_s
    }

    /// End of the loop, s of flight time.
    pub fn lissajous_end_s(&self) -> f64 {
        self.lissajous_start_s() + self.p.lissajous_s
    }

    /// Start of the landing, s of flight time.
    pub fn land_start_s(&self) -> f64 {
        self.lissajous_end_s() + self.p.hold_after_s
    }

    /// Total flight time, take-off to touch-down (paper: 60 s).
    pub fn duration_s(&self) -> f64 {
        self.land_start_s() + self.p.land_s
    }

    /// The step of Table 2 at flight time `t_s`.
    pub fn phase_at(&self, t_s: f64) -> Phase {
        if t_s < 0.0 {
            Phase::Ground
        } else if t_s < self.p.takeoff_s {
            Phase::Takeoff
        } else if t_s < self.lissajous_start_s() {
            Phase::HoldBefore
        } else if t_s < self.lissajous_end_s() {
            Phase::Lissajous
        } else if t_s < self.land_start_s() {
            Phase::HoldAfter
        } else if t_s < self.duration_s() {
            Phase::Land
        } else {
            Phase::Done
        }
    }

    /// The loop's phase θ and its first two time derivatives at loop time τ ∈ [0, T].
    fn warp(&self, tau: f64) -> (f64, f64, f64) {
        let (tt, r, w) = (self.p.lissajous_s, self.p.ramp_s, self.w);
        let tau = tau.clamp(0.0, tt);
        // Rate profile: w·s(τ/r) on the ramp with s = 3u² − 2u³, so θ'' = w s'(u)/r is
        // continuous and zero at both ends of each ramp. ∫s = u³ − u⁴/2.
        let ramp = |u: f64| {
            let u = u.clamp(0.0, 1.0);
            let s = u * u * (3.0 - 2.0 * u);
            let ds = 6.0 * u * (1.0 - u);
            let int = u * u * u - 0.5 * u * u * u * u;
            (int, s, ds)
        };
        if tau < r {
            let (int, s, ds) = ramp(tau / r);
            (w * r * int, w * s, w * ds / r)
        } else if tau > tt - r {
            let (int, s, ds) = ramp((tt - tau) / r);
            (TAU - w * r * int, w * s, -w * ds / r)
        } else {
            (w * (0.5 * r + (tau - r)), w, 0.0)
        }
    }

    /// Offset from the hold point and its θ-derivatives: (p, p′, p″) with p in NED (z is the
    /// Down component, so the loop's +C sin 3θ "up" becomes −C sin 3θ).
    fn curve(&self, th: f64) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let [a, b, c] = self.p.amplitude_m;
        let (s1, c1) = th.sin_cos();
        let (s2, c2) = (2.0 * th).sin_cos();
        let (s3, c3) = (3.0 * th).sin_cos();
        (
            [a * s1, b * s2, -c * s3],
            [a * c1, 2.0 * b * c2, -3.0 * c * c3],
            [-a * s1, -4.0 * b * s2, 9.0 * c * s3],
        )
    }

    fn curve_derivs(&self, th: f64) -> ([f64; 3], [f64; 3]) {
        let (_, d1, d2) = self.curve(th);
        (d1, d2)
    }

    /// Heading of the horizontal tangent; `fallback` where the tangent has no horizontal part
    /// (only possible with a zero North and East amplitude).
    fn tangent_yaw(d1: [f64; 3], fallback: f64) -> f64 {
        if d1[0].hypot(d1[1]) > 1e-12 {
            d1[1].atan2(d1[0])
        } else {
            wrap_pi(fallback)
        }
    }

    fn hold_point(&self) -> [f64; 3] {
        let o = self.p.origin_ned_m;
        [o[0], o[1], o[2] - self.p.altitude_m]
    }

    /// The reference at flight time `t_s` (any finite time; before 0 and after the end it is
    /// the vehicle at rest on the origin).
    pub fn sample(&self, t_s: f64) -> Setpoint {
        let phase = self.phase_at(t_s);
        let o = self.p.origin_ned_m;
        let hold = self.hold_point();
        let h = self.p.altitude_m;
        let rest = |pos: [f64; 3], yaw: f64| Setpoint {
            t_s,
            phase,
            position_ned_m: pos,
            velocity_ned_m_s: [0.0; 3],
            acceleration_ned_m_s2: [0.0; 3],
            yaw_rad: wrap_pi(yaw),
            yaw_rate_rad_s: 0.0,
        };
        match phase {
            Phase::Ground => rest(o, self.p.initial_yaw_rad),
            Phase::Done => rest(o, self.loop_yaw),
            Phase::HoldBefore | Phase::HoldAfter => rest(hold, self.loop_yaw),
            Phase::Takeoff | Phase::Land => {
                let (u, dur, up) = if phase == Phase::Takeoff {
                    (t_s / self.p.takeoff_s, self.p.takeoff_s, 1.0)
                } else {
                    (
                        (t_s - self.land_start_s()) / self.p.land_s,
                        self.p.land_s,
                        -1.0,
                    )
                };
                let (q, dq, ddq) = quintic(u);
                // Take-off climbs 0 → h, landing descends h → 0 (NED: Down is negative up).
                let (alt, v, a) = if up > 0.0 {
                    (h * q, h * dq / dur, h * ddq / (dur * dur))
                } else {
                    (h * (1.0 - q), -h * dq / dur, -h * ddq / (dur * dur))
                };
                let (yaw, yaw_rate) = if phase == Phase::Takeoff {
                    let dyaw = wrap_pi(self.loop_yaw - self.p.initial_yaw_rad);
                    (self.p.initial_yaw_rad + dyaw * q, dyaw * dq / dur)
                } else {
                    (self.loop_yaw, 0.0)
                };
                Setpoint {
                    t_s,
                    phase,
                    position_ned_m: [o[0], o[1], o[2] - alt],
                    velocity_ned_m_s: [0.0, 0.0, -v],
                    acceleration_ned_m_s2: [0.0, 0.0, -a],
                    yaw_rad: wrap_pi(yaw),
                    yaw_rate_rad_s: yaw_rate,
                }
            }
            Phase::Lissajous => {
                let (th, dth, ddth) = self.warp(t_s - self.lissajous_start_s());
                let (p, d1, d2) = self.curve(th);
                let mut pos = [0.0; 3];
                let mut vel = [0.0; 3];
                let mut acc = [0.0; 3];
                for i in 0..3 {
                    pos[i] = hold[i] + p[i];
                    vel[i] = d1[i] * dth;
                    acc[i] = d2[i] * dth * dth + d1[i] * ddth;
                }
                let yaw = Self::tangent_yaw(d1, self.loop_yaw);
                let n2 = d1[0] * d1[0] + d1[1] * d1[1];
                let yaw_rate = if n2 > 1e-12 {
                    (d1[0] * d2[1] - d1[1] * d2[0]) / n2 * dth
                } else {
                    0.0
                };
                Setpoint {
                    t_s,
                    phase,
                    position_ned_m: pos,
                    velocity_ned_m_s: vel,
                    acceleration_ned_m_s2: acc,
                    yaw_rad: yaw,
                    yaw_rate_rad_s: yaw_rate,
                }
            }
        }
    }

    /// The axis-aligned box the whole flight occupies, sampled every `step_s` (plus the end).
    pub fn bounds(&self, step_s: f64) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for s in self.samples(step_s) {
            for i in 0..3 {
                lo[i] = lo[i].min(s.position_ned_m[i]);
                hi[i] = hi[i].max(s.position_ned_m[i]);
            }
        }
        (lo, hi)
    }

    /// Samples from take-off to touch-down every `step_s` (clamped to at least 1 ms), plus the
    /// final point.
    pub fn samples(&self, step_s: f64) -> impl Iterator<Item = Setpoint> + '_ {
        let step = if step_s.is_finite() {
            step_s.max(1e-3)
        } else {
            1e-3
        };
        let n = (self.duration_s() / step).ceil() as u64;
        (0..=n).map(move |k| self.sample((k as f64 * step).min(self.duration_s())))
    }
}

/// An axis-aligned box in the local NED frame the vehicle must stay inside.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geofence {
    pub min_ned_m: [f64; 3],
    pub max_ned_m: [f64; 3],
}

/// The first point of a trajectory outside its geofence.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "trajectory leaves the geofence at t = {t_s:.2} s ({phase:?}): position {position_ned_m:?} outside {min_ned_m:?}..{max_ned_m:?}"
)]
pub struct GeofenceError {
    pub t_s: f64,
    pub phase: Phase,
    pub position_ned_m: [f64; 3],
    pub min_ned_m: [f64; 3],
    pub max_ned_m: [f64; 3],
}

impl Geofence {
    /// Whether a point is inside (boundary included).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min_ned_m[i] && p[i] <= self.max_ned_m[i])
    }

    /// Checks the whole flight, sampled at `step_s` (the stream period is the natural choice:
    /// nothing between two streamed points is ever commanded).
    pub fn check(&self, traj: &Trajectory, step_s: f64) -> Result<(), GeofenceError> {
        match traj
            .samples(step_s)
            .find(|s| !self.contains(s.position_ned_m))
        {
            None => Ok(()),
            Some(s) => Err(GeofenceError {
                t_s: s.t_s,
                phase: s.phase,
                position_ned_m: s.position_ned_m,
                min_ned_m: self.min_ned_m,
                max_ned_m: self.max_ned_m,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table2() -> Trajectory {
        Trajectory::new(Table2::default()).unwrap()
    }

    fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    #[test]
    fn table_2_durations_add_up_to_the_papers_sixty_seconds() {
        let t = table2();
        assert_eq!(t.duration_s(), 60.0);
        assert_eq!(t.lissajous_start_s(), 10.0);
        assert_eq!(t.lissajous_end_s(), 50.0);
        assert_eq!(t.phase_at(-0.1), Phase::Ground);
        assert_eq!(t.phase_at(2.0), Phase::Takeoff);
        assert_eq!(t.phase_at(7.0), Phase::HoldBefore);
        assert_eq!(t.phase_at(30.0), Phase::Lissajous);
        assert_eq!(t.phase_at(52.0), Phase::HoldAfter);
        assert_eq!(t.phase_at(57.0), Phase::Land);
        assert_eq!(t.phase_at(60.0), Phase::Done);
    }

    #[test]
    fn the_loop_is_closed_after_exactly_one_period_and_starts_and_ends_at_the_hold_point() {
        let t = table2();
        let hold = [0.0, 0.0, -2.0];
        let a = t.sample(t.lissajous_start_s());
        let b = t.sample(t.lissajous_end_s() - 1e-9);
        assert!(
            dist(a.position_ned_m, hold) < 1e-9,
            "loop starts at the hold point"
        );
        assert!(
            dist(b.position_ned_m, hold) < 1e-6,
            "loop ends at the hold point: {b:?}"
        );
        // Half way through the constant-rate middle the phase is π: the crossing.
        let mid = t.sample(t.lissajous_start_s() + 20.0);
        assert!(
            dist(mid.position_ned_m, hold) < 1e-9,
            "θ = π at the loop's middle: {mid:?}"
        );
        // Take-off starts on the origin, landing ends there.
        assert!(dist(t.sample(0.0).position_ned_m, [0.0; 3]) < 1e-12);
        assert!(dist(t.sample(60.0).position_ned_m, [0.0; 3]) < 1e-12);
        assert!(dist(t.sample(t.land_start_s()).position_ned_m, hold) < 1e-12);
    }

    #[test]
    fn position_velocity_acceleration_and_yaw_are_continuous_at_every_phase_boundary() {
        let t = table2();
        let eps = 1e-7;
        for b in [0.0, 5.0, 10.0, 50.0, 55.0, 60.0] {
            let l = t.sample(b - eps);
            let r = t.sample(b + eps);
            for i in 0..3 {
                assert!(
                    (l.position_ned_m[i] - r.position_ned_m[i]).abs() < 1e-5,
                    "position at {b}"
                );
                assert!(
                    (l.velocity_ned_m_s[i] - r.velocity_ned_m_s[i]).abs() < 1e-5,
                    "velocity at {b}"
                );
                assert!(
                    (l.acceleration_ned_m_s2[i] - r.acceleration_ned_m_s2[i]).abs() < 1e-4,
                    "acceleration at {b}: {l:?} vs {r:?}"
                );
            }
            assert!(wrap_pi(l.yaw_rad - r.yaw_rad).abs() < 1e-5, "yaw at {b}");
            assert!(
                (l.yaw_rate_rad_s - r.yaw_rate_rad_s).abs() < 1e-4,
                "yaw rate at {b}"
            );
        }
    }

    #[test]
    fn velocity_acceleration_and_yaw_rate_are_the_derivatives_of_what_they_feed_forward() {
        let t = table2();
        let h = 1e-4;
        let mut k = 0.01;
        while k < 60.0 {
            let (m, c, p) = (t.sample(k - h), t.sample(k), t.sample(k + h));
            // Skip samples whose stencil straddles a phase boundary (one-sided there).
            if m.phase == p.phase {
                for i in 0..3 {
                    let v = (p.position_ned_m[i] - m.position_ned_m[i]) / (2.0 * h);
                    let a = (p.velocity_ned_m_s[i] - m.velocity_ned_m_s[i]) / (2.0 * h);
                    assert!(
                        (v - c.velocity_ned_m_s[i]).abs() < 1e-5,
                        "velocity at t = {k}"
                    );
                    assert!(
                        (a - c.acceleration_ned_m_s2[i]).abs() < 1e-4,
                        "acceleration at t = {k}"
                    );
                }
                let yr = wrap_pi(p.yaw_rad - m.yaw_rad) / (2.0 * h);
                assert!(
                    (yr - c.yaw_rate_rad_s).abs() < 1e-4,
                    "yaw rate at t = {k}: {yr} vs {c:?}"
                );
            }
            k += 0.0173;
        }
    }

    #[test]
    fn no_sample_jumps_between_two_consecutive_50_hz_points() {
        let t = table2();
        let dt = 0.02;
        let pts: Vec<Setpoint> = t.samples(dt).collect();
        let max_speed = pts
            .iter()
            .map(|s| dist(s.velocity_ned_m_s, [0.0; 3]))
            .fold(0.0, f64::max);
        for w in pts.windows(2) {
            let step = dist(w[0].position_ned_m, w[1].position_ned_m);
            assert!(
                step <= max_speed * dt * 1.001 + 1e-9,
                "a 20 ms step moved {step} m"
            );
            let dyaw = wrap_pi(w[1].yaw_rad - w[0].yaw_rad).abs();
            assert!(dyaw < 0.1, "yaw jumped {dyaw} rad at {}", w[0].t_s);
        }
    }

    #[test]
    fn the_loop_fits_the_papers_4_by_2_by_2_m_volume_and_the_flight_stays_in_its_fence() {
        let t = table2();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut k = t.lissajous_start_s();
        while k <= t.lissajous_end_s() {
            let p = t.sample(k).position_ned_m;
            for i in 0..3 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
            k += 0.005;
        }
        let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        assert!(
            ext[0] <= 4.0 + 1e-9 && ext[1] <= 2.0 + 1e-9 && ext[2] <= 2.0 + 1e-9,
            "extent {ext:?}"
        );
        // It uses the box: the eight spans the full footprint.
        assert!(ext[0] > 3.99 && ext[1] > 1.99, "extent {ext:?}");
        let (blo, bhi) = t.bounds(0.02);
        let fence = Geofence {
            min_ned_m: [-2.5, -1.5, -3.0],
            max_ned_m: [2.5, 1.5, 0.1],
        };
        assert_eq!(fence.check(&t, 0.02), Ok(()), "bounds {blo:?} {bhi:?}");
    }

    #[test]
    fn a_fence_smaller_than_the_loop_is_refused_with_the_first_point_outside() {
        let t = table2();
        let fence = Geofence {
            min_ned_m: [-1.5, -1.5, -3.0],
            max_ned_m: [1.5, 1.5, 0.1],
        };
        let err = fence.check(&t, 0.02).unwrap_err();
        assert_eq!(err.phase, Phase::Lissajous);
        assert!(err.position_ned_m[0].abs() > 1.5);
        // A fence with its floor above the ground refuses the take-off itself.
        let low = Geofence {
            min_ned_m: [-3.0, -3.0, -3.0],
            max_ned_m: [3.0, 3.0, -0.5],
        };
        assert_eq!(low.check(&t, 0.02).unwrap_err().phase, Phase::Takeoff);
    }

    /// Intersection of the XY segments p1p2 and p3p4, as the fraction along p1p2.
    fn seg_cross(p1: [f64; 3], p2: [f64; 3], p3: [f64; 3], p4: [f64; 3]) -> Option<f64> {
        let (d1x, d1y) = (p2[0] - p1[0], p2[1] - p1[1]);
        let (d2x, d2y) = (p4[0] - p3[0], p4[1] - p3[1]);
        let den = d1x * d2y - d1y * d2x;
        if den.abs() < 1e-15 {
            return None;
        }
        let (ex, ey) = (p3[0] - p1[0], p3[1] - p1[1]);
        let s = (ex * d2y - ey * d2x) / den;
        let u = (ex * d1y - ey * d1x) / den;
        ((0.0..1.0).contains(&s) && (0.0..1.0).contains(&u)).then_some(s)
    }

    #[test]
    fn the_eight_crosses_itself_exactly_once_and_in_3d_too() {
        let t = table2();
        // Sample the open loop (the closing point is the start again).
        let n = 2000;
        let pts: Vec<[f64; 3]> = (0..n)
            .map(|k| {
                t.sample(t.lissajous_start_s() + 40.0 * k as f64 / n as f64)
                    .position_ned_m
            })
            .collect();
        let mut crossings = Vec::new();
        for i in 0..n {
            for j in (i + 2)..n {
                if i == 0 && j == n - 1 {
                    continue; // adjacent across the closure
                }
                let (a, b) = (pts[i], pts[(i + 1) % n]);
                let (c, d) = (pts[j], pts[(j + 1) % n]);
                if let Some(s) = seg_cross(a, b, c, d) {
                    let za = a[2] + s * (b[2] - a[2]);
                    crossings.push((i, j, za, c[2]));
                }
            }
        }
        // The segment from the last sample back to the start touches the start point, where
        // the other branch passes: that intersection is the crossing seen from the closure, so
        // count distinct crossing points instead of segment pairs.
        assert!(!crossings.is_empty(), "the eight must cross itself");
        for &(i, j, za, zc) in &crossings {
            let p = pts[i];
            assert!(
                p[0].hypot(p[1]) < 0.02,
                "a crossing away from the centre at samples {i}, {j}: {p:?}"
            );
            assert!(
                (za - zc).abs() < 0.02,
                "the branches meet in 3D too (z {za} vs {zc})"
            );
        }
    }

    #[test]
    fn heading_is_tangent_to_the_curve_throughout_the_loop() {
        let t = table2();
        let mut k = t.lissajous_start_s() + 0.01;
        let mut checked = 0;
        while k < t.lissajous_end_s() {
            let s = t.sample(k);
            let v = s.velocity_ned_m_s;
            if v[0].hypot(v[1]) > 1e-3 {
                let tangent = v[1].atan2(v[0]);
                assert!(
                    wrap_pi(s.yaw_rad - tangent).abs() < 1e-9,
                    "yaw {} vs tangent {tangent} at {k}",
                    s.yaw_rad
                );
                checked += 1;
            }
            k += 0.05;
        }
        assert!(checked > 700, "checked {checked} samples");
        // Hold and landing keep the loop's start heading; take-off turns to it from the ground.
        assert!((t.sample(7.0).yaw_rad - t.sample(10.0).yaw_rad).abs() < 1e-12);
        assert!((t.sample(57.0).yaw_rad - t.sample(10.0).yaw_rad).abs() < 1e-12);
        assert!((t.sample(0.0).yaw_rad - 0.0).abs() < 1e-12);
        assert!((t.sample(7.0).yaw_rad - (2.0f64).atan2(2.0)).abs() < 1e-12);
    }

    #[test]
    fn a_shifted_origin_and_heading_move_the_whole_flight() {
        let p = Table2 {
            origin_ned_m: [1.0, -2.0, -0.3],
            initial_yaw_rad: 3.0,
            ..Table2::default()
        };
        let t = Trajectory::new(p).unwrap();
        let base = table2();
        for k in [3.0, 20.0, 33.3, 58.0] {
            let (a, b) = (t.sample(k).position_ned_m, base.sample(k).position_ned_m);
            assert!(dist(a, [b[0] + 1.0, b[1] - 2.0, b[2] - 0.3]) < 1e-12);
        }
        assert!((t.sample(0.0).yaw_rad - 3.0).abs() < 1e-12);
    }

    #[test]
    fn unflyable_parameters_are_refused_with_the_field_named() {
        let bad = Table2 {
            lissajous_s: 0.0,
            ..Table2::default()
        };
        assert!(matches!(
            Trajectory::new(bad),
            Err(TrajectoryError::NotPositive {
                field: "lissajous_s",
                ..
            })
        ));
        let bad = Table2 {
            amplitude_m: [2.0, f64::NAN, 0.5],
            ..Table2::default()
        };
        assert!(matches!(
            Trajectory::new(bad),
            Err(TrajectoryError::Negative {
                field: "amplitude_m[1]",
                ..
            })
        ));
        let bad = Table2 {
            ramp_s: 30.0,
            ..Table2::default()
        };
        assert!(matches!(
            Trajectory::new(bad),
            Err(TrajectoryError::RampTooLong { .. })
        ));
    }

    #[test]
    fn peak_speed_and_acceleration_stay_moderate_for_an_indoor_flight() {
        let t = table2();
        let (mut v, mut a) = (0.0f64, 0.0f64);
        for s in t.samples(0.01) {
            v = v.max(dist(s.velocity_ned_m_s, [0.0; 3]));
            a = a.max(dist(s.acceleration_ned_m_s2, [0.0; 3]));
        }
        assert!(
            v < 1.0 && a < 1.0,
            "peak speed {v} m/s, acceleration {a} m/s²"
        );
    }
}
