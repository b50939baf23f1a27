//! Gains-database lookup speed: one weighted-Gaussian interpolation over the shipped database
//! (target ≤ 50 µs, issue 5), and building the interpolator (load + leave-one-out bandwidth
//! choice). `cargo bench -p parcelgcs-airframe --bench gains`.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use parcelgcs_airframe::gains::{GainsDb, Interpolator, Morphology, default_database_path};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let db = GainsDb::open_read_only(&default_database_path()).unwrap();
    let rows = db.tuned().unwrap();
    let ip = Interpolator::new(&rows).unwrap();
    let query = Morphology {
        mass_kg: 2.7,
        ixx_kg_m2: 0.072,
        iyy_kg_m2: 0.106,
        modules: 6,
    };
    c.bench_function("gains lookup (shipped database)", |b| {
        b.iter(|| ip.lookup(black_box(&query)).unwrap())
    });
    c.bench_function("interpolator build (leave-one-out bandwidth)", |b| {
        b.iter(|| Interpolator::new(black_box(&rows)).unwrap())
    });
    c.bench_function("database read (all rows)", |b| {
        b.iter(|| {
            GainsDb::open_read_only(&default_database_path())
                .unwrap()
                .tuned()
                .unwrap()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
