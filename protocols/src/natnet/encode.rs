//! Encoders for what a NatNet server sends (SERVERINFO, MODELDEF, FRAMEOFDATA, responses) and
//! what a client sends (NAT_CONNECT, keep-alive, requests), for the Motive emulator in `sim/`
//! and for tests.
//!
//! Each function appends one whole datagram (header and payload) to `out`; on error `out` is
//! left as it was. Layouts mirror the parsers of this module, so `decode(encode(x)) == x` for
//! every value the chosen version can carry; a field the version cannot carry (assets before
//! 4.1, a description orientation before 4.2 …) is an error rather than silently dropped.

use super::control::{CONNECT_OPTIONS_AT, CONNECT_PAYLOAD_LEN, NAME_LEN};
use super::frame::{AnalogData, FrameOfData, RigidBody};
use super::modeldef::{
    KIND_MARKER_SET, KIND_RIGID_BODY, KIND_SKELETON, MarkerSetDescription, ModelDef,
    RigidBodyDescription, SkeletonDescription,
};
use super::{
    ConnectRequest, HEADER_LEN, MAX_PAYLOAD_LEN, MessageId, Response, ServerInfo, Version,
};

/// Why a value could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("payload of {len} bytes exceeds the {max}-byte limit of the natnet header")]
    PayloadTooLarge { len: usize, max: usize },
    #[error("{what} of {len} bytes does not fit its {max}-byte field")]
    NameTooLong {
        what: &'static str,
        len: usize,
        max: usize,
    },
    #[error("{what} contains a nul byte, which would end it early")]
    InteriorNul { what: &'static str },
    #[error("natnet {major}.{minor} cannot carry {what}")]
    NotRepresentable {
        what: &'static str,
        major: u8,
        minor: u8,
    },
    #[error("natnet {major}.{minor} is not supported by the encoder (3.0 and later are)")]
    UnsupportedVersion { major: u8, minor: u8 },
}

/// Appends a datagram: writes the header, lets `body` write the payload, patches the size, and
/// rolls `out` back if anything failed.
fn datagram(
    out: &mut Vec<u8>,
    id: MessageId,
    body: impl FnOnce(&mut Vec<u8>) -> Result<(), EncodeError>,
) -> Result<(), EncodeError> {
    let start = out.len();
    out.extend_from_slice(&(id as u16).to_le_bytes());
    out.extend_from_slice(&[0, 0]);
    let result = body(out).and_then(|()| {
        let len = out.len() - start - HEADER_LEN;
        let size = u16::try_from(len).map_err(|_| EncodeError::PayloadTooLarge {
            len,
            max: MAX_PAYLOAD_LEN,
        })?;
        patch(out, start + 2, &size.to_le_bytes());
        Ok(())
    });
    if result.is_err() {
        out.truncate(start);
    }
    result
}

/// Overwrites bytes already written at `at` (a placeholder this module wrote itself).
fn patch(out: &mut [u8], at: usize, bytes: &[u8]) {
    if let Some(dst) = out.get_mut(at..at + bytes.len()) {
        dst.copy_from_slice(bytes);
    }
}

fn put_i32(out: &mut Vec<u8>, v: i32) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_f32s(out: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

/// An element count as the `int32` the wire carries.
fn put_count(out: &mut Vec<u8>, n: usize) -> Result<(), EncodeError> {
    let n = i32::try_from(n).map_err(|_| EncodeError::PayloadTooLarge {
        len: n,
        max: MAX_PAYLOAD_LEN,
    })?;
    put_i32(out, n);
    Ok(())
}

fn put_cstr(out: &mut Vec<u8>, s: &str, what: &'static str) -> Result<(), EncodeError> {
    if s.as_bytes().contains(&0) {
        return Err(EncodeError::InteriorNul { what });
    }
    out.extend_from_slice(s.as_bytes());
    out.push(0);
    Ok(())
}

/// A name in a fixed 256-byte field, NUL-padded; at most 255 bytes so a NUL always ends it.
fn put_fixed_name(out: &mut Vec<u8>, s: &str, what: &'static str) -> Result<(), EncodeError> {
    if s.len() >= NAME_LEN {
        return Err(EncodeError::NameTooLong {
            what,
            len: s.len(),
            max: NAME_LEN - 1,
        });
    }
    if s.as_bytes().contains(&0) {
        return Err(EncodeError::InteriorNul { what });
    }
    out.extend_from_slice(s.as_bytes());
    out.resize(out.len() + NAME_LEN - s.len(), 0);
    Ok(())
}

fn supported(version: Version) -> Result<(), EncodeError> {
    if version.at_least(3, 0) {
        Ok(())
    } else {
        Err(EncodeError::UnsupportedVersion {
            major: version.major,
            minor: version.minor,
        })
    }
}

fn not_in(version: Version, what: &'static str) -> EncodeError {
    EncodeError::NotRepresentable {
        what,
        major: version.major,
        minor: version.minor,
    }
}

/// Writes a section: its count, from 4.1 a size placeholder, the elements, then the size.
fn section<T>(
    out: &mut Vec<u8>,
    sized: bool,
    items: &[T],
    mut each: impl FnMut(&mut Vec<u8>, &T) -> Result<(), EncodeError>,
) -> Result<(), EncodeError> {
    put_count(out, items.len())?;
    let size_at = out.len();
    if sized {
        put_i32(out, 0);
    }
    for item in items {
        each(out, item)?;
    }
    if sized {
        let len = out.len() - size_at - 4;
        let len = i32::try_from(len).map_err(|_| EncodeError::PayloadTooLarge {
            len,
            max: MAX_PAYLOAD_LEN,
        })?;
        patch(out, size_at, &len.to_le_bytes());
    }
    Ok(())
}

fn put_rigid_body(out: &mut Vec<u8>, rb: &RigidBody) {
    put_i32(out, rb.id);
    put_f32s(out, &rb.position);
    put_f32s(out, &rb.orientation);
    put_f32s(out, &[rb.mean_error]);
    out.extend_from_slice(&rb.params.to_le_bytes());
}

fn put_analog(out: &mut Vec<u8>, a: &AnalogData) -> Result<(), EncodeError> {
    put_i32(out, a.id);
    put_count(out, a.channels.len())?;
    for ch in &a.channels {
        put_count(out, ch.len())?;
        put_f32s(out, ch);
    }
    Ok(())
}

/// FRAMEOFDATA for a stream of `version` (3.0 and later), ending with Motive's 4-byte zero
/// end-of-data tag. In 4.1+ a missing precision timestamp is written as zeros, as Motive does
/// without a PTP source.
pub fn encode_frame(
    frame: &FrameOfData,
    version: Version,
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    supported(version)?;
    let sized = version.has_sizes();
    if !sized && !frame.assets.is_empty() {
        return Err(not_in(version, "assets"));
    }
    if !sized && frame.precision_timestamp.is_some() {
        return Err(not_in(version, "a precision timestamp"));
    }
    datagram(out, MessageId::FrameOfData, |out| {
        put_i32(out, frame.frame_number);
        section(out, sized, &frame.marker_sets, |out, ms| {
            put_cstr(out, &ms.name, "marker set name")?;
            put_count(out, ms.markers.len())?;
            for m in &ms.markers {
                put_f32s(out, m);
            }
            Ok(())
        })?;
        section(out, sized, &frame.legacy_markers, |out, m| {
            put_f32s(out, m);
            Ok(())
        })?;
        section(out, sized, &frame.rigid_bodies, |out, rb| {
            put_rigid_body(out, rb);
            Ok(())
        })?;
        section(out, sized, &frame.skeletons, |out, sk| {
            put_i32(out, sk.id);
            put_count(out, sk.rigid_bodies.len())?;
            for rb in &sk.rigid_bodies {
                put_rigid_body(out, rb);
            }
            Ok(())
        })?;
        if sized {
            section(out, sized, &frame.assets, |out, asset| {
                put_i32(out, asset.id);
                put_count(out, asset.rigid_bodies.len())?;
                for rb in &asset.rigid_bodies {
                    put_i32(out, rb.id);
                    put_f32s(out, &rb.position);
                    put_f32s(out, &rb.orientation);
                    put_f32s(out, &[rb.mean_error]);
                    out.extend_from_slice(&rb.params.to_le_bytes());
                }
                put_count(out, asset.markers.len())?;
                for m in &asset.markers {
                    put_i32(out, m.id);
                    put_f32s(out, &m.position);
                    put_f32s(out, &[m.size]);
                    out.extend_from_slice(&m.params.to_le_bytes());
                    put_f32s(out, &[m.residual]);
                }
                Ok(())
            })?;
        }
        section(out, sized, &frame.labeled_markers, |out, m| {
            put_i32(out, m.id);
            put_f32s(out, &m.position);
            put_f32s(out, &[m.size]);
            out.extend_from_slice(&m.params.to_le_bytes());
            put_f32s(out, &[m.residual]);
            Ok(())
        })?;
        section(out, sized, &frame.force_plates, put_analog)?;
        section(out, sized, &frame.devices, put_analog)?;
        put_u32(out, frame.timecode);
        put_u32(out, frame.timecode_subframe);
        out.extend_from_slice(&frame.timestamp_s.to_le_bytes());
        out.extend_from_slice(&frame.camera_mid_exposure_ticks.to_le_bytes());
        out.extend_from_slice(&frame.camera_data_received_ticks.to_le_bytes());
        out.extend_from_slice(&frame.transmit_ticks.to_le_bytes());
        if sized {
            let p = frame.precision_timestamp.unwrap_or_default();
            put_u32(out, p.seconds);
            put_u32(out, p.fraction);
        }
        out.extend_from_slice(&frame.params.0.to_le_bytes());
        // End-of-data tag.
        put_i32(out, 0);
        Ok(())
    })
}

fn put_rigid_body_description(
    out: &mut Vec<u8>,
    rb: &RigidBodyDescription,
    version: Version,
) -> Result<(), EncodeError> {
    put_cstr(out, &rb.name, "rigid body name")?;
    put_i32(out, rb.id);
    put_i32(out, rb.parent_id);
    put_f32s(out, &rb.offset);
    match (version.at_least(4, 2), rb.orientation) {
        (true, Some(q)) => put_f32s(out, &q),
        (true, None) => put_f32s(out, &[0.0, 0.0, 0.0, 1.0]),
        (false, Some(_)) => return Err(not_in(version, "a rigid body description orientation")),
        (false, None) => {}
    }
    put_count(out, rb.markers.len())?;
    for m in &rb.markers {
        put_f32s(out, &m.position);
    }
    for m in &rb.markers {
        put_i32(out, m.active_label);
    }
    let named = version.at_least(4, 0);
    for m in &rb.markers {
        match (named, &m.name) {
            (true, name) => put_cstr(out, name.as_deref().unwrap_or(""), "rigid body marker name")?,
            (false, Some(_)) => return Err(not_in(version, "rigid body marker names")),
            (false, None) => {}
        }
    }
    Ok(())
}

/// Writes one description: kind, from 4.1 a size placeholder, the body, then the size.
fn description(
    out: &mut Vec<u8>,
    kind: i32,
    version: Version,
    body: impl FnOnce(&mut Vec<u8>) -> Result<(), EncodeError>,
) -> Result<(), EncodeError> {
    put_i32(out, kind);
    let size_at = out.len();
    if version.has_sizes() {
        put_i32(out, 0);
    }
    body(out)?;
    if version.has_sizes() {
        let len = out.len() - size_at - 4;
        let len = i32::try_from(len).map_err(|_| EncodeError::PayloadTooLarge {
            len,
            max: MAX_PAYLOAD_LEN,
        })?;
        patch(out, size_at, &len.to_le_bytes());
    }
    Ok(())
}

/// MODELDEF with the marker sets, rigid bodies and skeletons of `model` (in that order);
/// `model.skipped` is not written.
pub fn encode_model_def(
    model: &ModelDef,
    version: Version,
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    supported(version)?;
    datagram(out, MessageId::ModelDef, |out| {
        put_count(
            out,
            model.marker_sets.len() + model.rigid_bodies.len() + model.skeletons.len(),
        )?;
        for ms in &model.marker_sets {
            description(out, KIND_MARKER_SET, version, |out| put_marker_set(out, ms))?;
        }
        for rb in &model.rigid_bodies {
            description(out, KIND_RIGID_BODY, version, |out| {
                put_rigid_body_description(out, rb, version)
            })?;
        }
        for sk in &model.skeletons {
            description(out, KIND_SKELETON, version, |out| {
                put_skeleton(out, sk, version)
            })?;
        }
        Ok(())
    })
}

fn put_marker_set(out: &mut Vec<u8>, ms: &MarkerSetDescription) -> Result<(), EncodeError> {
    put_cstr(out, &ms.name, "marker set name")?;
    put_count(out, ms.marker_names.len())?;
    for name in &ms.marker_names {
        put_cstr(out, name, "marker name")?;
    }
    Ok(())
}

fn put_skeleton(
    out: &mut Vec<u8>,
    sk: &SkeletonDescription,
    version: Version,
) -> Result<(), EncodeError> {
    put_cstr(out, &sk.name, "skeleton name")?;
    put_i32(out, sk.id);
    put_count(out, sk.rigid_bodies.len())?;
    for rb in &sk.rigid_bodies {
        put_rigid_body_description(out, rb, version)?;
    }
    Ok(())
}

/// SERVERINFO: the packed `sSender_Server`, 279 bytes with the connection info, 264 without.
pub fn encode_server_info(info: &ServerInfo, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    datagram(out, MessageId::ServerInfo, |out| {
        put_fixed_name(out, &info.app_name, "server name")?;
        out.extend_from_slice(&info.app_version.to_bytes());
        out.extend_from_slice(&info.natnet_version.to_bytes());
        if let Some(c) = &info.connection {
            out.extend_from_slice(&c.clock_frequency_hz.to_le_bytes());
            out.extend_from_slice(&c.data_port.to_le_bytes());
            out.push(u8::from(c.multicast));
            out.extend_from_slice(&c.multicast_group.octets());
        }
        Ok(())
    })
}

/// NAT_CONNECT. With options it is byte for byte what NatNetClient.py sends (271-byte payload);
/// without versions and options it is the short form `name\0`.
pub fn encode_connect(req: &ConnectRequest, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    datagram(out, MessageId::Connect, |out| {
        let start = out.len();
        if req.client_versions.is_none() && req.options.is_none() {
            return put_cstr(out, &req.client_name, "client name");
        }
        put_fixed_name(out, &req.client_name, "client name")?;
        let (app, natnet) = req.client_versions.unwrap_or_default();
        out.extend_from_slice(&app.to_bytes());
        out.extend_from_slice(&natnet.to_bytes());
        if let Some(opts) = &req.options {
            debug_assert_eq!(out.len() - start, CONNECT_OPTIONS_AT);
            out.push(u8::from(opts.subscribed_data_only));
            out.extend_from_slice(&opts.bitstream_version.to_bytes());
            // Pad to NatNetClient.py's 270-byte buffer, plus the NUL it appends.
            out.resize(start + CONNECT_PAYLOAD_LEN, 0);
        }
        Ok(())
    })
}

/// A message that has no payload; NatNetClient.py still appends one NUL after a zero size.
fn empty_request(out: &mut Vec<u8>, id: MessageId) -> Result<(), EncodeError> {
    datagram(out, id, |_| Ok(()))?;
    out.push(0);
    Ok(())
}

/// NAT_KEEPALIVE, as NatNetClient.py sends it (size 0, one NUL).
pub fn encode_keep_alive(out: &mut Vec<u8>) -> Result<(), EncodeError> {
    empty_request(out, MessageId::KeepAlive)
}

/// NAT_REQUEST_MODELDEF, as NatNetClient.py sends it (size 0, one NUL).
pub fn encode_request_model_def(out: &mut Vec<u8>) -> Result<(), EncodeError> {
    empty_request(out, MessageId::RequestModelDef)
}

/// NAT_REQUEST_FRAMEOFDATA, as NatNetClient.py sends it (size 0, one NUL).
pub fn encode_request_frame(out: &mut Vec<u8>) -> Result<(), EncodeError> {
    empty_request(out, MessageId::RequestFrameOfData)
}

/// NAT_UNRECOGNIZED_REQUEST, the server's answer to a message it does not know.
pub fn encode_unrecognized_request(out: &mut Vec<u8>) -> Result<(), EncodeError> {
    datagram(out, MessageId::UnrecognizedRequest, |_| Ok(()))
}

/// NAT_REQUEST with a command string, e.g. `"Bitstream,4.1"` or `"TimelinePlay"`.
pub fn encode_request(command: &str, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    datagram(out, MessageId::Request, |out| {
        put_cstr(out, command, "command")
    })
}

/// NAT_RESPONSE: a 4-byte result code, or a NUL-terminated text.
pub fn encode_response(response: &Response, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    datagram(out, MessageId::Response, |out| match response {
        Response::Code(code) => {
            put_i32(out, *code);
            Ok(())
        }
        Response::Text(text) => put_cstr(out, text, "response text"),
    })
}

/// NAT_MESSAGESTRING: a NUL-terminated text from the server.
pub fn encode_message_string(text: &str, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    datagram(out, MessageId::MessageString, |out| {
        put_cstr(out, text, "message")
    })
}
