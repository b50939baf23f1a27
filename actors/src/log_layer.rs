//! A `tracing` layer that puts the daemon's own log lines on the bus as [`LogLine`], so the MCAP
//! and Rerun recordings hold them beside the telemetry (as `foxglove.Log`).
//!
//! The layer exists before the bus does (tracing is set up first); it starts forwarding once
//! [`BusLogLayer::attach`] hands it the bus. Publishing never waits, like every bus publish.

use std::fmt::Write as _;
use std::sync::{Arc, OnceLock};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::Layer;
use tracing_subscriber::layer::Context;

use crate::bus::{Bus, LogLine};

/// Forwards events at `min_level` and above to the bus once attached.
#[derive(Debug, Clone)]
pub struct BusLogLayer {
    bus: Arc<OnceLock<Bus>>,
    min_level: Level,
}

impl BusLogLayer {
    pub fn new(min_level: Level) -> Self {
        Self {
            bus: Arc::new(OnceLock::new()),
            min_level,
        }
    }

    /// Starts forwarding to `bus` (the first call wins).
    pub fn attach(&self, bus: Bus) {
        let _ = self.bus.set(bus);
    }
}

#[derive(Default)]
struct Collect {
    message: String,
    fields: String,
}

impl Visit for Collect {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            let _ = write!(self.fields, " {}={value:?}", field.name());
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            let _ = write!(self.fields, " {}={value}", field.name());
        }
    }
}

impl<S: Subscriber> Layer<S> for BusLogLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let meta = event.metadata();
        if *meta.level() > self.min_level {
            return;
        }
        let Some(bus) = self.bus.get() else { return };
        let mut c = Collect::default();
        event.record(&mut c);
        bus.publish(LogLine {
            level: meta.level().to_string(),
            target: meta.target().to_string(),
            message: format!("{}{}", c.message, c.fields),
            file: meta.file().map(str::to_string),
            line: meta.line(),
        });
    }
}
