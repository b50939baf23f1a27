//! The module catalog: what the planner knows about the central module, the propulsion module
//! and the parcel materials. The figures live in a TOML data file (`catalog/default.toml`, built
//! into the crate as the default), never in code, so a user with different modules writes a new
//! file instead of a patch.
//!
//! Known limits: one propulsion-module type per catalog (the paper's kit has one); the module's
//! own inertia about its centre of mass is neglected (it is a point mass at `com_*`), which is a
//! few per cent of the whole drone's roll inertia for the default parts.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The default catalog's text, `airframe/catalog/default.toml`.
pub const DEFAULT_CATALOG_TOML: &str = include_str!("../catalog/default.toml");

/// Why a catalog was refused.
#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    #[error("catalog is not valid toml: {0}")]
    Toml(#[from] toml::de::Error),
    #[error("catalog field `{field}` is {value}, expected {expected}")]
    BadField {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("catalog material `{name}` has density {value} kg/m^3, expected a finite value > 0")]
    BadMaterial { name: String, value: f64 },
    #[error(
        "catalog field `propulsion.hub_offset_m` is {hub_offset_m} m, less than the propeller radius {radius_m} m: the disc would overhang the parcel"
    )]
    PropOverhangs { hub_offset_m: f64, radius_m: f64 },
    #[error(
        "catalog field `propulsion.edge_length_m` is {edge_length_m} m, less than the propeller diameter {diameter_m} m: neighbouring discs would overlap"
    )]
    EdgeShorterThanProp { edge_length_m: f64, diameter_m: f64 },
}

/// The central computation module (autopilot, companion computer, radios).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CentralModule {
    pub name: String,
    pub mass_kg: f64,
    /// Footprint along body x and y, and height above the parcel's top face, metres.
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    /// Belts the central module needs for itself.
    pub belts: u32,
}

/// One propulsion module: motor, propeller, ESC, power board, battery, mount.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropulsionModule {
    pub name: String,
    pub mass_kg: f64,
    /// Thrust at full command, newtons (PX4's `CA_ROTORn_CT`: thrust = CT * u^2).
    pub max_thrust_n: f64,
    pub prop_diameter_m: f64,
    /// Length of parcel edge one mounted module occupies.
    pub edge_length_m: f64,
    /// Thrust per squared rotor speed, N/(rad/s)^2 (Gazebo's `motorConstant`).
    pub ct_n_per_rad2_s2: f64,
    /// Yaw moment per unit thrust, metres (PX4's `CA_ROTORn_KM` magnitude).
    pub km_m: f64,
    pub time_constant_up_s: f64,
    pub time_constant_down_s: f64,
    pub battery_capacity_mah: f64,
    pub battery_cells: u32,
    /// Rotor axis distance outside the parcel's side face, metres.
    pub hub_offset_m: f64,
    /// Propeller plane height above the parcel's top face, metres.
    pub hub_height_m: f64,
    /// The module's centre of mass: outside the side face, and above the top face, metres.
    pub com_offset_m: f64,
    pub com_height_m: f64,
    pub rotor_mass_kg: f64,
    pub rotor_izz_kg_m2: f64,
}

impl PropulsionModule {
    /// Loaded top rotor speed implied by the maximum thrust and the thrust coefficient, rad/s.
    pub fn max_rot_velocity_rad_s(&self) -> f64 {
        (self.max_thrust_n / self.ct_n_per_rad2_s2).sqrt()
    }
}

/// The whole catalog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Catalog {
    pub central: CentralModule,
    pub propulsion: PropulsionModule,
    /// Material name to density, kg/m^3.
    pub materials: BTreeMap<String, f64>,
}

fn positive(field: &'static str, value: f64) -> Result<(), CatalogError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(CatalogError::BadField {
            field,
            value,
            expected: "a finite value > 0",
        })
    }
}

fn finite(field: &'static str, value: f64) -> Result<(), CatalogError> {
    if value.is_finite() && value.abs() < 1.0 {
        Ok(())
    } else {
        Err(CatalogError::BadField {
            field,
            value,
            expected: "a finite value within 1 m",
        })
    }
}

impl Catalog {
    /// The built-in catalog (`catalog/default.toml`).
    pub fn default_catalog() -> Result<Self, CatalogError> {
        Self::from_toml_str(DEFAULT_CATALOG_TOML)
    }

    /// Parses and validates a catalog file's text.
    pub fn from_toml_str(text: &str) -> Result<Self, CatalogError> {
        let catalog: Catalog = toml::from_str(text)?;
        catalog.validate()?;
        Ok(catalog)
    }

    /// Checks every figure the planner divides by or places with, naming the bad field.
    pub fn validate(&self) -> Result<(), CatalogError> {
        let c = &self.central;
        positive("central.mass_kg", c.mass_kg)?;
        positive("central.length_m", c.length_m)?;
        positive("central.width_m", c.width_m)?;
        positive("central.height_m", c.height_m)?;
        let p = &self.propulsion;
        positive("propulsion.mass_kg", p.mass_kg)?;
        positive("propulsion.max_thrust_n", p.max_thrust_n)?;
        positive("propulsion.prop_diameter_m", p.prop_diameter_m)?;
        positive("propulsion.edge_length_m", p.edge_length_m)?;
        positive("propulsion.ct_n_per_rad2_s2", p.ct_n_per_rad2_s2)?;
        positive("propulsion.km_m", p.km_m)?;
        positive("propulsion.time_constant_up_s", p.time_constant_up_s)?;
        positive("propulsion.time_constant_down_s", p.time_constant_down_s)?;
        positive("propulsion.battery_capacity_mah", p.battery_capacity_mah)?;
        positive("propulsion.battery_cells", f64::from(p.battery_cells))?;
        positive("propulsion.hub_offset_m", p.hub_offset_m)?;
        finite("propulsion.hub_height_m", p.hub_height_m)?;
        finite("propulsion.com_offset_m", p.com_offset_m)?;
        finite("propulsion.com_height_m", p.com_height_m)?;
        positive("propulsion.rotor_mass_kg", p.rotor_mass_kg)?;
        positive("propulsion.rotor_izz_kg_m2", p.rotor_izz_kg_m2)?;
        if p.rotor_mass_kg >= p.mass_kg {
            return Err(CatalogError::BadField {
                field: "propulsion.rotor_mass_kg",
                value: p.rotor_mass_kg,
                expected: "less than propulsion.mass_kg",
            });
        }
        let radius_m = p.prop_diameter_m / 2.0;
        if p.hub_offset_m < radius_m {
            return Err(CatalogError::PropOverhangs {
                hub_offset_m: p.hub_offset_m,
                radius_m,
            });
        }
        if p.edge_length_m < p.prop_diameter_m {
            return Err(CatalogError::EdgeShorterThanProp {
                edge_length_m: p.edge_length_m,
                diameter_m: p.prop_diameter_m,
            });
        }
        for (name, &value) in &self.materials {
            if !(value.is_finite() && value > 0.0) {
                return Err(CatalogError::BadMaterial {
                    name: name.clone(),
                    value,
                });
            }
        }
        Ok(())
    }

    /// A material's density, kg/m^3, by name (case-insensitive).
    pub fn density_kg_m3(&self, material: &str) -> Option<f64> {
        self.materials
            .iter()
            .find(|(name, _)| name.eq_ignore_ascii_case(material))
            .map(|(_, &d)| d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_catalog_parses_and_validates() {
        let c = Catalog::default_catalog().unwrap();
        assert!(c.propulsion.max_thrust_n > 8.0 && c.propulsion.max_thrust_n < 8.5);
        assert_eq!(c.density_kg_m3("Styrofoam"), Some(20.0));
        // 8.34 N at 5.89e-6 N/(rad/s)^2 is the 1190 rad/s the catalog derives it from.
        assert!((c.propulsion.max_rot_velocity_rad_s() - 1190.0).abs() < 1.0);
    }

    #[test]
    fn a_negative_module_mass_is_refused_with_the_field_named() {
        let text = DEFAULT_CATALOG_TOML.replace("mass_kg = 0.27", "mass_kg = -0.27");
        let err = Catalog::from_toml_str(&text).unwrap_err();
        assert!(err.to_string().contains("propulsion.mass_kg"), "{err}");
    }

    #[test]
    fn an_unknown_field_is_refused() {
        let text = format!("{DEFAULT_CATALOG_TOML}\n[extra]\nx = 1\n");
        assert!(matches!(
            Catalog::from_toml_str(&text),
            Err(CatalogError::Toml(_))
        ));
    }

    #[test]
    fn a_hub_inside_the_propeller_radius_is_refused() {
        let text = DEFAULT_CATALOG_TOML.replace("hub_offset_m = 0.13", "hub_offset_m = 0.05");
        assert!(matches!(
            Catalog::from_toml_str(&text),
            Err(CatalogError::PropOverhangs { .. })
        ));
    }
}
