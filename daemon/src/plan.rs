//! `parcelgcs plan`: the parcel's measurements in, the morphology and every file the vehicle needs
//! out (paper §III.B). Only maps arguments: the planning and the files are
//! `parcelgcs_airframe`'s.

use std::path::PathBuf;

use anyhow::{Context, bail};
use parcelgcs_airframe::generator::{DEFAULT_EFFORT_THRESHOLD, DEFAULT_ROTOR_LIMIT};
use parcelgcs_airframe::{Catalog, Density, Parcel, PlanSettings, Platform, RatioMode, export};

/// Which ratio the module split is matched to (paper §III.B step 3).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RatioArg {
    /// r_size = width / (width + length): modules spread by edge length.
    Size,
    /// r_inertia = Ixx / (Ixx + Iyy) of the whole drone (the paper's experiments).
    Inertia,
}

/// A parcel of the paper's Table 1.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
#[value(rename_all = "UPPER")]
pub enum PlatformArg {
    A,
    B,
    C,
    D,
}

/// Plan a parcel drone: how many propulsion modules, where, which way they spin, and the files.
#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    /// Table 1's parcel (A, B: 0.50 x 0.50 x 0.08 m; C, D: 1.00 x 0.25 x 0.08 m; A, C 420 g,
    /// B, D 760 g); the size and mass options override its figures.
    #[arg(long, value_enum, ignore_case = true)]
    pub platform: Option<PlatformArg>,
    /// Parcel length, metres (the planner flies along the longer side).
    #[arg(long)]
    pub length_m: Option<f64>,
    /// Parcel width, metres.
    #[arg(long)]
    pub width_m: Option<f64>,
    /// Parcel height, metres.
    #[arg(long)]
    pub height_m: Option<f64>,
    /// Parcel mass, kilograms.
    #[arg(long)]
    pub mass_kg: Option<f64>,
    /// Parcel material from the catalog's density table (e.g. corrugated_cardboard); without
    /// it the parcel is a uniform solid.
    #[arg(long)]
    pub material: Option<String>,
    /// Centre-of-gravity offset from the parcel's geometric centre, metres, as X,Y,Z (x along
    /// the length, y along the width, z down).
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        value_name = "X,Y,Z"
    )]
    pub cog_offset_m: Vec<f64>,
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
    /// Module catalog (TOML); the built-in default catalog without it.
    #[arg(long)]
    pub catalog: Option<PathBuf>,
    /// Directory to write the files into (created if missing); without it only the summary is
    /// printed.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn parcel_from(args: &PlanArgs) -> anyhow::Result<Parcel> {
    let table = args.platform.map(|p| {
        match p {
            PlatformArg::A => Platform::A,
            PlatformArg::B => Platform::B,
            PlatformArg::C => Platform::C,
            PlatformArg::D => Platform::D,
        }
        .dimensions()
    });
    let pick = |given: Option<f64>, from_table: Option<f64>, flag: &str| {
        given
            .or(from_table)
            .with_context(|| format!("--{flag} is required without --platform"))
    };
    let mut parcel = Parcel::uniform(
        pick(args.length_m, table.map(|t| t.0), "length-m")?,
        pick(args.width_m, table.map(|t| t.1), "width-m")?,
        pick(args.height_m, table.map(|t| t.2), "height-m")?,
        pick(args.mass_kg, table.map(|t| t.3), "mass-kg")?,
    );
    if let Some(material) = &args.material {
        parcel.density = Density::Material(material.clone());
    }
    match args.cog_offset_m.as_slice() {
        [] => {}
        [x, y, z] => parcel = parcel.with_cog_offset_m(*x, *y, *z),
        other => bail!(
            "--cog-offset-m takes three values X,Y,Z, got {}",
            other.len()
        ),
    }
    Ok(parcel)
}

/// Plans, writes the files and prints the summary.
pub fn run(args: &PlanArgs) -> anyhow::Result<()> {
    let catalog = match &args.catalog {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading catalog {}", path.display()))?;
            Catalog::from_toml_str(&text).with_context(|| format!("catalog {}", path.display()))?
        }
        None => Catalog::default_catalog().context("built-in catalog")?,
    };
    let parcel = parcel_from(args)?;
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
