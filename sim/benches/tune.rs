//! Autotuning speed: one morphology (roll + pitch, ZN search on the rig) per iteration, for the
//! paper's platforms A and C and the 8-module box; target ≤ 2 s each (issue 5). Also one full-sim
//! validation, and — once, timed, printed as a table row before criterion runs, because ten
//! samples of it would take minutes — the whole default database (216 parcels: plan, tune,
//! validate, write) on 2 threads into a temporary file; target ≤ 5 min for 200 parcels on 2
//! cores. `cargo bench -p parcelgcs-sim --bench tune`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use parcelgcs_airframe::gains::GainsDb;
use parcelgcs_airframe::gains::grid::default_grid;
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_sim::fixtures::box8;
use parcelgcs_sim::tune::database::{BuildConfig, build};
use parcelgcs_sim::tune::tune_drone;
use parcelgcs_sim::tune::validate::{ValidationConfig, validate};
use parcelgcs_sim::tune::zn::{SearchConfig, ZnRule};
use std::hint::black_box;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

fn database_build_once() {
    let dir = std::env::temp_dir().join(format!("tune-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("gains.sqlite");
    let _ = std::fs::remove_file(&path);
    let mut db = GainsDb::open(&path).unwrap();
    let cfg = BuildConfig {
        threads: 2,
        ..BuildConfig::default_with(Catalog::default_catalog().unwrap())
    };
    let grid = default_grid();
    let t0 = Instant::now();
    let s = build(&mut db, &grid, &cfg, &AtomicBool::new(false), |_| {}).unwrap();
    let secs = t0.elapsed().as_secs_f64();
    println!("database build: parcels threads seconds per_parcel_ms tuned");
    println!(
        "database build: {} 2 {secs:.2} {:.1} {}",
        grid.len(),
        secs * 1000.0 / grid.len() as f64,
        s.tuned
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn bench(c: &mut Criterion) {
    database_build_once();
    let catalog = Catalog::default_catalog().unwrap();
    let drones = [
        (
            "platform A",
            plan(&Platform::A.parcel(), &catalog, &PlanSettings::default())
                .unwrap()
                .drone(),
        ),
        (
            "platform C",
            plan(&Platform::C.parcel(), &catalog, &PlanSettings::default())
                .unwrap()
                .drone(),
        ),
        ("box8", box8()),
    ];
    let mut g = c.benchmark_group("tune roll+pitch");
    g.sample_size(10);
    for (name, d) in &drones {
        g.bench_function(*name, |b| {
            b.iter(|| tune_drone(black_box(d), ZnRule::Classic, &SearchConfig::default()).unwrap())
        });
    }
    g.finish();
    let (_, d) = &drones[0];
    let t = tune_drone(d, ZnRule::Classic, &SearchConfig::default()).unwrap();
    let mut g = c.benchmark_group("validate");
    g.sample_size(10);
    g.bench_function("platform A classic", |b| {
        b.iter(|| {
            validate(
                d,
                &t.roll.gains,
                &t.pitch.gains,
                &ValidationConfig::default(),
            )
            .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
