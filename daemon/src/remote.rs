//! `parcelgcs remote ...`: the remote operator's client over Zenoh — list the vehicles that are
//! up, watch telemetry, send a command, ask for configuration. Thin over
//! `parcelgcs_actors::zenoh_bridge::client`; output is one JSON object per line, for people and
//! scripts alike.
//!
//! The session is configured like the daemon's `[zenoh]` section: a Zenoh JSON5 file passed
//! through (`--zenoh-config`, where the operator's user/password and the router's CA go), with
//! `--mode` and `--connect` on top. What the operator may do is the router's ACL's decision.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use clap::{Args, Subcommand, ValueEnum};
use parcelgcs_actors::zenoh_bridge::client::Remote;
use parcelgcs_actors::zenoh_bridge::{Command as VehicleCommand, session_config};
use parcelgcs_config::{ZenohConfig, ZenohMode};

#[derive(Debug, Args)]
pub struct RemoteArgs {
    /// A Zenoh JSON5 config file (user/password, TLS CA, ...), passed through to Zenoh.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// `peer` or `client` (of a router); the file's mode, else peer, when absent.
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// An endpoint to connect to, e.g. `tls/router.local:7447` (repeatable).
    #[arg(long)]
    connect: Vec<String>,
    /// How long to wait for answers, in milliseconds.
    #[arg(long, default_value_t = 10_000)]
    timeout_ms: u64,
    #[command(subcommand)]
    command: RemoteCommand,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Mode {
    Peer,
    Client,
}

#[derive(Debug, Subcommand)]
enum RemoteCommand {
    /// The vehicles whose daemon is up, and whether their link is.
    List,
    /// Print telemetry samples as they come.
    Watch {
        /// A vehicle name, or `*` for all.
        vehicle: String,
        /// A bus topic (`/vehicle/state`, `/mocap/pose`, ...), or `**` for all.
        #[arg(long, default_value = "**")]
        topic: String,
        /// Stop after this many samples (0: until interrupted).
        #[arg(long, default_value_t = 0)]
        count: u64,
    },
    /// Send a command and print the vehicle's outcome.
    Command {
        vehicle: String,
        /// arm, disarm, takeoff, hold, land, rtl, abort, start_mission, start_experiment.
        name: String,
    },
    /// Ask a daemon's configurator to plan a parcel (the request's JSON body as given).
    Plan {
        vehicle: String,
        /// The parcel as JSON (the configurator's parcel spec), or @FILE to read it from a file.
        parcel: String,
    },
}

pub fn run(args: &RemoteArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("start the async runtime")?;
    rt.block_on(run_async(args))
}

async fn run_async(args: &RemoteArgs) -> anyhow::Result<()> {
    let section = ZenohConfig {
        mode: args.mode.map(|m| match m {
            Mode::Peer => ZenohMode::Peer,
            Mode::Client => ZenohMode::Client,
        }),
        connect: args.connect.clone(),
        listen: Vec::new(),
        config_file: args.zenoh_config.clone(),
        vehicle_name: None,
    };
    for endpoint in &section.connect {
        parcelgcs_config::sections::zenoh::check_endpoint(endpoint)
            .map_err(|e| anyhow::anyhow!("--connect {e}"))?;
    }
    let remote = Remote::open(session_config(&section)?).await?;
    let timeout = Duration::from_millis(args.timeout_ms);
    let result = match &args.command {
        RemoteCommand::List => {
            for v in remote.vehicles(timeout).await? {
                println!(
                    "{}",
                    serde_json::json!({ "vehicle": v.name, "daemon": v.daemon, "link": v.link })
                );
            }
            Ok(())
        }
        RemoteCommand::Watch {
            vehicle,
            topic,
            count,
        } => {
            let mut watch = remote.watch(vehicle, topic).await?;
            let mut seen = 0u64;
            while let Some(t) = watch.next().await {
                println!(
                    "{}",
                    serde_json::json!({
                        "vehicle": t.vehicle, "topic": t.topic,
                        "encoding": t.encoding, "msg": t.json,
                    })
                );
                seen += 1;
                if *count > 0 && seen >= *count {
                    break;
                }
            }
            Ok(())
        }
        RemoteCommand::Command { vehicle, name } => {
            if VehicleCommand::parse(name).is_none() {
                anyhow::bail!(
                    "unknown command `{name}`; known are {}",
                    parcelgcs_actors::zenoh_bridge::commands::known_commands()
                );
            }
            let reply = remote.command(vehicle, name, timeout).await?;
            println!("{reply}");
            if reply["result"] == "accepted" || reply["result"] == "requested" {
                Ok(())
            } else {
                Err(anyhow::anyhow!(
                    "{vehicle}: {name} was not accepted: {}",
                    reply["result"]
                ))
            }
        }
        RemoteCommand::Plan { vehicle, parcel } => {
            let text = match parcel.strip_prefix('@') {
                Some(path) => std::fs::read_to_string(path)
                    .with_context(|| format!("read the parcel from {path}"))?,
                None => parcel.clone(),
            };
            let body: serde_json::Value =
                serde_json::from_str(&text).context("the parcel is not JSON")?;
            let reply = remote.config(vehicle, "plan", &body, timeout).await?;
            println!("{reply}");
            Ok(())
        }
    };
    remote.close().await?;
    result
}
