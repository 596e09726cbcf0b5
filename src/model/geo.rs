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
//! An autopilot's own local frame is not WGS-84's: ArduPilot uses a flat-Earth offset on
//! a sphere of 6 378 100 m (`Location::get_distance_NED`), PX4 an azimuthal equidistant
//! projection on one of 6 371 000 m (`MapProjection`). Near −35° latitude they differ
//! from the exact frame by 0.33 % of the distance north and 0.11 % east (ArduPilot), and
//! 0.22 % (PX4): 3.3 and 2.2 cm at 10 m north, more than a payload's 1e-7° (1.1 cm).
//! [`Projection`] picks the one the autopilot uses, so that a payload lands in the same
//! frame as the vehicle.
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

/// The mapping between geodetic positions and a local NED frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Projection {
    /// Exact, through ECEF on the WGS-84 ellipsoid ([`ned`], [`geodetic`]).
    #[default]
    Wgs84,
    /// ArduPilot's: x = Δlat · s, y = Δlon · s · cos(mean latitude), z = −Δalt, with
    /// s = 0.011131884502145034 m per 1e-7° (AP_Common/Location).
    ArduPilot,
    /// PX4's: azimuthal equidistant on a sphere of radius 6 371 000 m (lib/geo), z = −Δalt.
    Px4,
}

/// ArduPilot's LOCATION_SCALING_FACTOR [m per 1e-7°].
const AP_SCALE: f64 = 0.011131884502145034;
/// PX4's CONSTANTS_RADIUS_OF_EARTH [m].
const PX4_RADIUS: f64 = 6_371_000.0;

impl Projection {
    /// The NED position of `p` in the local frame at `origin` [m].
    pub fn ned(self, origin: &Geodetic, p: &Geodetic) -> Vector3<f64> {
        let dz = -(p.alt_m - origin.alt_m);
        match self {
            Projection::Wgs84 => ned(origin, p),
            Projection::ArduPilot => {
                let mean = 0.5 * (p.lat_deg + origin.lat_deg);
                Vector3::new(
                    (p.lat_deg - origin.lat_deg) * 1e7 * AP_SCALE,
                    wrap_deg(p.lon_deg - origin.lon_deg) * 1e7 * AP_SCALE * mean.to_radians().cos(),
                    dz,
                )
            }
            Projection::Px4 => {
                let (la0, la) = (origin.lat_deg.to_radians(), p.lat_deg.to_radians());
                let dlon = wrap_deg(p.lon_deg - origin.lon_deg).to_radians();
                let arg =
                    (la0.sin() * la.sin() + la0.cos() * la.cos() * dlon.cos()).clamp(-1.0, 1.0);
                let c = arg.acos();
                let k = if c.abs() > 0.0 { c / c.sin() } else { 1.0 };
                Vector3::new(
                    k * (la0.cos() * la.sin() - la0.sin() * la.cos() * dlon.cos()) * PX4_RADIUS,
                    k * la.cos() * dlon.sin() * PX4_RADIUS,
                    dz,
                )
            }
        }
    }

    /// The geodetic position of the NED point `r` of the local frame at `origin` (the
    /// inverse of [`Projection::ned`]).
    pub fn geodetic(self, origin: &Geodetic, r: &Vector3<f64>) -> Geodetic {
        let alt_m = origin.alt_m - r.z;
        match self {
            Projection::Wgs84 => geodetic(origin, r),
            Projection::ArduPilot => {
                let lat_deg = origin.lat_deg + r.x / AP_SCALE * 1e-7;
                let mean = 0.5 * (lat_deg + origin.lat_deg);
                Geodetic {
                    lat_deg,
                    lon_deg: origin.lon_deg + r.y / (AP_SCALE * mean.to_radians().cos()) * 1e-7,
                    alt_m,
                }
            }
            Projection::Px4 => {
                let (xr, yr) = (r.x / PX4_RADIUS, r.y / PX4_RADIUS);
                let c = xr.hypot(yr);
                let la0 = origin.lat_deg.to_radians();
                let (lat, dlon) = if c > 0.0 {
                    let (sc, cc) = c.sin_cos();
                    (
                        (cc * la0.sin() + xr * sc * la0.cos() / c).asin(),
                        (yr * sc).atan2(c * la0.cos() * cc - xr * la0.sin() * sc),
                    )
                } else {
                    (la0, 0.0)
                };
                Geodetic {
                    lat_deg: lat.to_degrees(),
                    lon_deg: origin.lon_deg + dlon.to_degrees(),
                    alt_m,
                }
            }
        }
    }
}

/// A longitude difference into [−180°, 180°) [deg].
fn wrap_deg(d: f64) -> f64 {
    (d + 180.0).rem_euclid(360.0) - 180.0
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
    fn each_projection_inverts_itself_and_stays_within_its_stated_scale_of_wgs84() {
        for proj in [Projection::Wgs84, Projection::ArduPilot, Projection::Px4] {
            for r in [
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(10.0, 0.0, -1.0),
                Vector3::new(0.0, 10.0, 2.0),
                Vector3::new(-700.0, 350.0, -30.0),
            ] {
                let g = proj.geodetic(&CMAC, &r);
                let back = proj.ned(&CMAC, &g);
                assert!((back - r).norm() < 1e-6, "{proj:?} {r} -> {back}");
                // Against the exact frame: within 0.4 % of the distance (the module docs).
                let exact = ned(&CMAC, &g);
                let d = (exact - r).xy().norm();
                assert!(d <= 0.004 * r.xy().norm() + 1e-6, "{proj:?} {r}: {d} m off");
            }
        }
        // ArduPilot's north scale: 1e-7° of latitude is LOCATION_SCALING_FACTOR metres.
        let g = Geodetic {
            lat_deg: CMAC.lat_deg + 1e-7,
            ..CMAC
        };
        assert!((Projection::ArduPilot.ned(&CMAC, &g).x - AP_SCALE).abs() < 1e-9);
        // The documented differences at 10 m north.
        let r = Vector3::new(10.0, 0.0, 0.0);
        for (proj, want) in [(Projection::ArduPilot, 0.0335), (Projection::Px4, 0.0224)] {
            let off = (ned(&CMAC, &proj.geodetic(&CMAC, &r)) - r).norm();
            assert!(
                (off - want).abs() < 0.003,
                "{proj:?}: {off} m at 10 m north"
            );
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
