//! Interop: pymavlink (from the project's venv) as the ground station against the SITL vehicle
//! over UDP on 127.0.0.1 with an ephemeral port. The Python side
//! (`tests/python/sitl_gcs.py`) drives and checks the whole sequence; this test serves the
//! vehicle at 5× real time and requires the script to finish with every step passed.

#![cfg(feature = "sitl")]
#![allow(clippy::expect_used, clippy::unwrap_used)]

use parcelgcs_sim::fixtures::box8;
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};
use std::path::PathBuf;
use std::process::Command;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_arms_flies_offboard_uploads_a_mission_and_reads_parameters() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let python = root.join("../.venv/bin/python");
    assert!(
        python.exists(),
        "the interop venv is missing: run tests/python/setup.sh"
    );
    let script = root.join("tests/python/sitl_gcs.py");
    let (addr_tx, addr_rx) = tokio::sync::oneshot::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let drone = box8();
    let server = tokio::spawn(async move {
        serve(
            &drone,
            SitlConfig::default(),
            ServeOptions {
                speed: 5.0,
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
    let addr = addr_rx.await.expect("the server reports its address");
    let out = tokio::task::spawn_blocking(move || {
        Command::new(python)
            .arg(script)
            .arg(addr.port().to_string())
            .output()
    })
    .await
    .unwrap()
    .expect("python runs");
    let _ = stop_tx.send(());
    server.await.unwrap().expect("the server stops cleanly");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}\n{stderr}");
    assert!(
        out.status.success() && stdout.contains("GCS DONE"),
        "GCS script failed:\n{stdout}\n{stderr}"
    );
}
