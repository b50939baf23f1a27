//! The autopilot's parameter store, keyed by PX4 parameter names, with PX4's types, defaults,
//! ranges and units. The SITL vehicle's PARAM protocol serves exactly this store; the controllers
//! read their gains from it (cached, refreshed when [`ParamStore::revision`] changes).
//!
//! Defaults and ranges are PX4 v1.14's (`mc_rate_control_params.c`, `mc_att_control_params.c`,
//! `mc_pos_control` `*.c` parameter files, `control_allocator` module.yaml, `ekf2_params.c`,
//! `commander_params.c`). Float values are stored as `f32`, as PX4 and MAVLink's PARAM_VALUE hold
//! them. As on PX4, a set outside [min, max] is accepted (the range is metadata for ground
//! stations); a set of the wrong type or a non-finite float is refused.
//!
//! Order: parameters are kept sorted by name, which is the order (and `param_index`) PX4 lists
//! them in.

/// Most rotors the control allocation takes (PX4 v1.14: `CA_ROTOR0`…`CA_ROTOR11`).
pub const MAX_CA_ROTORS: usize = 12;

/// A parameter value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    Int32(i32),
    Float(f32),
}

impl ParamValue {
    pub fn as_f64(self) -> f64 {
        match self {
            ParamValue::Int32(i) => f64::from(i),
            ParamValue::Float(f) => f64::from(f),
        }
    }

    pub fn kind(self) -> ParamKind {
        match self {
            ParamValue::Int32(_) => ParamKind::Int32,
            ParamValue::Float(_) => ParamKind::Float,
        }
    }
}

/// A parameter's type (MAVLink `MAV_PARAM_TYPE_INT32` / `MAV_PARAM_TYPE_REAL32`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    Int32,
    Float,
}

/// One parameter with its metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    pub name: String,
    pub value: ParamValue,
    pub default: ParamValue,
    pub min: f64,
    pub max: f64,
    pub unit: &'static str,
}

/// Why a parameter operation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter {name:?}")]
    Unknown { name: String },
    #[error("parameter {name} is {expected:?}, not {found:?}")]
    WrongType {
        name: String,
        expected: ParamKind,
        found: ParamKind,
    },
    #[error("parameter {name}: value is not finite")]
    NotFinite { name: String },
}

/// The store.
#[derive(Debug, Clone)]
pub struct ParamStore {
    params: Vec<Param>,
    revision: u64,
}

struct Def(&'static str, ParamValue, f64, f64, &'static str);

fn f(name: &'static str, v: f32, min: f64, max: f64, unit: &'static str) -> Def {
    Def(name, ParamValue::Float(v), min, max, unit)
}

fn i(name: &'static str, v: i32, min: f64, max: f64) -> Def {
    Def(name, ParamValue::Int32(v), min, max, "")
}

fn definitions() -> Vec<Def> {
    let mut d = vec![
        // mc_rate_control (PX4 v1.14 defaults).
        f("MC_ROLLRATE_P", 0.15, 0.01, 0.5, ""),
        f("MC_ROLLRATE_I", 0.2, 0.0, 1e6, ""),
        f("MC_ROLLRATE_D", 0.003, 0.0, 0.01, ""),
        f("MC_ROLLRATE_FF", 0.0, 0.0, 1e6, ""),
        f("MC_ROLLRATE_K", 1.0, 0.01, 5.0, ""),
        f("MC_RR_INT_LIM", 0.3, 0.0, 1e6, ""),
        f("MC_PITCHRATE_P", 0.15, 0.01, 0.6, ""),
        f("MC_PITCHRATE_I", 0.2, 0.0, 1e6, ""),
        f("MC_PITCHRATE_D", 0.003, 0.0, 0.01, ""),
        f("MC_PITCHRATE_FF", 0.0, 0.0, 1e6, ""),
        f("MC_PITCHRATE_K", 1.0, 0.01, 5.0, ""),
        f("MC_PR_INT_LIM", 0.3, 0.0, 1e6, ""),
        f("MC_YAWRATE_P", 0.2, 0.0, 0.6, ""),
        f("MC_YAWRATE_I", 0.1, 0.0, 1e6, ""),
        f("MC_YAWRATE_D", 0.0, 0.0, 1e6, ""),
        f("MC_YAWRATE_FF", 0.0, 0.0, 1e6, ""),
        f("MC_YAWRATE_K", 1.0, 0.0, 5.0, ""),
        f("MC_YR_INT_LIM", 0.3, 0.0, 1e6, ""),
        // mc_att_control.
        f("MC_ROLL_P", 6.5, 0.0, 12.0, "1/s"),
        f("MC_PITCH_P", 6.5, 0.0, 12.0, "1/s"),
        f("MC_YAW_P", 2.8, 0.0, 5.0, "1/s"),
        f("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, ""),
        f("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "deg/s"),
        f("MC_PITCHRATE_MAX", 220.0, 0.0, 1800.0, "deg/s"),
        f("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s"),
        i("MC_AIRMODE", 0, 0.0, 2.0),
        // mc_pos_control.
        f("MPC_XY_P", 0.95, 0.0, 2.0, "1/s"),
        f("MPC_Z_P", 1.0, 0.0, 1.5, "1/s"),
        f("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "m/s^2 per m/s"),
        f("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "m/s^2 per m"),
        f("MPC_XY_VEL_D_ACC", 0.2, 0.1, 2.0, "m/s^2 per m/s^2"),
        f("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "m/s^2 per m/s"),
        f("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "m/s^2 per m"),
        f("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "m/s^2 per m/s^2"),
        f("MPC_THR_HOVER", 0.5, 0.1, 0.8, "norm"),
        f("MPC_THR_MIN", 0.12, 0.05, 1.0, "norm"),
        f("MPC_THR_MAX", 1.0, 0.0, 1.0, "norm"),
        f("MPC_THR_XY_MARG", 0.3, 0.0, 0.5, "norm"),
        f("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg"),
        f("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "m/s"),
        f("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s"),
        f("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s"),
        f("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s"),
        f("MPC_LAND_SPEED", 0.7, 0.6, 1e6, "m/s"),
        f("MPC_VELD_LP", 5.0, 0.0, 10.0, "Hz"),
        f("MIS_TAKEOFF_ALT", 2.5, 0.0, 1e6, "m"),
        f("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "m/s"),
        // Sensors: the gyro and its derivative are low-passed before the rate controller.
        f("IMU_GYRO_CUTOFF", 40.0, 0.0, 1000.0, "Hz"),
        f("IMU_DGYRO_CUTOFF", 30.0, 0.0, 1000.0, "Hz"),
        // Thrust model (0 = linear; 1 = quadratic).
        f("THR_MDL_FAC", 0.0, 0.0, 1.0, ""),
        // Land detector.
        f("LNDMC_Z_VEL_MAX", 0.5, 0.0, 1e6, "m/s"),
        f("LNDMC_XY_VEL_MAX", 1.5, 0.0, 1e6, "m/s"),
        f("LNDMC_TRIG_TIME", 1.0, 0.1, 10.0, "s"),
        f("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s"),
        f("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "s"),
        f("LNDMC_LOW_T_THR", 0.3, 0.0, 1.0, "norm"),
        // Offboard loss.
        f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s"),
        i("COM_OBL_RC_ACT", 0, 0.0, 7.0),
        // EKF2 external vision.
        f("EKF2_EV_DELAY", 0.0, 0.0, 300.0, "ms"),
        i("EKF2_EV_CTRL", 15, 0.0, 15.0),
        // Height reference (ekf2_params.c: 0 baro, 1 GNSS, 2 range sensor, 3 vision; default 1,
        // reboot required). With mocap, 3 keeps EKF2's height on the vision frame; any other value
        // makes vision height an aid fused against that sensor's datum. Held for the PARAM
        // protocol and the mocap actor's EKF2 check: the stand-in estimator (estimator.rs) always
        // fuses vision position, height included, and models no height-reference choice.
        i("EKF2_HGT_REF", 1, 0.0, 3.0),
        i("EKF2_GPS_CTRL", 7, 0.0, 15.0),
        f("EKF2_GPS_DELAY", 110.0, 0.0, 300.0, "ms"),
        f("EKF2_EVP_NOISE", 0.1, 0.01, 1e6, "m"),
        f("EKF2_EVA_NOISE", 0.1, 0.05, 1e6, "rad"),
        f("EKF2_ACC_NOISE", 0.35, 0.01, 1.0, "m/s^2"),
        f("EKF2_GYR_NOISE", 0.015, 0.0001, 0.1, "rad/s"),
        // Logger (logger_params.c): -1 disabled, 0 from arming to disarming (default), others
        // (boot until disarm / shutdown) not modelled by the SITL log server.
        i("SDLOG_MODE", 0, -1.0, 4.0),
        // Control allocation.
        i("CA_AIRFRAME", 0, 0.0, 15.0),
        i("CA_ROTOR_COUNT", 0, 0.0, MAX_CA_ROTORS as f64),
    ];
    for names in CA_NAMES.iter() {
        for (name, (default, min, max, unit)) in names.iter().zip(CA_ROTOR_FIELDS) {
            d.push(Def(name, ParamValue::Float(default), min, max, unit));
        }
    }
    d
}

/// Defaults and ranges of the `CA_ROTORn_*` fields in [`CA_NAMES`] order (PX4 control_allocator
/// module.yaml: CT 6.5 N, KM 0.05 m, axis (0, 0, -1)).
const CA_ROTOR_FIELDS: [(f32, f64, f64, &str); 8] = [
    (0.0, -100.0, 100.0, "m"),
    (0.0, -100.0, 100.0, "m"),
    (0.0, -100.0, 100.0, "m"),
    (0.0, -100.0, 100.0, ""),
    (0.0, -100.0, 100.0, ""),
    (-1.0, -100.0, 100.0, ""),
    (6.5, 0.0, 100.0, "N"),
    (0.05, -1.0, 1.0, "m"),
];

macro_rules! ca_row {
    ($n:literal) => {
        [
            concat!("CA_ROTOR", $n, "_PX"),
            concat!("CA_ROTOR", $n, "_PY"),
            concat!("CA_ROTOR", $n, "_PZ"),
            concat!("CA_ROTOR", $n, "_AX"),
            concat!("CA_ROTOR", $n, "_AY"),
            concat!("CA_ROTOR", $n, "_AZ"),
            concat!("CA_ROTOR", $n, "_CT"),
            concat!("CA_ROTOR", $n, "_KM"),
        ]
    };
}

/// `CA_ROTORn_*` names, by rotor and field (PX, PY, PZ, AX, AY, AZ, CT, KM).
pub const CA_NAMES: [[&str; 8]; MAX_CA_ROTORS] = [
    ca_row!("0"),
    ca_row!("1"),
    ca_row!("2"),
    ca_row!("3"),
    ca_row!("4"),
    ca_row!("5"),
    ca_row!("6"),
    ca_row!("7"),
    ca_row!("8"),
    ca_row!("9"),
    ca_row!("10"),
    ca_row!("11"),
];

impl Default for ParamStore {
    fn default() -> Self {
        Self::new()
    }
}

impl ParamStore {
    /// Every parameter at its PX4 default.
    pub fn new() -> Self {
        let mut params: Vec<Param> = definitions()
            .into_iter()
            .map(|Def(name, v, min, max, unit)| Param {
                name: name.to_string(),
                value: v,
                default: v,
                min,
                max,
                unit,
            })
            .collect();
        params.sort_by(|a, b| a.name.cmp(&b.name));
        Self {
            params,
            revision: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.params.len()
    }

    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// Increases on every change; consumers re-read their cached values when it moves.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    pub fn iter(&self) -> impl Iterator<Item = &Param> {
        self.params.iter()
    }

    /// The parameter at a PARAM protocol index.
    pub fn by_index(&self, index: usize) -> Option<&Param> {
        self.params.get(index)
    }

    /// The index and parameter of a name.
    pub fn lookup(&self, name: &str) -> Option<(usize, &Param)> {
        let i = self
            .params
            .binary_search_by(|p| p.name.as_str().cmp(name))
            .ok()?;
        self.params.get(i).map(|p| (i, p))
    }

    pub fn get(&self, name: &str) -> Option<ParamValue> {
        self.lookup(name).map(|(_, p)| p.value)
    }

    /// A float parameter's value, or the integer one's, as f64; NaN for an unknown name (a bug in
    /// our own code, not outside data: every name the controllers read is defined above, and a test
    /// checks it).
    pub fn f(&self, name: &str) -> f64 {
        self.get(name).map_or(f64::NAN, ParamValue::as_f64)
    }

    pub fn int(&self, name: &str) -> i32 {
        match self.get(name) {
            Some(ParamValue::Int32(i)) => i,
            Some(ParamValue::Float(x)) => x as i32,
            None => 0,
        }
    }

    /// Set a parameter; returns the stored value.
    pub fn set(&mut self, name: &str, value: ParamValue) -> Result<ParamValue, ParamError> {
        let i = self
            .params
            .binary_search_by(|p| p.name.as_str().cmp(name))
            .map_err(|_| ParamError::Unknown {
                name: name.to_string(),
            })?;
        let Some(p) = self.params.get_mut(i) else {
            return Err(ParamError::Unknown {
                name: name.to_string(),
            });
        };
        if p.value.kind() != value.kind() {
            return Err(ParamError::WrongType {
                name: name.to_string(),
                expected: p.value.kind(),
                found: value.kind(),
            });
        }
        if let ParamValue::Float(x) = value
            && !x.is_finite()
        {
            return Err(ParamError::NotFinite {
                name: name.to_string(),
            });
        }
        if p.value != value {
            p.value = value;
            self.revision += 1;
        }
        Ok(value)
    }

    /// Set a float parameter from f64 (rounded to f32 as PX4 stores it).
    pub fn set_f(&mut self, name: &str, value: f64) -> Result<ParamValue, ParamError> {
        self.set(name, ParamValue::Float(value as f32))
    }

    /// Write the control-allocation geometry of a drone (`CA_ROTOR_COUNT`, `CA_ROTORn_*`), as the
    /// daemon uploads it to a PX4 ≥ 1.14 vehicle: positions w.r.t. the CoG, axis, CT = the rotor's
    /// max thrust, KM signed by spin.
    pub fn apply_geometry(
        &mut self,
        drone: &parcelgcs_airframe::AssembledDrone,
    ) -> Result<(), ParamError> {
        let n = drone.rotors.len().min(MAX_CA_ROTORS);
        self.set("CA_ROTOR_COUNT", ParamValue::Int32(n as i32))?;
        for (k, r) in drone.rotors.iter().take(n).enumerate() {
            let p = drone.rotor_position_from_cog(r);
            let names = CA_NAMES[k];
            let values = [
                p.x,
                p.y,
                p.z,
                r.axis.x,
                r.axis.y,
                r.axis.z,
                r.max_thrust_n,
                r.spin.yaw_torque_sign() * r.km_m,
            ];
            for (name, v) in names.iter().zip(values) {
                self.set_f(name, v)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_store_holds_px4_defaults_sorted_by_name() {
        let s = ParamStore::new();
        assert_eq!(s.get("MC_ROLLRATE_P"), Some(ParamValue::Float(0.15)));
        assert_eq!(s.get("MC_RR_INT_LIM"), Some(ParamValue::Float(0.3)));
        assert_eq!(s.get("MPC_THR_HOVER"), Some(ParamValue::Float(0.5)));
        assert_eq!(s.get("CA_ROTOR11_KM"), Some(ParamValue::Float(0.05)));
        assert_eq!(s.get("COM_OBL_RC_ACT"), Some(ParamValue::Int32(0)));
        // The external-vision parameters the mocap actor checks (ekf2_params.c defaults).
        assert_eq!(s.get("EKF2_EV_DELAY"), Some(ParamValue::Float(0.0)));
        assert_eq!(s.get("EKF2_EV_CTRL"), Some(ParamValue::Int32(15)));
        assert_eq!(s.get("EKF2_HGT_REF"), Some(ParamValue::Int32(1)));
        let names: Vec<&str> = s.iter().map(|p| p.name.as_str()).collect();
        let mut sorted = names.clone();
        sorted.sort();
        assert_eq!(names, sorted);
        sorted.dedup();
        assert_eq!(sorted.len(), names.len(), "names must be unique");
        assert!(
            names.iter().all(|n| n.len() <= 16),
            "PX4 names fit in 16 characters"
        );
    }

    #[test]
    fn sets_are_typed_and_bump_the_revision() {
        let mut s = ParamStore::new();
        let r0 = s.revision();
        s.set("MC_ROLLRATE_P", ParamValue::Float(0.2)).unwrap();
        assert!(s.revision() > r0);
        assert!(matches!(
            s.set("MC_ROLLRATE_P", ParamValue::Int32(1)),
            Err(ParamError::WrongType { .. })
        ));
        assert!(matches!(
            s.set("NOPE", ParamValue::Int32(1)),
            Err(ParamError::Unknown { .. })
        ));
        assert!(matches!(
            s.set("MC_ROLL_P", ParamValue::Float(f32::NAN)),
            Err(ParamError::NotFinite { .. })
        ));
        let (i, p) = s.lookup("MC_ROLLRATE_P").unwrap();
        assert_eq!(s.by_index(i), Some(p));
    }
}
