//! The paper's indoor experiment end to end, for all four platforms of Table 1: each flies Table 2
//! in the simulated arena (`sim::sitl::arena`: the SITL vehicle on external vision, the Motive
//! emulator streaming its ground truth over NatNet with 50 ms latency and the simulator's mocap
//! noise, the vehicle's sensor noise on) through the daemon's side in process — bus, supervisor,
//! vehicle link, mocap actor, configurator upload, offboard actor — all over UDP on 127.0.0.1 with
//! ports the OS picks. The flight is `actors::experiment::fly`, the same call `parcelgcs demo`
//! makes: the database's gains and the plan's geometry uploaded and verified, the wait for the
//! vehicle's TIMESYNC window, the pre-flight check, warm-up, OFFBOARD, arm, Table 2.
//!
//! The RMSE of PX4's local position against the streamed setpoints (the paper's method,
//! `actors::analyze`) must stay under the paper's real-flight averages for X, Y and Z
//! (4.3 / 4.5 / 1.6 cm); yaw is reported.
//!
//! Time: each flight runs on its own single-threaded runtime with tokio's clock paused, which
//! drives every part (SITL pacer, emulator, daemon clock) together and advances only when all of
//! them wait — lockstep, so the 50 s TIMESYNC window and the 65 s of Table 2 cost CPU time, not
//! wall time, and the result does not depend on the machine's load. The four flights run in
//! parallel threads.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use parcelgcs_actors::analyze::{FlightResult, PAPER_RMSE_CM};
use parcelgcs_actors::bus::PreflightStatus;
use parcelgcs_actors::experiment::{self, ExperimentSettings, Outcome, Progress};
use parcelgcs_actors::offboard::OffboardSettings;
use parcelgcs_actors::supervisor::{Backoff, Supervisor};
use parcelgcs_actors::{Bus, BusCapacity, Clock};
use parcelgcs_airframe::{Catalog, PlanSettings, Platform, plan};
use parcelgcs_config::{MavAddress, MocapConfig, MocapMode, OffboardConfig, VehicleConfig};
use parcelgcs_sim::sitl::arena::{self, ArenaConfig};

/// One platform's flight and what the test checks about it.
struct Flown {
    name: &'static str,
    outcome: Outcome,
    rmse: FlightResult,
    /// The vehicle's own TIMESYNC state when the pre-flight ran (what the ground station inferred).
    vehicle_converged_at_preflight: Option<bool>,
    /// `(P, I, D)` of roll and pitch, and the interpolation's confidence.
    gains: ([f64; 3], [f64; 3], f64),
    wall: Duration,
}

/// One Table 2 flight of `platform`, in lockstep (paused tokio time).
fn fly(platform: Platform, name: &'static str) -> Flown {
    let wall = Instant::now();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap();
    rt.block_on(async move {
        let catalog = Catalog::default_catalog().unwrap();
        let plan = plan(&platform.parcel(), &catalog, &PlanSettings::default()).unwrap();
        let gains = experiment::database_gains(&plan).unwrap();
        let drone = plan.drone();
        let (arena_tx, arena_rx) = tokio::sync::oneshot::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let sim = tokio::spawn(async move {
            arena::serve(
                &drone,
                ArenaConfig::paper(),
                move |a| {
                    let _ = arena_tx.send(a);
                },
                async {
                    let _ = stop_rx.await;
                },
            )
            .await
        });
        let arena = arena_rx.await.unwrap();

        let bus = Bus::new(Clock::new(), BusCapacity::default());
        let mut sup = Supervisor::new(bus.clone(), Backoff::default());
        // The `[offboard]` defaults (Table 2); no CAN battery emulator runs in the arena, so the
        // battery item is skipped by name (and checked to be reported as skipped).
        let (offboard, table2) = OffboardSettings::from_config(&OffboardConfig {
            preflight_skip: vec!["batteries".into()],
            ..OffboardConfig::default()
        });
        let mocap = MocapConfig {
            rigid_body: "parcel".into(),
            server: "127.0.0.1".into(),
            command_port: arena.motive.port(),
            mode: MocapMode::Unicast,
            ..MocapConfig::default()
        };
        let mut settings = ExperimentSettings::new(
            VehicleConfig::new(MavAddress::UdpOut(arena.vehicle)),
            mocap,
            offboard,
            table2,
        );
        settings.upload = gains.params.clone();
        let seen = Arc::new(Mutex::new(None));
        let (state, seen2) = (arena.state.clone(), seen.clone());
        let outcome = experiment::fly(&bus, &mut sup, settings, move |p| {
            if let Progress::Preflight(_) = p {
                *seen2.lock().unwrap() = state.borrow().map(|s| s.timesync_converged);
            }
        })
        .await
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        let _ = sup.shutdown(Duration::from_secs(5)).await;
        let _ = stop_tx.send(());
        sim.await.unwrap().unwrap();
        let mut flight = outcome.flight.clone();
        flight.name = name.into();
        let rmse = flight.rmse().unwrap();
        let g = &gains.gains;
        let vehicle_converged_at_preflight = *seen.lock().unwrap();
        Flown {
            name,
            outcome,
            rmse,
            vehicle_converged_at_preflight,
            gains: (
                [g.roll.p, g.roll.i, g.roll.d],
                [g.pitch.p, g.pitch.i, g.pitch.d],
                g.confidence.unwrap_or(f64::NAN),
            ),
            wall: wall.elapsed(),
        }
    })
}

#[test]
fn all_four_platforms_fly_table_2_through_motive_and_the_mocap_actor_within_the_papers_rmse() {
    let platforms = [
        (Platform::A, "A"),
        (Platform::B, "B"),
        (Platform::C, "C"),
        (Platform::D, "D"),
    ];
    let threads = platforms.map(|(p, n)| std::thread::spawn(move || fly(p, n)));
    let flights: Vec<Flown> = threads
        .into_iter()
        .map(|t| t.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
        .collect();

    let mut table = String::from(
        "platform | X cm | Y cm | Z cm | yaw deg | roll P/I/D | pitch P/I/D | confidence | wall s\n",
    );
    let mut failures = Vec::new();
    for f in &flights {
        let name = f.name;
        assert_eq!(
            f.outcome.phases,
            [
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
            "{name}: every phase announced in order"
        );
        // The database's gains and the plan's geometry are on the vehicle, verified.
        let upload = f.outcome.upload.as_ref().unwrap();
        assert!(upload.all_ok(), "{name}: {upload:?}");
        assert!(
            upload.params.iter().any(|p| p.name == "MC_ROLLRATE_P"),
            "{name}: the gains are uploaded"
        );
        // Every pre-flight item judged on its real source; only the batteries skipped.
        for item in &f.outcome.preflight.items {
            let want = if item.name == "batteries" {
                PreflightStatus::Skipped
            } else {
                PreflightStatus::Pass
            };
            assert_eq!(item.status, want, "{name}: {item:?}");
        }
        // The ground station waited for PX4's window of TIMESYNC samples, and by then the
        // vehicle's filter had indeed converged (so ODOMETRY was mapped, not arrival-stamped).
        assert_eq!(f.outcome.timesync_answered, 500, "{name}");
        assert_eq!(f.vehicle_converged_at_preflight, Some(true), "{name}");
        let r = &f.rmse;
        assert!(
            r.position_samples > 500,
            "{name}: {} samples",
            r.position_samples
        );
        let ours = [r.rmse_x_m, r.rmse_y_m, r.rmse_z_m].map(|m| m * 100.0);
        table.push_str(&format!(
            "{name} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3}/{:.3}/{:.4} | {:.3}/{:.3}/{:.4} | {:.2} | {:.1}\n",
            ours[0],
            ours[1],
            ours[2],
            r.rmse_yaw_rad.to_degrees(),
            f.gains.0[0],
            f.gains.0[1],
            f.gains.0[2],
            f.gains.1[0],
            f.gains.1[1],
            f.gains.1[2],
            f.gains.2,
            f.wall.as_secs_f64(),
        ));
        for (axis, (o, p)) in ["X", "Y", "Z"].iter().zip(ours.iter().zip(PAPER_RMSE_CM)) {
            if *o >= p {
                failures.push(format!("{name} {axis}: {o:.2} cm >= paper {p} cm"));
            }
        }
    }
    eprintln!("{table}");
    assert!(
        failures.is_empty(),
        "RMSE above the paper's: {failures:?}\n{table}"
    );
}
