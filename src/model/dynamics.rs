//! The nonlinear dynamics ẋ = f(x, u) of the vehicle-plus-load system, eqs. (2)–(22), in
//! closed form through the cable tension (ERRATA), plus the paper's own implicit route of
//! eq. (21) kept as an independent cross-check.
//!
//! Frames: positions and the load velocity are NED inertial [m, m/s]; (u, v, w) and the
//! body rates (p, q, r) are FRD body [m/s, rad/s]; Euler angles (φ, θ, ψ) are ZYX [rad]
//! with R = (R_x(φ) R_y(θ) R_z(ψ))ᵀ mapping body vectors into NED (eq. 1).
//!
//! The model assumes the suspension point at the centre of gravity (r_H = 0, eq. 14) and a
//! taut cable with the load below the vehicle: z_L and w_L follow from |r − r_L| = l.

use super::params::Params;
use super::scalar::{Dual, Real};
use nalgebra::{SMatrix, SVector, Vector3};

/// Number of states, eq. (19).
pub const NX: usize = 13;
/// Number of inputs, eq. (20).
pub const NU: usize = 4;

/// State x = (x y z u v w φ θ ψ x_L y_L u_L v_L), eq. (19). Units: m, m/s, rad.
/// (x, y, z) NED [m]; (u, v, w) FRD body velocity [m/s]; (φ, θ, ψ) ZYX Euler [rad];
/// (x_L, y_L) load NED position [m]; (u_L, v_L) load NED velocity [m/s].
pub type State = SVector<f64, NX>;
/// Input u = (p q r f_T), eq. (20): FRD body rates [rad/s] and collective thrust [N].
pub type Input = SVector<f64, NU>;

/// Indices into [`State`] and [`Input`].
pub mod idx {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    pub const Z: usize = 2;
    pub const U: usize = 3;
    pub const V: usize = 4;
    pub const W: usize = 5;
    pub const PHI: usize = 6;
    pub const THETA: usize = 7;
    pub const PSI: usize = 8;
    pub const XL: usize = 9;
    pub const YL: usize = 10;
    pub const UL: usize = 11;
    pub const VL: usize = 12;
    /// Input indices.
    pub const P: usize = 0;
    pub const Q: usize = 1;
    pub const R: usize = 2;
    pub const FT: usize = 3;
}

/// Smallest value of l² − Δx² − Δy² [m²] used when the load would reach the height of the
/// suspension point, where the taut-cable model is singular.
const MIN_DZ2: f64 = 1e-6;

/// Rotation matrix R (body FRD → NED), eq. (1), row-major.
#[inline(always)]
pub fn rotation<T: Real>(phi: T, theta: T, psi: T) -> [[T; 3]; 3] {
    let (sf, cf) = (phi.sin(), phi.cos());
    let (st, ct) = (theta.sin(), theta.cos());
    let (sp, cp) = (psi.sin(), psi.cos());
    [
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ]
}

/// R as a nalgebra matrix.
pub fn rotation_matrix(phi: f64, theta: f64, psi: f64) -> nalgebra::Matrix3<f64> {
    let r = rotation(phi, theta, psi);
    nalgebra::Matrix3::new(
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
    )
}

#[inline(always)]
fn dot<T: Real>(a: &[T; 3], b: &[T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn mat_vec<T: Real>(m: &[[T; 3]; 3], v: &[T; 3]) -> [T; 3] {
    [dot(&m[0], v), dot(&m[1], v), dot(&m[2], v)]
}

#[inline(always)]
fn mat_t_vec<T: Real>(m: &[[T; 3]; 3], v: &[T; 3]) -> [T; 3] {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}

#[inline(always)]
fn cross<T: Real>(a: &[T; 3], b: &[T; 3]) -> [T; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The load drag of eq. (12): f_D,L = −½ C_D,L ρ A_L |v_L| v_L [N], NED.
#[inline(always)]
fn load_drag<T: Real>(k: f64, v_l: &[T; 3]) -> [T; 3] {
    let n2 = dot(v_l, v_l);
    // |v| v is C¹ with zero derivative at v = 0; skip the sqrt there so that the dual
    // number does not see sqrt'(0) = ∞.
    let n = if n2.v() > 0.0 { n2.sqrt() } else { T::c(0.0) };
    let kn = T::c(-k) * n;
    [kn * v_l[0], kn * v_l[1], kn * v_l[2]]
}

/// Everything f evaluates along the way.
#[derive(Clone, Copy, Debug)]
pub struct Eval<T> {
    /// ẋ.
    pub xdot: [T; NX],
    /// Cable tension T [N] (≥ 0 while the cable is taut).
    pub tension: T,
    /// Load position r_L, NED [m].
    pub r_l: [T; 3],
    /// Load velocity v_L, NED [m/s].
    pub v_l: [T; 3],
    /// Vehicle velocity ṙ, NED [m/s].
    pub r_dot: [T; 3],
}

/// Kinematics of the constraint: R, ṙ, Δ = r − r_L, Δ̇ and the load's 3-D state.
struct Kin<T> {
    rot: [[T; 3]; 3],
    r_dot: [T; 3],
    delta: [T; 3],
    delta_dot: [T; 3],
    r_l: [T; 3],
    v_l: [T; 3],
}

#[inline(always)]
fn kinematics<T: Real>(p: &Params, x: &[T; NX]) -> Kin<T> {
    use idx::*;
    let rot = rotation(x[PHI], x[THETA], x[PSI]);
    let r_dot = mat_vec(&rot, &[x[U], x[V], x[W]]); // eq. (2)
    let dx = x[X] - x[XL];
    let dy = x[Y] - x[YL];
    let l = p.cable_length;
    let mut s2 = T::c(l * l) - dx * dx - dy * dy;
    if s2.v() < MIN_DZ2 {
        s2 = T::c(MIN_DZ2);
    }
    let dz = -s2.sqrt(); // eq. (14): Δ_z = z − z_L < 0
    let ddx = r_dot[0] - x[UL];
    let ddy = r_dot[1] - x[VL];
    let h = ddx * dx + ddy * dy; // eq. (15)
    let ddz = -h / dz;
    let r_l = [x[XL], x[YL], x[Z] - dz];
    let v_l = [x[UL], x[VL], r_dot[2] - ddz]; // eq. (17)
    Kin {
        rot,
        r_dot,
        delta: [dx, dy, dz],
        delta_dot: [ddx, ddy, ddz],
        r_l,
        v_l,
    }
}

/// Evaluate f(x, u) and the quantities around it, generic over the scalar.
#[inline(always)]
pub fn eval<T: Real>(p: &Params, x: &[T; NX], u: &[T; NU]) -> Eval<T> {
    eval_ext(p, x, u, [T::c(0.0); 3])
}

/// As [`eval`], with an external force on the vehicle of m_F·`a_ext` (`a_ext` NED
/// [m/s²]: wind, a thrust miscalibration, anything the model lacks). It enters the
/// vehicle's acceleration and, through the taut cable, the tension: with
/// m_F r̈ = m_F g − f_T R z_F + f_H + m_F a_ext, the closed form becomes
/// T = m_red/l (|Δ̇|² − Δ·(f_T R z_F/m_F + f_D,L/m_L − a_ext)).
#[inline(always)]
pub fn eval_ext<T: Real>(p: &Params, x: &[T; NX], u: &[T; NU], a_ext: [T; 3]) -> Eval<T> {
    eval_env(p, x, u, &Env::<T>::with_vehicle(a_ext))
}

/// What acts on the system besides thrust, gravity and the cable, NED: external
/// accelerations of the vehicle and of the load, and the air's velocity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Env<T> {
    /// External acceleration of the vehicle (a force m_F·a), NED [m/s²].
    pub a_vehicle: [T; 3],
    /// External acceleration of the load (a force m_L·a), NED [m/s²]: it acts as the
    /// load drag does, on the load and, through the tension, on the vehicle.
    pub a_load: [T; 3],
    /// Wind: the air's velocity, NED [m/s]. The load drag of eq. (12) and the vehicle's
    /// linear drag act on the airspeed (v − wind).
    pub wind: [f64; 3],
}

impl<T: Real> Env<T> {
    /// Still air, no external force.
    pub fn none() -> Self {
        Env {
            a_vehicle: [T::c(0.0); 3],
            a_load: [T::c(0.0); 3],
            wind: [0.0; 3],
        }
    }
    /// Only an external acceleration of the vehicle, NED [m/s²].
    pub fn with_vehicle(a: [T; 3]) -> Self {
        Env {
            a_vehicle: a,
            ..Self::none()
        }
    }
}

/// As [`eval`], in an environment: external forces on both bodies and a wind (see
/// [`Env`]). With `Env::none()` it is [`eval`] bit for bit.
#[inline(always)]
pub fn eval_env<T: Real>(p: &Params, x: &[T; NX], u: &[T; NU], env: &Env<T>) -> Eval<T> {
    use idx::*;
    let k = kinematics(p, x);
    let w_air = [T::c(env.wind[0]), T::c(env.wind[1]), T::c(env.wind[2])];
    // The vehicle's own linear drag −c_F (ṙ − wind) (`Params::vehicle_drag`; 0 in the
    // paper) acts as one more external force on it.
    let c = T::c(p.vehicle_drag / p.m_f);
    let a_ext = env.a_vehicle;
    let a_ext = [
        a_ext[0] - c * (k.r_dot[0] - w_air[0]),
        a_ext[1] - c * (k.r_dot[1] - w_air[1]),
        a_ext[2] - c * (k.r_dot[2] - w_air[2]),
    ];
    let l = p.cable_length;
    let (m_f, m_l) = (p.m_f, p.m_l);
    let f_t = u[FT];
    let e3_i = [k.rot[0][2], k.rot[1][2], k.rot[2][2]]; // R z_F in NED
                                                        // The load drag on the load's airspeed, plus the load's external force m_L a_load.
    let v_air = [
        k.v_l[0] - w_air[0],
        k.v_l[1] - w_air[1],
        k.v_l[2] - w_air[2],
    ];
    let f_dl = load_drag(p.drag_factor(), &v_air);
    let ml = T::c(m_l);
    let f_dl = [
        f_dl[0] + ml * env.a_load[0],
        f_dl[1] + ml * env.a_load[1],
        f_dl[2] + ml * env.a_load[2],
    ];
    // ERRATA closed form: T = m_red/l (|Δ̇|² − Δ·(f_T R z_F/m_F + f_D,L/m_L)).
    let s = [
        f_t * e3_i[0] / T::c(m_f) + f_dl[0] / T::c(m_l) - a_ext[0],
        f_t * e3_i[1] / T::c(m_f) + f_dl[1] / T::c(m_l) - a_ext[1],
        f_t * e3_i[2] / T::c(m_f) + f_dl[2] / T::c(m_l) - a_ext[2],
    ];
    let tension =
        T::c(p.reduced_mass() / l) * (dot(&k.delta_dot, &k.delta_dot) - dot(&k.delta, &s));
    // f_H = −T Δ / l: the cable pulls the vehicle towards the load (eq. 11 in tension form).
    let tl = tension / T::c(l);
    let f_h = [-tl * k.delta[0], -tl * k.delta[1], -tl * k.delta[2]];
    // Eq. (3): v̇ = −ω×v + g Rᵀ z_I + (Rᵀ f_H − f_T z_F)/m_F.
    let v = [x[U], x[V], x[W]];
    let w = [u[P], u[Q], u[R]];
    let wxv = cross(&w, &v);
    let g_b = mat_t_vec(&k.rot, &[a_ext[0], a_ext[1], a_ext[2] + T::c(p.g)]);
    let fh_b = mat_t_vec(&k.rot, &f_h);
    let inv_mf = T::c(1.0 / m_f);
    let v_dot = [
        -wxv[0] + g_b[0] + fh_b[0] * inv_mf,
        -wxv[1] + g_b[1] + fh_b[1] * inv_mf,
        -wxv[2] + g_b[2] + (fh_b[2] - f_t) * inv_mf,
    ];
    // Eq. (4), (6): Euler rates φ̇ = J ω.
    let (sf, cf) = (x[PHI].sin(), x[PHI].cos());
    let (st, ct) = (x[THETA].sin(), x[THETA].cos());
    let tt = st / ct;
    let phi_dot = w[0] + sf * tt * w[1] + cf * tt * w[2];
    let theta_dot = cf * w[1] - sf * w[2];
    let psi_dot = (sf * w[1] + cf * w[2]) / ct;
    // Load: m_L a_L = m_L g z_I − f_H + f_D,L (eqs. 7, 8, 11).
    let inv_ml = T::c(1.0 / m_l);
    let a_lx = (-f_h[0] + f_dl[0]) * inv_ml;
    let a_ly = (-f_h[1] + f_dl[1]) * inv_ml;
    let xdot = [
        k.r_dot[0], k.r_dot[1], k.r_dot[2], v_dot[0], v_dot[1], v_dot[2], phi_dot, theta_dot,
        psi_dot, x[UL], x[VL], a_lx, a_ly,
    ];
    Eval {
        xdot,
        tension,
        r_l: k.r_l,
        v_l: k.v_l,
        r_dot: k.r_dot,
    }
}

/// The specific force an accelerometer at the vehicle's centre of gravity measures, FRD
/// body [m/s²]: everything that acts on the vehicle but gravity, per unit of its mass,
/// a_s = v̇ + ω×v − g Rᵀ z_I = (Rᵀ f_H − f_T z_F)/m_F + Rᵀ a (eq. 3; a: the external and
/// drag accelerations of [`Env`]). Hovering with the load below it is (0, 0, −g (m_F +
/// m_L)/m_F). Its body x and y components do not see the thrust but through the tension:
/// they are the cable's pull across the thrust axis, T (Rᵀ Δ)/(l m_F), so they show the
/// swing (issue 15's accelerometer measurement).
#[inline(always)]
pub fn specific_force_env<T: Real>(p: &Params, x: &[T; NX], u: &[T; NU], env: &Env<T>) -> [T; 3] {
    use idx::*;
    let e = eval_env(p, x, u, env);
    let rot = rotation(x[PHI], x[THETA], x[PSI]);
    let v = [x[U], x[V], x[W]];
    let wxv = cross(&[u[P], u[Q], u[R]], &v);
    let g_b = mat_t_vec(&rot, &[T::c(0.0), T::c(0.0), T::c(p.g)]);
    [
        e.xdot[U] + wxv[0] - g_b[0],
        e.xdot[V] + wxv[1] - g_b[1],
        e.xdot[W] + wxv[2] - g_b[2],
    ]
}

/// [`specific_force_env`] in f64: what the vehicle's accelerometer measures at (x, u) in
/// `env`, FRD body [m/s²].
pub fn specific_force(p: &Params, x: &State, u: &Input, env: &Env<f64>) -> Vector3<f64> {
    Vector3::from(specific_force_env(p, &arr13(x), &arr4(u), env))
}

/// [`specific_force_env`] at (x, u) under an external acceleration `a_ext` of the vehicle
/// (NED [m/s²]) that is a *thrust error* (a thrust gain or a mass off the config: the
/// observer's disturbance d): it acts on the motion, and through it on the tension, as in
/// [`eval_ext`], but it is no force across the thrust axis, so an accelerometer sees it
/// along z_F only: a_s = (Rᵀ f_H − f_T z_F)/m_F + (z_Fᵀ Rᵀ a_ext) z_F (the vehicle's
/// linear drag, a real force, stays whole). FRD body [m/s²], with its exact Jacobians
/// (forward-mode): ∂a_s/∂x (3×13) and ∂a_s/∂a_ext,z.
pub fn specific_force_jacobian(
    p: &Params,
    x: &State,
    u: &Input,
    a_ext: &Vector3<f64>,
) -> (Vector3<f64>, SMatrix<f64, 3, NX>, Vector3<f64>) {
    let mut xd = [Dual::c(0.0); NX];
    for (i, v) in xd.iter_mut().enumerate() {
        *v = Dual::var(x[i], i);
    }
    let ud = [u[0], u[1], u[2], u[3]].map(Dual::c);
    let a_d = [Dual::c(a_ext.x), Dual::c(a_ext.y), Dual::var(a_ext.z, NX)];
    let env = Env::with_vehicle(a_d);
    let mut a = specific_force_env(p, &xd, &ud, &env);
    // Take the thrust error's part across the thrust axis back out.
    let rot = rotation(xd[idx::PHI], xd[idx::THETA], xd[idx::PSI]);
    let a_b = mat_t_vec(&rot, &a_d);
    a[0] = a[0] - a_b[0];
    a[1] = a[1] - a_b[1];
    let mut h = SMatrix::<f64, 3, NX>::zeros();
    let mut hd = Vector3::zeros();
    for (r, ar) in a.iter().enumerate() {
        for c in 0..NX {
            h[(r, c)] = ar.d[c];
        }
        hd[r] = ar.d[NX];
    }
    (Vector3::new(a[0].v, a[1].v, a[2].v), h, hd)
}

#[inline(always)]
fn arr13(x: &State) -> [f64; NX] {
    let mut a = [0.0; NX];
    a.copy_from_slice(x.as_slice());
    a
}

#[inline(always)]
fn arr4(u: &Input) -> [f64; NU] {
    [u[0], u[1], u[2], u[3]]
}

/// ẋ = f(x, u), eq. (22).
#[inline]
pub fn f(p: &Params, x: &State, u: &Input) -> State {
    State::from(eval(p, &arr13(x), &arr4(u)).xdot)
}

/// ẋ = f(x, u) under an external acceleration `a_ext` of the vehicle, NED [m/s²]
/// (see [`eval_ext`]).
#[inline]
pub fn f_ext(p: &Params, x: &State, u: &Input, a_ext: &Vector3<f64>) -> State {
    State::from(eval_ext(p, &arr13(x), &arr4(u), [a_ext.x, a_ext.y, a_ext.z]).xdot)
}

/// ẋ = f(x, u) in the environment `env` (see [`Env`]).
#[inline]
pub fn f_env(p: &Params, x: &State, u: &Input, env: &Env<f64>) -> State {
    State::from(eval_env(p, &arr13(x), &arr4(u), env).xdot)
}

/// Cable tension T [N] at (x, u). Negative means the taut-cable model would need the cable
/// to push: in reality the cable goes slack there (the SITL plant models that).
pub fn tension(p: &Params, x: &State, u: &Input) -> f64 {
    eval(p, &arr13(x), &arr4(u)).tension
}

/// Load position r_L = (x_L, y_L, z_L), NED [m], with z_L from the cable constraint (eq. 14).
pub fn load_position(p: &Params, x: &State) -> Vector3<f64> {
    Vector3::from(kinematics(p, &arr13(x)).r_l)
}

/// Load velocity v_L = (u_L, v_L, w_L), NED [m/s], with w_L from eq. (17).
pub fn load_velocity(p: &Params, x: &State) -> Vector3<f64> {
    Vector3::from(kinematics(p, &arr13(x)).v_l)
}

/// Vehicle velocity ṙ = R v, NED [m/s] (eq. 2).
pub fn vehicle_velocity_ned(x: &State) -> Vector3<f64> {
    rotation_matrix(x[idx::PHI], x[idx::THETA], x[idx::PSI]) * Vector3::new(x[3], x[4], x[5])
}

/// Swing angle [rad]: the angle of the cable (vehicle → load) from the downward vertical.
pub fn swing_angle(p: &Params, x: &State) -> f64 {
    let dx = x[idx::X] - x[idx::XL];
    let dy = x[idx::Y] - x[idx::YL];
    let rho = (dx * dx + dy * dy).sqrt();
    (rho / p.cable_length).clamp(0.0, 1.0).asin()
}

/// Exact Jacobians A = ∂f/∂x (13×13) and B = ∂f/∂u (13×4) at (x, u), by forward-mode
/// differentiation of the closed form of [`eval`].
pub fn jacobian(p: &Params, x: &State, u: &Input) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    let mut xd = [Dual::c(0.0); NX];
    for (i, v) in xd.iter_mut().enumerate() {
        *v = Dual::var(x[i], i);
    }
    let mut ud = [Dual::c(0.0); NU];
    for (i, v) in ud.iter_mut().enumerate() {
        *v = Dual::var(u[i], NX + i);
    }
    let e = eval(p, &xd, &ud);
    let mut a = SMatrix::<f64, NX, NX>::zeros();
    let mut b = SMatrix::<f64, NX, NU>::zeros();
    for (r, fr) in e.xdot.iter().enumerate() {
        for c in 0..NX {
            a[(r, c)] = fr.d[c];
        }
        for c in 0..NU {
            b[(r, c)] = fr.d[NX + c];
        }
    }
    (a, b)
}

/// The paper's own route to ẋ: eq. (21), F(ẋ, x, u) = 0, is linear in the unknown
/// accelerations ξ = (u̇, v̇, ẇ, u̇_L, v̇_L). It is assembled from eqs. (3), (10), (11) and
/// (18) and solved in the least-squares sense (eq. 10 is three equations of rank two).
/// Used to check the tension route; not on any hot path.
pub fn f_eq21(p: &Params, x: &State, u: &Input) -> State {
    use idx::*;
    let xa = arr13(x);
    let k = kinematics(p, &xa);
    let rot = k.rot;
    let v = [x[U], x[V], x[W]];
    let w = [u[P], u[Q], u[R]];
    let f_dl = load_drag(p.drag_factor(), &k.v_l);
    let wxv = cross(&w, &v);
    let residual = |xi: &[f64; 5]| -> [f64; 6] {
        // r̈ = R (v̇ + ω × v)
        let vdot = [xi[0], xi[1], xi[2]];
        let a = mat_vec(
            &rot,
            &[vdot[0] + wxv[0], vdot[1] + wxv[1], vdot[2] + wxv[2]],
        );
        let (dx, dy, dz) = (k.delta[0], k.delta[1], k.delta[2]);
        let (ddx, ddy, ddz) = (k.delta_dot[0], k.delta_dot[1], k.delta_dot[2]);
        let dddx = a[0] - xi[3];
        let dddy = a[1] - xi[4];
        // Eq. (16)/(18): G = Δ̇x² + Δ̈x Δx + Δ̇y² + Δ̈y Δy + Δ̇z², z̈_L = z̈ + G/Δz.
        let g_ = ddx * ddx + dddx * dx + ddy * ddy + dddy * dy + ddz * ddz;
        let a_l = [xi[3], xi[4], a[2] + g_ / dz];
        // Eq. (11): f_H = −m_L a_L + m_L g z_I + f_D,L.
        let f_h = [
            -p.m_l * a_l[0] + f_dl[0],
            -p.m_l * a_l[1] + f_dl[1],
            -p.m_l * a_l[2] + p.m_l * p.g + f_dl[2],
        ];
        // Eq. (3).
        let g_b = mat_t_vec(&rot, &[0.0, 0.0, p.g]);
        let fh_b = mat_t_vec(&rot, &f_h);
        let r3 = [
            vdot[0] - (-wxv[0] + g_b[0] + fh_b[0] / p.m_f),
            vdot[1] - (-wxv[1] + g_b[1] + fh_b[1] / p.m_f),
            vdot[2] - (-wxv[2] + g_b[2] + (fh_b[2] - u[FT]) / p.m_f),
        ];
        // Eq. (10): r_C × f_H = 0 with r_C = r_L − r = −Δ.
        let r_c = [-dx, -dy, -dz];
        let c = cross(&r_c, &f_h);
        [r3[0], r3[1], r3[2], c[0], c[1], c[2]]
    };
    let c0 = residual(&[0.0; 5]);
    let mut m = SMatrix::<f64, 6, 5>::zeros();
    for j in 0..5 {
        let mut e = [0.0; 5];
        e[j] = 1.0;
        let rj = residual(&e);
        for i in 0..6 {
            m[(i, j)] = rj[i] - c0[i];
        }
    }
    let rhs = -SVector::<f64, 6>::from(c0);
    let xi = m
        .svd(true, true)
        .solve(&rhs, 1e-14)
        .expect("SVD solve of a 6x5 system");
    let mut out = f(p, x, u);
    out[U] = xi[0];
    out[V] = xi[1];
    out[W] = xi[2];
    out[UL] = xi[3];
    out[VL] = xi[4];
    out
}

/// The hover state of eq. (33) at NED position `r` [m]: at rest, level, load straight below.
pub fn hover_state(r: Vector3<f64>) -> State {
    let mut x = State::zeros();
    x[idx::X] = r[0];
    x[idx::Y] = r[1];
    x[idx::Z] = r[2];
    x[idx::XL] = r[0];
    x[idx::YL] = r[1];
    x
}

/// The hover input u₀ = (0, 0, 0, (m_F + m_L) g) of eqs. (34)–(35).
pub fn hover_input(p: &Params) -> Input {
    Input::new(0.0, 0.0, 0.0, p.hover_thrust())
}
