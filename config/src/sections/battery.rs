//! `[battery]` and `[[battery.module]]`: the propulsion modules' batteries, read from their
//! UAVCAN power boards over CAN, and the safety policy that counts the discharged ones.
//!
//! The section is optional: without it no battery actor runs. When it is there, `can` and at
//! least one `[[battery.module]]` are required; the thresholds and the policy table have the
//! defaults below, each saying where its value comes from.
//!
//! The policy table is written as three counts (`warn_discharged`, `return_discharged`,
//! `land_discharged`: "this many discharged modules or more asks for this action", 0 turns a rule
//! off) and an action for a lost module and for an imbalanced pair. Rules are independent; the
//! actor only ever escalates, so their order needs no check.
//!
//! Known limits: a module's pair is the other module on the same belt (the plan's assembly
//! instructions name a belt per opposite pair); a belt with one module has no pair and no
//! imbalance check. `socketcan:` claims nothing, since any number of sockets may share a CAN
//! interface.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::address::Resource;
use crate::check::Scope;

/// 1000 kbit/s: the bit rate DroneCAN recommends (DroneCAN specification, "CAN bus physical
/// layer") and the one PX4's `UAVCAN_BITRATE` defaults to.
pub const DEFAULT_BITRATE_KBPS: u32 = 1000;
/// 4 cells in series: the 4S packs of the paper's propulsion modules (its Fig. 3 kit).
pub const DEFAULT_CELLS_IN_SERIES: u32 = 4;
/// 3.5 V per cell under load: 0.1 V below PX4's empty-cell voltage `BAT1_V_EMPTY` (3.6 V), since
/// our reading is taken under load without PX4's load compensation.
pub const DEFAULT_DISCHARGED_CELL_V: f64 = 3.5;
/// 0.1 V per cell of hysteresis: a module counts as discharged again only after its cells rose
/// 0.1 V above the threshold, more than the ripple of a hovering LiPo (a few tens of mV).
pub const DEFAULT_CELL_HYSTERESIS_V: f64 = 0.1;
/// 15 %: PX4's low-battery threshold `BAT_LOW_THR` (0.15).
pub const DEFAULT_DISCHARGED_SOC_PCT: u8 = 15;
/// 5 points of state-of-charge hysteresis, above the ±1–2 % jitter of a coulomb counter's estimate.
pub const DEFAULT_SOC_HYSTERESIS_PCT: u8 = 5;
/// 2 s below the threshold before a module counts as discharged: a throttle punch sags a LiPo for
/// well under a second; two seconds low is depletion.
pub const DEFAULT_DISCHARGED_HOLD_MS: u64 = 2000;
/// 3 s without a report: NodeStatus's `OFFLINE_TIMEOUT_MS` (uavcan.protocol.NodeStatus DSDL).
pub const DEFAULT_LOST_AFTER_MS: u64 = 3000;
/// The example policy: 1 discharged → warn, 2 → return to launch, 3 or more → land now.
pub const DEFAULT_WARN_DISCHARGED: u32 = 1;
pub const DEFAULT_RETURN_DISCHARGED: u32 = 2;
pub const DEFAULT_LAND_DISCHARGED: u32 = 3;
/// 15 points more charge used than its pair: a hovering drone's opposite modules draw within a
/// few per cent of each other, so 15 points is a failing motor or propeller, not trim.
pub const DEFAULT_IMBALANCE_SOC_PCT: u8 = 15;
/// Replays a candump log at the pace it was recorded.
pub const DEFAULT_REPLAY_SPEED: f64 = 1.0;

/// What the policy asks of the vehicle, weakest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BatteryAction {
    /// Only a safety event.
    None,
    /// A safety event at warning level for the operator.
    Warn,
    /// `MAV_CMD_NAV_RETURN_TO_LAUNCH`.
    Return,
    /// `MAV_CMD_NAV_LAND` where the drone is.
    Land,
}

impl BatteryAction {
    pub fn name(self) -> &'static str {
        match self {
            BatteryAction::None => "none",
            BatteryAction::Warn => "warn",
            BatteryAction::Return => "return",
            BatteryAction::Land => "land",
        }
    }
}

/// BatteryInfo status flag names as the config spells them, with their DSDL bit values
/// (uavcan.equipment.power.BatteryInfo `STATUS_FLAG_*`).
pub const STATUS_FLAG_NAMES: &[(&str, u16)] = &[
    ("in_use", 1),
    ("charging", 2),
    ("charged", 4),
    ("temp_hot", 8),
    ("temp_cold", 16),
    ("overload", 32),
    ("bad_battery", 64),
    ("need_service", 128),
    ("bms_error", 256),
];

/// Where the CAN frames come from.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum CanAddress {
    /// A SocketCAN interface, e.g. `can0`.
    SocketCan(String),
    /// A Lawicel SLCAN adapter on a serial port (or a pty) at a baud rate.
    Slcan { path: String, baud: u32 },
    /// A candump log file, replayed.
    Candump(String),
}

/// Why a string is not a CAN address.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CanAddressError {
    #[error("`{text}` has no scheme, expected `socketcan:`, `slcan:` or `candump:`")]
    MissingScheme { text: String },
    #[error("unknown scheme `{scheme}`, expected `socketcan`, `slcan` or `candump`")]
    UnknownScheme { scheme: String },
    #[error("the {what} is empty")]
    Empty { what: &'static str },
    #[error("interface name `{name}` is longer than 15 characters (IFNAMSIZ)")]
    InterfaceTooLong { name: String },
    #[error("`{rest}` has no `:baud` after the device path")]
    MissingBaud { rest: String },
    #[error("`{baud}` is not a baud rate (a positive integer)")]
    BadBaud { baud: String },
}

impl CanAddress {
    pub fn scheme(&self) -> &'static str {
        match self {
            CanAddress::SocketCan(_) => "socketcan",
            CanAddress::Slcan { .. } => "slcan",
            CanAddress::Candump(_) => "candump",
        }
    }

    /// What this address holds exclusively: the serial device of an SLCAN adapter.
    pub fn resources(&self) -> Vec<Resource> {
        match self {
            CanAddress::Slcan { path, .. } => vec![Resource::SerialDevice(path.clone())],
            CanAddress::SocketCan(_) | CanAddress::Candump(_) => Vec::new(),
        }
    }
}

impl FromStr for CanAddress {
    type Err = CanAddressError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let Some((scheme, rest)) = text.split_once(':') else {
            return Err(CanAddressError::MissingScheme {
                text: text.to_owned(),
            });
        };
        match scheme {
            "socketcan" => {
                if rest.is_empty() {
                    return Err(CanAddressError::Empty {
                        what: "interface name",
                    });
                }
                // Linux IFNAMSIZ is 16 with the NUL.
                if rest.len() > 15 {
                    return Err(CanAddressError::InterfaceTooLong {
                        name: rest.to_owned(),
                    });
                }
                Ok(CanAddress::SocketCan(rest.to_owned()))
            }
            "slcan" => {
                let Some((path, baud)) = rest.rsplit_once(':') else {
                    return Err(CanAddressError::MissingBaud {
                        rest: rest.to_owned(),
                    });
                };
                if path.is_empty() {
                    return Err(CanAddressError::Empty {
                        what: "serial device path",
                    });
                }
                match baud.parse::<u32>() {
                    Ok(b) if b > 0 => Ok(CanAddress::Slcan {
                        path: path.to_owned(),
                        baud: b,
                    }),
                    _ => Err(CanAddressError::BadBaud {
                        baud: baud.to_owned(),
                    }),
                }
            }
            "candump" => {
                if rest.is_empty() {
                    return Err(CanAddressError::Empty {
                        what: "log file path",
                    });
                }
                Ok(CanAddress::Candump(rest.to_owned()))
            }
            other => Err(CanAddressError::UnknownScheme {
                scheme: other.to_owned(),
            }),
        }
    }
}

impl fmt::Display for CanAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CanAddress::SocketCan(name) => write!(f, "socketcan:{name}"),
            CanAddress::Slcan { path, baud } => write!(f, "slcan:{path}:{baud}"),
            CanAddress::Candump(path) => write!(f, "candump:{path}"),
        }
    }
}

impl Serialize for CanAddress {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for CanAddress {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(|e: CanAddressError| {
            serde::de::Error::custom(format!("invalid can address: {e}"))
        })
    }
}

/// `[[battery.module]]`: one propulsion module's power board.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatteryModuleConfig {
    /// The power board's DroneCAN node id (1..=127).
    pub node_id: u8,
    /// The module's motor number in the plan, 1-based as in every file the plan writes.
    pub motor: u32,
    /// The belt it hangs on; the other module on the same belt is its opposite pair.
    pub belt: u32,
    /// The autopilot's BATTERY_STATUS `id` that reports this module too (a second source).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mavlink_battery_id: Option<u8>,
}

/// `[battery]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatteryConfig {
    /// Where the CAN frames come from: `socketcan:IFACE`, `slcan:PATH:BAUD`, `candump:FILE`.
    pub can: CanAddress,
    /// CAN bit rate set on an SLCAN adapter, in kbit/s.
    #[serde(default = "default_bitrate_kbps")]
    pub bitrate_kbps: u32,
    /// Pace of a candump replay: 1.0 as recorded, 2.0 twice as fast.
    #[serde(default = "default_replay_speed")]
    pub replay_speed: f64,
    /// Cells in series of each module's pack.
    #[serde(default = "default_cells_in_series")]
    pub cells_in_series: u32,
    /// A module whose cells sit below this under load (for `discharged_hold_ms`) is discharged.
    #[serde(default = "default_discharged_cell_v")]
    pub discharged_cell_v: f64,
    /// ... and counts as charged again only above `discharged_cell_v` + this.
    #[serde(default = "default_cell_hysteresis_v")]
    pub cell_hysteresis_v: f64,
    /// A module whose state of charge is at or below this is discharged.
    #[serde(default = "default_discharged_soc_pct")]
    pub discharged_soc_pct: u8,
    /// ... and counts as charged again only above `discharged_soc_pct` + this.
    #[serde(default = "default_soc_hysteresis_pct")]
    pub soc_hysteresis_pct: u8,
    /// BatteryInfo status flags that make a module discharged at once.
    #[serde(default = "default_discharged_flags")]
    pub discharged_flags: Vec<String>,
    /// Time a threshold must stay crossed before the module counts as discharged.
    #[serde(default = "default_discharged_hold_ms")]
    pub discharged_hold_ms: u64,
    /// A module that was heard and then sends no report for this long is lost.
    #[serde(default = "default_lost_after_ms")]
    pub lost_after_ms: u64,
    /// This many discharged modules or more: warn (0 turns the rule off).
    #[serde(default = "default_warn_discharged")]
    pub warn_discharged: u32,
    /// This many discharged modules or more: return to launch (0 off).
    #[serde(default = "default_return_discharged")]
    pub return_discharged: u32,
    /// This many discharged modules or more: land now (0 off).
    #[serde(default = "default_land_discharged")]
    pub land_discharged: u32,
    /// What a lost module asks for.
    #[serde(default = "default_lost_action")]
    pub lost_action: BatteryAction,
    /// A module that used this many points of charge more than its pair is imbalanced.
    #[serde(default = "default_imbalance_soc_pct")]
    pub imbalance_soc_pct: u8,
    /// What the vehicle is told when the battery watch itself fails (a panic, its bus gone):
    /// every module is then as good as lost, so the default is a lost module's.
    #[serde(default = "default_lost_action")]
    pub on_actor_failure: BatteryAction,
    /// What an imbalanced pair asks for.
    #[serde(default = "default_imbalance_action")]
    pub imbalance_action: BatteryAction,
    /// The modules, one `[[battery.module]]` each.
    pub module: Vec<BatteryModuleConfig>,
}

fn default_bitrate_kbps() -> u32 {
    DEFAULT_BITRATE_KBPS
}
fn default_replay_speed() -> f64 {
    DEFAULT_REPLAY_SPEED
}
fn default_cells_in_series() -> u32 {
    DEFAULT_CELLS_IN_SERIES
}
fn default_discharged_cell_v() -> f64 {
    DEFAULT_DISCHARGED_CELL_V
}
fn default_cell_hysteresis_v() -> f64 {
    DEFAULT_CELL_HYSTERESIS_V
}
fn default_discharged_soc_pct() -> u8 {
    DEFAULT_DISCHARGED_SOC_PCT
}
fn default_soc_hysteresis_pct() -> u8 {
    DEFAULT_SOC_HYSTERESIS_PCT
}
/// A board that says its battery is bad or its BMS failed cannot be trusted to fly on.
fn default_discharged_flags() -> Vec<String> {
    vec!["bad_battery".into(), "bms_error".into()]
}
fn default_discharged_hold_ms() -> u64 {
    DEFAULT_DISCHARGED_HOLD_MS
}
fn default_lost_after_ms() -> u64 {
    DEFAULT_LOST_AFTER_MS
}
fn default_warn_discharged() -> u32 {
    DEFAULT_WARN_DISCHARGED
}
fn default_return_discharged() -> u32 {
    DEFAULT_RETURN_DISCHARGED
}
fn default_land_discharged() -> u32 {
    DEFAULT_LAND_DISCHARGED
}
/// The issue: "any lost → land now".
fn default_lost_action() -> BatteryAction {
    BatteryAction::Land
}
fn default_imbalance_soc_pct() -> u8 {
    DEFAULT_IMBALANCE_SOC_PCT
}
/// An imbalance is a warning for the operator, who sees the flight and decides.
fn default_imbalance_action() -> BatteryAction {
    BatteryAction::Warn
}

/// Most modules one CAN bus can address: node ids 1..=127 (the paper: "the CAN interface allows
/// us to connect 128 modules").
pub const MAX_MODULES: u32 = 128;

impl BatteryConfig {
    /// A battery section reading `can` with `module` and every other key at its default.
    pub fn new(can: CanAddress, module: Vec<BatteryModuleConfig>) -> Self {
        BatteryConfig {
            can,
            bitrate_kbps: DEFAULT_BITRATE_KBPS,
            replay_speed: DEFAULT_REPLAY_SPEED,
            cells_in_series: DEFAULT_CELLS_IN_SERIES,
            discharged_cell_v: DEFAULT_DISCHARGED_CELL_V,
            cell_hysteresis_v: DEFAULT_CELL_HYSTERESIS_V,
            discharged_soc_pct: DEFAULT_DISCHARGED_SOC_PCT,
            soc_hysteresis_pct: DEFAULT_SOC_HYSTERESIS_PCT,
            discharged_flags: default_discharged_flags(),
            discharged_hold_ms: DEFAULT_DISCHARGED_HOLD_MS,
            lost_after_ms: DEFAULT_LOST_AFTER_MS,
            warn_discharged: DEFAULT_WARN_DISCHARGED,
            return_discharged: DEFAULT_RETURN_DISCHARGED,
            land_discharged: DEFAULT_LAND_DISCHARGED,
            lost_action: BatteryAction::Land,
            on_actor_failure: BatteryAction::Land,
            imbalance_soc_pct: DEFAULT_IMBALANCE_SOC_PCT,
            imbalance_action: BatteryAction::Warn,
            module,
        }
    }

    /// `discharged_hold_ms` as a duration.
    pub fn discharged_hold(&self) -> Duration {
        Duration::from_millis(self.discharged_hold_ms)
    }

    /// `lost_after_ms` as a duration.
    pub fn lost_after(&self) -> Duration {
        Duration::from_millis(self.lost_after_ms)
    }

    /// The union of `discharged_flags` as BatteryInfo flag bits; unknown names (refused by
    /// validation) count for nothing.
    pub fn discharged_flag_bits(&self) -> u16 {
        self.discharged_flags
            .iter()
            .filter_map(|name| STATUS_FLAG_NAMES.iter().find(|(n, _)| n == name))
            .fold(0, |acc, (_, bit)| acc | bit)
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        const BITRATES: [u32; 8] = [10, 20, 50, 100, 125, 250, 500, 1000];
        if !BITRATES.contains(&self.bitrate_kbps) {
            // 750/800 are left out: `S7` means 750 kbit/s to CANable and 800 to Lawicel.
            scope.fail(
                "bitrate_kbps",
                format!(
                    "{} is not a bit rate an SLCAN adapter sets, allowed 10, 20, 50, 100, 125, \
                     250, 500 or 1000",
                    self.bitrate_kbps
                ),
            );
        }
        scope.range("replay_speed", self.replay_speed, 0.01..=100.0);
        // BATTERY_STATUS carries at most 14 cells; 24S is past any multicopter pack.
        scope.range("cells_in_series", self.cells_in_series, 1..=24);
        // A LiPo cell spans 3.0 V (empty, under load) to 4.35 V (LiHV full).
        scope.range("discharged_cell_v", self.discharged_cell_v, 2.5..=4.35);
        scope.range("cell_hysteresis_v", self.cell_hysteresis_v, 0.0..=1.0);
        scope.range("discharged_soc_pct", self.discharged_soc_pct, 0..=100);
        scope.range("soc_hysteresis_pct", self.soc_hysteresis_pct, 0..=50);
        for (i, name) in self.discharged_flags.iter().enumerate() {
            if !STATUS_FLAG_NAMES.iter().any(|(n, _)| n == name) {
                let names: Vec<&str> = STATUS_FLAG_NAMES.iter().map(|(n, _)| *n).collect();
                scope.fail(
                    &format!("discharged_flags[{i}]"),
                    format!("unknown status flag `{name}`, allowed {}", names.join(", ")),
                );
            }
        }
        scope.range("discharged_hold_ms", self.discharged_hold_ms, 0..=60_000);
        scope.range("lost_after_ms", self.lost_after_ms, 100..=60_000);
        scope.range("warn_discharged", self.warn_discharged, 0..=MAX_MODULES);
        scope.range("return_discharged", self.return_discharged, 0..=MAX_MODULES);
        scope.range("land_discharged", self.land_discharged, 0..=MAX_MODULES);
        scope.range("imbalance_soc_pct", self.imbalance_soc_pct, 1..=100);
        if self.module.is_empty() {
            scope.fail("module", "at least one [[battery.module]] is needed");
        }
        for (i, m) in self.module.iter().enumerate() {
            let mut at = scope.element("module", i);
            at.range("node_id", m.node_id, 1..=127);
            at.range("motor", m.motor, 1..=MAX_MODULES);
            at.range("belt", m.belt, 1..=MAX_MODULES);
            let before = &self.module[..i];
            if let Some(j) = before.iter().position(|o| o.node_id == m.node_id) {
                at.fail(
                    "node_id",
                    format!(
                        "node id {} is already used by battery.module[{j}]",
                        m.node_id
                    ),
                );
            }
            if let Some(j) = before.iter().position(|o| o.motor == m.motor) {
                at.fail(
                    "motor",
                    format!("motor {} is already used by battery.module[{j}]", m.motor),
                );
            }
            if before.iter().filter(|o| o.belt == m.belt).count() >= 2 {
                at.fail(
                    "belt",
                    format!(
                        "belt {} already carries two modules (an opposite pair)",
                        m.belt
                    ),
                );
            }
            if let Some(id) = m.mavlink_battery_id
                && let Some(j) = before.iter().position(|o| o.mavlink_battery_id == Some(id))
            {
                at.fail(
                    "mavlink_battery_id",
                    format!("battery id {id} is already used by battery.module[{j}]"),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn can_addresses_parse_and_display_as_written() {
        for text in [
            "socketcan:can0",
            "slcan:/dev/ttyACM0:115200",
            "slcan:/dev/serial/by-id/usb-CANable:fw:115200",
            "candump:logs/flight.log",
        ] {
            let a: CanAddress = text.parse().unwrap();
            assert_eq!(a.to_string(), text);
        }
        assert_eq!(
            "slcan:/dev/ttyACM0:115200".parse::<CanAddress>().unwrap(),
            CanAddress::Slcan {
                path: "/dev/ttyACM0".into(),
                baud: 115_200
            }
        );
    }

    #[test]
    fn malformed_can_addresses_say_what_is_wrong() {
        let cases: &[(&str, CanAddressError)] = &[
            (
                "can0",
                CanAddressError::MissingScheme {
                    text: "can0".into(),
                },
            ),
            (
                "vcan:can0",
                CanAddressError::UnknownScheme {
                    scheme: "vcan".into(),
                },
            ),
            (
                "socketcan:",
                CanAddressError::Empty {
                    what: "interface name",
                },
            ),
            (
                "socketcan:abcdefghijklmnop",
                CanAddressError::InterfaceTooLong {
                    name: "abcdefghijklmnop".into(),
                },
            ),
            (
                "slcan:/dev/ttyACM0",
                CanAddressError::MissingBaud {
                    rest: "/dev/ttyACM0".into(),
                },
            ),
            (
                "slcan:/dev/ttyACM0:0",
                CanAddressError::BadBaud { baud: "0".into() },
            ),
            (
                "slcan::115200",
                CanAddressError::Empty {
                    what: "serial device path",
                },
            ),
            (
                "candump:",
                CanAddressError::Empty {
                    what: "log file path",
                },
            ),
        ];
        for (text, expected) in cases {
            assert_eq!(text.parse::<CanAddress>().as_ref(), Err(expected), "{text}");
        }
    }

    #[test]
    fn only_an_slcan_adapter_claims_its_device() {
        let a: CanAddress = "slcan:/dev/ttyACM0:115200".parse().unwrap();
        assert_eq!(
            a.resources(),
            vec![Resource::SerialDevice("/dev/ttyACM0".into())]
        );
        assert!(
            "socketcan:can0"
                .parse::<CanAddress>()
                .unwrap()
                .resources()
                .is_empty()
        );
    }

    #[test]
    fn flag_names_become_the_dsdl_bits() {
        let mut c = BatteryConfig::new("socketcan:can0".parse().unwrap(), Vec::new());
        assert_eq!(c.discharged_flag_bits(), 64 | 256);
        c.discharged_flags = vec!["overload".into()];
        assert_eq!(c.discharged_flag_bits(), 32);
    }

    #[test]
    fn actions_order_from_weakest_to_strongest() {
        assert!(BatteryAction::None < BatteryAction::Warn);
        assert!(BatteryAction::Warn < BatteryAction::Return);
        assert!(BatteryAction::Return < BatteryAction::Land);
    }

    #[test]
    fn duplicate_nodes_motors_and_a_third_module_on_a_belt_are_refused() {
        let m = |node_id, motor, belt| BatteryModuleConfig {
            node_id,
            motor,
            belt,
            mavlink_battery_id: None,
        };
        let c = BatteryConfig::new(
            "socketcan:can0".parse().unwrap(),
            vec![m(10, 1, 1), m(10, 2, 1), m(12, 2, 1)],
        );
        let mut out = Vec::new();
        c.validate(&mut Scope::new("battery", &mut out));
        let keys: Vec<&str> = out.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "battery.module[1].node_id",
                "battery.module[2].motor",
                "battery.module[2].belt"
            ],
            "{out:?}"
        );
    }

    #[test]
    fn an_slcan_adapter_on_the_vehicles_serial_port_is_refused() {
        let text = "[vehicle]\naddress = \"serial:/dev/ttyACM0:921600\"\n\
                    [battery]\ncan = \"slcan:/dev/ttyACM0:115200\"\n\
                    [[battery.module]]\nnode_id = 10\nmotor = 1\nbelt = 1\n";
        let errors = crate::parse(text, "clash.toml").unwrap_err();
        let keys: Vec<&str> = errors.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(keys, ["battery.can"], "{errors}");
    }

    #[test]
    fn a_battery_section_without_modules_is_refused() {
        let errors = crate::parse(
            "[battery]\ncan = \"socketcan:can0\"\nmodule = []\n",
            "empty.toml",
        )
        .unwrap_err();
        let keys: Vec<&str> = errors.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(keys, ["battery.module"], "{errors}");
    }
}
