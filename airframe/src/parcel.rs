//! The parcel as the user measured it, checked, turned into the body frame the planner flies it
//! in, and given an inertia.
//!
//! Frame choice (paper §III.B step 5: "a forward flight direction that exposes the smallest
//! parcel surface"): the frontal surface flying along the length is width x height, along the
//! width it is length x height, so the body x axis runs along the longer horizontal side. A parcel
//! entered with width > length is turned 90° about the vertical (right-handed: the entered y axis
//! becomes body x, the entered x axis becomes body -y) and the plan says so.
//!
//! Inertia: the paper assumes a diagonal inertia tensor and a known material (§III.B). With
//! [`Density::Uniform`] the parcel is a uniform solid box. With [`Density::Material`] the
//! material's density from the catalog decides: a parcel lighter than a solid block of it is a
//! hollow box whose walls of that material weigh the parcel's mass (a cardboard box); one that is
//! as heavy or heavier is taken as a uniform solid (a foam block, or a box with evenly packed
//! contents). Known limit: with a centre-of-gravity offset the box inertia is still taken about
//! the centre of gravity, as if the offset did not change the distribution's spread.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::catalog::Catalog;

/// Largest parcel side the planner accepts, metres: beyond this the "parcel" is a vehicle and
/// the rigid-body, belt-mounted model is no longer a sensible approximation.
pub const MAX_SIDE_M: f64 = 5.0;
/// Smallest side, metres: below a centimetre nothing can be belted to it.
pub const MIN_SIDE_M: f64 = 0.01;
/// Largest parcel mass, kg: far beyond any catalog of small propulsion modules.
pub const MAX_MASS_KG: f64 = 200.0;
/// Densest parcel accepted, kg/m^3: osmium, the densest element, is 22 590 kg/m^3; anything
/// denser is a typing error.
pub const MAX_DENSITY_KG_M3: f64 = 22_600.0;

/// How the parcel's mass is distributed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Density {
    /// A uniform solid box.
    Uniform,
    /// A named material from the catalog's density table.
    Material(String),
}

/// The parcel as entered: sides, mass, material, centre-of-gravity offset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parcel {
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    pub mass_kg: f64,
    pub density: Density,
    /// Centre of gravity w.r.t. the parcel's geometric centre, in the entered axes (x along the
    /// length, y along the width, z down), metres. Zero for a homogeneous parcel.
    pub cog_offset_m: Vector3<f64>,
}

/// Why a parcel was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParcelError {
    #[error("parcel field `{field}` is {value}, expected {expected}")]
    BadField {
        field: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("parcel material `{name}` is not in the catalog's density table (known: {known})")]
    UnknownMaterial { name: String, known: String },
    #[error(
        "parcel implies a density of {density_kg_m3:.0} kg/m^3, more than any solid ({max:.0})"
    )]
    TooDense { density_kg_m3: f64, max: f64 },
    #[error(
        "parcel centre of gravity offset {offset_m} m along {axis} lies outside the parcel (half side {half_m} m)"
    )]
    CogOutside {
        axis: &'static str,
        offset_m: f64,
        half_m: f64,
    },
}

/// The parcel in the body frame: length along x (forward), width along y, height along z.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyParcel {
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    pub mass_kg: f64,
    /// Centre of gravity w.r.t. the geometric centre, body axes, metres.
    pub cog_offset_m: Vector3<f64>,
    /// Whether the entered parcel was turned 90° to put its longer side along x.
    pub turned: bool,
    /// Inertia about the parcel's own centre of gravity, body axes, kg·m² (diagonal).
    pub inertia_kg_m2: Matrix3<f64>,
    /// Wall thickness when the parcel is modelled as a hollow box of its material, metres.
    pub wall_thickness_m: Option<f64>,
}

fn check_range(
    field: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<(), ParcelError> {
    if value.is_finite() && value > lo && value <= hi {
        Ok(())
    } else {
        Err(ParcelError::BadField {
            field,
            value,
            expected,
        })
    }
}

/// Diagonal of a uniform solid box's inertia per unit density (volume-weighted), about its centre.
fn box_inertia_per_density(l: f64, w: f64, h: f64) -> Vector3<f64> {
    let v = l * w * h;
    Vector3::new(
        v * (w * w + h * h) / 12.0,
        v * (l * l + h * h) / 12.0,
        v * (l * l + w * w) / 12.0,
    )
}

impl Parcel {
    /// A homogeneous parcel (uniform density, centred centre of gravity).
    pub fn uniform(length_m: f64, width_m: f64, height_m: f64, mass_kg: f64) -> Self {
        Parcel {
            length_m,
            width_m,
            height_m,
            mass_kg,
            density: Density::Uniform,
            cog_offset_m: Vector3::zeros(),
        }
    }

    /// The same parcel with its centre of gravity offset from the geometric centre (entered axes,
    /// metres).
    pub fn with_cog_offset_m(mut self, x: f64, y: f64, z: f64) -> Self {
        self.cog_offset_m = Vector3::new(x, y, z);
        self
    }

    /// Checks the parcel and puts it in the body frame with its inertia.
    pub fn to_body(&self, catalog: &Catalog) -> Result<BodyParcel, ParcelError> {
        const SIDE: &str = "a side in (0.01, 5] m";
        check_range("length_m", self.length_m, MIN_SIDE_M, MAX_SIDE_M, SIDE)?;
        check_range("width_m", self.width_m, MIN_SIDE_M, MAX_SIDE_M, SIDE)?;
        check_range("height_m", self.height_m, MIN_SIDE_M, MAX_SIDE_M, SIDE)?;
        check_range(
            "mass_kg",
            self.mass_kg,
            0.0,
            MAX_MASS_KG,
            "a mass in (0, 200] kg",
        )?;
        let volume = self.length_m * self.width_m * self.height_m;
        let density_kg_m3 = self.mass_kg / volume;
        if density_kg_m3 > MAX_DENSITY_KG_M3 {
            return Err(ParcelError::TooDense {
                density_kg_m3,
                max: MAX_DENSITY_KG_M3,
            });
        }
        let halves = [
            ("x", self.cog_offset_m.x, self.length_m / 2.0),
            ("y", self.cog_offset_m.y, self.width_m / 2.0),
            ("z", self.cog_offset_m.z, self.height_m / 2.0),
        ];
        for (axis, offset_m, half_m) in halves {
            if !offset_m.is_finite() || offset_m.abs() >= half_m {
                return Err(ParcelError::CogOutside {
                    axis,
                    offset_m,
                    half_m,
                });
            }
        }

        let turned = self.width_m > self.length_m;
        let (l, w, h) = if turned {
            (self.width_m, self.length_m, self.height_m)
        } else {
            (self.length_m, self.width_m, self.height_m)
        };
        let c = self.cog_offset_m;
        let cog_offset_m = if turned {
            Vector3::new(c.y, -c.x, c.z)
        } else {
            c
        };

        let (diag, wall_thickness_m) = match &self.density {
            Density::Uniform => (box_inertia_per_density(l, w, h) * density_kg_m3, None),
            Density::Material(name) => {
                let rho =
                    catalog
                        .density_kg_m3(name)
                        .ok_or_else(|| ParcelError::UnknownMaterial {
                            name: name.clone(),
                            known: catalog
                                .materials
                                .keys()
                                .cloned()
                                .collect::<Vec<_>>()
                                .join(", "),
                        })?;
                if self.mass_kg >= rho * volume {
                    (box_inertia_per_density(l, w, h) * density_kg_m3, None)
                } else {
                    let t = hollow_wall_thickness(l, w, h, rho, self.mass_kg);
                    let (li, wi, hi) = (l - 2.0 * t, w - 2.0 * t, h - 2.0 * t);
                    let d = (box_inertia_per_density(l, w, h)
                        - box_inertia_per_density(li, wi, hi))
                        * rho;
                    (d, Some(t))
                }
            }
        };
        Ok(BodyParcel {
            length_m: l,
            width_m: w,
            height_m: h,
            mass_kg: self.mass_kg,
            cog_offset_m,
            turned,
            inertia_kg_m2: Matrix3::from_diagonal(&diag),
            wall_thickness_m,
        })
    }
}

/// Wall thickness t of a hollow box of density `rho` with outer sides l, w, h weighing `mass`:
/// the shell's mass grows monotonically from 0 at t = 0 to the solid block's at t = min/2, so a
/// bisection to 1e-12 of the smallest side finds it (60 halvings, fixed cost).
fn hollow_wall_thickness(l: f64, w: f64, h: f64, rho: f64, mass: f64) -> f64 {
    let shell = |t: f64| rho * (l * w * h - (l - 2.0 * t) * (w - 2.0 * t) * (h - 2.0 * t));
    let (mut lo, mut hi) = (0.0, l.min(w).min(h) / 2.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if shell(mid) < mass {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn catalog() -> Catalog {
        Catalog::default_catalog().unwrap()
    }

    #[test]
    fn a_uniform_box_has_the_textbook_inertia() {
        let b = Parcel::uniform(1.0, 0.25, 0.08, 0.42)
            .to_body(&catalog())
            .unwrap();
        // m/12 (w^2 + h^2) = 0.035 * (0.0625 + 0.0064) = 0.0024115
        assert!((b.inertia_kg_m2[(0, 0)] - 0.035 * 0.0689).abs() < 1e-12);
        assert!((b.inertia_kg_m2[(1, 1)] - 0.035 * 1.0064).abs() < 1e-12);
        assert!((b.inertia_kg_m2[(2, 2)] - 0.035 * 1.0625).abs() < 1e-12);
        assert!(!b.turned);
    }

    #[test]
    fn a_parcel_wider_than_long_is_turned_so_x_runs_along_the_longer_side() {
        let mut p = Parcel::uniform(0.25, 1.0, 0.08, 0.42);
        p.cog_offset_m = Vector3::new(0.01, 0.1, 0.0);
        let b = p.to_body(&catalog()).unwrap();
        assert!(b.turned);
        assert_eq!((b.length_m, b.width_m), (1.0, 0.25));
        // Entered y becomes body x, entered x becomes body -y.
        assert_eq!(b.cog_offset_m, Vector3::new(0.1, -0.01, 0.0));
    }

    #[test]
    fn a_light_cardboard_parcel_is_a_hollow_box_with_more_inertia_than_a_solid_one() {
        let mut p = Parcel::uniform(0.5, 0.4, 0.3, 1.0);
        let solid = p.to_body(&catalog()).unwrap();
        p.density = Density::Material("corrugated_cardboard".into());
        let hollow = p.to_body(&catalog()).unwrap();
        let t = hollow.wall_thickness_m.unwrap();
        // Shell mass at that thickness is the parcel's mass.
        let inner = (0.5 - 2.0 * t) * (0.4 - 2.0 * t) * (0.3 - 2.0 * t);
        assert!((150.0 * (0.06 - inner) - 1.0).abs() < 1e-9);
        for i in 0..3 {
            assert!(hollow.inertia_kg_m2[(i, i)] > solid.inertia_kg_m2[(i, i)]);
        }
    }

    #[test]
    fn non_positive_and_absurd_fields_are_refused_with_the_field_named() {
        let c = catalog();
        let cases = [
            (Parcel::uniform(0.0, 0.5, 0.1, 1.0), "length_m"),
            (Parcel::uniform(0.5, -1.0, 0.1, 1.0), "width_m"),
            (Parcel::uniform(0.5, 0.5, f64::NAN, 1.0), "height_m"),
            (Parcel::uniform(0.5, 0.5, 0.1, 0.0), "mass_kg"),
            (Parcel::uniform(50.0, 0.5, 0.1, 1.0), "length_m"),
        ];
        for (p, field) in cases {
            let err = p.to_body(&c).unwrap_err();
            assert!(err.to_string().contains(field), "{err} should name {field}");
        }
        let err = Parcel::uniform(0.1, 0.1, 0.1, 100.0)
            .to_body(&c)
            .unwrap_err();
        assert!(matches!(err, ParcelError::TooDense { .. }), "{err}");
    }

    #[test]
    fn an_unknown_material_and_an_outside_cog_are_refused() {
        let c = catalog();
        let mut p = Parcel::uniform(0.5, 0.5, 0.1, 1.0);
        p.density = Density::Material("unobtainium".into());
        assert!(matches!(
            p.to_body(&c),
            Err(ParcelError::UnknownMaterial { .. })
        ));
        let mut p = Parcel::uniform(0.5, 0.5, 0.1, 1.0);
        p.cog_offset_m.x = 0.3;
        assert!(matches!(
            p.to_body(&c),
            Err(ParcelError::CogOutside { axis: "x", .. })
        ));
    }
}
