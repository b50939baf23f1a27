//! The paper's indoor experiment end to end, for all four platforms of Table 1 at once: the SITL
//! vehicle (`sim::sitl::serve`, its motion-capture model on with 50 ms latency and its sensor
//! noise on, as by default) on 127.0.0.1 with a port the OS picks, and the daemon's side in
//! process — bus, supervisor, vehicle link and the offboard actor — flying Table 2 over MAVLink:
//! pre-flight check, warm-up stream, OFFBOARD, arm, take-off, hold, Lissajous, hold, land. The
//! RMSE of PX4's local position and attitude against the streamed setpoints (the paper's method,
//! `actors::analyze`) must stay under the paper's real-flight averages for X, Y and Z
//! (4.3 / 4.5 / 1.6 cm); yaw is reported.
//!
//! Known limit: the mocap path here is the simulator's internal vision model, not the Motive
//! emulator and the mocap actor (tests/tests/mocap.rs covers that chain); the pre-flight items
//! that need them, the batteries and the parameter list are skipped by name and checked to be
//! reported as skipped. Real time: about 65 s of wall clock, the four flights in parallel.

use std::sync::Arc;
use std::time::Duration;

use parcelgcs_actors::analyze::{Flight, SetpointSample};
use parcelgcs_actors::bus::{
    Attitude, LocalPosition, OffboardEvent, OffboardSetpoint, PreflightStatus, VehicleState,
};
use parcelgcs_actors::offboard::logic::OffboardParams;
use parcelgcs_actors::offboard::preflight::PreflightLimits;
use parcelgcs_actors::offboard::{OffboardActor, OffboardSettings};
use parcelgcs_actors::supervisor::{Backoff, Restart, Stage, Supervisor};
use parcelgcs_actors::vehicle::VehicleLink;
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::trajectory::{Geofence, Table2, Trajectory};
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_config::{MavAddress, VehicleConfig};
use parcelgcs_sim::sitl::{ServeOptions, SitlConfig, serve};

/// One Table 2 flight of `platform`; returns what the analysis needs and the phases seen.
async fn fly(platform: Platform, name: &str) -> (Flight, Vec<String>) {
    let catalog = Catalog::default_catalog().unwrap();
    let drone = plan(&platform.parcel(), &catalog, &PlanSettings::default())
        .unwrap()
        .drone();
    let (addr_tx, addr_rx) = tokio::sync::oneshot::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sim = tokio::spawn(async move {
        serve(
            &drone,
            SitlConfig::default(),
            ServeOptions::default(),
            |a| {
                let _ = addr_tx.send(a);
            },
            async {
                let _ = stop_rx.await;
            },
        )
        .await
    });
    let sim_addr = addr_rx.await.unwrap();

    let bus = Bus::new(Clock::new(), BusCapacity::default());
    let mut sup = Supervisor::new(bus.clone(), Backoff::default());
    let (link, vehicle) =
        VehicleLink::new(VehicleConfig::new(MavAddress::UdpOut(sim_addr)), Vec::new());
    let link = Arc::new(link);
    sup.spawn("vehicle", Stage::Link, Restart::Backoff, true, move |ctx| {
        let link = link.clone();
        async move { link.run(ctx).await }
    });
    let settings = OffboardSettings {
        params: OffboardParams::default(),
        geofence: Geofence {
            min_ned_m: [-2.5, -1.5, -3.5],
            max_ned_m: [2.5, 1.5, 0.3],
        },
        limits: PreflightLimits {
            skip: ["mocap", "estimator", "batteries", "params"]
                .map(String::from)
                .to_vec(),
            ..PreflightLimits::default()
        },
        expected_params: Vec::new(),
        modules_expected: 0,
        param_wait: Duration::from_secs(1),
    };
    let traj = Trajectory::new(Table2::default()).unwrap();
    let (actor, offboard) = OffboardActor::new(settings, traj, vehicle);
    let mut slot = Some(actor);
    let mut states = bus.subscribe::<VehicleState>();
    let mut events = bus.subscribe::<OffboardEvent>();
    let mut setpoints = bus.subscribe::<OffboardSetpoint>();
    let mut positions = bus.subscribe::<LocalPosition>();
    let mut attitudes = bus.subscribe::<Attitude>();
    sup.spawn(
        "offboard",
        Stage::Control,
        Restart::Never,
        false,
        move |ctx| {
            let actor = slot.take();
            async move {
                match actor {
                    Some(a) => a.run(ctx).await,
                    None => Ok(()),
                }
            }
        },
    );
    tokio::time::timeout(Duration::from_secs(10), states.recv())
        .await
        .expect("a heartbeat from the simulated vehicle")
        .unwrap();
    let report = offboard.start().await.unwrap();
    assert!(report.passed, "{name}: pre-flight check {report:?}");
    for skipped in ["mocap", "estimator", "batteries", "params"] {
        let item = report.items.iter().find(|i| i.name == skipped).unwrap();
        assert_eq!(item.status, PreflightStatus::Skipped, "{name}: {item:?}");
    }

    let mut flight = Flight {
        name: name.into(),
        ..Flight::default()
    };
    let mut phases = Vec::new();
    let t = |ns: u64| ns as f64 * 1e-9;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
    loop {
        tokio::select! {
            _ = tokio::time::sleep_until(deadline) => panic!("{name}: Table 2 not finished in 120 s ({phases:?})"),
            Ok(e) = events.recv() => {
                phases.push(e.msg.phase.clone());
                assert_ne!(e.msg.phase, "aborted", "{name}: {}", e.msg.detail);
                if e.msg.phase == "done" {
                    break;
                }
            }
            Ok(s) = setpoints.recv() => flight.setpoints.push(SetpointSample {
                t_s: t(s.stamp_ns),
                phase: s.msg.phase,
                position_ned_m: s.msg.position_ned_m,
                yaw_rad: s.msg.yaw_rad,
            }),
            Ok(p) = positions.recv() => flight.positions.push((
                t(p.stamp_ns),
                [f64::from(p.msg.x_m), f64::from(p.msg.y_m), f64::from(p.msg.z_m)],
            )),
            Ok(a) = attitudes.recv() => flight.yaws.push((t(a.stamp_ns), f64::from(a.msg.yaw_rad))),
        }
    }
    drop(offboard);
    let _ = sup.shutdown(Duration::from_secs(5)).await;
    let _ = stop_tx.send(());
    let _ = sim.await;
    (flight, phases)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn all_four_platforms_fly_table_2_within_the_papers_rmse() {
    let platforms = [
        (Platform::A, "A"),
        (Platform::B, "B"),
        (Platform::C, "C"),
        (Platform::D, "D"),
    ];
    let flights = futures_join(platforms.map(|(p, n)| tokio::spawn(fly(p, n)))).await;
    let mut table = String::from("platform | X cm | Y cm | Z cm | yaw deg\n");
    let mut failures = Vec::new();
    for (flight, phases) in &flights {
        assert_eq!(
            phases,
            &[
                "warmup",
                "engage",
                "offboard",
                "takeoff",
                "hold_before",
                "lissajous",
                "hold_after",
                "land",
                "done"
            ],
            "{}: every phase announced in order",
            flight.name
        );
        let r = flight.rmse().unwrap();
        table.push_str(&format!(
            "{} | {:.2} | {:.2} | {:.2} | {:.2}\n",
            r.name,
            r.rmse_x_m * 100.0,
            r.rmse_y_m * 100.0,
            r.rmse_z_m * 100.0,
            r.rmse_yaw_rad.to_degrees()
        ));
        assert!(
            r.position_samples > 500,
            "{}: {} samples",
            r.name,
            r.position_samples
        );
        let paper = parcelgcs_actors::analyze::PAPER_RMSE_CM;
        let ours = [r.rmse_x_m, r.rmse_y_m, r.rmse_z_m].map(|m| m * 100.0);
        for (axis, (o, p)) in ["X", "Y", "Z"].iter().zip(ours.iter().zip(paper)) {
            if *o >= p {
                failures.push(format!("{} {axis}: {o:.2} cm >= paper {p} cm", r.name));
            }
        }
    }
    eprintln!("{table}");
    assert!(
        failures.is_empty(),
        "RMSE above the paper's: {failures:?}\n{table}"
    );
}

/// Waits for every spawned flight (a panic in one fails the test with its message).
async fn futures_join<T: Send + 'static>(handles: [tokio::task::JoinHandle<T>; 4]) -> Vec<T> {
    let mut out = Vec::new();
    for h in handles {
        match h.await {
            Ok(v) => out.push(v),
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        }
    }
    out
}
