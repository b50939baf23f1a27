//! The configurator: on demand, for a parcel the operator describes, the drone the planner
//! proposes (paper §III.B), its rate-controller gains (the gains database's interpolation with a
//! confidence, or a fresh Ziegler–Nichols autotune in simulation, §III.A), every file the vehicle
//! needs in one folder per parcel, and — when asked — a verified upload of the gains and the
//! control-allocation geometry to the connected vehicle over the MAVLink PARAM protocol.
//!
//! Public API (what the CLI's control socket, the Zenoh bridge and the demo call):
//! - [`Configurator::new`] → the actor and its [`ConfiguratorHandle`]; run the actor under the
//!   supervisor (`configurator.run(ctx)`).
//! - [`ConfiguratorHandle::plan`], [`ConfiguratorHandle::lookup_gains`],
//!   [`ConfiguratorHandle::autotune`], [`ConfiguratorHandle::upload`],
//!   [`ConfiguratorHandle::configure`] (plan + gains + files + optional upload in one go).
//! - [`upload_params`]: the upload alone, through any [`VehicleHandle`] and its bus, returning
//!   the per-parameter [`UploadReport`] (ok / refused / timed out / unknown).
//! - [`vehicle_params`]: the list a configuration uploads (`MC_ROLLRATE_*`, `MC_PITCHRATE_*`,
//!   `CA_*`).
//! - [`control`]: the daemon's local control endpoint (a Unix socket speaking JSON lines) and
//!   its request/response types.
//!
//! What it owns: the loaded gains database (read once, on first use), the folder root, and the
//! one upload in progress. The decision logic of the upload is the sans-IO [`upload`] module;
//! the actor only moves the vehicle's PARAM_VALUE and STATUSTEXT from the bus into it and its
//! messages into the vehicle link. Every decision is published on the bus
//! ([`ConfiguratorEvent`], one [`ParamUploadResult`] per uploaded parameter), so the MCAP log
//! holds it.
//!
//! Off the control path: planning and a lookup take milliseconds and microseconds; an autotune
//! (tens of milliseconds on the rig, about a second with its validation flight) runs in
//! `spawn_blocking`; an upload only queues messages on the vehicle link's mailbox.
//!
//! Known limits: one request at a time (a lookup waits behind an upload in progress, which takes
//! about a round trip per parameter); gains outside the database's hull, or an autotune that
//! failed its validation, are written and reported but not uploaded.

pub mod control;
pub mod spec;
pub mod upload;

use std::path::{Path, PathBuf};

use parcelgcs_airframe::export::px4::ParamValue;
use parcelgcs_airframe::gains::{
    AxisGains, Coverage, GainsDb, Interpolator, Morphology, default_database_path,
};
use parcelgcs_airframe::{Plan, PlanSettings, export};
use parcelgcs_protocols::mav::common::MavMessage;
use parcelgcs_sim::tune::validate::{ValidationConfig, validate};
use parcelgcs_sim::tune::zn::{SearchConfig, ZnRule};
use parcelgcs_sim::tune::{AxisTune, tune_drone};
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, oneshot};
use tracing::{info, warn};

use crate::bus::{Bus, ConfiguratorEvent, ParamUploadResult, ParamValueEvent, StatusText};
use crate::supervisor::{ActorCtx, ActorResult};
use crate::vehicle::{LinkError, VehicleHandle};
pub use spec::{ParcelSpec, SpecError};
pub use upload::{ParamReport, ParamStatus, Target, UploadReport, UploadSettings};

/// Requests queued for the actor: a handful of operators and bridges, each waiting for a reply.
const MAILBOX: usize = 16;

/// Why a request could not be served.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("parcel: {0}")]
    Spec(String),
    #[error("planning: {0}")]
    Plan(String),
    #[error("gains database {path}: {reason}")]
    Database { path: PathBuf, reason: String },
    #[error("autotune: {0}")]
    Autotune(String),
    #[error("unknown ZN rule {name:?} (classic, some-overshoot, no-overshoot)")]
    BadRule { name: String },
    #[error("writing files: {0}")]
    Files(String),
    #[error("no vehicle link: the daemon has no [vehicle] section")]
    NoVehicle,
    #[error("the vehicle link is not running")]
    LinkDown,
    #[error("not uploaded: {reason}")]
    NotUploadable { reason: String },
    #[error("the configurator is not running")]
    NotRunning,
}

impl From<SpecError> for ConfigError {
    fn from(e: SpecError) -> Self {
        ConfigError::Spec(e.to_string())
    }
}

/// Why [`upload_params`] stopped before every parameter had its verdict.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UploadError {
    #[error("the vehicle link is not running")]
    LinkDown,
}

/// How the actor works.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfiguratorSettings {
    /// The gains database file (the shipped one by default).
    pub gains_db: PathBuf,
    /// Root of the per-parcel folders.
    pub output_dir: PathBuf,
    /// The vehicle the parameters go to.
    pub target: Target,
    pub upload: UploadSettings,
    /// The planner's settings.
    pub plan: PlanSettings,
}

impl Default for ConfiguratorSettings {
    fn default() -> Self {
        Self {
            gains_db: default_database_path(),
            output_dir: PathBuf::from("parcels"),
            target: Target::default(),
            upload: UploadSettings::default(),
            plan: PlanSettings::default(),
        }
    }
}

/// The plan in brief, plus every number (`plan.json`'s content).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanSummary {
    /// Propulsion modules.
    pub modules: usize,
    /// Whole drone, kg.
    pub mass_kg: f64,
    pub ixx_kg_m2: f64,
    pub iyy_kg_m2: f64,
    /// The text summary `parcelgcs plan` prints.
    pub summary: String,
    /// `plan.json`.
    pub plan: serde_json::Value,
}

/// One axis's rate gains (`MC_*RATE_P/I/D`, K = 1) with the experiment they came from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RateGains {
    pub p: f64,
    pub i: f64,
    pub d: f64,
    /// Ultimate gain and period.
    pub ku: f64,
    pub tu_s: f64,
}

impl From<&AxisGains> for RateGains {
    fn from(a: &AxisGains) -> Self {
        Self {
            p: a.p,
            i: a.i,
            d: a.d,
            ku: a.ku,
            tu_s: a.tu_s,
        }
    }
}

impl From<&AxisTune> for RateGains {
    fn from(a: &AxisTune) -> Self {
        Self {
            p: a.gains.p,
            i: a.gains.i,
            d: a.gains.d,
            ku: a.ku,
            tu_s: a.tu_s,
        }
    }
}

/// Where gains came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GainsSource {
    Database,
    Autotune,
}

/// The validation flight of an autotune, in brief.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValidationSummary {
    pub stable: bool,
    pub roll_overshoot_pct: f64,
    pub roll_settling_s: Option<f64>,
    pub pitch_overshoot_pct: f64,
    pub pitch_settling_s: Option<f64>,
    pub kick_peak_tilt_deg: f64,
}

/// Roll and pitch rate gains for a parcel (yaw keeps PX4's default, as in the paper).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    pub source: GainsSource,
    /// The ZN rule's name.
    pub rule: String,
    pub roll: RateGains,
    pub pitch: RateGains,
    /// The interpolation's confidence in [0, 1] (database only).
    pub confidence: Option<f64>,
    /// Set when the parcel lies outside the database's hull: the gains are an extrapolation.
    pub outside_hull: Option<String>,
    /// The autotune's validation flight (autotune only).
    pub validation: Option<ValidationSummary>,
}

impl Gains {
    /// Why these gains must not go to a vehicle, if they must not.
    pub fn unfit(&self) -> Option<String> {
        if let Some(why) = &self.outside_hull {
            return Some(format!(
                "database gains are an extrapolation ({why}); configure with autotune"
            ));
        }
        if self.validation.is_some_and(|v| !v.stable) {
            return Some("the autotuned gains failed their validation flight".into());
        }
        None
    }

    /// `MC_ROLLRATE_P/I/D/K` and `MC_PITCHRATE_P/I/D/K` (K = 1: the gains are in PX4's parallel
    /// form).
    pub fn params(&self) -> Vec<(String, ParamValue)> {
        let mut out = Vec::new();
        for (axis, g) in [("ROLL", &self.roll), ("PITCH", &self.pitch)] {
            for (suffix, v) in [("P", g.p), ("I", g.i), ("D", g.d), ("K", 1.0)] {
                out.push((
                    format!("MC_{axis}RATE_{suffix}"),
                    ParamValue::Real(v as f32),
                ));
            }
        }
        out
    }
}

/// What a configuration uploads: the rate gains, then the control-allocation geometry
/// (`CA_AIRFRAME`, `CA_ROTOR_COUNT`, `CA_ROTORn_*` from the exporter).
pub fn vehicle_params(plan: &Plan, gains: &Gains) -> Vec<(String, ParamValue)> {
    let mut out = gains.params();
    out.extend(export::px4::ca_params(plan));
    out
}

/// The planner on a spec.
pub fn plan_parcel(spec: &ParcelSpec, settings: &PlanSettings) -> Result<Plan, ConfigError> {
    let parcel = spec.parcel()?;
    let catalog = spec.catalog()?;
    parcelgcs_airframe::plan(&parcel, &catalog, settings)
        .map_err(|e| ConfigError::Plan(e.to_string()))
}

fn summarize(plan: &Plan) -> Result<PlanSummary, ConfigError> {
    let drone = plan.drone();
    let json = export::text::plan_json(plan).map_err(|e| ConfigError::Plan(e.to_string()))?;
    Ok(PlanSummary {
        modules: plan.modules(),
        mass_kg: drone.mass_kg,
        ixx_kg_m2: drone.inertia_kg_m2[(0, 0)],
        iyy_kg_m2: drone.inertia_kg_m2[(1, 1)],
        summary: export::text::summary(plan),
        plan: serde_json::from_str(&json).map_err(|e| ConfigError::Plan(e.to_string()))?,
    })
}

/// The database's interpolated gains for a planned drone.
pub fn lookup(ip: &Interpolator, plan: &Plan) -> Result<Gains, ConfigError> {
    let m = Morphology::of(&plan.drone());
    let l = ip.lookup(&m).map_err(|e| ConfigError::Database {
        path: PathBuf::new(),
        reason: e.to_string(),
    })?;
    let outside_hull = match l.coverage {
        Coverage::Inside => None,
        Coverage::OutsideHull {
            feature,
            value,
            min,
            max,
        } => Some(format!(
            "{feature} {value:.4} is outside the database's {min:.4}..{max:.4}"
        )),
    };
    Ok(Gains {
        source: GainsSource::Database,
        rule: ZnRule::Classic.name().into(),
        roll: (&l.roll).into(),
        pitch: (&l.pitch).into(),
        confidence: Some(l.confidence),
        outside_hull,
        validation: None,
    })
}

/// A fresh Ziegler–Nichols tune of a planned drone on the simulated rig, with its validation
/// flight; blocking (tens of milliseconds to a second or two): call from `spawn_blocking`.
pub fn autotune_blocking(plan: &Plan, rule: ZnRule) -> Result<Gains, ConfigError> {
    let drone = plan.drone();
    let t = tune_drone(&drone, rule, &SearchConfig::default())
        .map_err(|e| ConfigError::Autotune(e.to_string()))?;
    let v = validate(
        &drone,
        &t.roll.gains,
        &t.pitch.gains,
        &ValidationConfig::default(),
    )
    .map_err(|e| ConfigError::Autotune(format!("validation: {e}")))?;
    Ok(Gains {
        source: GainsSource::Autotune,
        rule: rule.name().into(),
        roll: (&t.roll).into(),
        pitch: (&t.pitch).into(),
        confidence: None,
        outside_hull: None,
        validation: Some(ValidationSummary {
            stable: v.stable,
            roll_overshoot_pct: v.roll_step.overshoot_pct,
            roll_settling_s: v.roll_step.settling_s,
            pitch_overshoot_pct: v.pitch_step.overshoot_pct,
            pitch_settling_s: v.pitch_step.settling_s,
            kick_peak_tilt_deg: v.disturbance.peak_tilt_deg,
        }),
    })
}

fn parse_rule(rule: Option<&str>) -> Result<ZnRule, ConfigError> {
    match rule {
        None => Ok(ZnRule::Classic),
        Some(name) => ZnRule::from_name(name).ok_or_else(|| ConfigError::BadRule {
            name: name.to_string(),
        }),
    }
}

/// The vehicle's parameter file name in a parcel's folder (QGC format, gains + geometry).
pub const VEHICLE_PARAMS_FILE: &str = "vehicle.params";
/// The gains as JSON in a parcel's folder.
pub const GAINS_FILE: &str = "gains.json";
/// The upload report as JSON in a parcel's folder.
pub const UPLOAD_REPORT_FILE: &str = "upload_report.json";

/// What `configure` is asked to do.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConfigureRequest {
    pub parcel: ParcelSpec,
    /// Tune this parcel now instead of interpolating the database.
    pub autotune: bool,
    /// The ZN rule of an autotune (`classic` without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rule: Option<String>,
    /// Upload gains and geometry to the connected vehicle, verified.
    pub upload: bool,
    /// The folder for this parcel's files; `<output_dir>/<parcel folder name>` without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub out_dir: Option<PathBuf>,
}

/// What `configure` did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigureReport {
    /// The parcel's folder name.
    pub parcel: String,
    pub plan: PlanSummary,
    pub gains: Gains,
    /// The folder and every file written into it.
    pub folder: PathBuf,
    pub files: Vec<PathBuf>,
    /// The parameters a vehicle gets, in upload order.
    pub params: Vec<(String, ParamValue)>,
    /// The upload's report; `None` when no upload was asked for.
    pub upload: Option<UploadReport>,
}

impl ConfigureReport {
    /// Everything asked for was done: no upload asked, or every parameter verified.
    pub fn ok(&self) -> bool {
        self.upload.as_ref().is_none_or(UploadReport::all_ok)
    }
}

enum Request {
    Plan(
        ParcelSpec,
        oneshot::Sender<Result<PlanSummary, ConfigError>>,
    ),
    Lookup(ParcelSpec, oneshot::Sender<Result<Gains, ConfigError>>),
    Autotune(
        ParcelSpec,
        ZnRule,
        oneshot::Sender<Result<Gains, ConfigError>>,
    ),
    Upload(
        Vec<(String, ParamValue)>,
        oneshot::Sender<Result<UploadReport, ConfigError>>,
    ),
    Configure(
        Box<ConfigureRequest>,
        oneshot::Sender<Result<ConfigureReport, ConfigError>>,
    ),
}

/// The way in: cloneable, bounded; every call waits for its reply.
#[derive(Debug, Clone)]
pub struct ConfiguratorHandle {
    tx: mpsc::Sender<Request>,
}

impl std::fmt::Debug for Request {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Request::Plan(..) => "Plan",
            Request::Lookup(..) => "Lookup",
            Request::Autotune(..) => "Autotune",
            Request::Upload(..) => "Upload",
            Request::Configure(..) => "Configure",
        })
    }
}

impl ConfiguratorHandle {
    async fn ask<T>(
        &self,
        make: impl FnOnce(oneshot::Sender<Result<T, ConfigError>>) -> Request,
    ) -> Result<T, ConfigError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(make(tx))
            .await
            .map_err(|_| ConfigError::NotRunning)?;
        rx.await.map_err(|_| ConfigError::NotRunning)?
    }

    /// The drone the planner proposes for the parcel.
    pub async fn plan(&self, parcel: ParcelSpec) -> Result<PlanSummary, ConfigError> {
        self.ask(|tx| Request::Plan(parcel, tx)).await
    }

    /// The gains database's interpolated gains for the parcel, with a confidence and, outside
    /// the database's hull, a note saying so.
    pub async fn lookup_gains(&self, parcel: ParcelSpec) -> Result<Gains, ConfigError> {
        self.ask(|tx| Request::Lookup(parcel, tx)).await
    }

    /// A fresh Ziegler–Nichols tune of the parcel in simulation (`rule`: `classic`,
    /// `some-overshoot`, `no-overshoot`; classic without it), validated in the full simulator.
    pub async fn autotune(
        &self,
        parcel: ParcelSpec,
        rule: Option<&str>,
    ) -> Result<Gains, ConfigError> {
        let rule = parse_rule(rule)?;
        self.ask(|tx| Request::Autotune(parcel, rule, tx)).await
    }

    /// Uploads `params` to the connected vehicle, each verified; the report has one verdict per
    /// parameter. Errors only when there is no vehicle link at all.
    pub async fn upload(
        &self,
        params: Vec<(String, ParamValue)>,
    ) -> Result<UploadReport, ConfigError> {
        self.ask(|tx| Request::Upload(params, tx)).await
    }

    /// Plan, gains (database or autotune), the parcel's folder of files (the exporters' files,
    /// `gains.json`, `vehicle.params`) and, when asked, the verified upload.
    pub async fn configure(
        &self,
        request: ConfigureRequest,
    ) -> Result<ConfigureReport, ConfigError> {
        self.ask(|tx| Request::Configure(Box::new(request), tx))
            .await
    }
}

/// Uploads `params` through `vehicle`, hearing the vehicle's PARAM_VALUE and STATUSTEXT on
/// `bus` (the bus the vehicle link publishes on), and returns one verdict per parameter: ok,
/// refused, timed out or unknown. Each parameter's verdict is also published on the bus as a
/// [`ParamUploadResult`]. Fails only when the vehicle link stops.
pub async fn upload_params(
    vehicle: &VehicleHandle,
    bus: &Bus,
    target: Target,
    params: &[(String, ParamValue)],
    settings: UploadSettings,
) -> Result<UploadReport, UploadError> {
    // Subscribe before the first PARAM_SET goes out, so no echo can slip past.
    let mut values = bus.subscribe::<ParamValueEvent>();
    let mut texts = bus.subscribe::<StatusText>();
    let clock = *bus.clock();
    let (mut up, first) = upload::ParamUpload::new(target, params, settings, clock.now());
    send_all(vehicle, first)?;
    while !up.is_done() {
        let deadline = up.deadline().map(|d| clock.instant_of(d));
        let out = tokio::select! {
            // A lagging subscription loses the oldest messages (counted by the bus): the
            // retries are for exactly that.
            v = values.recv() => match v {
                Ok(v) => up.on_param_value(&v.msg, clock.now()),
                Err(_) => return Err(UploadError::LinkDown),
            },
            t = texts.recv() => match t {
                Ok(t) => up.on_status_text(&t.msg, clock.now()),
                Err(_) => return Err(UploadError::LinkDown),
            },
            _ = async {
                match deadline {
                    Some(d) => tokio::time::sleep_until(d).await,
                    None => std::future::pending().await,
                }
            } => up.tick(clock.now()),
        };
        send_all(vehicle, out)?;
    }
    let report = up.report();
    for p in &report.params {
        let (requested, param_type) = match &p.requested {
            ParamValue::Int(i) => (f64::from(*i), 6),
            ParamValue::Real(f) => (f64::from(*f), 9),
        };
        bus.publish(ParamUploadResult {
            name: p.name.clone(),
            requested,
            param_type,
            status: p.status.name().into(),
            vehicle_value: p.vehicle_value.as_ref().map(|v| match v {
                ParamValue::Int(i) => f64::from(*i),
                ParamValue::Real(f) => f64::from(*f),
            }),
            sets_sent: p.sets_sent,
            reads_sent: p.reads_sent,
            detail: p.detail.clone(),
        });
        if p.status != ParamStatus::Ok {
            warn!(
                param = %p.name,
                status = p.status.name(),
                detail = %p.detail,
                "parameter not verified on the vehicle"
            );
        }
    }
    Ok(report)
}

fn send_all(vehicle: &VehicleHandle, msgs: Vec<MavMessage>) -> Result<(), UploadError> {
    for m in msgs {
        match vehicle.send(m) {
            Ok(()) => {}
            // A full mailbox loses this message like a lossy radio would: the timeout repeats it.
            Err(LinkError::Busy) => {}
            Err(LinkError::NotRunning) => return Err(UploadError::LinkDown),
        }
    }
    Ok(())
}

/// The actor.
#[derive(Debug)]
pub struct Configurator {
    settings: ConfiguratorSettings,
    vehicle: Option<VehicleHandle>,
    rx: mpsc::Receiver<Request>,
    /// The database's interpolator, loaded on first use.
    interpolator: Option<Interpolator>,
}

impl Configurator {
    /// The actor and its handle; `vehicle` is the link uploads go through (`None`: uploads are
    /// refused with [`ConfigError::NoVehicle`]).
    pub fn new(
        settings: ConfiguratorSettings,
        vehicle: Option<VehicleHandle>,
    ) -> (Self, ConfiguratorHandle) {
        let (tx, rx) = mpsc::channel(MAILBOX);
        (
            Self {
                settings,
                vehicle,
                rx,
                interpolator: None,
            },
            ConfiguratorHandle { tx },
        )
    }

    /// Serves requests until cancelled or every handle is dropped.
    #[tracing::instrument(name = "configurator", skip_all)]
    pub async fn run(mut self, ctx: ActorCtx) -> ActorResult {
        loop {
            let request = tokio::select! {
                _ = ctx.cancel.cancelled() => return Ok(()),
                r = self.rx.recv() => match r {
                    Some(r) => r,
                    None => return Ok(()),
                },
            };
            let started = std::time::Instant::now();
            let what = format!("{request:?}");
            tokio::select! {
                _ = ctx.cancel.cancelled() => return Ok(()),
                () = self.serve(&ctx.bus, request) => {}
            }
            info!(
                request = %what,
                elapsed_ms = started.elapsed().as_millis() as u64,
                "configurator request served"
            );
        }
    }

    async fn serve(&mut self, bus: &Bus, request: Request) {
        match request {
            Request::Plan(spec, tx) => {
                let r = self.plan(bus, &spec).and_then(|p| summarize(&p));
                let _ = tx.send(r);
            }
            Request::Lookup(spec, tx) => {
                let r = self.gains(bus, &spec, false, ZnRule::Classic).await;
                let _ = tx.send(r.map(|(_, g)| g));
            }
            Request::Autotune(spec, rule, tx) => {
                let r = self.gains(bus, &spec, true, rule).await;
                let _ = tx.send(r.map(|(_, g)| g));
            }
            Request::Upload(params, tx) => {
                let r = self.upload(bus, "", &params).await;
                let _ = tx.send(r);
            }
            Request::Configure(req, tx) => {
                let r = self.configure(bus, &req).await;
                if let Err(e) = &r {
                    publish(
                        bus,
                        "failed",
                        &req.parcel.folder_name().unwrap_or_default(),
                        e.to_string(),
                    );
                }
                let _ = tx.send(r);
            }
        }
    }

    fn plan(&self, bus: &Bus, spec: &ParcelSpec) -> Result<Plan, ConfigError> {
        let plan = plan_parcel(spec, &self.settings.plan)?;
        let drone = plan.drone();
        publish(
            bus,
            "plan",
            &spec.folder_name()?,
            format!(
                "{} modules, {:.3} kg, Ixx {:.4} Iyy {:.4} kg·m²",
                plan.modules(),
                drone.mass_kg,
                drone.inertia_kg_m2[(0, 0)],
                drone.inertia_kg_m2[(1, 1)]
            ),
        );
        Ok(plan)
    }

    fn interpolator(&mut self) -> Result<&Interpolator, ConfigError> {
        if self.interpolator.is_none() {
            let path = &self.settings.gains_db;
            let db_err = |reason: String| ConfigError::Database {
                path: path.clone(),
                reason,
            };
            let db = GainsDb::open_read_only(path).map_err(|e| db_err(e.to_string()))?;
            let rows = db.tuned().map_err(|e| db_err(e.to_string()))?;
            let ip = Interpolator::new(&rows).map_err(|e| db_err(e.to_string()))?;
            self.interpolator = Some(ip);
        }
        self.interpolator.as_ref().ok_or(ConfigError::NotRunning)
    }

    async fn gains(
        &mut self,
        bus: &Bus,
        spec: &ParcelSpec,
        autotune: bool,
        rule: ZnRule,
    ) -> Result<(Plan, Gains), ConfigError> {
        let plan = self.plan(bus, spec)?;
        let name = spec.folder_name()?;
        let gains = if autotune {
            let p = plan.clone();
            tokio::task::spawn_blocking(move || autotune_blocking(&p, rule))
                .await
                .map_err(|e| ConfigError::Autotune(format!("the tuning task ended: {e}")))??
        } else {
            let g = lookup(self.interpolator()?, &plan)?;
            if let Some(why) = &g.outside_hull {
                warn!(parcel = %name, "{why}: the gains are an extrapolation, autotune offered");
            }
            g
        };
        publish(
            bus,
            if autotune { "autotune" } else { "gains" },
            &name,
            gains_line(&gains),
        );
        Ok((plan, gains))
    }

    async fn upload(
        &self,
        bus: &Bus,
        parcel: &str,
        params: &[(String, ParamValue)],
    ) -> Result<UploadReport, ConfigError> {
        let vehicle = self.vehicle.as_ref().ok_or(ConfigError::NoVehicle)?;
        let report = upload_params(
            vehicle,
            bus,
            self.settings.target,
            params,
            self.settings.upload,
        )
        .await
        .map_err(|_| ConfigError::LinkDown)?;
        publish(
            bus,
            "upload",
            parcel,
            format!(
                "{} parameters: {} ok, {} refused, {} timed out, {} unknown",
                report.params.len(),
                report.count(ParamStatus::Ok),
                report.count(ParamStatus::Refused),
                report.count(ParamStatus::TimedOut),
                report.count(ParamStatus::Unknown)
            ),
        );
        Ok(report)
    }

    async fn configure(
        &mut self,
        bus: &Bus,
        req: &ConfigureRequest,
    ) -> Result<ConfigureReport, ConfigError> {
        let rule = parse_rule(req.rule.as_deref())?;
        let name = req.parcel.folder_name()?;
        let (plan, gains) = self.gains(bus, &req.parcel, req.autotune, rule).await?;
        if req.upload {
            // Refuse before anything is written or sent: extrapolated or unvalidated gains do
            // not go to a vehicle.
            if let Some(reason) = gains.unfit() {
                return Err(ConfigError::NotUploadable { reason });
            }
            if self.vehicle.is_none() {
                return Err(ConfigError::NoVehicle);
            }
        }
        let folder = req
            .out_dir
            .clone()
            .unwrap_or_else(|| self.settings.output_dir.join(&name));
        let params = vehicle_params(&plan, &gains);
        let files = write_folder(&folder, &plan, &gains, &params, self.settings.target)?;
        publish(
            bus,
            "files",
            &name,
            format!("{} files in {}", files.len(), folder.display()),
        );
        let mut report = ConfigureReport {
            parcel: name.clone(),
            plan: summarize(&plan)?,
            gains,
            folder: folder.clone(),
            files,
            params,
            upload: None,
        };
        if req.upload {
            let up = self.upload(bus, &name, &report.params).await?;
            let path = folder.join(UPLOAD_REPORT_FILE);
            let text =
                serde_json::to_string_pretty(&up).map_err(|e| ConfigError::Files(e.to_string()))?;
            std::fs::write(&path, text)
                .map_err(|e| ConfigError::Files(format!("{}: {e}", path.display())))?;
            report.files.push(path);
            report.upload = Some(up);
        }
        Ok(report)
    }
}

fn gains_line(g: &Gains) -> String {
    let mut s = format!(
        "{:?} {}: roll P {:.4} I {:.3} D {:.5}, pitch P {:.4} I {:.3} D {:.5}",
        g.source, g.rule, g.roll.p, g.roll.i, g.roll.d, g.pitch.p, g.pitch.i, g.pitch.d
    );
    if let Some(c) = g.confidence {
        s.push_str(&format!(", confidence {c:.2}"));
    }
    if let Some(o) = &g.outside_hull {
        s.push_str(&format!(", outside the hull: {o}"));
    }
    if let Some(v) = &g.validation {
        s.push_str(if v.stable {
            ", validated stable"
        } else {
            ", NOT stable in validation"
        });
    }
    s
}

fn publish(bus: &Bus, kind: &str, parcel: &str, detail: String) {
    bus.publish(ConfiguratorEvent {
        kind: kind.into(),
        parcel: parcel.into(),
        detail,
    });
}

/// Writes the exporters' files, `gains.json` and `vehicle.params` into `folder`.
pub fn write_folder(
    folder: &Path,
    plan: &Plan,
    gains: &Gains,
    params: &[(String, ParamValue)],
    target: Target,
) -> Result<Vec<PathBuf>, ConfigError> {
    let mut files =
        export::write_all(plan, folder).map_err(|e| ConfigError::Files(e.to_string()))?;
    let write = |name: &str, text: String| -> Result<PathBuf, ConfigError> {
        let path = folder.join(name);
        std::fs::write(&path, text)
            .map_err(|e| ConfigError::Files(format!("{}: {e}", path.display())))?;
        Ok(path)
    };
    let json =
        serde_json::to_string_pretty(gains).map_err(|e| ConfigError::Files(e.to_string()))?;
    files.push(write(GAINS_FILE, json)?);
    files.push(write(
        VEHICLE_PARAMS_FILE,
        upload::qgc_params_file(
            target,
            params,
            &format!(
                "parcelgcs: rate gains ({:?}, {}) and control-allocation geometry (PX4 >= 1.14)",
                gains.source, gains.rule
            ),
        ),
    )?);
    Ok(files)
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod upload_tests;
