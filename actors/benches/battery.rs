//! The battery actor's path at 127 modules × 10 Hz (the 128: DroneCAN node ids run
//! 1..=127, so 127 boards is a full bus): SLCAN bytes → SLCAN decoder → DroneCAN
//! reassembler → BatteryInfo / NodeStatus decode → safety policy → bus publish, plus the 10 Hz
//! tick, exactly what one turn of the actor's loop does per frame, timed on one thread.
//!
//! The traffic is one simulated minute (or one second without `--bench`) of every module sending
//! BatteryInfo at 10 Hz (six frames each) and NodeStatus at 1 Hz, prepared beforehand as the
//! SLCAN bytes an adapter would deliver. The CPU share is the processing time over the simulated
//! time: the issue asks for at most 1 % of a core.
//!
//! Run: `cargo bench -p parcelgcs-actors --bench battery` (prints a table).

use std::time::{Duration, Instant};

use parcelgcs_actors::battery::input_of;
use parcelgcs_actors::battery::policy::{Input, Policy};
use parcelgcs_actors::bus::{BatteryModule, SafetyEvent};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_config::{BatteryConfig, BatteryModuleConfig};
use parcelgcs_protocols::dronecan::{
    BatteryInfo, BatteryStatusFlags, Health, Message, Mode, NodeStatus, Reassembler,
    ReassemblerConfig, known_signature,
};
use parcelgcs_protocols::slcan::{self, SlcanDecoder, SlcanMessage};

const RATE_HZ: u64 = 10;

fn config(modules: u8) -> BatteryConfig {
    let module = (0..modules)
        .map(|i| BatteryModuleConfig {
            node_id: i + 1,
            motor: u32::from(i) + 1,
            belt: u32::from(i) / 2 + 1,
            mavlink_battery_id: None,
        })
        .collect();
    BatteryConfig::new(
        "socketcan:can0".parse().unwrap_or_else(|e| panic!("{e}")),
        module,
    )
}

/// (time of the chunk, SLCAN bytes of one 100 ms round of every module).
fn traffic(modules: u8, seconds: u64) -> Vec<(u64, Vec<u8>)> {
    let mut out = Vec::new();
    for round in 0..seconds * RATE_HZ {
        let mut bytes = Vec::new();
        for node in 1..=modules {
            let soc = 90 - (round / 60) as u8 % 60;
            let b = BatteryInfo {
                temperature_k: 303.0,
                voltage_v: 15.6 - round as f32 * 0.0005,
                current_a: 20.0,
                average_power_10sec_w: 312.0,
                remaining_capacity_wh: 60.0,
                full_charge_capacity_wh: 77.0,
                hours_to_full_charge_h: 0.0,
                status_flags: BatteryStatusFlags::IN_USE,
                state_of_health_pct: 100,
                state_of_charge_pct: soc,
                state_of_charge_pct_stdev: 2,
                battery_id: 0,
                model_instance_id: u32::from(node),
                model_name: b"bench 4S 5200".to_vec(),
            };
            let tid = (round % 32) as u8;
            let frames = Message::BatteryInfo(b)
                .to_frames(16, node, tid)
                .unwrap_or_else(|e| panic!("{e}"));
            for f in frames {
                slcan::encode_frame(&f, &mut bytes);
            }
            if round % RATE_HZ == 0 {
                let n = NodeStatus {
                    uptime_sec: (round / RATE_HZ) as u32,
                    health: Health::Ok,
                    mode: Mode::Operational,
                    sub_mode: 0,
                    vendor_specific_status_code: 0,
                };
                for f in Message::NodeStatus(n)
                    .to_frames(31, node, tid)
                    .unwrap_or_else(|e| panic!("{e}"))
                {
                    slcan::encode_frame(&f, &mut bytes);
                }
            }
        }
        out.push((round * 1_000_000_000 / RATE_HZ, bytes));
    }
    out
}

struct Run {
    frames: u64,
    transfers: u64,
    published: u64,
    took: Duration,
}

fn run(modules: u8, chunks: &[(u64, Vec<u8>)], subscribed: bool) -> Run {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    // A subscriber as the loggers hold one; drained after the timed part.
    let mut sub = subscribed.then(|| (bus.subscribe_all(), bus.subscribe::<BatteryModule>()));
    let _events = bus.subscribe::<SafetyEvent>();
    let mut policy = Policy::from_config(&config(modules));
    let mut dec = SlcanDecoder::new();
    let mut r = Reassembler::new(ReassemblerConfig::default(), known_signature);
    let (mut frames, mut transfers, mut published) = (0u64, 0u64, 0u64);
    let start = Instant::now();
    for (now, bytes) in chunks {
        let now = *now;
        // The adapter delivers a round in reads of up to 4 KiB, as the actor reads them.
        for piece in bytes.chunks(4096) {
            for item in dec.feed(piece) {
                let Ok(SlcanMessage::Frame { frame, .. }) = item else {
                    continue;
                };
                frames += 1;
                let Ok(Some(t)) = r.push(&frame, Duration::from_nanos(now)) else {
                    continue;
                };
                transfers += 1;
                let Ok(Some(m)) = Message::decode(&t) else {
                    continue;
                };
                let out = policy.step(input_of(t.id.source_node_id, m), now);
                for m in out.modules {
                    bus.publish(m);
                    published += 1;
                }
                for e in out.events {
                    bus.publish(e);
                }
            }
        }
        r.expire(Duration::from_nanos(now));
        let out = policy.step(Input::Tick, now);
        for m in out.modules {
            bus.publish(m);
        }
        if let Some((all, typed)) = sub.as_mut() {
            // What a logger would do between our turns (not timed separately: it is another
            // task's CPU, but it shares the core).
            while all.try_recv().is_some() {}
            while typed.try_recv().is_some() {}
        }
    }
    Run {
        frames,
        transfers,
        published,
        took: start.elapsed(),
    }
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let seconds = if full { 60 } else { 1 };
    println!(
        "battery actor path, {seconds} s of simulated traffic per row{}",
        if full {
            ""
        } else {
            " (quick run; pass --bench for 60 s)"
        }
    );
    println!(
        "{:>8} {:>7} {:>11} {:>10} {:>10} {:>14} {:>10}",
        "modules", "rate", "subscriber", "frames/s", "xfers/s", "us per sim s", "CPU %"
    );
    for modules in [16u8, 127] {
        let chunks = traffic(modules, seconds);
        for subscribed in [false, true] {
            // Warm-up, then the measured run.
            run(modules, &chunks, subscribed);
            let r = run(modules, &chunks, subscribed);
            let per_sim_s = r.took.as_secs_f64() / seconds as f64;
            println!(
                "{:>8} {:>5}Hz {:>11} {:>10} {:>10} {:>14.0} {:>9.3}%",
                modules,
                RATE_HZ,
                if subscribed { "firehose" } else { "none" },
                r.frames / seconds,
                r.transfers / seconds,
                per_sim_s * 1e6,
                per_sim_s * 100.0,
            );
            assert_eq!(
                r.published,
                u64::from(modules) * RATE_HZ * seconds,
                "every BatteryInfo published one module state"
            );
        }
    }
}
