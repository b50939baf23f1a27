//! The key space and the command mapping without Zenoh; then a bridge and an operator's
//! [`Remote`] in one process, two Zenoh peers over TCP on 127.0.0.1 (multicast scouting off, so
//! nothing else on the machine joins), waiting on liveliness and on samples, never on a sleep.
//!
//! Zenoh's stable API does not report the port a `tcp/127.0.0.1:0` listener was given, so the
//! listening peer's port is one the OS handed out a moment before (bound, read, released).

use std::time::Duration;

use parcelgcs_config::{ZenohConfig, ZenohMode};
use parcelgcs_protocols::mav::common::MavCmd;
use tokio_util::sync::CancellationToken;

use super::client::Remote;
use super::commands::{Command, CommandTargets};
use super::*;
use crate::bus::{Bus, BusCapacity, LinkEvent, MavlinkFrame, VehicleState};
use crate::clock::Clock;
use crate::supervisor::ActorCtx;

const WAIT: Duration = Duration::from_secs(10);

#[test]
fn telemetry_keys_are_the_bus_topic_under_the_vehicle_name_and_parse_back() {
    let key = keys::telemetry("parcel1", "/vehicle/state");
    assert_eq!(key, "parcelgcs/parcel1/vehicle/state");
    assert_eq!(
        keys::parse_telemetry(&key),
        Some(("parcel1", "/vehicle/state".to_owned()))
    );
    assert_eq!(keys::parse_telemetry("other/parcel1/vehicle/state"), None);
    assert_eq!(keys::parse_telemetry("parcelgcs/parcel1"), None);
}

#[test]
fn liveliness_keys_name_the_vehicle_and_what_is_alive() {
    assert_eq!(keys::alive_daemon("a-1"), "parcelgcs/a-1/alive/daemon");
    assert_eq!(
        keys::parse_alive(&keys::alive_link("a-1")),
        Some(("a-1", "link"))
    );
    assert_eq!(keys::parse_alive("parcelgcs/a-1/alive/link/extra"), None);
    assert_eq!(keys::parse_alive("parcelgcs/a-1/vehicle/state"), None);
    assert_eq!(keys::last_chunk(&keys::command("a", "arm")), "arm");
}

#[test]
fn every_command_name_parses_back_to_its_command() {
    for c in Command::ALL {
        assert_eq!(Command::parse(c.name()), Some(c));
    }
    assert_eq!(Command::parse("fly_away"), None);
}

#[test]
fn vehicle_commands_are_the_px4_command_longs() {
    let req = |c: Command| c.vehicle_request("zenoh").unwrap();
    let arm = req(Command::Arm);
    assert_eq!(arm.command, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert_eq!(arm.params[0], 1.0);
    assert_eq!(arm.requested_by, "zenoh");
    assert_eq!(req(Command::Disarm).params[0], 0.0);
    let takeoff = req(Command::Takeoff);
    assert_eq!(takeoff.command, MavCmd::MAV_CMD_NAV_TAKEOFF);
    assert!(takeoff.params[6].is_nan(), "NaN altitude: MIS_TAKEOFF_ALT");
    let hold = req(Command::Hold);
    assert_eq!(hold.command, MavCmd::MAV_CMD_DO_SET_MODE);
    // PX4 AUTO.LOITER: custom mode flag 1, main mode 4 (AUTO), sub mode 3 (LOITER).
    assert_eq!(&hold.params[..3], &[1.0, 4.0, 3.0]);
    assert_eq!(req(Command::Land).command, MavCmd::MAV_CMD_NAV_LAND);
    assert_eq!(
        req(Command::Rtl).command,
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
    );
    for c in [
        Command::Abort,
        Command::StartMission,
        Command::StartExperiment,
    ] {
        assert!(
            c.vehicle_request("zenoh").is_none(),
            "{c:?} goes through an actor"
        );
    }
}

#[test]
fn the_section_s_mode_and_endpoints_override_the_passed_through_file() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("z.json5");
    std::fs::write(
        &file,
        r#"{ mode: "peer", connect: { endpoints: ["tcp/10.0.0.1:7447"] },
             transport: { auth: { usrpwd: { user: "daemon", password: "pw" } } } }"#,
    )
    .unwrap();
    let cfg = ZenohConfig {
        mode: Some(ZenohMode::Client),
        connect: vec!["tls/127.0.0.1:7447".into()],
        listen: Vec::new(),
        config_file: Some(file),
        vehicle_name: None,
    };
    let z = session_config(&cfg).unwrap();
    assert_eq!(z.get_json("mode").unwrap(), "\"client\"");
    assert_eq!(
        z.get_json("connect/endpoints").unwrap(),
        r#"["tls/127.0.0.1:7447"]"#
    );
    assert_eq!(
        z.get_json("transport/auth/usrpwd/user").unwrap(),
        "\"daemon\"",
        "the file's own keys are kept"
    );
    let missing = ZenohConfig {
        config_file: Some(dir.path().join("absent.json5")),
        ..ZenohConfig::default()
    };
    assert!(matches!(
        session_config(&missing),
        Err(SessionConfigError::File { .. })
    ));
}

/// A port the OS handed out and released (see the module doc).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn peer_config(listen: Option<u16>, connect: Option<u16>) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    if let Some(p) = listen {
        c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{p}\"]"))
            .unwrap();
    }
    if let Some(p) = connect {
        c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{p}\"]"))
            .unwrap();
    }
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_sees_the_daemon_alive_gets_its_telemetry_as_json_and_a_refusal_without_a_vehicle()
 {
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let port = free_port();
    let bridge = ZenohBridge::new(
        "unit1",
        peer_config(Some(port), None),
        CommandTargets::default(),
    );
    let cancel = CancellationToken::new();
    let ctx = ActorCtx {
        name: "zenoh",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let run = tokio::spawn(async move { bridge.run(ctx).await.map_err(|e| e.to_string()) });

    let remote = Remote::open(peer_config(None, Some(port))).await.unwrap();
    remote.wait_alive("unit1", "daemon", WAIT).await.unwrap();
    let mut watch = remote.watch("unit1", "**").await.unwrap();

    // Heartbeats come once a second on a real link; here one every 10 ms until the first is
    // seen, which is as soon as the subscription has reached the bridge.
    let state = VehicleState {
        system_id: 1,
        component_id: 1,
        armed: false,
        mode: "POSCTL".into(),
        custom_mode: 3 << 16,
        base_mode: 1,
        system_status: 3,
        autopilot: 12,
        vehicle_type: 2,
    };
    let publisher = {
        let bus = bus.clone();
        let state = state.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(10));
            loop {
                tick.tick().await;
                // A raw frame on each turn too: it must never reach Zenoh.
                bus.publish(MavlinkFrame {
                    link: "vehicle".into(),
                    direction: crate::bus::Direction::In,
                    system_id: 1,
                    component_id: 1,
                    msg_id: 0,
                    bytes: vec![0xfd],
                });
                bus.publish(state.clone());
            }
        })
    };
    let sample = tokio::time::timeout(WAIT, async {
        loop {
            let t = watch.next().await.unwrap();
            assert!(!t.topic.starts_with("/mavlink"), "raw frames stay local");
            if t.topic == "/vehicle/state" {
                return t;
            }
        }
    })
    .await
    .unwrap();
    assert_eq!(sample.vehicle, "unit1");
    assert_eq!(sample.encoding, "application/json;parcelgcs.VehicleState");
    assert_eq!(sample.json["mode"], "POSCTL");
    assert_eq!(sample.json["armed"], false);

    // The heartbeat declared the link's token; a link-down event takes it away.
    remote.wait_alive("unit1", "link", WAIT).await.unwrap();
    publisher.abort();
    let listed = remote.vehicles(Duration::from_secs(2)).await.unwrap();
    assert_eq!(listed.len(), 1, "{listed:?}");
    assert!(listed[0].daemon && listed[0].link && listed[0].name == "unit1");

    let err = remote
        .command("unit1", "arm", Duration::from_secs(5))
        .await
        .unwrap_err();
    assert!(
        matches!(&err, client::RemoteError::Refused { detail, .. } if detail.contains("needs a vehicle link")),
        "{err}"
    );
    let err = remote
        .command("unit1", "fly_away", Duration::from_secs(5))
        .await
        .unwrap_err();
    assert!(err.to_string().contains("unknown command"), "{err}");

    bus.publish(LinkEvent {
        up: false,
        system_id: 1,
        reason: "test".into(),
    });
    let gone = tokio::time::timeout(WAIT, async {
        loop {
            let l = remote.vehicles(Duration::from_secs(1)).await.unwrap();
            if l.first().is_some_and(|v| !v.link) {
                return l;
            }
        }
    })
    .await
    .unwrap();
    assert!(gone[0].daemon);

    cancel.cancel();
    run.await.unwrap().unwrap();
    remote.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_plans_a_parcel_and_looks_its_gains_up_through_the_configurator_queryables() {
    use crate::configurator::{Configurator, ConfiguratorSettings};
    let dir = tempfile::tempdir().unwrap();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = |name| ActorCtx {
        name,
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let (configurator, handle) = Configurator::new(
        ConfiguratorSettings {
            output_dir: dir.path().to_path_buf(),
            ..ConfiguratorSettings::default()
        },
        None,
    );
    let configurator = tokio::spawn(configurator.run(ctx("configurator")));
    let port = free_port();
    let bridge = ZenohBridge::new(
        "unit2",
        peer_config(Some(port), None),
        CommandTargets {
            configurator: Some(handle),
            ..CommandTargets::default()
        },
    );
    let bridge_ctx = ctx("zenoh");
    let run = tokio::spawn(async move { bridge.run(bridge_ctx).await.map_err(|e| e.to_string()) });
    let remote = Remote::open(peer_config(None, Some(port))).await.unwrap();
    remote.wait_alive("unit2", "daemon", WAIT).await.unwrap();

    let parcel = serde_json::json!({ "platform": "A" });
    let plan = remote.config("unit2", "plan", &parcel, WAIT).await.unwrap();
    assert!(plan["modules"].as_u64().unwrap() >= 4, "{plan}");
    assert!(
        plan["mass_kg"].as_f64().unwrap() > 0.42,
        "parcel A is 420 g: {plan}"
    );
    let gains = remote
        .config("unit2", "gains", &parcel, WAIT)
        .await
        .unwrap();
    assert_eq!(gains["source"], "database", "{gains}");
    assert!(gains["roll"]["p"].as_f64().unwrap() > 0.0, "{gains}");

    let bad = remote
        .config("unit2", "plan", &serde_json::json!({ "wings": 2 }), WAIT)
        .await
        .unwrap_err();
    assert!(bad.to_string().contains("not a parcel spec"), "{bad}");
    let upload = remote
        .config(
            "unit2",
            "upload",
            &serde_json::json!([["MC_ROLLRATE_P", { "Real": 0.15 }]]),
            WAIT,
        )
        .await
        .unwrap_err();
    assert!(upload.to_string().contains("no vehicle link"), "{upload}");

    cancel.cancel();
    run.await.unwrap().unwrap();
    configurator.await.unwrap().unwrap();
    remote.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn start_experiment_is_answered_with_the_offboard_actor_s_preflight_report_and_abort_reaches_it()
 {
    use crate::offboard::{OffboardActor, OffboardSettings};
    use crate::vehicle::VehicleLink;
    use parcelgcs_airframe::trajectory::Trajectory;
    use parcelgcs_config::{MavAddress, OffboardConfig, VehicleConfig};

    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let cancel = CancellationToken::new();
    let ctx = |name| ActorCtx {
        name,
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    // A vehicle link that is never run: no heartbeat ever comes, so the pre-flight check must
    // refuse the flight (its "link" item fails) and nothing is commanded.
    let (_link, vehicle) = VehicleLink::new(
        VehicleConfig::new(MavAddress::UdpOut("127.0.0.1:9".parse().unwrap())),
        Vec::new(),
    );
    let (settings, table2) = OffboardSettings::from_config(&OffboardConfig::default());
    let (actor, offboard) =
        OffboardActor::new(settings, Trajectory::new(table2).unwrap(), vehicle.clone());
    let actor = tokio::spawn(actor.run(ctx("offboard")));
    let port = free_port();
    let bridge = ZenohBridge::new(
        "unit3",
        peer_config(Some(port), None),
        CommandTargets {
            vehicle: Some(vehicle),
            offboard: Some(offboard),
            ..CommandTargets::default()
        },
    );
    let bridge_ctx = ctx("zenoh");
    let run = tokio::spawn(async move { bridge.run(bridge_ctx).await.map_err(|e| e.to_string()) });
    let remote = Remote::open(peer_config(None, Some(port))).await.unwrap();
    remote.wait_alive("unit3", "daemon", WAIT).await.unwrap();

    let started = remote
        .command("unit3", "start_experiment", WAIT)
        .await
        .unwrap();
    assert_eq!(started["result"], "denied", "{started}");
    assert_eq!(started["preflight"]["passed"], false, "{started}");
    let items = started["preflight"]["items"].as_array().unwrap();
    let link = items.iter().find(|i| i["name"] == "link").unwrap();
    assert_eq!(link["status"], "fail", "{started}");

    let aborted = remote.command("unit3", "abort", WAIT).await.unwrap();
    assert_eq!(aborted["result"], "requested", "{aborted}");

    cancel.cancel();
    run.await.unwrap().unwrap();
    actor.await.unwrap().unwrap();
    remote.close().await.unwrap();
}
