//! A small EKF2 stand-in: an IMU-driven filter that fuses external-vision pose (ODOMETRY) on a
//! delayed horizon, as PX4's EKF2 does.
//!
//! How time is handled (the part that must match PX4, because the daemon's time stamping is what
//! it tests): a vision sample carries `sample_time_us` in the vehicle's clock — the MAVLink layer
//! maps the sender's `time_usec` through the TIMESYNC offset once that has converged, and uses the
//! arrival time before (see [`crate::timesync`]). The estimator subtracts `EKF2_EV_DELAY` and
//! keeps the sample until the delayed horizon reaches it (the horizon lags now by the largest
//! configured sensor delay: `EKF2_EV_DELAY`, or `EKF2_GPS_DELAY` while GNSS fusion is enabled, as
//! EKF2 sizes its buffers); samples already
//! older than the horizon are fused at the horizon, too late, exactly as EKF2's observation buffer
//! does — unless they are more than 100 ms older than the horizon, which EKF2 never fuses at all.
//! The IMU samples between the horizon and now are buffered, and after each fusion the
//! output state at "now" is rebuilt by replaying them (EKF2 uses an output predictor for the same
//! purpose). So a wrong stamp puts the measurement at the wrong time and the estimate lags or
//! leads, as on PX4.
//!
//! The filter itself is simpler than EKF2's 24-state EKF: a per-axis position/velocity Kalman
//! filter driven by the accelerometer rotated by the estimated attitude, and a complementary
//! (Mahony-style) attitude filter on the gyro with the vision attitude as correction and a gyro
//! bias integrator. Left out: accelerometer bias, magnetometer, baro/GPS/flow fusion, wind and
//! terrain states, covariance coupling between axes and with attitude, innovation consistency
//! checks beyond a 5σ position gate (`EKF2_EVP_GATE`'s default), the vision frame/velocity
//! options of `EKF2_EV_CTRL` (position and yaw/attitude are always fused).

use crate::math::ONE_G;
use crate::params::ParamStore;
use nalgebra::{Matrix2, Quaternion, UnitQuaternion, Vector2, Vector3};
use std::collections::VecDeque;

/// One IMU sample: what the gyro and accelerometer read, body FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    pub time_us: u64,
    pub dt_s: f64,
    pub gyro_rad_s: Vector3<f64>,
    pub accel_m_s2: Vector3<f64>,
}

/// One external-vision pose with its sample time already in the vehicle's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionSample {
    pub sample_time_us: u64,
    pub position_ned_m: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

/// What the estimator publishes (PX4's `vehicle_local_position` + `vehicle_attitude`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub time_us: u64,
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub gyro_bias_rad_s: Vector3<f64>,
    /// A vision sample was fused within the last second.
    pub position_valid: bool,
}

/// Counters for what happened to vision samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EstimatorCounters {
    pub fused: u64,
    /// Fused after the horizon had passed their sample time (late).
    pub fused_late: u64,
    pub gated: u64,
    pub dropped_overflow: u64,
    /// More than 100 ms behind the horizon when it got there: never fused.
    pub dropped_stale: u64,
    pub resets: u64,
}

#[derive(Debug, Clone, Copy)]
struct FilterState {
    q: UnitQuaternion<f64>,
    p: Vector3<f64>,
    v: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    cov: [Matrix2<f64>; 3],
}

impl FilterState {
    fn new() -> Self {
        Self {
            q: UnitQuaternion::identity(),
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            gyro_bias: Vector3::zeros(),
            cov: [Matrix2::new(100.0, 0.0, 0.0, 10.0); 3],
        }
    }

    /// Strapdown propagation of attitude, velocity and position.
    fn propagate(&mut self, s: &ImuSample) {
        let dt = s.dt_s;
        let w = (s.gyro_rad_s - self.gyro_bias) * (0.5 * dt);
        // First-order quaternion step, renormalised: for the few milliradians an IMU period turns
        // the body, the error is third order in the angle and it saves the trigonometry.
        let dq = Quaternion::new(1.0, w.x, w.y, w.z);
        self.q = UnitQuaternion::new_normalize(self.q.into_inner() * dq);
        let a = self.q * s.accel_m_s2 + Vector3::new(0.0, 0.0, ONE_G);
        self.p += self.v * dt + a * (0.5 * dt * dt);
        self.v += a * dt;
    }

    /// Propagation plus covariance (the delayed state only: the output state needs no P).
    fn predict(&mut self, s: &ImuSample, acc_noise: f64) {
        self.propagate(s);
        let dt = s.dt_s;
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let q2 = acc_noise * acc_noise;
        let qm = Matrix2::new(
            0.25 * dt.powi(4) * q2,
            0.5 * dt.powi(3) * q2,
            0.5 * dt.powi(3) * q2,
            dt * dt * q2,
        );
        for c in &mut self.cov {
            *c = f * *c * f.transpose() + qm;
        }
    }
}

/// Estimator settings, from EKF2's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// `EKF2_EV_DELAY`: subtracted from each vision stamp.
    pub ev_delay_us: u64,
    /// The delayed horizon's lag behind now: EKF2 sizes its IMU buffer for the largest delay of
    /// the enabled aiding sources (`EKF2_EV_DELAY`, and `EKF2_GPS_DELAY` while `EKF2_GPS_CTRL` is
    /// not 0 — 110 ms by default even indoors).
    pub horizon_us: u64,
    pub evp_noise_m: f64,
    pub eva_noise_rad: f64,
    pub acc_noise: f64,
}

impl EstimatorConfig {
    pub fn from_params(p: &ParamStore) -> Self {
        let ev_delay_us = (p.f("EKF2_EV_DELAY").max(0.0) * 1000.0) as u64;
        let gps_delay_us = if p.int("EKF2_GPS_CTRL") != 0 {
            (p.f("EKF2_GPS_DELAY").max(0.0) * 1000.0) as u64
        } else {
            0
        };
        Self {
            ev_delay_us,
            horizon_us: ev_delay_us.max(gps_delay_us),
            evp_noise_m: p.f("EKF2_EVP_NOISE").max(0.01),
            eva_noise_rad: p.f("EKF2_EVA_NOISE").max(0.05),
            acc_noise: p.f("EKF2_ACC_NOISE").max(0.01),
        }
    }
}

/// Position innovation gate, standard deviations (EKF2_EVP_GATE default).
const POSITION_GATE_SIGMA: f64 = 5.0;
/// Consecutive gated samples after which the position is reset to the measurement (EKF2 resets
/// an aiding source that has been rejected for too long).
const GATE_RESET_COUNT: u32 = 10;
/// Longest IMU history kept, µs: EKF2's buffers cover at most EKF2_DELAY_MAX-like 0.5 s.
const MAX_HISTORY_US: u64 = 500_000;
/// Pending vision samples kept (EKF2's observation buffer is short too).
const MAX_PENDING_VISION: usize = 32;
/// EKF2's `RingBuffer::pop_first_older_than` only returns samples less than 100 ms older than
/// the delayed horizon; older ones are never fused.
const STALE_US: u64 = 100_000;
/// A fusion within this long keeps the local position valid, µs.
const POSITION_VALID_US: u64 = 1_000_000;

#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: EstimatorConfig,
    delayed: FilterState,
    delayed_time_us: u64,
    output: FilterState,
    now_us: u64,
    imu: VecDeque<ImuSample>,
    pending: VecDeque<VisionSample>,
    initialised: bool,
    last_fusion_us: Option<u64>,
    gated_in_a_row: u32,
    counters: EstimatorCounters,
}

impl Estimator {
    pub fn new(cfg: EstimatorConfig) -> Self {
        Self {
            cfg,
            delayed: FilterState::new(),
            delayed_time_us: 0,
            output: FilterState::new(),
            now_us: 0,
            imu: VecDeque::with_capacity(1024),
            pending: VecDeque::with_capacity(MAX_PENDING_VISION + 1),
            initialised: false,
            last_fusion_us: None,
            gated_in_a_row: 0,
            counters: EstimatorCounters::default(),
        }
    }

    pub fn set_config(&mut self, cfg: EstimatorConfig) {
        self.cfg = cfg;
    }

    pub fn counters(&self) -> EstimatorCounters {
        self.counters
    }

    /// Queue a vision sample (its stamp already in the vehicle clock, before `EKF2_EV_DELAY`).
    pub fn push_vision(&mut self, mut s: VisionSample) {
        s.sample_time_us = s.sample_time_us.saturating_sub(self.cfg.ev_delay_us);
        let at = self
            .pending
            .iter()
            .position(|p| p.sample_time_us > s.sample_time_us);
        match at {
            Some(i) => self.pending.insert(i, s),
            None => self.pending.push_back(s),
        }
        if self.pending.len() > MAX_PENDING_VISION {
            self.pending.pop_front();
            self.counters.dropped_overflow += 1;
        }
    }

    /// Feed one IMU sample: advance the delayed horizon, fuse what is due, update the output.
    pub fn push_imu(&mut self, s: ImuSample) {
        self.now_us = s.time_us;
        self.imu.push_back(s);
        let horizon = s.time_us.saturating_sub(self.cfg.horizon_us);
        let mut fused = false;
        while let Some(front) = self.imu.front().copied() {
            if front.time_us > horizon {
                break;
            }
            self.imu.pop_front();
            self.delayed.predict(&front, self.cfg.acc_noise);
            self.delayed_time_us = front.time_us;
            fused |= self.fuse_due();
        }
        // Keep the history bounded even with an absurd delay.
        while self.imu.len() > 1
            && self
                .imu
                .front()
                .is_some_and(|f| s.time_us.saturating_sub(f.time_us) > MAX_HISTORY_US)
        {
            if let Some(f) = self.imu.pop_front() {
                self.delayed.predict(&f, self.cfg.acc_noise);
                self.delayed_time_us = f.time_us;
                fused |= self.fuse_due();
            }
        }
        if fused {
            self.output = self.delayed;
            for b in &self.imu {
                self.output.propagate(b);
            }
        } else if self.imu.is_empty() {
            self.output = self.delayed;
        } else {
            self.output.propagate(&s);
        }
    }

    /// Fuse the newest pending sample at or before the delayed time (older ones are dropped, as
    /// EKF2's `pop_first_older_than`).
    fn fuse_due(&mut self) -> bool {
        let mut due = None;
        while let Some(p) = self.pending.front().copied() {
            if p.sample_time_us > self.delayed_time_us {
                break;
            }
            self.pending.pop_front();
            if self.delayed_time_us - p.sample_time_us >= STALE_US {
                self.counters.dropped_stale += 1;
            } else {
                due = Some(p);
            }
        }
        let Some(m) = due else { return false };
        if self.delayed_time_us.saturating_sub(m.sample_time_us) > 3_000 {
            // Sample time already behind the horizon by more than one IMU-period margin.
            self.counters.fused_late += 1;
        }
        self.fuse(&m);
        true
    }

    fn fuse(&mut self, m: &VisionSample) {
        let st = &mut self.delayed;
        if !self.initialised {
            st.p = m.position_ned_m;
            st.v = Vector3::zeros();
            st.q = m.attitude;
            st.cov = [Matrix2::new(self.cfg.evp_noise_m.powi(2), 0.0, 0.0, 1.0); 3];
            self.initialised = true;
            self.last_fusion_us = Some(self.delayed_time_us);
            self.counters.fused += 1;
            return;
        }
        let r = self.cfg.evp_noise_m * self.cfg.evp_noise_m;
        let innov = m.position_ned_m - st.p;
        let gated = (0..3)
            .any(|i| innov[i] * innov[i] > POSITION_GATE_SIGMA.powi(2) * (st.cov[i][(0, 0)] + r));
        if gated {
            self.counters.gated += 1;
            self.gated_in_a_row += 1;
            if self.gated_in_a_row < GATE_RESET_COUNT {
                return;
            }
            st.p = m.position_ned_m;
            st.cov = [Matrix2::new(r, 0.0, 0.0, 1.0); 3];
            self.counters.resets += 1;
        } else {
            for i in 0..3 {
                let c = st.cov[i];
                let s = c[(0, 0)] + r;
                let k = Vector2::new(c[(0, 0)] / s, c[(1, 0)] / s);
                st.p[i] += k.x * innov[i];
                st.v[i] += k.y * innov[i];
                let ikh = Matrix2::new(1.0 - k.x, 0.0, -k.y, 1.0);
                st.cov[i] = ikh * c;
            }
        }
        self.gated_in_a_row = 0;
        // Attitude: complementary correction towards the vision attitude, gain set by the
        // configured attitude noise (0.25 per sample at EKF2_EVA_NOISE's 0.1 rad default).
        let mut qe = *(st.q.inverse() * m.attitude).quaternion();
        if qe.w < 0.0 {
            qe = -qe;
        }
        let e = Vector3::new(qe.i, qe.j, qe.k) * 2.0;
        let k_att = (0.25 * (0.1 / self.cfg.eva_noise_rad).powi(2)).clamp(0.01, 1.0);
        st.q *= UnitQuaternion::from_scaled_axis(e * k_att);
        // Bias integrator: a persistent attitude error means the gyro drifts.
        st.gyro_bias = (st.gyro_bias - e * 0.02).map(|b| b.clamp(-0.2, 0.2));
        self.last_fusion_us = Some(self.delayed_time_us);
        self.counters.fused += 1;
    }

    pub fn estimate(&self) -> Estimate {
        let o = &self.output;
        Estimate {
            time_us: self.now_us,
            position_ned_m: o.p,
            velocity_ned_m_s: o.v,
            attitude: o.q,
            gyro_bias_rad_s: o.gyro_bias,
            position_valid: self.initialised
                && self.last_fusion_us.is_some_and(|t| {
                    self.now_us.saturating_sub(t) < POSITION_VALID_US + self.cfg.horizon_us
                }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(ev_delay_ms: u64, horizon_ms: u64) -> EstimatorConfig {
        EstimatorConfig {
            ev_delay_us: ev_delay_ms * 1000,
            horizon_us: horizon_ms.max(ev_delay_ms) * 1000,
            evp_noise_m: 0.05,
            eva_noise_rad: 0.1,
            acc_noise: 0.35,
        }
    }

    /// A vehicle accelerating north at 1 m/s² from rest, with vision samples of the true pose at
    /// 50 Hz that arrive `latency_ms` late and carry the stamp `stamp_error_ms` off the true
    /// sample time. Returns the worst position error after 2 s.
    fn run(
        ev_delay_ms: u64,
        horizon_ms: u64,
        latency_ms: u64,
        stamp_error_ms: i64,
    ) -> (f64, Estimator) {
        let mut e = Estimator::new(cfg(ev_delay_ms, horizon_ms));
        let dt_us = 2000u64;
        let truth = |t_us: u64| 0.5 * 1.0 * (t_us as f64 * 1e-6).powi(2);
        let mut inflight: VecDeque<(u64, VisionSample)> = VecDeque::new();
        let mut worst: f64 = 0.0;
        for k in 1..=2000u64 {
            let t = k * dt_us;
            if t.is_multiple_of(20_000) {
                let stamp = (t as i64 + stamp_error_ms * 1000).max(0) as u64;
                let s = VisionSample {
                    sample_time_us: stamp,
                    position_ned_m: Vector3::new(truth(t), 0.0, 0.0),
                    attitude: UnitQuaternion::identity(),
                };
                inflight.push_back((t + latency_ms * 1000, s));
            }
            while inflight.front().is_some_and(|(arr, _)| *arr <= t) {
                if let Some((_, s)) = inflight.pop_front() {
                    e.push_vision(s);
                }
            }
            e.push_imu(ImuSample {
                time_us: t,
                dt_s: dt_us as f64 * 1e-6,
                gyro_rad_s: Vector3::zeros(),
                accel_m_s2: Vector3::new(1.0, 0.0, -ONE_G),
            });
            if t > 2_000_000 {
                worst = worst.max((e.estimate().position_ned_m.x - truth(t)).abs());
            }
        }
        (worst, e)
    }

    #[test]
    fn vision_stamped_at_its_sample_time_is_tracked_closely_on_the_default_horizon() {
        // EKF2_EV_DELAY 0, horizon 110 ms (EKF2_GPS_DELAY with GNSS enabled), 50 ms latency.
        let (err, e) = run(0, 110, 50, 0);
        assert!(err < 0.01, "error {err} m with correct stamps");
        assert_eq!(e.counters().fused_late, 0);
    }

    #[test]
    fn vision_stamped_on_arrival_is_tracked_when_ekf2_ev_delay_matches_the_latency() {
        let (err, e) = run(50, 0, 50, 50);
        assert!(err < 0.01, "error {err} m");
        assert_eq!(e.counters().fused_late, 0);
    }

    #[test]
    fn vision_stamped_on_arrival_without_ekf2_ev_delay_lags() {
        let (good, _) = run(50, 0, 50, 50);
        let (lagging, _) = run(0, 0, 50, 50);
        assert!(lagging > 5.0 * good, "{lagging} vs {good}");
    }

    #[test]
    fn wrong_stamps_hurt() {
        let (good, _) = run(0, 110, 50, 0);
        let (late, _) = run(0, 110, 50, 150);
        assert!(
            late > 5.0 * good,
            "a stamp 150 ms late must hurt: {late} vs {good}"
        );
        // A stamp 200 ms early is more than 100 ms behind the horizon when it arrives: EKF2 never
        // fuses it, and the local position goes invalid.
        let (_, early) = run(0, 110, 50, -200);
        assert!(
            early.counters().dropped_stale > 90,
            "{:?}",
            early.counters()
        );
        // Only the first few, whose early stamps were clamped at time zero, got in.
        assert!(early.counters().fused < 10, "{:?}", early.counters());
        assert!(!early.estimate().position_valid);
    }

    #[test]
    fn the_estimate_is_invalid_until_vision_arrives() {
        let mut e = Estimator::new(cfg(0, 0));
        e.push_imu(ImuSample {
            time_us: 1000,
            dt_s: 0.001,
            gyro_rad_s: Vector3::zeros(),
            accel_m_s2: Vector3::new(0.0, 0.0, -ONE_G),
        });
        assert!(!e.estimate().position_valid);
        e.push_vision(VisionSample {
            sample_time_us: 1000,
            position_ned_m: Vector3::new(1.0, 2.0, 3.0),
            attitude: UnitQuaternion::identity(),
        });
        e.push_imu(ImuSample {
            time_us: 2000,
            dt_s: 0.001,
            gyro_rad_s: Vector3::zeros(),
            accel_m_s2: Vector3::new(0.0, 0.0, -ONE_G),
        });
        let est = e.estimate();
        assert!(est.position_valid);
        assert!((est.position_ned_m - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-3);
    }
}
