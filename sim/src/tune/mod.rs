//! Autotuning by Ziegler–Nichols on the simulated one-axis rig, the validation of its results in
//! the full 6-DoF simulator, and the build of the gains database (the paper's §III.A, Fig. 7–8).
//!
//! Map: [`analysis`] (the "drone response analysis": sustained-oscillation detector),
//! [`plant`] (the loop the tuner closes; a known linear plant for tests), [`rig`] (the drone on
//! the rig with the simulator's own rate controller and allocator), [`zn`] (the ultimate-gain
//! search and the ZN rules in PX4 units), [`validate`] (attitude step and disturbed hover in the
//! full simulator), [`tune_drone`] (roll and pitch of one morphology), [`database`] (the grid
//! build, parallel and resumable).

pub mod analysis;
pub mod database;
pub mod plant;
pub mod rig;
pub mod validate;
pub mod zn;

use crate::dynamics::RigAxis;
use crate::params::ParamStore;
use parcelgcs_airframe::AssembledDrone;
use rig::{Rig, RigError};
use zn::{Px4RateGains, SearchConfig, TuneError, ZnRule, find_ultimate_gain, px4_gains};

/// One axis's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisTune {
    pub ku: f64,
    pub tu_s: f64,
    pub gains: Px4RateGains,
    /// Trials the search ran.
    pub trials: usize,
}

/// Roll and pitch of one morphology; yaw keeps PX4's default, as in the paper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneTune {
    pub rule: ZnRule,
    pub roll: AxisTune,
    pub pitch: AxisTune,
}

/// Why a drone could not be tuned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TuneDroneError {
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error("{axis} axis: {source}")]
    Search {
        axis: &'static str,
        #[source]
        source: TuneError,
    },
}

/// Tune roll and pitch of `drone` on the rig, each separately.
pub fn tune_drone(
    drone: &AssembledDrone,
    rule: ZnRule,
    search: &SearchConfig,
) -> Result<DroneTune, TuneDroneError> {
    let axis = |a: RigAxis, name: &'static str| -> Result<AxisTune, TuneDroneError> {
        let mut rig = Rig::new(drone, a)?;
        let u = find_ultimate_gain(&mut rig, search)
            .map_err(|source| TuneDroneError::Search { axis: name, source })?;
        Ok(AxisTune {
            ku: u.ku,
            tu_s: u.tu_s,
            gains: px4_gains(u.ku, u.tu_s, rule),
            trials: u.trials.len(),
        })
    };
    Ok(DroneTune {
        rule,
        roll: axis(RigAxis::Roll, "roll")?,
        pitch: axis(RigAxis::Pitch, "pitch")?,
    })
}

impl DroneTune {
    /// The same Ku/Tu under another rule (no new experiment needed).
    pub fn with_rule(&self, rule: ZnRule) -> Self {
        let g = |a: &AxisTune| AxisTune {
            gains: px4_gains(a.ku, a.tu_s, rule),
            ..*a
        };
        Self {
            rule,
            roll: g(&self.roll),
            pitch: g(&self.pitch),
        }
    }

    /// A parameter store with the drone's geometry and these gains.
    pub fn params(&self, drone: &AssembledDrone) -> Result<ParamStore, crate::params::ParamError> {
        let mut p = ParamStore::new();
        p.apply_geometry(drone)?;
        validate::apply_gains(&mut p, &self.roll.gains, &self.pitch.gains)?;
        Ok(p)
    }
}
