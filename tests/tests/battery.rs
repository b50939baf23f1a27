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
//!
//! And in the simulator: the SITL vehicle (box8, eight modules) flies a mission out to 8 m from
//! home and hovers there; two of its modules carry weak packs (a 400 mAh pack that lost most of
//! its capacity, started at 20 %), and every module's power board writes SLCAN on one end of a
//! socat pty pair while the battery actor reads the other. Their state of charge falls with the
//! current their motors draw until the policy's "2 discharged → return" sends
//! NAV_RETURN_TO_LAUNCH through the vehicle link; the vehicle acknowledges it, flies home and
//! lands there. Scaled time (4× real time) paced by the simulator; every step waits on a bus
//! event, none on a sleep.

use std::collections::BTreeSet;
use std::process::Stdio;
use std::sync::Arc;
use std::time::{Duration, Instant};

use parcelgcs_actors::battery::BatteryActor;
use parcelgcs_actors::bus::{
    BatteryModule, CanLinkStats, CommandAckEvent, LocalPosition, SafetyEvent, Subscriber,
    VehicleState,
};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleHandle;
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::vehicle::logic::CommandRequest;
use parcelgcs_actors::{Bus, BusCapacity, Clock, Topic};
use parcelgcs_config::{BatteryConfig, BatteryModuleConfig, CanAddress, MavAddress, VehicleConfig};
use parcelgcs_protocols::mav::common::{
    MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMessage, MavMissionType,
};
use parcelgcs_sim::battery::BatteryParams;
use parcelgcs_sim::fixtures::box8;
use parcelgcs_sim::sitl::power::{BoardConfig, PowerConfig};
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};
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

/// The sim flight's modules: box8's eight motors, power boards from node 30; motors 3 and 6 weak.
const SIM_FIRST_NODE: u8 = 30;
const WEAK: [u32; 2] = [3, 6];
/// Where the mission hovers, metres North of home, and how high.
const OUT_M: f64 = 8.0;
const ALT_M: f64 = 2.0;
/// How close to home the vehicle must land: the RTL carrot ends on home and the land detector
/// needs the drone still, so centimetres in practice; a quarter of a propeller's span allowed.
const LAND_TOLERANCE_M: f64 = 0.5;

/// Box8's boards: the healthy ones carry the catalog's 4S 1000 mAh pack full; the weak ones a
/// pack that kept 40 % of its capacity (same cells, same resistance), started at 20 %, so at the
/// ~3.7 A each motor draws in hover they reach the policy's 15 % within about 20 s of flight.
fn sim_boards() -> Vec<BoardConfig> {
    let healthy = PowerConfig::catalog_pack();
    let weak = BatteryParams {
        capacity_ah: 0.4,
        ..healthy
    };
    (1..=8u32)
        .map(|motor| {
            let is_weak = WEAK.contains(&motor);
            BoardConfig {
                node_id: SIM_FIRST_NODE + motor as u8 - 1,
                motor,
                pack: if is_weak { weak } else { healthy },
                initial_soc: if is_weak { 0.20 } else { 1.0 },
            }
        })
        .collect()
}

/// The battery actor's table from the same boards: node id → motor, belts in pairs, PX4's four
/// BATTERY_STATUS instances (the first four boards, `sitl::power`) as the second source.
fn sim_battery_config(pty: &str, boards: &[BoardConfig]) -> BatteryConfig {
    let module = boards
        .iter()
        .enumerate()
        .map(|(k, b)| BatteryModuleConfig {
            node_id: b.node_id,
            motor: b.motor,
            belt: (b.motor - 1) / 2 + 1,
            mavlink_battery_id: (k < 4).then_some(k as u8),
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
    c
}

fn mission_item(seq: u16, command: MavCmd, x_m: f64, hold_s: f32) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: hold_s,
        param2: 0.5,
        x: (x_m * 1e4) as i32,
        y: 0,
        z: -ALT_M as f32,
        seq,
        command,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_LOCAL_NED,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        ..Default::default()
    })
}

/// Sends `command` once per LocalPosition the vehicle streams until it is accepted (the
/// estimator needs a moment before PX4 arms or takes a mission).
async fn command_until_accepted(
    vehicle: &VehicleHandle,
    positions: &mut Subscriber<LocalPosition>,
    command: MavCmd,
    params: [f32; 7],
) -> LocalPosition {
    for _ in 0..300 {
        let p = recv(positions).await;
        let outcome = vehicle
            .command(CommandRequest {
                command,
                params,
                requested_by: "test".into(),
            })
            .await
            .unwrap();
        if outcome.result == "accepted" {
            return p;
        }
    }
    panic!("{command:?} never accepted");
}

fn latest<T: Topic>(sub: &mut Subscriber<T>, mut last: T) -> T {
    while let Some(m) = sub.try_recv() {
        last = m.msg;
    }
    last
}

fn horizontal(a: &LocalPosition, b: &LocalPosition) -> f64 {
    f64::from(a.x_m - b.x_m).hypot(f64::from(a.y_m - b.y_m))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sim_flight_with_two_weak_modules_returns_to_launch_and_lands_at_home() {
    let pty = pty_pair().await;
    let boards = sim_boards();
    let (addr_tx, addr_rx) = tokio::sync::oneshot::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let config = SitlConfig {
        power: PowerConfig {
            boards: boards.clone(),
            ..PowerConfig::default()
        },
        ..SitlConfig::default()
    };
    let sim_pty = pty.b.clone();
    let sim = tokio::spawn(async move {
        serve(
            &box8(),
            config,
            ServeOptions {
                speed: 4.0,
                slcan: Some(sim_pty.into()),
                ..ServeOptions::default()
            },
            move |a| {
                let _ = addr_tx.send(a);
            },
            async move {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    let sim_addr = within(addr_rx).await.unwrap();

    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut modules = bus.subscribe::<BatteryModule>();
    let mut events = bus.subscribe::<SafetyEvent>();
    let mut acks = bus.subscribe::<CommandAckEvent>();
    let mut positions = bus.subscribe::<LocalPosition>();
    let mut states = bus.subscribe::<VehicleState>();
    let (link, vehicle) =
        VehicleLink::new(VehicleConfig::new(MavAddress::UdpOut(sim_addr)), Vec::new());
    let link = Arc::new(link);
    let actor = Arc::new(BatteryActor::new(
        sim_battery_config(&pty.a, &boards),
        Some(vehicle.clone()),
        Backoff::default(),
    ));
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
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

    // Every board heard over SLCAN, healthy so far (the weak ones are above 15 % still).
    let mut heard = BTreeSet::new();
    while heard.len() < boards.len() {
        let m = recv(&mut modules).await;
        if m.source == "dronecan" {
            assert!(!m.discharged, "nobody discharged on the ground: {m:?}");
            heard.insert(m.motor);
        }
    }

    // The mission: take off to 2 m, fly 8 m North and hover there (for longer than any pack
    // lasts). Items go out back to back; the vehicle requests them in order as they arrive.
    vehicle
        .send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 2,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            ..Default::default()
        }))
        .unwrap();
    vehicle
        .send(mission_item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0, 0.0))
        .unwrap();
    vehicle
        .send(mission_item(1, MavCmd::MAV_CMD_NAV_WAYPOINT, OUT_M, 3600.0))
        .unwrap();
    // DO_SET_MODE AUTO.MISSION (custom mode, main 4, sub 4): refused until the mission is in.
    command_until_accepted(
        &vehicle,
        &mut positions,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
    )
    .await;
    let home = command_until_accepted(
        &vehicle,
        &mut positions,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
    .await;

    // The two weak packs drain in flight until the policy returns the vehicle.
    let mut here = home.clone();
    let event = loop {
        let e = recv(&mut events).await;
        here = latest(&mut positions, here);
        if e.kind == "discharged" && e.commanded.is_some() {
            break e;
        }
        // One weak module first: a warning, nothing commanded.
        assert_eq!((e.kind.as_str(), e.action.as_str()), ("discharged", "warn"));
    };
    assert_eq!(
        (event.action.as_str(), event.commanded.as_deref()),
        ("return", Some("return"))
    );
    assert_eq!((event.discharged, event.modules_total), (2, 8));
    let motors: Vec<u32> = event.modules.iter().map(|m| m.motor).collect();
    assert_eq!(motors, WEAK, "the event names the weak modules");
    for m in &event.modules {
        assert_eq!(m.source, "dronecan");
        assert!(
            m.state_of_charge_pct.is_some_and(|p| p <= 15) || m.cell_voltage_v < 3.5,
            "past a threshold: {m:?}"
        );
        assert!(
            m.current_a > 1.0 && m.voltage_v > 12.0 && m.voltage_v < 16.8,
            "a loaded 4S pack's numbers: {m:?}"
        );
    }
    assert!(
        horizontal(&here, &home) > OUT_M - 2.0,
        "the return began out at the waypoint, {here:?} from home {home:?}"
    );
    loop {
        let a = recv(&mut acks).await;
        if a.command == MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH as u16 {
            assert_eq!(a.result, 0, "RTL accepted");
            break;
        }
    }

    // Home and down: RTL, then its landing, then the land detector's disarm.
    let mut modes: Vec<String> = Vec::new();
    let mut was_armed = false;
    loop {
        let s = recv(&mut states).await;
        if modes.last() != Some(&s.mode) {
            modes.push(s.mode.clone());
        }
        was_armed |= s.armed;
        if was_armed && !s.armed {
            break;
        }
    }
    let rtl_at = modes.iter().position(|m| m == "AUTO.RTL");
    assert!(
        rtl_at.is_some_and(|i| modes[i..].iter().any(|m| m == "AUTO.LAND")),
        "a return to launch that ends in its landing: {modes:?}"
    );
    let landed = latest(&mut positions, here.clone());
    let off = horizontal(&landed, &home);
    eprintln!(
        "return at {:.1} m from home, landed {off:.2} m from it; modes {modes:?}; {}: {:?}",
        horizontal(&here, &home),
        event.message,
        event
            .modules
            .iter()
            .map(|m| (
                m.motor,
                m.state_of_charge_pct,
                m.cell_voltage_v,
                m.current_a
            ))
            .collect::<Vec<_>>()
    );
    assert!(
        off < LAND_TOLERANCE_M,
        "landed {off:.2} m from home: {landed:?} vs {home:?}"
    );
    assert!(
        (landed.z_m - home.z_m).abs() < 0.2,
        "on the ground: {landed:?} vs {home:?}"
    );
    // No land-now decision: only two modules were weak.
    while let Some(e) = events.try_recv() {
        assert_ne!(e.msg.action, "land", "{:?}", e.msg);
    }

    assert!(
        sup.shutdown(Duration::from_secs(3))
            .await
            .stragglers
            .is_empty()
    );
    let _ = stop_tx.send(());
    within(sim).await.unwrap().unwrap();
}
