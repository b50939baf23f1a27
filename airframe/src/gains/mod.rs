//! The gains database: rate-loop gains tuned in simulation (Ziegler–Nichols on the one-axis rig,
//! validated in the full simulator, see `parcelgcs-sim`'s `tune` module) for a grid of parcels,
//! stored in an SQLite file, and looked up for a new parcel by weighted-Gaussian interpolation
//! over its morphology (the paper's §III.A: "a database of gains ... interpolated for parcels
//! in between").
//!
//! Map: [`grid`] (the parcels the default database covers, Table 1's among them), [`store`]
//! (the SQLite file: schema, versions, resumable writes), [`interp`] (the Gaussian-kernel
//! lookup with a confidence and a hull check). This module owns the record types; the sim fills
//! them, this crate only stores and interpolates them (it does not depend on the simulator).
//!
//! Why SQLite (through rusqlite with its bundled C library): one self-contained file that ships
//! in the repository, transactional writes (an interrupted build leaves every finished row intact,
//! which is what makes the build resumable), and readable by any third-party tool (Python's
//! `sqlite3` reads it in our interop test) — none of which a JSON or TOML file gives for free.

pub mod grid;
pub mod interp;
pub mod store;

pub use interp::{Coverage, InterpError, Interpolator, Lookup};
pub use store::{GainsDb, SCHEMA_VERSION, StoreError};

use crate::vehicle::AssembledDrone;

/// Where the default database ships in the source tree (`airframe/data/gains.sqlite`, rebuilt by
/// `parcelgcs db build`).
pub fn default_database_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/gains.sqlite")
}

/// The features the interpolation works on, from the planner's assembled drone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Morphology {
    /// Whole drone (parcel + modules), kg.
    pub mass_kg: f64,
    /// Roll inertia about the CoG, kg·m².
    pub ixx_kg_m2: f64,
    /// Pitch inertia about the CoG, kg·m².
    pub iyy_kg_m2: f64,
    /// Propulsion modules (rotors).
    pub modules: usize,
}

impl Morphology {
    pub fn of(drone: &AssembledDrone) -> Self {
        Self {
            mass_kg: drone.mass_kg,
            ixx_kg_m2: drone.inertia_kg_m2[(0, 0)],
            iyy_kg_m2: drone.inertia_kg_m2[(1, 1)],
            modules: drone.rotors.len(),
        }
    }
}

/// A parcel of the grid as the database keys it: whole millimetres and grams, so that a resumed
/// build recognises the rows it already has without comparing floats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParcelKey {
    pub length_mm: u32,
    pub width_mm: u32,
    pub height_mm: u32,
    pub mass_g: u32,
}

impl ParcelKey {
    /// Rounds to whole millimetres and grams (negative or non-finite inputs become 0).
    pub fn from_m_kg(length_m: f64, width_m: f64, height_m: f64, mass_kg: f64) -> Self {
        let r = |v: f64| {
            if v.is_finite() && v > 0.0 {
                (v * 1000.0).round().min(f64::from(u32::MAX)) as u32
            } else {
                0
            }
        };
        Self {
            length_mm: r(length_m),
            width_mm: r(width_m),
            height_mm: r(height_m),
            mass_g: r(mass_kg),
        }
    }

    /// (length, width, height) in metres and the mass in kg.
    pub fn dimensions(&self) -> (f64, f64, f64, f64) {
        (
            f64::from(self.length_mm) / 1000.0,
            f64::from(self.width_mm) / 1000.0,
            f64::from(self.height_mm) / 1000.0,
            f64::from(self.mass_g) / 1000.0,
        )
    }

    pub fn parcel(&self) -> crate::parcel::Parcel {
        let (l, w, h, m) = self.dimensions();
        crate::parcel::Parcel::uniform(l, w, h, m)
    }
}

/// One axis's rate gains as PX4 stores them (`MC_*RATE_P/I/D`, with `MC_*RATE_K` = 1), with the
/// experiment they came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisGains {
    /// Ultimate gain, normalised torque per rad/s.
    pub ku: f64,
    /// Ultimate period, s.
    pub tu_s: f64,
    pub p: f64,
    pub i: f64,
    pub d: f64,
}

/// The validation figures stored with each tuned row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidationFigures {
    pub roll_overshoot_pct: f64,
    pub roll_settling_s: Option<f64>,
    pub pitch_overshoot_pct: f64,
    pub pitch_settling_s: Option<f64>,
    pub kick_peak_tilt_deg: f64,
    pub kick_settling_s: Option<f64>,
    pub kick_max_position_error_m: f64,
    pub stable: bool,
}

/// A tuned grid point.
#[derive(Debug, Clone, PartialEq)]
pub struct TunedRecord {
    pub key: ParcelKey,
    pub morphology: Morphology,
    /// The ZN rule's name (`classic`, `some-overshoot`, `no-overshoot`).
    pub rule: String,
    pub roll: AxisGains,
    pub pitch: AxisGains,
    pub validation: ValidationFigures,
}

/// What the build recorded for one grid point.
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    Tuned(TunedRecord),
    /// The planner found no viable drone for the parcel.
    Unplannable {
        key: ParcelKey,
        reason: String,
    },
    /// The drone was planned but the tuner or the simulator failed on it.
    Untunable {
        key: ParcelKey,
        reason: String,
    },
}

impl Entry {
    pub fn key(&self) -> ParcelKey {
        match self {
            Entry::Tuned(r) => r.key,
            Entry::Unplannable { key, .. } | Entry::Untunable { key, .. } => *key,
        }
    }
}
