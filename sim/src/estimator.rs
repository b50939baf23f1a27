//! A small EKF2 stand-in: an IMU-driven filter that fuses external-vision pose (ODOMETRY, the
//! indoor path) or GNSS position and velocity (the outdoor path) on a delayed horizon, as PX4's
//! EKF2 does.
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
//! leads, as on PX4. GNSS samples are stamped on arrival at the driver and `EKF2_GPS_DELAY` is
//! subtracted, as EKF2 does with `vehicle_gps_position`.
//!
//! The filter itself is simpler than EKF2's 24-state EKF: a per-axis position/velocity Kalman
//! filter driven by the accelerometer rotated by the estimated attitude, and a complementary
//! (Mahony-style) attitude filter on the gyro with a gyro bias integrator. Its corrections come
//! from the vision attitude indoors; outdoors from the GNSS velocity (a tilt error makes the
//! rotated accelerometer push the velocity off the GNSS velocity, so the horizontal velocity
//! innovation is turned into a tilt correction — EKF2 gets the same coupling from its joint
//! covariance) and from the compass heading of the GNSS module (the Pixhawk 4 GPS module carries
//! an IST8310). GNSS is fused with the noise the fix reports (`h_acc`, `v_acc`, `s_acc`), floored
//! at a centimetre (EKF2 floors it with `EKF2_GPS_P_NOISE`, 0.5 m by default, which RTK users
//! lower; the simulated store has no such parameter). While vision is being fused, GNSS samples
//! are counted and ignored: vision stays the indoor path (the paper's indoor drone carries no
//! GNSS, and EKF2 with both would need a height/position-reference choice this stand-in does not
//! model).
//!
//! Left out: accelerometer bias, magnetometer field states (the compass is a heading), baro/flow
//! fusion, wind and terrain states, covariance coupling between axes and with attitude,
//! innovation consistency checks beyond a 5σ position gate (`EKF2_EVP_GATE`'s and
//! `EKF2_GPS_P_GATE`'s default), the vision frame/velocity options of `EKF2_EV_CTRL` (position
//! and yaw/attitude are always fused), GNSS quality checks before use (`EKF2_GPS_CHECK`).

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

/// One GNSS fix (and the GNSS module's compass heading) with its stamp in the vehicle's clock:
/// the time the driver received it, before `EKF2_GPS_DELAY`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssSample {
    pub sample_time_us: u64,
    /// The fix about the EKF origin, NED.
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    /// Reported horizontal and vertical position accuracy (1σ), m.
    pub h_acc_m: f64,
    pub v_acc_m: f64,
    /// Reported speed accuracy (1σ), m/s.
    pub s_acc_m_s: f64,
    /// Compass heading, rad, with its 1σ; `None` without a compass.
    pub heading: Option<(f64, f64)>,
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
    /// GNSS samples fused.
    pub gnss_fused: u64,
    /// GNSS samples gated out by the 5σ position check.
    pub gnss_gated: u64,
    /// GNSS position resets after a run of gated samples (a fix jump, e.g. 3D → RTK fixed).
    pub gnss_resets: u64,
    /// GNSS samples ignored because vision is the active aiding source.
    pub gnss_ignored: u64,
    /// GNSS samples more than 100 ms behind the horizon, or pushed out of a full buffer.
    pub gnss_dropped: u64,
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
    /// `EKF2_GPS_DELAY`: subtracted from each GNSS stamp.
    pub gps_delay_us: u64,
    /// `EKF2_GPS_CTRL` is not 0: GNSS samples are fused (when vision is not).
    pub gnss_enabled: bool,
}

impl EstimatorConfig {
    pub fn from_params(p: &ParamStore) -> Self {
        let ev_delay_us = (p.f("EKF2_EV_DELAY").max(0.0) * 1000.0) as u64;
        let gnss_enabled = p.int("EKF2_GPS_CTRL") != 0;
        let gps_delay_us = if gnss_enabled {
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
            gps_delay_us,
            gnss_enabled,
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
/// Pending GNSS samples kept (at 5–10 Hz and a 110 ms delay, two or three are ever waiting).
const MAX_PENDING_GNSS: usize = 8;
/// Floors of the GNSS observation noise: the RTK-fixed receiver's own centimetre and 2 cm/s (see
/// the module doc for EKF2's `EKF2_GPS_P_NOISE`/`EKF2_GPS_V_NOISE`).
const GNSS_POS_NOISE_MIN_M: f64 = 0.01;
const GNSS_VEL_NOISE_MIN_M_S: f64 = 0.02;
/// Fraction of the tilt error implied by one GNSS velocity innovation that is corrected per
/// sample: at 5 Hz a time constant of about 1 s, slow enough to average the velocity noise of a
/// 3D fix (0.1 m/s gives ~0.1 rad of apparent tilt per sample) down to a degree. Tuned on the
/// hover test below.
const GNSS_TILT_GAIN: f64 = 0.2;
/// Gyro-bias integrator gain on the GNSS tilt and compass corrections (per rad of correction per
/// second of sample interval): a constant bias is found within about 30 s. Ten times more made
/// the bias estimate wander by ~5 mrad/s on the compass and velocity noise (hover test).
const GNSS_BIAS_GAIN: f64 = 0.01;
/// Fraction of the compass heading innovation corrected per sample, at a 0.03 rad compass:
/// a time constant of ~2 s at 5 Hz.
const HEADING_GAIN: f64 = 0.1;
/// Assumed interval when there was no previous GNSS sample, s (the 5 Hz receiver).
const GNSS_DEFAULT_INTERVAL_S: f64 = 0.2;

#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: EstimatorConfig,
    delayed: FilterState,
    delayed_time_us: u64,
    output: FilterState,
    now_us: u64,
    imu: VecDeque<ImuSample>,
    pending: VecDeque<VisionSample>,
    pending_gnss: VecDeque<GnssSample>,
    last_vision_us: Option<u64>,
    last_gnss_us: Option<u64>,
    gnss_gated_in_a_row: u32,
    /// The specific force of the last IMU sample the delayed state took, for the initial tilt.
    delayed_accel: Vector3<f64>,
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
            pending_gnss: VecDeque::with_capacity(MAX_PENDING_GNSS + 1),
            last_vision_us: None,
            last_gnss_us: None,
            gnss_gated_in_a_row: 0,
            delayed_accel: Vector3::new(0.0, 0.0, -ONE_G),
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

    /// Queue a GNSS sample (stamped on arrival in the vehicle clock, before `EKF2_GPS_DELAY`).
    /// Ignored (not counted) while `EKF2_GPS_CTRL` is 0; non-finite samples are dropped.
    pub fn push_gnss(&mut self, mut s: GnssSample) {
        if !self.cfg.gnss_enabled {
            return;
        }
        let finite = s.position_ned_m.iter().all(|x| x.is_finite())
            && s.velocity_ned_m_s.iter().all(|x| x.is_finite())
            && s.h_acc_m.is_finite()
            && s.v_acc_m.is_finite()
            && s.s_acc_m_s.is_finite();
        if !finite {
            self.counters.gnss_dropped += 1;
            return;
        }
        s.sample_time_us = s.sample_time_us.saturating_sub(self.cfg.gps_delay_us);
        let at = self
            .pending_gnss
            .iter()
            .position(|p| p.sample_time_us > s.sample_time_us);
        match at {
            Some(i) => self.pending_gnss.insert(i, s),
            None => self.pending_gnss.push_back(s),
        }
        if self.pending_gnss.len() > MAX_PENDING_GNSS {
            self.pending_gnss.pop_front();
            self.counters.gnss_dropped += 1;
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
            self.delayed_accel = front.accel_m_s2;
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
                self.delayed_accel = f.accel_m_s2;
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

    /// Fuse what is due at the delayed time: vision, then GNSS.
    fn fuse_due(&mut self) -> bool {
        let vision = self.fuse_vision_due();
        let gnss = self.fuse_gnss_due();
        vision || gnss
    }

    /// Fuse the newest pending vision sample at or before the delayed time (older ones are
    /// dropped, as EKF2's `pop_first_older_than`).
    fn fuse_vision_due(&mut self) -> bool {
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
        self.last_vision_us = Some(self.delayed_time_us);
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

    /// Fuse the newest pending GNSS sample at or before the delayed time.
    fn fuse_gnss_due(&mut self) -> bool {
        let mut due = None;
        while let Some(p) = self.pending_gnss.front().copied() {
            if p.sample_time_us > self.delayed_time_us {
                break;
            }
            self.pending_gnss.pop_front();
            if self.delayed_time_us - p.sample_time_us >= STALE_US {
                self.counters.gnss_dropped += 1;
            } else {
                if due.is_some() {
                    self.counters.gnss_dropped += 1;
                }
                due = Some(p);
            }
        }
        let Some(m) = due else { return false };
        let vision_active = self
            .last_vision_us
            .is_some_and(|t| self.delayed_time_us.saturating_sub(t) < POSITION_VALID_US);
        if vision_active {
            self.counters.gnss_ignored += 1;
            return false;
        }
        self.fuse_gnss(&m);
        true
    }

    fn fuse_gnss(&mut self, m: &GnssSample) {
        let r_h = m.h_acc_m.max(GNSS_POS_NOISE_MIN_M).powi(2);
        let r_v = m.v_acc_m.max(GNSS_POS_NOISE_MIN_M).powi(2);
        let r_vel = m.s_acc_m_s.max(GNSS_VEL_NOISE_MIN_M_S).powi(2);
        let r_pos = [r_h, r_h, r_v];
        let interval_s = self
            .last_gnss_us
            .map_or(GNSS_DEFAULT_INTERVAL_S, |t| {
                self.delayed_time_us.saturating_sub(t) as f64 * 1e-6
            })
            .clamp(0.02, 1.0);
        self.last_gnss_us = Some(self.delayed_time_us);
        let st = &mut self.delayed;
        if !self.initialised {
            // Alignment: tilt from the accelerometer at rest (it reads −g along body down), yaw
            // from the compass (north without one), position and velocity from the fix.
            let a = self.delayed_accel;
            let roll = (-a.y).atan2(-a.z);
            let pitch = a.x.atan2(a.y.hypot(a.z));
            let yaw = m.heading.map_or(0.0, |(y, _)| y);
            st.q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            st.p = m.position_ned_m;
            st.v = m.velocity_ned_m_s;
            for (c, r) in st.cov.iter_mut().zip(r_pos) {
                *c = Matrix2::new(r, 0.0, 0.0, r_vel);
            }
            self.initialised = true;
            self.last_fusion_us = Some(self.delayed_time_us);
            self.counters.gnss_fused += 1;
            return;
        }
        let innov_p = m.position_ned_m - st.p;
        let gated = (0..3).any(|i| {
            innov_p[i] * innov_p[i] > POSITION_GATE_SIGMA.powi(2) * (st.cov[i][(0, 0)] + r_pos[i])
        });
        let mut use_position = true;
        if gated {
            self.counters.gnss_gated += 1;
            self.gnss_gated_in_a_row += 1;
            if self.gnss_gated_in_a_row >= GATE_RESET_COUNT {
                // The fix jumped (3D → RTK fixed, or back) and stayed there: take it, as EKF2
                // resets to GNSS after a run of `EKF2_GPS_P_GATE` rejections.
                st.p = m.position_ned_m;
                for (c, r) in st.cov.iter_mut().zip(r_pos) {
                    *c = Matrix2::new(r, 0.0, 0.0, c[(1, 1)]);
                }
                self.counters.gnss_resets += 1;
                self.gnss_gated_in_a_row = 0;
            }
            // Either way the velocity is still fused (EKF2 gates position and velocity apart), so
            // the estimate does not coast on the IMU alone while the position is refused.
            use_position = false;
        } else {
            self.gnss_gated_in_a_row = 0;
        }
        // The velocity innovation before this sample's update: what the IMU propagation got wrong
        // over the interval. A tilt error δ (world frame) makes the rotated specific force
        // (≈ −g down) err by δ × (0, 0, −g) = (−g δy, g δx, 0), so over the interval the velocity
        // drifts by that times the interval, and the innovation (its negative) gives δ back.
        let innov_v = m.velocity_ned_m_s - st.v;
        for (i, r_p) in r_pos.iter().enumerate() {
            // Position, then velocity: two scalar updates of the [p, v] axis filter.
            let mut c = st.cov[i];
            if use_position {
                let s = c[(0, 0)] + r_p;
                let k = Vector2::new(c[(0, 0)] / s, c[(1, 0)] / s);
                let ip = m.position_ned_m[i] - st.p[i];
                st.p[i] += k.x * ip;
                st.v[i] += k.y * ip;
                c = Matrix2::new(1.0 - k.x, 0.0, -k.y, 1.0) * c;
            }
            let s = c[(1, 1)] + r_vel;
            let k = Vector2::new(c[(0, 1)] / s, c[(1, 1)] / s);
            let iv = m.velocity_ned_m_s[i] - st.v[i];
            st.p[i] += k.x * iv;
            st.v[i] += k.y * iv;
            st.cov[i] = Matrix2::new(1.0, -k.x, 0.0, 1.0 - k.y) * c;
        }
        let g_t = ONE_G * interval_s;
        let tilt = Vector3::new(innov_v.y / g_t, -innov_v.x / g_t, 0.0).map(|x| x.clamp(-0.2, 0.2));
        let mut correction = tilt * GNSS_TILT_GAIN;
        if let Some((yaw, sigma)) = m.heading
            && yaw.is_finite()
            && sigma.is_finite()
        {
            let innov = crate::math::wrap_pi(yaw - crate::math::yaw_of(&st.q));
            // Weaker for a noisier compass (the gain is for a 0.03 rad one).
            let k = (HEADING_GAIN * (0.03 / sigma.max(1e-3)).powi(2)).clamp(0.005, 0.5);
            correction.z = innov * k;
        }
        // World-frame correction on the left; the bias integrator sees it in the body frame.
        st.q = UnitQuaternion::from_scaled_axis(correction) * st.q;
        let body = st.q.inverse() * correction;
        st.gyro_bias =
            (st.gyro_bias - body * (GNSS_BIAS_GAIN / interval_s)).map(|b| b.clamp(-0.2, 0.2));
        self.last_fusion_us = Some(self.delayed_time_us);
        self.counters.gnss_fused += 1;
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
            gps_delay_us: 110_000,
            gnss_enabled: true,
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
    /// A level vehicle standing still at (3, −2, −0.2) with heading 0.5 rad and a gyro bias of
    /// ~0.3°/s per axis: GNSS fixes of `sigma` metres at 5 Hz, stamped on arrival 110 ms after the
    /// measurement, with a 0.03 rad compass. Returns (worst position error, worst tilt error,
    /// worst yaw error) over the last 30 of 60 s, and the estimator.
    fn gnss_hover(sigma: f64, vision: bool) -> (f64, f64, f64, Estimator) {
        use crate::math::{Noise, wrap_pi, yaw_of};
        let mut e = Estimator::new(cfg(0, 110));
        let mut noise = Noise::new(11);
        let bias = Vector3::new(0.005, -0.004, 0.003);
        let p_true = Vector3::new(3.0, -2.0, -0.2);
        let yaw_true = 0.5;
        let q_true = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_true);
        let dt_us = 2000u64;
        let mut inflight: VecDeque<(u64, GnssSample)> = VecDeque::new();
        let (mut wp, mut wt, mut wy) = (0.0f64, 0.0f64, 0.0f64);
        for k in 1..=30_000u64 {
            let t = k * dt_us;
            if t.is_multiple_of(200_000) {
                let arrival = t + 110_000;
                inflight.push_back((
                    arrival,
                    GnssSample {
                        sample_time_us: arrival,
                        position_ned_m: p_true + noise.normal3(sigma),
                        velocity_ned_m_s: noise.normal3(0.02),
                        h_acc_m: sigma,
                        v_acc_m: sigma * 1.5,
                        s_acc_m_s: 0.02,
                        heading: Some((yaw_true + 0.03 * noise.normal(), 0.03)),
                    },
                ));
            }
            if vision && t.is_multiple_of(20_000) {
                e.push_vision(VisionSample {
                    sample_time_us: t,
                    position_ned_m: Vector3::zeros(),
                    attitude: q_true,
                });
            }
            while inflight.front().is_some_and(|(a, _)| *a <= t) {
                if let Some((_, s)) = inflight.pop_front() {
                    e.push_gnss(s);
                }
            }
            e.push_imu(ImuSample {
                time_us: t,
                dt_s: dt_us as f64 * 1e-6,
                gyro_rad_s: bias,
                accel_m_s2: Vector3::new(0.0, 0.0, -ONE_G),
            });
            if t > 30_000_000 {
                let est = e.estimate();
                wp = wp.max((est.position_ned_m - p_true).norm());
                let err = q_true.inverse() * est.attitude;
                let (r, pch, _) = err.euler_angles();
                wt = wt.max(r.hypot(pch));
                wy = wy.max(wrap_pi(yaw_of(&est.attitude) - yaw_true).abs());
            }
        }
        (wp, wt, wy, e)
    }

    #[test]
    fn gnss_in_rtk_fixed_holds_position_to_centimetres_and_the_attitude_despite_gyro_bias() {
        let (pos, tilt, yaw, e) = gnss_hover(0.01, false);
        let c = e.counters();
        assert!(pos < 0.03, "position error {pos} m");
        assert!(
            tilt < 1f64.to_radians(),
            "tilt error {} deg",
            tilt.to_degrees()
        );
        assert!(
            yaw < 3f64.to_radians(),
            "yaw error {} deg",
            yaw.to_degrees()
        );
        assert!(c.gnss_fused > 290, "{c:?}");
        assert_eq!(c.gnss_dropped, 0, "{c:?}");
        let b = e.estimate().gyro_bias_rad_s;
        assert!(
            (b - Vector3::new(0.005, -0.004, 0.003)).norm() < 0.001,
            "the bias integrator finds the gyro bias: {b:?}"
        );
        assert!(e.estimate().position_valid);
    }

    #[test]
    fn a_3d_fix_with_metre_noise_still_keeps_the_vehicle_level_and_within_metres() {
        let (pos, tilt, _, _) = gnss_hover(1.0, false);
        assert!(pos < 2.0, "position error {pos} m");
        assert!(
            tilt < 2f64.to_radians(),
            "tilt error {} deg",
            tilt.to_degrees()
        );
    }

    #[test]
    fn gnss_is_ignored_while_vision_is_fused() {
        let (_, _, _, e) = gnss_hover(0.01, true);
        let c = e.counters();
        assert_eq!(c.gnss_fused, 0, "{c:?}");
        assert!(c.gnss_ignored > 290, "{c:?}");
        // Vision (at the origin) is what the estimate follows.
        assert!(e.estimate().position_ned_m.norm() < 0.01);
    }

    #[test]
    fn gnss_is_not_fused_when_ekf2_gps_ctrl_is_off() {
        let mut c = cfg(0, 0);
        c.gnss_enabled = false;
        let mut e = Estimator::new(c);
        e.push_gnss(GnssSample {
            sample_time_us: 0,
            position_ned_m: Vector3::new(1.0, 2.0, 3.0),
            velocity_ned_m_s: Vector3::zeros(),
            h_acc_m: 0.01,
            v_acc_m: 0.01,
            s_acc_m_s: 0.02,
            heading: None,
        });
        for k in 1..10 {
            e.push_imu(ImuSample {
                time_us: k * 1000,
                dt_s: 0.001,
                gyro_rad_s: Vector3::zeros(),
                accel_m_s2: Vector3::new(0.0, 0.0, -ONE_G),
            });
        }
        assert!(!e.estimate().position_valid);
        assert_eq!(e.counters().gnss_fused, 0);
    }
}
