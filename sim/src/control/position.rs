//! PX4's multicopter position controller (`PositionControl`, v1.14): position P → velocity PID
//! (D on the filtered velocity derivative) → acceleration → thrust vector with tilt limit, hover
//! thrust scaling, vertical priority with a horizontal margin, and anti-windup (vertical clamp,
//! horizontal tracking anti-reset-windup). Setpoint fields that are NaN are unused, as in PX4's
//! `trajectory_setpoint`; then [`thrust_to_attitude`] turns the thrust vector and yaw into an
//! attitude setpoint (`ControlMath::thrustToAttitude`).
//!
//! Known limits: no hover-thrust estimator (`MPC_USE_HTE`): the vertical integrator absorbs a
//! wrong `MPC_THR_HOVER`, within its ±g limit, as on PX4 with the estimator off.

use crate::math::ONE_G;
use crate::params::ParamStore;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

/// A PX4 `trajectory_setpoint`: NaN fields are not controlled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySetpoint {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    pub acceleration_ned_m_s2: Vector3<f64>,
    pub yaw_rad: f64,
    pub yawspeed_rad_s: f64,
}

impl TrajectorySetpoint {
    pub fn unset() -> Self {
        let nan = Vector3::repeat(f64::NAN);
        Self {
            position_ned_m: nan,
            velocity_ned_m_s: nan,
            acceleration_ned_m_s2: nan,
            yaw_rad: f64::NAN,
            yawspeed_rad_s: f64::NAN,
        }
    }

    pub fn position(p: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            position_ned_m: p,
            yaw_rad,
            ..Self::unset()
        }
    }

    pub fn velocity(v: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            velocity_ned_m_s: v,
            yaw_rad,
            ..Self::unset()
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionGains {
    pub pos_p: Vector3<f64>,
    pub vel_p: Vector3<f64>,
    pub vel_i: Vector3<f64>,
    pub vel_d: Vector3<f64>,
    pub hover_thrust: f64,
    pub thr_min: f64,
    pub thr_max: f64,
    pub thr_xy_margin: f64,
    pub tilt_max_rad: f64,
    pub vel_max_xy: f64,
    pub vel_max_up: f64,
    pub vel_max_down: f64,
}

impl PositionGains {
    pub fn from_params(p: &ParamStore) -> Self {
        let xy = |n: &str, z: &str| Vector3::new(p.f(n), p.f(n), p.f(z));
        Self {
            pos_p: xy("MPC_XY_P", "MPC_Z_P"),
            vel_p: xy("MPC_XY_VEL_P_ACC", "MPC_Z_VEL_P_ACC"),
            vel_i: xy("MPC_XY_VEL_I_ACC", "MPC_Z_VEL_I_ACC"),
            vel_d: xy("MPC_XY_VEL_D_ACC", "MPC_Z_VEL_D_ACC"),
            hover_thrust: p.f("MPC_THR_HOVER"),
            // PositionControl::setThrustLimits keeps a minimum so the attitude can be inferred.
            thr_min: p.f("MPC_THR_MIN").max(10e-4),
            thr_max: p.f("MPC_THR_MAX"),
            thr_xy_margin: p.f("MPC_THR_XY_MARG"),
            tilt_max_rad: p.f("MPC_TILTMAX_AIR").to_radians(),
            vel_max_xy: p.f("MPC_XY_VEL_MAX"),
            vel_max_up: p.f("MPC_Z_VEL_MAX_UP"),
            vel_max_down: p.f("MPC_Z_VEL_MAX_DN"),
        }
    }
}

fn add_if_not_nan(sp: &mut f64, add: f64) {
    if sp.is_finite() && add.is_finite() {
        *sp += add;
    } else if !sp.is_finite() {
        *sp = add;
    }
}

fn zero_if_nan(v: &mut Vector3<f64>) {
    for x in v.iter_mut() {
        if !x.is_finite() {
            *x = 0.0;
        }
    }
}

/// `ControlMath::constrainXY`: v0 + v1 limited to `max`, keeping v0 first.
fn constrain_xy(v0: Vector2<f64>, v1: Vector2<f64>, max: f64) -> Vector2<f64> {
    let sum = v0 + v1;
    if sum.norm() <= max {
        sum
    } else if v0.norm() >= max || (v1 - v0).norm() < 0.001 {
        v0.normalize() * max
    } else if v0.norm() < 0.001 {
        v1.normalize() * max
    } else {
        let u1 = v1.normalize();
        let m = u1.dot(&v0);
        let c = v0.dot(&v0) - max * max;
        v0 + u1 * (-m + (m * m - c).sqrt())
    }
}

/// `ControlMath::limitTilt` against world up (NED (0, 0, 1) is "body z down").
fn limit_tilt(body_unit: Vector3<f64>, max_angle: f64) -> Vector3<f64> {
    let world = Vector3::z();
    let dot = body_unit.dot(&world).clamp(-1.0, 1.0);
    let angle = dot.acos().min(max_angle);
    let mut rejection = body_unit - world * dot;
    if rejection.norm_squared() < f32::EPSILON as f64 {
        rejection.x = 1.0;
    }
    world * angle.cos() + rejection.normalize() * angle.sin()
}

/// `ControlMath::bodyzToAttitude` / `thrustToAttitude`: attitude whose body z is opposite the
/// thrust vector with the heading `yaw`; and the collective thrust magnitude.
pub fn thrust_to_attitude(thr_sp: Vector3<f64>, yaw: f64) -> (UnitQuaternion<f64>, f64) {
    let mut body_z = -thr_sp;
    if body_z.norm_squared() < f32::EPSILON as f64 {
        body_z.z = 1.0;
    }
    body_z = body_z.normalize();
    let y_c = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let mut body_x = y_c.cross(&body_z);
    if body_z.z < 0.0 {
        body_x = -body_x;
    }
    if body_z.z.abs() < 1e-6 {
        body_x = Vector3::z();
    }
    body_x = body_x.normalize();
    let body_y = body_z.cross(&body_x);
    let r = Matrix3::from_columns(&[body_x, body_y, body_z]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    (q, thr_sp.norm())
}

#[derive(Debug, Clone)]
pub struct PositionController {
    pub gains: PositionGains,
    vel_int: Vector3<f64>,
}

/// The controller's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionOutput {
    /// Normalised thrust vector, NED.
    pub thrust_ned: Vector3<f64>,
    pub yaw_sp_rad: f64,
    pub yawspeed_sp_rad_s: f64,
    pub velocity_sp_ned_m_s: Vector3<f64>,
}

impl PositionController {
    pub fn new(gains: PositionGains) -> Self {
        Self {
            gains,
            vel_int: Vector3::zeros(),
        }
    }

    pub fn reset_integral(&mut self) {
        self.vel_int = Vector3::zeros();
    }

    pub fn integral(&self) -> Vector3<f64> {
        self.vel_int
    }

    /// One update; `None` if the setpoint is not usable (an axis with nothing set, or x/y not in
    /// pairs), as PX4's `_inputValid()`.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        sp: &TrajectorySetpoint,
        pos: Vector3<f64>,
        vel: Vector3<f64>,
        vel_dot: Vector3<f64>,
        yaw: f64,
        dt: f64,
    ) -> Option<PositionOutput> {
        let fin = |v: f64| v.is_finite();
        for i in 0..3 {
            let any = fin(sp.position_ned_m[i])
                || fin(sp.velocity_ned_m_s[i])
                || fin(sp.acceleration_ned_m_s2[i]);
            if !any {
                return None;
            }
        }
        let pairs = [
            sp.position_ned_m,
            sp.velocity_ned_m_s,
            sp.acceleration_ned_m_s2,
        ];
        if pairs.iter().any(|v| fin(v.x) != fin(v.y)) {
            return None;
        }
        let g = self.gains;
        // Position P.
        let mut vel_sp = sp.velocity_ned_m_s;
        let mut vel_sp_pos = (sp.position_ned_m - pos).component_mul(&g.pos_p);
        for i in 0..3 {
            add_if_not_nan(&mut vel_sp[i], vel_sp_pos[i]);
        }
        zero_if_nan(&mut vel_sp_pos);
        let xy = constrain_xy(vel_sp_pos.xy(), (vel_sp - vel_sp_pos).xy(), g.vel_max_xy);
        vel_sp.x = xy.x;
        vel_sp.y = xy.y;
        vel_sp.z = vel_sp.z.clamp(-g.vel_max_up, g.vel_max_down);

        // Velocity PID.
        let mut vel_err = vel_sp - vel;
        let acc_sp_vel =
            vel_err.component_mul(&g.vel_p) + self.vel_int - vel_dot.component_mul(&g.vel_d);
        let mut acc_sp = sp.acceleration_ned_m_s2;
        for i in 0..3 {
            add_if_not_nan(&mut acc_sp[i], acc_sp_vel[i]);
        }
        zero_if_nan(&mut acc_sp);

        // Acceleration → thrust.
        let body_z = limit_tilt(
            Vector3::new(-acc_sp.x, -acc_sp.y, ONE_G).normalize(),
            g.tilt_max_rad,
        );
        let mut collective = acc_sp.z * (g.hover_thrust / ONE_G) - g.hover_thrust;
        collective /= Vector3::z().dot(&body_z);
        collective = collective.min(-g.thr_min);
        let mut thr = body_z * collective;

        // Vertical anti-windup.
        if (thr.z >= -g.thr_min && vel_err.z >= 0.0) || (thr.z <= -g.thr_max && vel_err.z <= 0.0) {
            vel_err.z = 0.0;
        }
        // Vertical priority with a horizontal margin.
        let thr_xy = thr.xy();
        let thr_xy_norm = thr_xy.norm();
        let thr_max2 = g.thr_max * g.thr_max;
        let allocated_xy = thr_xy_norm.min(g.thr_xy_margin);
        let thr_z_max2 = thr_max2 - allocated_xy * allocated_xy;
        thr.z = thr.z.max(-thr_z_max2.max(0.0).sqrt());
        let thr_max_xy2 = thr_max2 - thr.z * thr.z;
        let thr_max_xy = if thr_max_xy2 > 0.0 {
            thr_max_xy2.sqrt()
        } else {
            0.0
        };
        if thr_xy_norm > thr_max_xy {
            let s = thr_max_xy / thr_xy_norm;
            thr.x *= s;
            thr.y *= s;
        }
        // Horizontal tracking anti-reset-windup.
        let acc_produced = thr.xy() * (ONE_G / g.hover_thrust);
        let arw_gain = 2.0 / g.vel_p.x;
        let acc_xy = acc_sp.xy();
        let acc_limited = if acc_xy.norm_squared() > acc_produced.norm_squared() {
            acc_produced
        } else {
            acc_xy
        };
        let corr = (acc_xy - acc_limited) * arw_gain;
        vel_err.x -= corr.x;
        vel_err.y -= corr.y;
        zero_if_nan(&mut vel_err);
        self.vel_int += vel_err.component_mul(&g.vel_i) * dt;
        self.vel_int.z = self.vel_int.z.abs().min(ONE_G) * self.vel_int.z.signum();

        let yawspeed = if sp.yawspeed_rad_s.is_finite() {
            sp.yawspeed_rad_s
        } else {
            0.0
        };
        let yaw_sp = if sp.yaw_rad.is_finite() {
            sp.yaw_rad
        } else {
            yaw
        };
        Some(PositionOutput {
            thrust_ned: thr,
            yaw_sp_rad: yaw_sp,
            yawspeed_sp_rad_s: yawspeed,
            velocity_sp_ned_m_s: vel_sp,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_the_setpoint_the_controller_asks_for_hover_thrust_straight_up() {
        let mut c = PositionController::new(PositionGains::from_params(&ParamStore::new()));
        let sp = TrajectorySetpoint::position(Vector3::new(1.0, 2.0, -3.0), 0.5);
        let out = c
            .update(
                &sp,
                Vector3::new(1.0, 2.0, -3.0),
                Vector3::zeros(),
                Vector3::zeros(),
                0.5,
                0.01,
            )
            .unwrap();
        assert!((out.thrust_ned - Vector3::new(0.0, 0.0, -0.5)).norm() < 1e-12);
        let (q, t) = thrust_to_attitude(out.thrust_ned, out.yaw_sp_rad);
        assert!((t - 0.5).abs() < 1e-12);
        assert!((crate::math::yaw_of(&q) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn tilt_is_limited_to_mpc_tiltmax_air() {
        let mut c = PositionController::new(PositionGains::from_params(&ParamStore::new()));
        let sp = TrajectorySetpoint::position(Vector3::new(100.0, 0.0, 0.0), 0.0);
        let out = c
            .update(
                &sp,
                Vector3::zeros(),
                Vector3::zeros(),
                Vector3::zeros(),
                0.0,
                0.01,
            )
            .unwrap();
        let tilt = (-out.thrust_ned.z / out.thrust_ned.norm()).acos();
        assert!(tilt <= 45f64.to_radians() + 1e-9, "tilt {tilt}");
        assert!(out.thrust_ned.x > 0.0);
    }

    #[test]
    fn a_setpoint_missing_an_axis_is_refused() {
        let mut c = PositionController::new(PositionGains::from_params(&ParamStore::new()));
        let mut sp = TrajectorySetpoint::position(Vector3::new(0.0, 0.0, -1.0), 0.0);
        sp.position_ned_m.y = f64::NAN;
        assert!(
            c.update(
                &sp,
                Vector3::zeros(),
                Vector3::zeros(),
                Vector3::zeros(),
                0.0,
                0.01
            )
            .is_none()
        );
    }
}
