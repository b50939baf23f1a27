//! The SITL vehicle's power system: one battery per propulsion module, drained by the current
//! its motor draws, and the module's UAVCAN power board reporting it on the CAN bus; what PX4
//! makes of those reports (at most four BATTERY_STATUS instances, SYS_STATUS from the lowest);
//! and the SLCAN adapter through which a ground station on a serial port or pty hears the bus.
//!
//! Why it exists: the paper's ground station watches every module's battery over UAVCAN because
//! PX4 tracks only four; issue 9's end-to-end test flies the simulator with two weak modules and
//! needs their sag and drain to follow the load, and the daemon's battery actor to hear them.
//!
//! Current model (no measured motor table exists in the catalog, so it is derived from the
//! module's figures): thrust T = `max_thrust_n`·w² from the simulated rotor speed w; the ideal
//! induced power of momentum theory T^1.5 / √(2ρA) over the propeller disc A, divided by a
//! figure of merit (0.6, typical of small fixed-pitch propellers, Leishman, *Principles of
//! Helicopter Aerodynamics*, ch. 2) and a motor-and-ESC efficiency (0.75: ~0.8 motor × ~0.95
//! ESC at part load) is the electric power at the pack; the pack model turns it into a current
//! at its sagged voltage ([`BatteryModel::step_power`]), plus the ESC's and board's quiescent
//! 0.05 A. For the default catalog module (8.34 N, 9.4 in) that is ~3.5 A at 4 N of thrust and
//! ~11 A at full thrust on 4S, the range DJI publishes for the E305 set.
//!
//! Node ids: board k of [`PowerConfig::boards`] sits on motor `motor` (1-based, as in the plan);
//! with no list, motor m's board has node id `first_node_id + m − 1`. The battery actor's
//! `[[battery.module]]` table must name the same pairs (node id → motor), so tests build both
//! from one list.
//!
//! PX4's instances: PX4's UAVCAN battery bridge gives each node id it hears a `battery_status`
//! instance in order of first arrival, up to four, and ignores the rest. All boards here speak
//! first in board order at start, so **instances 0..3 are the first four boards of the list**
//! (motors 1..4 with the default list); BATTERY_STATUS goes out with `id` = instance (0..3).
//! (PX4's UAVCAN bridge stores the node id in `battery_status.id`, and what its MAVLink stream
//! derives from that differs between versions; the instance is used here so the daemon's
//! `mavlink_battery_id` table names 0..3.)
//! SYS_STATUS reports the instance with the lowest remaining charge, as PX4's SYS_STATUS stream
//! does.
//!
//! The SLCAN adapter behaves as a Lawicel one: it forwards bus traffic only once the host has
//! sent `O` (or `L`), answers set-up commands with CR (BEL for a bit-rate change while open, or
//! a line it cannot parse), and stops forwarding at `C`.
//!
//! Known limits: thrust does not fall as the pack sags (PX4's battery scaling of thrust would
//! hide most of it anyway); no bus arbitration among boards (frames leave in board order); the
//! host's own frames are acknowledged and dropped (nothing on the simulated bus listens);
//! BatteryInfo has no cell voltages, so BATTERY_STATUS carries the pack voltage in cell 0 as the
//! MAVLink spec asks.

use crate::battery::{BatteryModel, BatteryParams, PowerBoard};
use crate::lockstep::Sim;
use parcelgcs_airframe::AssembledDrone;
use parcelgcs_airframe::catalog::Catalog;
use parcelgcs_protocols::dronecan::{BatteryStatusFlags, MAX_NODE_ID};
use parcelgcs_protocols::mav::common::*;
use parcelgcs_protocols::slcan::{self, SlcanDecoder, SlcanMessage};

/// PX4's `battery_status_s::MAX_INSTANCES`.
pub const PX4_MAX_BATTERIES: usize = 4;
/// First node id of the default board list (the battery actor's tests start there too).
pub const DEFAULT_FIRST_NODE_ID: u8 = 20;
/// SLCAN bytes kept for a host that does not read, ~2 s of 16 boards at 10 Hz.
const OUT_CAP: usize = 256 * 1024;
/// PX4's BAT_LOW_THR, BAT_CRIT_THR and BAT_EMERGEN_THR defaults (fractions of charge).
const PX4_LOW: f64 = 0.15;
const PX4_CRITICAL: f64 = 0.07;
const PX4_EMERGENCY: f64 = 0.05;

/// Electric power of a propulsion module from its thrust.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PropulsionPower {
    /// Ideal induced power over actual rotor power.
    pub figure_of_merit: f64,
    /// Shaft power over electric power at the pack (motor and ESC).
    pub drive_efficiency: f64,
    /// ESC and power board at rest, amperes.
    pub quiescent_a: f64,
}

impl Default for PropulsionPower {
    /// The figures of the module doc: FM 0.6, drive 0.75, 0.05 A at rest.
    fn default() -> Self {
        Self {
            figure_of_merit: 0.6,
            drive_efficiency: 0.75,
            quiescent_a: 0.05,
        }
    }
}

impl PropulsionPower {
    /// Electric power, watts, for `thrust_n` from a propeller of `diameter_m` in air of
    /// `air_density` kg/m³ (floored at 0.1 so a vacuum test environment stays finite).
    pub fn electric_power_w(&self, thrust_n: f64, diameter_m: f64, air_density: f64) -> f64 {
        let t = thrust_n.max(0.0);
        let area = std::f64::consts::PI * (diameter_m.max(1e-3) / 2.0).powi(2);
        let ideal = t.powf(1.5) / (2.0 * air_density.max(0.1) * area).sqrt();
        ideal / (self.figure_of_merit * self.drive_efficiency).max(1e-3)
    }
}

/// One module's power board and pack.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardConfig {
    /// DroneCAN node id, 1..=127.
    pub node_id: u8,
    /// The motor it powers, 1-based as in the plan.
    pub motor: u32,
    pub pack: BatteryParams,
    /// State of charge at start, 0..=1.
    pub initial_soc: f64,
}

/// The power system of the SITL vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct PowerConfig {
    /// The boards; empty means one per motor, numbered from `first_node_id`, each with
    /// `default_pack` at `default_soc`.
    pub boards: Vec<BoardConfig>,
    pub first_node_id: u8,
    /// `None`: the default catalog's propulsion pack (4S 1000 mAh).
    pub default_pack: Option<BatteryParams>,
    pub default_soc: f64,
    /// BatteryInfo broadcasts per second and board: 10 Hz, the rate issue 9's 128-module
    /// budget assumes (the DSDL suggests 0.2–1 Hz; faster boards exist and the actor's hold and
    /// loss timers need several reports in their windows).
    pub info_hz: u32,
    /// NodeStatus per second: 1 Hz, DroneCAN's MAX_BROADCASTING_PERIOD_MS of 1000.
    pub status_hz: u32,
    pub propulsion: PropulsionPower,
}

impl Default for PowerConfig {
    fn default() -> Self {
        Self {
            boards: Vec::new(),
            first_node_id: DEFAULT_FIRST_NODE_ID,
            default_pack: None,
            default_soc: 1.0,
            info_hz: 10,
            status_hz: 1,
            propulsion: PropulsionPower::default(),
        }
    }
}

impl PowerConfig {
    /// The default catalog's pack, or a 4S 1000 mAh one should it not parse (it is built in and
    /// tested to).
    pub fn catalog_pack() -> BatteryParams {
        Catalog::default_catalog()
            .map(|c| BatteryParams::from_catalog(&c.propulsion))
            .unwrap_or_else(|_| BatteryParams::lipo(4, 1.0))
    }

    /// The boards for a drone of `rotors` motors: the list, or the default one.
    pub fn boards_for(&self, rotors: usize) -> Vec<BoardConfig> {
        if !self.boards.is_empty() {
            return self.boards.clone();
        }
        let pack = self.default_pack.unwrap_or_else(Self::catalog_pack);
        (0..rotors)
            .map(|k| BoardConfig {
                node_id: self.first_node_id.saturating_add(k.min(255) as u8),
                motor: k as u32 + 1,
                pack,
                initial_soc: self.default_soc,
            })
            .collect()
    }
}

/// Why a power configuration was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PowerError {
    #[error("power board node id {node_id} is outside 1..=127")]
    BadNodeId { node_id: u8 },
    #[error("power board node id {node_id} is used twice")]
    DuplicateNodeId { node_id: u8 },
    #[error("power board on motor {motor}, but the drone has motors 1..={rotors}")]
    NoSuchMotor { motor: u32, rotors: usize },
    #[error("initial state of charge {soc} of node {node_id} is not in 0..=1")]
    BadSoc { node_id: u8, soc: f64 },
    #[error("rate {hz} Hz of {what} must be 1..=1000")]
    BadRate { what: &'static str, hz: u32 },
}

/// A module as simulated.
#[derive(Debug, Clone)]
struct Module {
    motor: u32,
    rotor: usize,
    diameter_m: f64,
    board: PowerBoard,
    model: BatteryModel,
}

/// One module's battery, read-only (tests, logs).
#[derive(Debug, Clone, Copy)]
pub struct ModuleView<'a> {
    pub node_id: u8,
    pub motor: u32,
    pub battery: &'a BatteryModel,
}

/// The power system, sans-IO: stepped with the simulation, SLCAN bytes in and out.
#[derive(Debug)]
pub struct Power {
    modules: Vec<Module>,
    propulsion: PropulsionPower,
    info_period_us: u64,
    status_period_us: u64,
    next_info_us: u64,
    next_status_us: u64,
    /// Module indices in PX4's instance order.
    px4: Vec<usize>,
    host: SlcanDecoder,
    open: bool,
    out: Vec<u8>,
    /// SLCAN bytes dropped because the host did not read them.
    dropped_bytes: u64,
    encode_errors: u64,
}

impl Power {
    pub fn new(drone: &AssembledDrone, config: &PowerConfig) -> Result<Self, PowerError> {
        for (what, hz) in [("info_hz", config.info_hz), ("status_hz", config.status_hz)] {
            if !(1..=1000).contains(&hz) {
                return Err(PowerError::BadRate { what, hz });
            }
        }
        let rotors = drone.rotors.len();
        let mut modules: Vec<Module> = Vec::new();
        for b in config.boards_for(rotors) {
            if b.node_id == 0 || b.node_id > MAX_NODE_ID {
                return Err(PowerError::BadNodeId { node_id: b.node_id });
            }
            if modules.iter().any(|m| m.board.node_id == b.node_id) {
                return Err(PowerError::DuplicateNodeId { node_id: b.node_id });
            }
            if !(0.0..=1.0).contains(&b.initial_soc) {
                return Err(PowerError::BadSoc {
                    node_id: b.node_id,
                    soc: b.initial_soc,
                });
            }
            let rotor = (b.motor as usize).wrapping_sub(1);
            let Some(spec) = drone.rotors.get(rotor) else {
                return Err(PowerError::NoSuchMotor {
                    motor: b.motor,
                    rotors,
                });
            };
            // battery_id: the board's index on its module, 0 (one pack per module).
            let mut board = PowerBoard::new(b.node_id, 0);
            board.model_name =
                format!("sim {}S {:.0} mAh", b.pack.cells, b.pack.capacity_ah * 1e3).into_bytes();
            modules.push(Module {
                motor: b.motor,
                rotor,
                diameter_m: spec.prop_diameter_m,
                board,
                model: BatteryModel::new(b.pack, b.initial_soc),
            });
        }
        Ok(Self {
            modules,
            propulsion: config.propulsion,
            info_period_us: 1_000_000 / u64::from(config.info_hz),
            status_period_us: 1_000_000 / u64::from(config.status_hz),
            next_info_us: 0,
            next_status_us: 0,
            px4: Vec::new(),
            host: SlcanDecoder::new(),
            open: false,
            out: Vec::new(),
            dropped_bytes: 0,
            encode_errors: 0,
        })
    }

    /// The modules, in board order.
    pub fn modules(&self) -> impl Iterator<Item = ModuleView<'_>> {
        self.modules.iter().map(|m| ModuleView {
            node_id: m.board.node_id,
            motor: m.motor,
            battery: &m.model,
        })
    }

    /// Whether the host has opened the SLCAN channel.
    pub fn slcan_open(&self) -> bool {
        self.open
    }

    /// SLCAN bytes dropped for a host that did not read them, and BatteryInfo encodings that
    /// failed (none are expected: every field is range-checked by the encoder).
    pub fn dropped(&self) -> (u64, u64) {
        (self.dropped_bytes, self.encode_errors)
    }

    /// Draw each module's current for the last `dt_s` of `sim`, then broadcast what fell due
    /// at the simulation's time.
    pub fn step(&mut self, sim: &Sim, dt_s: f64) {
        let physics = sim.physics();
        let rho = physics.environment().air_density_kg_m3;
        let speeds = &physics.state().rotor_speed;
        let rotors = &physics.airframe().rotors;
        for m in &mut self.modules {
            let w = speeds.get(m.rotor).copied().unwrap_or(0.0);
            let max = rotors.get(m.rotor).map_or(0.0, |r| r.max_thrust_n);
            let thrust = max * w * w;
            let p = self.propulsion.electric_power_w(thrust, m.diameter_m, rho);
            let e = m.model.open_circuit_voltage();
            // The quiescent draw as power at the resting voltage, so one step_power call
            // accounts for both loads.
            let quiescent_w = self.propulsion.quiescent_a * e;
            m.model.step_power(p + quiescent_w, dt_s);
        }
        let now = sim.time_us();
        if now >= self.next_info_us {
            self.next_info_us = now.max(self.next_info_us) + self.info_period_us;
            self.broadcast_info();
        }
        if now >= self.next_status_us {
            self.next_status_us = now.max(self.next_status_us) + self.status_period_us;
            self.broadcast_status((now / 1_000_000).min(u64::from(u32::MAX)) as u32);
        }
    }

    fn broadcast_info(&mut self) {
        for i in 0..self.modules.len() {
            // PX4 hears every board on the bus, whether or not a host listens on SLCAN.
            if self.px4.len() < PX4_MAX_BATTERIES && !self.px4.contains(&i) {
                self.px4.push(i);
            }
            let Some(m) = self.modules.get_mut(i) else {
                continue;
            };
            let mut bytes = Vec::new();
            let r = m.board.emit_slcan(
                &m.model,
                BatteryStatusFlags::default(),
                0,
                false,
                &mut bytes,
            );
            match r {
                Ok(()) => self.forward(&bytes),
                Err(_) => self.encode_errors += 1,
            }
        }
    }

    fn broadcast_status(&mut self, uptime_s: u32) {
        use parcelgcs_protocols::dronecan::{Health, Mode};
        for i in 0..self.modules.len() {
            let Some(m) = self.modules.get_mut(i) else {
                continue;
            };
            let mut bytes = Vec::new();
            match m
                .board
                .node_status_frames(uptime_s, Health::Ok, Mode::Operational)
            {
                Ok(frames) => {
                    for f in frames {
                        slcan::encode_frame(&f, &mut bytes);
                    }
                    self.forward(&bytes);
                }
                Err(_) => self.encode_errors += 1,
            }
        }
    }

    /// Bus traffic reaches the host only through an open adapter.
    fn forward(&mut self, bytes: &[u8]) {
        if !self.open {
            return;
        }
        if self.out.len() + bytes.len() > OUT_CAP {
            self.dropped_bytes += bytes.len() as u64;
            return;
        }
        self.out.extend_from_slice(bytes);
    }

    /// Bytes from the SLCAN host: set-up commands are obeyed and answered.
    pub fn host_bytes(&mut self, bytes: &[u8]) {
        let mut answers = Vec::new();
        for m in self.host.feed(bytes) {
            let answer = match m {
                Ok(SlcanMessage::Open | SlcanMessage::ListenOnly) => {
                    self.open = true;
                    Some(SlcanMessage::Ok)
                }
                Ok(SlcanMessage::Close) => {
                    self.open = false;
                    Some(SlcanMessage::Ok)
                }
                // Lawicel: the bit rate is set only while closed.
                Ok(SlcanMessage::SetBitrate(_)) if self.open => Some(SlcanMessage::Error),
                Ok(SlcanMessage::SetBitrate(_)) => Some(SlcanMessage::Ok),
                Ok(SlcanMessage::VersionRequest) => Some(SlcanMessage::Version(*b"0101")),
                Ok(SlcanMessage::StatusFlagsRequest) => Some(SlcanMessage::StatusFlags(0)),
                // The host's empty command resets the parser and is answered CR.
                Ok(SlcanMessage::Ok) => Some(SlcanMessage::Ok),
                Ok(SlcanMessage::Frame { frame, .. }) if self.open => Some(SlcanMessage::TxAck {
                    extended: frame.extended(),
                }),
                Ok(SlcanMessage::Frame { .. }) => Some(SlcanMessage::Error),
                // Replies from the other side are not commands.
                Ok(
                    SlcanMessage::Error
                    | SlcanMessage::TxAck { .. }
                    | SlcanMessage::StatusFlags(_)
                    | SlcanMessage::Version(_),
                ) => None,
                Err(_) => Some(SlcanMessage::Error),
            };
            if let Some(a) = answer {
                slcan::encode(&a, &mut answers);
            }
        }
        if self.out.len() + answers.len() <= OUT_CAP {
            self.out.extend_from_slice(&answers);
        } else {
            self.dropped_bytes += answers.len() as u64;
        }
    }

    /// The SLCAN bytes for the host since the last call.
    pub fn take_slcan(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.out)
    }

    /// BATTERY_STATUS for each of PX4's instances (at most four), `id` = instance.
    pub fn battery_status_msgs(&self) -> Vec<MavMessage> {
        self.px4
            .iter()
            .enumerate()
            .filter_map(|(instance, &i)| {
                let m = self.modules.get(i)?;
                Some(battery_status(instance as u8, &m.model))
            })
            .collect()
    }

    /// SYS_STATUS with the battery of the lowest remaining charge among PX4's instances.
    pub fn sys_status_msg(&self) -> MavMessage {
        let lowest = self
            .px4
            .iter()
            .filter_map(|&i| self.modules.get(i))
            .min_by(|a, b| {
                a.model
                    .state_of_charge()
                    .total_cmp(&b.model.state_of_charge())
            });
        let battery = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY;
        let (voltage, current, remaining, healthy) = match lowest {
            Some(m) => {
                let b = &m.model;
                (
                    (b.terminal_voltage() * 1000.0).clamp(0.0, 65534.0) as u16,
                    (b.current() * 100.0).clamp(0.0, 32767.0) as i16,
                    (b.state_of_charge() * 100.0).round().clamp(0.0, 100.0) as i8,
                    b.state_of_charge() > PX4_LOW,
                )
            }
            // MAVLink's "unknown": UINT16_MAX, -1, -1.
            None => (u16::MAX, -1, -1, false),
        };
        let present = if lowest.is_some() {
            battery
        } else {
            MavSysStatusSensor::empty()
        };
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: present,
            onboard_control_sensors_enabled: present,
            onboard_control_sensors_health: if healthy {
                battery
            } else {
                MavSysStatusSensor::empty()
            },
            voltage_battery: voltage,
            current_battery: current,
            battery_remaining: remaining,
            ..Default::default()
        })
    }
}

/// One BATTERY_STATUS as PX4 streams it for a UAVCAN battery.
fn battery_status(id: u8, b: &BatteryModel) -> MavMessage {
    let soc = b.state_of_charge();
    // No cell voltages in BatteryInfo: the pack's in cell 0, the rest UINT16_MAX, the pack
    // split over cells 0 and 1 should it exceed 65.534 V (MAVLink's BATTERY_STATUS rule).
    let mut voltages = [u16::MAX; 10];
    let mv = (b.terminal_voltage() * 1000.0).max(0.0);
    if mv > 65534.0 {
        voltages[0] = 65534;
        voltages[1] = (mv - 65534.0).min(65534.0) as u16;
    } else {
        voltages[0] = mv as u16;
    }
    let charge_state = if soc <= PX4_EMERGENCY {
        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY
    } else if soc <= PX4_CRITICAL {
        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL
    } else if soc <= PX4_LOW {
        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW
    } else {
        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK
    };
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        current_consumed: (b.used_ah() * 1000.0).min(f64::from(i32::MAX)) as i32,
        // hJ: Wh × 36.
        energy_consumed: (b.used_wh() * 36.0).min(f64::from(i32::MAX)) as i32,
        temperature: (b.temperature_c() * 100.0).clamp(-32767.0, 32766.0) as i16,
        voltages,
        current_battery: (b.current() * 100.0).clamp(0.0, 32767.0) as i16,
        id,
        battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
        mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
        battery_remaining: (soc * 100.0).round().clamp(0.0, 100.0) as i8,
        time_remaining: 0,
        charge_state,
        ..Default::default()
    })
}

/// The serial port (or pty) the SLCAN adapter speaks on, for the runner: reads without blocking
/// the pacer, writes what fits and keeps the rest for the next tick (up to [`OUT_CAP`]).
#[derive(Debug)]
pub struct SlcanPort {
    path: std::path::PathBuf,
    rx: tokio::net::unix::pipe::Receiver,
    tx: tokio::net::unix::pipe::Sender,
    pending: Vec<u8>,
    buf: Vec<u8>,
    dropped: u64,
}

/// Why the SLCAN port failed.
#[derive(Debug, thiserror::Error)]
#[error("slcan port {path}: {source}")]
pub struct SlcanPortError {
    pub path: String,
    pub source: std::io::Error,
}

impl SlcanPort {
    /// Opens `path` (a tty: socat's pty, a USB serial gadget) for reading and writing. It must be
    /// raw already (socat's `pty,raw,echo=0`); its line settings are left alone.
    pub fn open(path: &std::path::Path) -> Result<Self, SlcanPortError> {
        use tokio::net::unix::pipe::OpenOptions;
        let err = |source| SlcanPortError {
            path: path.display().to_string(),
            source,
        };
        // `unchecked`: a tty, not a FIFO; both ends non-blocking through the reactor.
        let rx = OpenOptions::new()
            .unchecked(true)
            .open_receiver(path)
            .map_err(err)?;
        let tx = OpenOptions::new()
            .unchecked(true)
            .open_sender(path)
            .map_err(err)?;
        Ok(Self {
            path: path.to_owned(),
            rx,
            tx,
            pending: Vec::new(),
            buf: vec![0; 4096],
            dropped: 0,
        })
    }

    /// The next bytes from the host; an end of file (the pty's other side hung up) is an error.
    pub async fn read(&mut self) -> Result<&[u8], SlcanPortError> {
        loop {
            let err = |source| SlcanPortError {
                path: self.path.display().to_string(),
                source,
            };
            self.rx.readable().await.map_err(err)?;
            match self.rx.try_read(&mut self.buf) {
                Ok(0) => {
                    return Err(err(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "the other side hung up",
                    )));
                }
                Ok(n) => return Ok(self.buf.get(..n).unwrap_or(&[])),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
                Err(e) => return Err(err(e)),
            }
        }
    }

    /// Writes `bytes` after whatever is still pending, as far as the port takes them now.
    pub fn write(&mut self, bytes: &[u8]) -> Result<(), SlcanPortError> {
        if self.pending.len() + bytes.len() > OUT_CAP {
            self.dropped += bytes.len() as u64;
        } else {
            self.pending.extend_from_slice(bytes);
        }
        while !self.pending.is_empty() {
            match self.tx.try_write(&self.pending) {
                Ok(n) => {
                    self.pending.drain(..n.min(self.pending.len()));
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(source) => {
                    return Err(SlcanPortError {
                        path: self.path.display().to_string(),
                        source,
                    });
                }
            }
        }
        Ok(())
    }

    /// Bytes dropped because the host read too slowly.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// [`SlcanPort::read`] when there is a port; never ready without one (for the runner's
/// `select!`).
pub async fn read_port(port: &mut Option<SlcanPort>) -> Result<Vec<u8>, SlcanPortError> {
    match port {
        Some(p) => p.read().await.map(<[u8]>::to_vec),
        None => std::future::pending().await,
    }
}

/// The runner's share: bytes from the host to the adapter, its answers and the boards' traffic
/// back out.
pub fn exchange(
    power: &mut Power,
    port: &mut Option<SlcanPort>,
    from_host: &[u8],
) -> Result<(), SlcanPortError> {
    power.host_bytes(from_host);
    flush(power, port)
}

/// Writes what the boards said since the last call to the port, if there is one.
pub fn flush(power: &mut Power, port: &mut Option<SlcanPort>) -> Result<(), SlcanPortError> {
    let bytes = power.take_slcan();
    match port {
        // An empty write still retries what the port did not take last time.
        Some(p) => p.write(&bytes),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::box8;
    use crate::lockstep::SimConfig;
    use parcelgcs_protocols::dronecan::{Message, Reassembler, ReassemblerConfig, known_signature};
    use parcelgcs_protocols::slcan::SlcanMessage;
    use std::time::Duration;

    fn decode_all(bytes: &[u8]) -> Vec<(u8, Message)> {
        let mut dec = SlcanDecoder::new();
        let mut r = Reassembler::new(ReassemblerConfig::default(), known_signature);
        let mut out = Vec::new();
        for m in dec.feed(bytes) {
            if let SlcanMessage::Frame { frame, .. } = m.unwrap()
                && let Some(t) = r.push(&frame, Duration::ZERO).unwrap()
            {
                out.push((t.id.source_node_id, Message::decode(&t).unwrap().unwrap()));
            }
        }
        out
    }

    #[test]
    fn the_default_catalog_module_draws_the_current_its_class_is_known_for() {
        let p = PropulsionPower::default();
        // 8.34 N from a 9.4 in propeller at sea level, on a 14.8 V pack.
        let full = p.electric_power_w(8.34, 0.2388, 1.225) / 14.8;
        let hover = p.electric_power_w(4.0, 0.2388, 1.225) / 14.8;
        assert!((9.0..14.0).contains(&full), "full thrust {full} A");
        assert!((2.5..4.5).contains(&hover), "hover {hover} A");
        assert_eq!(p.electric_power_w(0.0, 0.2388, 1.225), 0.0);
    }

    #[test]
    fn the_default_boards_number_the_motors_from_the_first_node_id() {
        let b = PowerConfig::default().boards_for(3);
        let pairs: Vec<(u8, u32)> = b.iter().map(|b| (b.node_id, b.motor)).collect();
        assert_eq!(pairs, [(20, 1), (21, 2), (22, 3)]);
        assert_eq!(b[0].pack.capacity_ah, 1.0, "the catalog's 1000 mAh");
        assert_eq!(b[0].pack.cells, 4);
    }

    #[test]
    fn bad_boards_are_refused_with_what_is_wrong() {
        let board = |node_id, motor| BoardConfig {
            node_id,
            motor,
            pack: BatteryParams::lipo(4, 1.0),
            initial_soc: 0.5,
        };
        let with = |boards| PowerConfig {
            boards,
            ..PowerConfig::default()
        };
        let d = box8();
        assert_eq!(
            Power::new(&d, &with(vec![board(0, 1)])).unwrap_err(),
            PowerError::BadNodeId { node_id: 0 }
        );
        assert_eq!(
            Power::new(&d, &with(vec![board(5, 1), board(5, 2)])).unwrap_err(),
            PowerError::DuplicateNodeId { node_id: 5 }
        );
        assert_eq!(
            Power::new(&d, &with(vec![board(5, 9)])).unwrap_err(),
            PowerError::NoSuchMotor {
                motor: 9,
                rotors: 8
            }
        );
        assert_eq!(
            Power::new(&d, &with(vec![board(5, 0)])).unwrap_err(),
            PowerError::NoSuchMotor {
                motor: 0,
                rotors: 8
            }
        );
    }

    #[test]
    fn the_adapter_is_silent_until_the_host_opens_it_and_answers_its_commands() {
        let d = box8();
        let mut sim = Sim::new(&d, SimConfig::default()).unwrap();
        let mut p = Power::new(&d, &PowerConfig::default()).unwrap();
        sim.step(0.001);
        p.step(&sim, 0.001);
        assert!(p.take_slcan().is_empty(), "closed: nothing forwarded");
        // The battery actor's opening sequence: C, S8, O.
        p.host_bytes(b"C\rS8\rO\r");
        assert_eq!(p.take_slcan(), b"\r\r\r", "three OKs");
        assert!(p.slcan_open());
        p.host_bytes(b"S6\r");
        assert_eq!(p.take_slcan(), [7], "no bit rate change while open");
        for _ in 0..100 {
            sim.step(0.001);
            p.step(&sim, 0.001);
        }
        let got = decode_all(&p.take_slcan());
        let infos = got
            .iter()
            .filter(|(_, m)| matches!(m, Message::BatteryInfo(_)))
            .count();
        let nodes: std::collections::BTreeSet<u8> = got.iter().map(|(n, _)| *n).collect();
        assert_eq!(infos, 8, "one BatteryInfo per board in 100 ms at 10 Hz");
        assert_eq!(nodes, (20..28).collect());
        p.host_bytes(b"C\r");
        p.take_slcan();
        for _ in 0..200 {
            sim.step(0.001);
            p.step(&sim, 0.001);
        }
        assert!(p.take_slcan().is_empty(), "closed again");
    }

    #[test]
    fn hover_drains_every_pack_and_sags_it_under_load_and_px4_sees_the_first_four() {
        let d = box8();
        let mut sim = Sim::new(&d, SimConfig::default()).unwrap();
        let mut p = Power::new(&d, &PowerConfig::default()).unwrap();
        let run = |sim: &mut Sim, p: &mut Power, s: f64| {
            for _ in 0..(s * 1000.0) as usize {
                sim.step(0.001);
                p.step(sim, 0.001);
            }
        };
        run(&mut sim, &mut p, 2.0);
        let idle: Vec<f64> = p.modules().map(|m| m.battery.current()).collect();
        assert!(
            idle.iter().all(|i| *i < 0.1),
            "disarmed: quiescent only {idle:?}"
        );
        sim.arm().unwrap();
        sim.takeoff(Some(2.0)).unwrap();
        run(&mut sim, &mut p, 10.0);
        assert!(sim.truth().position_ned_m.z < -1.5, "airborne");
        for m in p.modules() {
            let b = m.battery;
            assert!(
                (2.5..6.0).contains(&b.current()),
                "motor {}: {} A",
                m.motor,
                b.current()
            );
            assert!(
                b.terminal_voltage() < b.open_circuit_voltage() - 0.05,
                "sag"
            );
            assert!(b.state_of_charge() < 1.0);
        }
        let msgs = p.battery_status_msgs();
        let ids: Vec<u8> = msgs
            .iter()
            .map(|m| match m {
                MavMessage::BATTERY_STATUS(b) => b.id,
                _ => panic!("{m:?}"),
            })
            .collect();
        assert_eq!(ids, [0, 1, 2, 3], "PX4 tracks four of the eight");
        let MavMessage::BATTERY_STATUS(b0) = &msgs[0] else {
            unreachable!()
        };
        let first = p.modules().next().unwrap().battery;
        assert_eq!(b0.voltages[0], (first.terminal_voltage() * 1000.0) as u16);
        assert_eq!(b0.voltages[1], u16::MAX);
        assert!(b0.current_consumed > 0);
        let MavMessage::SYS_STATUS(s) = p.sys_status_msg() else {
            unreachable!()
        };
        assert!(
            (90..100).contains(&s.battery_remaining),
            "{}",
            s.battery_remaining
        );
    }

    #[test]
    fn sys_status_reports_the_lowest_of_px4s_instances() {
        let d = box8();
        let pack = BatteryParams::lipo(4, 1.0);
        let boards = (0..8u8)
            .map(|k| BoardConfig {
                node_id: 40 + k,
                motor: u32::from(k) + 1,
                pack,
                // Motor 3 (instance 2) low; motor 6 lower still, but past PX4's four.
                initial_soc: match k {
                    2 => 0.3,
                    5 => 0.1,
                    _ => 0.9,
                },
            })
            .collect();
        let config = PowerConfig {
            boards,
            ..PowerConfig::default()
        };
        let sim = Sim::new(&d, SimConfig::default()).unwrap();
        let mut p = Power::new(&d, &config).unwrap();
        p.step(&sim, 0.0);
        let MavMessage::SYS_STATUS(s) = p.sys_status_msg() else {
            unreachable!()
        };
        assert_eq!(s.battery_remaining, 30);
        let remaining: Vec<i8> = p
            .battery_status_msgs()
            .iter()
            .map(|m| match m {
                MavMessage::BATTERY_STATUS(b) => b.battery_remaining,
                _ => -1,
            })
            .collect();
        assert_eq!(remaining, [90, 90, 30, 90]);
    }
}
