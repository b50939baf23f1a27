//! What an operator says about a parcel, as plain data: a Table 1 platform and/or the parcel's
//! measurements, material, centre-of-gravity offset and module catalog. The CLI's parcel options
//! (`parcelgcs plan`, `tune`, `db lookup`, `configure`) build one of these, and so does a JSON
//! request to the running daemon, so both resolve a parcel the same way.
//!
//! Known limit: a catalog path is read by the process that resolves the spec (the daemon, for
//! `parcelgcs configure`), so the CLI sends it absolute.

use std::path::{Path, PathBuf};

use parcelgcs_airframe::{Catalog, CatalogError, Density, Parcel, Platform};
use serde::{Deserialize, Serialize};

/// Why a parcel spec does not give a parcel.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    #[error("{field} is required without a platform")]
    Missing { field: &'static str },
    #[error("platform {name:?} is not one of Table 1's A, B, C, D")]
    BadPlatform { name: String },
    #[error("cannot read catalog {path}: {source}")]
    CatalogIo {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("catalog {path}: {source}")]
    Catalog { path: PathBuf, source: CatalogError },
    #[error("the built-in catalog: {0}")]
    DefaultCatalog(CatalogError),
}

/// A parcel as the operator describes it. Measurements override the platform's figures.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParcelSpec {
    /// Table 1's parcel by letter (A, B: 0.50 x 0.50 x 0.08 m; C, D: 1.00 x 0.25 x 0.08 m;
    /// A, C 420 g, B, D 760 g).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub platform: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub length_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub width_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// A material of the catalog's density table; a uniform solid without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub material: Option<String>,
    /// Centre of gravity from the geometric centre, metres (x along the length, y along the
    /// width, z down).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cog_offset_m: Option<[f64; 3]>,
    /// Module catalog (TOML); the built-in one without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub catalog: Option<PathBuf>,
}

/// The module catalog at `path`, or the built-in one.
pub fn load_catalog(path: Option<&Path>) -> Result<Catalog, SpecError> {
    match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| SpecError::CatalogIo {
                path: p.to_path_buf(),
                source,
            })?;
            Catalog::from_toml_str(&text).map_err(|source| SpecError::Catalog {
                path: p.to_path_buf(),
                source,
            })
        }
        None => Catalog::default_catalog().map_err(SpecError::DefaultCatalog),
    }
}

impl ParcelSpec {
    /// Table 1's platform `p`, nothing overridden.
    pub fn platform(p: Platform) -> Self {
        Self {
            platform: Some(p.name().to_string()),
            ..Self::default()
        }
    }

    /// The platform, parsed.
    pub fn table_platform(&self) -> Result<Option<Platform>, SpecError> {
        self.platform
            .as_deref()
            .map(|name| {
                Platform::from_name(name).ok_or_else(|| SpecError::BadPlatform {
                    name: name.to_string(),
                })
            })
            .transpose()
    }

    pub fn catalog(&self) -> Result<Catalog, SpecError> {
        load_catalog(self.catalog.as_deref())
    }

    /// The parcel (not yet checked: the planner checks its ranges).
    pub fn parcel(&self) -> Result<Parcel, SpecError> {
        let table = self.table_platform()?.map(Platform::dimensions);
        let pick = |given: Option<f64>, from_table: Option<f64>, field: &'static str| {
            given.or(from_table).ok_or(SpecError::Missing { field })
        };
        let mut parcel = Parcel::uniform(
            pick(self.length_m, table.map(|t| t.0), "length_m")?,
            pick(self.width_m, table.map(|t| t.1), "width_m")?,
            pick(self.height_m, table.map(|t| t.2), "height_m")?,
            pick(self.mass_kg, table.map(|t| t.3), "mass_kg")?,
        );
        if let Some(material) = &self.material {
            parcel.density = Density::Material(material.clone());
        }
        if let Some([x, y, z]) = self.cog_offset_m {
            parcel = parcel.with_cog_offset_m(x, y, z);
        }
        Ok(parcel)
    }

    /// A folder name for this parcel's files: its size in millimetres and mass in grams, plus
    /// the platform letter and material where given (`parcel_500x500x80mm_420g_A`).
    pub fn folder_name(&self) -> Result<String, SpecError> {
        let p = self.parcel()?;
        let mm = |v: f64| (v * 1000.0).round() as i64;
        let mut name = format!(
            "parcel_{}x{}x{}mm_{}g",
            mm(p.length_m),
            mm(p.width_m),
            mm(p.height_m),
            mm(p.mass_kg)
        );
        if let Some(platform) = self.table_platform()? {
            name.push('_');
            name.push_str(platform.name());
        }
        if let Some(m) = &self.material {
            name.push('_');
            name.extend(
                m.chars()
                    .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }),
            );
        }
        if let Some([x, y, z]) = self.cog_offset_m
            && (x, y, z) != (0.0, 0.0, 0.0)
        {
            name.push_str(&format!("_cog{}_{}_{}mm", mm(x), mm(y), mm(z)));
        }
        Ok(name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_platform_fills_in_what_is_not_given_and_measurements_override_it() {
        let spec = ParcelSpec {
            mass_kg: Some(0.9),
            ..ParcelSpec::platform(Platform::C)
        };
        let p = spec.parcel().unwrap();
        assert_eq!((p.length_m, p.width_m, p.height_m), (1.0, 0.25, 0.08));
        assert_eq!(p.mass_kg, 0.9);
        assert_eq!(spec.folder_name().unwrap(), "parcel_1000x250x80mm_900g_C");
    }

    #[test]
    fn a_spec_without_platform_names_the_missing_measurement() {
        let spec = ParcelSpec {
            length_m: Some(0.5),
            width_m: Some(0.4),
            mass_kg: Some(1.0),
            ..ParcelSpec::default()
        };
        let e = spec.parcel().unwrap_err();
        assert_eq!(e.to_string(), "height_m is required without a platform");
        let bad = ParcelSpec {
            platform: Some("E".into()),
            ..ParcelSpec::default()
        };
        assert!(matches!(bad.parcel(), Err(SpecError::BadPlatform { .. })));
    }

    #[test]
    fn a_spec_travels_as_json_with_only_what_was_given() {
        let spec = ParcelSpec {
            cog_offset_m: Some([0.01, 0.0, 0.0]),
            ..ParcelSpec::platform(Platform::A)
        };
        let text = serde_json::to_string(&spec).unwrap();
        assert_eq!(text, r#"{"platform":"A","cog_offset_m":[0.01,0.0,0.0]}"#);
        let back: ParcelSpec = serde_json::from_str(&text).unwrap();
        assert_eq!(back, spec);
        assert!(serde_json::from_str::<ParcelSpec>(r#"{"mass":1}"#).is_err());
    }
}
