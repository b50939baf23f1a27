//! Decode throughput of the CAN path, in frames per second: what one core can take from a bus
//! full of power boards. Run with `cargo bench -p parcelgcs-protocols --bench dronecan`.
//!
//! The traffic is 128 modules each sending one BatteryInfo (a 5-frame transfer with a 5-byte
//! model name) and one NodeStatus (1 frame), their frames interleaved as on a bus, so every
//! multi-frame transfer shares the reassembler with 127 others in flight.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use parcelgcs_protocols::dronecan::{
    BatteryInfo, BatteryStatusFlags, CanFrame, Health, Message, Mode, NodeStatus, Reassembler,
    ReassemblerConfig, known_signature,
};
use parcelgcs_protocols::slcan::{self, SlcanDecoder, SlcanMessage};

const MODULES: u8 = 128;

fn bus_traffic() -> Vec<CanFrame> {
    let mut per_module = Vec::new();
    for i in 0..MODULES {
        let node = i % 127 + 1;
        let battery = BatteryInfo {
            temperature_k: 300.0,
            voltage_v: 15.2 + f32::from(i) * 0.01,
            current_a: 20.0,
            average_power_10sec_w: 300.0,
            remaining_capacity_wh: 40.0,
            full_charge_capacity_wh: 80.0,
            hours_to_full_charge_h: 0.0,
            status_flags: BatteryStatusFlags::IN_USE,
            state_of_health_pct: 98,
            state_of_charge_pct: 60,
            state_of_charge_pct_stdev: 2,
            battery_id: i,
            model_instance_id: u32::from(i),
            model_name: b"PG-4S".to_vec(),
        };
        let status = NodeStatus {
            uptime_sec: 1000,
            health: Health::Ok,
            mode: Mode::Operational,
            sub_mode: 0,
            vendor_specific_status_code: 0,
        };
        let mut frames = Message::BatteryInfo(battery)
            .to_frames(16, node, i % 32)
            .unwrap_or_default();
        frames.extend(
            Message::NodeStatus(status)
                .to_frames(20, node, i % 32)
                .unwrap_or_default(),
        );
        per_module.push(frames);
    }
    let mut out = Vec::new();
    for k in 0..6 {
        for frames in &per_module {
            if let Some(f) = frames.get(k) {
                out.push(*f);
            }
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let frames = bus_traffic();
    let mut group = c.benchmark_group("dronecan");
    group.throughput(Throughput::Elements(frames.len() as u64));

    group.bench_function("reassemble_and_decode", |b| {
        let mut r = Reassembler::new(ReassemblerConfig::default(), known_signature);
        let mut now = Duration::ZERO;
        b.iter(|| {
            let mut decoded = 0usize;
            for f in &frames {
                now += Duration::from_micros(10);
                if let Ok(Some(t)) = r.push(f, now)
                    && let Ok(Some(m)) = Message::decode(&t)
                {
                    black_box(&m);
                    decoded += 1;
                }
            }
            black_box(decoded)
        });
    });

    let mut text = Vec::new();
    for f in &frames {
        slcan::encode_frame(f, &mut text);
    }
    group.bench_function("slcan_then_reassemble_and_decode", |b| {
        let mut dec = SlcanDecoder::new();
        let mut r = Reassembler::new(ReassemblerConfig::default(), known_signature);
        let mut now = Duration::ZERO;
        b.iter(|| {
            let mut decoded = 0usize;
            for m in dec.feed(&text) {
                if let Ok(SlcanMessage::Frame { frame, .. }) = m {
                    now += Duration::from_micros(10);
                    if let Ok(Some(t)) = r.push(&frame, now)
                        && let Ok(Some(m)) = Message::decode(&t)
                    {
                        black_box(&m);
                        decoded += 1;
                    }
                }
            }
            black_box(decoded)
        });
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
