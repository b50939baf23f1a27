//! Real-time factor of the lockstep simulator: an 8-module box drone holding position at 1 kHz
//! physics (500 Hz IMU/rate loop, 250 Hz attitude, 100 Hz position, 60 Hz mocap), and the
//! physics alone. Each iteration simulates 0.1 s; the real-time factor is 0.1 s divided by the
//! time per iteration (the target is ≥ 1000× on one core).
//!
//! Run: `cargo bench -p parcelgcs-sim --bench lockstep`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use parcelgcs_sim::dynamics::{Airframe, Environment, Physics};
use parcelgcs_sim::fixtures::box8;
use parcelgcs_sim::wind::WindConfig;
use parcelgcs_sim::{FlightMode, Sim, SimConfig};
use std::hint::black_box;
use std::time::Instant;

const SIM_SECONDS_PER_ITER: f64 = 0.1;

fn hovering_box8(wind: bool) -> Sim {
    let mut config = SimConfig::default();
    if wind {
        config.environment.wind = WindConfig::paper_outdoor_day();
    }
    let mut sim = Sim::new(&box8(), config).unwrap();
    assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
    sim.arm().unwrap();
    sim.takeoff(Some(2.0)).unwrap();
    assert!(sim.run_until(15.0, |s| s.status().mode == FlightMode::Hold));
    sim
}

/// This thread's CPU time, seconds (Linux `/proc/thread-self/schedstat`, first field: ns spent on
/// a CPU, current to within a scheduler tick). Unlike wall time it does not count the time other
/// processes held the core, so on a shared machine it is the honest measure of one core's
/// throughput.
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn report(name: &str, mut f: impl FnMut()) {
    // A plain table next to criterion's statistics. Wall time: the best of 15 runs of 2 simulated
    // seconds (the run least disturbed by other processes). CPU time: over 200 simulated seconds,
    // long enough for the scheduler-tick granularity of the counter not to matter.
    let iters = (2.0 / SIM_SECONDS_PER_ITER) as u32;
    let mut best = f64::INFINITY;
    for _ in 0..15 {
        let t0 = Instant::now();
        for _ in 0..iters {
            f();
        }
        best = best.min(t0.elapsed().as_secs_f64());
    }
    let cpu = thread_cpu_s().and_then(|c0| {
        for _ in 0..(200.0 / SIM_SECONDS_PER_ITER) as u32 {
            f();
        }
        thread_cpu_s().map(|c1| c1 - c0)
    });
    let cpu = match cpu {
        Some(c) if c > 0.0 => format!("{:>6.0}x per CPU-second", 200.0 / c),
        _ => "CPU time unavailable".to_string(),
    };
    println!(
        "{name:<36} best {:>6.0}x real time (wall), {cpu}",
        2.0 / best
    );
}

fn bench(c: &mut Criterion) {
    let mut sim = hovering_box8(false);
    report("lockstep box8 hover, calm, 1 kHz", || {
        sim.step(SIM_SECONDS_PER_ITER)
    });
    let mut windy = hovering_box8(true);
    report("lockstep box8 hover, gusts, 1 kHz", || {
        windy.step(SIM_SECONDS_PER_ITER)
    });
    let af = Airframe::from_drone(&box8()).unwrap();
    let mut phys = Physics::on_ground(af.clone(), Environment::default(), 1);
    let u = vec![af.hover_command(parcelgcs_sim::math::ONE_G); 8];
    report("physics only box8, 1 kHz RK4", || {
        for _ in 0..100 {
            phys.step(0.001, &u);
        }
    });

    let mut g = c.benchmark_group("lockstep");
    g.bench_function("box8_hover_0.1s_sim", |b| {
        b.iter(|| sim.step(black_box(SIM_SECONDS_PER_ITER)))
    });
    g.bench_function("box8_hover_gusts_0.1s_sim", |b| {
        b.iter(|| windy.step(black_box(SIM_SECONDS_PER_ITER)))
    });
    g.bench_function("physics_box8_100_steps", |b| {
        b.iter(|| {
            for _ in 0..100 {
                phys.step(black_box(0.001), &u);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
