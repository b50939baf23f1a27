//! `parcelgcs plan`: the parcel's measurements in, the morphology and every file the vehicle needs
//! out (paper §III.B). Only maps arguments: the planning and the files are
//! `parcelgcs_airframe`'s.

use std::path::PathBuf;

use parcelgcs_airframe::generator::{DEFAULT_EFFORT_THRESHOLD, DEFAULT_ROTOR_LIMIT};
use parcelgcs_airframe::{PlanSettings, RatioMode, export};

use crate::parcel::ParcelArgs;

/// Which ratio the module split is matched to (paper §III.B step 3).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RatioArg {
    /// r_size = width / (width + length): modules spread by edge length.
    Size,
    /// r_inertia = Ixx / (Ixx + Iyy) of the whole drone (the paper's experiments).
    Inertia,
}

/// Plan a parcel drone: how many propulsion modules, where, which way they spin, and the files.
#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    #[command(flatten)]
    pub parcel: ParcelArgs,
    /// Score weight w_e of the hover effort (a fraction); negative makes effort a cost.
    #[arg(long, default_value_t = -1.0, allow_negative_numbers = true)]
    pub weight_effort: f64,
    /// Score weight w_s of the free edge space, per metre.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub weight_space: f64,
    /// Ratio the module split is matched to.
    #[arg(long, value_enum, default_value_t = RatioArg::Inertia)]
    pub ratio: RatioArg,
    /// Hover-effort threshold e_Hth, percent.
    #[arg(long, default_value_t = DEFAULT_EFFORT_THRESHOLD * 100.0)]
    pub effort_threshold_pct: f64,
    /// Most rotors the autopilot's control allocation takes (PX4: 8, 12 in newer builds).
    #[arg(long, default_value_t = DEFAULT_ROTOR_LIMIT)]
    pub rotor_limit: usize,
    /// Directory to write the files into (created if missing); without it only the summary is
    /// printed.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Plans, writes the files and prints the summary.
pub fn run(args: &PlanArgs) -> anyhow::Result<()> {
    let catalog = args.parcel.catalog()?;
    let parcel = args.parcel.parcel()?;
    let settings = PlanSettings {
        weight_effort: args.weight_effort,
        weight_space_per_m: args.weight_space,
        ratio: match args.ratio {
            RatioArg::Size => RatioMode::Size,
            RatioArg::Inertia => RatioMode::Inertia,
        },
        effort_threshold: args.effort_threshold_pct / 100.0,
        rotor_limit: args.rotor_limit,
    };
    let plan = parcelgcs_airframe::plan(&parcel, &catalog, &settings)?;
    print!("{}", export::text::summary(&plan));
    if let Some(dir) = &args.out {
        let written = export::write_all(&plan, dir)?;
        println!("wrote {} files to {}:", written.len(), dir.display());
        for path in written {
            println!("  {}", path.display());
        }
    }
    Ok(())
}
