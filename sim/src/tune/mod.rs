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
pub mod plant;
pub mod rig;
pub mod zn;
