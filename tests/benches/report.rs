//! The performance report: one table, every row measured side by side in one invocation.
//!
//! - Mocap relay: NatNet 4.1 FRAMEOFDATA at 60 Hz × 1 body in, ODOMETRY out, timed by
//!   `parcelgcs_tests::perf::mocap_probe` (this process, its own thread) playing Motive and the
//!   vehicle. Relays, each its own process on 127.0.0.1: the daemon binary (`parcelgcs run` with
//!   `[vehicle]` and `[mocap]`, loggers on as shipped), a Python relay of OptiTrack's natnetsdk
//!   client and pymavlink (`tests/python/perf_relay_natnet.py`), and the floor relay (this binary
//!   re-run with `--floor`: receive, copy one number into an ODOMETRY, send). Ratios to the floor.
//! - MAVLink forwarding: ATTITUDE at 250 Hz into the forwarder's input, out of its output, timed
//!   by `perf::forward_probe`: the daemon's vehicle link with one `[[route]]` against MAVProxy
//!   (`mavproxy.py --master=udpin:… --out=udpout:… --daemon --non-interactive`).
//! - MCAP logging: the real logger (`mcap_log::run` behind the bus firehose, default `[mcap]`:
//!   zstd, 1 MiB chunks) offered ~100-byte LocalPosition messages at 200k msgs/s; written/s and
//!   drops.
//! - Sim real-time factor: `parcelgcs_sim::Sim` (lockstep, 1 kHz physics and controllers) of
//!   platform A as planned, hovering; simulated seconds per wall second.
//! - Planner: `parcelgcs_airframe::plan` of Table 1's platform A, default settings; median of N.
//! - Gains interpolation: `Interpolator::lookup` of platform A's morphology on the shipped
//!   database; median of N batches of 1000.
//!
//! The daemon binary: this bench runs `cargo build -p parcelgcs` (with `--release` when it is
//! itself a release build) into its own target dir and runs `<target>/<profile>/parcelgcs`, so
//! the daemon measured is the tree's and built like the bench. MAVProxy and the Python peers come
//! from the venv (`tests/python/setup.sh`; `PARCELGCS_PYTHON` overrides). A row whose peer is
//! missing says so in the table instead of a number.
//!
//!     cargo bench -p parcelgcs-tests --bench report -- --bench
//!
//! runs the full measurement (20 s per relay); without `--bench` (`cargo test --benches`) a quick
//! pass of a few seconds per row checks that every row works. The numbers are in the notes of
//! the commit and the report, not here: they depend on the machine and its load.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use parcelgcs_actors::bus::{LocalPosition, LoggerStats};
use parcelgcs_actors::mcap_log;
use parcelgcs_actors::supervisor::ActorCtx;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::gains::{GainsDb, Interpolator, Morphology, default_database_path};
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_config::sections::McapConfig;
use parcelgcs_sim::{FlightMode, Sim, SimConfig};
use parcelgcs_tests::perf::{self, Latency};
use tokio_util::sync::CancellationToken;

/// One line of the table.
struct Row {
    name: String,
    ours: String,
    alternative: String,
    ratio: String,
    unit: &'static str,
    how: String,
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--floor") {
        perf::floor_relay(args[2].parse().unwrap(), args[3].parse().unwrap());
        return;
    }
    let full = args.iter().any(|a| a == "--bench");
    let relay_s = if full { 20.0 } else { 2.0 };
    let mut rows = Vec::new();

    let daemon = daemon_binary();
    let work = tempfile::tempdir().unwrap();
    mocap_rows(&mut rows, daemon.as_deref(), work.path(), relay_s);
    forward_rows(&mut rows, daemon.as_deref(), work.path(), relay_s);
    rows.push(mcap_row(if full { 5.0 } else { 1.0 }));
    rows.push(sim_row(if full { 60.0 } else { 5.0 }));
    let (plan_row, drone) = planner_row(if full { 51 } else { 5 });
    rows.push(plan_row);
    rows.push(gains_row(&drone, if full { 201 } else { 11 }));

    println!(
        "\nparcelgcs performance report ({} pass, {} s per relay; load average {})\n",
        if full { "full" } else { "quick" },
        relay_s,
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!("| row | ours | alternative | ratio | unit | how measured |");
    println!("| --- | ---: | ---: | ---: | --- | --- |");
    for r in rows {
        println!(
            "| {} | {} | {} | {} | {} | {} |",
            r.name, r.ours, r.alternative, r.ratio, r.unit, r.how
        );
    }
}

/// Builds the daemon like this bench (release or debug) and returns its path; `None` (with the
/// reason printed) if cargo fails.
fn daemon_binary() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    // <target>/<profile>/deps/report-<hash>
    let profile_dir = exe.parent()?.parent()?;
    let target = profile_dir.parent()?;
    let release = profile_dir.file_name().is_some_and(|n| n == "release");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args([
        "build",
        "-q",
        "-p",
        "parcelgcs",
        "--bin",
        "parcelgcs",
        "--target-dir",
    ])
    .arg(target)
    .current_dir(parcelgcs_tests::root());
    if release {
        cmd.arg("--release");
    }
    match cmd.status() {
        Ok(s) if s.success() => Some(profile_dir.join("parcelgcs")),
        other => {
            println!("daemon build failed ({other:?}): its rows are not run");
            None
        }
    }
}

/// The daemon on `config` (a TOML text), in `dir`: logs and its control socket stay there.
fn start_daemon(bin: &Path, dir: &Path, name: &str, config: &str) -> Child {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, config).unwrap();
    let run = dir.join(name);
    std::fs::create_dir_all(&run).unwrap();
    Command::new(bin)
        .arg("run")
        .arg("--config")
        .arg(&path)
        .current_dir(&run)
        .env("XDG_RUNTIME_DIR", &run)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// SIGTERM (the daemon's clean shutdown), then reap; a Python peer or MAVProxy the same way.
fn stop(mut child: Child) {
    // kill(1): the workspace forbids `unsafe`, so no libc::kill here.
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

fn python_script(script: &str) -> Command {
    let mut c = Command::new(parcelgcs_tests::python());
    c.arg(parcelgcs_tests::root().join("tests/python").join(script));
    c
}

fn lat_cell(l: &Option<Latency>, f: impl Fn(&Latency) -> f64) -> String {
    match l {
        Some(l) => format!("{:.0}", f(l)),
        None => "no answer".into(),
    }
}

fn ratio_cell(a: &Option<Latency>, b: &Option<Latency>, f: impl Fn(&Latency) -> f64) -> String {
    match (a, b) {
        (Some(a), Some(b)) if f(b) > 0.0 => format!("{:.2}×", f(a) / f(b)),
        _ => "—".into(),
    }
}

fn lost_cell(l: &Option<Latency>) -> String {
    l.map_or("—".into(), |l| format!("{}/{}", l.lost, l.frames))
}

fn mocap_rows(rows: &mut Vec<Row>, daemon: Option<&Path>, dir: &Path, secs: f64) {
    const RATE: f64 = 60.0;
    let frames = (RATE * secs) as usize;
    let mut child = None;
    let floor = perf::mocap_probe(RATE, frames, |motive, vehicle| {
        child = Some(
            Command::new(std::env::current_exe().unwrap())
                .args(["--floor", &motive.to_string(), &vehicle.to_string()])
                .stdin(Stdio::null())
                .spawn()
                .unwrap(),
        );
    });
    if let Some(c) = child.take() {
        stop(c);
    }
    let ours = daemon.and_then(|bin| {
        let r = perf::mocap_probe(RATE, frames, |motive: SocketAddr, vehicle: SocketAddr| {
            let cfg = format!(
                "[daemon]\nvehicle_name = \"perfmocap\"\n\n\
                 [vehicle]\naddress = \"udpout:{vehicle}\"\n\n\
                 [mocap]\nrigid_body = \"parcel\"\nserver = \"127.0.0.1\"\n\
                 command_port = {}\nmode = \"unicast\"\n",
                motive.port()
            );
            child = Some(start_daemon(bin, dir, "mocap", &cfg));
        });
        if let Some(c) = child.take() {
            stop(c);
        }
        r
    });
    let python = perf::mocap_probe(RATE, frames, |motive, vehicle| {
        child = Some(
            python_script("perf_relay_natnet.py")
                .args([
                    "127.0.0.1",
                    &motive.port().to_string(),
                    &vehicle.to_string(),
                    "1",
                ])
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .spawn()
                .unwrap(),
        );
    });
    if let Some(c) = child.take() {
        stop(c);
    }
    let how = |what: &str| {
        format!(
            "{what}; NatNet 4.1 frame sent → ODOMETRY received by the probe, 60 Hz × 1 body, {frames} frames; \
             floor {} µs; ratio = ours/floor, alternative/floor",
            lat_cell(&floor, |l| match what {
                "p99" => l.p99_us,
                "max" => l.max_us,
                _ => l.p50_us,
            })
        )
    };
    for (name, f) in [
        ("p50", (|l: &Latency| l.p50_us) as fn(&Latency) -> f64),
        ("p99", |l: &Latency| l.p99_us),
        ("max", |l: &Latency| l.max_us),
    ] {
        rows.push(Row {
            name: format!("mocap relay latency {name}: daemon vs natnetsdk + pymavlink"),
            ours: lat_cell(&ours, f),
            alternative: lat_cell(&python, f),
            ratio: format!(
                "{} / {}",
                ratio_cell(&ours, &floor, f),
                ratio_cell(&python, &floor, f)
            ),
            unit: "µs",
            how: how(name),
        });
    }
    rows.push(Row {
        name: "mocap relay lost frames".into(),
        ours: lost_cell(&ours),
        alternative: lost_cell(&python),
        ratio: format!("floor {}", lost_cell(&floor)),
        unit: "frames",
        how: "measured frames without an ODOMETRY 300 ms after the last send".into(),
    });
}

fn forward_rows(rows: &mut Vec<Row>, daemon: Option<&Path>, dir: &Path, secs: f64) {
    const RATE: f64 = 250.0;
    let frames = (RATE * secs) as usize;
    let mut child = None;
    let ours = daemon.and_then(|bin| {
        let input: SocketAddr = ([127, 0, 0, 1], perf::free_udp_port()).into();
        let r = perf::forward_probe(RATE, frames, input, |out| {
            let cfg = format!(
                "[daemon]\nvehicle_name = \"perfroute\"\n\n\
                 [vehicle]\naddress = \"udpin:{input}\"\n\n\
                 [[route]]\nname = \"gcs\"\naddress = \"udpout:{out}\"\n"
            );
            child = Some(start_daemon(bin, dir, "route", &cfg));
        });
        if let Some(c) = child.take() {
            stop(c);
        }
        r
    });
    let input: SocketAddr = ([127, 0, 0, 1], perf::free_udp_port()).into();
    let mavproxy_dir = dir.join("mavproxy");
    std::fs::create_dir_all(&mavproxy_dir).unwrap();
    let mavproxy = perf::forward_probe(RATE, frames, input, |out| {
        let bin = parcelgcs_tests::python().with_file_name("mavproxy.py");
        child = Command::new(parcelgcs_tests::python())
            .arg(bin)
            .arg(format!("--master=udpin:{input}"))
            .arg(format!("--out=udpout:{out}"))
            .args(["--daemon", "--non-interactive"])
            .arg(format!("--state-basedir={}", mavproxy_dir.display()))
            .current_dir(&mavproxy_dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .ok();
    });
    if let Some(c) = child.take() {
        stop(c);
    }
    for (name, f) in [
        ("p50", (|l: &Latency| l.p50_us) as fn(&Latency) -> f64),
        ("p99", |l: &Latency| l.p99_us),
    ] {
        rows.push(Row {
            name: format!("MAVLink forwarding latency {name}: vehicle link + route vs MAVProxy"),
            ours: lat_cell(&ours, f),
            alternative: lat_cell(&mavproxy, f),
            ratio: ratio_cell(&ours, &mavproxy, f),
            unit: "µs",
            how: format!(
                "ATTITUDE at 250 Hz into udpin, out of udpout, {frames} frames; lost: ours {}, MAVProxy {}",
                lost_cell(&ours),
                lost_cell(&mavproxy)
            ),
        });
    }
}

fn mcap_row(secs: f64) -> Row {
    const RATE: u64 = 200_000;
    const BURST: u64 = 500;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (written, dropped, published, wall) = rt.block_on(async {
        let bus = Bus::new(Clock::new(), BusCapacity::default());
        let cancel = CancellationToken::new();
        let ctx = ActorCtx {
            name: "mcap",
            bus: bus.clone(),
            cancel: cancel.clone(),
            restarts: 0,
        };
        let cfg = McapConfig {
            dir: dir.path().to_path_buf(),
            ..McapConfig::default()
        };
        let mut stats = bus.subscribe::<LoggerStats>();
        let logger = tokio::spawn(mcap_log::run(ctx, cfg, "perf".into()));
        let mut tick = tokio::time::interval(Duration::from_secs_f64(BURST as f64 / RATE as f64));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
        let total = (RATE as f64 * secs) as u64;
        let start = Instant::now();
        let mut i = 0u64;
        while i < total {
            tick.tick().await;
            for _ in 0..BURST.min(total - i) {
                bus.publish(LocalPosition {
                    time_boot_ms: i as u32,
                    x_m: (i % 1000) as f32 * 0.013,
                    y_m: -((i % 777) as f32) * 0.021,
                    z_m: -2.5 - (i % 13) as f32 * 0.1,
                    vx_m_s: 0.25,
                    vy_m_s: -0.125,
                    vz_m_s: (i % 7) as f32 * 0.01,
                });
                i += 1;
            }
        }
        cancel.cancel();
        logger.await.unwrap().unwrap();
        // Until the file is finished: the drain counts in the wall time.
        let wall = start.elapsed().as_secs_f64();
        let mut last = None;
        while let Some(s) = stats.try_recv() {
            last = Some(s.msg);
        }
        let last = last.expect("the logger's final counters");
        (last.written, last.dropped, i, wall)
    });
    Row {
        name: "MCAP logging throughput at 200k msgs/s offered".into(),
        ours: format!("{:.0}", written as f64 / wall),
        alternative: "—".into(),
        ratio: format!("{:.2} of offered", written as f64 / published.max(1) as f64),
        unit: "msgs/s",
        how: format!(
            "LocalPosition (~100 B JSON) on the bus at 200k msgs/s offered for {secs} s → mcap_log::run, \
             default [mcap] (zstd, 1 MiB chunks), written ÷ wall incl. drain; {dropped} dropped of {published}"
        ),
    }
}

fn platform_a() -> (Catalog, parcelgcs_airframe::Plan) {
    let catalog = Catalog::default_catalog().unwrap();
    let p = plan(&Platform::A.parcel(), &catalog, &PlanSettings::default()).unwrap();
    (catalog, p)
}

fn sim_row(sim_s: f64) -> Row {
    let (_, p) = platform_a();
    let mut sim = Sim::new(&p.drone(), SimConfig::default()).unwrap();
    assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
    sim.arm().unwrap();
    sim.takeoff(Some(2.0)).unwrap();
    assert!(sim.run_until(20.0, |s| s.status().mode == FlightMode::Hold));
    let t0 = Instant::now();
    let steps = (sim_s / 0.1).round() as usize;
    for _ in 0..steps {
        sim.step(0.1);
    }
    let wall = t0.elapsed().as_secs_f64();
    Row {
        name: "sim real-time factor, platform A hover".into(),
        ours: format!("{:.0}", steps as f64 * 0.1 / wall),
        alternative: "—".into(),
        ratio: "—".into(),
        unit: "× real time",
        how: format!(
            "parcelgcs_sim::Sim lockstep (1 kHz physics + PX4-like cascade + EKF), {sim_s} s of hover after take-off, sim s ÷ wall s"
        ),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn planner_row(n: usize) -> (Row, parcelgcs_airframe::AssembledDrone) {
    let (catalog, p) = platform_a();
    let parcel = Platform::A.parcel();
    let settings = PlanSettings::default();
    let times: Vec<f64> = (0..n)
        .map(|_| {
            let t0 = Instant::now();
            let r = plan(std::hint::black_box(&parcel), &catalog, &settings);
            let dt = t0.elapsed().as_secs_f64();
            assert!(r.is_ok());
            dt * 1e6
        })
        .collect();
    (
        Row {
            name: "planner, Table 1 platform A".into(),
            ours: format!("{:.1}", median(times)),
            alternative: "—".into(),
            ratio: "—".into(),
            unit: "µs",
            how: format!("parcelgcs_airframe::plan, default settings, median of {n}"),
        },
        p.drone(),
    )
}

fn gains_row(drone: &parcelgcs_airframe::AssembledDrone, n: usize) -> Row {
    const BATCH: usize = 1000;
    let db = GainsDb::open_read_only(&default_database_path()).unwrap();
    let rows = db.tuned().unwrap();
    let ip = Interpolator::new(&rows).unwrap();
    let q = Morphology::of(drone);
    let times: Vec<f64> = (0..n)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..BATCH {
                std::hint::black_box(ip.lookup(std::hint::black_box(&q)).unwrap());
            }
            t0.elapsed().as_secs_f64() * 1e6 / BATCH as f64
        })
        .collect();
    Row {
        name: "gains interpolation, platform A".into(),
        ours: format!("{:.2}", median(times)),
        alternative: "—".into(),
        ratio: "—".into(),
        unit: "µs",
        how: format!(
            "Interpolator::lookup on the shipped database ({} tuned rows), median of {n} batches of {BATCH}",
            rows.len()
        ),
    }
}
