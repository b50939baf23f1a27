//! FRAMEOFDATA: one frame of everything Motive tracks, NatNet 3.x and 4.x.
//!
//! Section order (NatNetClient.py `__unpack_mocap_data`): frame number, marker sets, legacy
//! "other" markers, rigid bodies, skeletons, assets (4.1+), labeled markers, force plates,
//! devices, suffix (timecode, timestamp, high-resolution timestamps, precision timestamp
//! (4.1+), frame params). From 4.1 every section count is followed by the section's size in
//! bytes. Motive ends the payload with a 4-byte zero end-of-data tag, which OptiTrack's C++
//! client skips and its Python client ignores; so does this parser.

use super::reader::Reader;
use super::{NatNetError, Version};

/// Bytes of a rigid body in a 3.0+ frame: id, position, orientation, mean error, params.
pub(crate) const RIGID_BODY_LEN: usize = 4 + 12 + 16 + 4 + 2;
/// Bytes of a labeled marker in a 3.0+ frame: id, position, size, params, residual.
pub(crate) const LABELED_MARKER_LEN: usize = 4 + 12 + 4 + 2 + 4;
/// Bytes of a rigid body inside an asset: id, position, orientation, mean error, params.
pub(crate) const ASSET_RIGID_BODY_LEN: usize = 4 + 12 + 16 + 4 + 2;
/// Bytes of a marker inside an asset: id, position, size, params, residual.
pub(crate) const ASSET_MARKER_LEN: usize = 4 + 12 + 4 + 2 + 4;

/// One frame of data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameOfData {
    /// Motive's frame counter.
    pub frame_number: i32,
    pub marker_sets: Vec<MarkerSet>,
    /// Unlabeled "other" markers (deprecated by OptiTrack, still streamed).
    pub legacy_markers: Vec<[f32; 3]>,
    pub rigid_bodies: Vec<RigidBody>,
    pub skeletons: Vec<Skeleton>,
    /// Assets (trained markersets), NatNet 4.1 and later; empty before.
    pub assets: Vec<Asset>,
    pub labeled_markers: Vec<LabeledMarker>,
    /// Force plate samples; read so the frame can be walked, not used by parcelgcs.
    pub force_plates: Vec<AnalogData>,
    /// Peripheral device (e.g. NI-DAQ) samples; read so the frame can be walked.
    pub devices: Vec<AnalogData>,
    /// SMPTE timecode, packed as Motive packs it.
    pub timecode: u32,
    pub timecode_subframe: u32,
    /// Seconds since Motive's software start.
    pub timestamp_s: f64,
    /// Host clock ticks at the cameras' mid-exposure; 0 when Motive cannot tell (e.g. playback).
    pub camera_mid_exposure_ticks: u64,
    /// Host clock ticks when the camera data reached Motive.
    pub camera_data_received_ticks: u64,
    /// Host clock ticks when Motive handed the frame to the network.
    pub transmit_ticks: u64,
    /// Precision (typically PTP) timestamp, NatNet 4.1 and later; `None` before.
    pub precision_timestamp: Option<PrecisionTimestamp>,
    pub params: FrameParams,
}

/// Markers of one marker set, by model name.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerSet {
    pub name: String,
    pub markers: Vec<[f32; 3]>,
}

/// A rigid body's pose in one frame (`sRigidBodyData`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigidBody {
    /// Streaming id (for skeleton bones: skeleton id in the high 16 bits, bone id in the low).
    pub id: i32,
    /// Position in Motive's frame, in Motive's streaming unit (metres by default).
    pub position: [f32; 3],
    /// Orientation quaternion `[qx, qy, qz, qw]`.
    pub orientation: [f32; 4],
    /// Mean distance between measured and solved markers, in the streaming unit.
    pub mean_error: f32,
    /// Tracking flags; bit 0 is "tracked in this frame".
    pub params: u16,
}

impl RigidBody {
    /// Whether Motive solved this rigid body in this frame (params bit 0).
    pub fn tracking_valid(&self) -> bool {
        self.params & 0x01 != 0
    }
}

/// A skeleton and its bones.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Skeleton {
    pub id: i32,
    pub rigid_bodies: Vec<RigidBody>,
}

/// An asset (NatNet 4.1+): its rigid bodies and markers.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Asset {
    pub id: i32,
    pub rigid_bodies: Vec<AssetRigidBody>,
    pub markers: Vec<AssetMarker>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AssetRigidBody {
    pub id: i32,
    pub position: [f32; 3],
    pub orientation: [f32; 4],
    pub mean_error: f32,
    pub params: u16,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AssetMarker {
    pub id: i32,
    pub position: [f32; 3],
    pub size: f32,
    pub params: u16,
    pub residual: f32,
}

/// A labeled marker (`sMarker`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LabeledMarker {
    /// Model id in the high 16 bits, marker id in the low 16 bits.
    pub id: i32,
    pub position: [f32; 3],
    pub size: f32,
    /// Bit 0 occluded, 1 point-cloud solved, 2 model solved, 3 has model, 4 unlabeled, 5 active.
    pub params: u16,
    /// Marker error residual as streamed (NatNetClient.py multiplies it by 1000 for display).
    pub residual: f32,
}

impl LabeledMarker {
    pub fn model_id(&self) -> i32 {
        self.id >> 16
    }

    pub fn marker_id(&self) -> i32 {
        self.id & 0xffff
    }
}

/// Force plate or device samples: per channel, the analog sub-frames of this mocap frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AnalogData {
    pub id: i32,
    pub channels: Vec<Vec<f32>>,
}

/// The precision timestamp of NatNet 4.1+ (`PrecisionTimestampSecs`, `…FractionalSecs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PrecisionTimestamp {
    pub seconds: u32,
    pub fraction: u32,
}

/// Frame flags (`sFrameOfMocapData::params`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameParams(pub u16);

impl FrameParams {
    /// Motive is recording (bit 0).
    pub fn is_recording(self) -> bool {
        self.0 & 0x01 != 0
    }

    /// The list of actively tracked models changed; request MODELDEF again (bit 1).
    pub fn tracked_models_changed(self) -> bool {
        self.0 & 0x02 != 0
    }
}

impl FrameOfData {
    /// Parses a FRAMEOFDATA payload (after the 4-byte header) of a stream of `version`.
    pub fn parse(payload: &[u8], version: Version) -> Result<Self, NatNetError> {
        version.check_supported()?;
        let sized = version.has_sizes();
        let mut r = Reader::new(payload);
        let frame_number = r.i32("frame number")?;

        let n = section(&mut r, sized, "marker set count", 4 + 1)?;
        let mut marker_sets = Vec::with_capacity(n);
        for _ in 0..n {
            let name = r.string("marker set name")?;
            let m = r.count("marker count", 12)?;
            let mut markers = Vec::with_capacity(m);
            for _ in 0..m {
                markers.push(r.vec3("marker position")?);
            }
            marker_sets.push(MarkerSet { name, markers });
        }

        let n = section(&mut r, sized, "legacy marker count", 12)?;
        let mut legacy_markers = Vec::with_capacity(n);
        for _ in 0..n {
            legacy_markers.push(r.vec3("legacy marker position")?);
        }

        let n = section(&mut r, sized, "rigid body count", RIGID_BODY_LEN)?;
        let rigid_bodies = read_rigid_bodies(&mut r, n)?;

        let n = section(&mut r, sized, "skeleton count", 8)?;
        let mut skeletons = Vec::with_capacity(n);
        for _ in 0..n {
            let id = r.i32("skeleton id")?;
            let bones = r.count("skeleton rigid body count", RIGID_BODY_LEN)?;
            skeletons.push(Skeleton {
                id,
                rigid_bodies: read_rigid_bodies(&mut r, bones)?,
            });
        }

        let assets = if sized {
            let n = section(&mut r, sized, "asset count", 12)?;
            let mut assets = Vec::with_capacity(n);
            for _ in 0..n {
                assets.push(asset(&mut r)?);
            }
            assets
        } else {
            Vec::new()
        };

        let n = section(&mut r, sized, "labeled marker count", LABELED_MARKER_LEN)?;
        let mut labeled_markers = Vec::with_capacity(n);
        for _ in 0..n {
            labeled_markers.push(LabeledMarker {
                id: r.i32("labeled marker id")?,
                position: r.vec3("labeled marker position")?,
                size: r.f32("labeled marker size")?,
                params: r.u16("labeled marker params")?,
                residual: r.f32("labeled marker residual")?,
            });
        }

        let n = section(&mut r, sized, "force plate count", 8)?;
        let force_plates = analog(&mut r, n)?;
        let n = section(&mut r, sized, "device count", 8)?;
        let devices = analog(&mut r, n)?;

        let timecode = r.u32("timecode")?;
        let timecode_subframe = r.u32("timecode subframe")?;
        let timestamp_s = r.f64("timestamp")?;
        let camera_mid_exposure_ticks = r.u64("camera mid-exposure timestamp")?;
        let camera_data_received_ticks = r.u64("camera data received timestamp")?;
        let transmit_ticks = r.u64("transmit timestamp")?;
        let precision_timestamp = if sized {
            Some(PrecisionTimestamp {
                seconds: r.u32("precision timestamp seconds")?,
                fraction: r.u32("precision timestamp fraction")?,
            })
        } else {
            None
        };
        let params = FrameParams(r.u16("frame params")?);

        Ok(Self {
            frame_number,
            marker_sets,
            legacy_markers,
            rigid_bodies,
            skeletons,
            assets,
            labeled_markers,
            force_plates,
            devices,
            timecode,
            timecode_subframe,
            timestamp_s,
            camera_mid_exposure_ticks,
            camera_data_received_ticks,
            transmit_ticks,
            precision_timestamp,
            params,
        })
    }
}

impl FrameOfData {
    /// Seconds from the cameras' mid-exposure to Motive's transmit ("system latency" in the
    /// NatNet SDK samples), given SERVERINFO's clock frequency. `None` when Motive did not
    /// stamp the exposure (0, e.g. in playback), the stamps run backwards, or the frequency is 0.
    pub fn exposure_to_transmit_s(&self, clock_frequency_hz: u64) -> Option<f64> {
        ticks_to_s(
            self.camera_mid_exposure_ticks,
            self.transmit_ticks,
            clock_frequency_hz,
        )
    }

    /// Seconds from the camera data reaching Motive to its transmit ("software latency" in the
    /// NatNet SDK samples); `None` under the same conditions as [`Self::exposure_to_transmit_s`].
    pub fn received_to_transmit_s(&self, clock_frequency_hz: u64) -> Option<f64> {
        ticks_to_s(
            self.camera_data_received_ticks,
            self.transmit_ticks,
            clock_frequency_hz,
        )
    }
}

fn ticks_to_s(from: u64, to: u64, clock_frequency_hz: u64) -> Option<f64> {
    if from == 0 || clock_frequency_hz == 0 {
        return None;
    }
    let ticks = to.checked_sub(from)?;
    Some(ticks as f64 / clock_frequency_hz as f64)
}

/// A section's element count, and from 4.1 its byte count, which is read and not trusted.
fn section(
    r: &mut Reader<'_>,
    sized: bool,
    what: &'static str,
    min_size: usize,
) -> Result<usize, NatNetError> {
    let at = r.position();
    let raw = r.i32(what)?;
    if sized {
        r.i32("section size")?;
    }
    let count = usize::try_from(raw).map_err(|_| NatNetError::NegativeCount {
        what,
        offset: at,
        count: raw,
    })?;
    let needed = count.saturating_mul(min_size);
    if needed > r.remaining() {
        return Err(NatNetError::Truncated {
            what,
            offset: r.position(),
            needed,
            available: r.remaining(),
        });
    }
    Ok(count)
}

fn read_rigid_bodies(r: &mut Reader<'_>, n: usize) -> Result<Vec<RigidBody>, NatNetError> {
    // One bounds check for all records; each is then cut from a fixed-size array, so the field
    // offsets below are checked by the compiler, not at run time.
    let bytes = r.take(n.saturating_mul(RIGID_BODY_LEN), "rigid bodies")?;
    Ok(bytes
        .chunks_exact(RIGID_BODY_LEN)
        .filter_map(|chunk| <&[u8; RIGID_BODY_LEN]>::try_from(chunk).ok())
        .map(rigid_body_from)
        .collect())
}

fn rigid_body_from(b: &[u8; RIGID_BODY_LEN]) -> RigidBody {
    let f = |at: usize| f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
    RigidBody {
        id: i32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        position: [f(4), f(8), f(12)],
        orientation: [f(16), f(20), f(24), f(28)],
        mean_error: f(32),
        params: u16::from_le_bytes([b[36], b[37]]),
    }
}

fn asset(r: &mut Reader<'_>) -> Result<Asset, NatNetError> {
    let id = r.i32("asset id")?;
    let n = r.count("asset rigid body count", ASSET_RIGID_BODY_LEN)?;
    let mut rigid_bodies = Vec::with_capacity(n);
    for _ in 0..n {
        rigid_bodies.push(AssetRigidBody {
            id: r.i32("asset rigid body id")?,
            position: r.vec3("asset rigid body position")?,
            orientation: r.quat("asset rigid body orientation")?,
            mean_error: r.f32("asset rigid body mean error")?,
            params: r.u16("asset rigid body params")?,
        });
    }
    let n = r.count("asset marker count", ASSET_MARKER_LEN)?;
    let mut markers = Vec::with_capacity(n);
    for _ in 0..n {
        markers.push(AssetMarker {
            id: r.i32("asset marker id")?,
            position: r.vec3("asset marker position")?,
            size: r.f32("asset marker size")?,
            params: r.u16("asset marker params")?,
            residual: r.f32("asset marker residual")?,
        });
    }
    Ok(Asset {
        id,
        rigid_bodies,
        markers,
    })
}

/// Force plates and devices share a layout: id, channel count, per channel a sample count and
/// that many `float` samples.
fn analog(r: &mut Reader<'_>, n: usize) -> Result<Vec<AnalogData>, NatNetError> {
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let id = r.i32("analog device id")?;
        let channels_n = r.count("analog channel count", 4)?;
        let mut channels = Vec::with_capacity(channels_n);
        for _ in 0..channels_n {
            let samples_n = r.count("analog sample count", 4)?;
            let mut samples = Vec::with_capacity(samples_n);
            for _ in 0..samples_n {
                samples.push(r.f32("analog sample")?);
            }
            channels.push(samples);
        }
        out.push(AnalogData { id, channels });
    }
    Ok(out)
}
