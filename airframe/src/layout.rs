//! Where the modules go (paper §III.B step 4) and what the assembled drone weighs.
//!
//! Choices where the paper is vague, each tested:
//! - Modules come in opposite pairs (paper §II): a *split* puts `per_long_side` modules on each of
//!   the two long edges (left and right, along body x) and `per_short_side` on each short edge
//!   (front and rear). A pair shares one belt wrapped around the parcel's girth, so the assembly
//!   instructions name a belt per pair.
//! - Along an edge of length ℓ with n modules the modules are evenly spaced at ℓ(k + ½)/n from
//!   the corner: the layout is then symmetric about both body axes, and the free spaces between
//!   the propellers (the paper's s_i, Fig. 10) are ℓ/n − e between neighbours and half that at
//!   each end, e being the edge length a module occupies. Going around the parcel the two half
//!   spaces at a corner make one space, so there are as many spaces as modules and
//!   s_L = perimeter − N·e, whatever the split. A layout fits when every populated edge has
//!   ℓ/n − e > 0 and no two propeller discs overlap (the corner check, in 3-D distance).
//! - Motors are numbered around the parcel clockwise seen from above: the front edge from left
//!   to right, the right edge from front to rear, the rear edge from right to left, the left
//!   edge from rear to front. Spins alternate along that ring starting with CCW, so with an even
//!   count half the rotors spin each way: with equal thrust the net yaw torque is zero.
//! - The IMU, the origin of every position, is the centre of the central module, which sits on
//!   the parcel's top face above the geometric centre (see `vehicle.rs`). The top face is
//!   therefore at z = +h_c/2 (FRD, z down).

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::catalog::{CentralModule, PropulsionModule};
use crate::parcel::BodyParcel;
use crate::vehicle::Spin;

/// An edge of the parcel, named as the pilot sees it flying forward.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Edge {
    Front,
    Right,
    Rear,
    Left,
}

impl Edge {
    pub fn name(self) -> &'static str {
        match self {
            Edge::Front => "front",
            Edge::Right => "right",
            Edge::Rear => "rear",
            Edge::Left => "left",
        }
    }
}

/// A corner of the parcel, seen from above with the front ahead.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Corner {
    FrontLeft,
    FrontRight,
    RearLeft,
    RearRight,
}

impl Corner {
    pub fn name(self) -> &'static str {
        match self {
            Corner::FrontLeft => "front-left",
            Corner::FrontRight => "front-right",
            Corner::RearLeft => "rear-left",
            Corner::RearRight => "rear-right",
        }
    }
}

/// The number of modules on each long and on each short edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Split {
    pub per_long_side: usize,
    pub per_short_side: usize,
}

impl Split {
    pub fn modules(self) -> usize {
        2 * (self.per_long_side + self.per_short_side)
    }
}

/// One mounted propulsion module.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MountedModule {
    /// Motor number, 1-based, as in every file written.
    pub motor: usize,
    pub edge: Edge,
    /// The corner the distance is measured from.
    pub corner: Corner,
    /// Distance along the edge from that corner to the module's centre line, metres.
    pub distance_from_corner_m: f64,
    /// Rotor hub w.r.t. the IMU, body FRD, metres.
    pub hub_m: Vector3<f64>,
    /// The module's centre of mass w.r.t. the IMU, metres.
    pub com_m: Vector3<f64>,
    pub spin: Spin,
    /// Belt number, 1-based; the two modules of a pair share it.
    pub belt: usize,
}

/// Free space between propellers along one edge.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EdgeGaps {
    pub edge: Edge,
    pub modules: usize,
    pub length_m: f64,
    /// Between neighbouring discs (None with fewer than two modules).
    pub between_m: Option<f64>,
    /// From the end discs to each corner (the whole edge when it carries no module).
    pub end_m: f64,
}

/// A placed layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    pub split: Split,
    pub modules: Vec<MountedModule>,
    pub gaps: [EdgeGaps; 4],
    /// The smallest free space anywhere along an edge, metres.
    pub min_gap_m: f64,
    /// The smallest distance between two rotor hubs, metres.
    pub min_hub_distance_m: f64,
}

impl Layout {
    /// Every populated edge has positive free space and no two discs overlap.
    pub fn fits(&self, prop_diameter_m: f64) -> bool {
        self.min_gap_m > 0.0 && self.min_hub_distance_m >= prop_diameter_m
    }

    /// The sum of the free spaces (the paper's s_L), metres.
    pub fn space_left_m(&self) -> f64 {
        self.gaps
            .iter()
            .map(|g| {
                let between = g.between_m.unwrap_or(0.0) * g.modules.saturating_sub(1) as f64;
                between + 2.0 * g.end_m
            })
            .sum()
    }
}

/// The IMU-frame z of the parcel's top face.
pub fn top_face_z(central: &CentralModule) -> f64 {
    central.height_m / 2.0
}

fn edge_gaps(edge: Edge, length_m: f64, n: usize, e: f64) -> EdgeGaps {
    if n == 0 {
        return EdgeGaps {
            edge,
            modules: 0,
            length_m,
            between_m: None,
            end_m: length_m / 2.0,
        };
    }
    let spacing = length_m / n as f64;
    EdgeGaps {
        edge,
        modules: n,
        length_m,
        between_m: (n > 1).then_some(spacing - e),
        end_m: (spacing - e) / 2.0,
    }
}

/// Places a split's modules on the parcel.
pub fn place(
    parcel: &BodyParcel,
    central: &CentralModule,
    module: &PropulsionModule,
    split: Split,
) -> Layout {
    let (l, w) = (parcel.length_m, parcel.width_m);
    let (nl, ns) = (split.per_long_side, split.per_short_side);
    let top = top_face_z(central);
    let hub_z = top - module.hub_height_m;
    let com_z = top - module.com_height_m;
    let (o, co) = (module.hub_offset_m, module.com_offset_m);
    let along = |len: f64, n: usize, k: usize| len * (k as f64 + 0.5) / n as f64;

    // (edge, corner, distance from it, point on the edge line (x, y), outward normal (x, y),
    // belt), in ring order.
    type Slot = (Edge, Corner, f64, f64, f64, f64, f64, usize);
    let mut slots: Vec<Slot> = Vec::with_capacity(split.modules());
    // Belts: long-side pairs first (front to rear), then short-side pairs (left to right).
    for k in 0..ns {
        let d = along(w, ns, k);
        slots.push((
            Edge::Front,
            Corner::FrontLeft,
            d,
            l / 2.0,
            -w / 2.0 + d,
            1.0,
            0.0,
            nl + k + 1,
        ));
    }
    for k in 0..nl {
        let d = along(l, nl, k);
        slots.push((
            Edge::Right,
            Corner::FrontRight,
            d,
            l / 2.0 - d,
            w / 2.0,
            0.0,
            1.0,
            k + 1,
        ));
    }
    for k in (0..ns).rev() {
        let d = along(w, ns, k);
        slots.push((
            Edge::Rear,
            Corner::RearLeft,
            d,
            -l / 2.0,
            -w / 2.0 + d,
            -1.0,
            0.0,
            nl + k + 1,
        ));
    }
    for k in (0..nl).rev() {
        let d = along(l, nl, k);
        slots.push((
            Edge::Left,
            Corner::FrontLeft,
            d,
            l / 2.0 - d,
            -w / 2.0,
            0.0,
            -1.0,
            k + 1,
        ));
    }

    let modules: Vec<MountedModule> = slots
        .into_iter()
        .enumerate()
        .map(|(i, (edge, corner, d, x, y, nx, ny, belt))| MountedModule {
            motor: i + 1,
            edge,
            corner,
            distance_from_corner_m: d,
            hub_m: Vector3::new(x + nx * o, y + ny * o, hub_z),
            com_m: Vector3::new(x + nx * co, y + ny * co, com_z),
            spin: if i % 2 == 0 { Spin::Ccw } else { Spin::Cw },
            belt,
        })
        .collect();

    let e = module.edge_length_m;
    let gaps = [
        edge_gaps(Edge::Front, w, ns, e),
        edge_gaps(Edge::Right, l, nl, e),
        edge_gaps(Edge::Rear, w, ns, e),
        edge_gaps(Edge::Left, l, nl, e),
    ];
    let min_gap_m = gaps
        .iter()
        .filter(|g| g.modules > 0)
        .map(|g| g.end_m * 2.0)
        .fold(f64::INFINITY, f64::min);
    let mut min_hub_distance_m = f64::INFINITY;
    for (i, a) in modules.iter().enumerate() {
        for b in &modules[i + 1..] {
            min_hub_distance_m = min_hub_distance_m.min((a.hub_m - b.hub_m).norm());
        }
    }
    Layout {
        split,
        modules,
        gaps,
        min_gap_m,
        min_hub_distance_m,
    }
}

/// Mass, centre of gravity and inertia of a set of rigid parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MassProperties {
    pub mass_kg: f64,
    /// Centre of gravity w.r.t. the IMU, metres.
    pub cog_m: Vector3<f64>,
    /// Inertia about the centre of gravity, body axes, kg·m².
    pub inertia_kg_m2: Matrix3<f64>,
}

/// Combines parts given as (mass, centre of mass, inertia about their own centre of mass) by the
/// parallel-axis theorem.
pub fn combine(parts: &[(f64, Vector3<f64>, Matrix3<f64>)]) -> MassProperties {
    let mass_kg: f64 = parts.iter().map(|p| p.0).sum();
    let cog_m = parts
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.1 * p.0)
        / mass_kg;
    let inertia_kg_m2 = parts.iter().fold(Matrix3::zeros(), |acc, (m, c, i)| {
        let d = c - cog_m;
        acc + i + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m
    });
    MassProperties {
        mass_kg,
        cog_m,
        inertia_kg_m2,
    }
}

/// The whole drone's mass properties: parcel, central module (a uniform box centred on the IMU)
/// and the propulsion modules as point masses at their centres of mass.
pub fn mass_properties(
    parcel: &BodyParcel,
    central: &CentralModule,
    module: &PropulsionModule,
    modules: &[MountedModule],
) -> MassProperties {
    let top = top_face_z(central);
    let parcel_cog = Vector3::new(0.0, 0.0, top + parcel.height_m / 2.0) + parcel.cog_offset_m;
    let (cl, cw, ch) = (central.length_m, central.width_m, central.height_m);
    let central_inertia = Matrix3::from_diagonal(&Vector3::new(
        cw * cw + ch * ch,
        cl * cl + ch * ch,
        cl * cl + cw * cw,
    )) * (central.mass_kg / 12.0);
    let mut parts = Vec::with_capacity(modules.len() + 2);
    parts.push((parcel.mass_kg, parcel_cog, parcel.inertia_kg_m2));
    parts.push((central.mass_kg, Vector3::zeros(), central_inertia));
    parts.extend(
        modules
            .iter()
            .map(|m| (module.mass_kg, m.com_m, Matrix3::zeros())),
    );
    combine(&parts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::catalog::Catalog;
    use crate::parcel::Parcel;

    #[test]
    fn three_modules_per_long_side_are_evenly_spaced_numbered_clockwise_and_alternate() {
        let c = Catalog::default_catalog().unwrap();
        let p = Parcel::uniform(1.0, 0.25, 0.08, 0.42).to_body(&c).unwrap();
        let split = Split {
            per_long_side: 3,
            per_short_side: 0,
        };
        let lay = place(&p, &c.central, &c.propulsion, split);
        let xs: Vec<f64> = lay.modules.iter().map(|m| m.hub_m.x).collect();
        let third = 1.0 / 3.0;
        let want = [0.5 - third / 2.0, 0.0, -0.5 + third / 2.0];
        for (got, want) in xs.iter().zip(want.iter().chain(want.iter().rev())) {
            assert!((got - want).abs() < 1e-12, "{xs:?}");
        }
        assert!(lay.modules[..3].iter().all(|m| m.edge == Edge::Right));
        let spins: Vec<Spin> = lay.modules.iter().map(|m| m.spin).collect();
        assert_eq!(
            spins,
            [
                Spin::Ccw,
                Spin::Cw,
                Spin::Ccw,
                Spin::Cw,
                Spin::Ccw,
                Spin::Cw
            ]
        );
        // Motor 1 (front right) and motor 6 (front left) share belt 1.
        assert_eq!((lay.modules[0].belt, lay.modules[5].belt), (1, 1));
        // s_L = 2.5 m - 6 x 0.2388 m.
        assert!((lay.space_left_m() - (2.5 - 6.0 * 0.2388)).abs() < 1e-12);
        assert!(lay.fits(c.propulsion.prop_diameter_m));
    }

    #[test]
    fn point_masses_combine_by_the_parallel_axis_theorem() {
        let parts = [
            (1.0, Vector3::new(1.0, 0.0, 0.0), Matrix3::zeros()),
            (1.0, Vector3::new(-1.0, 0.0, 0.0), Matrix3::zeros()),
        ];
        let mp = combine(&parts);
        assert_eq!(mp.cog_m, Vector3::zeros());
        assert_eq!(
            mp.inertia_kg_m2,
            Matrix3::from_diagonal(&Vector3::new(0.0, 2.0, 2.0))
        );
    }
}
