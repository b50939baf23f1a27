//! The actor and its control socket without a vehicle: plans, the shipped database's gains,
//! the folder of files, the refusals, the JSON-lines endpoint on a Unix socket in a temp dir.
//! (Uploads against the simulated vehicle and MAVSDK's ParamServer: tests/tests/params.rs.)

use parcelgcs_airframe::Platform;
use parcelgcs_airframe::export::px4::ParamValue;
use tokio_util::sync::CancellationToken;

use super::control::{self, ClientError, ControlRequest, ControlResponse};
use super::*;
use crate::bus::{Bus, BusCapacity, ConfiguratorEvent};
use crate::clock::Clock;
use crate::supervisor::ActorCtx;

fn start(dir: &Path) -> (ConfiguratorHandle, Bus, CancellationToken) {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let (actor, handle) = Configurator::new(
        ConfiguratorSettings {
            output_dir: dir.to_path_buf(),
            ..ConfiguratorSettings::default()
        },
        None,
    );
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "configurator",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    tokio::spawn(async move { actor.run(ctx).await.map_err(|e| e.to_string()) });
    (handle, bus, cancel)
}

#[tokio::test]
async fn platform_a_gets_the_planners_drone_and_database_gains_inside_the_hull() {
    let dir = tempfile::tempdir().unwrap();
    let (h, bus, cancel) = start(dir.path());
    let mut events = bus.subscribe::<ConfiguratorEvent>();
    let plan = h.plan(ParcelSpec::platform(Platform::A)).await.unwrap();
    let direct = plan_parcel(&ParcelSpec::platform(Platform::A), &PlanSettings::default()).unwrap();
    assert_eq!(plan.modules, direct.modules(), "the planner's own answer");
    assert!(plan.modules >= 4);
    assert!(plan.plan.is_object());
    let e = events.recv().await.unwrap();
    assert_eq!(e.msg.kind, "plan");
    assert_eq!(e.msg.parcel, "parcel_500x500x80mm_420g_A");

    let g = h
        .lookup_gains(ParcelSpec::platform(Platform::A))
        .await
        .unwrap();
    assert_eq!(g.source, GainsSource::Database);
    assert!(g.outside_hull.is_none(), "A is a grid point");
    assert!(g.confidence.unwrap() > 0.5, "{g:?}");
    assert!(g.roll.p > 0.0 && g.pitch.p > 0.0);
    assert!(g.unfit().is_none());
    let names: Vec<String> = g.params().into_iter().map(|(n, _)| n).collect();
    assert_eq!(
        names,
        [
            "MC_ROLLRATE_P",
            "MC_ROLLRATE_I",
            "MC_ROLLRATE_D",
            "MC_ROLLRATE_K",
            "MC_PITCHRATE_P",
            "MC_PITCHRATE_I",
            "MC_PITCHRATE_D",
            "MC_PITCHRATE_K"
        ]
    );
    cancel.cancel();
}

#[tokio::test]
async fn configure_writes_the_parcels_folder_with_gains_and_a_qgc_file_of_gains_and_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let (h, _bus, cancel) = start(dir.path());
    let r = h
        .configure(ConfigureRequest {
            parcel: ParcelSpec::platform(Platform::C),
            ..ConfigureRequest::default()
        })
        .await
        .unwrap();
    assert_eq!(r.folder, dir.path().join("parcel_1000x250x80mm_420g_C"));
    assert!(r.upload.is_none() && r.ok());
    for f in [
        "plan.json",
        "parcel_drone.params",
        GAINS_FILE,
        VEHICLE_PARAMS_FILE,
    ] {
        assert!(r.folder.join(f).exists(), "{f} written");
        assert!(r.files.contains(&r.folder.join(f)));
    }
    let qgc = std::fs::read_to_string(r.folder.join(VEHICLE_PARAMS_FILE)).unwrap();
    let rows: Vec<Vec<&str>> = qgc
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split('\t').collect())
        .collect();
    assert_eq!(rows.len(), r.params.len());
    let count = rows
        .iter()
        .find(|c| c[2] == "CA_ROTOR_COUNT")
        .expect("geometry in the file");
    assert_eq!(count[3], r.plan.modules.to_string());
    assert_eq!(count[4], "6", "INT32");
    let p = rows.iter().find(|c| c[2] == "MC_ROLLRATE_P").unwrap();
    assert_eq!(p[4], "9", "REAL32");
    assert_eq!(
        p[3].parse::<f32>().unwrap(),
        r.gains.roll.p as f32,
        "the file holds the looked-up gain"
    );
    let json: Gains =
        serde_json::from_str(&std::fs::read_to_string(r.folder.join(GAINS_FILE)).unwrap()).unwrap();
    // serde_json reads floats to within an ULP.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
    assert!(close(json.roll.i, r.gains.roll.i) && close(json.pitch.i, r.gains.pitch.i));
    assert_eq!(json.source, r.gains.source);
    cancel.cancel();
}

#[tokio::test]
async fn uploads_without_a_vehicle_and_extrapolated_gains_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let (h, _bus, cancel) = start(dir.path());
    let e = h
        .upload(vec![("MC_ROLLRATE_P".into(), ParamValue::Real(0.1))])
        .await
        .unwrap_err();
    assert_eq!(e, ConfigError::NoVehicle);
    // 3 m x 3 m and 20 kg is far outside the database's parcels.
    let big = ParcelSpec {
        length_m: Some(3.0),
        width_m: Some(3.0),
        height_m: Some(0.3),
        mass_kg: Some(20.0),
        ..ParcelSpec::default()
    };
    let e = h
        .configure(ConfigureRequest {
            parcel: big.clone(),
            upload: true,
            ..ConfigureRequest::default()
        })
        .await;
    match e {
        Err(ConfigError::NotUploadable { reason }) => {
            assert!(reason.contains("extrapolation"), "{reason}")
        }
        // A parcel the planner cannot fly is refused earlier, which is also a refusal.
        Err(ConfigError::Plan(_)) => {}
        other => panic!("expected a refusal, got {other:?}"),
    }
    let e = h.autotune(big, Some("fast")).await.unwrap_err();
    assert!(matches!(e, ConfigError::BadRule { .. }), "{e}");
    cancel.cancel();
}

#[tokio::test]
async fn the_control_socket_answers_json_lines_and_a_client_without_daemon_is_told_so() {
    let dir = tempfile::tempdir().unwrap();
    let (h, _bus, cancel) = start(dir.path());
    let path = dir.path().join("run/parcelgcs.sock");
    let listener = control::bind(&path).await.unwrap();
    let server = tokio::spawn(control::serve(
        listener,
        path.clone(),
        h.clone(),
        cancel.clone(),
    ));
    assert!(
        matches!(
            control::bind(&path).await,
            Err(control::BindError::InUse { .. })
        ),
        "a second daemon must not take the socket"
    );
    let pong = control::request(&path, &ControlRequest::Ping)
        .await
        .unwrap();
    assert!(matches!(pong, ControlResponse::Pong { .. }));
    let plan = control::request(
        &path,
        &ControlRequest::Plan {
            parcel: ParcelSpec::platform(Platform::B),
        },
    )
    .await
    .unwrap();
    let ControlResponse::Plan { plan } = plan else {
        panic!("{plan:?}")
    };
    assert!(plan.modules >= 4);
    let err = control::request(
        &path,
        &ControlRequest::LookupGains {
            parcel: ParcelSpec::default(),
        },
    )
    .await
    .unwrap();
    assert!(
        matches!(&err, ControlResponse::Error { error } if error.contains("length_m is required")),
        "{err:?}"
    );

    // A raw line that is not a request gets an error line, and the connection stays usable.
    let stream = tokio::net::UnixStream::connect(&path).await.unwrap();
    let (r, mut w) = stream.into_split();
    use tokio::io::{AsyncBufReadExt, AsyncWriteExt};
    w.write_all(b"{\"op\":\"fly\"}\n{\"op\":\"ping\"}\n")
        .await
        .unwrap();
    let mut lines = tokio::io::BufReader::new(r).lines();
    let first: ControlResponse =
        serde_json::from_str(&lines.next_line().await.unwrap().unwrap()).unwrap();
    assert!(matches!(first, ControlResponse::Error { .. }), "{first:?}");
    let second: ControlResponse =
        serde_json::from_str(&lines.next_line().await.unwrap().unwrap()).unwrap();
    assert!(matches!(second, ControlResponse::Pong { .. }));

    cancel.cancel();
    server.await.unwrap();
    assert!(!path.exists(), "the socket file is removed at shutdown");
    let e = control::request(&path, &ControlRequest::Ping)
        .await
        .unwrap_err();
    assert!(matches!(e, ClientError::NoSocket { .. }), "{e}");
    assert!(e.to_string().contains("no daemon listens"));
}

#[test]
fn a_configure_request_is_plain_json_tagged_by_op() {
    let req = ControlRequest::Configure(ConfigureRequest {
        parcel: ParcelSpec::platform(Platform::D),
        autotune: true,
        upload: true,
        ..ConfigureRequest::default()
    });
    let text = serde_json::to_string(&req).unwrap();
    assert_eq!(
        text,
        r#"{"op":"configure","parcel":{"platform":"D"},"autotune":true,"upload":true}"#
    );
    assert_eq!(serde_json::from_str::<ControlRequest>(&text).unwrap(), req);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_autotune_runs_off_the_actor_and_returns_validated_gains_near_the_databases() {
    let dir = tempfile::tempdir().unwrap();
    let (h, bus, cancel) = start(dir.path());
    let mut events = bus.subscribe::<ConfiguratorEvent>();
    let tuned = h
        .autotune(ParcelSpec::platform(Platform::A), None)
        .await
        .unwrap();
    assert_eq!(tuned.source, GainsSource::Autotune);
    assert_eq!(tuned.rule, "classic");
    let v = tuned.validation.expect("an autotune is validated");
    assert!(v.stable, "{v:?}");
    assert!(tuned.unfit().is_none());
    // A is a grid point of the shipped database, tuned the same way.
    let db = h
        .lookup_gains(ParcelSpec::platform(Platform::A))
        .await
        .unwrap();
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(rel(tuned.roll.p, db.roll.p) < 0.15, "{tuned:?} vs {db:?}");
    assert!(rel(tuned.pitch.p, db.pitch.p) < 0.15, "{tuned:?} vs {db:?}");
    let kinds: Vec<String> = std::iter::from_fn(|| events.try_recv().map(|e| e.msg.kind)).collect();
    assert!(kinds.contains(&"autotune".to_string()), "{kinds:?}");
    cancel.cancel();
}

#[tokio::test(start_paused = true)]
async fn a_vehicle_that_never_answers_times_out_after_exactly_the_configured_attempts() {
    use crate::vehicle::VehicleLink;
    use parcelgcs_config::{MavAddress, VehicleConfig};
    // The link is built but not run: what is sent waits in its mailbox, and nothing answers.
    let (link, vehicle) = VehicleLink::new(
        VehicleConfig::new(MavAddress::UdpOut("127.0.0.1:9".parse().unwrap())),
        Vec::new(),
    );
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let settings = UploadSettings {
        timeout_ns: 1_000_000_000,
        retries: 3,
        window: 4,
        ..UploadSettings::default()
    };
    let params: Vec<(String, ParamValue)> = (0..6)
        .map(|i| (format!("CA_ROTOR{i}_PX"), ParamValue::Real(0.1)))
        .collect();
    let started = tokio::time::Instant::now();
    let report = upload_params(&vehicle, &bus, Target::default(), &params, settings)
        .await
        .unwrap();
    // Four PARAM_SETs and four PARAM_REQUEST_READs a second apart, then the verdict.
    assert_eq!(started.elapsed(), std::time::Duration::from_secs(8));
    assert_eq!(report.count(ParamStatus::TimedOut), 6, "{report:#?}");
    for p in &report.params[..4] {
        assert_eq!((p.sets_sent, p.reads_sent), (4, 4), "{p:?}");
    }
    for p in &report.params[4..] {
        assert_eq!(p.sets_sent, 0, "a silent window stops the rest: {p:?}");
    }
    // Once the link is gone for good, the upload says so instead of reporting time-outs.
    drop(link);
    assert_eq!(
        upload_params(&vehicle, &bus, Target::default(), &params, settings).await,
        Err(UploadError::LinkDown)
    );
}
