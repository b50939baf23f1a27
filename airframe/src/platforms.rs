//! The paper's experimental platforms (Table 1): two foam shells, 0.50 x 0.50 x 0.08 m and
//! 1.00 x 0.25 x 0.08 m, at 420 g and 760 g. Reused by the simulator's tests and the demo.
//!
//! The paper gives no material density; a foam shell of that size and mass is modelled as a
//! uniform box (0.42 kg / 0.02 m³ = 21 kg/m³, the density of expanded polystyrene itself).

use crate::parcel::Parcel;

/// One of Table 1's platforms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Platform {
    A,
    B,
    C,
    D,
}

impl Platform {
    pub const ALL: [Platform; 4] = [Platform::A, Platform::B, Platform::C, Platform::D];

    /// The platform's letter.
    pub fn name(self) -> &'static str {
        match self {
            Platform::A => "A",
            Platform::B => "B",
            Platform::C => "C",
            Platform::D => "D",
        }
    }

    /// Parses "A".."D" (case-insensitive).
    pub fn from_name(name: &str) -> Option<Platform> {
        Platform::ALL
            .into_iter()
            .find(|p| p.name().eq_ignore_ascii_case(name.trim()))
    }

    /// Table 1's parcel: (length, width, height) in metres and mass in kg.
    pub fn dimensions(self) -> (f64, f64, f64, f64) {
        match self {
            Platform::A => (0.50, 0.50, 0.08, 0.420),
            Platform::B => (0.50, 0.50, 0.08, 0.760),
            Platform::C => (1.00, 0.25, 0.08, 0.420),
            Platform::D => (1.00, 0.25, 0.08, 0.760),
        }
    }

    /// The parcel, uniform density, centred centre of gravity.
    pub fn parcel(self) -> Parcel {
        let (l, w, h, m) = self.dimensions();
        Parcel::uniform(l, w, h, m)
    }
}
