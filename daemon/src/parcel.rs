//! The parcel arguments that `plan`, `tune`, `db lookup` and `configure` share: a Table 1
//! platform and/or the parcel's measurements, material, centre-of-gravity offset and module
//! catalog. They resolve through the configurator's plain-data `ParcelSpec`, so the CLI and a
//! request to the running daemon read a parcel the same way.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use parcelgcs_actors::configurator::spec::{self, ParcelSpec};
use parcelgcs_airframe::{AssembledDrone, Catalog, Parcel, PlanSettings, Platform, plan};

/// A parcel of the paper's Table 1.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
#[value(rename_all = "UPPER")]
pub enum TablePlatform {
    A,
    B,
    C,
    D,
}

impl TablePlatform {
    pub fn platform(self) -> Platform {
        match self {
            TablePlatform::A => Platform::A,
            TablePlatform::B => Platform::B,
            TablePlatform::C => Platform::C,
            TablePlatform::D => Platform::D,
        }
    }
}

/// The parcel: a Table 1 platform and/or its measurements.
#[derive(clap::Args, Debug, Clone)]
pub struct ParcelArgs {
    /// Table 1's parcel (A, B: 0.50 x 0.50 x 0.08 m; C, D: 1.00 x 0.25 x 0.08 m; A, C 420 g,
    /// B, D 760 g); the size and mass options override its figures.
    #[arg(long, value_enum, ignore_case = true)]
    pub platform: Option<TablePlatform>,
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
    /// Module catalog (TOML); the built-in default catalog without it.
    #[arg(long)]
    pub catalog: Option<PathBuf>,
}

/// The module catalog at `path`, or the built-in one.
pub fn load_catalog(path: Option<&Path>) -> anyhow::Result<Catalog> {
    Ok(spec::load_catalog(path)?)
}

impl ParcelArgs {
    /// The arguments as the configurator's plain-data spec, which resolves them (one rule for
    /// the CLI and for requests to the running daemon).
    pub fn spec(&self) -> anyhow::Result<ParcelSpec> {
        let cog_offset_m = match self.cog_offset_m.as_slice() {
            [] => None,
            [x, y, z] => Some([*x, *y, *z]),
            other => bail!(
                "--cog-offset-m takes three values X,Y,Z, got {}",
                other.len()
            ),
        };
        Ok(ParcelSpec {
            platform: self.platform.map(|p| p.platform().name().to_string()),
            length_m: self.length_m,
            width_m: self.width_m,
            height_m: self.height_m,
            mass_kg: self.mass_kg,
            material: self.material.clone(),
            cog_offset_m,
            catalog: self.catalog.clone(),
        })
    }

    pub fn catalog(&self) -> anyhow::Result<Catalog> {
        load_catalog(self.catalog.as_deref())
    }

    pub fn parcel(&self) -> anyhow::Result<Parcel> {
        Ok(self.spec()?.parcel()?)
    }

    /// The drone the planner proposes with its default settings.
    pub fn drone(&self) -> anyhow::Result<AssembledDrone> {
        let parcel = self.parcel()?;
        let catalog = self.catalog()?;
        Ok(plan(&parcel, &catalog, &PlanSettings::default())
            .context("planning the drone")?
            .drone())
    }
}
