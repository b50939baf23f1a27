//! Every file the vehicle needs, from one [`Plan`]: each exporter is a pure function returning
//! the file's text (tested on its own), and [`write_all`] writes them into a directory.
//!
//! | file | what |
//! |---|---|
//! | `layout.csv` | motor positions w.r.t. the IMU (the paper's layout file) |
//! | `parcel_drone.toml` | PX4 ≤ 1.13 geometry |
//! | `mixer_multirotor_normalized.generated.h` | the mixer table px_generate_mixers.py would compile |
//! | `parcel_drone.main.mix` | the mixer file selecting that geometry |
//! | `parcel_drone.params` | PX4 ≥ 1.14 control allocation, QGroundControl format |
//! | `parcel_drone_pd<N>/model.sdf`, `model.config` | Gazebo model |
//! | `tuning.launch` | ROS launch file of the tuning simulation |
//! | `assembly.txt` | bench instructions |
//! | `plan.json` | every number |
//! | `top_view.svg` | top view like the paper's Fig. 10 |

pub mod gazebo;
pub mod px4;
pub mod svg;
pub mod text;

use std::path::{Path, PathBuf};

use crate::generator::Plan;
use crate::mixer::MixerError;

/// Why the files could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("mixer: {0}")]
    Mixer(#[from] MixerError),
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
}

/// The assembled drone as JSON, the file the simulator (`parcelgcs sim --plan DIR`) and the
/// configurator read back: mass, CoG, inertia and every rotor, in the body FRD frame.
pub const DRONE_FILE: &str = "drone.json";

/// Why a plan folder's drone cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadDroneError {
    #[error("cannot read {path}: {source} (write it with `parcelgcs plan --out DIR`)")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
}

/// Reads `DIR/drone.json` as written by [`write_all`].
pub fn read_drone(dir: &Path) -> Result<crate::AssembledDrone, ReadDroneError> {
    let path = dir.join(DRONE_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| ReadDroneError::Io {
        path: path.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| ReadDroneError::Json { path, source })
}

/// Every file as (path relative to the output directory, text).
pub fn files(plan: &Plan) -> Result<Vec<(PathBuf, String)>, ExportError> {
    let model_dir = PathBuf::from(gazebo::model_name(plan));
    Ok(vec![
        ("layout.csv".into(), text::layout_csv(plan)),
        (
            format!("{}.toml", px4::GEOMETRY_NAME).into(),
            px4::geometry_toml(plan),
        ),
        (
            "mixer_multirotor_normalized.generated.h".into(),
            px4::mixer_header(plan)?,
        ),
        (
            format!("{}.main.mix", px4::GEOMETRY_NAME).into(),
            px4::mix_file(plan),
        ),
        (
            format!("{}.params", px4::GEOMETRY_NAME).into(),
            px4::params_file(plan),
        ),
        (model_dir.join("model.sdf"), gazebo::sdf(plan)),
        (model_dir.join("model.config"), gazebo::model_config(plan)),
        (model_dir.join("tuning.launch"), gazebo::launch_file(plan)),
        ("assembly.txt".into(), text::assembly(plan)),
        ("plan.json".into(), text::plan_json(plan)?),
        (
            DRONE_FILE.into(),
            serde_json::to_string_pretty(&plan.drone())?,
        ),
        ("top_view.svg".into(), svg::top_view(plan)),
    ])
}

/// Writes every file under `dir` (created if missing) and returns their paths.
pub fn write_all(plan: &Plan, dir: &Path) -> Result<Vec<PathBuf>, ExportError> {
    let mut written = Vec::new();
    for (rel, text) in files(plan)? {
        let path = dir.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|source| ExportError::Io {
                path: parent.to_path_buf(),
                source,
            })?;
        }
        std::fs::write(&path, text).map_err(|source| ExportError::Io {
            path: path.clone(),
            source,
        })?;
        written.push(path);
    }
    Ok(written)
}
