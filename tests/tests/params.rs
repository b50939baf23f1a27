//! Verified parameter uploads (the configurator's `upload_params`) over a real vehicle link on
//! 127.0.0.1: against the SITL vehicle (`sim::sitl::serve`, port 0) — the gains and the
//! control-allocation geometry of a planned drone land and read back, a wrong-typed value is
//! refused, an unknown name is reported unknown, a vanished vehicle times out — and against a
//! third-party parameter server, MAVSDK's ParamServer from its wheel (tests/python/
//! param_server.py), which must end up holding what we sent, INT32 values included, and a
//! PX4-like server on pymavlink's codec (tests/python/param_server_pymavlink.py) that refuses an
//! out-of-range value by echoing the old one and ignores a wrong type or an unknown name.

use std::sync::Arc;
use std::time::Duration;

use parcelgcs_actors::bus::{LinkEvent, ParamUploadResult};
use parcelgcs_actors::configurator::{
    GainsSource, ParamStatus, ParcelSpec, Target, UploadSettings, lookup, plan_parcel,
    upload_params, vehicle_params,
};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::{VehicleHandle, VehicleLink};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::export::px4::ParamValue;
use parcelgcs_airframe::gains::{GainsDb, Interpolator, default_database_path};
use parcelgcs_airframe::{PlanSettings, Platform};
use parcelgcs_config::{MavAddress, VehicleConfig};
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};
use parcelgcs_tests::{EVENT_TIMEOUT, Peer};
use tokio::sync::oneshot;

async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(EVENT_TIMEOUT, f)
        .await
        .expect("finished in time")
}

fn start_link(address: MavAddress) -> (Supervisor, VehicleHandle, Bus) {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let (link, handle) = VehicleLink::new(VehicleConfig::new(address), Vec::new());
    let link = Arc::new(link);
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    (sup, handle, bus)
}

/// A link listening on 127.0.0.1 and the Python parameter server `script` connecting to it,
/// returned once the peer says it is ready and the link is up.
async fn start_with_peer(script: &str) -> (Supervisor, VehicleHandle, Bus, Peer) {
    let (sup, handle, bus) = start_link(MavAddress::UdpIn("127.0.0.1:0".parse().unwrap()));
    let port = within(handle.local_addr()).await.unwrap().port();
    let mut links = bus.subscribe::<LinkEvent>();
    let mut peer = Peer::start(script, &[&port.to_string()]);
    peer.wait_event("ready").await;
    within(async { while !links.recv().await.unwrap().msg.up {} }).await;
    (sup, handle, bus, peer)
}

/// Short timeouts: loopback answers in well under a millisecond.
fn fast() -> UploadSettings {
    UploadSettings {
        timeout_ns: 200_000_000,
        retries: 2,
        ..UploadSettings::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_sim_vehicle_takes_the_database_gains_and_geometry_and_refuses_what_px4_would() {
    let spec = ParcelSpec::platform(Platform::B);
    let plan = plan_parcel(&spec, &PlanSettings::default()).unwrap();
    let db = GainsDb::open_read_only(&default_database_path()).unwrap();
    let ip = Interpolator::new(&db.tuned().unwrap()).unwrap();
    let gains = lookup(&ip, &plan).unwrap();
    assert_eq!(gains.source, GainsSource::Database);
    let mut params = vehicle_params(&plan, &gains);
    let good = params.len();

    let drone = plan.drone();
    let (addr_tx, addr_rx) = oneshot::channel();
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let sim = tokio::spawn(async move {
        serve(
            &drone,
            SitlConfig::default(),
            ServeOptions::default(),
            move |a| {
                let _ = addr_tx.send(a);
            },
            async {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    let addr = addr_rx.await.unwrap();
    let (sup, handle, bus) = start_link(MavAddress::UdpOut(addr));
    let mut links = bus.subscribe::<LinkEvent>();
    within(async { while !links.recv().await.unwrap().msg.up {} }).await;

    // What PX4 refuses: an INT32 parameter sent as REAL32; a rotor PX4 v1.14 has no slot for.
    params.push(("CA_AIRFRAME".into(), ParamValue::Real(0.0)));
    params.push(("CA_ROTOR15_PX".into(), ParamValue::Real(0.1)));
    let mut results = bus.subscribe::<ParamUploadResult>();
    let report = within(upload_params(
        &handle,
        &bus,
        Target::default(),
        &params,
        fast(),
    ))
    .await
    .unwrap();

    for p in &report.params[..good] {
        assert_eq!(p.status, ParamStatus::Ok, "{p:?}");
        assert_eq!(p.vehicle_value.as_ref(), Some(&p.requested), "{p:?}");
        assert_eq!((p.sets_sent, p.reads_sent), (1, 1), "{p:?}");
    }
    let count = report
        .params
        .iter()
        .find(|p| p.name == "CA_ROTOR_COUNT")
        .unwrap();
    assert_eq!(
        count.vehicle_value,
        Some(ParamValue::Int(plan.modules() as i32)),
        "an INT32 read back byte-wise"
    );
    let wrong = &report.params[good];
    assert_eq!(wrong.status, ParamStatus::Refused, "{wrong:?}");
    assert!(wrong.detail.contains("type mismatch"), "{}", wrong.detail);
    let unknown = &report.params[good + 1];
    assert_eq!(unknown.status, ParamStatus::Unknown, "{unknown:?}");
    assert!(!report.all_ok());

    // Every verdict is on the bus, for the MCAP log.
    for p in &report.params {
        let r = within(results.recv()).await.unwrap();
        assert_eq!(r.msg.name, p.name);
        assert_eq!(r.msg.status, p.status.name());
    }

    // The vehicle goes away: nothing answers, and that is what the report says.
    let _ = stop_tx.send(());
    sim.await.unwrap().unwrap();
    let gone = within(upload_params(
        &handle,
        &bus,
        Target::default(),
        &[
            ("MC_ROLLRATE_P".into(), ParamValue::Real(0.1)),
            ("MC_PITCHRATE_P".into(), ParamValue::Real(0.1)),
        ],
        UploadSettings {
            timeout_ns: 50_000_000,
            retries: 1,
            ..UploadSettings::default()
        },
    ))
    .await
    .unwrap();
    assert_eq!(gone.count(ParamStatus::TimedOut), 2, "{gone:#?}");
    assert_eq!(gone.params[0].sets_sent, 2);
    assert_eq!(gone.params[0].reads_sent, 2);
    sup.shutdown(Duration::from_secs(2)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavsdk_param_server_holds_what_was_uploaded_and_an_unknown_name_is_reported() {
    let (sup, handle, bus, mut peer) = start_with_peer("param_server.py").await;

    let params = vec![
        ("MC_ROLLRATE_P".to_string(), ParamValue::Real(0.0731)),
        ("MC_ROLLRATE_I".to_string(), ParamValue::Real(2.25)),
        ("CA_ROTOR_COUNT".to_string(), ParamValue::Int(6)),
        ("CA_ROTOR0_PX".to_string(), ParamValue::Real(-0.125)),
        ("NOT_A_PARAM".to_string(), ParamValue::Real(1.0)),
    ];
    let report = within(upload_params(
        &handle,
        &bus,
        Target::default(),
        &params,
        fast(),
    ))
    .await
    .unwrap();
    for p in &report.params[..4] {
        assert_eq!(p.status, ParamStatus::Ok, "{p:?}");
    }
    let last = &report.params[4];
    assert_eq!(last.status, ParamStatus::Unknown, "{last:?}");

    peer.say("dump").await;
    let held = peer.wait_event("params").await;
    assert_eq!(held["int"]["CA_ROTOR_COUNT"], 6, "{held}");
    for (name, want) in [
        ("MC_ROLLRATE_P", 0.0731f32),
        ("MC_ROLLRATE_I", 2.25),
        ("CA_ROTOR0_PX", -0.125),
    ] {
        let got = held["float"][name].as_f64().unwrap() as f32;
        assert_eq!(got, want, "{name} in MAVSDK's store");
    }
    assert!(held["float"].get("NOT_A_PARAM").is_none());
    peer.finish().await;
    sup.shutdown(Duration::from_secs(2)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pymavlink_px4_like_server_refuses_out_of_range_and_wrong_types_and_ignores_unknowns() {
    let (sup, handle, bus, mut peer) = start_with_peer("param_server_pymavlink.py").await;

    let params = vec![
        ("MC_ROLLRATE_P".to_string(), ParamValue::Real(0.0731)),
        ("CA_ROTOR_COUNT".to_string(), ParamValue::Int(6)),
        // Above the parameter's 0.01 maximum: the server keeps 0.003 and echoes it.
        ("MC_ROLLRATE_D".to_string(), ParamValue::Real(0.02)),
        // An INT32 parameter sent as REAL32: no answer to the set, the read shows the INT32.
        ("CA_AIRFRAME".to_string(), ParamValue::Real(1.0)),
        ("NOT_A_PARAM".to_string(), ParamValue::Int(1)),
    ];
    let report = within(upload_params(
        &handle,
        &bus,
        Target::default(),
        &params,
        fast(),
    ))
    .await
    .unwrap();
    let status: Vec<ParamStatus> = report.params.iter().map(|p| p.status).collect();
    assert_eq!(
        status,
        [
            ParamStatus::Ok,
            ParamStatus::Ok,
            ParamStatus::Refused,
            ParamStatus::Refused,
            ParamStatus::Unknown
        ],
        "{report:#?}"
    );
    let d = &report.params[2];
    assert_eq!(d.vehicle_value, Some(ParamValue::Real(0.003)), "{d:?}");
    assert!(d.detail.contains("vehicle holds 0.003"), "{}", d.detail);
    let a = &report.params[3];
    assert_eq!(a.vehicle_value, Some(ParamValue::Int(0)), "{a:?}");

    peer.say("dump").await;
    let held = peer.wait_event("params").await;
    assert_eq!(held["values"]["CA_ROTOR_COUNT"], 6, "{held}");
    assert_eq!(
        held["values"]["MC_ROLLRATE_P"].as_f64().unwrap() as f32,
        0.0731
    );
    assert_eq!(held["values"]["MC_ROLLRATE_D"], 0.003);
    assert_eq!(held["values"]["CA_AIRFRAME"], 0);
    peer.finish().await;
    sup.shutdown(Duration::from_secs(2)).await;
}
