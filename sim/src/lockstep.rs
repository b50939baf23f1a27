//! The lockstep simulator: physics, sensors, a motion-capture source and the simulated flight
//! controller advanced together on one fixed clock, as fast as the CPU allows. This is what the
//! tests, the autotuner and the benchmark drive; the SITL layer wraps the same [`Sim`] with
//! MAVLink and a real-time or scaled-time pacer.
//!
//! Per physics tick (1 kHz by default): motion-capture samples that have "arrived" are handed to
//! the estimator; on IMU ticks (500 Hz) the IMU is sampled from the true state (gyro with a
//! constant bias and white noise, accelerometer with white noise) and the flight controller runs;
//! then the physics integrates one step with the motor commands. Every random draw comes from
//! seeded ChaCha streams, so the same configuration and inputs give bit-identical runs.
//!
//! Motion capture (the paper's OptiTrack arena, §IV.A): the IMU pose at 60 Hz, sub-millimetre
//! noise, ~50 ms transport delay, with a choice of how the sample is stamped — at its true sample
//! time (as with a converged TIMESYNC), at its arrival, or off by a fixed error.
//!
//! Known limits: the accelerometer reads the specific force at the CoG (the lever arm from the CoG
//! to the IMU is ignored) as of the start of the previous physics tick (≤ 1 ms old); no IMU
//! vibration, clipping or temperature drift.

use crate::dynamics::{Airframe, AirframeError, BodyState, Environment, Physics, RigAxis};
use crate::estimator::{Estimate, ImuSample, VisionSample};
use crate::math::Noise;
use crate::params::{ParamError, ParamStore};
use crate::vehicle::{
    CommandError, FlightMode, LoopRates, OffboardSetpoint, Vehicle, VehicleStatus,
};
use nalgebra::{UnitQuaternion, Vector3};
use parcelgcs_airframe::AssembledDrone;
use std::collections::VecDeque;

/// How motion-capture samples are stamped when they reach the estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stamping {
    /// The true sample time in the vehicle's clock (a converged TIMESYNC and honest `time_usec`).
    SampleTime,
    /// The arrival time (no TIMESYNC yet: PX4 then takes the arrival time).
    ArrivalTime,
    /// The sample time off by this many microseconds (a wrong clock on the sender).
    Offset { error_us: i64 },
}

/// The motion-capture source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapConfig {
    pub rate_hz: f64,
    pub latency_s: f64,
    pub position_noise_m: f64,
    pub attitude_noise_rad: f64,
    pub stamping: Stamping,
}

impl Default for MocapConfig {
    /// The paper's indoor set-up: 60 Hz, ~50 ms delay, sub-millimetre accuracy.
    fn default() -> Self {
        Self {
            rate_hz: 60.0,
            latency_s: 0.05,
            position_noise_m: 0.0005,
            attitude_noise_rad: 0.002,
            stamping: Stamping::SampleTime,
        }
    }
}

/// IMU error model (a good MEMS IMU after PX4's calibration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuNoise {
    pub gyro_noise_rad_s: f64,
    pub gyro_bias_rad_s: f64,
    pub accel_noise_m_s2: f64,
}

impl Default for ImuNoise {
    fn default() -> Self {
        Self {
            gyro_noise_rad_s: 0.003,
            gyro_bias_rad_s: 0.005,
            accel_noise_m_s2: 0.05,
        }
    }
}

/// Everything that defines a run besides the airframe and the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Physics rate, Hz; 1e6 / rate must be a whole number of microseconds, ≥ 500 Hz.
    pub physics_hz: u32,
    /// IMU and rate-loop rate, Hz; must divide the physics rate.
    pub imu_hz: u32,
    pub environment: Environment,
    /// `None`: no motion capture (feed vision with [`Sim::push_vision`]).
    pub mocap: Option<MocapConfig>,
    pub imu_noise: ImuNoise,
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            physics_hz: 1000,
            imu_hz: 500,
            environment: Environment::default(),
            mocap: Some(MocapConfig::default()),
            imu_noise: ImuNoise::default(),
            seed: 1,
        }
    }
}

/// Why a simulation cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Airframe(#[from] AirframeError),
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error("physics rate {physics_hz} Hz must be at least 500 Hz and give whole microseconds")]
    BadPhysicsRate { physics_hz: u32 },
    #[error("IMU rate {imu_hz} Hz must divide the physics rate {physics_hz} Hz")]
    BadImuRate { imu_hz: u32, physics_hz: u32 },
    #[error("CA_ROTOR_COUNT is {param_count} but the airframe has {rotors} rotors")]
    GeometryMismatch { param_count: i32, rotors: usize },
}

/// The true state as an outside observer sees it, at the IMU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub time_us: u64,
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub rate_frd_rad_s: Vector3<f64>,
}

#[derive(Debug, Clone)]
pub struct Sim {
    physics: Physics,
    vehicle: Vehicle,
    tick_us: u64,
    imu_divider: u64,
    ticks: u64,
    pending_s: f64,
    imu_noise: ImuNoise,
    gyro_bias: Vector3<f64>,
    imu_rng: Noise,
    mocap: Option<MocapConfig>,
    mocap_rng: Noise,
    next_mocap_us: f64,
    inflight: VecDeque<(u64, VisionSample)>,
}

impl Sim {
    /// A drone resting on the ground at the origin, its control-allocation geometry written to
    /// the parameter store from the airframe (as the daemon uploads it), everything else at PX4's
    /// defaults.
    pub fn new(drone: &AssembledDrone, config: SimConfig) -> Result<Self, SimError> {
        let mut params = ParamStore::new();
        params.apply_geometry(drone)?;
        Self::with_params(drone, config, params)
    }

    /// As [`Sim::new`] with a given parameter store (e.g. tuned gains).
    pub fn with_params(
        drone: &AssembledDrone,
        config: SimConfig,
        params: ParamStore,
    ) -> Result<Self, SimError> {
        let hz = config.physics_hz;
        if hz < 500 || !1_000_000u32.is_multiple_of(hz) {
            return Err(SimError::BadPhysicsRate { physics_hz: hz });
        }
        if config.imu_hz == 0 || config.imu_hz > hz || !hz.is_multiple_of(config.imu_hz) {
            return Err(SimError::BadImuRate {
                imu_hz: config.imu_hz,
                physics_hz: hz,
            });
        }
        let airframe = Airframe::from_drone(drone)?;
        // A store written for another airframe would mix for the wrong motors.
        let param_count = params.int("CA_ROTOR_COUNT");
        if usize::try_from(param_count).ok() != Some(airframe.rotor_count()) {
            return Err(SimError::GeometryMismatch {
                param_count,
                rotors: airframe.rotor_count(),
            });
        }
        let physics = Physics::on_ground(airframe, config.environment.clone(), config.seed);
        let rates = LoopRates {
            imu_hz: f64::from(config.imu_hz),
            ..LoopRates::default()
        };
        let vehicle = Vehicle::new(params, rates);
        let mut imu_rng = Noise::new(config.seed ^ 0x494d_5500);
        let gyro_bias = imu_rng.normal3(config.imu_noise.gyro_bias_rad_s);
        Ok(Self {
            physics,
            vehicle,
            tick_us: u64::from(1_000_000 / hz),
            imu_divider: u64::from(hz / config.imu_hz),
            ticks: 0,
            pending_s: 0.0,
            imu_noise: config.imu_noise,
            gyro_bias,
            imu_rng,
            mocap: config.mocap,
            mocap_rng: Noise::new(config.seed ^ 0x4d4f_4341),
            next_mocap_us: 0.0,
            inflight: VecDeque::with_capacity(16),
        })
    }

    pub fn time_us(&self) -> u64 {
        self.ticks * self.tick_us
    }

    pub fn time_s(&self) -> f64 {
        self.time_us() as f64 * 1e-6
    }

    pub fn physics(&self) -> &Physics {
        &self.physics
    }

    pub fn physics_mut(&mut self) -> &mut Physics {
        &mut self.physics
    }

    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    pub fn vehicle_mut(&mut self) -> &mut Vehicle {
        &mut self.vehicle
    }

    pub fn params(&self) -> &ParamStore {
        self.vehicle.params()
    }

    pub fn params_mut(&mut self) -> &mut ParamStore {
        self.vehicle.params_mut()
    }

    pub fn status(&self) -> VehicleStatus {
        self.vehicle.status()
    }

    pub fn estimate(&self) -> Estimate {
        self.vehicle.estimate()
    }

    pub fn truth(&self) -> Truth {
        let s: &BodyState = self.physics.state();
        Truth {
            time_us: self.time_us(),
            position_ned_m: self.physics.imu_position_ned_m(),
            velocity_ned_m_s: self.physics.imu_velocity_ned_m_s(),
            attitude: s.attitude,
            rate_frd_rad_s: s.rate_frd_rad_s,
        }
    }

    pub fn arm(&mut self) -> Result<(), CommandError> {
        self.vehicle.arm()
    }

    pub fn disarm(&mut self) {
        self.vehicle.disarm()
    }

    pub fn set_mode(&mut self, mode: FlightMode) -> Result<(), CommandError> {
        self.vehicle.set_mode(mode)
    }

    pub fn takeoff(&mut self, altitude_m: Option<f64>) -> Result<(), CommandError> {
        self.vehicle.takeoff(altitude_m)
    }

    pub fn set_offboard_setpoint(&mut self, sp: OffboardSetpoint) {
        self.vehicle.set_offboard_setpoint(sp)
    }

    /// Lock the drone on the one-axis rig (or release it).
    pub fn set_rig(&mut self, axis: Option<RigAxis>) {
        self.physics.set_rig(axis)
    }

    /// Hand a vision sample to the estimator now; its stamp must already be in the vehicle
    /// clock.
    pub fn push_vision(&mut self, s: VisionSample) {
        self.vehicle.push_vision(s)
    }

    /// An ODOMETRY pose from outside: `time_usec` in the sender's clock, mapped as PX4's
    /// `Timesync::sync_stamp` does — through the offset (local = remote + offset) once TIMESYNC has
    /// converged, else the arrival time (now).
    pub fn push_odometry(
        &mut self,
        time_usec: u64,
        position_ned_m: Vector3<f64>,
        attitude: UnitQuaternion<f64>,
        converged_offset_us: Option<i64>,
    ) {
        let now = self.time_us();
        let stamp = match converged_offset_us {
            Some(off) => {
                let t = time_usec as i128 + i128::from(off);
                if t > 0 && t <= i128::from(u64::MAX) {
                    t as u64
                } else {
                    now
                }
            }
            None => now,
        };
        self.vehicle.push_vision(VisionSample {
            sample_time_us: stamp,
            position_ned_m,
            attitude,
        });
    }

    /// Advance by `dt_s` seconds (whole physics ticks; a remainder carries over to the next call).
    pub fn step(&mut self, dt_s: f64) {
        if !dt_s.is_finite() || dt_s <= 0.0 {
            return;
        }
        let tick_s = self.tick_us as f64 * 1e-6;
        self.pending_s += dt_s;
        let n = ((self.pending_s + 1e-9) / tick_s).floor();
        self.pending_s -= n * tick_s;
        for _ in 0..n as u64 {
            self.tick();
        }
    }

    /// Advance by whole physics ticks.
    pub fn step_ticks(&mut self, n: u64) {
        for _ in 0..n {
            self.tick();
        }
    }

    /// Run until `done` holds or `timeout_s` of simulated time passes; true if it held.
    pub fn run_until(&mut self, timeout_s: f64, mut done: impl FnMut(&Sim) -> bool) -> bool {
        let end = self.time_us() + (timeout_s.max(0.0) * 1e6) as u64;
        while self.time_us() < end {
            if done(self) {
                return true;
            }
            self.tick();
        }
        done(self)
    }

    fn tick(&mut self) {
        let now = self.time_us();
        if let Some(m) = self.mocap {
            if now as f64 >= self.next_mocap_us {
                self.next_mocap_us += 1e6 / m.rate_hz.max(1.0);
                let pos =
                    self.physics.imu_position_ned_m() + self.mocap_rng.normal3(m.position_noise_m);
                let att = self.physics.state().attitude
                    * UnitQuaternion::from_scaled_axis(
                        self.mocap_rng.normal3(m.attitude_noise_rad),
                    );
                let arrival = now + (m.latency_s.max(0.0) * 1e6) as u64;
                let stamp = match m.stamping {
                    Stamping::SampleTime => now,
                    Stamping::ArrivalTime => arrival,
                    Stamping::Offset { error_us } => (now as i64 + error_us).max(0) as u64,
                };
                self.inflight.push_back((
                    arrival,
                    VisionSample {
                        sample_time_us: stamp,
                        position_ned_m: pos,
                        attitude: att,
                    },
                ));
            }
            while self.inflight.front().is_some_and(|(a, _)| *a <= now) {
                if let Some((_, s)) = self.inflight.pop_front() {
                    self.vehicle.push_vision(s);
                }
            }
        }
        if self.ticks.is_multiple_of(self.imu_divider) {
            let s = self.physics.state();
            let n = &self.imu_noise;
            let gyro = s.rate_frd_rad_s + self.gyro_bias + self.imu_rng.normal3(n.gyro_noise_rad_s);
            // The loads of the last step's first RK4 stage: at most one physics tick (1 ms) old,
            // and it saves a fifth derivative evaluation per IMU sample.
            let loads = if self.ticks == 0 {
                self.physics.loads_now(self.vehicle.motors())
            } else {
                *self.physics.loads()
            };
            let accel = loads.specific_force_frd_m_s2 + self.imu_rng.normal3(n.accel_noise_m_s2);
            self.vehicle.on_imu(ImuSample {
                time_us: now,
                dt_s: (self.tick_us * self.imu_divider) as f64 * 1e-6,
                gyro_rad_s: gyro,
                accel_m_s2: accel,
            });
        }
        let tick_s = self.tick_us as f64 * 1e-6;
        self.physics.step(tick_s, self.vehicle.motors());
        self.ticks += 1;
    }
}
