//! NatNet codec speed: decoding a FRAMEOFDATA of 32 rigid bodies (issue 6 targets ≤ 2 µs),
//! and encoding it, as the Motive emulator does at up to 360 Hz.
//!
//! Run: `cargo bench -p parcelgcs-protocols --bench natnet`.

// The benchmark builds its own input; a failure to encode it is a bug to stop on.
#![allow(clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use parcelgcs_protocols::natnet::{
    self, FrameOfData, FrameParams, PrecisionTimestamp, RigidBody, Version,
};
use std::hint::black_box;

/// A Motive-like 4.1 frame: 32 tracked rigid bodies and nothing else, as parcelgcs streams it.
fn frame_32_bodies() -> FrameOfData {
    FrameOfData {
        frame_number: 1_000_000,
        rigid_bodies: (0..32)
            .map(|i| RigidBody {
                id: i + 1,
                position: [i as f32 * 0.1, 1.2, -0.3],
                orientation: [0.0, 0.383, 0.0, 0.924],
                mean_error: 0.0004,
                params: 1,
            })
            .collect(),
        timestamp_s: 3600.5,
        camera_mid_exposure_ticks: 36_005_000_000,
        camera_data_received_ticks: 36_005_040_000,
        transmit_ticks: 36_005_050_000,
        precision_timestamp: Some(PrecisionTimestamp::default()),
        params: FrameParams(0),
        ..Default::default()
    }
}

fn bench(c: &mut Criterion) {
    let frame = frame_32_bodies();
    let mut datagram = Vec::new();
    natnet::encode_frame(&frame, Version::V4_1, &mut datagram).expect("encodable");

    c.bench_function("natnet decode FRAMEOFDATA 4.1, 32 rigid bodies", |b| {
        b.iter(|| natnet::decode(black_box(&datagram), Version::V4_1))
    });

    let mut out = Vec::with_capacity(datagram.len());
    c.bench_function("natnet encode FRAMEOFDATA 4.1, 32 rigid bodies", |b| {
        b.iter(|| {
            out.clear();
            natnet::encode_frame(black_box(&frame), Version::V4_1, &mut out)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
