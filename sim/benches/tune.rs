//! Autotuning speed: one morphology (roll + pitch, ZN search on the rig) per iteration, for the
//! paper's platforms A and C and the 8-module box; target ≤ 2 s each (issue 5). Also one full-sim
//! validation. `cargo bench -p parcelgcs-sim --bench tune`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_sim::fixtures::box8;
use parcelgcs_sim::tune::tune_drone;
use parcelgcs_sim::tune::validate::{ValidationConfig, validate};
use parcelgcs_sim::tune::zn::{SearchConfig, ZnRule};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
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
