//! Shared helpers of the end-to-end and interop tests: the Python venv with the third-party
//! peers (pymavlink, mcap, rerun-sdk, ...), Python peer processes that speak JSON lines, and the
//! daemon binary.
//!
//! Peers are waited on by their events (a line of JSON), with a generous upper bound that only
//! turns a hang into a failure; nothing sleeps to "give it time".
#![allow(clippy::unwrap_used, clippy::expect_used)]

pub mod perf;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader, Lines};
use tokio::process::{Child, ChildStdin, ChildStdout, Command};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The venv's interpreter (`PARCELGCS_PYTHON` overrides); the venv is made by
/// `tests/python/setup.sh`, which the README's test command runs.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("PARCELGCS_PYTHON") {
        return PathBuf::from(p);
    }
    let p = root().join(".venv/bin/python");
    assert!(
        p.exists(),
        "interop peers missing: run tests/python/setup.sh ({})",
        p.display()
    );
    p
}

/// Upper bound on waiting for a peer's event: a hang becomes a failure, not a stuck suite.
pub const EVENT_TIMEOUT: Duration = Duration::from_secs(30);

/// A Python peer speaking JSON lines on stdout; closing its stdin ends it.
#[derive(Debug)]
pub struct Peer {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Lines<BufReader<ChildStdout>>,
    /// Every event seen so far.
    pub seen: Vec<serde_json::Value>,
}

impl Peer {
    /// Starts `tests/python/<script>` with `args`.
    pub fn start(script: &str, args: &[&str]) -> Self {
        let mut child = Command::new(python())
            .arg(root().join("tests/python").join(script))
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true)
            .spawn()
            .expect("spawn python peer");
        let stdin = child.stdin.take();
        let lines = BufReader::new(child.stdout.take().unwrap()).lines();
        Self {
            child,
            stdin,
            lines,
            seen: Vec::new(),
        }
    }

    /// The next JSON line.
    pub async fn next(&mut self) -> serde_json::Value {
        let line = tokio::time::timeout(EVENT_TIMEOUT, self.lines.next_line())
            .await
            .expect("peer said nothing in time")
            .expect("peer stdout")
            .expect("peer exited");
        let v: serde_json::Value = serde_json::from_str(&line).expect("peer line is JSON");
        self.seen.push(v.clone());
        v
    }

    /// Waits for an event named `name` (or returns it if already seen).
    pub async fn wait_event(&mut self, name: &str) -> serde_json::Value {
        if let Some(v) = self.seen.iter().find(|v| v["event"] == name) {
            return v.clone();
        }
        loop {
            let v = self.next().await;
            if v["event"] == name {
                return v;
            }
        }
    }

    /// Writes a line to the peer's stdin.
    pub async fn say(&mut self, line: &str) {
        if let Some(stdin) = self.stdin.as_mut() {
            stdin
                .write_all(format!("{line}\n").as_bytes())
                .await
                .unwrap();
        }
    }

    /// Ends the peer (closes its stdin, waits for it).
    pub async fn finish(mut self) {
        self.stdin.take();
        let _ = tokio::time::timeout(EVENT_TIMEOUT, self.child.wait()).await;
    }
}

/// A free TCP port on 127.0.0.1, by binding port 0 and closing the listener: for peers that
/// cannot report the port a `:0` listener bound (Zenoh's stable API, str2str). Another process may
/// take it in between, which loopback tests on one machine accept.
pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or_else(|e| panic!("no free TCP port on 127.0.0.1: {e}"))
}
