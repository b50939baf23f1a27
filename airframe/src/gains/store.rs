//! The gains database file: SQLite, one row per grid parcel, written one transaction per row so
//! that an interrupted build keeps every finished row and a resumed one skips them.
//!
//! Schema (version [`SCHEMA_VERSION`], held in SQLite's `PRAGMA user_version` and repeated in the
//! `meta` table for readers that do not know the pragma):
//!
//! ```sql
//! CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
//! CREATE TABLE parcels (
//!   length_mm INTEGER, width_mm INTEGER, height_mm INTEGER, mass_g INTEGER,
//!   status TEXT NOT NULL CHECK (status IN ('tuned', 'unplannable', 'untunable')),
//!   reason TEXT,                                   -- why not tuned
//!   drone_mass_kg REAL, ixx_kg_m2 REAL, iyy_kg_m2 REAL, modules INTEGER,
//!   rule TEXT,
//!   roll_ku REAL, roll_tu_s REAL, roll_p REAL, roll_i REAL, roll_d REAL,
//!   pitch_ku REAL, pitch_tu_s REAL, pitch_p REAL, pitch_i REAL, pitch_d REAL,
//!   roll_overshoot_pct REAL, roll_settling_s REAL,      -- NULL: did not settle
//!   pitch_overshoot_pct REAL, pitch_settling_s REAL,
//!   kick_peak_tilt_deg REAL, kick_settling_s REAL, kick_max_position_error_m REAL,
//!   stable INTEGER,
//!   PRIMARY KEY (length_mm, width_mm, height_mm, mass_g)
//! ) WITHOUT ROWID;
//! ```
//!
//! A file of another schema version is refused rather than guessed at. `finish()` vacuums the
//! file, so a rebuild of the same grid gives the same rows in the same primary-key order whatever
//! order the worker threads finished in.

use crate::gains::{AxisGains, Entry, Morphology, ParcelKey, TunedRecord, ValidationFigures};
use rusqlite::{Connection, OptionalExtension, params};
use std::path::Path;

/// The schema version this code reads and writes.
pub const SCHEMA_VERSION: i64 = 1;

/// Why the database could not be used.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("sqlite: {0}")]
    Sqlite(#[from] rusqlite::Error),
    #[error("database schema version {found}, this build reads version {expected}")]
    SchemaVersion { found: i64, expected: i64 },
    #[error("row {key:?}: {what}")]
    BadRow { key: ParcelKey, what: String },
}

/// An open gains database.
#[derive(Debug)]
pub struct GainsDb {
    conn: Connection,
}

const CREATE: &str = "
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS parcels (
  length_mm INTEGER NOT NULL, width_mm INTEGER NOT NULL, height_mm INTEGER NOT NULL,
  mass_g INTEGER NOT NULL,
  status TEXT NOT NULL CHECK (status IN ('tuned', 'unplannable', 'untunable')),
  reason TEXT,
  drone_mass_kg REAL, ixx_kg_m2 REAL, iyy_kg_m2 REAL, modules INTEGER,
  rule TEXT,
  roll_ku REAL, roll_tu_s REAL, roll_p REAL, roll_i REAL, roll_d REAL,
  pitch_ku REAL, pitch_tu_s REAL, pitch_p REAL, pitch_i REAL, pitch_d REAL,
  roll_overshoot_pct REAL, roll_settling_s REAL,
  pitch_overshoot_pct REAL, pitch_settling_s REAL,
  kick_peak_tilt_deg REAL, kick_settling_s REAL, kick_max_position_error_m REAL,
  stable INTEGER,
  PRIMARY KEY (length_mm, width_mm, height_mm, mass_g)
) WITHOUT ROWID;
";

const COLUMNS: &str = "length_mm, width_mm, height_mm, mass_g, status, reason, drone_mass_kg, \
    ixx_kg_m2, iyy_kg_m2, modules, rule, roll_ku, roll_tu_s, roll_p, roll_i, roll_d, pitch_ku, \
    pitch_tu_s, pitch_p, pitch_i, pitch_d, roll_overshoot_pct, roll_settling_s, \
    pitch_overshoot_pct, pitch_settling_s, kick_peak_tilt_deg, kick_settling_s, \
    kick_max_position_error_m, stable";

impl GainsDb {
    /// Open (creating if absent) the database at `path`.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        Self::init(Connection::open(path)?)
    }

    /// An in-memory database (tests, benchmarks).
    pub fn in_memory() -> Result<Self, StoreError> {
        Self::init(Connection::open_in_memory()?)
    }

    /// Open an existing database read-only (lookups); a missing file is an error.
    pub fn open_read_only(path: &Path) -> Result<Self, StoreError> {
        let conn = Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)?;
        let found: i64 = conn.query_row("PRAGMA user_version", [], |r| r.get(0))?;
        if found != SCHEMA_VERSION {
            return Err(StoreError::SchemaVersion {
                found,
                expected: SCHEMA_VERSION,
            });
        }
        Ok(Self { conn })
    }

    fn init(conn: Connection) -> Result<Self, StoreError> {
        let found: i64 = conn.query_row("PRAGMA user_version", [], |r| r.get(0))?;
        let tables: i64 = conn.query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))?;
        if found == 0 && tables == 0 {
            conn.execute_batch(CREATE)?;
            conn.execute_batch(&format!("PRAGMA user_version = {SCHEMA_VERSION};"))?;
            conn.execute(
                "INSERT OR REPLACE INTO meta (key, value) VALUES ('schema_version', ?1)",
                params![SCHEMA_VERSION.to_string()],
            )?;
        } else if found != SCHEMA_VERSION {
            return Err(StoreError::SchemaVersion {
                found,
                expected: SCHEMA_VERSION,
            });
        }
        Ok(Self { conn })
    }

    /// Set a `meta` entry (what built the file: rule, grid, catalog).
    pub fn set_meta(&self, key: &str, value: &str) -> Result<(), StoreError> {
        self.conn.execute(
            "INSERT OR REPLACE INTO meta (key, value) VALUES (?1, ?2)",
            params![key, value],
        )?;
        Ok(())
    }

    pub fn meta(&self, key: &str) -> Result<Option<String>, StoreError> {
        Ok(self
            .conn
            .query_row("SELECT value FROM meta WHERE key = ?1", params![key], |r| {
                r.get(0)
            })
            .optional()?)
    }

    /// Whether the build already has a row for `key`.
    pub fn contains(&self, key: &ParcelKey) -> Result<bool, StoreError> {
        let n: i64 = self.conn.query_row(
            "SELECT count(*) FROM parcels WHERE length_mm = ?1 AND width_mm = ?2 \
             AND height_mm = ?3 AND mass_g = ?4",
            params![key.length_mm, key.width_mm, key.height_mm, key.mass_g],
            |r| r.get(0),
        )?;
        Ok(n > 0)
    }

    /// Write (or replace) one row, in its own transaction.
    pub fn put(&mut self, entry: &Entry) -> Result<(), StoreError> {
        let k = entry.key();
        let tx = self.conn.transaction()?;
        {
            let sql = format!(
                "INSERT OR REPLACE INTO parcels ({COLUMNS}) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, \
                 ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23, \
                 ?24, ?25, ?26, ?27, ?28, ?29)"
            );
            let mut st = tx.prepare_cached(&sql)?;
            match entry {
                Entry::Tuned(r) => {
                    let m = &r.morphology;
                    let v = &r.validation;
                    st.execute(params![
                        k.length_mm,
                        k.width_mm,
                        k.height_mm,
                        k.mass_g,
                        "tuned",
                        Option::<String>::None,
                        m.mass_kg,
                        m.ixx_kg_m2,
                        m.iyy_kg_m2,
                        m.modules as i64,
                        r.rule,
                        r.roll.ku,
                        r.roll.tu_s,
                        r.roll.p,
                        r.roll.i,
                        r.roll.d,
                        r.pitch.ku,
                        r.pitch.tu_s,
                        r.pitch.p,
                        r.pitch.i,
                        r.pitch.d,
                        v.roll_overshoot_pct,
                        v.roll_settling_s,
                        v.pitch_overshoot_pct,
                        v.pitch_settling_s,
                        v.kick_peak_tilt_deg,
                        v.kick_settling_s,
                        v.kick_max_position_error_m,
                        v.stable,
                    ])?;
                }
                Entry::Unplannable { reason, .. } | Entry::Untunable { reason, .. } => {
                    let status = if matches!(entry, Entry::Unplannable { .. }) {
                        "unplannable"
                    } else {
                        "untunable"
                    };
                    let none = Option::<f64>::None;
                    st.execute(params![
                        k.length_mm,
                        k.width_mm,
                        k.height_mm,
                        k.mass_g,
                        status,
                        reason,
                        none,
                        none,
                        none,
                        Option::<i64>::None,
                        Option::<String>::None,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        none,
                        Option::<bool>::None,
                    ])?;
                }
            }
        }
        tx.commit()?;
        Ok(())
    }

    /// Every row, in primary-key order.
    pub fn entries(&self) -> Result<Vec<Entry>, StoreError> {
        let mut st = self.conn.prepare(&format!(
            "SELECT {COLUMNS} FROM parcels ORDER BY 1, 2, 3, 4"
        ))?;
        let rows = st.query_map([], |r| {
            let key = ParcelKey {
                length_mm: r.get(0)?,
                width_mm: r.get(1)?,
                height_mm: r.get(2)?,
                mass_g: r.get(3)?,
            };
            let status: String = r.get(4)?;
            let reason: Option<String> = r.get(5)?;
            if status != "tuned" {
                let reason = reason.unwrap_or_default();
                return Ok(Ok(if status == "unplannable" {
                    Entry::Unplannable { key, reason }
                } else {
                    Entry::Untunable { key, reason }
                }));
            }
            let f = |i: usize| -> rusqlite::Result<Option<f64>> { r.get(i) };
            let need = |i: usize| -> rusqlite::Result<Result<f64, String>> {
                Ok(f(i)?.ok_or_else(|| format!("column {i} is NULL in a tuned row")))
            };
            let vals: Result<Vec<f64>, String> = [6, 7, 8, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
                .into_iter()
                .map(need)
                .collect::<rusqlite::Result<Vec<_>>>()?
                .into_iter()
                .collect();
            let vals = match vals {
                Ok(v) => v,
                Err(what) => return Ok(Err(StoreError::BadRow { key, what })),
            };
            let modules: Option<i64> = r.get(9)?;
            let rule: Option<String> = r.get(10)?;
            let stable: Option<bool> = r.get(28)?;
            let overshoot = |i: usize| -> rusqlite::Result<f64> { Ok(f(i)?.unwrap_or(f64::NAN)) };
            let (Some(modules), Some(rule), Some(stable)) = (modules, rule, stable) else {
                return Ok(Err(StoreError::BadRow {
                    key,
                    what: "modules, rule or stable is NULL in a tuned row".into(),
                }));
            };
            let Ok(modules) = usize::try_from(modules) else {
                return Ok(Err(StoreError::BadRow {
                    key,
                    what: format!("negative module count {modules}"),
                }));
            };
            let axis = |o: usize| AxisGains {
                ku: vals[o],
                tu_s: vals[o + 1],
                p: vals[o + 2],
                i: vals[o + 3],
                d: vals[o + 4],
            };
            Ok(Ok(Entry::Tuned(TunedRecord {
                key,
                morphology: Morphology {
                    mass_kg: vals[0],
                    ixx_kg_m2: vals[1],
                    iyy_kg_m2: vals[2],
                    modules,
                },
                rule,
                roll: axis(3),
                pitch: axis(8),
                validation: ValidationFigures {
                    roll_overshoot_pct: overshoot(21)?,
                    roll_settling_s: f(22)?,
                    pitch_overshoot_pct: overshoot(23)?,
                    pitch_settling_s: f(24)?,
                    kick_peak_tilt_deg: overshoot(25)?,
                    kick_settling_s: f(26)?,
                    kick_max_position_error_m: overshoot(27)?,
                    stable,
                },
            })))
        })?;
        let mut out = Vec::new();
        for row in rows {
            out.push(row??);
        }
        Ok(out)
    }

    /// The tuned rows only.
    pub fn tuned(&self) -> Result<Vec<TunedRecord>, StoreError> {
        Ok(self
            .entries()?
            .into_iter()
            .filter_map(|e| match e {
                Entry::Tuned(r) => Some(r),
                _ => None,
            })
            .collect())
    }

    /// Compact the file and rewrite it in primary-key order (the end of a build).
    pub fn finish(&self) -> Result<(), StoreError> {
        self.conn.execute_batch("VACUUM;")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn record(l: f64, m: f64) -> TunedRecord {
        TunedRecord {
            key: ParcelKey::from_m_kg(l, 0.25, 0.08, m),
            morphology: Morphology {
                mass_kg: m + 1.0,
                ixx_kg_m2: 0.05 * l,
                iyy_kg_m2: 0.07 * l,
                modules: 4,
            },
            rule: "classic".into(),
            roll: AxisGains {
                ku: 1.0,
                tu_s: 0.063,
                p: 0.6,
                i: 19.0,
                d: 0.0047,
            },
            pitch: AxisGains {
                ku: 1.2,
                tu_s: 0.064,
                p: 0.72,
                i: 22.5,
                d: 0.0058,
            },
            validation: ValidationFigures {
                roll_overshoot_pct: 1.0,
                roll_settling_s: Some(0.5),
                pitch_overshoot_pct: 0.5,
                pitch_settling_s: None,
                kick_peak_tilt_deg: 9.0,
                kick_settling_s: Some(2.0),
                kick_max_position_error_m: 0.3,
                stable: true,
            },
        }
    }

    #[test]
    fn rows_round_trip_with_their_nulls_and_the_failures() {
        let mut db = GainsDb::in_memory().unwrap();
        let r = record(0.5, 0.42);
        db.put(&Entry::Tuned(r.clone())).unwrap();
        let bad = Entry::Unplannable {
            key: ParcelKey::from_m_kg(0.3, 0.25, 0.4, 3.0),
            reason: "no viable candidate".into(),
        };
        db.put(&bad).unwrap();
        assert!(db.contains(&r.key).unwrap());
        assert!(
            !db.contains(&ParcelKey::from_m_kg(9.0, 9.0, 9.0, 9.0))
                .unwrap()
        );
        let all = db.entries().unwrap();
        assert_eq!(all.len(), 2);
        assert!(all.contains(&Entry::Tuned(r.clone())));
        assert!(all.contains(&bad));
        assert_eq!(db.tuned().unwrap(), vec![r]);
        assert_eq!(db.meta("schema_version").unwrap().as_deref(), Some("1"));
    }

    #[test]
    fn a_file_of_another_schema_version_is_refused() {
        let dir = std::env::temp_dir().join(format!("gains-schema-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("future.sqlite");
        let _ = std::fs::remove_file(&path);
        {
            let c = Connection::open(&path).unwrap();
            c.execute_batch("CREATE TABLE x (a); PRAGMA user_version = 7;")
                .unwrap();
        }
        match GainsDb::open(&path) {
            Err(StoreError::SchemaVersion { found, expected }) => {
                assert_eq!((found, expected), (7, SCHEMA_VERSION))
            }
            other => panic!("expected a schema refusal, got {other:?}"),
        }
        assert!(matches!(
            GainsDb::open_read_only(&path),
            Err(StoreError::SchemaVersion { found: 7, .. })
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_reopened_file_keeps_its_rows_for_a_resumed_build() {
        let dir = std::env::temp_dir().join(format!("gains-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("g.sqlite");
        let _ = std::fs::remove_file(&path);
        let r = record(0.75, 0.76);
        {
            let mut db = GainsDb::open(&path).unwrap();
            db.put(&Entry::Tuned(r.clone())).unwrap();
        }
        let db = GainsDb::open(&path).unwrap();
        assert!(db.contains(&r.key).unwrap());
        assert_eq!(db.tuned().unwrap(), vec![r]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
