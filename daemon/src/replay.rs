//! `parcelgcs replay FLIGHT.mcap... [--rrd OUT.rrd | --connect URL]`: a recorded flight into
//! Rerun, through the live logger's own drawing code (`parcelgcs_actors::rerun_log::replay`).
//! With a parcel (`--platform` or its measurements) the planned drone is drawn on the vehicle.
//! Without `--rrd` or `--connect` the recording goes to the first file's name with `.rrd`.

use std::path::PathBuf;

use anyhow::Context as _;
use parcelgcs_actors::rerun_log::replay::{ReplayOptions, replay_files};

use crate::parcel::ParcelArgs;

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The run's MCAP files, in the order they were written.
    #[arg(required = true, value_name = "FLIGHT.mcap")]
    pub files: Vec<PathBuf>,
    /// The `.rrd` recording to write (must not exist).
    #[arg(long, value_name = "OUT.rrd")]
    pub rrd: Option<PathBuf>,
    /// A Rerun viewer to stream to, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    #[arg(long, value_name = "URL")]
    pub connect: Option<String>,
    /// The parcel the flight carried, to draw the planned drone (optional).
    #[command(flatten)]
    pub parcel: ParcelArgs,
}

pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let airframe = if args.parcel.platform.is_some() || args.parcel.length_m.is_some() {
        Some(args.parcel.drone().context("the parcel to draw")?)
    } else {
        None
    };
    let first = args.files.first().context("no mcap file given")?;
    let rrd = match (&args.rrd, &args.connect) {
        (None, None) => Some(first.with_extension("rrd")),
        (rrd, _) => rrd.clone(),
    };
    let name = first
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let opts = ReplayOptions {
        rrd: rrd.clone(),
        connect_url: args.connect.clone(),
        airframe,
        recording_name: format!("{name} (replay)"),
    };
    let counts = replay_files(&args.files, &opts)?;
    println!(
        "replayed {} file(s): {} messages, {} skipped (not json), {} truncated file(s), {} rerun errors",
        counts.files, counts.messages, counts.skipped, counts.truncated, counts.errors
    );
    if let Some(rrd) = rrd {
        println!("rerun: {}", rrd.display());
    }
    if let Some(url) = &args.connect {
        println!("streamed to {url}");
    }
    Ok(())
}
