//! Rigid-body dynamics of an assembled parcel drone: six degrees of freedom, rotors with a
//! first-order lag and saturation, gravity, parcel drag, wind, ground contact, and the one-axis
//! tuning rig; integrated with classic fixed-step RK4.
//!
//! Frames: world NED (z down, ground at z = 0), body FRD; the attitude quaternion rotates body
//! vectors into NED (PX4's convention). The integrated point is the centre of gravity; the IMU,
//! the body origin of [`AssembledDrone`], is reported from it.
//!
//! Rotor model (as Gazebo's motor plugin that PX4 SITL uses): each rotor has a normalised speed
//! state `w` in [0, 1] that follows the command with a first-order lag (`time_constant_s`);
//! thrust = `max_thrust_n`·w² along the rotor axis; reaction yaw torque = ∓`km_m`·thrust about the
//! axis (sign from the spin, as PX4's `CA_ROTORn_KM`). Commands are clipped to [0, 1].
//!
//! Drag: the parcel is a box; per body axis a linear and a quadratic term on the air-relative
//! velocity, each proportional to the face area normal to that axis, applied at the parcel's
//! geometric centre (so a CoG above or below it gives a pitching/rolling moment in wind).
//!
//! Ground: a penalty contact (spring–damper, Coulomb-capped viscous friction) at the four bottom
//! corners of the parcel, stiff enough to deflect 2 mm under the drone's weight. The ground is the
//! plane z = 0.
//!
//! Rig: translation locked and rotation free about one body axis through the CoG (the paper's
//! Gazebo rig, §III.A), so the free axis obeys I_kk·ω̇_k = M_k and nothing else moves.
//!
//! Known limits: no blade flapping, no rotor drag or induced-velocity effects, no ground effect,
//! no propeller gyroscopic torque, no aerodynamic rotational damping, rotor modules are inside the
//! parcel's contact box (modules hanging below the parcel do not touch the ground first).

use crate::math::ONE_G;
use crate::wind::{Wind, WindConfig};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use parcelgcs_airframe::AssembledDrone;

/// The largest number of rotors the dynamics accept (the CAN side was tested with 16 modules).
pub const MAX_ROTORS: usize = 16;

/// Why an airframe cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AirframeError {
    #[error("the airframe has no rotors")]
    NoRotors,
    #[error("the airframe has {count} rotors, the simulator takes at most {max}")]
    TooManyRotors { count: usize, max: usize },
    #[error("mass {mass_kg} kg is not positive and finite")]
    BadMass { mass_kg: f64 },
    #[error("the inertia tensor is not symmetric positive definite")]
    BadInertia,
    #[error("rotor {index}: {what}")]
    BadRotor { index: usize, what: &'static str },
}

/// One rotor as the dynamics use it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor {
    /// Hub position w.r.t. the CoG, body FRD, m.
    pub position_from_cog_m: Vector3<f64>,
    /// Unit thrust axis, body FRD.
    pub axis: Vector3<f64>,
    /// Signed yaw moment ratio, m: positive for CCW (PX4 `CA_ROTORn_KM`).
    pub km_signed_m: f64,
    pub max_thrust_n: f64,
    pub time_constant_s: f64,
    /// Moment about the CoG per newton of thrust, body FRD, m: p × axis − km·axis (precomputed
    /// because the integrator needs it four times a step).
    pub moment_per_thrust_m: Vector3<f64>,
}

/// The mass, geometry and rotors of the drone, ready for integration.
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    pub mass_kg: f64,
    /// About the CoG, body axes, kg·m².
    pub inertia_kg_m2: Matrix3<f64>,
    pub inertia_inv: Matrix3<f64>,
    /// CoG w.r.t. the IMU, body FRD, m.
    pub cog_from_imu_m: Vector3<f64>,
    pub rotors: Vec<Rotor>,
    /// Face areas normal to body x, y, z, m².
    pub face_area_m2: Vector3<f64>,
    /// Where drag acts (the parcel's centre), w.r.t. the CoG, m.
    pub centre_of_pressure_from_cog_m: Vector3<f64>,
    /// The parcel's four bottom corners w.r.t. the CoG, m.
    pub contact_points_from_cog_m: [Vector3<f64>; 4],
    /// The largest distance of a contact point from the CoG, m: above this height no contact is
    /// possible whatever the attitude.
    pub contact_radius_m: f64,
}

impl Airframe {
    /// Check an assembled drone and derive what the integration needs.
    pub fn from_drone(drone: &AssembledDrone) -> Result<Self, AirframeError> {
        let n = drone.rotors.len();
        if n == 0 {
            return Err(AirframeError::NoRotors);
        }
        if n > MAX_ROTORS {
            return Err(AirframeError::TooManyRotors {
                count: n,
                max: MAX_ROTORS,
            });
        }
        if !(drone.mass_kg.is_finite() && drone.mass_kg > 0.0) {
            return Err(AirframeError::BadMass {
                mass_kg: drone.mass_kg,
            });
        }
        let j = drone.inertia_kg_m2;
        let symmetric = (j - j.transpose()).abs().max() <= 1e-9 * j.abs().max().max(1e-12);
        let spd = j.iter().all(|x| x.is_finite())
            && symmetric
            && j.symmetric_eigenvalues().iter().all(|&e| e > 0.0);
        let inertia_inv = match (spd, j.try_inverse()) {
            (true, Some(inv)) => inv,
            _ => return Err(AirframeError::BadInertia),
        };
        let mut rotors = Vec::with_capacity(n);
        for (index, r) in drone.rotors.iter().enumerate() {
            let norm = r.axis.norm();
            if !(norm.is_finite() && norm > 1e-6) {
                return Err(AirframeError::BadRotor {
                    index,
                    what: "thrust axis has no direction",
                });
            }
            if !(r.max_thrust_n.is_finite() && r.max_thrust_n > 0.0) {
                return Err(AirframeError::BadRotor {
                    index,
                    what: "max thrust is not positive",
                });
            }
            if !(r.time_constant_s.is_finite() && r.time_constant_s > 0.0) {
                return Err(AirframeError::BadRotor {
                    index,
                    what: "time constant is not positive",
                });
            }
            if !(r.km_m.is_finite() && r.km_m >= 0.0) {
                return Err(AirframeError::BadRotor {
                    index,
                    what: "km is negative",
                });
            }
            let position = drone.rotor_position_from_cog(r);
            let axis = r.axis / norm;
            let km_signed = r.spin.yaw_torque_sign() * r.km_m;
            rotors.push(Rotor {
                position_from_cog_m: position,
                axis,
                km_signed_m: km_signed,
                max_thrust_n: r.max_thrust_n,
                time_constant_s: r.time_constant_s,
                moment_per_thrust_m: position.cross(&axis) - axis * km_signed,
            });
        }
        let size = drone.parcel_size_m;
        let (l, w, h) = (size.x.max(0.0), size.y.max(0.0), size.z.max(0.0));
        // The parcel hangs below the IMU: its top face is at z = 0 and its bottom at z = h.
        let centre = Vector3::new(0.0, 0.0, 0.5 * h) - drone.cog_m;
        let corner = |sx: f64, sy: f64| Vector3::new(sx * 0.5 * l, sy * 0.5 * w, h) - drone.cog_m;
        let contact_points = [
            corner(1.0, 1.0),
            corner(1.0, -1.0),
            corner(-1.0, 1.0),
            corner(-1.0, -1.0),
        ];
        let contact_radius_m = contact_points.iter().map(|c| c.norm()).fold(0.0, f64::max);
        Ok(Self {
            mass_kg: drone.mass_kg,
            inertia_kg_m2: j,
            inertia_inv,
            cog_from_imu_m: drone.cog_m,
            rotors,
            face_area_m2: Vector3::new(w * h, l * h, l * w),
            centre_of_pressure_from_cog_m: centre,
            contact_points_from_cog_m: contact_points,
            contact_radius_m,
        })
    }

    pub fn rotor_count(&self) -> usize {
        self.rotors.len()
    }

    /// Total thrust at full command, N.
    pub fn max_total_thrust_n(&self) -> f64 {
        self.rotors.iter().map(|r| r.max_thrust_n).sum()
    }

    /// The common command at which upright rotors carry the weight: thrust = max·u², so
    /// u = sqrt(m·g / ΣTmax). From first principles; what the hover test checks against.
    pub fn hover_command(&self, gravity_m_s2: f64) -> f64 {
        let vertical: f64 = self.rotors.iter().map(|r| r.max_thrust_n * -r.axis.z).sum();
        (self.mass_kg * gravity_m_s2 / vertical).sqrt()
    }
}

/// Ground contact parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundConfig {
    /// Deflection under the drone's static weight, m (sets the spring stiffness).
    pub static_deflection_m: f64,
    /// Damping ratio of the contact.
    pub damping_ratio: f64,
    /// Coulomb friction coefficient (caps the viscous friction force).
    pub friction_coefficient: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            static_deflection_m: 0.002,
            damping_ratio: 0.9,
            friction_coefficient: 0.6,
        }
    }
}

/// The world around the drone.
#[derive(Debug, Clone, PartialEq)]
pub struct Environment {
    pub gravity_m_s2: f64,
    /// ISA sea level, kg/m³.
    pub air_density_kg_m3: f64,
    /// Quadratic drag coefficient of a box face (about 1.05 for a cube face-on).
    pub drag_coefficient: f64,
    /// Linear drag per face area, N·s/m³ (a small viscous term so drag does not vanish at low
    /// speed; an estimate, not a measurement).
    pub linear_drag_n_s_m3: f64,
    pub wind: WindConfig,
    /// `None`: no ground (free fall forever).
    pub ground: Option<GroundConfig>,
}

impl Default for Environment {
    fn default() -> Self {
        Self {
            gravity_m_s2: ONE_G,
            air_density_kg_m3: 1.225,
            drag_coefficient: 1.05,
            linear_drag_n_s_m3: 0.2,
            wind: WindConfig::calm(),
            ground: Some(GroundConfig::default()),
        }
    }
}

impl Environment {
    /// Gravity only: no air, no ground. For the conservation tests.
    pub fn vacuum() -> Self {
        Self {
            air_density_kg_m3: 0.0,
            linear_drag_n_s_m3: 0.0,
            ground: None,
            ..Self::default()
        }
    }
}

/// The axis the test rig leaves free.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigAxis {
    Roll,
    Pitch,
}

impl RigAxis {
    pub fn index(self) -> usize {
        match self {
            RigAxis::Roll => 0,
            RigAxis::Pitch => 1,
        }
    }
}

/// The drone's physical state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// CoG position, NED, m.
    pub position_ned_m: Vector3<f64>,
    /// CoG velocity, NED, m/s.
    pub velocity_ned_m_s: Vector3<f64>,
    /// Body → NED.
    pub attitude: UnitQuaternion<f64>,
    /// Angular velocity, body FRD, rad/s.
    pub rate_frd_rad_s: Vector3<f64>,
    /// Normalised rotor speed per rotor, [0, 1].
    pub rotor_speed: [f64; MAX_ROTORS],
}

impl BodyState {
    pub fn at_rest(position_ned_m: Vector3<f64>) -> Self {
        Self {
            position_ned_m,
            velocity_ned_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            rate_frd_rad_s: Vector3::zeros(),
            rotor_speed: [0.0; MAX_ROTORS],
        }
    }
}

/// The integration state: the quaternion is kept raw between RK4 stages and normalised once per
/// step.
#[derive(Debug, Clone, Copy)]
struct X {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Quaternion<f64>,
    w: Vector3<f64>,
    r: [f64; MAX_ROTORS],
}

impl X {
    fn plus(&self, d: &X, h: f64, n: usize) -> X {
        let mut r = self.r;
        for (ri, di) in r.iter_mut().zip(d.r.iter()).take(n) {
            *ri += di * h;
        }
        X {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            q: self.q + d.q * h,
            w: self.w + d.w * h,
            r,
        }
    }
}

/// Forces and moments of one evaluation, for sensors and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loads {
    /// Non-gravitational force over mass in body FRD (what an accelerometer at the CoG reads),
    /// m/s².
    pub specific_force_frd_m_s2: Vector3<f64>,
    /// Total moment about the CoG, body FRD, N·m.
    pub moment_frd_n_m: Vector3<f64>,
}

/// The physics engine: one airframe in one environment.
#[derive(Debug, Clone)]
pub struct Physics {
    airframe: Airframe,
    env: Environment,
    state: BodyState,
    wind: Wind,
    rig: Option<(RigAxis, Vector3<f64>)>,
    time_s: f64,
    /// Per contact point: spring stiffness and damping, derived once from the mass.
    contact_k: f64,
    contact_c: f64,
    last_loads: Loads,
}

impl Physics {
    pub fn new(airframe: Airframe, env: Environment, initial: BodyState, seed: u64) -> Self {
        let (contact_k, contact_c) = match &env.ground {
            Some(g) => {
                let per_point_mass = airframe.mass_kg / 4.0;
                let k = per_point_mass * env.gravity_m_s2 / g.static_deflection_m.max(1e-5);
                (k, 2.0 * g.damping_ratio * (k * per_point_mass).sqrt())
            }
            None => (0.0, 0.0),
        };
        let wind = Wind::new(env.wind.clone(), seed ^ 0x5749_4e44);
        Self {
            airframe,
            env,
            state: initial,
            wind,
            rig: None,
            time_s: 0.0,
            contact_k,
            contact_c,
            last_loads: Loads {
                specific_force_frd_m_s2: Vector3::zeros(),
                moment_frd_n_m: Vector3::zeros(),
            },
        }
    }

    /// A drone resting on the ground (its parcel's bottom touching z = 0), level, at the origin.
    pub fn on_ground(airframe: Airframe, env: Environment, seed: u64) -> Self {
        let bottom = airframe.contact_points_from_cog_m[0].z;
        let initial = BodyState::at_rest(Vector3::new(0.0, 0.0, -bottom));
        Self::new(airframe, env, initial, seed)
    }

    pub fn airframe(&self) -> &Airframe {
        &self.airframe
    }

    pub fn environment(&self) -> &Environment {
        &self.env
    }

    pub fn state(&self) -> &BodyState {
        &self.state
    }

    pub fn set_state(&mut self, s: BodyState) {
        self.state = s;
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    pub fn wind_ned_m_s(&self) -> Vector3<f64> {
        self.wind.velocity()
    }

    /// The loads of the last evaluation (at the start of the last step's final stage state).
    pub fn loads(&self) -> &Loads {
        &self.last_loads
    }

    /// The IMU position, NED, m.
    pub fn imu_position_ned_m(&self) -> Vector3<f64> {
        self.state.position_ned_m - self.state.attitude * self.airframe.cog_from_imu_m
    }

    /// The IMU velocity, NED, m/s (CoG velocity plus ω × lever arm).
    pub fn imu_velocity_ned_m_s(&self) -> Vector3<f64> {
        let s = &self.state;
        s.velocity_ned_m_s + s.attitude * s.rate_frd_rad_s.cross(&(-self.airframe.cog_from_imu_m))
    }

    /// Lock translation and all rotation but `axis`; `None` releases the rig. Locking zeroes the
    /// velocity and the rates about the locked axes.
    pub fn set_rig(&mut self, axis: Option<RigAxis>) {
        self.rig = axis.map(|a| (a, self.state.position_ned_m));
        if let Some((a, _)) = self.rig {
            self.state.velocity_ned_m_s = Vector3::zeros();
            let k = a.index();
            let mut w = Vector3::zeros();
            w[k] = self.state.rate_frd_rad_s[k];
            self.state.rate_frd_rad_s = w;
        }
    }

    pub fn rig(&self) -> Option<RigAxis> {
        self.rig.map(|(a, _)| a)
    }

    /// Mechanical energy: translational + rotational kinetic + gravitational potential, J.
    pub fn mechanical_energy_j(&self) -> f64 {
        let s = &self.state;
        let m = self.airframe.mass_kg;
        let w = s.rate_frd_rad_s;
        0.5 * m * s.velocity_ned_m_s.norm_squared()
            + 0.5 * w.dot(&(self.airframe.inertia_kg_m2 * w))
            - m * self.env.gravity_m_s2 * s.position_ned_m.z
    }

    /// Angular momentum about the CoG in NED, kg·m²/s.
    pub fn angular_momentum_ned(&self) -> Vector3<f64> {
        let s = &self.state;
        s.attitude * (self.airframe.inertia_kg_m2 * s.rate_frd_rad_s)
    }

    /// Advance by `dt` seconds with rotor commands `commands` (one per rotor, clipped to [0, 1];
    /// missing entries are 0, extra entries ignored).
    pub fn step(&mut self, dt: f64, commands: &[f64]) {
        let n = self.airframe.rotors.len();
        let mut u = [0.0; MAX_ROTORS];
        for (ui, c) in u.iter_mut().zip(commands.iter()).take(n) {
            *ui = if c.is_finite() {
                c.clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
        let wind = self.wind.velocity();
        let s = &self.state;
        let x0 = X {
            p: s.position_ned_m,
            v: s.velocity_ned_m_s,
            q: *s.attitude.quaternion(),
            w: s.rate_frd_rad_s,
            r: s.rotor_speed,
        };
        let (k1, loads) = self.derivative(&x0, &u, &wind);
        let (k2, _) = self.derivative(&x0.plus(&k1, 0.5 * dt, n), &u, &wind);
        let (k3, _) = self.derivative(&x0.plus(&k2, 0.5 * dt, n), &u, &wind);
        let (k4, _) = self.derivative(&x0.plus(&k3, dt, n), &u, &wind);
        let mut x = x0;
        let sixth = dt / 6.0;
        x.p += (k1.p + (k2.p + k3.p) * 2.0 + k4.p) * sixth;
        x.v += (k1.v + (k2.v + k3.v) * 2.0 + k4.v) * sixth;
        x.q += (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * sixth;
        x.w += (k1.w + (k2.w + k3.w) * 2.0 + k4.w) * sixth;
        for i in 0..n {
            x.r[i] =
                (x.r[i] + (k1.r[i] + 2.0 * (k2.r[i] + k3.r[i]) + k4.r[i]) * sixth).clamp(0.0, 1.0);
        }
        if let Some((axis, p0)) = self.rig {
            // Hold the constraint exactly rather than letting round-off drift it.
            x.p = p0;
            x.v = Vector3::zeros();
            let k = axis.index();
            let mut w = Vector3::zeros();
            w[k] = x.w[k];
            x.w = w;
        }
        self.state = BodyState {
            position_ned_m: x.p,
            velocity_ned_m_s: x.v,
            attitude: UnitQuaternion::from_quaternion(x.q),
            rate_frd_rad_s: x.w,
            rotor_speed: x.r,
        };
        self.last_loads = loads;
        self.time_s += dt;
        self.wind.advance(dt);
    }

    /// The loads at the current state with the given commands (for the accelerometer model).
    pub fn loads_now(&self, commands: &[f64]) -> Loads {
        let n = self.airframe.rotors.len();
        let mut u = [0.0; MAX_ROTORS];
        for (ui, c) in u.iter_mut().zip(commands.iter()).take(n) {
            *ui = c.clamp(0.0, 1.0);
        }
        let s = &self.state;
        let x = X {
            p: s.position_ned_m,
            v: s.velocity_ned_m_s,
            q: *s.attitude.quaternion(),
            w: s.rate_frd_rad_s,
            r: s.rotor_speed,
        };
        self.derivative(&x, &u, &self.wind.velocity()).1
    }

    fn derivative(&self, x: &X, u: &[f64; MAX_ROTORS], wind: &Vector3<f64>) -> (X, Loads) {
        let af = &self.airframe;
        let n = af.rotors.len();
        let q = UnitQuaternion::new_normalize(x.q);
        let rot = q.to_rotation_matrix();
        let mut force_b = Vector3::zeros();
        let mut moment_b = Vector3::zeros();
        let mut dr = [0.0; MAX_ROTORS];
        for (i, rotor) in af.rotors.iter().enumerate() {
            let w = x.r[i].clamp(0.0, 1.0);
            dr[i] = (u[i] - x.r[i]) / rotor.time_constant_s;
            let thrust = rotor.max_thrust_n * w * w;
            let f = rotor.axis * thrust;
            force_b += f;
            moment_b +=
                rotor.position_from_cog_m.cross(&f) - rotor.axis * (rotor.km_signed_m * thrust);
        }
        // Parcel drag on the air-relative velocity of the centre of pressure.
        let env = &self.env;
        if env.air_density_kg_m3 > 0.0 || env.linear_drag_n_s_m3 > 0.0 {
            let cp = af.centre_of_pressure_from_cog_m;
            let v_air_b = rot.transpose() * (x.v - wind) + x.w.cross(&cp);
            let half_rho_cd = 0.5 * env.air_density_kg_m3 * env.drag_coefficient;
            let mut drag = Vector3::zeros();
            for i in 0..3 {
                let a = af.face_area_m2[i];
                let vi = v_air_b[i];
                drag[i] = -a * (env.linear_drag_n_s_m3 * vi + half_rho_cd * vi.abs() * vi);
            }
            force_b += drag;
            moment_b += cp.cross(&drag);
        }
        let mut force_w = rot * force_b;
        // Ground contact at the parcel's bottom corners.
        if let Some(g) = env
            .ground
            .as_ref()
            .filter(|_| x.p.z + af.contact_radius_m > 0.0)
        {
            for c in &af.contact_points_from_cog_m {
                let r_w = rot * c;
                let depth = x.p.z + r_w.z;
                if depth <= 0.0 {
                    continue;
                }
                let v_pt = x.v + rot * x.w.cross(c);
                let normal = (-(self.contact_k * depth) - self.contact_c * v_pt.z).min(0.0);
                let v_t = Vector3::new(v_pt.x, v_pt.y, 0.0);
                let mut friction = -v_t * (4.0 * self.contact_c);
                let cap = g.friction_coefficient * -normal;
                let fnorm = friction.norm();
                if fnorm > cap && fnorm > 0.0 {
                    friction *= cap / fnorm;
                }
                let f_w = Vector3::new(friction.x, friction.y, normal);
                force_w += f_w;
                moment_b += rot.transpose() * r_w.cross(&f_w);
            }
        }
        let specific_force_b = rot.transpose() * force_w / af.mass_kg;
        let loads = Loads {
            specific_force_frd_m_s2: specific_force_b,
            moment_frd_n_m: moment_b,
        };

        let (dp, dv, dw) = match self.rig {
            Some((axis, _)) => {
                let k = axis.index();
                let mut dw = Vector3::zeros();
                dw[k] = moment_b[k] / af.inertia_kg_m2[(k, k)];
                (Vector3::zeros(), Vector3::zeros(), dw)
            }
            None => {
                let dv = force_w / af.mass_kg + Vector3::new(0.0, 0.0, env.gravity_m_s2);
                let jw = af.inertia_kg_m2 * x.w;
                let dw = af.inertia_inv * (moment_b - x.w.cross(&jw));
                (x.v, dv, dw)
            }
        };
        let dq = x.q * Quaternion::new(0.0, x.w.x, x.w.y, x.w.z) * 0.5;
        let _ = n;
        (
            X {
                p: dp,
                v: dv,
                q: dq,
                w: dw,
                r: dr,
            },
            loads,
        )
    }
}
