//! `parcelgcs analyze FLIGHT.mcap [...]`: the paper's RMSE of a set of Table 2 flights (table on
//! stdout, JSON and the Fig. 11/12/13 SVGs on request), or, when the logs hold mission flights
//! (armed in AUTO.MISSION, or started by the daemon), the outdoor analysis: cross-track error per
//! leg, overshoot, altitude error and landing error from home, with Fig. 14. The methods live in
//! `parcelgcs_actors::analyze` (and its `outdoor` module); this is only the command line.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use parcelgcs_actors::analyze::outdoor::{self, OutdoorMission, OutdoorReport};
use parcelgcs_actors::analyze::{self, Flight, Report, Source, Window, svg};
use parcelgcs_actors::mission::plan::Home;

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
    /// Write fig11.svg, fig12.svg and fig13.svg (indoor) or fig14.svg (outdoor) into this folder.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Outdoor: home as LAT,LON in degrees (default: where the vehicle stood when it armed).
    #[arg(long, value_parser = parse_home)]
    pub home: Option<Home>,
    /// Outdoor: the mission's leg length, m (the paper's 50 m).
    #[arg(long, default_value_t = outdoor::OutdoorMission::default().distance_m)]
    pub distance: f64,
    /// Outdoor: the leg's bearing from north, degrees (the paper's 16°).
    #[arg(long, default_value_t = outdoor::OutdoorMission::default().bearing_deg)]
    pub bearing: f64,
    /// Outdoor: the cruise altitude above home, m (the paper's 5 m).
    #[arg(long, default_value_t = outdoor::OutdoorMission::default().altitude_m)]
    pub altitude: f64,
}

fn parse_home(s: &str) -> Result<Home, String> {
    let (lat, lon) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}` is not LAT,LON"))?;
    let num = |x: &str| {
        x.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{x}` is not a number"))
    };
    let (lat_deg, lon_deg) = (num(lat)?, num(lon)?);
    if lat_deg.abs() > 90.0 || lon_deg.abs() > 180.0 {
        return Err(format!("`{s}` is outside the globe"));
    }
    Ok(Home {
        lat_deg,
        lon_deg,
        alt_msl_m: 0.0,
    })
}

fn write_json(json: Option<&Path>, report: &serde_json::Value) -> anyhow::Result<()> {
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(report)?;
        if path == Path::new("-") {
            println!("{text}");
        } else {
            std::fs::write(path, text).with_context(|| format!("write {}", path.display()))?;
            println!("report: {}", path.display());
        }
    }
    Ok(())
}

/// The outdoor analysis of every mission flight in `files`; `None` when they hold none.
pub fn analyze_outdoor_files(
    files: &[PathBuf],
    home: Option<Home>,
    mission: &OutdoorMission,
    json: Option<&Path>,
    plots: Option<&Path>,
) -> anyhow::Result<Option<OutdoorReport>> {
    let mut flights = Vec::new();
    for f in files {
        flights.extend(outdoor::read(f, home)?);
    }
    if flights.is_empty() {
        return Ok(None);
    }
    let report = outdoor::analyze_outdoor(&flights, mission)?;
    print!("{}", report.table());
    write_json(json, &serde_json::to_value(&report)?)?;
    if let (Some(dir), Some(first)) = (plots, flights.first()) {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
        // Every flight is drawn about its own home; the mission path is the first's.
        let path = outdoor::mission_path(&first.home, mission);
        let text = svg::fig14(
            &flights,
            &path,
            "3D flight trajectories (grey: flights, blue: mission)",
        );
        let file = dir.join("fig14.svg");
        std::fs::write(&file, text).with_context(|| format!("write {}", file.display()))?;
        println!("plot: {}", file.display());
    }
    Ok(Some(report))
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
    write_json(json, &serde_json::to_value(&report)?)?;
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
    let mission = OutdoorMission {
        distance_m: args.distance,
        bearing_deg: args.bearing,
        altitude_m: args.altitude,
    };
    if analyze_outdoor_files(
        &args.flights,
        args.home,
        &mission,
        args.json.as_deref(),
        args.plots.as_deref(),
    )?
    .is_some()
    {
        return Ok(());
    }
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
