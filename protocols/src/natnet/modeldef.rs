//! MODELDEF: the data descriptions, i.e. what the tracked things are called.
//!
//! parcelgcs needs the rigid bodies (name → streaming id, parent, offset), and decodes marker
//! sets and skeletons too because they are cheap. Force plates, devices, cameras and assets are
//! walked field by field as NatNetClient.py walks them and recorded as skipped; a description
//! of a kind this module does not know can only be skipped from NatNet 4.1 on, where each
//! description is preceded by its size.

use super::reader::Reader;
use super::{NatNetError, Version};

/// Data description kinds (`DataDescriptors` in NatNetTypes.h, extended by NatNetClient.py).
pub(crate) const KIND_MARKER_SET: i32 = 0;
pub(crate) const KIND_RIGID_BODY: i32 = 1;
pub(crate) const KIND_SKELETON: i32 = 2;
pub(crate) const KIND_FORCE_PLATE: i32 = 3;
pub(crate) const KIND_DEVICE: i32 = 4;
pub(crate) const KIND_CAMERA: i32 = 5;
pub(crate) const KIND_ASSET: i32 = 6;

/// All data descriptions of one MODELDEF, by kind, in the order they came.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelDef {
    pub marker_sets: Vec<MarkerSetDescription>,
    pub rigid_bodies: Vec<RigidBodyDescription>,
    pub skeletons: Vec<SkeletonDescription>,
    /// Descriptions walked over without decoding (force plates, devices, cameras, assets, and
    /// unknown kinds in 4.1+). The encoder does not write these.
    pub skipped: Vec<SkippedDescription>,
}

#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MarkerSetDescription {
    pub name: String,
    pub marker_names: Vec<String>,
}

/// A rigid body asset as Motive defines it (`sRigidBodyDescription`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigidBodyDescription {
    /// The asset name the operator gave in Motive; config selects vehicles by it.
    pub name: String,
    /// The streaming id that frames carry.
    pub id: i32,
    /// Parent rigid body id, -1 when it has none.
    pub parent_id: i32,
    /// Offset from the parent (or the origin), in the streaming unit.
    pub offset: [f32; 3],
    /// Orientation relative to the parent, NatNet 4.2 and later; `None` before.
    pub orientation: Option<[f32; 4]>,
    pub markers: Vec<RigidBodyMarkerDescription>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigidBodyMarkerDescription {
    /// Marker position in the rigid body's frame.
    pub position: [f32; 3],
    /// Expected active-marker label, 0 for passive markers.
    pub active_label: i32,
    /// Marker name, NatNet 4.0 and later; `None` before.
    pub name: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct SkeletonDescription {
    pub name: String,
    pub id: i32,
    pub rigid_bodies: Vec<RigidBodyDescription>,
}

/// Where a description that was not decoded sat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SkippedDescription {
    /// Its kind: 3 force plate, 4 device, 5 camera, 6 asset, or one this module does not know.
    pub kind: i32,
    /// Payload offset of its first byte (after the kind and, from 4.1, the size).
    pub offset: usize,
    /// Its length in bytes.
    pub len: usize,
}

impl ModelDef {
    /// Parses a MODELDEF payload (after the 4-byte header) of a stream of `version`.
    pub fn parse(payload: &[u8], version: Version) -> Result<Self, NatNetError> {
        version.check_supported()?;
        let mut r = Reader::new(payload);
        let mut out = ModelDef::default();
        let n = r.count("data description count", 4)?;
        for _ in 0..n {
            let kind_at = r.position();
            let kind = r.i32("data description type")?;
            let declared = if version.has_sizes() {
                let size = r.i32("data description size")?;
                Some(
                    usize::try_from(size).map_err(|_| NatNetError::NegativeDescriptionSize {
                        kind,
                        offset: kind_at,
                        size,
                    })?,
                )
            } else {
                None
            };
            let start = r.position();
            match kind {
                KIND_MARKER_SET => out.marker_sets.push(marker_set(&mut r)?),
                KIND_RIGID_BODY => out.rigid_bodies.push(rigid_body(&mut r, version)?),
                KIND_SKELETON => out.skeletons.push(skeleton(&mut r, version)?),
                KIND_FORCE_PLATE => skip_force_plate(&mut r)?,
                KIND_DEVICE => skip_device(&mut r)?,
                KIND_CAMERA => skip_camera(&mut r)?,
                KIND_ASSET => skip_asset(&mut r, version)?,
                _ => match declared {
                    Some(len) => r.skip(len, "unknown data description")?,
                    None => {
                        return Err(NatNetError::UnknownDescription {
                            kind,
                            offset: kind_at,
                        });
                    }
                },
            }
            if !matches!(kind, KIND_MARKER_SET | KIND_RIGID_BODY | KIND_SKELETON) {
                out.skipped.push(SkippedDescription {
                    kind,
                    offset: start,
                    len: r.position() - start,
                });
            }
        }
        Ok(out)
    }

    /// The rigid body description with this asset name.
    pub fn rigid_body_by_name(&self, name: &str) -> Option<&RigidBodyDescription> {
        self.rigid_bodies.iter().find(|rb| rb.name == name)
    }
}

fn marker_set(r: &mut Reader<'_>) -> Result<MarkerSetDescription, NatNetError> {
    let name = r.string("marker set name")?;
    let n = r.count("marker set marker count", 1)?;
    let mut marker_names = Vec::with_capacity(n);
    for _ in 0..n {
        marker_names.push(r.string("marker name")?);
    }
    Ok(MarkerSetDescription { name, marker_names })
}

pub(crate) fn rigid_body(
    r: &mut Reader<'_>,
    version: Version,
) -> Result<RigidBodyDescription, NatNetError> {
    let name = r.string("rigid body name")?;
    let id = r.i32("rigid body id")?;
    let parent_id = r.i32("rigid body parent id")?;
    let offset = r.vec3("rigid body offset")?;
    let orientation = if version.at_least(4, 2) {
        Some(r.quat("rigid body orientation")?)
    } else {
        None
    };
    let named = version.at_least(4, 0);
    let n = r.count("rigid body marker count", 12 + 4 + usize::from(named))?;
    // Positions of all markers, then all active labels, then (4.0+) all names.
    let mut markers = Vec::with_capacity(n);
    for _ in 0..n {
        markers.push(RigidBodyMarkerDescription {
            position: r.vec3("rigid body marker position")?,
            ..Default::default()
        });
    }
    for m in &mut markers {
        m.active_label = r.i32("rigid body marker active label")?;
    }
    if named {
        for m in &mut markers {
            m.name = Some(r.string("rigid body marker name")?);
        }
    }
    Ok(RigidBodyDescription {
        name,
        id,
        parent_id,
        offset,
        orientation,
        markers,
    })
}

fn skeleton(r: &mut Reader<'_>, version: Version) -> Result<SkeletonDescription, NatNetError> {
    let name = r.string("skeleton name")?;
    let id = r.i32("skeleton id")?;
    let n = r.count("skeleton rigid body count", 1 + 4 + 4 + 12 + 4)?;
    let mut rigid_bodies = Vec::with_capacity(n);
    for _ in 0..n {
        rigid_bodies.push(rigid_body(r, version)?);
    }
    Ok(SkeletonDescription {
        name,
        id,
        rigid_bodies,
    })
}

fn skip_names(r: &mut Reader<'_>, what: &'static str) -> Result<(), NatNetError> {
    let n = r.count(what, 1)?;
    for _ in 0..n {
        r.cstr(what)?;
    }
    Ok(())
}

fn skip_force_plate(r: &mut Reader<'_>) -> Result<(), NatNetError> {
    r.i32("force plate id")?;
    r.cstr("force plate serial number")?;
    // Width, length, origin (3), calibration matrix (12 × 12), corners (4 × 3), all float32.
    r.skip(4 * (1 + 1 + 3 + 144 + 12), "force plate geometry")?;
    r.i32("force plate type")?;
    r.i32("force plate channel data type")?;
    skip_names(r, "force plate channel names")
}

fn skip_device(r: &mut Reader<'_>) -> Result<(), NatNetError> {
    r.i32("device id")?;
    r.cstr("device name")?;
    r.cstr("device serial number")?;
    r.i32("device type")?;
    r.i32("device channel data type")?;
    skip_names(r, "device channel names")
}

fn skip_camera(r: &mut Reader<'_>) -> Result<(), NatNetError> {
    r.cstr("camera name")?;
    r.skip(12 + 16, "camera pose")
}

fn skip_asset(r: &mut Reader<'_>, version: Version) -> Result<(), NatNetError> {
    r.cstr("asset name")?;
    r.i32("asset type")?;
    r.i32("asset id")?;
    let n = r.count("asset rigid body count", 1 + 4 + 4 + 12 + 4)?;
    for _ in 0..n {
        rigid_body(r, version)?;
    }
    let n = r.count("asset marker count", 1 + 4 + 12 + 4 + 2)?;
    for _ in 0..n {
        r.cstr("asset marker name")?;
        r.skip(4 + 12 + 4 + 2, "asset marker")?;
    }
    Ok(())
}
