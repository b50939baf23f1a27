//! Attitude as a quaternion, by hand: Rerun has no nalgebra conversion, and one formula is
//! lighter than a dependency edge for it.

/// The rotation body → NED of MAVLink's ATTITUDE angles (roll about x, pitch about y, yaw about
/// z, applied z-y-x as in aerospace convention), as `[x, y, z, w]` (Rerun's order).
pub fn quaternion_from_euler(roll_rad: f32, pitch_rad: f32, yaw_rad: f32) -> [f32; 4] {
    let (sr, cr) = (0.5 * roll_rad).sin_cos();
    let (sp, cp) = (0.5 * pitch_rad).sin_cos();
    let (sy, cy) = (0.5 * yaw_rad).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rotates `v` by the unit quaternion `q = [x, y, z, w]`.
    fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
        let [x, y, z, w] = q;
        // v' = v + 2w (u × v) + 2 u × (u × v), u = (x, y, z).
        let u = [x, y, z];
        let cross = |a: [f32; 3], b: [f32; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let t = cross(u, v);
        let t2 = cross(u, t);
        [
            v[0] + 2.0 * (w * t[0] + t2[0]),
            v[1] + 2.0 * (w * t[1] + t2[1]),
            v[2] + 2.0 * (w * t[2] + t2[2]),
        ]
    }

    fn close(a: [f32; 3], b: [f32; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    #[test]
    fn zero_angles_are_the_identity() {
        assert_eq!(quaternion_from_euler(0.0, 0.0, 0.0), [0.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn a_yaw_of_ninety_degrees_points_the_nose_east() {
        let q = quaternion_from_euler(0.0, 0.0, std::f32::consts::FRAC_PI_2);
        assert!(
            close(rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]),
            "nose (body x) → east"
        );
    }

    #[test]
    fn a_positive_pitch_raises_the_nose() {
        // NED: up is -z; pitching nose-up by 90° turns body x to -z.
        let q = quaternion_from_euler(0.0, std::f32::consts::FRAC_PI_2, 0.0);
        assert!(close(rotate(q, [1.0, 0.0, 0.0]), [0.0, 0.0, -1.0]));
    }

    #[test]
    fn a_positive_roll_drops_the_right_wing() {
        // Body y (right wing) rolls down to +z in NED.
        let q = quaternion_from_euler(std::f32::consts::FRAC_PI_2, 0.0, 0.0);
        assert!(close(rotate(q, [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0]));
    }

    #[test]
    fn yaw_is_applied_after_pitch() {
        // Pitch 45° and yaw 90°: the nose points east and 45° up, as z-y-x order gives.
        let h = std::f32::consts::FRAC_PI_4;
        let q = quaternion_from_euler(0.0, h, 2.0 * h);
        let s = h.sin();
        assert!(close(rotate(q, [1.0, 0.0, 0.0]), [0.0, s, -s]));
        let norm: f32 = q.iter().map(|c| c * c).sum();
        assert!((norm - 1.0).abs() < 1e-6, "unit quaternion");
    }
}
