//! A GNSS receiver model (an RTK-capable u-blox ZED-F9P class rover, as on the paper's outdoor
//! drone): what fix it reports, with which error, as the RTK corrections come and go.
//!
//! What it owns:
//! - [`GpsReceiver`]: fed the true antenna position and velocity and the corrections it is given
//!   ([`Correction`], what the RTCM3 frames were), it produces a [`Fix`] per navigation epoch.
//! - The fix state machine, as a u-blox rover behaves: a 3D fix after the time to first fix;
//!   *RTK float* once complete corrections have kept arriving for [`GpsConfig::float_after_s`],
//!   *RTK fixed* once they have for [`GpsConfig::fixed_after_s`] (ambiguity resolution).
//!   "Complete" means a reference-station message (1005/1006) within the DGNSS timeout and
//!   observations (MSM) of at least one constellation no older than
//!   [`GpsConfig::max_correction_age_s`] (2 s: a stream of at least 0.5 Hz). When the
//!   corrections stop, the rover keeps RTK fixed for [`GpsConfig::fixed_hold_s`], then RTK float,
//!   and falls back to a 3D fix once the age of corrections exceeds the DGNSS timeout
//!   (`CFG-NAVSPG-CONSTR_DGNSSTO`, 60 s by default on the F9P).
//! - The error model: per axis a first-order Gauss–Markov "random walk" (bounded, with a long
//!   correlation time, so the fix wanders as a standalone receiver's does) plus white noise, with
//!   magnitudes per fix type: metres for 3D, decimetres for float, centimetres for fixed. The
//!   walk is one unit-variance process scaled by the current fix type's magnitude, so a change of
//!   fix type makes the position jump, as a real rover's does when it resolves its ambiguities.
//!   The reported accuracies (`h_acc`, `v_acc`, `s_acc`) are the model's own 1σ values.
//!
//! All time is the simulation's, in µs; every draw comes from a seeded generator.
//!
//! Known limits: no satellite geometry (fixed DOPs and satellite count), no multipath, no antenna
//! lever arm (the fix is the IMU's position), no cycle slips while fixed, no dependence of the
//! time to fix on the number of constellations corrected; the corrections' contents are not
//! checked against the rover's position (see `sitl::rtk_base`).

use crate::math::Noise;
use nalgebra::Vector3;

/// GPS_FIX_TYPE (MAVLink common.xml) of the fixes the model reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FixType {
    /// `GPS_FIX_TYPE_NO_FIX` (1): before the first fix.
    NoFix,
    /// `GPS_FIX_TYPE_3D_FIX` (3).
    Fix3d,
    /// `GPS_FIX_TYPE_RTK_FLOAT` (5).
    RtkFloat,
    /// `GPS_FIX_TYPE_RTK_FIXED` (6).
    RtkFixed,
}

impl FixType {
    /// The GPS_FIX_TYPE number.
    pub fn mavlink(self) -> u8 {
        match self {
            Self::NoFix => 1,
            Self::Fix3d => 3,
            Self::RtkFloat => 5,
            Self::RtkFixed => 6,
        }
    }
}

/// A GNSS constellation whose observations a correction carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum System {
    Gps,
    Glonass,
    Galileo,
    Beidou,
}

impl System {
    fn index(self) -> usize {
        match self {
            Self::Gps => 0,
            Self::Glonass => 1,
            Self::Galileo => 2,
            Self::Beidou => 3,
        }
    }
}

/// What a received RTCM3 message means to the rover.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Correction {
    /// 1005 or 1006: the reference station's antenna position.
    Station,
    /// MSM4 to MSM7 of a constellation: the base's observations.
    Observations(System),
    /// Anything else (1230, 4072, MSM1–3, other constellations): accepted, not needed for RTK.
    Other,
}

/// Error magnitudes of one fix type (1σ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accuracy {
    /// The random walk's horizontal and vertical magnitudes, m.
    pub walk_h_m: f64,
    pub walk_v_m: f64,
    /// White position noise per epoch, horizontal and vertical, m.
    pub white_h_m: f64,
    pub white_v_m: f64,
    /// White velocity noise per axis, m/s.
    pub velocity_m_s: f64,
}

impl Accuracy {
    fn h(&self) -> f64 {
        self.walk_h_m.hypot(self.white_h_m)
    }

    fn v(&self) -> f64 {
        self.walk_v_m.hypot(self.white_v_m)
    }
}

/// The receiver's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct GpsConfig {
    /// Navigation rate, Hz: 5 Hz, what PX4's u-blox driver asks of an F9P with all four
    /// constellations (its RTK limit with four is about 7 Hz).
    pub rate_hz: f64,
    /// From the epoch to the fix reaching the autopilot, s: the F9P's output latency plus the
    /// UART, matching EKF2_GPS_DELAY's 110 ms default.
    pub latency_s: f64,
    /// Time to the first 3D fix after start, s (a hot start).
    pub time_to_first_fix_s: f64,
    /// Complete corrections for this long give RTK float, s.
    pub float_after_s: f64,
    /// ... and for this long RTK fixed, s (the F9P resolves ambiguities in seconds on a clear sky).
    pub fixed_after_s: f64,
    /// Observations older than this do not count as arriving, s (0.5 Hz).
    pub max_correction_age_s: f64,
    /// RTK fixed is kept this long after the corrections stop, then float, s.
    pub fixed_hold_s: f64,
    /// Age of corrections after which the rover drops to a 3D fix (and forgets the station), s:
    /// u-blox `CFG-NAVSPG-CONSTR_DGNSSTO`, 60 s by default.
    pub dgnss_timeout_s: f64,
    /// Correlation time of the random walk, s.
    pub walk_correlation_s: f64,
    /// Magnitudes of a 3D fix: ~1 m horizontally (u-blox F9P datasheet: 1.5 m CEP standalone).
    pub fix3d: Accuracy,
    /// Magnitudes of RTK float: decimetres.
    pub float: Accuracy,
    /// Magnitudes of RTK fixed: 0.01 m + 1 ppm (F9P datasheet) at a base a few hundred metres away.
    pub fixed: Accuracy,
    /// Satellites used and dilution of precision reported (a clear sky, four constellations).
    pub satellites: u8,
    pub hdop: f64,
    pub vdop: f64,
    pub seed: u64,
}

impl Default for GpsConfig {
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            latency_s: 0.11,
            time_to_first_fix_s: 1.0,
            float_after_s: 2.0,
            fixed_after_s: 6.0,
            max_correction_age_s: 2.0,
            fixed_hold_s: 5.0,
            dgnss_timeout_s: 60.0,
            walk_correlation_s: 30.0,
            fix3d: Accuracy {
                walk_h_m: 1.0,
                walk_v_m: 1.5,
                white_h_m: 0.1,
                white_v_m: 0.15,
                velocity_m_s: 0.1,
            },
            float: Accuracy {
                walk_h_m: 0.2,
                walk_v_m: 0.3,
                white_h_m: 0.03,
                white_v_m: 0.05,
                velocity_m_s: 0.05,
            },
            fixed: Accuracy {
                walk_h_m: 0.005,
                walk_v_m: 0.008,
                white_h_m: 0.007,
                white_v_m: 0.01,
                velocity_m_s: 0.02,
            },
            satellites: 30,
            hdop: 0.7,
            vdop: 1.1,
            seed: 0x4750_5331,
        }
    }
}

/// One navigation solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// The epoch (measurement) time, µs.
    pub time_us: u64,
    pub fix_type: FixType,
    /// About the simulation's origin, NED, m.
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    /// Reported 1σ accuracies.
    pub h_acc_m: f64,
    pub v_acc_m: f64,
    pub s_acc_m_s: f64,
    pub satellites: u8,
    pub hdop: f64,
    pub vdop: f64,
    /// Age of the newest observations, s, once any came.
    pub correction_age_s: Option<f64>,
}

/// Corrections counted by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CorrectionCounts {
    pub station: u64,
    pub observations: u64,
    pub other: u64,
}

/// The receiver.
#[derive(Debug, Clone)]
pub struct GpsReceiver {
    config: GpsConfig,
    noise: Noise,
    /// Unit-variance Gauss–Markov state per NED axis.
    walk: Vector3<f64>,
    next_epoch_us: u64,
    last_epoch_us: Option<u64>,
    fix_type: FixType,
    /// Since when complete corrections have been arriving without a gap.
    complete_since_us: Option<u64>,
    last_station_us: Option<u64>,
    last_observations_us: [Option<u64>; 4],
    counts: CorrectionCounts,
}

impl GpsReceiver {
    pub fn new(config: GpsConfig) -> Self {
        let mut noise = Noise::new(config.seed);
        // Start the walk in its stationary distribution.
        let walk = noise.normal3(1.0);
        Self {
            config,
            noise,
            walk,
            next_epoch_us: 0,
            last_epoch_us: None,
            fix_type: FixType::NoFix,
            complete_since_us: None,
            last_station_us: None,
            last_observations_us: [None; 4],
            counts: CorrectionCounts::default(),
        }
    }

    pub fn config(&self) -> &GpsConfig {
        &self.config
    }

    /// The fix type of the last epoch.
    pub fn fix_type(&self) -> FixType {
        self.fix_type
    }

    pub fn counts(&self) -> CorrectionCounts {
        self.counts
    }

    /// A correction message reached the receiver at `now_us`.
    pub fn on_correction(&mut self, c: Correction, now_us: u64) {
        match c {
            Correction::Station => {
                self.counts.station += 1;
                self.last_station_us = Some(now_us);
            }
            Correction::Observations(s) => {
                self.counts.observations += 1;
                if let Some(slot) = self.last_observations_us.get_mut(s.index()) {
                    *slot = Some(now_us);
                }
            }
            Correction::Other => self.counts.other += 1,
        }
    }

    fn us(s: f64) -> u64 {
        (s.max(0.0) * 1e6) as u64
    }

    /// Age of the newest observations, µs.
    fn observation_age_us(&self, now_us: u64) -> Option<u64> {
        self.last_observations_us
            .iter()
            .flatten()
            .map(|&t| now_us.saturating_sub(t))
            .min()
    }

    /// Whether complete corrections are arriving now.
    fn complete(&self, now_us: u64) -> bool {
        let station = self
            .last_station_us
            .is_some_and(|t| now_us.saturating_sub(t) <= Self::us(self.config.dgnss_timeout_s));
        let fresh = self
            .observation_age_us(now_us)
            .is_some_and(|a| a <= Self::us(self.config.max_correction_age_s));
        station && fresh
    }

    fn next_fix_type(&mut self, now_us: u64) -> FixType {
        // The streak of complete corrections runs from their arrival, first fix or not.
        let complete = self.complete(now_us);
        let since = if complete {
            Some(*self.complete_since_us.get_or_insert(now_us))
        } else {
            self.complete_since_us = None;
            None
        };
        let c = &self.config;
        if now_us < Self::us(c.time_to_first_fix_s) {
            return FixType::NoFix;
        }
        if let Some(since) = since {
            let streak = now_us - since;
            let earned = if streak >= Self::us(c.fixed_after_s) {
                FixType::RtkFixed
            } else if streak >= Self::us(c.float_after_s) {
                FixType::RtkFloat
            } else {
                FixType::Fix3d
            };
            // A short gap that did not lose the fix keeps it.
            return earned.max(self.fix_type).max(FixType::Fix3d);
        }
        let age = self.observation_age_us(now_us).unwrap_or(u64::MAX);
        if age > Self::us(c.dgnss_timeout_s) {
            self.last_station_us = None;
            self.last_observations_us = [None; 4];
            return FixType::Fix3d;
        }
        match self.fix_type {
            FixType::RtkFixed if age <= Self::us(c.fixed_hold_s) => FixType::RtkFixed,
            FixType::RtkFixed | FixType::RtkFloat => FixType::RtkFloat,
            _ => FixType::Fix3d,
        }
    }

    /// Advance to `now_us` with the true antenna position and velocity; returns the fix when an
    /// epoch fell due (at most one per call: call at least at the navigation rate).
    pub fn step(
        &mut self,
        now_us: u64,
        true_position_ned_m: Vector3<f64>,
        true_velocity_ned_m_s: Vector3<f64>,
    ) -> Option<Fix> {
        if now_us < self.next_epoch_us {
            return None;
        }
        let period_us = Self::us(1.0 / self.config.rate_hz.max(0.1)).max(1);
        self.next_epoch_us = (self.next_epoch_us + period_us).max(now_us + 1);
        let dt_s = self
            .last_epoch_us
            .map_or(0.0, |t| now_us.saturating_sub(t) as f64 * 1e-6);
        self.last_epoch_us = Some(now_us);
        let tau = self.config.walk_correlation_s.max(1e-3);
        let phi = (-dt_s / tau).exp();
        let drive = (1.0 - phi * phi).sqrt();
        for i in 0..3 {
            self.walk[i] = phi * self.walk[i] + drive * self.noise.normal();
        }
        self.fix_type = self.next_fix_type(now_us);
        let acc = match self.fix_type {
            FixType::NoFix => return None,
            FixType::Fix3d => self.config.fix3d,
            FixType::RtkFloat => self.config.float,
            FixType::RtkFixed => self.config.fixed,
        };
        let walk = Vector3::new(
            self.walk.x * acc.walk_h_m,
            self.walk.y * acc.walk_h_m,
            self.walk.z * acc.walk_v_m,
        );
        let white = Vector3::new(
            self.noise.normal() * acc.white_h_m,
            self.noise.normal() * acc.white_h_m,
            self.noise.normal() * acc.white_v_m,
        );
        let velocity = true_velocity_ned_m_s + self.noise.normal3(acc.velocity_m_s);
        Some(Fix {
            time_us: now_us,
            fix_type: self.fix_type,
            position_ned_m: true_position_ned_m + walk + white,
            velocity_ned_m_s: velocity,
            h_acc_m: acc.h(),
            v_acc_m: acc.v(),
            s_acc_m_s: acc.velocity_m_s,
            satellites: self.config.satellites,
            hdop: self.config.hdop,
            vdop: self.config.vdop,
            correction_age_s: self.observation_age_us(now_us).map(|a| a as f64 * 1e-6),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps the receiver at 1 kHz for `seconds` from `from_s`, feeding a complete correction set
    /// every second while `corrections(t)` holds; returns every fix.
    fn run(
        rx: &mut GpsReceiver,
        from_s: f64,
        seconds: f64,
        corrections: impl Fn(f64) -> bool,
    ) -> Vec<Fix> {
        let mut out = Vec::new();
        let start = (from_s * 1000.0) as u64;
        for k in start..start + (seconds * 1000.0) as u64 {
            let now = k * 1000;
            if k % 1000 == 0 && corrections(k as f64 / 1000.0) {
                rx.on_correction(Correction::Station, now);
                rx.on_correction(Correction::Observations(System::Gps), now);
                rx.on_correction(Correction::Observations(System::Galileo), now);
            }
            out.extend(rx.step(now, Vector3::new(10.0, -5.0, -2.0), Vector3::zeros()));
        }
        out
    }

    fn first_time_of(fixes: &[Fix], t: FixType) -> Option<f64> {
        fixes
            .iter()
            .find(|f| f.fix_type == t)
            .map(|f| f.time_us as f64 * 1e-6)
    }

    #[test]
    fn without_corrections_the_fix_is_3d_with_metre_noise_after_the_first_fix() {
        let mut rx = GpsReceiver::new(GpsConfig::default());
        let fixes = run(&mut rx, 0.0, 600.0, |_| false);
        assert_eq!(first_time_of(&fixes, FixType::Fix3d), Some(1.0));
        assert!(fixes.iter().all(|f| f.fix_type == FixType::Fix3d));
        // 5 Hz from the first fix.
        assert_eq!(fixes.len(), 599 * 5);
        let truth = Vector3::new(10.0, -5.0, -2.0);
        let n = fixes.len() as f64;
        let rms_n = (fixes
            .iter()
            .map(|f| (f.position_ned_m.x - truth.x).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        assert!((0.3..3.0).contains(&rms_n), "north rms {rms_n} m");
        // A random walk: consecutive fixes are far closer than the spread.
        let step_rms = (fixes
            .windows(2)
            .map(|w| (w[1].position_ned_m.x - w[0].position_ned_m.x).powi(2))
            .sum::<f64>()
            / (n - 1.0))
            .sqrt();
        assert!(step_rms < rms_n / 2.0, "{step_rms} vs {rms_n}");
        assert!((fixes[0].h_acc_m - 1.005).abs() < 0.01);
    }

    #[test]
    fn complete_corrections_give_float_then_fixed_with_centimetre_noise() {
        let mut rx = GpsReceiver::new(GpsConfig::default());
        let fixes = run(&mut rx, 0.0, 30.0, |_| true);
        assert_eq!(first_time_of(&fixes, FixType::RtkFloat), Some(2.0));
        assert_eq!(first_time_of(&fixes, FixType::RtkFixed), Some(6.0));
        let fixed: Vec<_> = fixes
            .iter()
            .filter(|f| f.fix_type == FixType::RtkFixed)
            .collect();
        assert!(fixed.iter().all(|f| f.h_acc_m < 0.01));
        let worst = fixed
            .iter()
            .map(|f| {
                (f.position_ned_m - Vector3::new(10.0, -5.0, -2.0))
                    .xy()
                    .norm()
            })
            .fold(0.0, f64::max);
        assert!(worst < 0.06, "fixed horizontal error {worst} m");
        assert_eq!(rx.counts().station, 30);
        assert_eq!(rx.counts().observations, 60);
    }

    #[test]
    fn observations_without_a_station_message_are_not_enough_for_rtk() {
        let mut rx = GpsReceiver::new(GpsConfig::default());
        for k in 0..20_000u64 {
            let now = k * 1000;
            if k % 1000 == 0 {
                rx.on_correction(Correction::Observations(System::Gps), now);
            }
            let _ = rx.step(now, Vector3::zeros(), Vector3::zeros());
        }
        assert_eq!(rx.fix_type(), FixType::Fix3d);
    }

    #[test]
    fn corrections_slower_than_half_a_hertz_are_not_complete() {
        let mut rx = GpsReceiver::new(GpsConfig::default());
        // Every 3 s: each set is older than 2 s before the next comes.
        let fixes = run(&mut rx, 0.0, 30.0, |t| (t as u64).is_multiple_of(3));
        assert!(
            fixes.iter().all(|f| f.fix_type <= FixType::RtkFloat),
            "never fixed"
        );
        assert!(first_time_of(&fixes, FixType::RtkFixed).is_none());
    }

    #[test]
    fn when_corrections_stop_fixed_is_held_then_float_then_3d_after_the_dgnss_timeout() {
        let mut rx = GpsReceiver::new(GpsConfig::default());
        let _ = run(&mut rx, 0.0, 20.0, |_| true);
        assert_eq!(rx.fix_type(), FixType::RtkFixed);
        // The last set came at t = 19 s.
        let after = run(&mut rx, 20.0, 60.0, |_| false);
        let t_float = first_time_of(&after, FixType::RtkFloat).unwrap();
        assert!((24.0..24.5).contains(&t_float), "float at {t_float} s");
        let t_3d = first_time_of(&after, FixType::Fix3d).unwrap();
        assert!((79.0..79.5).contains(&t_3d), "3d at {t_3d} s");
        let last = after.last().unwrap();
        assert!(last.h_acc_m > 0.5, "metre accuracy again");
        // Corrections back: float, then fixed, from the start again.
        let back = run(&mut rx, 80.0, 10.0, |_| true);
        assert_eq!(first_time_of(&back, FixType::RtkFloat), Some(82.0));
        assert_eq!(first_time_of(&back, FixType::RtkFixed), Some(86.0));
    }

    #[test]
    fn the_same_seed_gives_the_same_fixes() {
        let mut a = GpsReceiver::new(GpsConfig::default());
        let mut b = GpsReceiver::new(GpsConfig::default());
        assert_eq!(
            run(&mut a, 0.0, 10.0, |_| true),
            run(&mut b, 0.0, 10.0, |_| true)
        );
    }
}
