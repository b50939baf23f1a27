//! The Zenoh bridge against the eclipse-zenoh Python client (tests/python/zenoh_fleet.py, the
//! same version as the crate): a fleet of two daemons, each with its own SITL vehicle
//! (`sim::sitl::serve` on 127.0.0.1, port from the OS) and its bus, supervisor, vehicle link and
//! bridge in this process, joined as Zenoh clients to a router that the Python script opens
//! (there is no zenohd on PyPI) — over TLS with certificates made here by the `openssl` CLI
//! (Debian's; the venv has no Python `cryptography`), with Zenoh's user/password authentication
//! and Zenoh's ACL.
//!
//! What is checked: the operator sees both daemons' and both links' liveliness tokens, receives
//! each vehicle's state as JSON with the declared encoding, and its `arm` reaches the first sim
//! vehicle (the reply is the vehicle's COMMAND_ACK outcome, the telemetry then says armed, and the
//! daemon's own bus has the outcome requested by "zenoh"); the observer receives telemetry but its
//! `arm` to the second vehicle is refused by the router's ACL (no reply, and the second daemon
//! never saw a command); a wrong password cannot open a session; the two vehicles are told apart
//! by their keys (only the commanded one is armed). Then `Remote` (what `parcelgcs remote` runs)
//! lists both vehicles and disarms the first.
//!
//! The router's port is one the OS handed out a moment before (the Python API does not report the
//! port of a `:0` listener); every wait is on an event with an upper bound, never a sleep.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use parcelgcs_actors::bus::{CommandOutcome, VehicleState};
use parcelgcs_actors::mission::MissionClient;
use parcelgcs_actors::mission::logic::Target;
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::zenoh_bridge::client::Remote;
use parcelgcs_actors::zenoh_bridge::{CommandTargets, ZenohBridge, session_config};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_config::{MavAddress, VehicleConfig, ZenohConfig, ZenohMode};
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};
use parcelgcs_tests::{EVENT_TIMEOUT, Peer};

/// Passwords of the router's dictionary.
const DAEMON_PW: &str = "daemon-secret";
const OPERATOR_PW: &str = "operator-secret";
const OBSERVER_PW: &str = "observer-secret";

/// A CA, and a router certificate it signed for 127.0.0.1 (the endpoint's host, which the TLS
/// client checks against the certificate's subject alternative names).
fn make_certificates(dir: &Path) {
    let run = |args: &[&str]| {
        let out = std::process::Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("openssl runs");
        assert!(
            out.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1"];
    run(&[
        &["req", "-x509", "-nodes", "-days", "1"][..],
        &ec,
        &["-keyout", "ca.key", "-out", "ca.pem"],
        &["-subj", "/CN=parcelgcs test CA"],
    ]
    .concat());
    run(&[
        &["req", "-nodes"][..],
        &ec,
        &["-keyout", "router.key", "-out", "router.csr"],
        &["-subj", "/CN=localhost"],
    ]
    .concat());
    std::fs::write(
        dir.join("router.ext"),
        "subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n\
         keyUsage=digitalSignature\nextendedKeyUsage=serverAuth\n",
    )
    .unwrap();
    run(&[
        "x509",
        "-req",
        "-in",
        "router.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "router.pem",
        "-days",
        "1",
        "-extfile",
        "router.ext",
    ]);
}

/// A Zenoh client config file in Zenoh's JSON5, as `[zenoh].config_file` passes it through.
fn client_file(dir: &Path, name: &str, user: &str, password: &str) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.json5"));
    let ca = dir.join("ca.pem");
    std::fs::write(
        &path,
        serde_json::json!({
            "scouting": { "multicast": { "enabled": false } },
            "transport": {
                "auth": { "usrpwd": { "user": user, "password": password } },
                "link": { "tls": { "root_ca_certificate": ca } },
            },
        })
        .to_string(),
    )
    .unwrap();
    path
}

/// One daemon: its SITL vehicle, bus, supervisor, vehicle link and bridge.
struct Daemon {
    bus: Bus,
    sup: Supervisor,
    stop_sim: tokio::sync::oneshot::Sender<()>,
    sim: tokio::task::JoinHandle<Result<(), parcelgcs_sim::sitl::SitlError>>,
}

async fn start_daemon(name: &str, zenoh: &ZenohConfig) -> Daemon {
    let catalog = Catalog::default_catalog().unwrap();
    let drone = plan(&Platform::A.parcel(), &catalog, &PlanSettings::default())
        .unwrap()
        .drone();
    let (addr_tx, addr_rx) = tokio::sync::oneshot::channel();
    let (stop_sim, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sim = tokio::spawn(async move {
        serve(
            &drone,
            SitlConfig::default(),
            ServeOptions::default(),
            |a| {
                let _ = addr_tx.send(a);
            },
            async {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    let sim_addr = addr_rx.await.unwrap();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let (link, vehicle) =
        VehicleLink::new(VehicleConfig::new(MavAddress::UdpOut(sim_addr)), Vec::new());
    let link = Arc::new(link);
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    let targets = CommandTargets {
        mission: Some(MissionClient::new(
            vehicle.clone(),
            bus.clone(),
            Target {
                system: 1,
                component: 1,
            },
        )),
        vehicle: Some(vehicle),
        offboard: None,
        configurator: None,
    };
    let bridge = Arc::new(ZenohBridge::from_config(zenoh, name, targets).unwrap());
    sup.spawn(
        "zenoh",
        Stage::Logger,
        Restart::Backoff,
        false,
        move |ctx| {
            let bridge = bridge.clone();
            async move { bridge.run(ctx).await }
        },
    );
    Daemon {
        bus,
        sup,
        stop_sim,
        sim,
    }
}

/// The next event of the peer named `name`; an `error` event fails the test with its text.
async fn event(peer: &mut Peer, name: &str) -> serde_json::Value {
    loop {
        let v = peer.next().await;
        assert_ne!(v["event"], "error", "python side failed: {v}");
        if v["event"] == name {
            return v;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_daemons_are_told_apart_an_operator_arms_one_an_observer_and_a_wrong_password_are_refused()
 {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    make_certificates(d);
    std::fs::write(
        d.join("users.txt"),
        format!("daemon:{DAEMON_PW}\noperator:{OPERATOR_PW}\nobserver:{OBSERVER_PW}\n"),
    )
    .unwrap();
    let path = |f: &str| d.join(f).display().to_string();
    let (ca, cert, key, users) = (
        path("ca.pem"),
        path("router.pem"),
        path("router.key"),
        path("users.txt"),
    );
    let mut peer = Peer::start(
        "zenoh_fleet.py",
        &[
            "--ca",
            &ca,
            "--cert",
            &cert,
            "--key",
            &key,
            "--dictionary",
            &users,
            "--operator-password",
            OPERATOR_PW,
            "--observer-password",
            OBSERVER_PW,
            "--vehicles",
            "alpha,bravo",
        ],
    );
    let up = event(&mut peer, "router_up").await;
    let endpoint = up["endpoint"].as_str().unwrap().to_owned();

    let daemon_cfg = ZenohConfig {
        mode: Some(ZenohMode::Client),
        connect: vec![endpoint.clone()],
        listen: Vec::new(),
        config_file: Some(client_file(d, "daemon", "daemon", DAEMON_PW)),
        vehicle_name: None,
    };
    let alpha = start_daemon("alpha", &daemon_cfg).await;
    let bravo = start_daemon("bravo", &daemon_cfg).await;
    let mut alpha_outcomes = alpha.bus.subscribe::<CommandOutcome>();
    let mut bravo_outcomes = bravo.bus.subscribe::<CommandOutcome>();
    let mut alpha_states = alpha.bus.subscribe::<VehicleState>();

    let tokens = event(&mut peer, "tokens").await;
    assert_eq!(
        tokens["tokens"],
        serde_json::json!([
            "parcelgcs/alpha/alive/daemon",
            "parcelgcs/alpha/alive/link",
            "parcelgcs/bravo/alive/daemon",
            "parcelgcs/bravo/alive/link"
        ])
    );
    let telemetry = event(&mut peer, "telemetry").await;
    for v in ["alpha", "bravo"] {
        assert_eq!(
            telemetry["encodings"][v], "application/json;parcelgcs.VehicleState",
            "{telemetry}"
        );
        assert_eq!(telemetry["state"][v]["armed"], false, "{telemetry}");
        assert!(telemetry["state"][v]["mode"].is_string(), "{telemetry}");
    }

    let arm = event(&mut peer, "operator_arm").await;
    assert_eq!(arm["errors"], serde_json::json!([]), "{arm}");
    let reply = &arm["oks"][0];
    assert_eq!(reply["json"]["command"], "arm", "{arm}");
    assert_eq!(reply["json"]["result"], "accepted", "{arm}");
    // MAV_CMD_COMPONENT_ARM_DISARM.
    assert_eq!(reply["json"]["mav_cmd"], 400, "{arm}");
    assert_eq!(
        reply["encoding"], "application/json;parcelgcs.CommandReply",
        "{arm}"
    );
    let armed = event(&mut peer, "armed_seen").await;
    assert_eq!(armed["state"]["alpha"]["armed"], true, "{armed}");
    assert_eq!(
        armed["state"]["bravo"]["armed"], false,
        "the other vehicle is told apart: {armed}"
    );

    let observer = event(&mut peer, "observer_arm").await;
    assert_eq!(observer["subscribed"], true, "{observer}");
    assert_eq!(
        observer["oks"],
        serde_json::json!([]),
        "the ACL refuses an observer's command: {observer}"
    );
    assert_eq!(observer["state_after"]["armed"], false, "{observer}");

    let wrong = event(&mut peer, "wrong_password").await;
    assert_eq!(wrong["refused"], true, "{wrong}");
    event(&mut peer, "done").await;

    // The daemons' own view: alpha's link carried the operator's arm and the vehicle armed;
    // bravo's never saw a command.
    let outcome = tokio::time::timeout(EVENT_TIMEOUT, alpha_outcomes.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(outcome.msg.requested_by, "zenoh");
    assert_eq!(outcome.msg.result, "accepted");
    tokio::time::timeout(EVENT_TIMEOUT, async {
        while !alpha_states.recv().await.unwrap().msg.armed {}
    })
    .await
    .unwrap();
    assert!(
        bravo_outcomes.try_recv().is_none(),
        "the observer's command never reached bravo"
    );

    // The operator's client of `parcelgcs remote`.
    let operator_cfg = ZenohConfig {
        mode: Some(ZenohMode::Client),
        connect: vec![endpoint],
        listen: Vec::new(),
        config_file: Some(client_file(d, "operator", "operator", OPERATOR_PW)),
        vehicle_name: None,
    };
    let remote = Remote::open(session_config(&operator_cfg).unwrap())
        .await
        .unwrap();
    let listed = remote.vehicles(Duration::from_secs(5)).await.unwrap();
    let names: Vec<(&str, bool, bool)> = listed
        .iter()
        .map(|v| (v.name.as_str(), v.daemon, v.link))
        .collect();
    assert_eq!(names, [("alpha", true, true), ("bravo", true, true)]);
    let disarm = remote
        .command("alpha", "disarm", Duration::from_secs(10))
        .await
        .unwrap();
    assert_eq!(disarm["result"], "accepted", "{disarm}");
    remote.close().await.unwrap();

    for daemon in [alpha, bravo] {
        let report = daemon.sup.shutdown(Duration::from_secs(5)).await;
        assert!(report.stragglers.is_empty(), "{:?}", report.stragglers);
        let _ = daemon.stop_sim.send(());
        let _ = daemon.sim.await;
    }
    peer.finish().await;
}
