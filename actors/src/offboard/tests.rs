//! The actor over a real vehicle link, with paused tokio time: a test socket on 127.0.0.1 plays
//! PX4 (heartbeats with its mode, COMMAND_ACKs) and records what the daemon sends.

use std::time::Duration;

use parcelgcs_airframe::trajectory::{Geofence, Table2, Trajectory};
use parcelgcs_config::{MavAddress, VehicleConfig};
use parcelgcs_protocols::mav::common::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavModeFlag, MavResult, MavState,
    MavType,
};
use parcelgcs_protocols::mav::px4_mode::Px4Mode;
use parcelgcs_protocols::mav::{Encoder, Framer};
use tokio::net::UdpSocket;

use super::logic::{Engage, OffboardParams};
use super::preflight::PreflightLimits;
use super::*;
use crate::bus::OffboardEvent;
use crate::clock::Clock;
use crate::supervisor::{Backoff, Restart, Stage, Supervisor};
use crate::vehicle::VehicleLink;
use crate::{Bus, BusCapacity};

fn heartbeat(mode: Px4Mode, armed: bool) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode.custom_mode(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// What the daemon sent, in order: a setpoint, or a command with its param1..param3.
#[derive(Debug, Clone, PartialEq)]
enum Sent {
    Setpoint,
    Command(MavCmd, f32, f32, f32),
}

/// A PX4 stand-in: answers every command with ACCEPTED, heartbeats at 1 Hz with `mode`/`armed`
/// (which the test changes), arms when asked in OFFBOARD, and records what arrives.
struct Px4 {
    socket: UdpSocket,
    peer: Option<std::net::SocketAddr>,
    framer: Framer,
    encoder: Encoder,
    mode: Px4Mode,
    armed: bool,
    sent: Vec<Sent>,
}

impl Px4 {
    async fn new() -> Self {
        Self {
            socket: UdpSocket::bind("127.0.0.1:0").await.unwrap(),
            peer: None,
            framer: Framer::new(None),
            encoder: Encoder::new(1, 1, None),
            mode: Px4Mode::Posctl,
            armed: false,
            sent: Vec::new(),
        }
    }

    async fn send(&mut self, msg: &MavMessage) {
        if let Some(p) = self.peer {
            let bytes = self.encoder.encode(msg, 0);
            let _ = self.socket.send_to(&bytes, p).await;
        }
    }

    /// Serves for `d` of (paused) time.
    async fn serve_for(&mut self, d: Duration) {
        let end = tokio::time::Instant::now() + d;
        let mut hb = tokio::time::interval(Duration::from_secs(1));
        let mut buf = vec![0u8; 2048];
        loop {
            tokio::select! {
                _ = tokio::time::sleep_until(end) => return,
                _ = hb.tick() => {
                    let m = heartbeat(self.mode, self.armed);
                    self.send(&m).await;
                }
                r = self.socket.recv_from(&mut buf) => {
                    let Ok((n, from)) = r else { continue };
                    self.peer = Some(from);
                    let frames: Vec<_> = self.framer.decode_datagram(&buf[..n]).into_iter().flatten().collect();
                    for f in frames {
                        match f.message {
                            Some(MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)) => self.sent.push(Sent::Setpoint),
                            Some(MavMessage::COMMAND_LONG(c)) => {
                                self.sent.push(Sent::Command(c.command, c.param1, c.param2, c.param3));
                                if c.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM {
                                    self.armed = c.param1 > 0.5;
                                }
                                if c.command == MavCmd::MAV_CMD_DO_SET_MODE {
                                    self.mode = Px4Mode::from_numbers(c.param2 as u8, c.param3 as u8);
                                }
                                let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                                    command: c.command,
                                    result: MavResult::MAV_RESULT_ACCEPTED,
                                    ..COMMAND_ACK_DATA::default()
                                });
                                self.send(&ack).await;
                                // PX4 reports the change in its next heartbeat at once.
                                let m = heartbeat(self.mode, self.armed);
                                self.send(&m).await;
                            }
                            _ => {}
                        }
                    }
                }
            }
        }
    }

    fn commands(&self) -> Vec<(MavCmd, f32, f32, f32)> {
        self.sent
            .iter()
            .filter_map(|s| match s {
                Sent::Command(c, a, b, d) => Some((*c, *a, *b, *d)),
                Sent::Setpoint => None,
            })
            .collect()
    }

    fn setpoints(&self) -> usize {
        self.sent.iter().filter(|s| **s == Sent::Setpoint).count()
    }
}

struct Rig {
    px4: Px4,
    handle: OffboardHandle,
    events: crate::bus::Subscriber<OffboardEvent>,
    _sup: Supervisor,
}

async fn rig(engage: Engage) -> Rig {
    let mut px4 = Px4::new().await;
    let addr = px4.socket.local_addr().unwrap();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let mut vcfg = VehicleConfig::new(MavAddress::UdpOut(addr));
    vcfg.timesync_rate_hz = 0.0;
    let (link, vehicle) = VehicleLink::new(vcfg, Vec::new());
    let link = std::sync::Arc::new(link);
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    let settings = OffboardSettings {
        params: OffboardParams {
            engage,
            engage_timeout_s: 30.0,
            ..OffboardParams::default()
        },
        geofence: Geofence {
            min_ned_m: [-3.0, -2.0, -3.5],
            max_ned_m: [3.0, 2.0, 0.3],
        },
        limits: PreflightLimits {
            skip: ["mocap", "estimator", "batteries", "params"]
                .map(String::from)
                .to_vec(),
            ..PreflightLimits::default()
        },
        expected_params: Vec::new(),
        modules_expected: 0,
        param_wait: Duration::from_secs(1),
    };
    let (actor, handle) = OffboardActor::new(
        settings,
        Trajectory::new(Table2::default()).unwrap(),
        vehicle,
    );
    let mut slot = Some(actor);
    let events = bus.subscribe::<OffboardEvent>();
    sup.spawn(
        "offboard",
        Stage::Control,
        Restart::Never,
        false,
        move |ctx| {
            let a = slot.take();
            async move {
                match a {
                    Some(a) => a.run(ctx).await,
                    None => Ok(()),
                }
            }
        },
    );
    // The link's first heartbeat tells the stand-in where the daemon is; then PX4's reaches us.
    px4.serve_for(Duration::from_secs(3)).await;
    Rig {
        px4,
        handle,
        events,
        _sup: sup,
    }
}

fn phases(events: &mut crate::bus::Subscriber<OffboardEvent>) -> Vec<String> {
    let mut out = Vec::new();
    while let Some(e) = events.try_recv() {
        out.push(e.msg.phase);
    }
    out
}

#[tokio::test(start_paused = true)]
async fn offboard_is_requested_only_once_the_stream_runs_then_arms_and_flies() {
    let mut r = rig(Engage::Command).await;
    let h = r.handle.clone();
    let start = tokio::spawn(async move { h.start().await });
    r.px4.serve_for(Duration::from_secs(4)).await;
    let report = start.await.unwrap().unwrap();
    assert!(report.passed, "{report:?}");
    let first_cmd = r
        .px4
        .sent
        .iter()
        .position(|s| matches!(s, Sent::Command(..)))
        .expect("a command was sent");
    assert!(
        first_cmd >= 40,
        "about a second of 50 Hz setpoints precedes the OFFBOARD request, got {first_cmd}"
    );
    let (main, sub) = Px4Mode::Offboard.numbers();
    let cmds = r.px4.commands();
    assert_eq!(
        cmds[0],
        (
            MavCmd::MAV_CMD_DO_SET_MODE,
            1.0,
            f32::from(main),
            f32::from(sub)
        )
    );
    assert_eq!(cmds[1].0, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, "{cmds:?}");
    let seen = phases(&mut r.events);
    assert!(seen.contains(&"takeoff".to_string()), "{seen:?}");
}

#[tokio::test(start_paused = true)]
async fn on_the_rc_switch_path_the_actor_waits_for_the_operator_and_an_abort_lands() {
    let mut r = rig(Engage::RcSwitch).await;
    let h = r.handle.clone();
    let start = tokio::spawn(async move { h.start().await });
    r.px4.serve_for(Duration::from_secs(6)).await;
    assert!(start.await.unwrap().unwrap().passed);
    assert!(
        r.px4.commands().is_empty(),
        "no command before the operator switches: {:?}",
        r.px4.commands()
    );
    assert!(
        r.px4.setpoints() > 200,
        "the stream keeps PX4's proof of life meanwhile"
    );
    // The operator flips the RC switch.
    r.px4.mode = Px4Mode::Offboard;
    r.px4.serve_for(Duration::from_secs(3)).await;
    assert_eq!(
        r.px4.commands().first().map(|c| c.0),
        Some(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)
    );
    assert!(phases(&mut r.events).contains(&"takeoff".to_string()));
    // The operator aborts: the stream stops and AUTO.LAND is commanded.
    r.handle.abort("test").await.unwrap();
    r.px4.serve_for(Duration::from_secs(1)).await;
    let before = r.px4.setpoints();
    r.px4.serve_for(Duration::from_secs(2)).await;
    assert_eq!(r.px4.setpoints(), before, "no new setpoint after the abort");
    let (main, sub) = Px4Mode::AutoLand.numbers();
    let land = (
        MavCmd::MAV_CMD_DO_SET_MODE,
        1.0,
        f32::from(main),
        f32::from(sub),
    );
    assert!(
        r.px4.commands().contains(&land),
        "AUTO.LAND commanded: {:?}",
        r.px4.commands()
    );
    assert!(phases(&mut r.events).contains(&"aborted".to_string()));
}
