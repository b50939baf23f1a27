//! RTCM3 throughput and latency benchmarks (criterion).
//!
//! - `framer/stream`: bytes per second through [`Framer`] for a realistic base-station epoch
//!   (1005 + MSM7 of four constellations + 1230), pushed in 64-byte reads as from a serial port,
//!   and the same stream with garbage between frames.
//! - `fragment/<size>`: one frame cut into GPS_RTCM_DATA messages (180, 181, 360, 720, 1029 bytes).
//! - `relay/byte_in_to_gps_rtcm_data_out`: the relay's whole sans-IO path for one frame, from the
//!   last byte pushed into the framer to the last GPS_RTCM_DATA message serialised as MAVLink v2:
//!   the part of the "RTCM byte in to GPS_RTCM_DATA out" latency that this crate owns.
//!
//! After criterion's report, the relay path is also timed frame by frame and its p50/p99/p99.9/max
//! printed as a table (criterion reports means, the relay's target is a p99).
//!
//! Run: `cargo bench -p parcelgcs-protocols --bench rtcm`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group};
use mavlink::dialects::common::MavMessage;
use parcelgcs_protocols::rtcm::gps_rtcm::Fragmenter;
use parcelgcs_protocols::rtcm::messages::{Msm, MsmCell, MsmSatellite, StationArp};
use parcelgcs_protocols::rtcm::{Constellation, Framer, encode_frame};

/// An MSM7 of `nsat` satellites on two signals: about 320 bytes for 12 satellites, the size a
/// u-blox F9P base sends.
fn msm7(constellation: Constellation, nsat: u8, signals: [u8; 2]) -> Vec<u8> {
    let satellites: Vec<MsmSatellite> = (0..nsat)
        .map(|i| MsmSatellite {
            id: 1 + 2 * i,
            rough_range_ms: 70 + i,
            extended_info: 0,
            rough_range_mod_ms: 512,
            rough_phase_range_rate: -100 + i16::from(i),
        })
        .collect();
    let cells = satellites
        .iter()
        .flat_map(|s| {
            signals.iter().map(move |&signal| MsmCell {
                satellite: s.id,
                signal,
                fine_pseudorange: 1000,
                fine_phase_range: -2000,
                lock_time: 600,
                half_cycle: false,
                cnr: 700,
                fine_phase_range_rate: 5,
            })
        })
        .collect();
    let body = Msm {
        constellation,
        level: 7,
        station_id: 1,
        epoch_time: 1000,
        multiple_message: true,
        iods: 0,
        clock_steering: 0,
        external_clock: 0,
        smoothing: false,
        smoothing_interval: 0,
        satellites,
        signals: signals.to_vec(),
        cells,
    }
    .encode()
    .unwrap_or_default();
    encode_frame(&body).unwrap_or_default()
}

fn epoch() -> Vec<u8> {
    let arp = StationArp {
        station_id: 1,
        itrf_year: 0,
        gps: true,
        glonass: true,
        galileo: true,
        non_physical: false,
        single_receiver_oscillator: true,
        quarter_cycle: 0,
        ecef_m: [4_027_893.671_9, 307_045.906_4, 4_919_475.170_4],
        antenna_height_m: None,
    };
    let mut out = encode_frame(&arp.encode().unwrap_or_default()).unwrap_or_default();
    out.extend(msm7(Constellation::Gps, 12, [2, 15]));
    out.extend(msm7(Constellation::Glonass, 8, [2, 8]));
    out.extend(msm7(Constellation::Galileo, 10, [2, 15]));
    out.extend(msm7(Constellation::Beidou, 12, [2, 14]));
    // 1230 of station 2003 with no biases: number 0x4CE, station 0x7D3, then zero bits.
    out.extend(encode_frame(&[0x4C, 0xE7, 0xD3, 0x00]).unwrap_or_default());
    out
}

fn bench_framer(c: &mut Criterion) {
    let clean: Vec<u8> = epoch().repeat(20);
    let mut dirty = Vec::new();
    for (i, chunk) in epoch().repeat(20).chunks(97).enumerate() {
        dirty.extend_from_slice(chunk);
        // garbage with a false preamble every few hundred bytes
        dirty.extend_from_slice(&[0xD3, (i % 4) as u8, 0x40, 0x55, 0xAA]);
    }
    let mut group = c.benchmark_group("framer");
    for (name, stream) in [("stream", &clean), ("stream_with_garbage", &dirty)] {
        group.throughput(Throughput::Bytes(stream.len() as u64));
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut framer = Framer::new();
                let mut frames = 0usize;
                for read in stream.chunks(64) {
                    framer.push(black_box(read));
                    while let Some(f) = framer.next_frame() {
                        frames += f.len();
                    }
                }
                black_box(frames)
            })
        });
    }
    group.finish();
}

fn bench_fragment(c: &mut Criterion) {
    let mut group = c.benchmark_group("fragment");
    for size in [180usize, 181, 360, 720, 1029] {
        let frame = vec![0xA5u8; size];
        let mut fragmenter = Fragmenter::new();
        group.bench_with_input(BenchmarkId::from_parameter(size), &frame, |b, frame| {
            b.iter(|| {
                let mut n = 0usize;
                for msg in fragmenter.fragment(black_box(frame)) {
                    n += usize::from(black_box(msg).len);
                }
                n
            })
        });
    }
    group.finish();
}

fn bench_relay(c: &mut Criterion) {
    // The largest frame of the epoch (GPS MSM7, ~320 bytes), split as it arrives: all but its last
    // byte are in the framer before the clock starts.
    let frame = msm7(Constellation::Gps, 12, [2, 15]);
    let (head, last) = frame.split_at(frame.len() - 1);
    let mut fragmenter = Fragmenter::new();
    let mut wire = Vec::with_capacity(1024);
    c.bench_function("relay/byte_in_to_gps_rtcm_data_out", |b| {
        b.iter_batched_ref(
            || {
                let mut framer = Framer::new();
                framer.push(head);
                framer
            },
            |framer| {
                framer.push(black_box(last));
                wire.clear();
                if let Some(f) = framer.next_frame() {
                    for (i, msg) in fragmenter.fragment(f.as_bytes()).enumerate() {
                        let header = mavlink::MavHeader {
                            system_id: 255,
                            component_id: 190,
                            sequence: i as u8,
                        };
                        let _ = mavlink::write_v2_msg(
                            &mut wire,
                            header,
                            &MavMessage::GPS_RTCM_DATA(msg),
                        );
                    }
                }
                black_box(wire.len())
            },
            criterion::BatchSize::SmallInput,
        )
    });
}

/// Criterion reports means; the relay's target is a p99, so the same path is also timed one frame
/// at a time and the percentiles printed as a table.
fn relay_percentiles() {
    use std::time::{Duration, Instant};
    let frame = msm7(Constellation::Gps, 12, [2, 15]);
    let (head, last) = frame.split_at(frame.len() - 1);
    let mut fragmenter = Fragmenter::new();
    let mut wire = Vec::with_capacity(1024);
    let mut framer = Framer::new();
    let mut samples: Vec<Duration> = Vec::with_capacity(100_000);
    for _ in 0..100_000 {
        framer.push(head);
        let t0 = Instant::now();
        framer.push(last);
        wire.clear();
        if let Some(f) = framer.next_frame() {
            for (i, msg) in fragmenter.fragment(f.as_bytes()).enumerate() {
                let header = mavlink::MavHeader {
                    system_id: 255,
                    component_id: 190,
                    sequence: i as u8,
                };
                let _ = mavlink::write_v2_msg(&mut wire, header, &MavMessage::GPS_RTCM_DATA(msg));
            }
        }
        black_box(wire.len());
        samples.push(t0.elapsed());
    }
    samples.sort();
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q) as usize];
    println!();
    println!(
        "relay path, last RTCM byte in -> last GPS_RTCM_DATA serialised ({}-byte frame, {} messages)",
        frame.len(),
        Fragmenter::message_count(frame.len())
    );
    println!("{:>10} {:>10} {:>10} {:>10}", "p50", "p99", "p99.9", "max");
    println!(
        "{:>10.2?} {:>10.2?} {:>10.2?} {:>10.2?}",
        at(0.5),
        at(0.99),
        at(0.999),
        at(1.0)
    );
}

criterion_group!(benches, bench_framer, bench_fragment, bench_relay);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    relay_percentiles();
}
