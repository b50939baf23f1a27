//! `parcelgcs configure`: ask the running daemon (`parcelgcs run` with a `[control]` section)
//! for a parcel's plan and gains, have it write the parcel's folder of files and, with
//! `--upload`, put the gains and the control-allocation geometry on the vehicle, each value read
//! back and compared. Prints the report; exits non-zero when anything was refused, timed out or
//! unknown. Only maps arguments: the work is the daemon's configurator
//! (`parcelgcs_actors::configurator`), reached over its control socket.

use std::path::PathBuf;

use anyhow::{Context, bail};
use parcelgcs_actors::configurator::control::{self, ControlRequest, ControlResponse};
use parcelgcs_actors::configurator::{ConfigureReport, ConfigureRequest, GainsSource, ParamStatus};
use parcelgcs_airframe::export::px4::ParamValue;
use parcelgcs_config::sections::daemon::DEFAULT_VEHICLE_NAME;

use crate::parcel::ParcelArgs;
use crate::tune::RuleArg;

/// Configure a parcel through the running daemon: plan, gains, files, verified upload.
#[derive(clap::Args, Debug)]
pub struct ConfigureArgs {
    #[command(flatten)]
    pub parcel: ParcelArgs,
    /// Tune this parcel now (Ziegler–Nichols in simulation, validated) instead of interpolating
    /// the gains database.
    #[arg(long)]
    pub autotune: bool,
    /// The rule of an autotune.
    #[arg(long, value_enum, default_value_t = RuleArg::Classic)]
    pub rule: RuleArg,
    /// Upload the gains and the geometry to the daemon's vehicle, verified.
    #[arg(long)]
    pub upload: bool,
    /// The folder for this parcel's files (the daemon's `[control] output_dir/<parcel>` without
    /// it). A relative path is taken from this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The daemon's control socket.
    #[arg(long, conflicts_with = "config")]
    pub socket: Option<PathBuf>,
    /// The daemon's config file, to find its control socket there.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the daemon's JSON report instead of the table.
    #[arg(long)]
    pub json: bool,
}

fn socket(args: &ConfigureArgs) -> anyhow::Result<PathBuf> {
    if let Some(s) = &args.socket {
        return Ok(s.clone());
    }
    if let Some(file) = &args.config {
        let cfg = parcelgcs_config::load(file).map_err(|e| anyhow::anyhow!("{e}"))?;
        let Some(c) = &cfg.control else {
            bail!(
                "{} has no [control] section: its daemon has no control socket",
                file.display()
            );
        };
        return Ok(c.socket_path(&cfg.daemon.vehicle_name));
    }
    Ok(parcelgcs_config::default_socket_path(DEFAULT_VEHICLE_NAME))
}

fn absolute(p: &std::path::Path) -> anyhow::Result<PathBuf> {
    if p.is_absolute() {
        return Ok(p.to_path_buf());
    }
    Ok(std::env::current_dir()
        .context("the working directory")?
        .join(p))
}

fn value(v: &ParamValue) -> String {
    match v {
        ParamValue::Int(i) => i.to_string(),
        ParamValue::Real(f) => f.to_string(),
    }
}

fn print_report(r: &ConfigureReport) {
    let g = &r.gains;
    println!(
        "parcel {}: {} modules, {:.3} kg, Ixx {:.4} Iyy {:.4} kg·m²",
        r.parcel, r.plan.modules, r.plan.mass_kg, r.plan.ixx_kg_m2, r.plan.iyy_kg_m2
    );
    let source = match g.source {
        GainsSource::Database => format!(
            "gains database, confidence {:.2}",
            g.confidence.unwrap_or(0.0)
        ),
        GainsSource::Autotune => format!("autotune ({})", g.rule),
    };
    println!("gains from the {source}");
    for (name, a) in [("roll", &g.roll), ("pitch", &g.pitch)] {
        println!(
            "  {name:<6} P {:.4} I {:.3} D {:.5} (Ku {:.4}, Tu {:.4} s)",
            a.p, a.i, a.d, a.ku, a.tu_s
        );
    }
    if let Some(o) = &g.outside_hull {
        println!("  outside the database's hull: {o}; rerun with --autotune");
    }
    if let Some(v) = &g.validation {
        println!(
            "  validation: {}, roll step {:.1} % overshoot, pitch step {:.1} %",
            if v.stable { "stable" } else { "NOT STABLE" },
            v.roll_overshoot_pct,
            v.pitch_overshoot_pct
        );
    }
    println!("{} files in {}", r.files.len(), r.folder.display());
    if let Some(up) = &r.upload {
        println!(
            "upload: {} parameters, {} ok, {} refused, {} timed out, {} unknown",
            up.params.len(),
            up.count(ParamStatus::Ok),
            up.count(ParamStatus::Refused),
            up.count(ParamStatus::TimedOut),
            up.count(ParamStatus::Unknown)
        );
        println!(
            "  {:<16} {:<10} {:<14} {:<14} detail",
            "param", "status", "sent", "vehicle"
        );
        for p in &up.params {
            println!(
                "  {:<16} {:<10} {:<14} {:<14} {}",
                p.name,
                p.status.name(),
                value(&p.requested),
                p.vehicle_value.as_ref().map_or("-".into(), value),
                p.detail
            );
        }
    }
}

pub fn run(args: &ConfigureArgs) -> anyhow::Result<()> {
    let mut parcel = args.parcel.spec()?;
    if let Some(c) = &parcel.catalog {
        parcel.catalog = Some(absolute(c)?);
    }
    let request = ControlRequest::Configure(ConfigureRequest {
        parcel,
        autotune: args.autotune,
        rule: Some(args.rule.rule().name().to_string()),
        upload: args.upload,
        out_dir: args.out.as_deref().map(absolute).transpose()?,
    });
    let path = socket(args)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("start the async runtime")?;
    let response = rt.block_on(control::request(&path, &request))?;
    let report = match response {
        ControlResponse::Configured { report } => report,
        ControlResponse::Error { error } => bail!("the daemon refused: {error}"),
        other => bail!("the daemon answered something else: {other:?}"),
    };
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).context("the report as JSON")?
        );
    } else {
        print_report(&report);
    }
    if let Some(up) = &report.upload
        && !up.all_ok()
    {
        let names: Vec<String> = up
            .failures()
            .map(|p| format!("{} {}", p.name, p.status.name()))
            .collect();
        bail!(
            "{} of {} parameters not verified on the vehicle: {}",
            names.len(),
            up.params.len(),
            names.join(", ")
        );
    }
    Ok(())
}
