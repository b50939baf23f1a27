//! Faults end to end: the paper's Table 2 flown in the simulated arena (the SITL vehicle on
//! external vision, the Motive emulator streaming its ground truth over NatNet) through the
//! daemon's side in process — bus, supervisor, vehicle link, mocap actor, offboard actor, all
//! started by `actors::experiment::fly`, the call `parcelgcs demo` makes — with a fault injected
//! from outside while it flies, and what the ground station did about it read back from the bus.
//!
//! The rig differs from `sim::sitl::arena` in two switches, both outside the daemon:
//! - `blind`: Motive keeps streaming frames but no longer solves the rigid body (`tracked` false,
//!   what an occluded marker set looks like on the wire) — a mocap dropout;
//! - `cut`: a UDP relay between the vehicle link and the SITL vehicle drops every datagram both
//!   ways — the radio or cable gone. The relay also decodes what reaches the vehicle, so a test
//!   can count the COMMAND_LONGs the vehicle actually received.
//!
//! Time: each flight runs on a single-threaded runtime with tokio's clock paused (lockstep, as
//! in `offboard.rs`), so the bus stamps are simulated time and a reaction time measured from them
//! does not depend on the machine's load. A test waits for bus events, never for the wall clock;
//! the only fixed waits are spans of simulated time during which something must NOT happen.
//!
//! Known limits: one vehicle, one rigid body; Table 2's phases are shortened where the fault does
//! not need the full 40 s loop (the TIMESYNC wait of PX4's 500-sample window stays, so the
//! vehicle maps the ODOMETRY stamps as in the lab).

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use parcelgcs_actors::bus::{
    Direction, LinkEvent, LinkStats, MavlinkFrame, MocapDropout, MocapPose, OffboardEvent,
    OffboardSetpoint, Stamped, Subscriber, SupervisorEvent, Topic, VehicleState,
};
use parcelgcs_actors::experiment::{self, ExperimentError, ExperimentSettings, Outcome};
use parcelgcs_actors::offboard::OffboardSettings;
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_config::{
    MavAddress, MocapConfig, MocapMode, OffboardAbort, OffboardConfig, VehicleConfig,
};
use parcelgcs_protocols::mav::common::{MavCmd, MavMessage};
use parcelgcs_protocols::mav::{Framer, Px4Mode};
use parcelgcs_sim::sitl::arena::ArenaConfig;
use parcelgcs_sim::sitl::natnet::{self, BodyPose};
use parcelgcs_sim::sitl::serve_observed;
use tokio::net::UdpSocket;

/// MAVLink message ids (common.xml).
const COMMAND_LONG_ID: u32 = 76;
const SET_POSITION_TARGET_LOCAL_NED_ID: u32 = 84;

/// A COMMAND_LONG as the vehicle received it: command, confirmation, params 1-7.
type Received = (MavCmd, u8, [f32; 7]);

/// The faults the rig can inject, shared with the scenario.
#[derive(Clone)]
struct Faults {
    /// Datagrams the relay sends to the vehicle link as if from the vehicle.
    inject: tokio::sync::mpsc::UnboundedSender<Vec<u8>>,
    /// Motive streams the body as untracked.
    blind: Arc<AtomicBool>,
    /// The relay drops every datagram between the vehicle link and the vehicle.
    cut: Arc<AtomicBool>,
    /// Every COMMAND_LONG that reached the vehicle: (command, confirmation).
    received_commands: Arc<Mutex<Vec<Received>>>,
    /// The vehicle's latest HEARTBEAT as it left the vehicle (cut or not): custom mode, armed.
    vehicle_heartbeat: Arc<Mutex<Option<(u32, bool)>>>,
}

/// The next message of a subscription; the bus never closes while the rig holds it.
async fn next<T: Topic>(sub: &mut Subscriber<T>) -> Stamped<T> {
    sub.recv().await.unwrap()
}

/// Nanoseconds → seconds.
fn s(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// The MAVLink messages of one frame on the bus.
fn decode(framer: &mut Framer, bytes: &[u8]) -> Vec<MavMessage> {
    framer
        .decode_datagram(bytes)
        .into_iter()
        .flatten()
        .filter_map(|f| f.message)
        .collect()
}

/// A DO_SET_MODE the vehicle link sent, as the mode it asks for.
fn set_mode_sent(framer: &mut Framer, f: &MavlinkFrame) -> Option<Px4Mode> {
    if f.direction != Direction::Out || f.msg_id != COMMAND_LONG_ID {
        return None;
    }
    decode(framer, &f.bytes).into_iter().find_map(|m| match m {
        MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => {
            Some(Px4Mode::Other {
                main: c.param2 as u8,
                sub: c.param3 as u8,
            })
        }
        _ => None,
    })
}

/// Relays datagrams between the vehicle link (whoever sends first) and the vehicle, dropping
/// them while `cut` is set; records the COMMAND_LONGs delivered to the vehicle.
async fn relay(
    front: UdpSocket,
    vehicle: SocketAddr,
    faults: Faults,
    mut inject: tokio::sync::mpsc::UnboundedReceiver<Vec<u8>>,
) {
    let back = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    back.connect(vehicle).await.unwrap();
    let mut peer: Option<SocketAddr> = None;
    let mut framer = Framer::new(None);
    let mut back_framer = Framer::new(None);
    let (mut a, mut b) = (vec![0u8; 65536], vec![0u8; 65536]);
    loop {
        tokio::select! {
            Some(d) = inject.recv() => {
                if let Some(p) = peer {
                    let _ = front.send_to(&d, p).await;
                }
            }
            r = front.recv_from(&mut a) => {
                let Ok((n, from)) = r else { return };
                peer = Some(from);
                if faults.cut.load(Ordering::SeqCst) {
                    continue;
                }
                let datagram = &a[..n];
                for m in decode(&mut framer, datagram) {
                    if let MavMessage::COMMAND_LONG(c) = m {
                        let p = [c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7];
                        faults.received_commands.lock().unwrap().push((c.command, c.confirmation, p));
                    }
                }
                let _ = back.send(datagram).await;
            }
            r = back.recv(&mut b) => {
                let Ok(n) = r else { return };
                for m in decode(&mut back_framer, &b[..n]) {
                    if let MavMessage::HEARTBEAT(h) = m {
                        // MAV_MODE_FLAG_SAFETY_ARMED.
                        let armed = h.base_mode.bits() & 0x80 != 0;
                        *faults.vehicle_heartbeat.lock().unwrap() = Some((h.custom_mode, armed));
                    }
                }
                if faults.cut.load(Ordering::SeqCst) {
                    continue;
                }
                if let Some(p) = peer {
                    let _ = front.send_to(&b[..n], p).await;
                }
            }
        }
    }
}

/// How one faulted flight is set up.
struct Flight {
    platform: Platform,
    offboard: OffboardConfig,
}

impl Flight {
    /// Table 2 with its phases shortened (the loop to `lissajous_s`), landing on abort.
    fn short(lissajous_s: f64, on_abort: OffboardAbort) -> Self {
        Self {
            platform: Platform::A,
            offboard: OffboardConfig {
                preflight_skip: vec!["batteries".into()],
                on_abort,
                takeoff_s: 4.0,
                hold_before_s: 2.0,
                lissajous_s,
                ramp_s: 2.0,
                hold_after_s: 2.0,
                land_s: 4.0,
                ..OffboardConfig::default()
            },
        }
    }
}

/// Flies `flight` in the faulted rig, running `scenario` beside it on the same bus and
/// supervisor clock; returns the experiment's result and the scenario's.
/// `setup` may spawn more actors on the flight's supervisor before the flight starts.
fn fly_with<R, F, Fut>(
    flight: Flight,
    setup: impl FnOnce(&mut Supervisor, &Faults),
    scenario: F,
) -> (Result<Outcome, ExperimentError>, R)
where
    F: FnOnce(Bus, Faults) -> Fut,
    Fut: std::future::Future<Output = R>,
{
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    rt.block_on(async move {
        let catalog = Catalog::default_catalog().unwrap();
        let plan = plan(
            &flight.platform.parcel(),
            &catalog,
            &PlanSettings::default(),
        )
        .unwrap();
        let gains = experiment::database_gains(&plan).unwrap();
        let drone = plan.drone();
        let (inject, injected) = tokio::sync::mpsc::unbounded_channel();
        let faults = Faults {
            inject,
            blind: Default::default(),
            cut: Default::default(),
            received_commands: Default::default(),
            vehicle_heartbeat: Default::default(),
        };
        let config = ArenaConfig::paper();

        // The vehicle, its truth shared with Motive after every pacer step.
        let truth = Arc::new(Mutex::new(None));
        let (vtx, vrx) = tokio::sync::oneshot::channel();
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let mut stop1 = stop_rx.clone();
        let t1 = truth.clone();
        let vehicle = tokio::spawn(async move {
            serve_observed(
                &drone,
                config.sitl,
                config.serve,
                move |a| {
                    let _ = vtx.send(a);
                },
                move |v| *t1.lock().unwrap() = Some(v.sim().truth()),
                async move {
                    let _ = stop1.wait_for(|s| *s).await;
                },
            )
            .await
        });
        // Motive, blinded on demand.
        let (mtx, mrx) = tokio::sync::oneshot::channel();
        let mut stop2 = stop_rx.clone();
        let (t2, blind) = (truth.clone(), faults.blind.clone());
        let body = config.motive.bodies.first().map_or(1, |(id, _)| *id);
        let motive = tokio::spawn(async move {
            natnet::serve(
                config.motive,
                move |_| {
                    let seen = *t2.lock().unwrap();
                    let pose = match seen {
                        Some(t) => natnet::body_from_truth(body, &t),
                        None => BodyPose {
                            id: body,
                            position_ned_m: Default::default(),
                            attitude: Default::default(),
                            tracked: false,
                        },
                    };
                    vec![BodyPose {
                        tracked: pose.tracked && !blind.load(Ordering::SeqCst),
                        ..pose
                    }]
                },
                move |a| {
                    let _ = mtx.send(a);
                },
                async move {
                    let _ = stop2.wait_for(|s| *s).await;
                },
            )
            .await
        });
        let vehicle_addr = vrx.await.unwrap();
        let motive_addr = mrx.await.unwrap();
        let front = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let front_addr = front.local_addr().unwrap();
        let relay = tokio::spawn(relay(front, vehicle_addr, faults.clone(), injected));

        let bus = Bus::new(Clock::new(), BusCapacity::default());
        let mut sup = Supervisor::new(bus.clone(), Backoff::default());
        setup(&mut sup, &faults);
        let (offboard, table2) = OffboardSettings::from_config(&flight.offboard);
        let mocap = MocapConfig {
            rigid_body: "parcel".into(),
            server: "127.0.0.1".into(),
            command_port: motive_addr.port(),
            mode: MocapMode::Unicast,
            ..MocapConfig::default()
        };
        let mut settings = ExperimentSettings::new(
            VehicleConfig::new(MavAddress::UdpOut(front_addr)),
            mocap,
            offboard,
            table2,
        );
        settings.upload = gains.params.clone();
        // Subscribed before the flight starts (inside), so the scenario misses nothing.
        let scenario = scenario(bus.clone(), faults.clone());
        // The actors keep running after `fly` returns, until the scenario is done with them.
        let (result, out) =
            tokio::join!(experiment::fly(&bus, &mut sup, settings, |_| {}), scenario);
        let _ = sup.shutdown(Duration::from_secs(5)).await;
        let _ = stop_tx.send(true);
        vehicle.await.unwrap().unwrap();
        motive.await.unwrap().unwrap();
        relay.abort();
        (result, out)
    })
}

/// What the dropout scenario measured.
struct Dropout {
    /// Simulated time of the last valid pose before the dropout, s.
    last_valid_s: f64,
    /// The dropout event on the bus, s.
    dropout_s: f64,
    /// The abort event, s, and its detail.
    aborted: (f64, String),
    /// The DO_SET_MODE the link sent because of it, s, and the mode asked for.
    commanded: (f64, Px4Mode),
    /// The vehicle's heartbeat first showing that mode, s.
    confirmed_s: f64,
    /// Mocap back (MocapDropout lost=false), s.
    returned_s: f64,
    /// After the return: setpoints published, SET_POSITION_TARGET sent, OFFBOARD requested.
    after_return: (usize, usize, usize),
    /// The vehicle's modes seen after the return.
    modes_after: Vec<String>,
}

#[test]
fn a_mocap_dropout_mid_lissajous_commands_the_configured_hold_within_half_a_second_and_its_return_resumes_nothing()
 {
    let (result, d) = fly_with(
        Flight::short(20.0, OffboardAbort::Hold),
        |_, _| {},
        |bus, faults| {
            let mut events = bus.subscribe::<OffboardEvent>();
            let mut setpoints = bus.subscribe::<OffboardSetpoint>();
            let mut dropouts = bus.subscribe::<MocapDropout>();
            let mut poses = bus.subscribe::<MocapPose>();
            let mut frames = bus.subscribe::<MavlinkFrame>();
            let mut states = bus.subscribe::<VehicleState>();
            async move {
                // Into the loop: 3 s of Lissajous flown, then Motive loses the body.
                loop {
                    let e = next(&mut events).await;
                    if e.msg.phase == "lissajous" {
                        break;
                    }
                }
                loop {
                    let sp = next(&mut setpoints).await;
                    if sp.msg.phase == "lissajous" && sp.msg.t_s >= 4.0 + 2.0 + 3.0 {
                        break;
                    }
                }
                // What came before the fault (the start-up's own dropout, before the first pose)
                // is not this test's.
                while dropouts.try_recv().is_some() {}
                while poses.try_recv().is_some() {}
                while states.try_recv().is_some() {}
                while frames.try_recv().is_some() {}
                let lag0 = frames.lagged() + states.lagged() + setpoints.lagged();
                faults.blind.store(true, Ordering::SeqCst);
                let lost = loop {
                    let d = next(&mut dropouts).await;
                    if d.msg.lost {
                        break d;
                    }
                };
                // The last valid pose the mocap actor published before it (its arrival stamp).
                let mut last_pose = None;
                while let Some(p) = poses.try_recv() {
                    if p.stamp_ns <= lost.stamp_ns {
                        last_pose = Some(p.stamp_ns);
                    }
                }
                let last_valid_ns = lost.msg.last_valid_ns.unwrap();
                assert_eq!(
                    last_pose,
                    Some(last_valid_ns),
                    "the dropout names the last pose on the bus"
                );
                let aborted = loop {
                    let e = next(&mut events).await;
                    if e.msg.phase == "aborted" {
                        break (s(e.stamp_ns), e.msg.detail);
                    }
                };
                let mut framer = Framer::new(None);
                let commanded = loop {
                    let f = next(&mut frames).await;
                    if let Some(m) = set_mode_sent(&mut framer, &f.msg) {
                        break (s(f.stamp_ns), m);
                    }
                };
                let confirmed_s = loop {
                    let st = next(&mut states).await;
                    if st.msg.mode == "AUTO.LOITER" {
                        break s(st.stamp_ns);
                    }
                };
                // Motive sees the body again.
                faults.blind.store(false, Ordering::SeqCst);
                let returned = loop {
                    let d = next(&mut dropouts).await;
                    if !d.msg.lost {
                        break d;
                    }
                };
                // Five simulated seconds after the return: nothing of the trajectory comes back.
                while setpoints.try_recv().is_some() {}
                while frames.try_recv().is_some() {}
                while states.try_recv().is_some() {}
                let mut after = (0, 0, 0);
                let mut modes_after = Vec::new();
                let window = tokio::time::sleep(Duration::from_secs(5));
                tokio::pin!(window);
                loop {
                    tokio::select! {
                        _ = &mut window => break,
                        _ = next(&mut setpoints) => after.0 += 1,
                        f = next(&mut frames) => {
                            if f.msg.direction == Direction::Out
                                && f.msg.msg_id == SET_POSITION_TARGET_LOCAL_NED_ID
                            {
                                after.1 += 1;
                            }
                            if set_mode_sent(&mut framer, &f.msg)
                                .is_some_and(|m| m.numbers() == Px4Mode::Offboard.numbers())
                            {
                                after.2 += 1;
                            }
                        }
                        st = next(&mut states) => {
                            if !modes_after.contains(&st.msg.mode) {
                                modes_after.push(st.msg.mode);
                            }
                        }
                    }
                }
                // Every frame from the fault on was seen (so the counts below are complete).
                assert_eq!(frames.lagged() + states.lagged() + setpoints.lagged(), lag0);
                Dropout {
                    last_valid_s: s(last_valid_ns),
                    dropout_s: s(lost.stamp_ns),
                    aborted,
                    commanded,
                    confirmed_s,
                    returned_s: s(returned.stamp_ns),
                    after_return: after,
                    modes_after,
                }
            }
        },
    );
    // The experiment ended in the loop, because of the mocap.
    match &result {
        Err(ExperimentError::Aborted { phase, detail }) => {
            assert_eq!(phase, "lissajous");
            assert!(detail.contains("mocap"), "{detail}");
        }
        other => panic!("expected an abort in the loop, got {other:?}"),
    }
    assert!(d.aborted.1.contains("mocap dropout"), "{}", d.aborted.1);
    assert_eq!(
        d.commanded.1.numbers(),
        Px4Mode::AutoLoiter.numbers(),
        "the configured hold"
    );
    let reaction = d.commanded.0 - d.last_valid_s;
    eprintln!(
        "mocap dropout: last valid pose {:.3} s, dropout event +{:.0} ms, abort +{:.0} ms, \
         DO_SET_MODE(AUTO.LOITER) sent +{:.0} ms, vehicle in AUTO.LOITER +{:.0} ms; \
         mocap back at {:.3} s",
        d.last_valid_s,
        (d.dropout_s - d.last_valid_s) * 1e3,
        (d.aborted.0 - d.last_valid_s) * 1e3,
        reaction * 1e3,
        (d.confirmed_s - d.last_valid_s) * 1e3,
        d.returned_s,
    );
    assert!(
        reaction > 0.0 && reaction <= 0.5,
        "hold commanded {reaction:.3} s after the last valid pose"
    );
    assert!(d.returned_s > d.confirmed_s);
    assert_eq!(
        d.after_return,
        (0, 0, 0),
        "no setpoint published or sent, no OFFBOARD requested after mocap returned"
    );
    assert_eq!(d.modes_after, ["AUTO.LOITER"], "the vehicle keeps holding");
}

/// Table 2's phases, in order, of a flight flown to the end.
const ALL_PHASES: [&str; 9] = [
    "warmup",
    "engage",
    "offboard",
    "takeoff",
    "hold_before",
    "lissajous",
    "hold_after",
    "land",
    "done",
];

#[test]
fn an_actor_that_panics_mid_lissajous_is_restarted_on_the_bus_and_the_flight_flies_on_to_the_end() {
    // A bus consumer beside the flight (what a logger is): it counts mocap poses, and panics once
    // when told to. Restarted with backoff, as the daemon restarts its loggers and links.
    let poses_seen = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let panic_now = Arc::new(AtomicBool::new(false));
    let (seen, trigger, counted) = (poses_seen.clone(), panic_now.clone(), poses_seen.clone());
    let (result, (events, panic_at, gap, seen_at_restart)) = fly_with(
        Flight::short(10.0, OffboardAbort::Land),
        move |sup, _| {
            sup.spawn(
                "probe",
                Stage::Logger,
                Restart::Backoff,
                false,
                move |ctx| {
                    let (seen, trigger) = (seen.clone(), trigger.clone());
                    async move {
                        let mut poses = ctx.bus.subscribe::<MocapPose>();
                        loop {
                            tokio::select! {
                                _ = ctx.cancel.cancelled() => return Ok(()),
                                p = poses.recv() => {
                                    if p.is_err() {
                                        return Ok(());
                                    }
                                    seen.fetch_add(1, Ordering::SeqCst);
                                    if trigger.swap(false, Ordering::SeqCst) {
                                        panic!("probe: injected panic");
                                    }
                                }
                            }
                        }
                    }
                },
            );
        },
        move |bus, _| {
            let mut sup_events = bus.subscribe::<SupervisorEvent>();
            let mut setpoints = bus.subscribe::<OffboardSetpoint>();
            async move {
                let mut panic_at = None;
                let mut last_sp: Option<u64> = None;
                let mut gap = 0u64;
                let mut events = Vec::new();
                let mut done = false;
                let mut seen_at_restart = None;
                while !done {
                    tokio::select! {
                        sp = next(&mut setpoints) => {
                            if let Some(l) = last_sp {
                                gap = gap.max(sp.stamp_ns - l);
                            }
                            last_sp = Some(sp.stamp_ns);
                            if panic_at.is_none() && sp.msg.phase == "lissajous" && sp.msg.t_s >= 4.0 + 2.0 + 3.0 {
                                panic_now.store(true, Ordering::SeqCst);
                                panic_at = Some(sp.stamp_ns);
                            }
                            done = sp.msg.phase == "land" && sp.msg.t_s >= 4.0 + 2.0 + 10.0 + 2.0 + 3.9;
                        }
                        e = next(&mut sup_events) => {
                            if e.msg.actor == "probe" {
                                if e.msg.kind == "started" && e.msg.restarts == 1 {
                                    seen_at_restart = Some(counted.load(Ordering::SeqCst));
                                }
                                events.push(e);
                            }
                        }
                    }
                }
                (events, panic_at, gap, seen_at_restart)
            }
        },
    );
    let outcome = result.unwrap_or_else(|e| panic!("the flight ended early: {e}"));
    assert_eq!(outcome.phases, ALL_PHASES, "the flight flew on to the end");
    let panic_at = panic_at.expect("the panic was injected mid-loop");
    let kinds: Vec<(&str, u32)> = events
        .iter()
        .map(|e| (e.msg.kind.as_str(), e.msg.restarts))
        .collect();
    assert_eq!(
        kinds,
        [
            ("started", 0),
            ("failed", 0),
            ("restarting", 1),
            ("started", 1)
        ],
        "{events:?}"
    );
    let failed = &events[1];
    assert!(
        failed
            .msg
            .detail
            .contains("panicked: probe: injected panic"),
        "{}",
        failed.msg.detail
    );
    assert_eq!(
        events[2].msg.backoff_ms,
        Some(200),
        "the default first backoff"
    );
    let restarted = events[3].stamp_ns;
    // The restarted probe is consuming the bus again.
    let at_restart = seen_at_restart.unwrap();
    let at_end = poses_seen.load(Ordering::SeqCst);
    assert!(
        at_end > at_restart + 60,
        "poses counted: {at_restart} at the restart, {at_end} at the end"
    );
    eprintln!(
        "panic at {:.3} s, failed +{:.1} ms, restarted +{:.1} ms; longest setpoint gap {:.1} ms",
        s(panic_at),
        s(failed.stamp_ns - panic_at) * 1e3,
        s(restarted - panic_at) * 1e3,
        s(gap) * 1e3
    );
    // 50 Hz stream: the panic beside it does not delay the control path by a period.
    assert!(gap <= 2 * 20_000_000, "setpoint gap {:.1} ms", s(gap) * 1e3);
}

/// What the link-loss scenario saw.
struct LinkLoss {
    cut_s: f64,
    down: (f64, String),
    restored_s: f64,
    up: (f64, String),
    aborted: Option<(f64, String)>,
    /// The first VehicleState after the link came back, and the vehicle's own heartbeat then.
    resync: (f64, String, bool),
    vehicle_then: Option<(u32, bool)>,
    /// COMMAND_LONGs the link sent from the cut on: (command, confirmation).
    sent: Vec<(MavCmd, u8)>,
    /// COMMAND_LONGs that reached the vehicle during the whole flight.
    received: Vec<(MavCmd, u8, [f32; 7])>,
}

#[test]
fn a_vehicle_link_cut_mid_flight_goes_down_and_up_on_the_bus_resynchronises_the_state_and_delivers_no_command_twice()
 {
    let (result, l) = fly_with(
        Flight::short(20.0, OffboardAbort::Land),
        |_, _| {},
        |bus, faults| {
            let mut setpoints = bus.subscribe::<OffboardSetpoint>();
            let mut links = bus.subscribe::<LinkEvent>();
            let mut states = bus.subscribe::<VehicleState>();
            let mut events = bus.subscribe::<OffboardEvent>();
            let mut frames = bus.subscribe::<MavlinkFrame>();
            let clock = *bus.clock();
            async move {
                loop {
                    let sp = next(&mut setpoints).await;
                    if sp.msg.phase == "lissajous" && sp.msg.t_s >= 4.0 + 2.0 + 3.0 {
                        break;
                    }
                }
                while links.try_recv().is_some() {}
                while events.try_recv().is_some() {}
                while frames.try_recv().is_some() {}
                let lag0 = frames.lagged();
                faults.cut.store(true, Ordering::SeqCst);
                let cut_s = s(clock.now());
                let mut framer = Framer::new(None);
                let mut sent = Vec::new();
                let mut aborted = None;
                let mut down = None;
                let mut up = None;
                let mut resync = None;
                let mut restored_s = None;
                // The cable stays out for 5 s of simulated time; then until the link is up, its
                // state re-read, and 5 s more to see what else crosses.
                let restore = tokio::time::sleep(Duration::from_secs(5));
                tokio::pin!(restore);
                let mut settle: Option<tokio::time::Instant> = None;
                loop {
                    let until = settle
                        .unwrap_or_else(|| tokio::time::Instant::now() + Duration::from_secs(3600));
                    tokio::select! {
                        _ = &mut restore, if restored_s.is_none() => {
                            faults.cut.store(false, Ordering::SeqCst);
                            restored_s = Some(s(clock.now()));
                        }
                        _ = tokio::time::sleep_until(until) => break,
                        e = next(&mut links) => {
                            let at = (s(e.stamp_ns), e.msg.reason.clone());
                            if !e.msg.up && down.is_none() {
                                down = Some(at);
                            } else if e.msg.up && restored_s.is_some() && up.is_none() {
                                up = Some(at);
                            }
                        }
                        st = next(&mut states) => {
                            if up.is_some() && resync.is_none() {
                                resync = Some((
                                    s(st.stamp_ns),
                                    st.msg.mode.clone(),
                                    st.msg.armed,
                                    *faults.vehicle_heartbeat.lock().unwrap(),
                                ));
                                settle = Some(tokio::time::Instant::now() + Duration::from_secs(5));
                            }
                        }
                        e = next(&mut events) => {
                            if e.msg.phase == "aborted" {
                                aborted = Some((s(e.stamp_ns), e.msg.detail));
                            }
                        }
                        f = next(&mut frames) => {
                            if f.msg.direction == Direction::Out && f.msg.msg_id == COMMAND_LONG_ID {
                                for m in decode(&mut framer, &f.msg.bytes) {
                                    if let MavMessage::COMMAND_LONG(c) = m {
                                        sent.push((c.command, c.confirmation));
                                    }
                                }
                            }
                        }
                    }
                }
                assert_eq!(frames.lagged(), lag0, "every frame sent was seen");
                let (at, mode, armed, vehicle_then) = resync.unwrap();
                LinkLoss {
                    cut_s,
                    down: down.unwrap(),
                    restored_s: restored_s.unwrap(),
                    up: up.unwrap(),
                    aborted,
                    resync: (at, mode, armed),
                    vehicle_then,
                    sent,
                    received: faults.received_commands.lock().unwrap().clone(),
                }
            }
        },
    );
    eprintln!(
        "link cut at {:.3} s; down +{:.0} ms ({}); abort +{:.0} ms; restored +{:.0} ms; \
         up +{:.0} ms ({}); state re-read +{:.0} ms: {} armed {}; sent since the cut {:?}",
        l.cut_s,
        (l.down.0 - l.cut_s) * 1e3,
        l.down.1,
        (l.aborted.as_ref().unwrap().0 - l.cut_s) * 1e3,
        (l.restored_s - l.cut_s) * 1e3,
        (l.up.0 - l.cut_s) * 1e3,
        l.up.1,
        (l.resync.0 - l.cut_s) * 1e3,
        l.resync.1,
        l.resync.2,
        l.sent,
    );
    match &result {
        Err(ExperimentError::Aborted { phase, detail }) => {
            assert_eq!(phase, "lissajous");
            assert_eq!(detail, "vehicle link lost");
        }
        other => panic!("expected an abort in the loop, got {other:?}"),
    }
    // Down once the vehicle's heartbeats (1 Hz) have been missing for the link timeout (3 s).
    assert_eq!(l.down.1, "no heartbeat for 3000 ms");
    let down_after = l.down.0 - l.cut_s;
    assert!(
        (2.0..=3.0).contains(&down_after),
        "down after {down_after:.3} s"
    );
    // The abort follows the link-down event at once.
    let (abort_s, _) = l.aborted.as_ref().unwrap();
    assert!(*abort_s >= l.down.0 && abort_s - l.down.0 < 0.05);
    // Up again with the vehicle's first heartbeat after the cable is back (within a period).
    assert_eq!(l.up.1, "heartbeat received");
    assert!(l.up.0 > l.restored_s && l.up.0 - l.restored_s <= 1.0);
    // The state re-read after the return is the vehicle's own: mode and armed from its heartbeat.
    let (custom_mode, armed) = l.vehicle_then.unwrap();
    assert_eq!(l.resync.1, Px4Mode::from_custom_mode(custom_mode).name());
    assert_eq!(l.resync.2, armed);
    // The land the abort asked for was re-sent (confirmation counting up) while the link was
    // down and stopped at its ACK: every attempt is a new confirmation, none after the one that
    // got through, and that one reached the vehicle exactly once.
    let land = Px4Mode::AutoLand.numbers();
    let is_land = |c: &(MavCmd, u8, [f32; 7])| {
        c.0 == MavCmd::MAV_CMD_DO_SET_MODE && (c.2[1] as u8, c.2[2] as u8) == land
    };
    let landed: Vec<u8> = l
        .received
        .iter()
        .filter(|c| is_land(c))
        .map(|c| c.1)
        .collect();
    assert_eq!(landed.len(), 1, "land delivered {landed:?}");
    let confirmations: Vec<u8> = l.sent.iter().map(|c| c.1).collect();
    assert!(
        l.sent.iter().all(|c| c.0 == MavCmd::MAV_CMD_DO_SET_MODE),
        "{:?}",
        l.sent
    );
    assert_eq!(
        confirmations,
        (0..=landed[0]).collect::<Vec<_>>(),
        "retries until the one that got through, none after it"
    );
    // And no COMMAND_LONG of the whole flight reached the vehicle twice.
    let mut seen = std::collections::BTreeSet::new();
    for c in &l.received {
        assert!(
            seen.insert((c.0 as u32, c.1, c.2.map(f32::to_bits))),
            "{c:?} delivered twice"
        );
    }
}

/// Deterministic garbage: a linear congruential generator (Knuth's MMIX constants).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u8 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 56) as u8
    }
}

#[test]
fn garbage_and_forged_frames_on_the_vehicle_link_mid_flight_are_counted_and_the_flight_flies_on() {
    use parcelgcs_protocols::mav::Encoder;
    use parcelgcs_protocols::mav::common::{
        HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType,
    };
    const NOISE: usize = 300;
    const FORGED: usize = 100;
    let (result, (stats_before, stats_after, gap, downs, noise_bytes, modes)) = fly_with(
        Flight::short(10.0, OffboardAbort::Land),
        |_, _| {},
        |bus, faults| {
            let mut setpoints = bus.subscribe::<OffboardSetpoint>();
            let mut stats = bus.subscribe::<LinkStats>();
            let mut links = bus.subscribe::<LinkEvent>();
            let mut states = bus.subscribe::<VehicleState>();
            async move {
                let mut last_sp: Option<u64> = None;
                let mut gap = 0u64;
                let mut injected_at = None;
                let mut before = None;
                let mut latest = None;
                let mut downs = 0;
                let mut noise_bytes = 0usize;
                let mut modes = Vec::new();
                loop {
                    tokio::select! {
                        sp = next(&mut setpoints) => {
                            if let Some(l) = last_sp {
                                gap = gap.max(sp.stamp_ns - l);
                            }
                            last_sp = Some(sp.stamp_ns);
                            if injected_at.is_none() && sp.msg.phase == "lissajous" && sp.msg.t_s >= 4.0 + 2.0 + 3.0 {
                                before = latest.clone();
                                injected_at = Some(sp.stamp_ns);
                                let mut rng = Lcg(0x5eed);
                                // Noise: random lengths up to a MAVLink 2 frame's 280 bytes, a
                                // start byte (0xFD) now and then so the framer tries to parse.
                                for _ in 0..NOISE {
                                    let n = 1 + usize::from(rng.next()) % 280;
                                    let mut d: Vec<u8> = (0..n).map(|_| rng.next()).collect();
                                    if rng.next() < 128 {
                                        d[0] = 0xFD;
                                    }
                                    noise_bytes += n;
                                    faults.inject.send(d).unwrap();
                                }
                                // Forged: a HEARTBEAT from the vehicle's address claiming it is
                                // disarmed in MANUAL, its CRC broken (last two bytes flipped).
                                let mut enc = Encoder::new(1, 1, None);
                                for _ in 0..FORGED {
                                    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                                        custom_mode: Px4Mode::Manual.custom_mode(),
                                        mavtype: MavType::MAV_TYPE_QUADROTOR,
                                        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                                        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                        system_status: MavState::MAV_STATE_STANDBY,
                                        mavlink_version: 3,
                                    });
                                    let mut f = enc.encode(&hb, 0);
                                    let n = f.len();
                                    f[n - 1] ^= 0xFF;
                                    f[n - 2] ^= 0xFF;
                                    faults.inject.send(f).unwrap();
                                }
                            }
                            if sp.msg.phase == "land" && sp.msg.t_s >= 4.0 + 2.0 + 10.0 + 2.0 + 3.9 {
                                break;
                            }
                        }
                        st = next(&mut stats) => {
                            if st.msg.link == "vehicle" {
                                latest = Some(st.msg);
                            }
                        }
                        e = next(&mut links) => {
                            if !e.msg.up {
                                downs += 1;
                            }
                        }
                        st = next(&mut states) => {
                            if injected_at.is_some() && !modes.contains(&st.msg.mode) {
                                modes.push(st.msg.mode);
                            }
                        }
                    }
                }
                (
                    before.unwrap(),
                    latest.unwrap(),
                    gap,
                    downs,
                    noise_bytes,
                    modes,
                )
            }
        },
    );
    let outcome = result.unwrap_or_else(|e| panic!("the flight ended early: {e}"));
    assert_eq!(outcome.phases, ALL_PHASES, "the flight flew on to the end");
    let bad_crc = stats_after.bad_crc - stats_before.bad_crc;
    let garbage = stats_after.garbage_bytes - stats_before.garbage_bytes;
    let unknown = stats_after.unknown_message - stats_before.unknown_message;
    eprintln!(
        "vehicle link: {NOISE} noise datagrams ({noise_bytes} bytes) and {FORGED} forged \
         heartbeats: bad_crc +{bad_crc}, garbage_bytes +{garbage}, unknown_message +{unknown}; \
         longest setpoint gap {:.1} ms; modes after {modes:?}",
        s(gap) * 1e3
    );
    // Every forged frame refused by its CRC (noise can add a few lucky-looking frames more).
    assert!(bad_crc >= FORGED as u64, "bad_crc +{bad_crc}");
    assert!(garbage > 0, "the noise is counted as garbage");
    // The noise's bytes counted as garbage at most once (the forged frames as bad CRC instead).
    assert!(
        garbage <= noise_bytes as u64,
        "garbage +{garbage} of {noise_bytes}"
    );
    assert_eq!(downs, 0, "the link never went down");
    assert!(
        !modes.iter().any(|m| m == "MANUAL"),
        "no forged heartbeat reached the state: {modes:?}"
    );
    assert!(gap <= 2 * 20_000_000, "setpoint gap {:.1} ms", s(gap) * 1e3);
}

#[test]
fn a_trajectory_that_leaves_the_geofence_is_refused_by_the_preflight_with_its_reason_and_nothing_is_armed()
 {
    // The loop 3 m north of the origin, the fence at 2.5 m: the operator's typo.
    let mut flight = Flight::short(10.0, OffboardAbort::Land);
    flight.offboard.amplitude_north_m = 3.0;
    let (result, received) = fly_with(
        flight,
        |_, _| {},
        |_, faults| async move {
            // Whatever reached the vehicle once the experiment has given up (the relay sees all).
            faults
        },
    );
    let Err(ExperimentError::Preflight { failed, report }) = &result else {
        panic!("expected the pre-flight to refuse, got {result:?}");
    };
    assert!(!report.passed);
    assert!(failed.contains("geofence"), "{failed}");
    let fence = report
        .items
        .iter()
        .find(|i| i.name == "geofence")
        .expect("the geofence item");
    assert!(!fence.detail.is_empty(), "a reason is given: {fence:?}");
    eprintln!("refused: {failed}");
    let commands = received.received_commands.lock().unwrap().clone();
    assert!(
        commands
            .iter()
            .all(|c| c.0 != MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
                && c.0 != MavCmd::MAV_CMD_DO_SET_MODE),
        "no arm, no mode change reached the vehicle: {commands:?}"
    );
}
