//! `parcelgcs logs list|download`: the vehicle's own flight logs (PX4's ULogs, or the built-in
//! simulator's) over MAVLink's log protocol, from the command line — what QGroundControl's log
//! download page does, through `actors::logdl`.
//!
//! Known limits: the vehicle must not be talking to another ground station on the same link at
//! the same time (the protocol has one transfer per vehicle); with `udpin:` the vehicle must
//! speak first (PX4 sends heartbeats, so it does).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context as _, bail};
use parcelgcs_actors::bus::{LogDownloadEvent, VehicleState};
use parcelgcs_actors::logdl::OwnLink;
use parcelgcs_actors::logdl::logic::newest;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{MavAddress, VehicleConfig};

#[derive(Debug, clap::Args)]
pub struct LogsArgs {
    #[command(subcommand)]
    pub command: LogsCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum LogsCommand {
    /// List the vehicle's logs (id, size, time).
    List {
        /// The vehicle: `udpin:ADDR:PORT` (PX4 SITL sends to 14540), `udpout:`, `tcpout:`,
        /// `serial:`.
        #[arg(long, default_value = "udpin:0.0.0.0:14540")]
        vehicle: String,
    },
    /// Download one log (the newest by default) as `<out>/<name>.ulg`.
    Download {
        #[arg(long, default_value = "udpin:0.0.0.0:14540")]
        vehicle: String,
        /// The log's id from `parcelgcs logs list`.
        #[arg(long)]
        id: Option<u16>,
        #[arg(long, default_value = ".")]
        out: PathBuf,
        /// File name without `.ulg` (default `log_<id>`).
        #[arg(long)]
        name: Option<String>,
    },
}

/// How long to wait for the vehicle's first heartbeat.
const HEARTBEAT_WAIT: Duration = Duration::from_secs(10);

pub fn run(args: &LogsArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("start the async runtime")?;
    rt.block_on(async {
        let vehicle = match &args.command {
            LogsCommand::List { vehicle } | LogsCommand::Download { vehicle, .. } => vehicle,
        };
        let address: MavAddress = vehicle
            .parse()
            .map_err(|e| anyhow::anyhow!("--vehicle {vehicle}: {e}"))?;
        let bus = Bus::new(Clock::new(), BusCapacity::default());
        let mut states = bus.subscribe::<VehicleState>();
        let own = OwnLink::start(&bus, VehicleConfig::new(address));
        let r = async {
            tokio::time::timeout(HEARTBEAT_WAIT, states.recv())
                .await
                .with_context(|| format!("no heartbeat from {vehicle} within 10 s"))?
                .map_err(|_| anyhow::anyhow!("bus closed"))?;
            let entries = own.client.list().await?;
            match &args.command {
                LogsCommand::List { .. } => {
                    if entries.is_empty() {
                        println!("no logs on the vehicle");
                    }
                    for e in &entries {
                        println!(
                            "log {:>3}  {:>10} bytes  time_utc {}",
                            e.id, e.size, e.time_utc
                        );
                    }
                    Ok(())
                }
                LogsCommand::Download { id, out, name, .. } => {
                    let entry = match id {
                        Some(id) => entries.iter().find(|e| e.id == *id).copied(),
                        None => newest(&entries),
                    };
                    let Some(entry) = entry else {
                        bail!("no such log on the vehicle ({} logs)", entries.len());
                    };
                    let name = name.clone().unwrap_or_else(|| format!("log_{}", entry.id));
                    let mut events = bus.subscribe::<LogDownloadEvent>();
                    let path = own
                        .client
                        .download_to(&entry, &out.join(format!("{name}.ulg")))
                        .await?;
                    let mut rerequests = 0;
                    while let Some(e) = events.try_recv() {
                        rerequests = e.msg.rerequests;
                    }
                    println!(
                        "{} ({} bytes, log {}, {} re-requests)",
                        path.display(),
                        entry.size,
                        entry.id,
                        rerequests
                    );
                    Ok(())
                }
            }
        }
        .await;
        own.close().await;
        r
    })
}
