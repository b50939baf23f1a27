//! Battery safety end to end: pydronecan plays sixteen propulsion modules through its own SLCAN
//! driver on one end of a socat pty pair; the battery actor reads the other end; pymavlink plays
//! the PX4 vehicle (tests/python/fake_px4.py) that the actor's commands reach through the
//! vehicle link. Driving modules below the threshold must bring the configured actions, each
//! within the stated time.
//!
//! The stated time: a module held under the threshold counts as discharged after
//! `discharged_hold_ms`; the policy then decides at once and the vehicle link sends the command.
//! We allow the hold plus [`SLACK`] from the moment the Python peer confirms it wrote the low
//! reading to the moment pymavlink receives the COMMAND_LONG: two report periods (100 ms each)
//! and the scheduling of four processes on two shared cores.

use std::collections::BTreeSet;
use std::process::Stdio;
use std::sync::Arc;
use std::time::{Duration, Instant};

use parcelgcs_actors::battery::BatteryActor;
use parcelgcs_actors::bus::{BatteryModule, CanLinkStats, SafetyEvent, Subscriber};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::{Bus, BusCapacity, Clock, Topic};
use parcelgcs_config::{BatteryConfig, BatteryModuleConfig, CanAddress, MavAddress, VehicleConfig};
use parcelgcs_tests::{EVENT_TIMEOUT, Peer};
use tokio::io::{AsyncBufReadExt, BufReader};

const FIRST_NODE: u8 = 20;
const MODULES: u8 = 16;
const HOLD_MS: u64 = 500;
const LOST_MS: u64 = 1500;
const SLACK: Duration = Duration::from_millis(2000);
/// MAV_CMD_NAV_RETURN_TO_LAUNCH and MAV_CMD_NAV_LAND.
const RTL: u64 = 20;
const LAND: u64 = 21;

/// A socat pty pair; killed on drop.
struct PtyPair {
    _child: tokio::process::Child,
    a: String,
    b: String,
}

async fn pty_pair() -> PtyPair {
    let mut child = tokio::process::Command::new("socat")
        .args(["-d", "-d", "pty,raw,echo=0", "pty,raw,echo=0"])
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .expect("socat (in .ci/apt-packages.txt) runs");
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut ptys = Vec::new();
    // socat says "N PTY is /dev/pts/K" for each end, then "starting data transfer loop".
    while ptys.len() < 2 {
        let line = tokio::time::timeout(EVENT_TIMEOUT, lines.next_line())
            .await
            .expect("socat names its ptys in time")
            .unwrap()
            .expect("socat exited");
        if let Some((_, path)) = line.split_once("PTY is ") {
            ptys.push(path.trim().to_owned());
        }
    }
    // Keep reading socat's stderr so it never blocks on a full pipe.
    tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });
    let b = ptys.pop().unwrap();
    let a = ptys.pop().unwrap();
    PtyPair {
        _child: child,
        a,
        b,
    }
}

fn battery_config(pty: &str) -> BatteryConfig {
    let module = (0..MODULES)
        .map(|i| BatteryModuleConfig {
            node_id: FIRST_NODE + i,
            motor: u32::from(i) + 1,
            belt: u32::from(i) / 2 + 1,
            mavlink_battery_id: None,
        })
        .collect();
    let mut c = BatteryConfig::new(
        CanAddress::Slcan {
            path: pty.to_owned(),
            baud: 115_200,
        },
        module,
    );
    c.discharged_hold_ms = HOLD_MS;
    c.lost_after_ms = LOST_MS;
    c
}

struct Rig {
    sup: Supervisor,
    bus: Bus,
    px4: Peer,
    modules: Peer,
    _pty: PtyPair,
}

async fn within<T>(f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(EVENT_TIMEOUT, f)
        .await
        .expect("event did not come in time")
}

async fn recv<T: Topic>(sub: &mut Subscriber<T>) -> T {
    within(sub.recv()).await.unwrap().msg
}

/// The vehicle, the vehicle link, the battery actor (open on its pty), and sixteen pydronecan
/// modules all heard.
async fn rig() -> Rig {
    let pty = pty_pair().await;
    let mut px4 = Peer::start("fake_px4.py", &["vehicle", "120", "0"]);
    let port = px4.next().await["port"].as_u64().unwrap() as u16;
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut cfg = VehicleConfig::new(MavAddress::UdpOut(([127, 0, 0, 1], port).into()));
    cfg.command_timeout_ms = 300;
    let (link, handle) = VehicleLink::new(cfg, Vec::new());
    let link = Arc::new(link);
    let actor = Arc::new(BatteryActor::new(
        battery_config(&pty.a),
        Some(handle),
        Backoff::default(),
    ));
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let mut can = bus.subscribe::<CanLinkStats>();
    let mut states = bus.subscribe::<BatteryModule>();
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    sup.spawn(
        "battery",
        Stage::Control,
        Restart::Backoff,
        true,
        move |ctx| {
            let actor = actor.clone();
            async move { actor.run(ctx).await }
        },
    );
    px4.wait_event("gcs_heartbeat").await;
    while !recv(&mut can).await.open {}
    // Our end is open: pydronecan's driver can now have its set-up commands answered.
    let first = FIRST_NODE.to_string();
    let count = MODULES.to_string();
    let mut modules = Peer::start("dronecan_modules.py", &[&pty.b, &first, &count]);
    modules.wait_event("ready").await;
    let mut heard = BTreeSet::new();
    while heard.len() < usize::from(MODULES) {
        let m = recv(&mut states).await;
        assert_eq!(m.source, "dronecan");
        assert!(!m.discharged, "every module starts healthy: {m:?}");
        heard.insert(m.motor);
    }
    Rig {
        sup,
        bus,
        px4,
        modules,
        _pty: pty,
    }
}

/// Waits for pymavlink to report a COMMAND_LONG of `command`.
async fn command_received(px4: &mut Peer, command: u64) -> serde_json::Value {
    loop {
        let v = px4.next().await;
        if v["event"] == "command_acked" && v["command"] == command {
            return v;
        }
    }
}

/// Tells the modules' player to change `node` and waits for its confirmation that the new
/// values went out; returns when that was.
async fn set(modules: &mut Peer, line: String, node: u8) -> Instant {
    modules.say(&line).await;
    loop {
        let v = modules.next().await;
        if v["event"] == "set" && v["node"] == u64::from(node) {
            return Instant::now();
        }
    }
}

async fn low(modules: &mut Peer, node: u8) -> Instant {
    set(
        modules,
        format!(r#"{{"node": {node}, "cell_v": 3.3}}"#),
        node,
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixteen_pydronecan_modules_driven_low_bring_warn_then_return_then_land_in_time() {
    let mut r = rig().await;
    let mut events = r.bus.subscribe::<SafetyEvent>();
    let stated = Duration::from_millis(HOLD_MS) + SLACK;

    // One module low: a warning, and nothing sent to the vehicle.
    let t = low(&mut r.modules, FIRST_NODE).await;
    let e = recv(&mut events).await;
    assert_eq!((e.kind.as_str(), e.action.as_str()), ("discharged", "warn"));
    assert_eq!(e.commanded, None);
    assert!(t.elapsed() < stated, "warned after {:?}", t.elapsed());
    assert_eq!(e.modules.len(), 1);
    let m = &e.modules[0];
    assert_eq!((m.motor, m.node_id), (1, FIRST_NODE));
    assert!(
        (m.cell_voltage_v - 3.3).abs() < 0.01,
        "pydronecan's float16 of 13.2 V / 4: {m:?}"
    );

    // Two: return to launch, acknowledged by the vehicle.
    let t = low(&mut r.modules, FIRST_NODE + 5).await;
    let e = recv(&mut events).await;
    assert_eq!(
        (e.action.as_str(), e.commanded.as_deref()),
        ("return", Some("return"))
    );
    assert_eq!(e.discharged, 2);
    command_received(&mut r.px4, RTL).await;
    assert!(
        t.elapsed() < stated,
        "RTL reached the vehicle after {:?}",
        t.elapsed()
    );

    // Three: land now.
    let t = low(&mut r.modules, FIRST_NODE + 11).await;
    let e = recv(&mut events).await;
    assert_eq!(
        (e.action.as_str(), e.commanded.as_deref()),
        ("land", Some("land"))
    );
    let motors: Vec<u32> = e.modules.iter().map(|m| m.motor).collect();
    assert_eq!(motors, [1, 6, 12], "the event names the discharged modules");
    command_received(&mut r.px4, LAND).await;
    assert!(
        t.elapsed() < stated,
        "LAND reached the vehicle after {:?}",
        t.elapsed()
    );

    // A fourth changes nothing: the land rule is latched, nothing is sent twice.
    low(&mut r.modules, FIRST_NODE + 2).await;
    let mut states = r.bus.subscribe::<BatteryModule>();
    loop {
        let m = recv(&mut states).await;
        if m.motor == 3 && m.discharged {
            break;
        }
    }
    assert!(events.try_recv().is_none(), "no event for a fourth module");
    assert!(
        r.px4
            .seen
            .iter()
            .filter(|v| v["event"] == "command_acked")
            .count()
            == 2,
        "one RTL and one LAND: {:?}",
        r.px4.seen
    );

    r.modules.finish().await;
    r.px4.finish().await;
    assert!(
        r.sup
            .shutdown(Duration::from_secs(3))
            .await
            .stragglers
            .is_empty()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_module_that_falls_silent_is_lost_and_the_vehicle_lands_in_time() {
    let mut r = rig().await;
    let mut events = r.bus.subscribe::<SafetyEvent>();
    let t = set(
        &mut r.modules,
        format!(r#"{{"node": {}, "silent": true}}"#, FIRST_NODE + 7),
        FIRST_NODE + 7,
    )
    .await;
    let e = recv(&mut events).await;
    assert_eq!(
        (e.kind.as_str(), e.commanded.as_deref()),
        ("lost", Some("land"))
    );
    assert_eq!(e.modules[0].motor, 8);
    command_received(&mut r.px4, LAND).await;
    let stated = Duration::from_millis(LOST_MS) + SLACK;
    assert!(
        t.elapsed() < stated,
        "LAND reached the vehicle after {:?}",
        t.elapsed()
    );

    r.modules.finish().await;
    r.px4.finish().await;
    assert!(
        r.sup
            .shutdown(Duration::from_secs(3))
            .await
            .stragglers
            .is_empty()
    );
}
