//! Which actors a config starts, and in which stage.

use parcelgcs_actors::supervisor::Supervisor;

/// The MCAP and Rerun loggers, in the logger stage (stopped last).
pub fn spawn_loggers(_sup: &mut Supervisor, _cfg: &parcelgcs_config::Config) {}
