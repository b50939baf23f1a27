//! `parcelgcs configure` against `parcelgcs run` as processes: the daemon (with `[control]`)
//! linked to the built-in simulator (`parcelgcs sim`, UDP on 127.0.0.1, port 0), the CLI asking
//! it for platform B's plan and database gains and a verified upload, then a refusal (gains
//! outside the database's hull are not uploaded) and a clear error when no daemon listens.

use std::path::Path;
use std::process::Stdio;

use parcelgcs_tests::EVENT_TIMEOUT;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

const BIN: &str = env!("CARGO_BIN_EXE_parcelgcs");

async fn start_sim() -> (Child, u16) {
    let mut sim = Command::new(BIN)
        .args(["sim", "--platform", "B", "--mavlink", "udpin:127.0.0.1:0"])
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let mut err = BufReader::new(sim.stderr.take().unwrap()).lines();
    let line = tokio::time::timeout(EVENT_TIMEOUT, err.next_line())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    let port = line
        .split("simulated vehicle on ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|a| a.rsplit(':').next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("sim announces its address: {line}"));
    // Keep reading its stderr so it never blocks on a full pipe.
    tokio::spawn(async move { while let Ok(Some(_)) = err.next_line().await {} });
    (sim, port)
}

/// Starts the daemon; returns it once its log says the vehicle link is up and the control
/// endpoint listens.
async fn start_daemon(dir: &Path, port: u16) -> Child {
    let config = dir.join("parcelgcs.toml");
    std::fs::write(
        &config,
        format!(
            r#"
[daemon]
vehicle_name = "cfgtest"

[vehicle]
address = "udpout:127.0.0.1:{port}"

[mcap]
dir = "{d}/mcap"

[rerun]
enabled = false

[control]
socket = "{d}/ctl.sock"
output_dir = "{d}/parcels"
upload_timeout_ms = 300
"#,
            d = dir.display()
        ),
    )
    .unwrap();
    let mut child = Command::new(BIN)
        .args(["--log-format", "json", "run", "--config"])
        .arg(&config)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let (mut link, mut control) = (false, false);
    tokio::time::timeout(EVENT_TIMEOUT, async {
        while !(link && control) {
            let line = lines.next_line().await.unwrap().expect("daemon running");
            link |= line.contains("vehicle link up");
            control |= line.contains("control endpoint listening");
        }
    })
    .await
    .expect("the daemon's link is up and its control endpoint listens");
    tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });
    child
}

async fn configure(args: &[&str]) -> std::process::Output {
    tokio::time::timeout(
        EVENT_TIMEOUT,
        Command::new(BIN)
            .arg("configure")
            .args(args)
            .stdin(Stdio::null())
            .output(),
    )
    .await
    .unwrap()
    .unwrap()
}

#[tokio::test]
async fn configure_uploads_platform_bs_gains_and_geometry_through_the_running_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let (mut sim, port) = start_sim().await;
    let mut daemon = start_daemon(dir.path(), port).await;
    let socket = dir.path().join("ctl.sock");
    let s = socket.to_str().unwrap();

    let out = configure(&["--platform", "B", "--upload", "--socket", s]).await;
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("gains from the gains database"), "{stdout}");
    assert!(
        stdout.contains("0 refused, 0 timed out, 0 unknown"),
        "{stdout}"
    );
    let folder = dir.path().join("parcels/parcel_500x500x80mm_760g_B");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("upload_report.json")).unwrap())
            .unwrap();
    let params = report["params"].as_array().unwrap();
    assert!(params.iter().all(|p| p["status"] == "ok"), "{report}");
    assert!(
        params.iter().any(|p| p["name"] == "CA_ROTOR_COUNT")
            && params.iter().any(|p| p["name"] == "MC_PITCHRATE_P"),
        "gains and geometry: {report}"
    );
    let qgc = std::fs::read_to_string(folder.join("vehicle.params")).unwrap();
    assert_eq!(
        qgc.lines().filter(|l| !l.starts_with('#')).count(),
        params.len(),
        "the QGC file holds what was uploaded"
    );

    // A 20 kg parcel is far outside the database: its extrapolated gains are not uploaded,
    // and the command says so with a failing exit status.
    let out = configure(&[
        "--length-m",
        "1.2",
        "--width-m",
        "1.0",
        "--height-m",
        "0.3",
        "--mass-kg",
        "20",
        "--upload",
        "--socket",
        s,
    ])
    .await;
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("the daemon refused"), "{stderr}");

    // Ends only the daemon this test started, by its pid, as an operator's Ctrl-C would.
    let killed = Command::new("kill")
        .args(["-TERM", &daemon.id().unwrap().to_string()])
        .status()
        .await
        .unwrap();
    assert!(killed.success());
    let status = tokio::time::timeout(EVENT_TIMEOUT, daemon.wait())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(status.code(), Some(0));
    assert!(!socket.exists(), "the daemon removes its socket");
    sim.start_kill().unwrap();

    let out = configure(&["--platform", "B", "--socket", s]).await;
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no daemon listens at"), "{stderr}");
}
