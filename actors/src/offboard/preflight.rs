//! The pre-flight check before arming, sans-IO: each item judged from what the bus last said.
//!
//! Items (issue 7, the paper's manual and hover steps made explicit): the vehicle link and its
//! heartbeat, the mocap rigid body tracked at rate, PX4's estimate converged on vision (its local
//! position agrees with the mocap pose), the vehicle's parameters equal to the plan's, every
//! module's battery present and charged, and the trajectory inside the geofence. Each is
//! pass or fail with a sentence; an item whose source is not running (no mocap actor, no battery
//! actor, no parameters to compare) is `unavailable`, which fails — never assumed good. The
//! operator may skip items by name in the config; a skipped item is reported as such.

use std::collections::BTreeMap;

use crate::bus::{BatteryModule, LocalPosition, MocapPose, MocapStatus};
use parcelgcs_airframe::trajectory::{Geofence, Trajectory};

pub use crate::bus::{PreflightItem, PreflightStatus as Status};

/// Item names, as the config's `preflight_skip` spells them.
pub const ITEMS: &[&str] = &[
    "link",
    "mocap",
    "estimator",
    "params",
    "batteries",
    "geofence",
];

/// Thresholds of the check.
#[derive(Debug, Clone, PartialEq)]
pub struct PreflightLimits {
    /// A heartbeat older than this fails the link (PX4 sends 1 Hz; 3 missed is QGC's "lost").
    pub heartbeat_timeout_ms: u64,
    /// Least mocap pose rate. 30 Hz is PX4's guidance for external vision (EKF2 user guide).
    pub mocap_min_rate_hz: f64,
    /// Largest distance between PX4's local position and the mocap pose.
    pub estimator_tolerance_m: f64,
    /// Least state of charge of each module's battery.
    pub battery_min_pct: u8,
    /// Relative tolerance on each parameter (float parameters round-trip through f32).
    pub param_tolerance: f32,
    pub skip: Vec<String>,
}

impl Default for PreflightLimits {
    fn default() -> Self {
        Self {
            heartbeat_timeout_ms: 3_000,
            mocap_min_rate_hz: 30.0,
            // 10 cm: a converged EKF2 on 1 mm mocap sits well inside it; a diverged one does not.
            estimator_tolerance_m: 0.10,
            // A choice: the paper swapped batteries every three flights, "well before depletion".
            battery_min_pct: 50,
            param_tolerance: 1e-4,
            skip: Vec::new(),
        }
    }
}

/// What the check looks at, gathered from the bus by the actor.
#[derive(Debug, Clone, Default)]
pub struct PreflightInputs {
    /// Monotonic ns of the last heartbeat (VehicleState); None if never.
    pub last_heartbeat_ns: Option<u64>,
    pub mocap_status: Option<MocapStatus>,
    pub mocap_pose: Option<MocapPose>,
    pub local_position: Option<LocalPosition>,
    /// The plan's parameters and what the vehicle reported for each.
    pub expected_params: Vec<(String, f32)>,
    pub vehicle_params: BTreeMap<String, f32>,
    /// The last report of each module, by motor number.
    pub batteries: BTreeMap<u32, BatteryModule>,
    /// How many modules the plan has (0: unknown).
    pub modules_expected: u32,
}

fn item(name: &str, status: Status, detail: impl Into<String>) -> PreflightItem {
    PreflightItem {
        name: name.into(),
        status,
        detail: detail.into(),
    }
}

/// Runs every item. `passed` is whether arming may go ahead.
pub fn check(
    inp: &PreflightInputs,
    traj: &Trajectory,
    fence: &Geofence,
    stream_period_s: f64,
    lim: &PreflightLimits,
    now_ns: u64,
) -> (bool, Vec<PreflightItem>) {
    let mut items = vec![
        link(inp, lim, now_ns),
        mocap(inp, lim),
        estimator(inp, lim),
        params(inp, lim),
        batteries(inp, lim),
        match fence.check(traj, stream_period_s) {
            Ok(()) => item(
                "geofence",
                Status::Pass,
                "whole trajectory inside the fence",
            ),
            Err(e) => item("geofence", Status::Fail, e.to_string()),
        },
    ];
    for it in &mut items {
        if lim.skip.contains(&it.name) {
            it.detail = format!(
                "skipped by config (would be {:?}: {})",
                it.status, it.detail
            );
            it.status = Status::Skipped;
        }
    }
    let passed = items
        .iter()
        .all(|i| matches!(i.status, Status::Pass | Status::Skipped));
    (passed, items)
}

fn link(inp: &PreflightInputs, lim: &PreflightLimits, now_ns: u64) -> PreflightItem {
    match inp.last_heartbeat_ns {
        None => item("link", Status::Fail, "no heartbeat from the vehicle"),
        Some(t) => {
            let age_ms = now_ns.saturating_sub(t) / 1_000_000;
            if age_ms <= lim.heartbeat_timeout_ms {
                item("link", Status::Pass, format!("heartbeat {age_ms} ms ago"))
            } else {
                item(
                    "link",
                    Status::Fail,
                    format!("last heartbeat {age_ms} ms ago"),
                )
            }
        }
    }
}

fn mocap(inp: &PreflightInputs, lim: &PreflightLimits) -> PreflightItem {
    let Some(s) = &inp.mocap_status else {
        return item("mocap", Status::Unavailable, "no mocap status on the bus");
    };
    if s.rate_hz >= lim.mocap_min_rate_hz {
        item(
            "mocap",
            Status::Pass,
            format!("{} tracked at {:.1} Hz", s.body, s.rate_hz),
        )
    } else {
        item(
            "mocap",
            Status::Fail,
            format!(
                "{} at {:.1} Hz < {:.1} Hz",
                s.body, s.rate_hz, lim.mocap_min_rate_hz
            ),
        )
    }
}

fn estimator(inp: &PreflightInputs, lim: &PreflightLimits) -> PreflightItem {
    let (Some(p), Some(lp)) = (&inp.mocap_pose, &inp.local_position) else {
        let what = if inp.mocap_pose.is_none() {
            "mocap pose"
        } else {
            "local position"
        };
        return item(
            "estimator",
            Status::Unavailable,
            format!("no {what} to compare"),
        );
    };
    let e = [
        f64::from(lp.x_m) - p.position_ned_m[0],
        f64::from(lp.y_m) - p.position_ned_m[1],
        f64::from(lp.z_m) - p.position_ned_m[2],
    ];
    let d = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    if d.is_finite() && d <= lim.estimator_tolerance_m {
        item(
            "estimator",
            Status::Pass,
            format!("local position {:.3} m from mocap", d),
        )
    } else {
        item(
            "estimator",
            Status::Fail,
            format!(
                "local position {:.3} m from mocap (> {} m)",
                d, lim.estimator_tolerance_m
            ),
        )
    }
}

fn params(inp: &PreflightInputs, lim: &PreflightLimits) -> PreflightItem {
    if inp.expected_params.is_empty() {
        return item(
            "params",
            Status::Unavailable,
            "no planned parameters to compare",
        );
    }
    let mut bad = Vec::new();
    for (name, want) in &inp.expected_params {
        match inp.vehicle_params.get(name) {
            None => bad.push(format!("{name} not reported")),
            Some(got) => {
                let tol = lim.param_tolerance * want.abs().max(1.0);
                if (got - want).abs() > tol || !got.is_finite() {
                    bad.push(format!("{name} = {got} (plan {want})"));
                }
            }
        }
    }
    if bad.is_empty() {
        let n = inp.expected_params.len();
        item(
            "params",
            Status::Pass,
            format!("{n} parameters equal the plan's"),
        )
    } else {
        item("params", Status::Fail, bad.join(", "))
    }
}

fn batteries(inp: &PreflightInputs, lim: &PreflightLimits) -> PreflightItem {
    if inp.batteries.is_empty() {
        return item(
            "batteries",
            Status::Unavailable,
            "no battery reports on the bus",
        );
    }
    let mut bad = Vec::new();
    if inp.modules_expected > 0 && (inp.batteries.len() as u32) < inp.modules_expected {
        bad.push(format!(
            "{} of {} modules reporting",
            inp.batteries.len(),
            inp.modules_expected
        ));
    }
    for (motor, b) in &inp.batteries {
        if b.lost {
            bad.push(format!("motor {motor} lost"));
        } else if b.discharged {
            bad.push(format!("motor {motor} discharged"));
        } else if let Some(soc) = b.state_of_charge_pct
            && soc < lim.battery_min_pct
        {
            bad.push(format!(
                "motor {motor} at {soc}% < {}%",
                lim.battery_min_pct
            ));
        }
    }
    if bad.is_empty() {
        item(
            "batteries",
            Status::Pass,
            format!("{} modules charged", inp.batteries.len()),
        )
    } else {
        item("batteries", Status::Fail, bad.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parcelgcs_airframe::trajectory::Table2;

    const S: u64 = 1_000_000_000;

    fn fence() -> Geofence {
        Geofence {
            min_ned_m: [-3.0, -2.0, -3.5],
            max_ned_m: [3.0, 2.0, 0.5],
        }
    }

    fn good() -> PreflightInputs {
        let status = MocapStatus {
            body: "drone".into(),
            connected: true,
            natnet_version: "4.1".into(),
            clock_frequency_hz: 0,
            rate_hz: 60.0,
            exposure_to_transmit_ms: 0.0,
            exposure_to_transmit_max_ms: 0.0,
            latency_ms: 50.0,
            latency_max_ms: 50.0,
            frames: 0,
            poses: 0,
            tracking_lost: 0,
            duplicates: 0,
            out_of_order: 0,
            body_missing: 0,
            decode_errors: 0,
            odometry_sent: 0,
            odometry_dropped: 0,
            timesync_converged: true,
            stamping: "capture".into(),
            warnings: vec![],
        };
        let pose = MocapPose {
            body: "drone".into(),
            body_id: 1,
            frame_number: 1,
            capture_ns: 0,
            latency_ns: 0,
            position_ned_m: [0.01, 0.0, -0.02],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            mean_error_m: 0.0,
        };
        let lp = LocalPosition {
            time_boot_ms: 0,
            x_m: 0.0,
            y_m: 0.0,
            z_m: 0.0,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
            vz_m_s: 0.0,
        };
        let battery = |motor: u32| BatteryModule {
            motor,
            belt: 1,
            node_id: motor as u8,
            source: "dronecan".into(),
            voltage_v: 16.0,
            cell_voltage_v: 4.0,
            current_a: 0.0,
            temperature_c: 25.0,
            state_of_charge_pct: Some(90),
            used_pct: None,
            status_flags: 0,
            health: Some("ok".into()),
            discharged: false,
            discharged_reason: None,
            lost: false,
            last_seen_ns: Some(0),
        };
        PreflightInputs {
            last_heartbeat_ns: Some(9 * S),
            mocap_status: Some(status),
            mocap_pose: Some(pose),
            local_position: Some(lp),
            expected_params: vec![("MC_ROLLRATE_P".into(), 0.15)],
            vehicle_params: [("MC_ROLLRATE_P".to_string(), 0.15)].into_iter().collect(),
            batteries: (1..=4).map(|m| (m, battery(m))).collect(),
            modules_expected: 4,
        }
    }

    fn run(inp: &PreflightInputs, lim: &PreflightLimits) -> (bool, Vec<PreflightItem>) {
        let traj = Trajectory::new(Table2::default()).unwrap();
        check(inp, &traj, &fence(), 0.02, lim, 10 * S)
    }

    fn status(items: &[PreflightItem], name: &str) -> Status {
        items
            .iter()
            .find(|i| i.name == name)
            .map(|i| i.status)
            .unwrap()
    }

    #[test]
    fn every_item_passes_on_a_ready_vehicle_and_each_is_reported() {
        let (ok, items) = run(&good(), &PreflightLimits::default());
        assert!(ok, "{items:?}");
        let names: Vec<&str> = items.iter().map(|i| i.name.as_str()).collect();
        assert_eq!(names, ITEMS);
    }

    #[test]
    fn a_missing_source_is_unavailable_and_refuses_arming() {
        let mut inp = good();
        inp.mocap_status = None;
        inp.batteries.clear();
        inp.expected_params.clear();
        let (ok, items) = run(&inp, &PreflightLimits::default());
        assert!(!ok);
        assert_eq!(status(&items, "mocap"), Status::Unavailable);
        assert_eq!(status(&items, "batteries"), Status::Unavailable);
        assert_eq!(status(&items, "params"), Status::Unavailable);
    }

    #[test]
    fn a_skipped_item_is_reported_as_skipped_and_does_not_block() {
        let mut inp = good();
        inp.batteries.clear();
        let lim = PreflightLimits {
            skip: vec!["batteries".into()],
            ..PreflightLimits::default()
        };
        let (ok, items) = run(&inp, &lim);
        assert!(ok);
        assert_eq!(status(&items, "batteries"), Status::Skipped);
    }

    #[test]
    fn each_bad_reading_fails_its_own_item() {
        let lim = PreflightLimits::default();
        let mut inp = good();
        inp.last_heartbeat_ns = Some(5 * S);
        assert_eq!(status(&run(&inp, &lim).1, "link"), Status::Fail);
        let mut inp = good();
        if let Some(s) = inp.mocap_status.as_mut() {
            s.rate_hz = 12.0;
        }
        assert_eq!(status(&run(&inp, &lim).1, "mocap"), Status::Fail);
        let mut inp = good();
        if let Some(lp) = inp.local_position.as_mut() {
            lp.x_m = 0.5;
        }
        assert_eq!(status(&run(&inp, &lim).1, "estimator"), Status::Fail);
        let mut inp = good();
        inp.vehicle_params.insert("MC_ROLLRATE_P".into(), 0.2);
        assert_eq!(status(&run(&inp, &lim).1, "params"), Status::Fail);
        let mut inp = good();
        if let Some(b) = inp.batteries.get_mut(&2) {
            b.state_of_charge_pct = Some(20);
        }
        assert_eq!(status(&run(&inp, &lim).1, "batteries"), Status::Fail);
        let mut inp = good();
        inp.batteries.remove(&3);
        assert_eq!(status(&run(&inp, &lim).1, "batteries"), Status::Fail);
    }

    #[test]
    fn a_trajectory_outside_the_fence_fails_the_geofence_item() {
        let traj = Trajectory::new(Table2::default()).unwrap();
        let small = Geofence {
            min_ned_m: [-1.0, -2.0, -3.5],
            max_ned_m: [1.0, 2.0, 0.5],
        };
        let (ok, items) = check(
            &good(),
            &traj,
            &small,
            0.02,
            &PreflightLimits::default(),
            10 * S,
        );
        assert!(!ok);
        assert_eq!(status(&items, "geofence"), Status::Fail);
    }
}
