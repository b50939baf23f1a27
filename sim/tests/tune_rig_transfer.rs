//! The ultimate gain the tuner's rig finds means the same in the simulated flight controller:
//! with the whole vehicle (estimator, PX4-like rate controller reading `MC_ROLLRATE_P`/`K`,
//! allocation) on the lockstep simulator's rig, a P-only rate loop at 0.85·Ku rings down and at
//! 1.15·Ku rings up (the rig brackets the vehicle's limit within ±15 %). This is the check that
//! the tuner's units are `MC_*RATE_P`'s.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use nalgebra::Vector3;
use parcelgcs_airframe::AssembledDrone;
use parcelgcs_sim::fixtures::{box8, quad_x};
use parcelgcs_sim::lockstep::ImuNoise;
use parcelgcs_sim::params::ParamStore;
use parcelgcs_sim::tune::analysis::{AnalysisConfig, Verdict, analyse};
use parcelgcs_sim::tune::rig::Rig;
use parcelgcs_sim::tune::zn::{SearchConfig, find_ultimate_gain};
use parcelgcs_sim::{FlightMode, OffboardSetpoint, RigAxis, Sim, SimConfig};

/// P-only rate loop at `kp` in the full vehicle on the rig; the free response after a pulse.
fn vehicle_response(drone: &AssembledDrone, axis: RigAxis, kp: f64) -> (Vec<f64>, f64) {
    let mut params = ParamStore::new();
    params.apply_geometry(drone).unwrap();
    let k = axis.index();
    let prefix = ["MC_ROLLRATE", "MC_PITCHRATE"][k];
    params.set_f(&format!("{prefix}_P"), kp).unwrap();
    params.set_f(&format!("{prefix}_I"), 0.0).unwrap();
    params.set_f(&format!("{prefix}_D"), 0.0).unwrap();
    params.set_f(&format!("{prefix}_K"), 1.0).unwrap();
    let config = SimConfig {
        imu_noise: ImuNoise {
            gyro_noise_rad_s: 0.0,
            gyro_bias_rad_s: 0.0,
            accel_noise_m_s2: 0.0,
        },
        ..SimConfig::default()
    };
    let mut sim = Sim::with_params(drone, config, params).unwrap();
    assert!(sim.run_until(2.0, |s| s.estimate().position_valid));
    let mut s0 = *sim.physics().state();
    s0.position_ned_m.z -= 1.0;
    sim.physics_mut().set_state(s0);
    sim.set_rig(Some(axis));
    let hover = sim
        .physics()
        .airframe()
        .hover_command(parcelgcs_sim::math::ONE_G);
    let rates = |w: f64| {
        let mut v = Vector3::zeros();
        v[k] = w;
        OffboardSetpoint::Rates {
            rates_frd_rad_s: v,
            thrust: hover,
        }
    };
    for _ in 0..5 {
        sim.set_offboard_setpoint(rates(0.0));
        sim.step(0.1);
    }
    sim.set_mode(FlightMode::Offboard).unwrap();
    sim.arm().unwrap();
    sim.step(0.5);
    sim.set_offboard_setpoint(rates(0.02));
    sim.step(0.02);
    sim.set_offboard_setpoint(rates(0.0));
    let mut samples = Vec::new();
    // 1.5 s at the IMU rate; setpoints re-sent at 50 Hz as a ground station streams them.
    for i in 0..750 {
        if i % 10 == 0 {
            sim.set_offboard_setpoint(rates(0.0));
        }
        sim.step(0.002);
        samples.push(sim.truth().rate_frd_rad_s[k]);
    }
    (samples, 0.002)
}

#[test]
fn the_rigs_ultimate_gain_is_the_vehicles_stability_limit_in_mc_rate_p_units() {
    for (name, drone, axis) in [
        ("quad-X roll", quad_x(), RigAxis::Roll),
        ("box8 pitch", box8(), RigAxis::Pitch),
    ] {
        let mut rig = Rig::new(&drone, axis).unwrap();
        let ku = find_ultimate_gain(&mut rig, &SearchConfig::default())
            .unwrap()
            .ku;
        let cfg = AnalysisConfig::default();
        let (low, dt) = vehicle_response(&drone, axis, 0.85 * ku);
        let below = analyse(&low, dt, false, &cfg);
        let (high, dt) = vehicle_response(&drone, axis, 1.15 * ku);
        // A growing oscillation ends in the motors' limits; the peak says which it is.
        let above = analyse(&high, dt, false, &cfg);
        println!("{name}: ku {ku:.4}; 0.85 ku {below:?}; 1.15 ku {above:?}");
        assert!(
            matches!(below.verdict, Verdict::Decaying | Verdict::Quiet),
            "{name}: 0.85 Ku must ring down in the vehicle: {below:?}"
        );
        assert!(
            above.verdict == Verdict::Growing || above.peak > 20.0 * below.peak.max(1e-6),
            "{name}: 1.15 Ku must ring up in the vehicle: {above:?}"
        );
    }
}
