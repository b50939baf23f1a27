//! `[offboard]`: the indoor experiment of the paper's Table 2, flown in PX4's offboard mode.
//!
//! The trajectory (take-off, hold, one loop of the 3D Lissajous eight, hold, land), the setpoint
//! stream and how OFFBOARD is entered, what an abort commands, the geofence the whole trajectory
//! must stay in, and the pre-flight check's thresholds. Without this section no offboard actor
//! runs. The defaults are the paper's (2 m, 5 / 5 / 40 / 5 / 5 s, a 4 × 2 × 2 m loop volume).

use serde::{Deserialize, Serialize};

use crate::check::Scope;

/// How OFFBOARD is entered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OffboardEngage {
    /// The daemon requests OFFBOARD (DO_SET_MODE) after the warm-up stream.
    Command,
    /// The operator switches to OFFBOARD on the RC, as in the paper; the daemon waits for it.
    RcSwitch,
}

/// What an abort in flight commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OffboardAbort {
    /// AUTO.LOITER.
    Hold,
    /// AUTO.LAND.
    Land,
}

/// The pre-flight items `preflight_skip` may name.
pub const PREFLIGHT_ITEMS: &[&str] = &[
    "link",
    "mocap",
    "estimator",
    "params",
    "batteries",
    "geofence",
];

/// 50 Hz: well above PX4's 2 Hz offboard proof-of-life, and what MAVROS examples stream.
pub const DEFAULT_RATE_HZ: f64 = 50.0;
/// One second of stream before OFFBOARD, as PX4's and MAVROS's offboard examples do.
pub const DEFAULT_WARMUP_MS: u64 = 1000;
/// Ten seconds for OFFBOARD (or the operator's switch) and for arming.
pub const DEFAULT_ENGAGE_TIMEOUT_MS: u64 = 10_000;
/// The paper's Table 2.
pub const DEFAULT_ALTITUDE_M: f64 = 2.0;
pub const DEFAULT_TAKEOFF_S: f64 = 5.0;
pub const DEFAULT_HOLD_BEFORE_S: f64 = 5.0;
pub const DEFAULT_LISSAJOUS_S: f64 = 40.0;
pub const DEFAULT_HOLD_AFTER_S: f64 = 5.0;
pub const DEFAULT_LAND_S: f64 = 5.0;
/// Half-extents of the loop: the paper's 4 × 2 m footprint, ±0.5 m of its 2 m height.
pub const DEFAULT_AMPLITUDE_NORTH_M: f64 = 2.0;
pub const DEFAULT_AMPLITUDE_EAST_M: f64 = 1.0;
pub const DEFAULT_AMPLITUDE_DOWN_M: f64 = 0.5;
/// Smooth speed-up and slow-down at the loop's ends (keeps acceleration under 1 m/s²).
pub const DEFAULT_RAMP_S: f64 = 4.0;
/// The fence: the loop's box plus 0.5 m each side, 3.5 m ceiling.
pub const DEFAULT_FENCE_NORTH_M: f64 = 2.5;
pub const DEFAULT_FENCE_EAST_M: f64 = 1.5;
pub const DEFAULT_FENCE_CEILING_M: f64 = 3.5;
/// PX4's guidance for external vision: at least 30 Hz.
pub const DEFAULT_MOCAP_MIN_RATE_HZ: f64 = 30.0;
/// 10 cm between PX4's local position and the mocap pose.
pub const DEFAULT_ESTIMATOR_TOLERANCE_M: f64 = 0.1;
/// Half charge: the paper swapped batteries "well before complete depletion".
pub const DEFAULT_BATTERY_MIN_PCT: u8 = 50;

/// `[offboard]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OffboardConfig {
    /// Setpoint stream rate.
    pub rate_hz: f64,
    /// Stream time before OFFBOARD is requested or awaited, milliseconds.
    pub warmup_ms: u64,
    pub engage: OffboardEngage,
    /// Wait for OFFBOARD and for arming, milliseconds.
    pub engage_timeout_ms: u64,
    pub on_abort: OffboardAbort,
    pub altitude_m: f64,
    pub takeoff_s: f64,
    pub hold_before_s: f64,
    pub lissajous_s: f64,
    pub hold_after_s: f64,
    pub land_s: f64,
    pub amplitude_north_m: f64,
    pub amplitude_east_m: f64,
    pub amplitude_down_m: f64,
    pub ramp_s: f64,
    /// The fence: ±north, ±east of the origin, and a ceiling above it.
    pub fence_north_m: f64,
    pub fence_east_m: f64,
    pub fence_ceiling_m: f64,
    pub mocap_min_rate_hz: f64,
    pub estimator_tolerance_m: f64,
    pub battery_min_pct: u8,
    /// Pre-flight items skipped by the operator (reported as skipped).
    pub preflight_skip: Vec<String>,
}

impl Default for OffboardConfig {
    fn default() -> Self {
        OffboardConfig {
            rate_hz: DEFAULT_RATE_HZ,
            warmup_ms: DEFAULT_WARMUP_MS,
            engage: OffboardEngage::Command,
            engage_timeout_ms: DEFAULT_ENGAGE_TIMEOUT_MS,
            on_abort: OffboardAbort::Land,
            altitude_m: DEFAULT_ALTITUDE_M,
            takeoff_s: DEFAULT_TAKEOFF_S,
            hold_before_s: DEFAULT_HOLD_BEFORE_S,
            lissajous_s: DEFAULT_LISSAJOUS_S,
            hold_after_s: DEFAULT_HOLD_AFTER_S,
            land_s: DEFAULT_LAND_S,
            amplitude_north_m: DEFAULT_AMPLITUDE_NORTH_M,
            amplitude_east_m: DEFAULT_AMPLITUDE_EAST_M,
            amplitude_down_m: DEFAULT_AMPLITUDE_DOWN_M,
            ramp_s: DEFAULT_RAMP_S,
            fence_north_m: DEFAULT_FENCE_NORTH_M,
            fence_east_m: DEFAULT_FENCE_EAST_M,
            fence_ceiling_m: DEFAULT_FENCE_CEILING_M,
            mocap_min_rate_hz: DEFAULT_MOCAP_MIN_RATE_HZ,
            estimator_tolerance_m: DEFAULT_ESTIMATOR_TOLERANCE_M,
            battery_min_pct: DEFAULT_BATTERY_MIN_PCT,
            preflight_skip: Vec::new(),
        }
    }
}

impl OffboardConfig {
    pub(crate) fn validate(&self, scope: &mut Scope<'_>) {
        // 5 Hz is the floor: PX4 drops offboard below 2 Hz, and a margin covers a late tick.
        scope.range("rate_hz", self.rate_hz, 5.0..=250.0);
        scope.range("warmup_ms", self.warmup_ms, 100..=10_000);
        scope.range("engage_timeout_ms", self.engage_timeout_ms, 1000..=600_000);
        scope.range("altitude_m", self.altitude_m, 0.5..=20.0);
        for (key, v) in [
            ("takeoff_s", self.takeoff_s),
            ("lissajous_s", self.lissajous_s),
            ("land_s", self.land_s),
        ] {
            scope.range(key, v, 1.0..=600.0);
        }
        scope.range("hold_before_s", self.hold_before_s, 0.0..=600.0);
        scope.range("hold_after_s", self.hold_after_s, 0.0..=600.0);
        for (key, v) in [
            ("amplitude_north_m", self.amplitude_north_m),
            ("amplitude_east_m", self.amplitude_east_m),
            ("amplitude_down_m", self.amplitude_down_m),
        ] {
            scope.range(key, v, 0.0..=50.0);
        }
        scope.range("ramp_s", self.ramp_s, 0.1..=300.0);
        if self.ramp_s > self.lissajous_s / 2.0 {
            scope.fail(
                "ramp_s",
                format!(
                    "{:?} is more than half of lissajous_s ({:?})",
                    self.ramp_s, self.lissajous_s
                ),
            );
        }
        scope.range("fence_north_m", self.fence_north_m, 0.1..=1000.0);
        scope.range("fence_east_m", self.fence_east_m, 0.1..=1000.0);
        scope.range("fence_ceiling_m", self.fence_ceiling_m, 0.5..=1000.0);
        scope.range("mocap_min_rate_hz", self.mocap_min_rate_hz, 1.0..=1000.0);
        scope.range(
            "estimator_tolerance_m",
            self.estimator_tolerance_m,
            0.001..=10.0,
        );
        scope.range("battery_min_pct", self.battery_min_pct, 0..=100);
        for name in &self.preflight_skip {
            if !PREFLIGHT_ITEMS.contains(&name.as_str()) {
                scope.fail(
                    "preflight_skip",
                    format!(
                        "`{name}` is not a pre-flight item ({})",
                        PREFLIGHT_ITEMS.join(", ")
                    ),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Violation;

    fn violations(cfg: &OffboardConfig) -> Vec<Violation> {
        let mut out = Vec::new();
        cfg.validate(&mut Scope::new("offboard", &mut out));
        out
    }

    #[test]
    fn the_defaults_are_the_papers_table_2_and_valid() {
        let c = OffboardConfig::default();
        assert!(violations(&c).is_empty());
        let total = c.takeoff_s + c.hold_before_s + c.lissajous_s + c.hold_after_s + c.land_s;
        assert_eq!(total, 60.0, "the paper's 60 s from take-off to landing");
    }

    #[test]
    fn an_unknown_preflight_item_and_a_ramp_longer_than_half_the_loop_are_refused() {
        let c = OffboardConfig {
            preflight_skip: vec!["batteries".into(), "battery".into()],
            ramp_s: 25.0,
            ..OffboardConfig::default()
        };
        let v = violations(&c);
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(
            v.iter()
                .any(|x| x.key == "offboard.preflight_skip" && x.message.contains("`battery`"))
        );
        assert!(v.iter().any(|x| x.key == "offboard.ramp_s"));
    }
}
