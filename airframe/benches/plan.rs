//! How long a whole plan takes: every candidate count, every split, the whole-drone inertia of
//! each, in both ratio modes (the target: ≤ 1 ms). Run with
//! `cargo bench -p parcelgcs-airframe --bench plan`.

use criterion::{Criterion, criterion_group, criterion_main};
use parcelgcs_airframe::{Catalog, Parcel, PlanSettings, Platform, RatioMode, plan};

fn bench_plan(c: &mut Criterion) {
    let Ok(catalog) = Catalog::default_catalog() else {
        return;
    };
    let cases = [
        ("platform_c", Platform::C.parcel()),
        ("platform_a", Platform::A.parcel()),
        // A big parcel with many candidates and splits: 2.0 x 1.0 m, 4 kg, 16-rotor limit.
        ("big_2.0x1.0_4kg", Parcel::uniform(2.0, 1.0, 0.2, 4.0)),
    ];
    for (name, parcel) in cases {
        c.bench_function(&format!("plan_both_modes/{name}"), |b| {
            b.iter(|| {
                for ratio in [RatioMode::Size, RatioMode::Inertia] {
                    let s = PlanSettings {
                        ratio,
                        rotor_limit: 16,
                        ..PlanSettings::default()
                    };
                    let p = plan(std::hint::black_box(&parcel), &catalog, &s);
                    std::hint::black_box(p.is_ok());
                }
            })
        });
    }
}

criterion_group!(benches, bench_plan);
criterion_main!(benches);
