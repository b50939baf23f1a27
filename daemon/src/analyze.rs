//! `parcelgcs analyze FLIGHT.mcap [...]`: the paper's RMSE of a set of Table 2 flights (table on
//! stdout, JSON and the Fig. 11/12/13 SVGs on request). The method lives in
//! `parcelgcs_actors::analyze`; this is only the command line.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use parcelgcs_actors::analyze::{self, Flight, Report, Source, Window, svg};

#[derive(Debug, clap::Args)]
pub struct AnalyzeArgs {
    /// MCAP files written by the daemon, one per flight.
    #[arg(required = true)]
    pub flights: Vec<PathBuf>,
    /// What is compared with the setpoint: PX4's own estimate (the flight log's view, as in the
    /// paper) or the motion capture's pose.
    #[arg(long, value_parser = ["vehicle", "mocap"], default_value = "vehicle")]
    pub source: String,
    /// RMSE over the holds before and after the loop too, not the loop alone.
    #[arg(long)]
    pub include_holds: bool,
    /// Write the report as JSON here ("-" for stdout, after the table).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write fig11.svg, fig12.svg and fig13.svg into this folder.
    #[arg(long)]
    pub plots: Option<PathBuf>,
}

/// Reads, analyses and reports; returns the report for callers (the demo).
pub fn analyze_files(
    files: &[PathBuf],
    source: Source,
    window: Window,
    json: Option<&Path>,
    plots: Option<&Path>,
) -> anyhow::Result<Report> {
    let flights = files
        .iter()
        .map(|f| Flight::read(f, source))
        .collect::<Result<Vec<_>, _>>()?;
    let report = analyze::analyze(&flights, source, window)?;
    print!("{}", report.table());
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&report)?;
        if path == Path::new("-") {
            println!("{text}");
        } else {
            std::fs::write(path, text).with_context(|| format!("write {}", path.display()))?;
            println!("report: {}", path.display());
        }
    }
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
        let files = [
            (
                "fig11.svg",
                svg::fig11(&flights, "X, Y, Z vs time (grey: flights, blue: setpoint)"),
            ),
            ("fig12.svg", svg::fig12(&report, "Mean RMSE ± std")),
            (
                "fig13.svg",
                svg::fig13(&flights, "3D trajectories (grey: flights, blue: setpoint)"),
            ),
        ];
        for (name, text) in files {
            let path = dir.join(name);
            std::fs::write(&path, text).with_context(|| format!("write {}", path.display()))?;
            println!("plot: {}", path.display());
        }
    }
    Ok(report)
}

pub fn run(args: &AnalyzeArgs) -> anyhow::Result<()> {
    let source = if args.source == "mocap" {
        Source::Mocap
    } else {
        Source::Vehicle
    };
    let window = if args.include_holds {
        Window::WithHolds
    } else {
        Window::Loop
    };
    analyze_files(
        &args.flights,
        source,
        window,
        args.json.as_deref(),
        args.plots.as_deref(),
    )?;
    Ok(())
}
