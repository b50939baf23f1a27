//! `[vehicle]` and `[vehicle.signing]`: the MAVLink link to the drone's autopilot.
//!
//! The section is optional: without it the daemon runs no vehicle link (and no routes). When it
//! is there, `address` is required; everything else has the default a PX4 vehicle expects.

use std::fmt;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::address::MavAddress;
use crate::check::Scope;

/// 255: the system id QGroundControl uses for itself, the MAVLink convention for a GCS.
pub const DEFAULT_SYSTEM_ID: u8 = 255;
/// 190: `MAV_COMP_ID_MISSIONPLANNER`, the component id a GCS sends from (QGroundControl's too).
pub const DEFAULT_COMPONENT_ID: u8 = 190;
/// 1: PX4's default `MAV_SYS_ID`.
pub const DEFAULT_TARGET_SYSTEM: u8 = 1;
/// 1: `MAV_COMP_ID_AUTOPILOT1`, the flight controller.
pub const DEFAULT_TARGET_COMPONENT: u8 = 1;
/// 1 Hz: the rate the MAVLink heartbeat microservice asks of every component.
pub const DEFAULT_HEARTBEAT_RATE_HZ: f64 = 1.0;
/// 3 s: three missed heartbeats of a vehicle that sends them at 1 Hz, as PX4 does.
pub const DEFAULT_LINK_TIMEOUT_MS: u64 = 3000;
/// 10 Hz: MAVROS's default TIMESYNC rate for PX4 (`px4_config.yaml`, `timesync_rate`).
pub const DEFAULT_TIMESYNC_RATE_HZ: f64 = 10.0;
/// 10 ms: PX4 discards TIMESYNC round trips longer than this (`Timesync.hpp`,
/// `MAX_RTT_SAMPLE`), and the issue asks us to do as PX4 does.
pub const DEFAULT_TIMESYNC_MAX_RTT_MS: u64 = 10;
/// 1 s per COMMAND_LONG attempt: a telemetry radio's round trip is tens of ms, PX4 acks within
/// one main-loop cycle, so 1 s only runs out when a packet was lost.
pub const DEFAULT_COMMAND_TIMEOUT_MS: u64 = 1000;
/// 3 resends before a command is reported as timed out, as QGroundControl does.
pub const DEFAULT_COMMAND_RETRIES: u32 = 3;

/// `[vehicle]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Where the autopilot is: `udpin:...`, `udpout:...`, `tcpin:...`, `tcpout:...`, `serial:...`.
    pub address: MavAddress,
    /// Our MAVLink system id (1..=255; 0 is the broadcast id).
    #[serde(default = "default_system_id")]
    pub system_id: u8,
    /// Our MAVLink component id (1..=255; 0 means all components).
    #[serde(default = "default_component_id")]
    pub component_id: u8,
    /// The vehicle's system id, which commands go to and whose heartbeat is tracked.
    #[serde(default = "default_target_system")]
    pub target_system: u8,
    /// The vehicle's component id that commands go to.
    #[serde(default = "default_target_component")]
    pub target_component: u8,
    /// Our HEARTBEAT rate.
    #[serde(default = "default_heartbeat_rate_hz")]
    pub heartbeat_rate_hz: f64,
    /// Time without a vehicle heartbeat after which the link is down, in milliseconds.
    #[serde(default = "default_link_timeout_ms")]
    pub link_timeout_ms: u64,
    /// Rate of our own TIMESYNC requests; 0 turns them off (requests from the vehicle are still
    /// answered).
    #[serde(default = "default_timesync_rate_hz")]
    pub timesync_rate_hz: f64,
    /// TIMESYNC round trips longer than this are discarded, in milliseconds.
    #[serde(default = "default_timesync_max_rtt_ms")]
    pub timesync_max_rtt_ms: u64,
    /// Wait for a COMMAND_ACK before resending, in milliseconds.
    #[serde(default = "default_command_timeout_ms")]
    pub command_timeout_ms: u64,
    /// Resends of an unacknowledged command before it is reported as timed out.
    #[serde(default = "default_command_retries")]
    pub command_retries: u32,
    /// Whether the daemon shuts down when this link fails for good (it is restarted first).
    #[serde(default = "default_critical")]
    pub critical: bool,
    /// MAVLink 2 message signing; unsigned when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signing: Option<SigningConfig>,
}

fn default_system_id() -> u8 {
    DEFAULT_SYSTEM_ID
}
fn default_component_id() -> u8 {
    DEFAULT_COMPONENT_ID
}
fn default_target_system() -> u8 {
    DEFAULT_TARGET_SYSTEM
}
fn default_target_component() -> u8 {
    DEFAULT_TARGET_COMPONENT
}
fn default_heartbeat_rate_hz() -> f64 {
    DEFAULT_HEARTBEAT_RATE_HZ
}
fn default_link_timeout_ms() -> u64 {
    DEFAULT_LINK_TIMEOUT_MS
}
fn default_timesync_rate_hz() -> f64 {
    DEFAULT_TIMESYNC_RATE_HZ
}
fn default_timesync_max_rtt_ms() -> u64 {
    DEFAULT_TIMESYNC_MAX_RTT_MS
}
fn default_command_timeout_ms() -> u64 {
    DEFAULT_COMMAND_TIMEOUT_MS
}
fn default_command_retries() -> u32 {
    DEFAULT_COMMAND_RETRIES
}
fn default_critical() -> bool {
    true
}

/// The period of a positive, finite rate; `None` for anything else.
fn period(rate_hz: f64) -> Option<Duration> {
    if rate_hz > 0.0 {
        Duration::try_from_secs_f64(1.0 / rate_hz).ok()
    } else {
        None
    }
}

impl VehicleConfig {
    /// A vehicle link at `address` with every other key at its default.
    pub fn new(address: MavAddress) -> Self {
        VehicleConfig {
            address,
            system_id: DEFAULT_SYSTEM_ID,
            component_id: DEFAULT_COMPONENT_ID,
            target_system: DEFAULT_TARGET_SYSTEM,
            target_component: DEFAULT_TARGET_COMPONENT,
            heartbeat_rate_hz: DEFAULT_HEARTBEAT_RATE_HZ,
            link_timeout_ms: DEFAULT_LINK_TIMEOUT_MS,
            timesync_rate_hz: DEFAULT_TIMESYNC_RATE_HZ,
            timesync_max_rtt_ms: DEFAULT_TIMESYNC_MAX_RTT_MS,
            command_timeout_ms: DEFAULT_COMMAND_TIMEOUT_MS,
            command_retries: DEFAULT_COMMAND_RETRIES,
            critical: true,
            signing: None,
        }
    }

    /// Time between our heartbeats. For a rate that validation would refuse (0, negative,
    /// NaN: only in a hand-built config) this is the default 1 s period.
    pub fn heartbeat_period(&self) -> Duration {
        period(self.heartbeat_rate_hz).unwrap_or(Duration::from_secs(1))
    }

    /// Time between our TIMESYNC requests; `None` when they are off (`timesync_rate_hz = 0`).
    pub fn timesync_period(&self) -> Option<Duration> {
        period(self.timesync_rate_hz)
    }

    /// `link_timeout_ms` as a duration.
    pub fn link_timeout(&self) -> Duration {
        Duration::from_millis(self.link_timeout_ms)
    }

    /// `timesync_max_rtt_ms` as a duration.
    pub fn timesync_max_rtt(&self) -> Duration {
        Duration::from_millis(self.timesync_max_rtt_ms)
    }

    /// `command_timeout_ms` as a duration.
    pub fn command_timeout(&self) -> Duration {
        Duration::from_millis(self.command_timeout_ms)
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        scope.range("system_id", self.system_id, 1..=255);
        scope.range("component_id", self.component_id, 1..=255);
        // Slower than one heartbeat per 10 s would trip PX4's data-link-loss failsafe, whose
        // timeout `COM_DL_LOSS_T` defaults to 10 s; 50 Hz is far past any use.
        scope.range("heartbeat_rate_hz", self.heartbeat_rate_hz, 0.1..=50.0);
        scope.range("link_timeout_ms", self.link_timeout_ms, 100..=60_000);
        scope.range("timesync_rate_hz", self.timesync_rate_hz, 0.0..=50.0);
        scope.range("timesync_max_rtt_ms", self.timesync_max_rtt_ms, 1..=1000);
        scope.range("command_timeout_ms", self.command_timeout_ms, 10..=60_000);
        scope.range("command_retries", self.command_retries, 0..=20);
        if let Some(signing) = &self.signing {
            signing.validate(&mut scope.child("signing"));
        }
    }
}

/// `[vehicle.signing]`: MAVLink 2 message signing.
///
/// `Debug` and the printed config leave the key out: it is a secret.
#[derive(Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigningConfig {
    /// The 32-byte secret key as 64 hexadecimal digits.
    pub key_hex: String,
    /// The link id that our signatures carry.
    #[serde(default)]
    pub link_id: u8,
    /// Whether unsigned messages from the vehicle are accepted anyway (for a vehicle that has
    /// not been given the key yet).
    #[serde(default)]
    pub accept_unsigned: bool,
}

/// Why `key_hex` is not a signing key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SigningKeyError {
    #[error("has {len} characters, expected exactly 64 hexadecimal digits (32 bytes)")]
    Length { len: usize },
    #[error("character {index} is {found:?}, expected a hexadecimal digit")]
    NotHex { index: usize, found: char },
}

impl SigningConfig {
    /// The key as bytes, or why `key_hex` is not one.
    pub fn try_key(&self) -> Result<[u8; 32], SigningKeyError> {
        let len = self.key_hex.chars().count();
        if len != 64 {
            return Err(SigningKeyError::Length { len });
        }
        let mut key = [0u8; 32];
        let mut digits = self.key_hex.chars().enumerate();
        for byte in key.iter_mut() {
            let mut value = 0u8;
            for _ in 0..2 {
                let Some((index, c)) = digits.next() else {
                    return Err(SigningKeyError::Length { len });
                };
                let Some(d) = c.to_digit(16) else {
                    return Err(SigningKeyError::NotHex { index, found: c });
                };
                // `to_digit(16)` is below 16, so the cast and the shift cannot overflow.
                value = (value << 4) | d as u8;
            }
            *byte = value;
        }
        Ok(key)
    }

    /// The key as bytes. Every config that `parse` or `load` returns has a valid key (validate
    /// refuses any other); for a hand-built one that was never validated, an invalid `key_hex`
    /// gives all zeros, which no vehicle accepts as its key — use [`Self::try_key`] there.
    pub fn key(&self) -> [u8; 32] {
        self.try_key().unwrap_or([0; 32])
    }

    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        if let Err(e) = self.try_key() {
            scope.fail("key_hex", e.to_string());
        } else if self.key() == [0; 32] {
            scope.fail("key_hex", "an all-zero key is no secret");
        }
    }
}

impl fmt::Debug for SigningConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SigningConfig")
            .field("key_hex", &"<redacted>")
            .field("link_id", &self.link_id)
            .field("accept_unsigned", &self.accept_unsigned)
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signing(key_hex: &str) -> SigningConfig {
        SigningConfig {
            key_hex: key_hex.into(),
            link_id: 0,
            accept_unsigned: false,
        }
    }

    #[test]
    fn a_hex_key_decodes_to_its_bytes_in_order() {
        let hex = "000102030405060708090a0b0c0d0e0f101112131415161718191A1B1C1D1E1F";
        let mut expected = [0u8; 32];
        for (i, b) in expected.iter_mut().enumerate() {
            *b = i as u8;
        }
        assert_eq!(signing(hex).try_key(), Ok(expected));
        assert_eq!(signing(hex).key(), expected);
    }

    #[test]
    fn a_key_of_the_wrong_length_or_alphabet_is_refused() {
        assert_eq!(
            signing("abcd").try_key(),
            Err(SigningKeyError::Length { len: 4 })
        );
        let mut bad = "0".repeat(63);
        bad.push('g');
        assert_eq!(
            signing(&bad).try_key(),
            Err(SigningKeyError::NotHex {
                index: 63,
                found: 'g'
            })
        );
        // 64 characters but 65 bytes: a multi-byte char must not shift the digits.
        let mut multibyte = "0".repeat(63);
        multibyte.push('é');
        assert_eq!(
            signing(&multibyte).try_key(),
            Err(SigningKeyError::NotHex {
                index: 63,
                found: 'é'
            })
        );
    }

    #[test]
    fn rates_become_periods_and_a_zero_timesync_rate_turns_it_off() {
        let mut v = VehicleConfig::new("udpin:0.0.0.0:14550".parse().unwrap());
        assert_eq!(v.heartbeat_period(), Duration::from_secs(1));
        assert_eq!(v.timesync_period(), Some(Duration::from_millis(100)));
        v.timesync_rate_hz = 0.0;
        assert_eq!(v.timesync_period(), None);
        v.heartbeat_rate_hz = f64::NAN;
        assert_eq!(v.heartbeat_period(), Duration::from_secs(1));
        v.heartbeat_rate_hz = 4.0;
        assert_eq!(v.heartbeat_period(), Duration::from_millis(250));
        assert_eq!(v.link_timeout(), Duration::from_millis(3000));
    }

    #[test]
    fn debug_output_does_not_show_the_key() {
        let hex = "ab".repeat(32);
        let shown = format!("{:?}", signing(&hex));
        assert!(!shown.contains(&hex), "{shown}");
    }
}
