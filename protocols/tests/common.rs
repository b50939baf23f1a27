//! Helpers shared by the interop tests: the venv's Python, which tests/python/setup.sh creates.
use std::path::PathBuf;
use std::process::{Command, Output};

/// The interpreter of the project's venv (`PARCELGCS_PYTHON` overrides it).
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("PARCELGCS_PYTHON") {
        return PathBuf::from(p);
    }
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python"));
    assert!(
        p.exists(),
        "interop peers missing: run tests/python/setup.sh (expected {})",
        p.display()
    );
    p
}

/// Runs a Python snippet with `stdin` bytes and returns its output; panics with its stderr when it
/// fails, so a broken peer names itself.
pub fn run_python(script: &str, stdin: &[u8]) -> Output {
    use std::io::Write;
    let mut child = Command::new(python())
        .arg("-c")
        .arg(script)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn python");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin)
        .expect("write stdin");
    let out = child.wait_with_output().expect("python output");
    assert!(
        out.status.success(),
        "python peer failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}
