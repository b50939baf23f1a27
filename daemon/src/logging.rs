//! Tracing set-up: human format or JSON on stderr, plus the layer that copies log lines onto the
//! bus for the recordings. `RUST_LOG` filters as usual (default `info`).

use parcelgcs_actors::log_layer::BusLogLayer;
use tracing_subscriber::EnvFilter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    Human,
    Json,
}

/// Installs the global subscriber; returns the bus layer to attach once the bus exists.
pub fn init(format: LogFormat) -> BusLogLayer {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let bus_layer = BusLogLayer::new(tracing::Level::INFO);
    let registry = tracing_subscriber::registry()
        .with(filter)
        .with(bus_layer.clone());
    let stderr = std::io::stderr;
    match format {
        LogFormat::Human => registry
            .with(tracing_subscriber::fmt::layer().with_writer(stderr))
            .init(),
        LogFormat::Json => registry
            .with(
                tracing_subscriber::fmt::layer()
                    .json()
                    .flatten_event(true)
                    .with_writer(stderr),
            )
            .init(),
    }
    bus_layer
}
