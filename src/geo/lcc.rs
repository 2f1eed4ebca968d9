//! Lambert conformal conic on the ellipsoid, one or two standard parallels (EPSG methods 9801
//! and 9802, PROJ `lcc`), closed form forward; the inverse solves the isometric latitude with the
//! same Newton iteration as the transverse Mercator, to rounding (PROJ iterates to 1e-10 rad).
//!
//! Angles are radians; longitudes are relative to the central meridian.

use std::f64::consts::FRAC_PI_2;

use super::datum::Ellipsoid;
use super::tmerc::tauf;

const EPS10: f64 = 1e-10;

/// t = exp(−ψ), ψ the isometric latitude (Snyder's t, PROJ's `pj_tsfn`).
fn tsfn(lat: f64, e: f64) -> f64 {
    (-(lat.tan().asinh() - e * (e * lat.sin()).atanh())).exp()
}

/// m = cos φ / √(1 − e² sin² φ).
fn msfn(lat: f64, es: f64) -> f64 {
    let s = lat.sin();
    lat.cos() / (1.0 - es * s * s).sqrt()
}

#[derive(Debug, Clone)]
pub(crate) struct LambertConic {
    e: f64,
    /// Cone constant.
    n: f64,
    /// a · k0 · F.
    c: f64,
    /// a · k0 · ρ0.
    rho0: f64,
    x0: f64,
    y0: f64,
}

impl LambertConic {
    /// `lat0`, `lat1`, `lat2` radians (lat1 = lat2 for the one-parallel form), `k0` > 0,
    /// `x0`/`y0` metres.
    pub fn new(
        ell: Ellipsoid,
        lat0: f64,
        lat1: f64,
        lat2: f64,
        k0: f64,
        x0: f64,
        y0: f64,
    ) -> Result<LambertConic, String> {
        let (e, es) = (ell.e(), ell.es());
        if (lat1 + lat2).abs() < EPS10 {
            return Err("standard parallels symmetric about the equator (a cylinder)".into());
        }
        if lat1.abs() > FRAC_PI_2 - EPS10 || lat2.abs() > FRAC_PI_2 - EPS10 {
            return Err("standard parallel at a pole".into());
        }
        let (m1, t1) = (msfn(lat1, es), tsfn(lat1, e));
        let n = if (lat1 - lat2).abs() >= EPS10 {
            (m1 / msfn(lat2, es)).ln() / (t1 / tsfn(lat2, e)).ln()
        } else {
            lat1.sin()
        };
        if n.abs() < EPS10 {
            return Err("cone constant 0 (standard parallel on the equator)".into());
        }
        let f = m1 * t1.powf(-n) / n;
        let rho0 = if (lat0.abs() - FRAC_PI_2).abs() < EPS10 {
            0.0
        } else {
            f * tsfn(lat0, e).powf(n)
        };
        let ak = ell.a * k0;
        Ok(LambertConic {
            e,
            n,
            c: ak * f,
            rho0: ak * rho0,
            x0,
            y0,
        })
    }

    /// (lat, dlon) radians → (x, y) metres.
    pub fn forward(&self, lat: f64, dlon: f64) -> Result<(f64, f64), String> {
        let rho = if (lat.abs() - FRAC_PI_2).abs() < EPS10 {
            if lat * self.n <= 0.0 {
                return Err("the pole opposite the cone's apex is at infinity".into());
            }
            0.0
        } else {
            self.c * tsfn(lat, self.e).powf(self.n)
        };
        let (s, c) = (dlon * self.n).sin_cos();
        Ok((self.x0 + rho * s, self.y0 + self.rho0 - rho * c))
    }

    /// (x, y) metres → (lat, dlon) radians.
    pub fn inverse(&self, x: f64, y: f64) -> (f64, f64) {
        let (mut x, mut y) = (x - self.x0, self.rho0 - (y - self.y0));
        let mut rho = x.hypot(y);
        if rho == 0.0 {
            return (FRAC_PI_2.copysign(self.n), 0.0);
        }
        if self.n < 0.0 {
            rho = -rho;
            x = -x;
            y = -y;
        }
        let t = (rho / self.c).powf(1.0 / self.n);
        // ψ = −ln t; tan χ = sinh ψ; then the geodetic latitude from the conformal one.
        let lat = tauf((-t.ln()).sinh(), self.e).atan();
        (lat, x.atan2(y) / self.n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambert93_reference_point() {
        // EPSG:2154 (48.7 N, 2.2 E) → 641125.6059, 6844726.5973 (cs2cs, PROJ 9.1.1).
        let grs80 = Ellipsoid {
            a: 6_378_137.0,
            f: 1.0 / 298.257_222_101,
        };
        let r = f64::to_radians;
        let l = LambertConic::new(
            grs80,
            r(46.5),
            r(49.0),
            r(44.0),
            1.0,
            700_000.0,
            6_600_000.0,
        )
        .unwrap();
        let (x, y) = l.forward(r(48.7), r(2.2 - 3.0)).unwrap();
        assert!((x - 641125.6059).abs() < 1e-4 && (y - 6844726.5973).abs() < 1e-4);
        let (lat, dl) = l.inverse(x, y);
        assert!((lat.to_degrees() - 48.7).abs() < 1e-12 && (dl.to_degrees() + 0.8).abs() < 1e-12);
        assert!(l.forward(r(-90.0), 0.0).is_err());
        assert!(LambertConic::new(grs80, 0.0, r(10.0), r(-10.0), 1.0, 0.0, 0.0).is_err());
    }
}
