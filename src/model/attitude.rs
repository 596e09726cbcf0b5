//! Attitude conversions shared by the estimator, the SITL and the controllers: unit
//! quaternions (w, x, y, z) and the ZYX Euler angles of eq. (1), and angle wrapping.
//!
//! The quaternion q rotates body FRD vectors into NED, i.e. it is the same rotation as the
//! matrix R = (R_x(φ) R_y(θ) R_z(ψ))ᵀ of eq. (1) (ERRATA), so q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ).

/// Quaternion (w, x, y, z), body FRD → NED.
pub type Quaternion = [f64; 4];

/// Euler angles (φ, θ, ψ) [rad] of eq. (1) from a quaternion (w, x, y, z) that rotates body
/// FRD vectors into NED. The quaternion need not be normalised; q and −q give the same
/// angles. φ, ψ ∈ (−π, π], θ ∈ [−π/2, π/2]. Returns `None` for a non-finite or (near) zero
/// quaternion.
pub fn euler_from_quaternion(q: &Quaternion) -> Option<[f64; 3]> {
    let n2 = q.iter().map(|c| c * c).sum::<f64>();
    if !n2.is_finite() || n2 < 1e-12 {
        return None;
    }
    let n = n2.sqrt();
    let (w, x, y, z) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    // R[2][1] = sφ cθ, R[2][2] = cφ cθ, R[2][0] = −sθ, R[1][0] = cθ sψ, R[0][0] = cθ cψ.
    let phi = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let theta = (2.0 * (w * y - x * z)).clamp(-1.0, 1.0).asin();
    let psi = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Some([phi, theta, psi])
}

/// The unit quaternion (w, x, y, z) of the ZYX Euler angles (φ, θ, ψ) [rad] of eq. (1).
pub fn quaternion_from_euler(phi: f64, theta: f64, psi: f64) -> Quaternion {
    let (sf, cf) = (0.5 * phi).sin_cos();
    let (st, ct) = (0.5 * theta).sin_cos();
    let (sp, cp) = (0.5 * psi).sin_cos();
    [
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    ]
}

/// The angle [rad] of the rotation between two unit quaternions (sign-invariant).
pub fn quaternion_angle(a: &Quaternion, b: &Quaternion) -> f64 {
    let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]).abs();
    2.0 * d.min(1.0).acos()
}

/// `q` (w, x, y, z) as nalgebra's unit quaternion, normalised (the caller has checked it
/// is finite and non-zero): `unit_quaternion(q) * v` turns a body FRD vector into NED.
pub fn unit_quaternion(q: &Quaternion) -> nalgebra::UnitQuaternion<f64> {
    nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// `q` normalised to unit length (the caller has checked it is finite and non-zero).
pub fn normalised(q: &Quaternion) -> Quaternion {
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

/// Wrap an angle to (−π, π] [rad].
pub fn wrap_angle(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut w = a.rem_euclid(tau);
    if w > std::f64::consts::PI {
        w -= tau;
    }
    w
}
