//! `parcelgcs run` with `[offboard]` and `[zenoh]`: the offboard actor is started and reachable
//! through the bridge's `cmd/start_experiment` and `cmd/abort`. No vehicle answers here, so the
//! pre-flight check must refuse the flight and say which items failed.
use std::time::Duration;

use parcelgcs_actors::zenoh_bridge::client::Remote;
use parcelgcs_tests::{EVENT_TIMEOUT, free_tcp_port};

use crate::process::{start_daemon, wait_log, write_config};

/// A Zenoh session that talks on loopback only (no multicast scouting).
fn zenoh_file(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("zenoh.json5");
    std::fs::write(&path, r#"{ scouting: { multicast: { enabled: false } } }"#).unwrap();
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn run_starts_the_offboard_actor_and_the_bridge_gets_its_preflight_refusal_and_abort() {
    let dir = tempfile::tempdir().unwrap();
    let zport = free_tcp_port();
    // Nothing listens on the vehicle's port: the link never comes up.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let vport = silent.local_addr().unwrap().port();
    let config = write_config(
        dir.path(),
        &format!(
            r#"
[daemon]
vehicle_name = "exp1"
shutdown_deadline_ms = 3000

[vehicle]
address = "udpout:127.0.0.1:{vport}"

[offboard]

[zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:{zport}"]
config_file = "{zfile}"
"#,
            zfile = zenoh_file(dir.path()).display()
        ),
    );
    let (mut child, mut logs) = start_daemon(&config);
    wait_log(&mut logs, "parcelgcs running").await;

    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{zport}\"]"))
        .unwrap();
    let remote = Remote::open(c).await.unwrap();
    remote
        .wait_alive("exp1", "daemon", EVENT_TIMEOUT)
        .await
        .unwrap();

    let started = remote
        .command("exp1", "start_experiment", EVENT_TIMEOUT)
        .await
        .unwrap();
    assert_eq!(started["result"], "denied", "{started}");
    assert_eq!(started["preflight"]["passed"], false, "{started}");
    let items = started["preflight"]["items"].as_array().unwrap();
    let link = items.iter().find(|i| i["name"] == "link").unwrap();
    assert_eq!(link["status"], "fail", "{started}");

    let aborted = remote
        .command("exp1", "abort", EVENT_TIMEOUT)
        .await
        .unwrap();
    assert_eq!(aborted["result"], "requested", "{aborted}");
    remote.close().await.unwrap();

    child.start_kill().unwrap();
    let _ = tokio::time::timeout(Duration::from_secs(10), child.wait()).await;
}
