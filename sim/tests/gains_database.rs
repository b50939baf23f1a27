//! The shipped gains database (airframe/data/gains.sqlite): it covers the paper's Table 1
//! parcels with stable gains, a rebuild of some of its grid points reproduces their rows
//! exactly, the interpolation predicts held-out grid points within the stated error, and
//! Python's sqlite3 reads the same file and the same numbers.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use parcelgcs_airframe::gains::{
    Entry, GainsDb, Interpolator, ParcelKey, SCHEMA_VERSION, default_database_path, grid,
};
use parcelgcs_airframe::{Catalog, Platform};
use parcelgcs_sim::tune::database::{BuildConfig, build};
use std::sync::atomic::AtomicBool;

fn shipped() -> GainsDb {
    GainsDb::open_read_only(&default_database_path()).expect("the default database ships")
}

#[test]
fn the_shipped_database_covers_the_whole_grid_and_every_table_1_parcel_is_tuned_and_stable() {
    let db = shipped();
    let entries = db.entries().unwrap();
    let keys: Vec<ParcelKey> = entries.iter().map(Entry::key).collect();
    let mut grid = grid::default_grid();
    grid.sort();
    assert_eq!(keys, grid, "one row per grid point");
    for p in Platform::ALL {
        let (l, w, h, m) = p.dimensions();
        let k = ParcelKey::from_m_kg(l, w, h, m);
        let row = entries.iter().find(|e| e.key() == k).unwrap();
        match row {
            Entry::Tuned(r) => assert!(r.validation.stable, "platform {}: {r:?}", p.name()),
            other => panic!("platform {} is not tuned: {other:?}", p.name()),
        }
    }
    let tuned = db.tuned().unwrap();
    let stable = tuned.iter().filter(|r| r.validation.stable).count();
    println!(
        "{} rows, {} tuned, {} stable",
        entries.len(),
        tuned.len(),
        stable
    );
    assert!(
        tuned.len() >= 150,
        "most of the grid is flyable: {}",
        tuned.len()
    );
}

#[test]
fn rebuilding_grid_points_reproduces_the_shipped_rows_exactly() {
    let db = shipped();
    let all = db.entries().unwrap();
    // Table 1's A and D, a small light parcel, a large heavy one and whatever the first
    // untuned one is.
    let mut pick: Vec<ParcelKey> = vec![
        ParcelKey::from_m_kg(0.5, 0.5, 0.08, 0.42),
        ParcelKey::from_m_kg(1.0, 0.25, 0.08, 0.76),
        ParcelKey::from_m_kg(0.3, 0.25, 0.08, 0.2),
        ParcelKey::from_m_kg(1.0, 0.75, 0.4, 1.2),
    ];
    if let Some(e) = all.iter().find(|e| !matches!(e, Entry::Tuned(_))) {
        pick.push(e.key());
    }
    let cfg = BuildConfig {
        threads: 2,
        ..BuildConfig::default_with(Catalog::default_catalog().unwrap())
    };
    let mut fresh = GainsDb::in_memory().unwrap();
    build(&mut fresh, &pick, &cfg, &AtomicBool::new(false), |_| {}).unwrap();
    for e in fresh.entries().unwrap() {
        let old = all.iter().find(|o| o.key() == e.key()).unwrap();
        assert_eq!(&e, old, "row {:?} rebuilt differently", e.key());
    }
}

#[test]
fn interpolated_gains_at_held_out_grid_points_are_within_the_stated_error() {
    let rows = shipped().tuned().unwrap();
    let ip = Interpolator::new(&rows).unwrap();
    let mut errs: Vec<f64> = ip
        .held_out_errors()
        .into_iter()
        .flat_map(|(r, p)| [r, p])
        .collect();
    errs.sort_by(f64::total_cmp);
    let q = |f: f64| errs[((errs.len() - 1) as f64 * f).round() as usize];
    println!(
        "held-out P error over {} rows: median {:.1} %, 90th {:.1} %, max {:.1} %, bandwidth {}",
        ip.rows(),
        q(0.5) * 100.0,
        q(0.9) * 100.0,
        q(1.0) * 100.0,
        ip.bandwidth()
    );
    // The stated error (airframe/src/gains/interp.rs): median ≤ 5 %, 90 % of points ≤ 15 %.
    assert!(q(0.5) <= 0.05, "median {}", q(0.5));
    assert!(q(0.9) <= 0.15, "90th percentile {}", q(0.9));
}

#[test]
fn pythons_sqlite3_reads_the_same_file_and_the_same_numbers() {
    let py = concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/python/read_gains.py");
    let out = std::process::Command::new(py)
        .arg(script)
        .arg(default_database_path())
        .output()
        .expect("the venv's python runs (tests/python/setup.sh)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["user_version"], SCHEMA_VERSION);
    assert_eq!(v["meta"]["schema_version"], SCHEMA_VERSION.to_string());
    assert_eq!(v["integrity"], "ok");
    let ours = shipped().tuned().unwrap();
    let theirs = v["tuned"].as_array().unwrap();
    assert_eq!(ours.len(), theirs.len());
    for (r, t) in ours.iter().zip(theirs) {
        let k = &r.key;
        assert_eq!(t[0], k.length_mm);
        assert_eq!(t[3], k.mass_g);
        assert_eq!(t[4], r.morphology.modules);
        // SQLite REAL is an IEEE double both sides: the script sends the bit patterns.
        assert_eq!(t[5].as_u64().unwrap(), r.roll.p.to_bits());
        assert_eq!(t[6].as_u64().unwrap(), r.roll.i.to_bits());
        assert_eq!(t[7].as_u64().unwrap(), r.roll.d.to_bits());
        assert_eq!(t[8].as_u64().unwrap(), r.pitch.p.to_bits());
        assert_eq!(t[9].as_i64().unwrap() == 1, r.validation.stable);
    }
}
