//! Closed-loop acceptance: each airframe takes off, holds position and lands in lockstep with
//! PX4's default gains; the cascade is deterministic; offboard needs proof of life; the rig
//! isolates one axis for tuning.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::{UnitQuaternion, Vector3};
use parcelgcs_airframe::AssembledDrone;
use parcelgcs_sim::Stamping;
use parcelgcs_sim::control::position::TrajectorySetpoint;
use parcelgcs_sim::dynamics::Environment;
use parcelgcs_sim::fixtures::{box8, quad_x};
use parcelgcs_sim::lockstep::MocapConfig;
use parcelgcs_sim::vehicle::CommandError;
use parcelgcs_sim::wind::WindConfig;
use parcelgcs_sim::{FlightMode, OffboardSetpoint, RigAxis, Sim, SimConfig};

/// What a take-off / hold / land sequence measured.
#[derive(Debug)]
struct FlightReport {
    climbed_m: f64,
    hold_error_max_m: f64,
    /// Reported by the test output (`--nocapture`).
    #[allow(dead_code)]
    tilt_max_deg: f64,
    landed_and_disarmed: bool,
}

fn fly_takeoff_hold_land(drone: &AssembledDrone, config: SimConfig) -> FlightReport {
    let mut sim = Sim::new(drone, config).expect("valid drone");
    let ground_z = sim.truth().position_ned_m.z;
    assert!(
        sim.run_until(2.0, |s| s.estimate().position_valid),
        "vision must validate the position"
    );
    sim.arm().expect("pre-arm checks pass with vision");
    sim.takeoff(Some(2.0)).expect("takeoff accepted");
    let mut tilt_max: f64 = 0.0;
    let reached = sim.run_until(15.0, |s| {
        s.status().mode == FlightMode::Hold && !s.status().landed
    });
    assert!(reached, "takeoff never finished: truth {:?}", sim.truth());
    // Let the climb settle, then measure the hold.
    sim.step(3.0);
    let start = sim.truth().position_ned_m;
    let target = Vector3::new(0.0, 0.0, ground_z - 2.0);
    let climbed = ground_z - start.z;
    let mut hold_err: f64 = 0.0;
    for _ in 0..5000 {
        sim.step_ticks(1);
        let t = sim.truth();
        hold_err = hold_err.max((t.position_ned_m - target).norm());
        tilt_max = tilt_max.max(t.attitude.angle_to(&UnitQuaternion::from_euler_angles(
            0.0,
            0.0,
            t.attitude.euler_angles().2,
        )));
    }
    sim.set_mode(FlightMode::Land).expect("land accepted");
    let landed = sim.run_until(20.0, |s| !s.status().armed);
    FlightReport {
        climbed_m: climbed,
        hold_error_max_m: hold_err,
        tilt_max_deg: tilt_max.to_degrees(),
        landed_and_disarmed: landed && (sim.truth().position_ned_m.z - ground_z).abs() < 0.02,
    }
}

#[test]
fn a_quad_takes_off_holds_and_lands_with_px4_default_gains() {
    let r = fly_takeoff_hold_land(&quad_x(), SimConfig::default());
    println!("quad-X: {r:?}");
    assert!((r.climbed_m - 2.0).abs() < 0.3, "{r:?}");
    assert!(r.hold_error_max_m < 0.1, "{r:?}");
    assert!(r.landed_and_disarmed, "{r:?}");
}

#[test]
fn the_eight_module_box_takes_off_holds_and_lands_with_px4_default_gains() {
    let r = fly_takeoff_hold_land(&box8(), SimConfig::default());
    println!("box8: {r:?}");
    assert!((r.climbed_m - 2.0).abs() < 0.3, "{r:?}");
    assert!(r.hold_error_max_m < 0.1, "{r:?}");
    assert!(r.landed_and_disarmed, "{r:?}");
}

fn airborne_in_hold(drone: &AssembledDrone, config: SimConfig) -> Sim {
    let mut sim = Sim::new(drone, config).expect("valid drone");
    assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
    sim.arm().expect("armed");
    sim.takeoff(Some(2.0)).expect("takeoff");
    assert!(sim.run_until(15.0, |s| s.status().mode == FlightMode::Hold));
    sim.step(3.0);
    sim
}

#[test]
fn in_hover_the_collective_thrust_settles_at_the_first_principles_value() {
    // With PX4's linear thrust model (THR_MDL_FAC 0) and thrust = Tmax·u², hover needs
    // u = sqrt(m·g / ΣTmax) on every motor.
    let d = box8();
    let mut sim = airborne_in_hold(&d, SimConfig::default());
    sim.step(10.0);
    let expected = (d.mass_kg * parcelgcs_sim::math::ONE_G / d.max_total_thrust_n()).sqrt();
    let thrust = sim.status().collective_thrust;
    assert!(
        (thrust - expected).abs() < 0.01,
        "hover thrust {thrust}, first principles {expected}"
    );
}

#[test]
fn with_a_quadratic_thrust_model_hover_thrust_is_weight_over_max_thrust() {
    let d = quad_x();
    let mut params = parcelgcs_sim::params::ParamStore::new();
    params.apply_geometry(&d).unwrap();
    params.set_f("THR_MDL_FAC", 1.0).unwrap();
    let mut sim = Sim::with_params(&d, SimConfig::default(), params).unwrap();
    assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
    sim.arm().unwrap();
    sim.takeoff(Some(2.0)).unwrap();
    assert!(sim.run_until(15.0, |s| s.status().mode == FlightMode::Hold));
    sim.step(12.0);
    let expected = d.mass_kg * parcelgcs_sim::math::ONE_G / d.max_total_thrust_n();
    let thrust = sim.status().collective_thrust;
    assert!(
        (thrust - expected).abs() < 0.01,
        "hover thrust {thrust}, weight/thrust {expected}"
    );
}

#[test]
fn a_closed_loop_flight_is_bit_identical_when_repeated() {
    let run = || {
        let config = SimConfig {
            environment: Environment {
                wind: WindConfig::paper_outdoor_day(),
                ..Environment::default()
            },
            seed: 77,
            ..SimConfig::default()
        };
        let mut sim = airborne_in_hold(&box8(), config);
        sim.step(2.0);
        let t = sim.truth();
        let e = sim.estimate();
        let mut bits: Vec<u64> = t.position_ned_m.iter().map(|x| x.to_bits()).collect();
        bits.extend(t.attitude.coords.iter().map(|x| x.to_bits()));
        bits.extend(e.position_ned_m.iter().map(|x| x.to_bits()));
        bits.extend(sim.vehicle().motors().iter().map(|x| x.to_bits()));
        bits
    };
    assert_eq!(run(), run());
}

#[test]
fn offboard_is_refused_without_proof_of_life_and_accepted_with_it() {
    let mut sim = airborne_in_hold(&quad_x(), SimConfig::default());
    assert_eq!(
        sim.set_mode(FlightMode::Offboard),
        Err(CommandError::OffboardNotAvailable)
    );
    let here = sim.estimate().position_ned_m;
    let sp = OffboardSetpoint::Trajectory(TrajectorySetpoint::position(here, 0.0));
    // Stream at 10 Hz for half a second: more than 2 Hz, so the switch is allowed.
    for _ in 0..5 {
        sim.set_offboard_setpoint(sp);
        sim.step(0.1);
    }
    sim.set_mode(FlightMode::Offboard)
        .expect("streaming setpoints is proof of life");
    assert_eq!(sim.status().mode, FlightMode::Offboard);
}

#[test]
fn an_offboard_box_is_flown_and_loss_of_setpoints_triggers_the_failsafe() {
    let mut sim = airborne_in_hold(&box8(), SimConfig::default());
    let z = sim.estimate().position_ned_m.z;
    let corners = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)];
    let mut switched = false;
    for (x, y) in corners {
        let target = Vector3::new(x, y, z);
        let sp = OffboardSetpoint::Trajectory(TrajectorySetpoint::position(target, 0.0));
        for _ in 0..60 {
            sim.set_offboard_setpoint(sp);
            sim.step(0.1);
            if !switched && sim.status().offboard_available {
                sim.set_mode(FlightMode::Offboard).unwrap();
                switched = true;
            }
        }
        let err = (sim.truth().position_ned_m - target).norm();
        assert!(err < 0.15, "corner ({x}, {y}) missed by {err} m");
    }
    // Stop streaming: after COM_OF_LOSS_T (1 s) COM_OBL_RC_ACT 0 holds position.
    sim.step(0.5);
    assert_eq!(sim.status().mode, FlightMode::Offboard);
    sim.step(1.0);
    assert_eq!(sim.status().mode, FlightMode::Hold);
    assert!(sim.status().armed);
    // With COM_OBL_RC_ACT 4 the failsafe lands instead.
    let mut sim = airborne_in_hold(&quad_x(), SimConfig::default());
    sim.params_mut()
        .set(
            "COM_OBL_RC_ACT",
            parcelgcs_sim::params::ParamValue::Int32(4),
        )
        .unwrap();
    let here = sim.estimate().position_ned_m;
    for _ in 0..5 {
        sim.set_offboard_setpoint(OffboardSetpoint::Trajectory(TrajectorySetpoint::position(
            here, 0.0,
        )));
        sim.step(0.1);
    }
    sim.set_mode(FlightMode::Offboard).unwrap();
    sim.step(1.5);
    assert_eq!(sim.status().mode, FlightMode::Land);
}

#[test]
fn arming_needs_a_valid_local_position() {
    let config = SimConfig {
        mocap: None,
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&quad_x(), config).unwrap();
    sim.step(1.0);
    assert_eq!(sim.arm(), Err(CommandError::NoLocalPosition));
}

#[test]
fn return_to_launch_flies_home_and_lands() {
    let mut sim = airborne_in_hold(&quad_x(), SimConfig::default());
    let z = sim.estimate().position_ned_m.z;
    let away = OffboardSetpoint::Trajectory(TrajectorySetpoint::position(
        Vector3::new(3.0, -2.0, z),
        0.0,
    ));
    for _ in 0..5 {
        sim.set_offboard_setpoint(away);
        sim.step(0.1);
    }
    sim.set_mode(FlightMode::Offboard).unwrap();
    for _ in 0..60 {
        sim.set_offboard_setpoint(away);
        sim.step(0.1);
    }
    sim.set_mode(FlightMode::ReturnToLaunch).unwrap();
    assert!(
        sim.run_until(40.0, |s| !s.status().armed),
        "RTL must end landed and disarmed"
    );
    let p = sim.truth().position_ned_m;
    assert!(p.xy().norm() < 0.3, "landed {p:?} away from home");
}

#[test]
fn hold_survives_the_papers_outdoor_gusts() {
    let config = SimConfig {
        environment: Environment {
            wind: WindConfig::paper_outdoor_day(),
            ..Environment::default()
        },
        ..SimConfig::default()
    };
    let mut sim = airborne_in_hold(&box8(), config);
    let target = sim.estimate().position_ned_m;
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        sim.step(0.05);
        worst = worst.max((sim.truth().position_ned_m - target).norm());
    }
    assert!(
        worst < 1.0,
        "gusts pushed the drone {worst} m off its hold point"
    );
}

#[test]
fn vision_stamped_on_arrival_without_ekf2_ev_delay_degrades_the_hold() {
    // The paper's ~50 ms mocap delay, stamped on arrival (no TIMESYNC): EKF2_EV_DELAY = 50 ms
    // compensates it; 0 does not.
    let run = |delay_ms: f64| {
        let config = SimConfig {
            mocap: Some(MocapConfig {
                stamping: Stamping::ArrivalTime,
                ..MocapConfig::default()
            }),
            ..SimConfig::default()
        };
        let d = box8();
        let mut params = parcelgcs_sim::params::ParamStore::new();
        params.apply_geometry(&d).unwrap();
        params.set_f("EKF2_EV_DELAY", delay_ms).unwrap();
        params
            .set("EKF2_GPS_CTRL", parcelgcs_sim::params::ParamValue::Int32(0))
            .unwrap();
        let mut sim = Sim::with_params(&d, config, params).unwrap();
        assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
        sim.arm().unwrap();
        sim.takeoff(Some(2.0)).unwrap();
        assert!(sim.run_until(15.0, |s| s.status().mode == FlightMode::Hold));
        let mut err_sum = 0.0;
        for _ in 0..400 {
            sim.step(0.01);
            err_sum += (sim.estimate().position_ned_m - sim.truth().position_ned_m).norm();
        }
        err_sum / 400.0
    };
    let compensated = run(50.0);
    let uncompensated = run(0.0);
    assert!(
        uncompensated > 2.0 * compensated,
        "estimate error {uncompensated} m without EKF2_EV_DELAY vs {compensated} m with it"
    );
}

#[test]
fn on_the_rig_a_rate_step_moves_only_the_free_axis() {
    for axis in [RigAxis::Roll, RigAxis::Pitch] {
        let d = box8();
        let mut sim = Sim::new(&d, SimConfig::default()).unwrap();
        assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
        // Lift onto the rig (in the air, so the ground does not interfere).
        let mut s0 = *sim.physics().state();
        s0.position_ned_m.z -= 1.0;
        sim.physics_mut().set_state(s0);
        sim.set_rig(Some(axis));
        let hover = sim
            .physics()
            .airframe()
            .hover_command(parcelgcs_sim::math::ONE_G);
        let mut rates = Vector3::zeros();
        rates[axis.index()] = 0.5;
        let sp = OffboardSetpoint::Rates {
            rates_frd_rad_s: Vector3::zeros(),
            thrust: hover,
        };
        for _ in 0..5 {
            sim.set_offboard_setpoint(sp);
            sim.step(0.1);
        }
        sim.set_mode(FlightMode::Offboard).unwrap();
        sim.arm().unwrap();
        let p0 = sim.physics().state().position_ned_m;
        for _ in 0..10 {
            sim.set_offboard_setpoint(OffboardSetpoint::Rates {
                rates_frd_rad_s: rates,
                thrust: hover,
            });
            sim.step(0.05);
        }
        let t = sim.truth();
        assert_eq!(
            sim.physics().state().position_ned_m,
            p0,
            "the rig locks the CoG in place"
        );
        let w = t.rate_frd_rad_s;
        assert!(
            (w[axis.index()] - 0.5).abs() < 0.15,
            "{axis:?} rate {w:?} should track 0.5 rad/s"
        );
        for i in 0..3 {
            if i != axis.index() {
                assert_eq!(w[i], 0.0);
            }
        }
    }
}

#[test]
fn a_mission_takes_off_visits_its_waypoints_and_lands() {
    use parcelgcs_sim::vehicle::MissionItem;
    let mut sim = Sim::new(&quad_x(), SimConfig::default()).unwrap();
    assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
    let z = sim.estimate().position_ned_m.z - 1.5;
    let wp = |x: f64, y: f64| MissionItem::Waypoint {
        position_ned_m: Vector3::new(x, y, z),
        acceptance_m: 0.2,
        hold_s: 0.5,
    };
    sim.vehicle_mut().set_mission(vec![
        MissionItem::Takeoff { altitude_m: 1.5 },
        wp(2.0, 0.0),
        wp(2.0, 2.0),
        MissionItem::Land,
    ]);
    sim.arm().unwrap();
    sim.set_mode(FlightMode::Mission).unwrap();
    let mut reached = Vec::new();
    let mut at_corner = false;
    let done = sim.run_until(60.0, |s| {
        let p = s.truth().position_ned_m;
        at_corner |= (p.xy() - nalgebra::Vector2::new(2.0, 2.0)).norm() < 0.3;
        !s.status().armed
    });
    reached.extend(sim.vehicle_mut().take_reached());
    assert!(done, "the mission must end landed and disarmed");
    assert!(at_corner, "the second waypoint must be visited");
    assert_eq!(reached, vec![0, 1, 2]);
}

#[test]
fn a_parameter_store_for_another_airframe_is_refused() {
    let mut params = parcelgcs_sim::params::ParamStore::new();
    params.apply_geometry(&quad_x()).unwrap();
    let err = Sim::with_params(&box8(), SimConfig::default(), params).unwrap_err();
    assert!(matches!(
        err,
        parcelgcs_sim::SimError::GeometryMismatch {
            param_count: 4,
            rotors: 8
        }
    ));
}

#[test]
fn the_lockstep_clock_runs_at_500_and_2000_hz_and_refuses_bad_rates() {
    for (physics_hz, imu_hz) in [(500, 250), (2000, 500)] {
        let config = SimConfig {
            physics_hz,
            imu_hz,
            ..SimConfig::default()
        };
        let mut sim = Sim::new(&quad_x(), config).unwrap();
        // Uneven steps accumulate: 0.0015 s × 1000 = 1.5 s exactly in whole ticks.
        for _ in 0..1000 {
            sim.step(0.0015);
        }
        assert_eq!(sim.time_us(), 1_500_000);
        sim.arm().unwrap();
        sim.takeoff(Some(1.0)).unwrap();
        assert!(
            sim.run_until(15.0, |s| s.status().mode == FlightMode::Hold),
            "{physics_hz} Hz physics must fly"
        );
    }
    let bad = |physics_hz, imu_hz| {
        Sim::new(
            &quad_x(),
            SimConfig {
                physics_hz,
                imu_hz,
                ..SimConfig::default()
            },
        )
        .is_err()
    };
    assert!(bad(400, 200), "below 500 Hz");
    assert!(bad(1000, 300), "IMU rate must divide the physics rate");
    assert!(
        bad(3000, 500),
        "1e6 / 3000 is not a whole number of microseconds"
    );
}
