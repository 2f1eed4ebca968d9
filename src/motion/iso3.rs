//! Rigid transforms in 3-D, shared by the inputs (extrinsics), the trajectory and the
//! compensation.

/// Rigid transform `p ↦ r·p + t` (row-major rotation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iso3 {
    pub r: [[f64; 3]; 3],
    pub t: [f64; 3],
}

impl Iso3 {
    pub const IDENTITY: Iso3 = Iso3 {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        t: [0.0; 3],
    };

    /// R = Rz(yaw)·Ry(pitch)·Rx(roll) (fixed axes x, y, z; REP 103), then translation.
    pub fn from_rpy(roll: f64, pitch: f64, yaw: f64, t: [f64; 3]) -> Iso3 {
        let (sr, cr) = roll.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let (sy, cy) = yaw.sin_cos();
        Iso3 {
            r: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            t,
        }
    }

    /// From a unit quaternion (x, y, z, w).
    pub fn from_quat(q: [f64; 4], t: [f64; 3]) -> Iso3 {
        let [x, y, z, w] = q;
        Iso3 {
            r: [
                [
                    1.0 - 2.0 * (y * y + z * z),
                    2.0 * (x * y - z * w),
                    2.0 * (x * z + y * w),
                ],
                [
                    2.0 * (x * y + z * w),
                    1.0 - 2.0 * (x * x + z * z),
                    2.0 * (y * z - x * w),
                ],
                [
                    2.0 * (x * z - y * w),
                    2.0 * (y * z + x * w),
                    1.0 - 2.0 * (x * x + y * y),
                ],
            ],
            t,
        }
    }

    /// Roll, pitch, yaw of the rotation (inverse of [`Iso3::from_rpy`]).
    pub fn rpy(&self) -> [f64; 3] {
        let r = &self.r;
        [
            r[2][1].atan2(r[2][2]),
            (-r[2][0]).clamp(-1.0, 1.0).asin(),
            r[1][0].atan2(r[0][0]),
        ]
    }

    /// Unit quaternion (x, y, z, w), w ≥ 0.
    pub fn quaternion(&self) -> [f64; 4] {
        let r = &self.r;
        let tr = r[0][0] + r[1][1] + r[2][2];
        let q = if tr > 0.0 {
            let s = (tr + 1.0).sqrt() * 2.0;
            [
                (r[2][1] - r[1][2]) / s,
                (r[0][2] - r[2][0]) / s,
                (r[1][0] - r[0][1]) / s,
                0.25 * s,
            ]
        } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
            let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
            [
                0.25 * s,
                (r[0][1] + r[1][0]) / s,
                (r[0][2] + r[2][0]) / s,
                (r[2][1] - r[1][2]) / s,
            ]
        } else if r[1][1] > r[2][2] {
            let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
            [
                (r[0][1] + r[1][0]) / s,
                0.25 * s,
                (r[1][2] + r[2][1]) / s,
                (r[0][2] - r[2][0]) / s,
            ]
        } else {
            let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
            [
                (r[0][2] + r[2][0]) / s,
                (r[1][2] + r[2][1]) / s,
                0.25 * s,
                (r[1][0] - r[0][1]) / s,
            ]
        };
        if q[3] < 0.0 {
            q.map(|v| -v)
        } else {
            q
        }
    }

    #[inline]
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
        ]
    }

    #[inline]
    pub fn apply(&self, v: [f64; 3]) -> [f64; 3] {
        let q = self.rotate(v);
        [q[0] + self.t[0], q[1] + self.t[1], q[2] + self.t[2]]
    }

    /// `self ∘ o` (apply `o` first).
    pub fn compose(&self, o: &Iso3) -> Iso3 {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = (0..3).map(|k| self.r[i][k] * o.r[k][j]).sum();
            }
        }
        Iso3 {
            r,
            t: self.apply(o.t),
        }
    }

    pub fn inverse(&self) -> Iso3 {
        let r = &self.r;
        let rt = [
            [r[0][0], r[1][0], r[2][0]],
            [r[0][1], r[1][1], r[2][1]],
            [r[0][2], r[1][2], r[2][2]],
        ];
        let inv = Iso3 { r: rt, t: [0.0; 3] };
        let t = inv.rotate(self.t);
        Iso3 {
            r: rt,
            t: [-t[0], -t[1], -t[2]],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_round_trips_and_inverse_is_inverse() {
        for (r, p, y) in [
            (0.1, -0.2, 3.0),
            (0.0, 0.0, -3.1),
            (1.0, 0.5, 0.2),
            (3.0, 0.1, 0.0),
        ] {
            let a = Iso3::from_rpy(r, p, y, [1.0, -2.0, 0.5]);
            let b = Iso3::from_quat(a.quaternion(), a.t);
            let rpy = b.rpy();
            for k in 0..3 {
                for j in 0..3 {
                    assert!((a.r[k][j] - b.r[k][j]).abs() < 1e-12);
                }
            }
            assert!((rpy[0] - r).abs() < 1e-9 && (rpy[1] - p).abs() < 1e-9);
            let id = a.compose(&a.inverse());
            let v = id.apply([3.0, 4.0, 5.0]);
            assert!((v[0] - 3.0).abs() < 1e-12 && (v[2] - 5.0).abs() < 1e-12);
        }
    }
}
