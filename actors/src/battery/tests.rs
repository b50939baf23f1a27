//! The battery policy, table-tested without a runtime; the transports' conversions, their
//! SocketCAN error path, an SLCAN adapter on a pty and a candump replay in paused time.

use parcelgcs_config::{BatteryAction, BatteryConfig, BatteryModuleConfig, CanAddress};
use parcelgcs_protocols::dronecan::{CanFrame, Health, Mode, NodeStatus};
use parcelgcs_protocols::slcan::{self, Bitrate, SlcanDecoder, SlcanMessage};

use super::policy::{Input, LAND_RETRIES, LAND_RETRY_INTERVAL_NS, Output, Policy, Reading};
use super::transport::{
    CanError, CanTransport, from_socketcan, slcan_answer, slcan_open_sequence, to_socketcan,
};
use super::{input_of, reading_of_autopilot};
use crate::bus::VehicleBattery;

const MS: u64 = 1_000_000;

/// Four modules on two belts: nodes 10..=13 are motors 1..=4; belts 1 (motors 1, 2) and 2 (3, 4);
/// motor 4 also reported by the autopilot as battery 0. 4S packs, 1 s hold, 3 s lost.
fn config() -> BatteryConfig {
    let module = (0..4u8)
        .map(|i| BatteryModuleConfig {
            node_id: 10 + i,
            motor: u32::from(i) + 1,
            belt: u32::from(i) / 2 + 1,
            mavlink_battery_id: (i == 3).then_some(0),
        })
        .collect();
    let mut c = BatteryConfig::new("socketcan:can0".parse().unwrap(), module);
    c.discharged_hold_ms = 1000;
    c.lost_after_ms = 3000;
    c
}

fn policy() -> Policy {
    Policy::from_config(&config())
}

/// A 4S pack at `cell_v` per cell, 20 A, 30 °C, `soc` %.
fn reading(cell_v: f32, soc: u8) -> Reading {
    Reading {
        voltage_v: cell_v * 4.0,
        current_a: 20.0,
        temperature_c: 30.0,
        state_of_charge_pct: Some(soc),
        status_flags: 0,
    }
}

fn board(node_id: u8, cell_v: f32, soc: u8) -> Input {
    Input::Board {
        node_id,
        reading: reading(cell_v, soc),
    }
}

/// Every module reports healthy at `t`.
fn all_healthy(p: &mut Policy, t: u64) -> Output {
    let mut out = Output::default();
    for n in 10..14 {
        let o = p.step(board(n, 3.9, 80), t);
        out.events.extend(o.events);
        out.commands.extend(o.commands);
    }
    out
}

/// Drives `node` low from `t` until past the hold time; returns everything that came out.
fn drive_low(p: &mut Policy, node: u8, t: u64) -> Output {
    let mut out = Output::default();
    for k in 0..=11 {
        let o = p.step(board(node, 3.3, 80), t + k * 100 * MS);
        out.modules.extend(o.modules);
        out.events.extend(o.events);
        out.commands.extend(o.commands);
    }
    out
}

#[test]
fn a_module_is_discharged_only_after_its_cells_stay_low_for_the_hold_time() {
    let mut p = policy();
    all_healthy(&mut p, 0);
    // 3.3 V/cell is under 3.5 V; 900 ms is not yet the 1000 ms hold.
    for k in 0..10 {
        p.step(board(10, 3.3, 60), (100 + k * 100) * MS);
    }
    assert_eq!(
        p.discharged_count(),
        0,
        "900 ms low is a sag, not depletion"
    );
    let out = p.step(board(10, 3.3, 60), 1100 * MS);
    assert_eq!(p.discharged_count(), 1, "1000 ms low is depletion");
    let m = &out.modules[0];
    assert!(m.discharged);
    assert_eq!(
        m.discharged_reason.as_deref(),
        Some("cell 3.300 V < 3.500 V for 1000 ms"),
        "the state names the numbers"
    );
}

#[test]
fn a_sag_that_ends_before_the_hold_time_starts_the_count_over() {
    let mut p = policy();
    all_healthy(&mut p, 0);
    for k in 0..8 {
        p.step(board(10, 3.3, 60), k * 100 * MS);
    }
    p.step(board(10, 3.8, 60), 800 * MS);
    for k in 0..8 {
        p.step(board(10, 3.3, 60), (900 + k * 100) * MS);
    }
    assert_eq!(
        p.discharged_count(),
        0,
        "two sags of 800 ms are not one of 1600"
    );
}

#[test]
fn a_discharged_module_recovers_only_past_the_hysteresis() {
    let mut p = policy();
    drive_low(&mut p, 10, 0);
    assert_eq!(p.discharged_count(), 1);
    // Load off: 3.55 V/cell is over 3.5 but not over 3.5 + 0.1.
    p.step(board(10, 3.55, 60), 2000 * MS);
    assert_eq!(p.discharged_count(), 1, "inside the hysteresis band");
    p.step(board(10, 3.61, 60), 2100 * MS);
    assert_eq!(p.discharged_count(), 0, "past the band");
}

#[test]
fn the_discharged_criteria_table() {
    // (reading, hold elapsed, discharged?) with the default thresholds: 3.5 V/cell, 15 %,
    // bad_battery|bms_error.
    let flags = |f: u16| Reading {
        status_flags: f,
        ..reading(3.9, 80)
    };
    let cases: &[(&str, Reading, bool)] = &[
        ("healthy", reading(3.9, 80), false),
        ("cells just under", reading(3.49, 80), true),
        ("cells at the threshold", reading(3.5, 80), false),
        ("charge at the threshold", reading(3.9, 15), true),
        ("charge just over", reading(3.9, 16), false),
        ("bad_battery flag", flags(64), true),
        ("bms_error flag", flags(256), true),
        ("overload is not configured", flags(32), false),
        (
            "unknown voltage and charge",
            Reading {
                voltage_v: f32::NAN,
                state_of_charge_pct: None,
                ..reading(3.9, 80)
            },
            false,
        ),
    ];
    for (name, r, expected) in cases {
        let mut p = policy();
        for k in 0..=10 {
            p.step(
                Input::Board {
                    node_id: 10,
                    reading: *r,
                },
                k * 100 * MS,
            );
        }
        assert_eq!(p.discharged_count() == 1, *expected, "{name}");
    }
}

#[test]
fn a_flag_counts_at_once_without_the_hold_time() {
    let mut p = policy();
    let out = p.step(
        Input::Board {
            node_id: 11,
            reading: Reading {
                status_flags: 64 | 1,
                ..reading(3.9, 80)
            },
        },
        0,
    );
    assert_eq!(p.discharged_count(), 1);
    assert_eq!(
        out.modules[0].discharged_reason.as_deref(),
        Some("status flags bad_battery")
    );
}

#[test]
fn a_charge_threshold_of_zero_ignores_boards_that_report_zero_charge() {
    let mut c = config();
    c.discharged_soc_pct = 0;
    let mut p = Policy::from_config(&c);
    for k in 0..=20 {
        p.step(board(10, 3.9, 0), k * 100 * MS);
    }
    assert_eq!(p.discharged_count(), 0);
}

/// The policy table: how many modules are driven low in turn, and what each step sends.
#[test]
fn the_policy_table_escalates_warn_return_land_as_modules_discharge() {
    // (modules discharged so far, event kinds+actions of that step, commands of that step)
    type Row = (
        u32,
        &'static [(&'static str, &'static str)],
        &'static [BatteryAction],
    );
    let table: &[Row] = &[
        (1, &[("discharged", "warn")], &[]),
        (2, &[("discharged", "return")], &[BatteryAction::Return]),
        (3, &[("discharged", "land")], &[BatteryAction::Land]),
        (4, &[], &[]),
    ];
    let mut p = policy();
    all_healthy(&mut p, 0);
    let mut t = 100 * MS;
    for (i, (count, events, commands)) in table.iter().enumerate() {
        let out = drive_low(&mut p, 10 + i as u8, t);
        t += 2000 * MS;
        assert_eq!(p.discharged_count(), *count);
        let got: Vec<(&str, &str)> = out
            .events
            .iter()
            .map(|e| (e.kind.as_str(), e.action.as_str()))
            .collect();
        assert_eq!(got, *events, "events with {count} discharged");
        assert_eq!(out.commands, *commands, "commands with {count} discharged");
        for e in &out.events {
            assert_eq!(e.discharged, *count, "the event carries the count");
            assert_eq!(
                e.modules.len() as u32,
                *count,
                "and every discharged module's numbers"
            );
            assert!(
                e.modules
                    .iter()
                    .all(|m| m.discharged && m.cell_voltage_v < 3.5)
            );
        }
    }
}

#[test]
fn a_jump_past_several_rules_is_one_event_with_the_strongest_action() {
    let mut p = policy();
    all_healthy(&mut p, 0);
    let mut events = Vec::new();
    let mut commands = Vec::new();
    // Three modules report a bad battery in the same instant.
    for n in 10..13 {
        let o = p.step(
            Input::Board {
                node_id: n,
                reading: Reading {
                    status_flags: 64,
                    ..reading(3.9, 80)
                },
            },
            MS,
        );
        events.extend(o.events);
        commands.extend(o.commands);
    }
    let actions: Vec<&str> = events.iter().map(|e| e.action.as_str()).collect();
    assert_eq!(
        actions,
        ["warn", "return", "land"],
        "one per rule, as each count is reached"
    );
    assert_eq!(commands, [BatteryAction::Return, BatteryAction::Land]);
    assert!(
        events[2]
            .message
            .starts_with("3 of 4 modules discharged (motors 1, 2, 3)"),
        "{}",
        events[2].message
    );
}

#[test]
fn events_are_latched_and_never_repeat_however_often_the_cause_comes_back() {
    let mut p = policy();
    all_healthy(&mut p, 0);
    let first = drive_low(&mut p, 10, 0);
    assert_eq!(first.events.len(), 1);
    // A storm: the module keeps reporting low, recovers, and drops again, for a minute.
    let mut later = Vec::new();
    for k in 0..600u64 {
        let cell = if (k / 50) % 2 == 0 { 3.3 } else { 3.9 };
        later.extend(p.step(board(10, cell, 80), (2000 + k * 100) * MS).events);
    }
    assert!(later.is_empty(), "no event repeats: {later:?}");
}

#[test]
fn commands_only_escalate_and_a_later_weaker_cause_sends_nothing() {
    let mut c = config();
    c.lost_action = BatteryAction::Land;
    c.return_discharged = 1;
    let mut p = Policy::from_config(&c);
    all_healthy(&mut p, 0);
    // Motor 2 goes silent: lost → land.
    let mut t = 0;
    let mut lost = Output::default();
    for k in 1..=40 {
        t = k * 100 * MS;
        for n in [10, 12, 13] {
            p.step(board(n, 3.9, 80), t);
        }
        let o = p.step(Input::Tick, t);
        lost.events.extend(o.events);
        lost.commands.extend(o.commands);
    }
    assert_eq!(lost.events.len(), 1);
    assert_eq!(lost.events[0].kind, "lost");
    assert_eq!(lost.commands, [BatteryAction::Land]);
    assert_eq!(
        lost.events[0].modules[0].motor, 2,
        "the lost module's last numbers"
    );
    // Then a discharged module asks for return: the event is published, nothing is sent.
    let out = drive_low(&mut p, 10, t + 100 * MS);
    assert_eq!(out.events.len(), 1);
    assert_eq!(out.events[0].action, "return");
    assert_eq!(out.events[0].commanded, None, "already landing");
    assert!(out.commands.is_empty());
    assert_eq!(p.commanded(), BatteryAction::Land);
}

#[test]
fn a_module_never_heard_is_not_lost_and_one_heard_then_silent_is() {
    let mut p = policy();
    p.step(board(10, 3.9, 80), 0);
    let out = p.step(Input::Tick, 3000 * MS);
    assert!(out.events.is_empty(), "3000 ms is not past lost_after");
    let out = p.step(Input::Tick, 3100 * MS);
    assert_eq!(p.lost_count(), 1, "only motor 1 was ever heard");
    assert_eq!(out.events[0].kind, "lost");
    assert_eq!(out.events[0].action, "land");
    assert_eq!(out.commands, [BatteryAction::Land]);
    assert!(
        out.events[0].message.contains("no report for 3100 ms"),
        "{}",
        out.events[0].message
    );
    // It comes back: no longer lost, and the event does not come again when it goes again.
    p.step(board(10, 3.9, 80), 3200 * MS);
    assert_eq!(p.lost_count(), 0);
    let out = p.step(Input::Tick, 7000 * MS);
    assert_eq!(p.lost_count(), 1);
    assert!(out.events.is_empty(), "latched");
}

#[test]
fn a_node_status_saying_offline_loses_the_module_at_once() {
    let mut p = policy();
    p.step(board(11, 3.9, 80), 0);
    let status = NodeStatus {
        uptime_sec: 100,
        health: Health::Critical,
        mode: Mode::Offline,
        sub_mode: 0,
        vendor_specific_status_code: 0,
    };
    let out = p.step(
        Input::Status {
            node_id: 11,
            status,
        },
        MS,
    );
    assert_eq!(p.lost_count(), 1);
    assert_eq!(out.events[0].modules[0].health.as_deref(), Some("critical"));
}

#[test]
fn a_module_draining_markedly_faster_than_its_pair_raises_one_imbalance_alarm() {
    let mut p = policy();
    for n in 10..14 {
        p.step(board(n, 3.9, 90), 0);
    }
    // Motor 3 (belt 2) drains 2 points per report, its pair motor 4 one point per ten.
    let mut events = Vec::new();
    for k in 1..=20u8 {
        let t = u64::from(k) * 100 * MS;
        events.extend(p.step(board(12, 3.9, 90 - 2 * k), t).events);
        events.extend(p.step(board(13, 3.9, 90 - k / 10), t).events);
        events.extend(p.step(board(10, 3.9, 90 - k / 10), t).events);
        events.extend(p.step(board(11, 3.9, 90 - k / 10), t).events);
    }
    assert_eq!(events.len(), 1, "{events:?}");
    let e = &events[0];
    assert_eq!((e.kind.as_str(), e.action.as_str()), ("imbalance", "warn"));
    assert!(
        e.message
            .starts_with("belt 2: motor 3 used 16 points of charge more than motor 4 (16 vs 0)"),
        "{}",
        e.message
    );
    assert_eq!(
        e.modules.iter().map(|m| m.motor).collect::<Vec<_>>(),
        [3, 4]
    );
}

#[test]
fn the_autopilot_source_stands_in_only_while_the_board_is_silent() {
    let mut p = policy();
    let low = VehicleBattery {
        id: 0,
        cell_voltages_v: vec![3.2, 3.2, 3.2, 3.2],
        current_a: Some(25.0),
        remaining_pct: Some(50),
        temperature_c: Some(35.0),
        current_consumed_mah: None,
    };
    p.step(board(13, 3.9, 80), 0);
    let autopilot = || Input::Autopilot {
        battery_id: 0,
        reading: reading_of_autopilot(&low),
    };
    for k in 1..=15 {
        p.step(autopilot(), k * 100 * MS);
    }
    assert_eq!(
        p.discharged_count(),
        0,
        "the board is fresh: its reading stands"
    );
    assert_eq!(p.stats().fallback_unused, 15);
    // The board goes silent for over 3 s: the autopilot's BATTERY_STATUS is used.
    for k in 31..=45 {
        p.step(autopilot(), k * 100 * MS);
    }
    assert_eq!(p.discharged_count(), 1);
    let m = &p.modules()[3];
    assert_eq!(m.source, "mavlink");
    assert!(
        (m.voltage_v - 12.8).abs() < 1e-4,
        "the cells' sum: {}",
        m.voltage_v
    );
}

#[test]
fn a_battery_status_with_one_voltage_carries_the_whole_pack_in_cell_zero() {
    let b = VehicleBattery {
        id: 0,
        cell_voltages_v: vec![15.2],
        current_a: None,
        remaining_pct: Some(-1),
        temperature_c: None,
        current_consumed_mah: None,
    };
    let r = reading_of_autopilot(&b);
    assert_eq!(r.voltage_v, 15.2);
    assert!(r.current_a.is_nan());
    assert_eq!(
        r.state_of_charge_pct, None,
        "a negative remaining is unknown"
    );
}

#[test]
fn a_refused_return_falls_back_to_land_and_a_refused_land_is_resent_then_given_up() {
    let mut c = config();
    c.return_discharged = 1;
    c.land_discharged = 0;
    let mut p = Policy::from_config(&c);
    let out = drive_low(&mut p, 10, 0);
    assert_eq!(out.commands, [BatteryAction::Return]);
    let done = |action, accepted| Input::CommandDone {
        action,
        accepted,
        result: if accepted { "accepted" } else { "denied" }.into(),
    };
    let out = p.step(done(BatteryAction::Return, false), 2000 * MS);
    assert_eq!(
        out.commands,
        [BatteryAction::Land],
        "no return: land instead"
    );
    assert_eq!(out.events[0].kind, "command_failed");

    let mut t = 3000 * MS;
    let mut resent = 0;
    let mut events = Vec::new();
    for _ in 0..=LAND_RETRIES {
        events.extend(p.step(done(BatteryAction::Land, false), t).events);
        t += LAND_RETRY_INTERVAL_NS;
        let o = p.step(Input::Tick, t);
        resent += o.commands.len();
    }
    assert_eq!(resent as u32, LAND_RETRIES, "re-sent {LAND_RETRIES} times");
    assert_eq!(
        events.len(),
        2,
        "one event on the first refusal, one on giving up: {events:?}"
    );
    assert!(events[1].message.contains("the operator must act"));
    // More refusals say nothing more.
    assert!(
        p.step(done(BatteryAction::Land, false), t)
            .events
            .is_empty()
    );
}

#[test]
fn an_accepted_land_stops_the_resends() {
    let mut c = config();
    c.land_discharged = 1;
    let mut p = Policy::from_config(&c);
    drive_low(&mut p, 10, 0);
    let refused = Input::CommandDone {
        action: BatteryAction::Land,
        accepted: false,
        result: "temporarily_rejected".into(),
    };
    p.step(refused, 2000 * MS);
    let ok = Input::CommandDone {
        action: BatteryAction::Land,
        accepted: true,
        result: "accepted".into(),
    };
    p.step(ok, 2500 * MS);
    assert!(p.step(Input::Tick, 10_000 * MS).commands.is_empty());
}

#[test]
fn reports_from_nodes_no_module_names_are_counted_and_ignored() {
    let mut p = policy();
    let out = p.step(board(99, 3.0, 0), 0);
    assert!(out.modules.is_empty() && out.events.is_empty());
    assert_eq!(p.stats().unknown, 1);
}

#[test]
fn a_battery_info_becomes_a_reading_in_celsius_with_unknown_charge_above_100() {
    use parcelgcs_protocols::dronecan::{BatteryInfo, BatteryStatusFlags, Message};
    let b = BatteryInfo {
        temperature_k: 303.15,
        voltage_v: 15.5,
        current_a: 21.0,
        average_power_10sec_w: 0.0,
        remaining_capacity_wh: 40.0,
        full_charge_capacity_wh: 80.0,
        hours_to_full_charge_h: 0.0,
        status_flags: BatteryStatusFlags::IN_USE,
        state_of_health_pct: 100,
        state_of_charge_pct: 127,
        state_of_charge_pct_stdev: 0,
        battery_id: 0,
        model_instance_id: 0,
        model_name: Vec::new(),
    };
    let Input::Board { node_id, reading } = input_of(12, Message::BatteryInfo(b)) else {
        panic!("a board reading");
    };
    assert_eq!(node_id, 12);
    assert!((reading.temperature_c - 30.0).abs() < 1e-3);
    assert_eq!(reading.state_of_charge_pct, None);
    assert_eq!(reading.status_flags, 1);
}

// ---------------------------------------------------------------------------------------------
// Transports

#[test]
fn an_slcan_adapter_is_opened_with_close_bitrate_open() {
    // "C\r" "S8\r" "O\r": close (an open adapter refuses to re-open), 1 Mbit/s, open.
    assert_eq!(slcan_open_sequence(Bitrate::Mbit1), b"C\rS8\rO\r");
    assert_eq!(super::transport::slcan_bitrate(1000), Some(Bitrate::Mbit1));
    assert_eq!(
        super::transport::slcan_bitrate(750),
        None,
        "S7 is ambiguous"
    );
    assert_eq!(super::transport::slcan_bitrate(300), None);
}

#[test]
fn pydronecans_opening_commands_are_answered_and_a_bare_cr_is_not() {
    // pydronecan's SLCAN driver sends "\r", "C\r", "S8\r", "O\r", "F\r", waiting for a CR each.
    let mut dec = SlcanDecoder::new();
    let mut answers = Vec::new();
    for m in dec.feed(b"\rC\rS8\rO\rF\r") {
        if let Some(a) = slcan_answer(&m.unwrap()) {
            slcan::encode(&a, &mut answers);
        }
    }
    // C, S8, O: a CR each; F: "F00\r" (no error flags), which also ends in the CR it waits for.
    assert_eq!(answers, b"\r\r\rF00\r");
    assert_eq!(
        slcan_answer(&SlcanMessage::Ok),
        None,
        "two hosts must not ping-pong CRs"
    );
    let frame = SlcanMessage::Frame {
        frame: CanFrame::new(0x123, false, &[1]).unwrap(),
        timestamp_ms: None,
    };
    assert_eq!(slcan_answer(&frame), None);
}

#[test]
fn socketcan_frames_convert_both_ways_for_every_kind() {
    let frames = [
        CanFrame::new(0x1004_4A0A, true, &[1, 2, 3, 4, 5, 6, 7, 0xC0]).unwrap(),
        CanFrame::new(0x7FF, false, &[]).unwrap(),
        CanFrame::new(0x5, true, &[9]).unwrap(),
        CanFrame::remote(0x123, false, 4).unwrap(),
        CanFrame::remote(0x1FFF_FFFF, true, 0).unwrap(),
    ];
    for f in frames {
        let theirs = to_socketcan(&f).unwrap();
        assert_eq!(from_socketcan(&theirs), Some(f), "{f:?}");
    }
    // An extended id below 0x800 stays extended (DroneCAN ids are always 29-bit).
    use socketcan::EmbeddedFrame as _;
    assert!(to_socketcan(&frames[2]).unwrap().is_extended());
}

#[test]
fn socketcan_error_frames_are_not_data() {
    let err =
        socketcan::CanFrame::Error(socketcan::CanErrorFrame::new_error(0x004, &[0; 8]).unwrap());
    assert_eq!(from_socketcan(&err), None);
}

#[tokio::test]
async fn opening_a_socketcan_interface_that_does_not_exist_is_an_error_naming_it() {
    let addr: CanAddress = "socketcan:pgcs_nocan0".parse().unwrap();
    let e = CanTransport::open(&addr, 1000, 1.0).await.unwrap_err();
    let CanError::Open { address, source } = &e else {
        panic!("an open error: {e}");
    };
    assert_eq!(address, "socketcan:pgcs_nocan0");
    assert!(
        source.to_string().contains("No such device"),
        "the kernel's words: {source}"
    );
}

#[tokio::test]
async fn an_slcan_port_that_does_not_exist_is_an_open_error() {
    let addr: CanAddress = "slcan:/dev/pgcs-no-such-tty:115200".parse().unwrap();
    assert!(matches!(
        CanTransport::open(&addr, 1000, 1.0).await,
        Err(CanError::Open { .. })
    ));
}

#[tokio::test]
async fn an_slcan_adapter_on_a_pty_is_opened_answers_a_host_and_delivers_frames() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_serial::SerialPort as _;
    let (mut master, slave) = tokio_serial::SerialStream::pair().unwrap();
    let path = slave.name().unwrap();
    // The pair's own slave end is exclusive; ours opens the path anew.
    drop(slave);
    let addr = CanAddress::Slcan {
        path: path.clone(),
        baud: 115_200,
    };
    let mut t = CanTransport::open(&addr, 500, 1.0).await.unwrap();
    let mut got = Vec::new();
    while !got.ends_with(b"O\r") {
        let mut buf = [0u8; 64];
        let n = master.read(&mut buf).await.unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, b"C\rS6\rO\r", "500 kbit/s is S6");

    // The far end opens us as a host would, then sends a frame.
    let frame = CanFrame::new(0x1004_4A0A, true, &[0xDE, 0xAD, 0xC0]).unwrap();
    let mut bytes = b"C\rS8\rO\r".to_vec();
    slcan::encode_frame(&frame, &mut bytes);
    master.write_all(&bytes).await.unwrap();
    assert_eq!(t.recv().await.unwrap(), Some(frame));
    // Its three commands were answered before the next read.
    let reader = tokio::spawn(async move {
        let mut got = Vec::new();
        while got.len() < 3 {
            let mut buf = [0u8; 16];
            let n = master.read(&mut buf).await.unwrap();
            got.extend_from_slice(&buf[..n]);
        }
        (got, master)
    });
    let recv = tokio::spawn(async move {
        let r = t.recv().await;
        (r.is_ok(), t)
    });
    let (answers, mut master) = reader.await.unwrap();
    assert_eq!(answers, b"\r\r\r");
    master.write_all(b"t123100\r").await.unwrap();
    let (ok, t) = recv.await.unwrap();
    assert!(ok);
    assert_eq!(t.stats().commands_answered, 3);
    assert_eq!(t.stats().frames, 2);
}

#[tokio::test(start_paused = true)]
async fn a_candump_log_is_replayed_at_its_recorded_pace_and_ends() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.log");
    std::fs::write(
        &path,
        "(100.000000) can0 1004440A#C0\n\
         not a candump line\n\
         \n\
         (100.500000) can0 1004440A#C1\n\
         (102.000000) can0 123#R\n",
    )
    .unwrap();
    let addr = CanAddress::Candump(path.display().to_string());
    let mut t = CanTransport::open(&addr, 1000, 2.0).await.unwrap();
    let start = tokio::time::Instant::now();
    let mut at = Vec::new();
    while let Some(f) = t.recv().await.unwrap() {
        at.push((f.id(), start.elapsed().as_millis()));
    }
    // At twice the speed: 0, 250, 1000 ms.
    assert_eq!(at, [(0x1004_440A, 0), (0x1004_440A, 250), (0x123, 1000)]);
    assert_eq!(
        t.stats().line_errors,
        1,
        "the bad line is counted and skipped"
    );
}

// ---------------------------------------------------------------------------------------------
// The actor, on a candump replay in paused time

/// A module's BatteryInfo at `voltage_v` and `current_a`: in use, healthy, 70 % charged, 50 of
/// 77 Wh left, at 300 K.
fn module_info(voltage_v: f32, current_a: f32) -> parcelgcs_protocols::dronecan::BatteryInfo {
    use parcelgcs_protocols::dronecan::{BatteryInfo, BatteryStatusFlags};
    BatteryInfo {
        temperature_k: 300.0,
        voltage_v,
        current_a,
        average_power_10sec_w: 0.0,
        remaining_capacity_wh: 50.0,
        full_charge_capacity_wh: 77.0,
        hours_to_full_charge_h: 0.0,
        status_flags: BatteryStatusFlags::IN_USE,
        state_of_health_pct: 100,
        state_of_charge_pct: 70,
        state_of_charge_pct_stdev: 2,
        battery_id: 0,
        model_instance_id: 0,
        model_name: Vec::new(),
    }
}

/// A candump log of four modules at 10 Hz for `seconds`; nodes in `weak` drop to 3.3 V per cell
/// from 1 s on.
fn candump_log(seconds: u64, weak: &[u8]) -> String {
    use parcelgcs_protocols::candump::CandumpRecord;
    use parcelgcs_protocols::dronecan::Message;
    let mut text = String::new();
    for round in 0..seconds * 10 {
        for node in 10..14u8 {
            let cell = if weak.contains(&node) && round >= 10 {
                3.3
            } else {
                3.9
            };
            let b = module_info(cell * 4.0, 20.0);
            let frames = Message::BatteryInfo(b)
                .to_frames(16, node, (round % 32) as u8)
                .unwrap();
            for frame in frames {
                let record = CandumpRecord {
                    timestamp: std::time::Duration::from_millis(1_700_000_000_000 + round * 100),
                    interface: "can0".into(),
                    frame,
                };
                text.push_str(&record.to_line());
                text.push('\n');
            }
        }
    }
    text
}

#[tokio::test(start_paused = true)]
async fn the_actor_replays_a_candump_log_and_escalates_with_no_vehicle_to_land() {
    use crate::bus::{Bus, BusCapacity, CanLinkStats, SafetyEvent};
    use crate::clock::Clock;
    use crate::supervisor::{ActorCtx, Backoff};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("weak.log");
    std::fs::write(&path, candump_log(3, &[10, 13])).unwrap();
    let mut cfg = config();
    cfg.can = CanAddress::Candump(path.display().to_string());
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut events = bus.subscribe::<SafetyEvent>();
    let mut stats = bus.subscribe::<CanLinkStats>();
    let actor = std::sync::Arc::new(super::BatteryActor::new(cfg, None, Backoff::default()));
    let cancel = tokio_util::sync::CancellationToken::new();
    let ctx = ActorCtx {
        name: "battery",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let run = tokio::spawn({
        let actor = actor.clone();
        async move { actor.run(ctx).await.map_err(|e| e.to_string()) }
    });
    let mut got = Vec::new();
    while got.len() < 3 {
        let e = events.recv().await.unwrap();
        got.push((e.msg.kind, e.msg.action, e.msg.commanded, e.stamp_ns / MS));
    }
    // Motors 1 and 4 went low at 1.0 s and were held for 1 s: both discharged at 2.0 s. The
    // return finds no vehicle link, so the policy lands instead.
    let kinds: Vec<(&str, &str, Option<&str>)> = got
        .iter()
        .map(|(k, a, c, _)| (k.as_str(), a.as_str(), c.as_deref()))
        .collect();
    assert_eq!(
        kinds,
        [
            ("discharged", "warn", None),
            ("discharged", "return", Some("return")),
            ("command_failed", "land", Some("land")),
        ]
    );
    assert!(
        (2000..=2300).contains(&got[0].3),
        "at the hold time after the drop (1000 ms + 1000 ms, plus a report period or two, as \
         tokio's file reads run on the blocking pool): {} ms",
        got[0].3
    );
    cancel.cancel();
    run.await.unwrap().unwrap();
    let mut last = None;
    while let Some(s) = stats.try_recv() {
        last = Some(s.msg);
    }
    let s = last.expect("stats were published");
    assert_eq!(s.transfer_errors, 0);
    assert!(
        s.transfers >= 4 * 10,
        "a second of four modules at least: {s:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_battery_watch_raises_its_safety_event_and_lands_the_vehicle_with_an_ack() {
    use crate::bus::{Bus, BusCapacity, SafetyEvent};
    use crate::clock::Clock;
    use crate::supervisor::ActorCtx;
    use crate::vehicle::VehicleLink;
    use parcelgcs_config::{MavAddress, VehicleConfig};
    use parcelgcs_protocols::mav::common::{
        COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavResult, MavType,
    };
    use parcelgcs_protocols::mav::{Encoder, Framer};

    let vehicle_sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = vehicle_sock.local_addr().unwrap();
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut events = bus.subscribe::<SafetyEvent>();
    let (link, handle) = VehicleLink::new(VehicleConfig::new(MavAddress::UdpOut(addr)), Vec::new());
    let cancel = tokio_util::sync::CancellationToken::new();
    let ctx = ActorCtx {
        name: "vehicle",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let link_task = tokio::spawn(async move { link.run(ctx).await.map_err(|e| e.to_string()) });
    // The vehicle: a PX4 heartbeat for every datagram from the ground, an ACK for the first
    // COMMAND_LONG; it reports the commands it received.
    let vehicle = tokio::spawn(async move {
        let mut framer = Framer::new(None);
        let mut enc = Encoder::new(1, 1, None);
        let mut buf = [0u8; 2048];
        loop {
            let (n, from) = vehicle_sock.recv_from(&mut buf).await.unwrap();
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                ..HEARTBEAT_DATA::default()
            });
            vehicle_sock
                .send_to(&enc.encode(&hb, 0), from)
                .await
                .unwrap();
            for f in framer.decode_datagram(&buf[..n]).into_iter().flatten() {
                if let Some(MavMessage::COMMAND_LONG(c)) = f.message {
                    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                        command: c.command,
                        result: MavResult::MAV_RESULT_ACCEPTED,
                        ..COMMAND_ACK_DATA::default()
                    });
                    vehicle_sock
                        .send_to(&enc.encode(&ack, 0), from)
                        .await
                        .unwrap();
                    return c.command;
                }
            }
        }
    });

    let mut cfg = config();
    cfg.on_actor_failure = BatteryAction::Land;
    let result = super::fail_safe(&bus, Some(&handle), &cfg, "panicked: test").await;
    assert_eq!(result.as_deref(), Some("accepted"));
    let e = events.recv().await.unwrap().msg;
    assert_eq!(
        (e.kind.as_str(), e.action.as_str(), e.commanded.as_deref()),
        ("actor_failed", "land", Some("land"))
    );
    assert!(e.message.contains("panicked: test"), "{}", e.message);
    assert_eq!(e.lost as usize, cfg.module.len());
    assert_eq!(vehicle.await.unwrap(), MavCmd::MAV_CMD_NAV_LAND);

    // A warning-only setting raises the event and commands nothing.
    cfg.on_actor_failure = BatteryAction::Warn;
    assert_eq!(
        super::fail_safe(&bus, Some(&handle), &cfg, "again").await,
        None
    );
    let e = events.recv().await.unwrap().msg;
    assert_eq!((e.action.as_str(), e.commanded), ("warn", None));
    cancel.cancel();
    link_task.await.unwrap().unwrap();
}

/// One round of healthy BatteryInfo from modules 10..=13, as an adapter's SLCAN bytes.
fn healthy_round_slcan(round: u64) -> Vec<u8> {
    use parcelgcs_protocols::dronecan::Message;
    let mut out = Vec::new();
    for node in 10..14u8 {
        let b = module_info(15.6, 5.0);
        for f in Message::BatteryInfo(b)
            .to_frames(16, node, (round % 32) as u8)
            .unwrap()
        {
            slcan::encode_frame(&f, &mut out);
        }
    }
    out
}

/// The socat process of a pty pair, killed when dropped (the adapter unplugged).
struct Socat(std::process::Child);

impl Drop for Socat {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A socat pty pair whose ends are the symlinks `adapter` (the actor's) and `modules` (ours),
/// as a USB adapter's device node comes back under the same name when it is plugged in again.
async fn pty_pair(dir: &std::path::Path) -> Socat {
    let (a, m) = (dir.join("adapter"), dir.join("modules"));
    let _ = std::fs::remove_file(&a);
    let _ = std::fs::remove_file(&m);
    let child = Socat(
        std::process::Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", m.display()))
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("socat (in .ci/apt-packages.txt)"),
    );
    // socat makes the links once both ptys exist: wait for that event.
    tokio::time::timeout(std::time::Duration::from_secs(10), async {
        while !(a.exists() && m.exists()) {
            tokio::task::yield_now().await;
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        }
    })
    .await
    .expect("socat's links appear");
    child
}

/// Writes healthy module reports to the `modules` end every 100 ms until it fails (the pair is
/// gone) or is aborted.
fn feed_modules(path: std::path::PathBuf) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        use tokio::io::AsyncWriteExt;
        use tokio_serial::SerialPortBuilderExt;
        let Ok(mut port) =
            tokio_serial::new(path.display().to_string(), 115_200).open_native_async()
        else {
            return;
        };
        for round in 0.. {
            if port.write_all(&healthy_round_slcan(round)).await.is_err() {
                return;
            }
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_can_adapter_closed_and_reopened_is_reopened_and_its_silent_modules_count_as_lost() {
    use crate::bus::{Bus, BusCapacity, CanLinkStats, SafetyEvent};
    use crate::clock::Clock;
    use crate::supervisor::{ActorCtx, Backoff};
    use std::time::Duration;
    let dir = tempfile::tempdir().unwrap();
    let socat = pty_pair(dir.path()).await;
    let mut cfg = config();
    cfg.can = CanAddress::Slcan {
        path: dir.path().join("adapter").display().to_string(),
        baud: 115_200,
    };
    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut stats = bus.subscribe::<CanLinkStats>();
    let mut events = bus.subscribe::<SafetyEvent>();
    let backoff = Backoff {
        initial: Duration::from_millis(100),
        max: Duration::from_millis(400),
        ..Backoff::default()
    };
    let actor = std::sync::Arc::new(super::BatteryActor::new(cfg, None, backoff));
    let cancel = tokio_util::sync::CancellationToken::new();
    let ctx = ActorCtx {
        name: "battery",
        bus: bus.clone(),
        cancel: cancel.clone(),
        restarts: 0,
    };
    let run = tokio::spawn({
        let actor = actor.clone();
        async move { actor.run(ctx).await.map_err(|e| e.to_string()) }
    });
    let mut feeder = feed_modules(dir.path().join("modules"));
    // 1. Open, and the four modules are heard.
    let first = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            let s = stats.recv().await.unwrap().msg;
            if s.open && s.transfers >= 8 {
                return s;
            }
        }
    })
    .await
    .expect("the adapter opens and the modules are heard");

    // 2. The adapter goes away: the link closes and, after lost_after_ms, every module is lost.
    drop(socat);
    feeder.abort();
    tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            let s = stats.recv().await.unwrap().msg;
            if !s.open {
                return;
            }
        }
    })
    .await
    .expect("the link reports closed");
    let lost = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            let e = events.recv().await.unwrap().msg;
            if e.kind == "lost" {
                return e;
            }
        }
    })
    .await
    .expect("the silent modules are lost");
    assert_eq!(lost.action, "land", "{lost:?}");
    assert!(lost.lost >= 1, "{lost:?}");

    // 3. Plugged in again under the same name: reopened, heard again.
    let socat = pty_pair(dir.path()).await;
    feeder = feed_modules(dir.path().join("modules"));
    let again = tokio::time::timeout(Duration::from_secs(20), async {
        loop {
            let s = stats.recv().await.unwrap().msg;
            if s.open && s.reopens > first.reopens && s.transfers > first.transfers + 8 {
                return s;
            }
        }
    })
    .await
    .expect("the adapter is reopened and the modules heard again");
    assert!(again.reopens >= 1, "{again:?}");
    feeder.abort();
    cancel.cancel();
    run.await.unwrap().unwrap();
    drop(socat);
}
