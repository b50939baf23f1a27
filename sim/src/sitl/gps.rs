//! The SITL vehicle's GPS module (an RTK rover with a compass, as the Pixhawk 4's GPS puck or a
//! u-blox F9P board): RTCM corrections in as GPS_RTCM_DATA, GNSS fixes out to the estimator and
//! as GPS_RAW_INT.
//!
//! What it owns:
//! - Corrections, as PX4 handles them: each GPS_RTCM_DATA goes through the PX4-rule
//!   [`Reassembler`] (the one the relay is tested against), and every delivered buffer through an
//!   RTCM3 [`Framer`], because PX4 hands the buffers to the GPS driver as a byte stream and long
//!   data arrives as QGC-style unfragmented chunks. Each frame with a good CRC-24Q is given to the
//!   [`GpsReceiver`] as a [`Correction`]. [`RtcmCounters`] count GPS_RTCM_DATA messages, frames
//!   reassembled, messages the reassembler rejected and frames whose CRC failed.
//! - Fixes: the receiver is stepped with the true IMU position and velocity; each fix reaches the
//!   autopilot [`GpsConfig::latency_s`] later, goes to the estimator stamped on arrival (EKF2
//!   subtracts `EKF2_GPS_DELAY`) together with the compass heading of the epoch, and is streamed
//!   as GPS_RAW_INT at the receiver's 5 Hz (PX4 streams GPS_RAW_INT at the receiver rate on a
//!   GCS link, up to 10 Hz).
//! - GPS_RAW_INT in MAVLink's units: latitude/longitude in 1e-7 degrees and altitude in mm above
//!   mean sea level about PX4 SITL's home; `eph`/`epv` are HDOP/VDOP × 100; ground speed in
//!   cm/s, course over ground in centidegrees (65535 below 0.5 m/s, as u-blox reports no
//!   heading of motion then); the extension fields `h_acc`/`v_acc` in mm, `vel_acc` in mm/s and
//!   `alt_ellipsoid` in mm; `yaw` 0 (no dual-antenna heading). `time_usec` is time since boot
//!   (the spec allows it; the simulator has no UNIX clock).
//!
//! Known limits: the geoid separation is taken as 0 (`alt_ellipsoid` = `alt`); the compass is a
//! heading with white noise (no field model, no declination, no motor interference); GPS_RTCM_DATA
//! is accepted from any sender, as PX4 does.

use std::collections::VecDeque;
use std::time::Duration;

use crate::estimator::GnssSample;
use crate::gps::{Correction, Fix, FixType, GpsConfig, GpsReceiver, System};
use crate::lockstep::Sim;
use crate::math::{Noise, yaw_of};
use parcelgcs_protocols::mav::common::{
    GPS_RAW_INT_DATA, GPS_RTCM_DATA_DATA, GpsFixType, MavMessage,
};
use parcelgcs_protocols::rtcm::gps_rtcm::{Reassembler, ReassemblerStats};
use parcelgcs_protocols::rtcm::{Constellation, Framer, MessageType};

use super::logic::{EARTH_RADIUS_M, HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG};

/// Compass heading noise, rad (an IST8310 after calibration, ~2°).
const COMPASS_NOISE_RAD: f64 = 0.03;
/// Below this ground speed the course over ground is reported unknown, m/s.
const COG_MIN_SPEED_M_S: f64 = 0.5;

/// What happened to the corrections the vehicle was sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtcmCounters {
    /// GPS_RTCM_DATA messages received.
    pub messages: u64,
    /// RTCM3 frames reassembled with a good CRC and given to the receiver.
    pub frames: u64,
    /// GPS_RTCM_DATA messages the PX4-rule reassembler rejected.
    pub rejected: u64,
    /// Reassembled frames whose CRC-24Q failed.
    pub crc_failures: u64,
}

/// The GPS module of the SITL vehicle.
#[derive(Debug)]
pub struct GpsModule {
    receiver: GpsReceiver,
    reassembler: Reassembler,
    framer: Framer,
    counters: RtcmCounters,
    compass: Noise,
    /// Fixes on their way to the autopilot: (arrival time, fix, compass heading).
    inflight: VecDeque<(u64, Fix, f64)>,
    last_fix: Option<Fix>,
}

/// What a frame's message number means to the receiver.
fn correction_of(number: u16) -> Correction {
    match MessageType::from_number(number) {
        MessageType::StationArp | MessageType::StationArpWithHeight => Correction::Station,
        MessageType::Msm {
            constellation,
            level: 4..=7,
        } => match constellation {
            Constellation::Gps => Correction::Observations(System::Gps),
            Constellation::Glonass => Correction::Observations(System::Glonass),
            Constellation::Galileo => Correction::Observations(System::Galileo),
            Constellation::Beidou => Correction::Observations(System::Beidou),
            _ => Correction::Other,
        },
        _ => Correction::Other,
    }
}

/// Latitude and longitude (degrees) of a NED offset from PX4 SITL's home.
pub fn global_of(position_ned_m: &nalgebra::Vector3<f64>) -> (f64, f64) {
    let lat = HOME_LAT_DEG + (position_ned_m.x / EARTH_RADIUS_M).to_degrees();
    let lon = HOME_LON_DEG
        + (position_ned_m.y / (EARTH_RADIUS_M * HOME_LAT_DEG.to_radians().cos())).to_degrees();
    (lat, lon)
}

fn saturating_u16(x: f64) -> u16 {
    if x.is_finite() {
        x.round().clamp(0.0, f64::from(u16::MAX - 1)) as u16
    } else {
        u16::MAX
    }
}

fn saturating_u32(x: f64) -> u32 {
    if x.is_finite() {
        x.round().clamp(0.0, f64::from(u32::MAX - 1)) as u32
    } else {
        u32::MAX
    }
}

/// GPS_RAW_INT of a fix (see the module doc for the units).
pub fn gps_raw_int(fix: &Fix) -> MavMessage {
    let (lat, lon) = global_of(&fix.position_ned_m);
    let alt_mm = ((HOME_ALT_M - fix.position_ned_m.z) * 1000.0).round() as i32;
    let v = fix.velocity_ned_m_s;
    let speed = v.x.hypot(v.y);
    let cog = if speed >= COG_MIN_SPEED_M_S {
        saturating_u16(v.y.atan2(v.x).to_degrees().rem_euclid(360.0) * 100.0) % 36000
    } else {
        u16::MAX
    };
    MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
        time_usec: fix.time_us,
        lat: (lat * 1e7).round() as i32,
        lon: (lon * 1e7).round() as i32,
        alt: alt_mm,
        eph: saturating_u16(fix.hdop * 100.0),
        epv: saturating_u16(fix.vdop * 100.0),
        vel: saturating_u16(speed * 100.0),
        cog,
        fix_type: match fix.fix_type {
            FixType::NoFix => GpsFixType::GPS_FIX_TYPE_NO_FIX,
            FixType::Fix3d => GpsFixType::GPS_FIX_TYPE_3D_FIX,
            FixType::RtkFloat => GpsFixType::GPS_FIX_TYPE_RTK_FLOAT,
            FixType::RtkFixed => GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
        },
        satellites_visible: fix.satellites,
        alt_ellipsoid: alt_mm,
        h_acc: saturating_u32(fix.h_acc_m * 1000.0),
        v_acc: saturating_u32(fix.v_acc_m * 1000.0),
        vel_acc: saturating_u32(fix.s_acc_m_s * 1000.0),
        hdg_acc: 0,
        yaw: 0,
    })
}

impl GpsModule {
    pub fn new(config: GpsConfig) -> Self {
        let compass = Noise::new(config.seed ^ 0x434f_4d50);
        Self {
            receiver: GpsReceiver::new(config),
            reassembler: Reassembler::new(),
            framer: Framer::new(),
            counters: RtcmCounters::default(),
            compass,
            inflight: VecDeque::with_capacity(4),
            last_fix: None,
        }
    }

    pub fn receiver(&self) -> &GpsReceiver {
        &self.receiver
    }

    pub fn counters(&self) -> RtcmCounters {
        self.counters
    }

    /// The reassembler's own counters (timeouts, dropped partial buffers).
    pub fn reassembler_stats(&self) -> ReassemblerStats {
        self.reassembler.stats()
    }

    /// The last fix that reached the autopilot.
    pub fn last_fix(&self) -> Option<&Fix> {
        self.last_fix.as_ref()
    }

    /// One GPS_RTCM_DATA from the ground, at simulated time `now_us`.
    pub fn on_rtcm(&mut self, msg: &GPS_RTCM_DATA_DATA, now_us: u64) {
        self.counters.messages += 1;
        match self.reassembler.push(msg, Duration::from_micros(now_us)) {
            Ok(Some(data)) => self.framer.push(data),
            Ok(None) => return,
            Err(_) => {
                self.counters.rejected += 1;
                return;
            }
        }
        let before = self.framer.stats().crc_failures;
        while let Some(frame) = self.framer.next_frame() {
            self.counters.frames += 1;
            let c = frame
                .message_number()
                .map_or(Correction::Other, correction_of);
            self.receiver.on_correction(c, now_us);
        }
        self.counters.crc_failures += self.framer.stats().crc_failures - before;
    }

    /// Called once per simulation slice (≤ 1 ms): steps the receiver on the true state, hands
    /// arrived fixes to the estimator and returns their GPS_RAW_INT.
    pub fn step(&mut self, sim: &mut Sim) -> Option<MavMessage> {
        let now = sim.time_us();
        let truth = sim.truth();
        if let Some(fix) = self
            .receiver
            .step(now, truth.position_ned_m, truth.velocity_ned_m_s)
        {
            let heading = yaw_of(&truth.attitude) + COMPASS_NOISE_RAD * self.compass.normal();
            let latency = (self.receiver.config().latency_s.max(0.0) * 1e6) as u64;
            self.inflight.push_back((now + latency, fix, heading));
        }
        let mut out = None;
        while self.inflight.front().is_some_and(|(a, _, _)| *a <= now) {
            let Some((arrival, fix, heading)) = self.inflight.pop_front() else {
                break;
            };
            sim.vehicle_mut().push_gnss(GnssSample {
                sample_time_us: arrival,
                position_ned_m: fix.position_ned_m,
                velocity_ned_m_s: fix.velocity_ned_m_s,
                h_acc_m: fix.h_acc_m,
                v_acc_m: fix.v_acc_m,
                s_acc_m_s: fix.s_acc_m_s,
                heading: Some((crate::math::wrap_pi(heading), COMPASS_NOISE_RAD)),
            });
            self.last_fix = Some(fix);
            out = Some(gps_raw_int(&fix));
        }
        out
    }
}

#[cfg(test)]
mod tests;
