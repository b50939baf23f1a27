//! The gains-database build: for every parcel of a grid, plan the drone (the airframe planner),
//! tune roll and pitch on the rig, validate the gains in the full simulator, and write the row.
//!
//! Parallel on std threads (one worker per core by default): workers take grid points from a
//! shared counter and send finished rows over a bounded channel to the calling thread, the only
//! one that writes the file. Each row is committed on its own, so an interrupted build keeps
//! every finished row; a new build over the same file skips the grid points it already has
//! (resumable). Every step is deterministic (seeded simulator, no wall clock), so a rebuild gives
//! identical rows whatever the thread count or the order the workers finish in.

use crate::tune::tune_drone;
use crate::tune::validate::{ValidationConfig, validate};
use crate::tune::zn::{SearchConfig, ZnRule};
use parcelgcs_airframe::gains::{
    AxisGains, Entry, GainsDb, Morphology, ParcelKey, StoreError, TunedRecord, ValidationFigures,
};
use parcelgcs_airframe::{Catalog, PlanSettings, plan};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

/// How the build runs.
#[derive(Debug, Clone)]
pub struct BuildConfig {
    pub rule: ZnRule,
    /// Worker threads (at least 1).
    pub threads: usize,
    pub search: SearchConfig,
    pub validation: ValidationConfig,
    pub catalog: Catalog,
    pub plan_settings: PlanSettings,
}

impl BuildConfig {
    /// The default database's settings: classic ZN, the default catalog and planner settings,
    /// one worker per available core.
    pub fn default_with(catalog: Catalog) -> Self {
        Self {
            rule: ZnRule::Classic,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            search: SearchConfig::default(),
            validation: ValidationConfig::default(),
            catalog,
            plan_settings: PlanSettings::default(),
        }
    }
}

/// One finished grid point, for a progress display.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// Rows written by this run so far.
    pub done: usize,
    /// Rows this run has to write.
    pub todo: usize,
    /// Grid points skipped because the file already had them.
    pub skipped: usize,
    pub entry: Entry,
}

/// What a build did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BuildSummary {
    pub written: usize,
    pub skipped: usize,
    pub tuned: usize,
    pub failed: usize,
    /// True if `stop` ended the build before the grid was complete.
    pub interrupted: bool,
}

/// Plan, tune and validate one parcel; failures become rows too (so a resumed build does not
/// retry them forever).
pub fn tune_parcel(key: ParcelKey, cfg: &BuildConfig) -> Entry {
    let plan = match plan(&key.parcel(), &cfg.catalog, &cfg.plan_settings) {
        Ok(p) => p,
        Err(e) => {
            return Entry::Unplannable {
                key,
                reason: e.to_string(),
            };
        }
    };
    let drone = plan.drone();
    let tune = match tune_drone(&drone, cfg.rule, &cfg.search) {
        Ok(t) => t,
        Err(e) => {
            return Entry::Untunable {
                key,
                reason: e.to_string(),
            };
        }
    };
    let v = match validate(&drone, &tune.roll.gains, &tune.pitch.gains, &cfg.validation) {
        Ok(v) => v,
        Err(e) => {
            return Entry::Untunable {
                key,
                reason: format!("validation: {e}"),
            };
        }
    };
    let axis = |a: &crate::tune::AxisTune| AxisGains {
        ku: a.ku,
        tu_s: a.tu_s,
        p: a.gains.p,
        i: a.gains.i,
        d: a.gains.d,
    };
    Entry::Tuned(TunedRecord {
        key,
        morphology: Morphology::of(&drone),
        rule: cfg.rule.name().to_string(),
        roll: axis(&tune.roll),
        pitch: axis(&tune.pitch),
        validation: ValidationFigures {
            roll_overshoot_pct: v.roll_step.overshoot_pct,
            roll_settling_s: v.roll_step.settling_s,
            pitch_overshoot_pct: v.pitch_step.overshoot_pct,
            pitch_settling_s: v.pitch_step.settling_s,
            kick_peak_tilt_deg: v.disturbance.peak_tilt_deg,
            kick_settling_s: v.disturbance.settling_s,
            kick_max_position_error_m: v.disturbance.max_position_error_m,
            stable: v.stable,
        },
    })
}

/// Build (or resume) the database `db` over `grid`. `stop` ends the build early (workers finish
/// the parcel in hand; those rows are still written). `progress` is called after every row.
pub fn build(
    db: &mut GainsDb,
    grid: &[ParcelKey],
    cfg: &BuildConfig,
    stop: &AtomicBool,
    mut progress: impl FnMut(&Progress),
) -> Result<BuildSummary, StoreError> {
    let mut todo = Vec::new();
    let mut skipped = 0;
    for k in grid {
        if db.contains(k)? {
            skipped += 1;
        } else {
            todo.push(*k);
        }
    }
    db.set_meta("rule", cfg.rule.name())?;
    db.set_meta("grid_points", &grid.len().to_string())?;
    db.set_meta(
        "built_by",
        "parcelgcs-sim tune::database (ZN on the one-axis rig, validated in the lockstep sim)",
    )?;
    let next = AtomicUsize::new(0);
    let threads = cfg.threads.max(1).min(todo.len().max(1));
    let mut summary = BuildSummary {
        written: 0,
        skipped,
        tuned: 0,
        failed: 0,
        interrupted: false,
    };
    let mut write_error = None;
    std::thread::scope(|s| {
        let (tx, rx) = mpsc::sync_channel::<Entry>(threads * 2);
        for _ in 0..threads {
            let tx = tx.clone();
            let (next, todo) = (&next, &todo);
            s.spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(key) = todo.get(i) else { break };
                    if tx.send(tune_parcel(*key, cfg)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for entry in rx {
            if write_error.is_some() {
                continue;
            }
            if let Err(e) = db.put(&entry) {
                // Stop the workers; drain what they are finishing.
                stop.store(true, Ordering::SeqCst);
                write_error = Some(e);
                continue;
            }
            summary.written += 1;
            match entry {
                Entry::Tuned(_) => summary.tuned += 1,
                _ => summary.failed += 1,
            }
            progress(&Progress {
                done: summary.written,
                todo: todo.len(),
                skipped,
                entry,
            });
        }
    });
    if let Some(e) = write_error {
        return Err(e);
    }
    summary.interrupted = summary.written < todo.len();
    if !summary.interrupted {
        db.finish()?;
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_grid() -> Vec<ParcelKey> {
        vec![
            ParcelKey::from_m_kg(0.5, 0.5, 0.08, 0.42),
            ParcelKey::from_m_kg(1.0, 0.25, 0.08, 0.76),
            ParcelKey::from_m_kg(0.3, 0.25, 0.15, 0.2),
            ParcelKey::from_m_kg(0.75, 0.5, 0.25, 1.2),
        ]
    }

    #[test]
    fn an_interrupted_build_resumes_to_the_same_rows_as_an_uninterrupted_one() {
        let cfg = BuildConfig {
            threads: 2,
            ..BuildConfig::default_with(Catalog::default_catalog().unwrap())
        };
        let grid = small_grid();
        let mut whole = GainsDb::in_memory().unwrap();
        let never = AtomicBool::new(false);
        let s = build(&mut whole, &grid, &cfg, &never, |_| {}).unwrap();
        assert_eq!((s.written, s.skipped, s.interrupted), (4, 0, false));

        // A build killed after two rows leaves exactly those rows (each is its own
        // transaction): the same as a build over the first two grid points.
        let mut part = GainsDb::in_memory().unwrap();
        let s1 = build(&mut part, &grid[..2], &cfg, &never, |_| {}).unwrap();
        assert_eq!(s1.written, 2);
        let mut seen = Vec::new();
        let s2 = build(&mut part, &grid, &cfg, &never, |p| seen.push(p.entry.key())).unwrap();
        assert_eq!((s2.skipped, s2.written, s2.interrupted), (2, 2, false));
        assert_eq!(seen.len(), 2);
        assert!(
            seen.iter().all(|k| grid[2..].contains(k)),
            "only the missing rows are tuned"
        );
        assert_eq!(part.entries().unwrap(), whole.entries().unwrap());
    }

    #[test]
    fn a_raised_stop_flag_ends_the_build_early_and_reports_it() {
        let cfg = BuildConfig {
            threads: 1,
            ..BuildConfig::default_with(Catalog::default_catalog().unwrap())
        };
        let mut db = GainsDb::in_memory().unwrap();
        let stop = AtomicBool::new(true);
        let s = build(&mut db, &small_grid(), &cfg, &stop, |_| {}).unwrap();
        assert_eq!((s.written, s.interrupted), (0, true));
        assert!(db.entries().unwrap().is_empty());
    }
}
