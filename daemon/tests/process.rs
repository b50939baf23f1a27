use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use parcelgcs_tests::{EVENT_TIMEOUT, Peer, python, root};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

const BIN: &str = env!("CARGO_BIN_EXE_parcelgcs");

pub(crate) fn write_config(dir: &Path, body: &str) -> PathBuf {
    let path = dir.join("parcelgcs.toml");
    std::fs::write(&path, body).unwrap();
    path
}

fn run_config(dir: &Path, vehicle_port: u16) -> PathBuf {
    write_config(
        dir,
        &format!(
            r#"
[daemon]
vehicle_name = "itest"
shutdown_deadline_ms = 5000

[vehicle]
address = "udpout:127.0.0.1:{vehicle_port}"

[mcap]
dir = "{d}/mcap"

[rerun]
dir = "{d}/rrd"
"#,
            d = dir.display()
        ),
    )
}

/// Starts `parcelgcs run` with JSON logs; returns the child and a task collecting log messages.
pub(crate) fn start_daemon(
    config: &Path,
) -> (Child, tokio::sync::mpsc::Receiver<serde_json::Value>) {
    let mut child = Command::new(BIN)
        .args(["--log-format", "json", "run", "--config"])
        .arg(config)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("spawn parcelgcs");
    let (tx, rx) = tokio::sync::mpsc::channel(1024);
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    tokio::spawn(async move {
        while let Ok(Some(line)) = lines.next_line().await {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) {
                let _ = tx.send(v).await;
            } else {
                eprintln!("daemon: {line}");
            }
        }
    });
    (child, rx)
}

pub(crate) async fn wait_log(
    rx: &mut tokio::sync::mpsc::Receiver<serde_json::Value>,
    message: &str,
) {
    tokio::time::timeout(EVENT_TIMEOUT, async {
        while let Some(v) = rx.recv().await {
            if v["message"].as_str().is_some_and(|m| m.contains(message)) {
                return;
            }
        }
        panic!("daemon exited before logging {message:?}");
    })
    .await
    .unwrap_or_else(|_| panic!("daemon never logged {message:?}"));
}

fn signal(child: &Child, sig: i32) {
    let pid = child.id().expect("running") as i32;
    // SAFETY-free: libc::kill is a plain syscall wrapper; this test crate allows it.
    let rc = unsafe_kill(pid, sig);
    assert_eq!(rc, 0, "kill({pid}, {sig})");
}

#[allow(unsafe_code)]
fn unsafe_kill(pid: i32, sig: i32) -> i32 {
    // SAFETY: kill(2) has no memory-safety preconditions.
    unsafe { libc::kill(pid, sig) }
}

fn files_in(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<_> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    v.sort();
    v
}

fn check_mcap(mode: &str, file: &Path) -> serde_json::Value {
    let out = std::process::Command::new(python())
        .arg(root().join("actors/src/mcap_log/check_mcap.py"))
        .arg(mode)
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "check_mcap.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn config_check_prints_the_resolved_config_and_refuses_a_bad_one_with_key_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_config(dir.path(), "[vehicle]\naddress = \"udpin:0.0.0.0:14540\"\n");
    let out = std::process::Command::new(BIN)
        .args(["config", "check"])
        .arg(&good)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("heartbeat_rate_hz = 1.0"),
        "defaults are filled in: {text}"
    );

    let bad = write_config(
        dir.path(),
        "[vehicle]\naddress = \"udpin:0.0.0.0:14540\"\nheartbeat_rate_hz = 500.0\nbogus = 1\n",
    );
    let out = std::process::Command::new(BIN)
        .args(["config", "check"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains(":3: vehicle.heartbeat_rate_hz"), "{err}");
    assert!(err.contains(":4: vehicle.bogus"), "{err}");
}

#[tokio::test]
async fn a_run_refuses_a_bad_config_before_starting_anything() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write_config(
        dir.path(),
        "[vehicle]\naddress = \"udpin:0.0.0.0:14540\"\n[[route]]\nname = \"qgc\"\naddress = \"udpin:0.0.0.0:14540\"\n",
    );
    let out = Command::new(BIN)
        .args(["run", "--config"])
        .arg(&cfg)
        .output()
        .await
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("route[0].address"),
        "the port conflict is named: {err}"
    );
}

#[tokio::test]
async fn sigterm_ends_a_run_with_exit_0_and_recordings_that_third_party_readers_accept() {
    let dir = tempfile::tempdir().unwrap();
    let mut px4 = Peer::start("fake_px4.py", &["vehicle", "60", "0"]);
    let port = px4.next().await["port"].as_u64().unwrap() as u16;
    let (child, mut logs) = start_daemon(&run_config(dir.path(), port));
    wait_log(&mut logs, "vehicle link up").await;
    px4.wait_event("gcs_heartbeat").await;
    px4.wait_event("timesync_answered").await;

    signal(&child, libc::SIGTERM);
    wait_log(&mut logs, "parcelgcs stopped").await;
    let status = tokio::time::timeout(EVENT_TIMEOUT, child.wait_with_output())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(status.status.code(), Some(0), "SIGTERM is a clean exit");
    px4.finish().await;

    let mcaps = files_in(&dir.path().join("mcap"), "mcap");
    assert_eq!(mcaps.len(), 1, "one file per run: {mcaps:?}");
    let report = check_mcap("full", &mcaps[0]);
    let topics = &report["by_topic"];
    for t in [
        "/vehicle/link",
        "/vehicle/state",
        "/mavlink/in",
        "/mavlink/out",
        "/daemon/log",
    ] {
        assert!(
            topics[t].as_u64().unwrap_or(0) > 0,
            "topic {t} recorded: {topics}"
        );
    }
    assert_eq!(
        report["channels"]["/daemon/log"]["schema_name"],
        "foxglove.Log"
    );
    assert_eq!(
        report["statistics"]["message_count"],
        report["non_seeking_messages"]
    );

    let rrds = files_in(&dir.path().join("rrd"), "rrd");
    assert_eq!(rrds.len(), 1, "{rrds:?}");
    let out = std::process::Command::new(root().join(".venv/bin/rerun"))
        .args(["rrd", "verify"])
        .arg(&rrds[0])
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success() && text.contains("1 file verified without error"),
        "{text}"
    );
    let out = std::process::Command::new(python())
        .arg(root().join("actors/src/rerun_log/check_rrd.py"))
        .arg(&rrds[0])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rerun-sdk reads the recording back: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rrd: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rrd["recordings"], 1);
}

#[tokio::test]
async fn after_sigkill_the_chunks_written_so_far_still_read() {
    let dir = tempfile::tempdir().unwrap();
    let mut px4 = Peer::start("fake_px4.py", &["vehicle", "60", "0"]);
    let port = px4.next().await["port"].as_u64().unwrap() as u16;
    let (mut child, mut logs) = start_daemon(&run_config(dir.path(), port));
    wait_log(&mut logs, "vehicle link up").await;
    // The logger closes a chunk at least once a second: wait until one is on disk.
    let mcap_dir = dir.path().join("mcap");
    let mut readable = 0;
    for _ in 0..600 {
        if let Some(f) = files_in(&mcap_dir, "mcap").first() {
            // The streaming reader expands chunks into their messages.
            readable = check_mcap("stream", f)["messages"].as_u64().unwrap_or(0);
            if readable >= 20 {
                break;
            }
        }
        // Polling a file for an observable condition, bounded; not a sleep "to give it time".
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(readable >= 20, "chunks reached the disk before the kill");
    child.start_kill().unwrap();
    child.wait().await.unwrap();
    px4.finish().await;
    let f = &files_in(&mcap_dir, "mcap")[0];
    let report = check_mcap("stream", f);
    assert!(report["messages"].as_u64().unwrap() >= readable, "{report}");
    assert!(
        report["by_topic"]["/mavlink/in"].as_u64().unwrap_or(0) > 0,
        "{report}"
    );
    assert!(
        !report["crc_error"].as_bool().unwrap(),
        "complete chunks have good CRCs: {report}"
    );
}

#[tokio::test]
async fn the_daemon_flies_the_built_in_simulator_over_real_mavlink() {
    let dir = tempfile::tempdir().unwrap();
    let mut sim = Command::new(BIN)
        .args([
            "sim",
            "--platform",
            "A",
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--speed",
            "1",
        ])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let mut sim_err = BufReader::new(sim.stderr.take().unwrap()).lines();
    let line = tokio::time::timeout(EVENT_TIMEOUT, sim_err.next_line())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    let port: u16 = line
        .split("simulated vehicle on ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|a| a.rsplit(':').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("sim announces its address: {line}"));
    let (child, mut logs) = start_daemon(&run_config(dir.path(), port));
    wait_log(&mut logs, "vehicle link up").await;
    signal(&child, libc::SIGTERM);
    let out = tokio::time::timeout(EVENT_TIMEOUT, child.wait_with_output())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    sim.start_kill().unwrap();
    let report = check_mcap("full", &files_in(&dir.path().join("mcap"), "mcap")[0]);
    assert!(
        report["by_topic"]["/vehicle/state"].as_u64().unwrap_or(0) > 0,
        "{report}"
    );
    assert!(
        report["by_topic"]["/vehicle/attitude"]
            .as_u64()
            .unwrap_or(0)
            > 0,
        "{report}"
    );
}
