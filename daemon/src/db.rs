//! `parcelgcs db build` and `parcelgcs db lookup`: the gains database (paper §III.A). `build`
//! tunes and validates every parcel of the default grid in simulation on all cores, with a
//! progress bar, resuming a file that already has some rows; `lookup` interpolates gains for a
//! new parcel and, outside the database's hull, says so and offers (or, with `--tune-if-outside`,
//! runs) a fresh tune. Only maps arguments: the work is `parcelgcs_sim::tune::database`'s and
//! `parcelgcs_airframe::gains`'.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use parcelgcs_airframe::gains::{
    Coverage, Entry, GainsDb, Interpolator, Morphology, default_database_path, grid,
};
use parcelgcs_sim::tune::database::{BuildConfig, build};

use crate::tune::{ParcelArgs, RuleArg, TuneArgs};

/// The gains database.
#[derive(clap::Args, Debug)]
pub struct DbArgs {
    #[command(subcommand)]
    pub command: DbCommand,
}

#[derive(clap::Subcommand, Debug)]
pub enum DbCommand {
    /// Build (or resume) the database over the default parcel grid.
    Build(BuildArgs),
    /// Interpolate gains for a parcel.
    Lookup(LookupArgs),
}

#[derive(clap::Args, Debug)]
pub struct BuildArgs {
    /// The database file (resumed if it exists); the shipped default without it.
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Worker threads; all cores without it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// The ZN rule the rows are tuned with.
    #[arg(long, value_enum, default_value_t = RuleArg::Classic)]
    pub rule: RuleArg,
    /// Module catalog (TOML); the built-in default catalog without it.
    #[arg(long)]
    pub catalog: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct LookupArgs {
    #[command(flatten)]
    pub parcel: ParcelArgs,
    /// The database file; the shipped default without it.
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Outside the database's hull, tune this parcel now instead of only saying so.
    #[arg(long)]
    pub tune_if_outside: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &DbArgs) -> anyhow::Result<()> {
    match &args.command {
        DbCommand::Build(b) => run_build(b),
        DbCommand::Lookup(l) => run_lookup(l),
    }
}

fn bar(done: usize, total: usize) -> String {
    const WIDTH: usize = 30;
    let filled = (done * WIDTH)
        .checked_div(total)
        .unwrap_or(WIDTH)
        .min(WIDTH);
    format!("[{}{}]", "#".repeat(filled), " ".repeat(WIDTH - filled))
}

fn run_build(args: &BuildArgs) -> anyhow::Result<()> {
    let path = args.db.clone().unwrap_or_else(default_database_path);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut db = GainsDb::open(&path).with_context(|| format!("opening {}", path.display()))?;
    let catalog = crate::parcel::load_catalog(args.catalog.as_deref())?;
    let mut cfg = BuildConfig::default_with(catalog);
    cfg.rule = args.rule.rule();
    if let Some(t) = args.threads {
        cfg.threads = t.max(1);
    }
    let grid = grid::default_grid();
    let started = std::time::Instant::now();
    // An interrupt (Ctrl-C) kills the process; every finished row is already committed, so the
    // next run resumes. No flag is raised from here.
    let stop = AtomicBool::new(false);
    eprintln!(
        "building {} over {} parcels with {} threads",
        path.display(),
        grid.len(),
        cfg.threads
    );
    let mut stderr = std::io::stderr();
    let summary = build(&mut db, &grid, &cfg, &stop, |p| {
        let what = match &p.entry {
            Entry::Tuned(r) if r.validation.stable => "tuned".to_string(),
            Entry::Tuned(_) => "tuned, NOT stable".to_string(),
            Entry::Unplannable { .. } => "not plannable".to_string(),
            Entry::Untunable { reason, .. } => format!("failed: {reason}"),
        };
        let k = p.entry.key();
        let elapsed = started.elapsed().as_secs_f64();
        let eta = elapsed / p.done as f64 * (p.todo - p.done) as f64;
        let _ = write!(
            stderr,
            "\r{} {}/{} ({} resumed) {:>4}x{:>4}x{:>4} mm {:>5} g {:<20} eta {:>4.0} s",
            bar(p.done, p.todo),
            p.done,
            p.todo,
            p.skipped,
            k.length_mm,
            k.width_mm,
            k.height_mm,
            k.mass_g,
            what,
            eta
        );
        let _ = stderr.flush();
    })
    .context("building the database")?;
    eprintln!();
    println!(
        "{} rows written ({} tuned, {} not plannable or failed), {} already present, in {:.1} s",
        summary.written,
        summary.tuned,
        summary.failed,
        summary.skipped,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn run_lookup(args: &LookupArgs) -> anyhow::Result<()> {
    let path = args.db.clone().unwrap_or_else(default_database_path);
    let db =
        GainsDb::open_read_only(&path).with_context(|| format!("opening {}", path.display()))?;
    let rows = db.tuned().context("reading the database")?;
    let ip = Interpolator::new(&rows).context("building the interpolator")?;
    let drone = args.parcel.drone()?;
    let m = Morphology::of(&drone);
    let l = ip.lookup(&m).context("interpolating")?;
    let outside = match l.coverage {
        Coverage::Inside => None,
        Coverage::OutsideHull {
            feature,
            value,
            min,
            max,
        } => Some(format!(
            "outside the database's hull: {feature} {value:.4} is outside {min:.4}..{max:.4}"
        )),
    };
    let (median, max) = ip.leave_one_out_error();
    if args.json {
        let axis = |a: &parcelgcs_airframe::gains::AxisGains| serde_json::json!({"ku": a.ku, "tu_s": a.tu_s, "p": a.p, "i": a.i, "d": a.d, "k": 1.0});
        println!(
            "{}",
            serde_json::json!({
                "morphology": {"mass_kg": m.mass_kg, "ixx_kg_m2": m.ixx_kg_m2,
                    "iyy_kg_m2": m.iyy_kg_m2, "modules": m.modules},
                "roll": axis(&l.roll),
                "pitch": axis(&l.pitch),
                "confidence": l.confidence,
                "inside_hull": outside.is_none(),
                "outside": outside,
                "nearest_distance": l.nearest_distance,
                "bandwidth": ip.bandwidth(),
                "leave_one_out_p_error": {"median": median, "max": max},
            })
        );
    } else {
        println!(
            "drone: {} modules, {:.3} kg, Ixx {:.4} Iyy {:.4} kg·m²",
            m.modules, m.mass_kg, m.ixx_kg_m2, m.iyy_kg_m2
        );
        for (name, a) in [("roll", &l.roll), ("pitch", &l.pitch)] {
            println!(
                "{name:<6} P {:.4} I {:.3} D {:.5} (Ku {:.4}, Tu {:.4} s)",
                a.p, a.i, a.d, a.ku, a.tu_s
            );
        }
        println!(
            "confidence {:.2} ({} rows, bandwidth {}, held-out P error median {:.1} % max {:.1} %)",
            l.confidence,
            ip.rows(),
            ip.bandwidth(),
            median * 100.0,
            max * 100.0
        );
    }
    if let Some(msg) = outside {
        eprintln!("{msg}");
        if args.tune_if_outside {
            eprintln!("tuning this parcel now");
            return crate::tune::run(&TuneArgs {
                parcel: args.parcel.clone(),
                rule: RuleArg::Classic,
                no_validate: false,
                params_out: None,
                json: args.json,
            });
        }
        eprintln!(
            "the interpolated gains are an extrapolation; tune this parcel with `parcelgcs tune` \
             (same parcel options) or rerun with --tune-if-outside"
        );
    }
    Ok(())
}
