//! Daemon memory: resident set size of `parcelgcs run` idle, and under 1 kHz telemetry.
//!
//! Starts the daemon binary with its vehicle link sending to a UDP socket of this bench (the
//! vehicle stand-in) and both loggers on (MCAP and Rerun into a temporary folder). Idle: the
//! vehicle only sends heartbeats. Loaded: the stand-in sends 1,000 frames/s (ATTITUDE,
//! LOCAL_POSITION_NED, SYS_STATUS, HEARTBEAT in rotation), which the daemon decodes, publishes,
//! and logs. RSS is read from /proc/<pid>/status (VmRSS) once a second.
//!
//!     cargo bench -p parcelgcs --bench rss
//!
//! Without `--bench` it runs two seconds of each phase instead of twenty.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use parcelgcs_protocols::mav::Encoder;
use parcelgcs_protocols::mav::common::*;

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn frames() -> Vec<Vec<u8>> {
    let mut enc = Encoder::new(1, 1, None);
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0x0003_0000,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    });
    let att = MavMessage::ATTITUDE(ATTITUDE_DATA {
        roll: 0.01,
        yaw: 1.0,
        ..Default::default()
    });
    let pos = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        z: -2.0,
        ..Default::default()
    });
    let sys = MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        voltage_battery: 16_000,
        ..Default::default()
    });
    [hb, att, pos, sys]
        .iter()
        .map(|m| enc.encode(m, 0))
        .collect()
}

/// Runs one phase: `rate` frames/s for `secs`; returns (min, max) RSS in KiB over the phase.
fn phase(
    sock: &UdpSocket,
    peer: std::net::SocketAddr,
    pid: u32,
    rate: u64,
    secs: u64,
) -> (u64, u64) {
    let frames = frames();
    let start = Instant::now();
    let (mut lo, mut hi) = (u64::MAX, 0);
    let mut next_sample = start;
    let mut i = 0u64;
    while start.elapsed() < Duration::from_secs(secs) {
        let due = start + Duration::from_secs_f64(i as f64 / rate as f64);
        if Instant::now() >= due {
            let f = if rate <= 1 {
                &frames[0]
            } else {
                &frames[(i % 4) as usize]
            };
            let _ = sock.send_to(f, peer);
            i += 1;
        }
        if Instant::now() >= next_sample {
            let r = rss_kib(pid);
            lo = lo.min(r);
            hi = hi.max(r);
            next_sample += Duration::from_secs(1);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    (lo, hi)
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let secs = if full { 20 } else { 2 };
    let dir = tempfile::tempdir().unwrap();
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = sock.local_addr().unwrap().port();
    let cfg = dir.path().join("rss.toml");
    std::fs::write(
        &cfg,
        format!(
            "[vehicle]\naddress = \"udpout:127.0.0.1:{port}\"\n[mcap]\ndir = \"{d}\"\n[rerun]\ndir = \"{d}\"\n",
            d = dir.path().display()
        ),
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_parcelgcs"))
        .args(["run", "--config"])
        .arg(&cfg)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The daemon's first heartbeat tells us where it listens.
    let mut buf = [0u8; 512];
    sock.set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let (_, daemon) = sock
        .recv_from(&mut buf)
        .expect("the daemon sends its heartbeat");
    sock.set_nonblocking(true).unwrap();
    let pid = child.id();
    let idle = phase(&sock, daemon, pid, 1, secs);
    let loaded = phase(&sock, daemon, pid, 1000, secs);
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(pid.to_string())
        .status();
    let _ = child.wait();
    println!("| phase | seconds | RSS min (MiB) | RSS max (MiB) |");
    println!("|---|---|---|---|");
    for (name, (lo, hi)) in [
        ("idle (heartbeats only)", idle),
        ("1 kHz telemetry, loggers on", loaded),
    ] {
        println!(
            "| {name} | {secs} | {:.1} | {:.1} |",
            lo as f64 / 1024.0,
            hi as f64 / 1024.0
        );
    }
}
