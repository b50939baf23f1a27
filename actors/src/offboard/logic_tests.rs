use super::*;
use parcelgcs_airframe::trajectory::Table2;

const MS: u64 = 1_000_000;

fn logic(engage: Engage) -> OffboardLogic {
    let p = OffboardParams {
        engage,
        ..OffboardParams::default()
    };
    OffboardLogic::new(p, Trajectory::new(Table2::default()).unwrap())
}

fn commands(out: &[Output]) -> Vec<VehicleCommand> {
    out.iter()
        .filter_map(|o| match o {
            Output::Command(c) => Some(*c),
            _ => None,
        })
        .collect()
}

fn events(out: &[Output]) -> Vec<String> {
    out.iter()
        .filter_map(|o| match o {
            Output::Event { phase, .. } => Some(phase.clone()),
            _ => None,
        })
        .collect()
}

fn setpoints(out: &[Output]) -> usize {
    out.iter()
        .filter(|o| matches!(o, Output::Setpoint(_)))
        .count()
}

/// Ticks every 20 ms from `from` to `to` (ns), collecting outputs.
fn run(l: &mut OffboardLogic, from: u64, to: u64) -> Vec<Output> {
    let mut out = Vec::new();
    let mut t = from;
    while t < to {
        out.extend(l.step(Input::Tick, t));
        t += 20 * MS;
    }
    out
}

fn vehicle(armed: bool, mode: &str) -> Input {
    Input::Vehicle {
        armed,
        mode: mode.into(),
    }
}

/// Brings a command-engaged logic to flight at t = 2 s; returns the time flight began.
fn fly(l: &mut OffboardLogic) -> u64 {
    l.step(Input::Start(Ok(())), 0);
    run(l, 0, 1_020 * MS);
    l.step(vehicle(false, "OFFBOARD"), 1_500 * MS);
    l.step(vehicle(true, "OFFBOARD"), 2_000 * MS);
    assert_eq!(l.stage(), Stage::Flying);
    2_000 * MS
}

#[test]
fn nothing_is_sent_before_the_operator_starts() {
    let mut l = logic(Engage::Command);
    assert!(run(&mut l, 0, 5_000 * MS).is_empty());
}

#[test]
fn offboard_is_requested_only_after_a_second_of_50_hz_stream() {
    let mut l = logic(Engage::Command);
    l.step(Input::Start(Ok(())), 0);
    let warm = run(&mut l, 0, 1_000 * MS);
    assert!(commands(&warm).is_empty(), "no command during the warm-up");
    assert_eq!(setpoints(&warm), 50, "50 Hz for a second");
    let next = l.step(Input::Tick, 1_000 * MS);
    assert_eq!(
        commands(&next),
        vec![VehicleCommand::SetMode(Px4Mode::Offboard)]
    );
    assert_eq!(
        setpoints(&next),
        1,
        "the stream keeps running while OFFBOARD is requested"
    );
    // The ground point is what is streamed before flight.
    let Some(Output::Setpoint(sp)) = next.iter().find(|o| matches!(o, Output::Setpoint(_))) else {
        panic!("a setpoint");
    };
    assert_eq!(sp.position_ned_m, [0.0, 0.0, 0.0]);
}

#[test]
fn arming_follows_offboard_and_the_flight_clock_starts_when_armed() {
    let mut l = logic(Engage::Command);
    l.step(Input::Start(Ok(())), 0);
    run(&mut l, 0, 1_020 * MS);
    let out = l.step(vehicle(false, "OFFBOARD"), 1_500 * MS);
    assert_eq!(commands(&out), vec![VehicleCommand::Arm]);
    assert_eq!(l.stage(), Stage::Arming);
    l.step(vehicle(true, "OFFBOARD"), 2_000 * MS);
    assert_eq!(l.flight_time_s(2_000 * MS), Some(0.0));
    let out = l.step(Input::Tick, 2_000 * MS);
    assert_eq!(events(&out), vec!["takeoff"]);
}

#[test]
fn the_whole_table_2_is_streamed_with_every_phase_announced_then_auto_land() {
    let mut l = logic(Engage::Command);
    let t0 = fly(&mut l);
    let out = run(&mut l, t0, t0 + 61_000 * MS);
    assert_eq!(
        events(&out),
        vec![
            "takeoff",
            "hold_before",
            "lissajous",
            "hold_after",
            "land",
            "done"
        ]
    );
    assert_eq!(
        commands(&out),
        vec![VehicleCommand::SetMode(Px4Mode::AutoLand)]
    );
    assert_eq!(setpoints(&out), 3000, "60 s at 50 Hz");
    assert_eq!(l.stage(), Stage::Done);
    assert!(
        run(&mut l, t0 + 61_000 * MS, t0 + 62_000 * MS).is_empty(),
        "silent when done"
    );
}

#[test]
fn the_rc_switch_path_never_requests_offboard_and_starts_when_the_operator_switches() {
    let mut l = logic(Engage::RcSwitch);
    l.step(Input::Start(Ok(())), 0);
    let out = run(&mut l, 0, 8_000 * MS);
    assert!(
        commands(&out).is_empty(),
        "the actor waits for the RC: {out:?}"
    );
    assert_eq!(setpoints(&out), 400, "the stream stays alive while waiting");
    l.step(vehicle(false, "POSCTL"), 8_000 * MS);
    assert_eq!(l.stage(), Stage::AwaitOffboard);
    let out = l.step(vehicle(false, "OFFBOARD"), 8_100 * MS);
    assert_eq!(commands(&out), vec![VehicleCommand::Arm]);
    l.step(vehicle(true, "OFFBOARD"), 8_300 * MS);
    assert_eq!(l.stage(), Stage::Flying);
}

#[test]
fn the_rc_switch_path_gives_up_after_the_engage_timeout() {
    let mut l = logic(Engage::RcSwitch);
    l.step(Input::Start(Ok(())), 0);
    let out = run(&mut l, 0, 12_000 * MS);
    assert_eq!(events(&out).last().map(String::as_str), Some("aborted"));
    assert!(commands(&out).is_empty(), "not armed, nothing to command");
    assert_eq!(l.stage(), Stage::Aborted);
}

#[test]
fn a_failed_preflight_check_refuses_the_flight_without_streaming() {
    let mut l = logic(Engage::Command);
    let out = l.step(Input::Start(Err("mocap: no rigid body".into())), 0);
    assert_eq!(events(&out), vec!["aborted"]);
    assert!(run(&mut l, 0, 3_000 * MS).is_empty());
}

#[test]
fn a_refused_offboard_request_aborts_before_arming() {
    let mut l = logic(Engage::Command);
    l.step(Input::Start(Ok(())), 0);
    run(&mut l, 0, 1_020 * MS);
    let out = l.step(
        Input::CommandDone {
            command: VehicleCommand::SetMode(Px4Mode::Offboard),
            accepted: false,
            detail: "denied".into(),
        },
        1_100 * MS,
    );
    assert_eq!(events(&out), vec!["aborted"]);
    assert!(commands(&out).is_empty());
}

fn abort_in_flight(input: Input) -> (Vec<Output>, OffboardLogic) {
    let mut l = logic(Engage::Command);
    let t0 = fly(&mut l);
    run(&mut l, t0, t0 + 20_000 * MS);
    let out = l.step(input, t0 + 20_000 * MS);
    let after = run(&mut l, t0 + 20_000 * MS, t0 + 25_000 * MS);
    assert_eq!(
        setpoints(&after),
        0,
        "no new trajectory point after an abort"
    );
    (out, l)
}

#[test]
fn operator_abort_in_flight_stops_the_stream_and_lands_by_default() {
    let (out, l) = abort_in_flight(Input::Abort("operator".into()));
    assert_eq!(events(&out), vec!["aborted"]);
    assert_eq!(
        commands(&out),
        vec![VehicleCommand::SetMode(Px4Mode::AutoLand)]
    );
    assert_eq!(l.stage(), Stage::Aborted);
}

#[test]
fn mocap_dropout_in_flight_commands_the_configured_hold() {
    let mut l = OffboardLogic::new(
        OffboardParams {
            on_abort: AbortAction::Hold,
            ..OffboardParams::default()
        },
        Trajectory::new(Table2::default()).unwrap(),
    );
    let t0 = fly(&mut l);
    let out = l.step(Input::MocapLost(true), t0 + 3_000 * MS);
    assert_eq!(
        commands(&out),
        vec![VehicleCommand::SetMode(Px4Mode::AutoLoiter)]
    );
    assert_eq!(setpoints(&run(&mut l, t0 + 3_000 * MS, t0 + 4_000 * MS)), 0);
}

#[test]
fn link_loss_in_flight_aborts() {
    let (out, _) = abort_in_flight(Input::LinkUp(false));
    assert_eq!(events(&out), vec!["aborted"]);
}

#[test]
fn a_battery_event_that_already_commanded_a_landing_is_not_overridden() {
    let (out, _) = abort_in_flight(Input::Safety {
        kind: "discharged".into(),
        action: "land".into(),
        commanded: Some("land".into()),
    });
    assert_eq!(events(&out), vec!["aborted"]);
    assert!(
        commands(&out).is_empty(),
        "the battery actor's command stands"
    );
}

#[test]
fn a_battery_warning_does_not_stop_the_flight() {
    let mut l = logic(Engage::Command);
    let t0 = fly(&mut l);
    let out = l.step(
        Input::Safety {
            kind: "imbalance".into(),
            action: "warn".into(),
            commanded: None,
        },
        t0 + MS,
    );
    assert!(out.is_empty());
    assert_eq!(l.stage(), Stage::Flying);
}

#[test]
fn the_operator_switching_out_of_offboard_takes_over_without_a_command() {
    let (out, _) = abort_in_flight(vehicle(true, "POSCTL"));
    assert_eq!(events(&out), vec!["aborted"]);
    assert!(commands(&out).is_empty(), "the operator has the sticks");
}

#[test]
fn the_stream_period_never_falls_below_px4s_proof_of_life() {
    let p = OffboardParams {
        rate_hz: 0.5,
        ..OffboardParams::default()
    };
    let l = OffboardLogic::new(p, Trajectory::new(Table2::default()).unwrap());
    assert!(1.0 / l.period_s() > PX4_MIN_STREAM_HZ);
}
