//! Physics acceptance checks against first principles: free fall, hover throttle, energy and
//! angular momentum with no input, torque-free precession, the one-axis rig, determinism and
//! ground contact.

#![allow(clippy::expect_used)]

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use parcelgcs_airframe::AssembledDrone;
use parcelgcs_sim::dynamics::{Airframe, BodyState, Environment, MAX_ROTORS, Physics, RigAxis};
use parcelgcs_sim::fixtures::{box8, quad_x};
use parcelgcs_sim::math::ONE_G;
use parcelgcs_sim::wind::WindConfig;

const DT: f64 = 0.001;

fn airframe(d: &AssembledDrone) -> Airframe {
    Airframe::from_drone(d).expect("fixture is valid")
}

/// The quad with its inertia replaced, for rotational tests.
fn body_with_inertia(j: Matrix3<f64>) -> Airframe {
    let mut d = quad_x();
    d.inertia_kg_m2 = j;
    airframe(&d)
}

#[test]
fn a_drone_with_motors_off_falls_with_g_in_vacuum() {
    let af = airframe(&box8());
    let start = BodyState::at_rest(Vector3::new(0.0, 0.0, -100.0));
    let mut p = Physics::new(af, Environment::vacuum(), start, 1);
    for _ in 0..2000 {
        p.step(DT, &[]);
    }
    let t = 2.0;
    let z = p.state().position_ned_m.z;
    let vz = p.state().velocity_ned_m_s.z;
    assert!((z - (-100.0 + 0.5 * ONE_G * t * t)).abs() < 1e-9, "z = {z}");
    assert!((vz - ONE_G * t).abs() < 1e-9, "vz = {vz}");
}

#[test]
fn the_hover_command_from_weight_over_thrust_holds_the_drone_still() {
    for d in [quad_x(), box8()] {
        let af = airframe(&d);
        let u = af.hover_command(ONE_G);
        let expected = (d.mass_kg * ONE_G / d.max_total_thrust_n()).sqrt();
        assert!((u - expected).abs() < 1e-12);
        let mut start = BodyState::at_rest(Vector3::new(0.0, 0.0, -10.0));
        // Rotors already spun up to the hover speed so the lag does not disturb the check.
        start.rotor_speed = [u; MAX_ROTORS];
        let mut p = Physics::new(af, Environment::vacuum(), start, 1);
        let cmd = vec![u; d.rotors.len()];
        for _ in 0..3000 {
            p.step(DT, &cmd);
        }
        let s = p.state();
        assert!(
            (s.position_ned_m.z + 10.0).abs() < 1e-6,
            "drifted to z = {}",
            s.position_ned_m.z
        );
        assert!(
            s.rate_frd_rad_s.norm() < 1e-9,
            "a balanced drone must not rotate"
        );
    }
}

#[test]
fn mechanical_energy_is_conserved_with_no_input() {
    let j = Matrix3::from_diagonal(&Vector3::new(0.03, 0.05, 0.07));
    let mut start = BodyState::at_rest(Vector3::new(0.0, 0.0, -50.0));
    start.velocity_ned_m_s = Vector3::new(3.0, -2.0, -5.0);
    start.rate_frd_rad_s = Vector3::new(2.0, 0.3, -1.0);
    let mut p = Physics::new(body_with_inertia(j), Environment::vacuum(), start, 1);
    let e0 = p.mechanical_energy_j();
    for _ in 0..10_000 {
        p.step(DT, &[]);
    }
    let e1 = p.mechanical_energy_j();
    assert!(
        ((e1 - e0) / e0).abs() < 1e-9,
        "energy drifted from {e0} to {e1}"
    );
}

#[test]
fn an_axisymmetric_body_precesses_at_the_euler_rate() {
    // I1 = I2 = a, I3 = c: the body-frame rate vector's xy part turns at λ = (c − a)/a · ω3.
    let (a, c) = (0.04, 0.07);
    let j = Matrix3::from_diagonal(&Vector3::new(a, a, c));
    let (w0, w3) = (0.5, 4.0);
    let mut start = BodyState::at_rest(Vector3::zeros());
    start.rate_frd_rad_s = Vector3::new(w0, 0.0, w3);
    let mut p = Physics::new(body_with_inertia(j), Environment::vacuum(), start, 1);
    let lambda = (c - a) / a * w3;
    let l0 = p.angular_momentum_ned();
    for k in 1..=3000 {
        p.step(DT, &[]);
        if k % 500 == 0 {
            let t = k as f64 * DT;
            let w = p.state().rate_frd_rad_s;
            let expected = Vector3::new(w0 * (lambda * t).cos(), w0 * (lambda * t).sin(), w3);
            assert!(
                (w - expected).norm() < 1e-8,
                "t = {t}: ω = {w:?}, expected {expected:?}"
            );
        }
    }
    assert!((p.angular_momentum_ned() - l0).norm() < 1e-9 * l0.norm());
}

#[test]
fn an_asymmetric_body_keeps_its_angular_momentum_while_its_rate_vector_wanders() {
    let j = Matrix3::from_diagonal(&Vector3::new(0.02, 0.05, 0.06));
    let mut start = BodyState::at_rest(Vector3::zeros());
    // Mostly about the intermediate axis: unstable (the tennis-racket effect), so ω wanders a lot.
    start.rate_frd_rad_s = Vector3::new(0.01, 5.0, 0.0);
    let mut p = Physics::new(body_with_inertia(j), Environment::vacuum(), start, 1);
    let l0 = p.angular_momentum_ned();
    let t0 = 0.5 * start.rate_frd_rad_s.dot(&(j * start.rate_frd_rad_s));
    let mut min_wy = f64::INFINITY;
    for _ in 0..8000 {
        p.step(DT, &[]);
        min_wy = min_wy.min(p.state().rate_frd_rad_s.y);
    }
    let w = p.state().rate_frd_rad_s;
    assert!(
        (p.angular_momentum_ned() - l0).norm() < 1e-8 * l0.norm(),
        "angular momentum changed"
    );
    assert!(
        (0.5 * w.dot(&(j * w)) - t0).abs() < 1e-8 * t0,
        "rotational energy changed"
    );
    assert!(
        min_wy < 0.0,
        "rotation about the intermediate axis must flip, min ω_y = {min_wy}"
    );
}

#[test]
fn the_rig_leaves_exactly_one_rotational_degree_of_freedom() {
    for axis in [RigAxis::Roll, RigAxis::Pitch] {
        let d = box8();
        let n = d.rotors.len();
        let af = airframe(&d);
        let start = BodyState::at_rest(Vector3::new(0.0, 0.0, -1.0));
        let env = Environment {
            wind: WindConfig::paper_outdoor_day(),
            ..Environment::default()
        };
        let mut p = Physics::new(af, env, start, 9);
        p.set_rig(Some(axis));
        let p0 = p.state().position_ned_m;
        let mut moved: f64 = 0.0;
        for k in 0..3000 {
            // Uneven commands that would push, yaw and tumble a free body.
            let cmd: Vec<f64> = (0..n)
                .map(|i| 0.3 + 0.4 * ((k / 500 + 3 * i) % 7) as f64 / 7.0)
                .collect();
            p.step(DT, &cmd);
            let s = p.state();
            assert_eq!(s.position_ned_m, p0, "translation must stay locked");
            assert_eq!(s.velocity_ned_m_s, Vector3::zeros());
            for i in 0..3 {
                if i != axis.index() {
                    assert_eq!(s.rate_frd_rad_s[i], 0.0, "axis {i} must stay locked");
                }
            }
            // The attitude is a rotation about the free body axis only.
            let (ax, angle) = s
                .attitude
                .axis_angle()
                .map(|(a, t)| (a.into_inner(), t))
                .unwrap_or((Vector3::zeros(), 0.0));
            if angle > 1e-9 {
                assert!(
                    (ax[axis.index()].abs() - 1.0).abs() < 1e-9,
                    "rotation axis {ax:?}"
                );
            }
            moved = moved.max(angle);
        }
        assert!(moved > 0.05, "the free axis must respond to uneven thrust");
    }
}

#[test]
fn identical_inputs_give_bit_identical_runs() {
    let run = || {
        let d = box8();
        let env = Environment {
            wind: WindConfig::paper_outdoor_day(),
            ..Environment::default()
        };
        let mut p = Physics::on_ground(airframe(&d), env, 42);
        let mut trace = Vec::new();
        for k in 0..4000 {
            let u = 0.6 + 0.1 * ((k % 13) as f64 / 13.0);
            p.step(DT, &[u, 0.7, u, 0.72, u, 0.7, u, 0.71]);
            if k % 100 == 0 {
                let s = p.state();
                trace.extend(s.position_ned_m.iter().map(|x| x.to_bits()));
                trace.extend(s.attitude.coords.iter().map(|x| x.to_bits()));
            }
        }
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn a_drone_on_the_ground_rests_and_does_not_sink() {
    let af = airframe(&box8());
    let mut p = Physics::on_ground(af, Environment::default(), 1);
    let z0 = p.state().position_ned_m.z;
    for _ in 0..3000 {
        p.step(DT, &[]);
    }
    let s = p.state();
    let sink = s.position_ned_m.z - z0;
    assert!(sink > 0.0 && sink < 0.003, "static deflection {sink} m");
    assert!(s.velocity_ned_m_s.norm() < 1e-3);
    assert!(
        s.attitude.angle_to(&UnitQuaternion::identity()) < 1e-6,
        "must stay level"
    );
}

#[test]
fn drag_slows_a_coasting_drone_and_wind_pushes_a_still_one() {
    let af = airframe(&box8());
    let mut env = Environment {
        ground: None,
        gravity_m_s2: 0.0,
        ..Environment::default()
    };
    let mut start = BodyState::at_rest(Vector3::zeros());
    start.velocity_ned_m_s = Vector3::new(5.0, 0.0, 0.0);
    let mut p = Physics::new(af.clone(), env.clone(), start, 1);
    for _ in 0..2000 {
        p.step(DT, &[]);
    }
    let vx = p.state().velocity_ned_m_s.x;
    assert!(vx < 5.0 && vx > 0.0, "vx = {vx}");
    env.wind = WindConfig {
        mean_ned_m_s: Vector3::new(0.0, 3.0, 0.0),
        ..WindConfig::calm()
    };
    let mut p = Physics::new(af, env, BodyState::at_rest(Vector3::zeros()), 1);
    for _ in 0..2000 {
        p.step(DT, &[]);
    }
    assert!(
        p.state().velocity_ned_m_s.y > 0.1,
        "wind must carry the drone along"
    );
}

#[test]
fn malformed_airframes_are_refused() {
    let mut d = quad_x();
    d.rotors.clear();
    assert!(Airframe::from_drone(&d).is_err());
    let mut d = quad_x();
    d.inertia_kg_m2[(0, 0)] = -1.0;
    assert!(Airframe::from_drone(&d).is_err());
    let mut d = quad_x();
    d.rotors[1].max_thrust_n = f64::NAN;
    assert!(Airframe::from_drone(&d).is_err());
    let mut d = quad_x();
    d.mass_kg = 0.0;
    assert!(Airframe::from_drone(&d).is_err());
}
