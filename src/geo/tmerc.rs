//! Transverse Mercator on the ellipsoid by Krüger's series to sixth order in the third
//! flattening n, in the form of C. F. F. Karney, "Transverse Mercator with an accuracy of a few
//! nanometers", J. Geodesy 85 (2011) 475–485: conformal latitude exactly (Newton for its inverse),
//! then the series in the complex plane, summed by Clenshaw. Within 3 900 km of the central meridian
//! the truncation error is under 5 nm; PROJ's default `tmerc`/`utm` (Poder/Engsager) evaluates the
//! same series, so both agree far below a millimetre.
//!
//! Angles are radians here; longitudes are relative to the central meridian.

use super::datum::Ellipsoid;

/// Karney (2011) eq. 35: α_j as polynomials in n, coefficients of n^j..n^6.
fn alpha(n: f64) -> [f64; 6] {
    let p = [n, n * n, n.powi(3), n.powi(4), n.powi(5), n.powi(6)];
    [
        p[0] / 2.0 - 2.0 * p[1] / 3.0 + 5.0 * p[2] / 16.0 + 41.0 * p[3] / 180.0
            - 127.0 * p[4] / 288.0
            + 7891.0 * p[5] / 37800.0,
        13.0 * p[1] / 48.0 - 3.0 * p[2] / 5.0 + 557.0 * p[3] / 1440.0 + 281.0 * p[4] / 630.0
            - 1983433.0 * p[5] / 1935360.0,
        61.0 * p[2] / 240.0 - 103.0 * p[3] / 140.0
            + 15061.0 * p[4] / 26880.0
            + 167603.0 * p[5] / 181440.0,
        49561.0 * p[3] / 161280.0 - 179.0 * p[4] / 168.0 + 6601661.0 * p[5] / 7257600.0,
        34729.0 * p[4] / 80640.0 - 3418889.0 * p[5] / 1995840.0,
        212378941.0 * p[5] / 319334400.0,
    ]
}

/// Karney (2011) eq. 36: β_j.
fn beta(n: f64) -> [f64; 6] {
    let p = [n, n * n, n.powi(3), n.powi(4), n.powi(5), n.powi(6)];
    [
        p[0] / 2.0 - 2.0 * p[1] / 3.0 + 37.0 * p[2] / 96.0 - p[3] / 360.0 - 81.0 * p[4] / 512.0
            + 96199.0 * p[5] / 604800.0,
        p[1] / 48.0 + p[2] / 15.0 - 437.0 * p[3] / 1440.0 + 46.0 * p[4] / 105.0
            - 1118711.0 * p[5] / 3870720.0,
        17.0 * p[2] / 480.0 - 37.0 * p[3] / 840.0 - 209.0 * p[4] / 4480.0 + 5569.0 * p[5] / 90720.0,
        4397.0 * p[3] / 161280.0 - 11.0 * p[4] / 504.0 - 830251.0 * p[5] / 7257600.0,
        4583.0 * p[4] / 161280.0 - 108847.0 * p[5] / 3991680.0,
        20648693.0 * p[5] / 638668800.0,
    ]
}

/// tan of the conformal latitude from tan of the geodetic latitude (Karney 2011 eq. 7–9).
pub(crate) fn taupf(tau: f64, e: f64) -> f64 {
    let tau1 = 1.0_f64.hypot(tau);
    let sig = (e * (e * tau / tau1).atanh()).sinh();
    tau * 1.0_f64.hypot(sig) - sig * tau1
}

/// Inverse of [`taupf`] by Newton's method (Karney 2011 eq. 19–21), converged to rounding.
pub(crate) fn tauf(taup: f64, e: f64) -> f64 {
    let e2m = 1.0 - e * e;
    let tol = 0.1 * f64::EPSILON.sqrt() * taup.abs().max(1.0);
    let mut tau = taup / e2m;
    for _ in 0..10 {
        let taupa = taupf(tau, e);
        let dtau = (taup - taupa) * (1.0 + e2m * tau * tau)
            / (e2m * 1.0_f64.hypot(tau) * 1.0_f64.hypot(taupa));
        tau += dtau;
        if dtau.abs() < tol {
            break;
        }
    }
    tau
}

/// PROJ's limit on the (normalised) distance from the central meridian, |η| ≤ 2.623395162778.
const ETA_MAX: f64 = 2.623_395_162_778;

/// Complex number (re, im).
#[derive(Clone, Copy)]
struct C(f64, f64);

impl C {
    fn mul(self, o: C) -> C {
        C(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
}

/// Σ_{j=1..6} c_j sin(2jζ) for complex ζ = ξ + iη, by Clenshaw's recurrence.
fn clenshaw_sin(c: &[f64; 6], xi: f64, eta: f64) -> C {
    let (s2, c2) = (2.0 * xi).sin_cos();
    let (sh2, ch2) = ((2.0 * eta).sinh(), (2.0 * eta).cosh());
    let sin2z = C(s2 * ch2, c2 * sh2);
    let two_cos2z = C(2.0 * c2 * ch2, -2.0 * s2 * sh2);
    let (mut b1, mut b2) = (C(0.0, 0.0), C(0.0, 0.0));
    for &cj in c.iter().rev() {
        let t = two_cos2z.mul(b1);
        let b0 = C(t.0 - b2.0 + cj, t.1 - b2.1);
        b2 = b1;
        b1 = b0;
    }
    b1.mul(sin2z)
}

/// A transverse Mercator projection (ellipsoid, central meridian, origin latitude, scale,
/// false easting/northing).
#[derive(Debug, Clone)]
pub(crate) struct TransverseMercator {
    e: f64,
    /// Scale on the central meridian × rectifying radius A.
    k0_a: f64,
    x0: f64,
    y0: f64,
    alpha: [f64; 6],
    beta: [f64; 6],
    /// ξ of the origin (latitude lat0 on the central meridian).
    xi0: f64,
}

impl TransverseMercator {
    /// `lat0` in radians, `k0` > 0, `x0`/`y0` in metres.
    pub fn new(ell: Ellipsoid, lat0: f64, k0: f64, x0: f64, y0: f64) -> TransverseMercator {
        let n = ell.f / (2.0 - ell.f);
        let n2 = n * n;
        let a_rect = ell.a / (1.0 + n) * (1.0 + n2 / 4.0 + n2 * n2 / 64.0 + n2 * n2 * n2 / 256.0);
        let mut t = TransverseMercator {
            e: ell.e(),
            k0_a: k0 * a_rect,
            x0,
            y0,
            alpha: alpha(n),
            beta: beta(n),
            xi0: 0.0,
        };
        let chi0 = taupf(lat0.tan(), t.e).atan();
        t.xi0 = chi0 + clenshaw_sin(&t.alpha, chi0, 0.0).0;
        t
    }

    /// (lat, dlon) radians → (x, y) metres. As PROJ, points up to |η'| = 2.623395162778 from the
    /// central meridian (about 80° of longitude on the equator, the far side included) project;
    /// farther ones are errors.
    pub fn forward(&self, lat: f64, dlon: f64) -> Result<(f64, f64), String> {
        let taup = taupf(lat.tan(), self.e);
        let (sl, cl) = dlon.sin_cos();
        let xip = taup.atan2(cl);
        let etap = (sl / taup.hypot(cl)).asinh();
        if etap.is_nan() || etap.abs() > ETA_MAX {
            return Err(format!(
                "{:.6}° of longitude from the central meridian is too far for the transverse \
                 Mercator",
                dlon.to_degrees().abs()
            ));
        }
        let s = clenshaw_sin(&self.alpha, xip, etap);
        let (xi, eta) = (xip + s.0, etap + s.1);
        Ok((
            self.x0 + self.k0_a * eta,
            self.y0 + self.k0_a * (xi - self.xi0),
        ))
    }

    /// (x, y) metres → (lat, dlon) radians; as PROJ, an error beyond |η| = 2.623395162778.
    pub fn inverse(&self, x: f64, y: f64) -> Result<(f64, f64), String> {
        let xi = (y - self.y0) / self.k0_a + self.xi0;
        let eta = (x - self.x0) / self.k0_a;
        if eta.is_nan() || eta.abs() > ETA_MAX {
            return Err(format!(
                "easting {x} m is too far from the central meridian for the transverse Mercator"
            ));
        }
        let s = clenshaw_sin(&self.beta, xi, eta);
        let (xip, etap) = (xi - s.0, eta - s.1);
        let (sx, cx) = xip.sin_cos();
        let she = etap.sinh();
        let taup = sx / she.hypot(cx);
        let lat = tauf(taup, self.e).atan();
        let dlon = she.atan2(cx);
        Ok((lat, dlon))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conformal_latitude_inverts() {
        let e = Ellipsoid::WGS84.e();
        for lat in [-89.0, -30.0, 0.0, 1e-9, 45.0, 80.0, 89.9999] {
            let tau = f64::to_radians(lat).tan();
            let back = tauf(taupf(tau, e), e);
            assert!(
                ((back.atan() - tau.atan()) / 1e-15).abs() < 10.0,
                "{lat} {back} {tau}"
            );
        }
    }

    #[test]
    fn utm_forward_inverse() {
        // UTM 31N: published value of (48.7 N, 2.2 E) is E 441135.6058, N 5394415.8190 (cs2cs).
        let t = TransverseMercator::new(Ellipsoid::WGS84, 0.0, 0.9996, 500_000.0, 0.0);
        let (x, y) = t
            .forward(48.7_f64.to_radians(), (2.2_f64 - 3.0).to_radians())
            .unwrap();
        assert!((x - 441135.6058).abs() < 1e-4 && (y - 5394415.8190).abs() < 1e-4);
        let (lat, dl) = t.inverse(x, y).unwrap();
        assert!((lat.to_degrees() - 48.7).abs() < 1e-12);
        assert!((dl.to_degrees() + 0.8).abs() < 1e-12);
        assert!(t.forward(0.0, 1.6).is_err());
        assert!(t.inverse(500_000.0 + 2.7 * 6_367_449.0, 0.0).is_err());
        // The far side (more than 90° from the central meridian) projects, as in PROJ.
        let (x, y) = t.forward(1.4, 2.5).unwrap();
        let (lat, dl) = t.inverse(x, y).unwrap();
        assert!(
            (lat - 1.4).abs() < 1e-12 && (dl - 2.5).abs() < 1e-12,
            "{lat} {dl}"
        );
        // Sphere (n = 0): the series vanish and the projection is the exact spherical one.
        let s = TransverseMercator::new(Ellipsoid { a: 1.0, f: 0.0 }, 0.0, 1.0, 0.0, 0.0);
        let (x, y) = s.forward(0.3, 0.4).unwrap();
        let b = 0.3_f64.cos() * 0.4_f64.sin();
        assert!((x - b.atanh()).abs() < 1e-15);
        assert!((y - 0.3_f64.tan().atan2(0.4_f64.cos())).abs() < 1e-15);
    }
}
