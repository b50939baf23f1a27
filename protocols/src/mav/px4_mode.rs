//! PX4 flight modes as HEARTBEAT's `custom_mode` carries them.
//!
//! PX4 packs `custom_mode` as bytes [reserved, reserved, main_mode, sub_mode] in little-endian
//! order: main mode in bits 16..24, sub mode in bits 24..32 (PX4's `px4_custom_mode.h`). The
//! numbers below are that header's `PX4_CUSTOM_MAIN_MODE_*` and `PX4_CUSTOM_SUB_MODE_AUTO_*`.

use std::fmt;

/// `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`: base_mode bit that says custom_mode is meaningful.
pub const MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: u8 = 1;
/// `MAV_MODE_FLAG_SAFETY_ARMED`.
pub const MAV_MODE_FLAG_SAFETY_ARMED: u8 = 128;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Px4Mode {
    Manual,
    Altctl,
    Posctl,
    PosctlOrbit,
    AutoReady,
    AutoTakeoff,
    AutoLoiter,
    AutoMission,
    AutoRtl,
    AutoLand,
    AutoFollowTarget,
    AutoPrecland,
    Acro,
    Offboard,
    Stabilized,
    /// A combination this table does not know, kept as its numbers.
    Other {
        main: u8,
        sub: u8,
    },
}

impl Px4Mode {
    /// (main mode, sub mode) numbers.
    pub fn numbers(self) -> (u8, u8) {
        match self {
            Px4Mode::Manual => (1, 0),
            Px4Mode::Altctl => (2, 0),
            Px4Mode::Posctl => (3, 0),
            Px4Mode::PosctlOrbit => (3, 1),
            Px4Mode::AutoReady => (4, 1),
            Px4Mode::AutoTakeoff => (4, 2),
            Px4Mode::AutoLoiter => (4, 3),
            Px4Mode::AutoMission => (4, 4),
            Px4Mode::AutoRtl => (4, 5),
            Px4Mode::AutoLand => (4, 6),
            Px4Mode::AutoFollowTarget => (4, 8),
            Px4Mode::AutoPrecland => (4, 9),
            Px4Mode::Acro => (5, 0),
            Px4Mode::Offboard => (6, 0),
            Px4Mode::Stabilized => (7, 0),
            Px4Mode::Other { main, sub } => (main, sub),
        }
    }

    pub fn from_numbers(main: u8, sub: u8) -> Self {
        const ALL: [Px4Mode; 15] = [
            Px4Mode::Manual,
            Px4Mode::Altctl,
            Px4Mode::Posctl,
            Px4Mode::PosctlOrbit,
            Px4Mode::AutoReady,
            Px4Mode::AutoTakeoff,
            Px4Mode::AutoLoiter,
            Px4Mode::AutoMission,
            Px4Mode::AutoRtl,
            Px4Mode::AutoLand,
            Px4Mode::AutoFollowTarget,
            Px4Mode::AutoPrecland,
            Px4Mode::Acro,
            Px4Mode::Offboard,
            Px4Mode::Stabilized,
        ];
        // Main modes other than AUTO and POSCTL ignore the sub mode, as PX4 does.
        let sub = if matches!(main, 3 | 4) { sub } else { 0 };
        ALL.into_iter()
            .find(|m| m.numbers() == (main, sub))
            .unwrap_or(Px4Mode::Other { main, sub })
    }

    /// Decodes HEARTBEAT's `custom_mode`.
    pub fn from_custom_mode(custom_mode: u32) -> Self {
        let main = ((custom_mode >> 16) & 0xff) as u8;
        let sub = ((custom_mode >> 24) & 0xff) as u8;
        Self::from_numbers(main, sub)
    }

    /// Encodes as HEARTBEAT's `custom_mode`.
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = self.numbers();
        (u32::from(main) << 16) | (u32::from(sub) << 24)
    }

    /// PX4's name of the mode, as QGroundControl shows it.
    pub fn name(self) -> String {
        match self {
            Px4Mode::Manual => "MANUAL".into(),
            Px4Mode::Altctl => "ALTCTL".into(),
            Px4Mode::Posctl => "POSCTL".into(),
            Px4Mode::PosctlOrbit => "POSCTL.ORBIT".into(),
            Px4Mode::AutoReady => "AUTO.READY".into(),
            Px4Mode::AutoTakeoff => "AUTO.TAKEOFF".into(),
            Px4Mode::AutoLoiter => "AUTO.LOITER".into(),
            Px4Mode::AutoMission => "AUTO.MISSION".into(),
            Px4Mode::AutoRtl => "AUTO.RTL".into(),
            Px4Mode::AutoLand => "AUTO.LAND".into(),
            Px4Mode::AutoFollowTarget => "AUTO.FOLLOW_TARGET".into(),
            Px4Mode::AutoPrecland => "AUTO.PRECLAND".into(),
            Px4Mode::Acro => "ACRO".into(),
            Px4Mode::Offboard => "OFFBOARD".into(),
            Px4Mode::Stabilized => "STABILIZED".into(),
            Px4Mode::Other { main, sub } => format!("UNKNOWN({main}.{sub})"),
        }
    }

    /// Parses PX4's name (case-insensitive); `HOLD` is AUTO.LOITER as in QGroundControl.
    pub fn from_name(name: &str) -> Option<Self> {
        let up = name.to_ascii_uppercase();
        if up == "HOLD" || up == "LOITER" {
            return Some(Px4Mode::AutoLoiter);
        }
        let aliases = [
            ("POSITION", "POSCTL"),
            ("ALTITUDE", "ALTCTL"),
            ("MISSION", "AUTO.MISSION"),
            ("RTL", "AUTO.RTL"),
            ("LAND", "AUTO.LAND"),
            ("TAKEOFF", "AUTO.TAKEOFF"),
        ];
        let canonical = aliases
            .iter()
            .find(|(a, _)| *a == up)
            .map(|(_, c)| *c)
            .unwrap_or(&up);
        (1..=7u8)
            .flat_map(|main| (0..=9u8).map(move |sub| Px4Mode::from_numbers(main, sub)))
            .find(|m| !matches!(m, Px4Mode::Other { .. }) && m.name() == canonical)
    }

    /// DO_SET_MODE's (param1, param2, param3): base mode with the custom flag, main, sub.
    pub fn do_set_mode_params(self) -> (f32, f32, f32) {
        let (main, sub) = self.numbers();
        (
            f32::from(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            f32::from(main),
            f32::from(sub),
        )
    }
}

impl fmt::Display for Px4Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offboard_and_auto_mission_decode_from_custom_mode_bytes() {
        // custom_mode bytes as PX4 sends them for OFFBOARD: [0, 0, 6, 0].
        assert_eq!(
            Px4Mode::from_custom_mode(u32::from_le_bytes([0, 0, 6, 0])),
            Px4Mode::Offboard
        );
        assert_eq!(Px4Mode::from_custom_mode(0x0404_0000), Px4Mode::AutoMission);
        assert_eq!(Px4Mode::from_custom_mode(0x0304_0000), Px4Mode::AutoLoiter);
    }

    #[test]
    fn every_known_mode_roundtrips_through_custom_mode_and_name() {
        for main in 1..=7u8 {
            for sub in 0..=9u8 {
                let m = Px4Mode::from_numbers(main, sub);
                if matches!(m, Px4Mode::Other { .. }) {
                    continue;
                }
                assert_eq!(Px4Mode::from_custom_mode(m.custom_mode()), m);
                assert_eq!(Px4Mode::from_name(&m.name()), Some(m), "{m}");
            }
        }
        assert_eq!(Px4Mode::from_name("hold"), Some(Px4Mode::AutoLoiter));
        assert_eq!(Px4Mode::from_name("nonsense"), None);
    }

    #[test]
    fn unknown_numbers_are_kept_not_guessed() {
        assert_eq!(
            Px4Mode::from_custom_mode(0x0042_0000),
            Px4Mode::Other { main: 0x42, sub: 0 }
        );
        assert_eq!(
            Px4Mode::from_custom_mode(0x0942_0000).name(),
            "UNKNOWN(66.0)"
        );
    }
}
