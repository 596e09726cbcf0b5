//! WGS-84 geodetic positions and the local NED frame at an origin: what turns a payload's
//! own GLOBAL_POSITION_INT (latitude, longitude in 1e-7°, altitude in mm) into the NED
//! frame of the vehicle's local origin (its GPS_GLOBAL_ORIGIN), and back for the SITL.
//!
//! Exact through Earth-centred, Earth-fixed (ECEF) coordinates: no flat-Earth error over
//! any distance a tethered load can be from its vehicle. Altitudes are taken as heights
//! over the ellipsoid; MAVLink's are above mean sea level, and the geoid's offset between
//! them is the same at the origin and at a point a few kilometres away (to well under a
//! millimetre), so NED positions come out right.
//!
//! Units: degrees for latitude and longitude, metres otherwise; NED: x north, y east,
//! z down [m].

use nalgebra::{Matrix3, Vector3};

/// WGS-84 semi-major axis [m].
const A: f64 = 6_378_137.0;
/// WGS-84 flattening [-].
const F: f64 = 1.0 / 298.257_223_563;

/// A geodetic position: latitude and longitude [deg], altitude [m].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geodetic {
    /// Latitude, positive north [deg].
    pub lat_deg: f64,
    /// Longitude, positive east [deg].
    pub lon_deg: f64,
    /// Altitude [m] (over the ellipsoid; see the module documentation).
    pub alt_m: f64,
}

fn e2() -> f64 {
    F * (2.0 - F)
}

/// ECEF coordinates of `g` [m].
pub fn ecef(g: &Geodetic) -> Vector3<f64> {
    let (lat, lon) = (g.lat_deg.to_radians(), g.lon_deg.to_radians());
    let n = A / (1.0 - e2() * lat.sin().powi(2)).sqrt();
    Vector3::new(
        (n + g.alt_m) * lat.cos() * lon.cos(),
        (n + g.alt_m) * lat.cos() * lon.sin(),
        (n * (1.0 - e2()) + g.alt_m) * lat.sin(),
    )
}

/// The rotation ECEF → NED at `origin`.
fn ned_from_ecef(origin: &Geodetic) -> Matrix3<f64> {
    let (lat, lon) = (origin.lat_deg.to_radians(), origin.lon_deg.to_radians());
    let (sl, cl) = lat.sin_cos();
    let (so, co) = lon.sin_cos();
    Matrix3::new(
        -sl * co,
        -sl * so,
        cl,
        -so,
        co,
        0.0,
        -cl * co,
        -cl * so,
        -sl,
    )
}

/// The NED position of `p` in the local frame at `origin` [m].
pub fn ned(origin: &Geodetic, p: &Geodetic) -> Vector3<f64> {
    ned_from_ecef(origin) * (ecef(p) - ecef(origin))
}

/// The geodetic position of the NED point `r` of the local frame at `origin` (inverse of
/// [`ned`]; five fixed-point iterations on the latitude, exact to well under a millimetre
/// anywhere near the Earth's surface).
pub fn geodetic(origin: &Geodetic, r: &Vector3<f64>) -> Geodetic {
    let p = ecef(origin) + ned_from_ecef(origin).transpose() * r;
    let lon = p.y.atan2(p.x);
    let rho = p.x.hypot(p.y);
    let mut lat = p.z.atan2(rho * (1.0 - e2()));
    let mut alt = 0.0;
    for _ in 0..5 {
        let n = A / (1.0 - e2() * lat.sin().powi(2)).sqrt();
        alt = rho / lat.cos() - n;
        lat = p.z.atan2(rho * (1.0 - e2() * n / (n + alt)));
    }
    Geodetic {
        lat_deg: lat.to_degrees(),
        lon_deg: lon.to_degrees(),
        alt_m: alt,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ArduPilot's default SITL home (Canberra Model Aircraft Club).
    const CMAC: Geodetic = Geodetic {
        lat_deg: -35.363261,
        lon_deg: 149.165230,
        alt_m: 584.0,
    };

    #[test]
    fn one_degree_of_latitude_and_of_longitude_are_the_textbook_lengths() {
        // At the equator: 110.574 km per degree of latitude (WGS-84, the meridian's
        // radius of curvature there) and 111.320 km per degree of longitude.
        let o = Geodetic {
            lat_deg: 0.0,
            lon_deg: 0.0,
            alt_m: 0.0,
        };
        let d = 1e-3;
        let n = ned(&o, &Geodetic { lat_deg: d, ..o });
        assert!((n.x / d - 110_574.3).abs() < 1.0, "{}", n.x / d);
        let e = ned(&o, &Geodetic { lon_deg: d, ..o });
        assert!((e.y / d - 111_319.5).abs() < 1.0, "{}", e.y / d);
        // Up is −z.
        let u = ned(&o, &Geodetic { alt_m: 10.0, ..o });
        assert!((u - Vector3::new(0.0, 0.0, -10.0)).norm() < 1e-9);
    }

    #[test]
    fn ned_and_geodetic_are_inverse_to_a_tenth_of_a_millimetre() {
        for r in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, -2.0, -1.5),
            Vector3::new(-350.0, 1200.0, 30.0),
            Vector3::new(5000.0, 5000.0, -400.0),
        ] {
            let g = geodetic(&CMAC, &r);
            let back = ned(&CMAC, &g);
            assert!((back - r).norm() < 1e-4, "{r} -> {g:?} -> {back}");
        }
    }

    #[test]
    fn a_1e7_degree_step_of_latitude_is_about_1_1_cm() {
        let g = Geodetic {
            lat_deg: CMAC.lat_deg + 1e-7,
            ..CMAC
        };
        let n = ned(&CMAC, &g);
        assert!((n.x - 0.01109).abs() < 2e-5, "{}", n.x);
        assert!(n.y.abs() < 1e-9 && n.z.abs() < 1e-6);
    }
}
