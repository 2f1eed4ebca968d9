//! Ellipsoids, geodetic ↔ geocentric coordinates and the 7-parameter Helmert transformation
//! (position-vector convention, PROJ's `+towgs84`), for the built-in projections.

/// An ellipsoid of revolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Ellipsoid {
    /// Semi-major axis, metres.
    pub a: f64,
    /// Flattening (0 for a sphere).
    pub f: f64,
}

impl Ellipsoid {
    pub const WGS84: Ellipsoid = Ellipsoid {
        a: 6_378_137.0,
        f: 1.0 / 298.257_223_563,
    };

    /// Square of the first eccentricity.
    pub fn es(&self) -> f64 {
        self.f * (2.0 - self.f)
    }

    /// First eccentricity.
    pub fn e(&self) -> f64 {
        self.es().sqrt()
    }

    /// Inverse flattening, 0 for a sphere (the WKT convention).
    pub fn rf(&self) -> f64 {
        if self.f == 0.0 {
            0.0
        } else {
            1.0 / self.f
        }
    }

    /// Geodetic latitude, longitude (radians) and ellipsoidal height (metres) → geocentric
    /// X, Y, Z (metres).
    pub fn cartesian(self, lat: f64, lon: f64, h: f64) -> [f64; 3] {
        let es = self.es();
        let (s, c) = lat.sin_cos();
        let n = self.a / (1.0 - es * s * s).sqrt();
        [
            (n + h) * c * lon.cos(),
            (n + h) * c * lon.sin(),
            (n * (1.0 - es) + h) * s,
        ]
    }

    /// Geocentric X, Y, Z (metres) → geodetic latitude, longitude (radians) and height (metres),
    /// iterated to full double precision (a few steps for points near the surface).
    pub fn geodetic(self, p: [f64; 3]) -> (f64, f64, f64) {
        let es = self.es();
        let [x, y, z] = p;
        let lon = y.atan2(x);
        let r = x.hypot(y);
        if r < 1e-9 * self.a {
            let b = self.a * (1.0 - self.f);
            return (std::f64::consts::FRAC_PI_2.copysign(z), lon, z.abs() - b);
        }
        let mut lat = z.atan2(r * (1.0 - es));
        let mut h = 0.0;
        for _ in 0..30 {
            let (s, c) = lat.sin_cos();
            let w = (1.0 - es * s * s).sqrt();
            let n = self.a / w;
            // Valid at any latitude, unlike r / cos(lat) - n.
            h = r * c + z * s - self.a * w;
            let next = z.atan2(r * (1.0 - es * n / (n + h)));
            let done = (next - lat).abs() < 1e-15;
            lat = next;
            if done {
                break;
            }
        }
        (lat, lon, h)
    }
}

/// A 7-parameter Helmert transformation from a datum to WGS 84 in PROJ's `+towgs84` form:
/// translations (m), rotations (arc seconds), scale difference (ppm), position-vector
/// convention (EPSG method 9606): X_wgs84 = T + (1 + s) · R · X.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Helmert {
    /// The parameters as given (tx, ty, tz, rx, ry, rz, ds).
    pub params: [f64; 7],
    t: [f64; 3],
    /// Rows of the (linearised, as in EPSG 9606 and PROJ) rotation matrix.
    r: [[f64; 3]; 3],
    scale: f64,
}

impl Helmert {
    pub fn new(params: [f64; 7]) -> Helmert {
        let sec = std::f64::consts::PI / (180.0 * 3600.0);
        let [tx, ty, tz, rx, ry, rz, ds] = params;
        let (rx, ry, rz) = (rx * sec, ry * sec, rz * sec);
        Helmert {
            params,
            t: [tx, ty, tz],
            r: [[1.0, -rz, ry], [rz, 1.0, -rx], [-ry, rx, 1.0]],
            scale: 1.0 + ds * 1e-6,
        }
    }

    /// Whether the transformation is the identity (`+towgs84=0,0,0`).
    pub fn is_null(&self) -> bool {
        self.params.iter().all(|&v| v == 0.0)
    }

    /// Datum → WGS 84, geocentric.
    pub fn datum_to_wgs84(&self, p: [f64; 3]) -> [f64; 3] {
        let m = &self.r;
        std::array::from_fn(|i| {
            self.t[i] + self.scale * (m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2])
        })
    }

    /// WGS 84 → datum, geocentric, as PROJ inverts a Helmert: X = Rᵀ · (X_wgs84 − T) / (1 + s).
    /// The linearised R is not orthogonal, so this is not the exact inverse of
    /// [`Helmert::datum_to_wgs84`] (off by |R Rᵀ − I| ≈ 2e-11, 0.1 mm); being PROJ's, it agrees with
    /// PROJ to a few micrometres where the exact inverse would differ by 0.06 mm.
    pub fn wgs84_to_datum(&self, p: [f64; 3]) -> [f64; 3] {
        let q: [f64; 3] = std::array::from_fn(|i| (p[i] - self.t[i]) / self.scale);
        let m = &self.r;
        std::array::from_fn(|i| m[0][i] * q[0] + m[1][i] * q[1] + m[2][i] * q[2])
    }

    /// The exact inverse of [`Helmert::datum_to_wgs84`] (for comparison in tests).
    #[cfg(test)]
    pub fn wgs84_to_datum_exact(&self, p: [f64; 3]) -> [f64; 3] {
        let q: [f64; 3] = std::array::from_fn(|i| (p[i] - self.t[i]) / self.scale);
        solve3(&self.r, q)
    }
}

/// Solve m · x = q by Cramer's rule (m is within 1e-5 of the identity here).
#[cfg(test)]
fn solve3(m: &[[f64; 3]; 3], q: [f64; 3]) -> [f64; 3] {
    let det = |c: &[[f64; 3]; 3]| {
        c[0][0] * (c[1][1] * c[2][2] - c[1][2] * c[2][1])
            - c[0][1] * (c[1][0] * c[2][2] - c[1][2] * c[2][0])
            + c[0][2] * (c[1][0] * c[2][1] - c[1][1] * c[2][0])
    };
    let d = det(m);
    std::array::from_fn(|col| {
        let mut c = *m;
        for (row, v) in c.iter_mut().zip(q) {
            row[col] = v;
        }
        det(&c) / d
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geocentric_round_trip() {
        let airy = Ellipsoid {
            a: 6_377_563.396,
            f: 1.0 / 299.324_964_6,
        };
        for ell in [Ellipsoid::WGS84, airy] {
            for lat in [-89.9, -45.0, 0.0, 10.0, 48.7, 60.0, 89.999] {
                for h in [-100.0, 0.0, 55.5, 3000.0] {
                    let (la, lo, hh) = ell.geodetic(ell.cartesian(f64::to_radians(lat), 0.3, h));
                    assert!((la.to_degrees() - lat).abs() < 1e-12, "{lat} {h} {la}");
                    assert!((lo - 0.3).abs() < 1e-15);
                    assert!((hh - h).abs() < 1e-6, "{lat} {h} {hh}");
                }
            }
        }
    }

    #[test]
    fn helmert_inverse_is_within_a_tenth_of_a_millimetre() {
        let h = Helmert::new([446.448, -125.157, 542.06, 0.15, 0.247, 0.842, -20.489]);
        let p = [3_900_000.0, -200_000.0, 5_000_000.0];
        let exact = h.wgs84_to_datum_exact(h.datum_to_wgs84(p));
        let proj = h.wgs84_to_datum(h.datum_to_wgs84(p));
        for i in 0..3 {
            assert!((exact[i] - p[i]).abs() < 1e-8, "{exact:?}");
            assert!((proj[i] - p[i]).abs() < 1e-4, "{proj:?}");
        }
        assert!(!h.is_null());
        assert!(Helmert::new([0.0; 7]).is_null());
    }
}
