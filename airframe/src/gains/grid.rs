//! The grid of parcels the default gains database covers: every combination of the lengths,
//! widths (no wider than long: the planner's body frame puts the longer edge on x), heights and
//! masses below, 216 parcels. The paper's Table 1 parcels (0.50 × 0.50 × 0.08 m and 1.00 × 0.25 ×
//! 0.08 m at 0.42 and 0.76 kg) are grid points by construction. Ranges: from a small shoe box to a
//! 1 m long parcel, 0.2–1.2 kg. The mass range is what the default catalog's modules lift within
//! the planner's 60 % hover-effort threshold: a first build with 2 and 3 kg parcels found none of
//! them plannable, and some 1.2 kg parcels are not either (those rows say so).

use crate::gains::ParcelKey;

/// Lengths, m.
pub const LENGTHS_M: [f64; 4] = [0.3, 0.5, 0.75, 1.0];
/// Widths, m (only those ≤ the length are used).
pub const WIDTHS_M: [f64; 3] = [0.25, 0.5, 0.75];
/// Heights, m.
pub const HEIGHTS_M: [f64; 4] = [0.08, 0.15, 0.25, 0.4];
/// Masses, kg.
pub const MASSES_KG: [f64; 6] = [0.2, 0.42, 0.6, 0.76, 1.0, 1.2];

/// The default grid in a fixed order (length, width, height, mass, each ascending).
pub fn default_grid() -> Vec<ParcelKey> {
    let mut out = Vec::new();
    for &l in &LENGTHS_M {
        for &w in WIDTHS_M.iter().filter(|&&w| w <= l) {
            for &h in &HEIGHTS_M {
                for &m in &MASSES_KG {
                    out.push(ParcelKey::from_m_kg(l, w, h, m));
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platforms::Platform;

    #[test]
    fn the_grid_has_216_distinct_parcels_and_contains_every_table_1_parcel() {
        let g = default_grid();
        assert_eq!(g.len(), 216);
        let mut sorted = g.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), g.len(), "grid points are distinct");
        for p in Platform::ALL {
            let (l, w, h, m) = p.dimensions();
            assert!(
                g.contains(&ParcelKey::from_m_kg(l, w, h, m)),
                "platform {} is a grid point",
                p.name()
            );
        }
    }
}
