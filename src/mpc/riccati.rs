//! The MPC's QP on a structure-exploiting primal-dual interior-point method (`--solver
//! riccati`): Mehrotra predictor-corrector, each Newton system solved by a backward
//! Riccati recursion over the N stages (HPIPM style) instead of a sparse KKT
//! factorisation. It solves exactly the problem of [`super::clarabel_qp`]: variables
//! δū_0…δū_{M−1}, x̄_1…x̄_N and one slack σ per bounded state component and stage, soft
//! state bounds priced ρ₁σ + ρ₂σ², hard input boxes, ū_j = ū_{M−1} for j ≥ M, terminal
//! weight P, x̄_0 = x₀ as data.
//!
//! **Decoupling.** At construction the states and inputs are split into the connected
//! components of the graph whose edges are the nonzeros of A_d and B_d. Because Q_x, Q_u
//! and P are diagonal and every bound acts on one component, the QP separates into one
//! independent QP per component; each is solved by its own interior-point loop. For the
//! hover model this gives the x-chain (x, u, θ, x_L, u_L; input q), the y-chain (y, v, φ,
//! y_L, v_L; input p), the z-chain (z, w; f_T) and yaw (ψ; r). Any A_d, B_d works: a fully
//! coupled model is one 13-state, 4-input block.
//!
//! **Newton step.** Inequalities C z + s = d, s, λ > 0. Eliminating Δs and Δλ leaves an
//! equality-constrained LQ problem whose Hessian is the cost's plus the diagonal C'(Λ/S)C;
//! the slack σ of each soft bound couples only to its state component and is eliminated
//! analytically (a 2×2 Schur complement), so the stage Hessians stay diagonal. The LQ
//! problem is solved by the Riccati recursion P_j = Q̃_j + ÃᵀP_{j+1}Ã + GᵀK_j,
//! K_j = −(R̃_j + B̃ᵀP_{j+1}B̃)⁻¹B̃ᵀP_{j+1}Ã (Cholesky of the small input block), once per
//! iteration; predictor and corrector share the factorisation.
//!
//! **M < N.** From stage M on, the held input v = δū_{M−1} is carried as extra state:
//! stage M−1 maps x̄_{M−1} and its input v to (x̄_M, v) by Ã = [A; 0], B̃ = [B; I]; the tail
//! stages j ≥ M have no input and Ã = [A B; 0 I]; each tail stage adds its R v'v to the
//! Hessian of the augmented state. The costates of the original dynamics are the x-parts
//! of the augmented ones.
//!
//! **Stopping** (per block; all must hold, all measured at the current iterate, ∞-norms):
//! primal ‖r_dyn, r_ineq‖ ≤ ε_p (1 + ‖bounds, x₀‖), dual ‖∇L‖ ≤ ε_d (1 + ‖2 Q x\*‖, ρ₁) with
//! ε_p = ε_d = [`EPS_FEAS`], and total complementarity sᵀλ ≤ [`EPS_GAP`] (1 + J_block).
//! Otherwise `MaxIterations` after `problem.max_iterations` Newton steps in any block, or
//! `MaxTime` once `problem.time_limit_s` has passed on the monotonic clock since the solve
//! started (instrumentation, checked once per iteration). A failed Cholesky or a
//! non-finite iterate gives `NumericalError`. Only `Solved` is applied by the controller.
//!
//! **Start.** δū = 0 (u₀, strictly inside the boxes), x̄ by rolling the dynamics out
//! (so the iterates satisfy the dynamics from the start, and every step keeps them), σ at
//! the violation plus 10⁻⁴ of the bound's width, λ = 1 except ρ₁ on σ ≥ 0. Step length:
//! 0.995 of the distance to the boundary, one length for primal and dual.
//!
//! **Kernels.** Stage products run on fixed-size `nalgebra` views for the block sizes of
//! the hover model (5×5/1, 2×2/1, 1×1/1, their M < N augmentations, and 13×13/4 for a
//! coupled model); other sizes use a runtime-size kernel that skips the structural zeros
//! of Ã and B̃. [`RiccatiQp::flops_per_iteration`] counts the work of one iteration.
//!
//! No allocation per solve: every buffer is sized at construction.
//!
//! Units SI; frames NED/FRD as in [`crate::model::State`].

// Dense small-matrix kernels index several arrays by the same subscripts.
#![allow(clippy::needless_range_loop)]

use super::controller::SolveStatus;
use super::problem::{MpcProblem, Plan, QpSolver, SolveInfo, BOUNDED};
use crate::model::{State, NU, NX};
use nalgebra::{SMatrixView, SVectorView};
use std::time::{Duration, Instant};

/// Feasibility tolerance (primal and dual, relative as documented above).
pub const EPS_FEAS: f64 = 1e-9;
/// Complementarity tolerance, relative to 1 + the block's objective.
pub const EPS_GAP: f64 = 1e-9;
/// Fraction-to-the-boundary factor of the step length.
const TAU: f64 = 0.995;

/// The Riccati interior-point backend.
pub struct RiccatiQp {
    problem: MpcProblem,
    blocks: Vec<Block>,
}

/// One independent sub-QP: a set of states and the inputs that drive them.
struct Block {
    n: usize,
    m: usize,
    tail: bool,
    nx: usize,
    nu: usize,
    nb: usize,
    nz: usize,
    sx: Vec<usize>,
    su: Vec<usize>,
    /// Local state index of each bounded component and its bounds.
    bidx: Vec<usize>,
    blo: Vec<f64>,
    bhi: Vec<f64>,
    /// For each local state, its index among the bounded ones (usize::MAX if none).
    bmap: Vec<usize>,
    /// The stage matrices.
    st: Stages,
    /// 2 Q, 2 P (per local state), 2 R (per local input).
    w2: Vec<f64>,
    p2: Vec<f64>,
    r2: Vec<f64>,
    /// δū bounds.
    ulo: Vec<f64>,
    uhi: Vec<f64>,
    l1: f64,
    l2: f64,
    /// Data of a solve: x̄_0…x̄_N reference (local) and x₀.
    rf: Vec<f64>,
    // Iterates.
    u: Vec<f64>,
    x: Vec<f64>,
    sg: Vec<f64>,
    pi: Vec<f64>,
    /// Input-box slacks and multipliers, [(i·nu + k)·2 + {0: upper, 1: lower}].
    us: Vec<f64>,
    ul: Vec<f64>,
    /// Soft-bound slacks and multipliers, [((j−1)·nb + k)·3 + {0: upper, 1: lower, 2: σ ≥ 0}].
    bs: Vec<f64>,
    bl: Vec<f64>,
    /// 1/s of the current iterate (input boxes, soft bounds).
    uis: Vec<f64>,
    bis: Vec<f64>,
    // Residuals and targets.
    urp: Vec<f64>,
    brp: Vec<f64>,
    urc: Vec<f64>,
    brc: Vec<f64>,
    // Directions (and the affine ones for the corrector).
    du: Vec<f64>,
    dz: Vec<f64>,
    dsg: Vec<f64>,
    pin: Vec<f64>,
    dus: Vec<f64>,
    dul: Vec<f64>,
    dbs: Vec<f64>,
    dbl: Vec<f64>,
    aus: Vec<f64>,
    aul: Vec<f64>,
    abs: Vec<f64>,
    abl: Vec<f64>,
    // The LQ problem of one Newton step.
    hd: Vec<f64>,
    hg: Vec<f64>,
    rd: Vec<f64>,
    rg: Vec<f64>,
    bv: Vec<f64>,
    shy: Vec<f64>,
    shs: Vec<f64>,
    sgs: Vec<f64>,
    // Riccati factors.
    pm: Vec<f64>,
    km: Vec<f64>,
    lre: Vec<f64>,
    pv: Vec<f64>,
    kv: Vec<f64>,
    // Scratch.
    pa: Vec<f64>,
    pb: Vec<f64>,
    gm: Vec<f64>,
    wv: Vec<f64>,
    ge: Vec<f64>,
}

/// A block's stage matrices, column-major: A (nx×nx), B (nx×nu); junction Ã = [A; 0]
/// (nz×nx), B̃ = [B; I] (nz×nu); tail Ã = [A B; 0 I] (nz×nz).
struct Stages {
    m: usize,
    tail: bool,
    nx: usize,
    nu: usize,
    nz: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    aj: Vec<f64>,
    bj: Vec<f64>,
    at: Vec<f64>,
}

impl Stages {
    /// Stage j's (Ã, B̃, n_in, n_out, n_u).
    #[inline]
    fn stage(&self, j: usize) -> (&[f64], &[f64], usize, usize, usize) {
        if !self.tail || j + 1 < self.m {
            (&self.a, &self.b, self.nx, self.nx, self.nu)
        } else if j + 1 == self.m {
            (&self.aj, &self.bj, self.nx, self.nz, self.nu)
        } else {
            (&self.at, &[], self.nz, self.nz, 0)
        }
    }
}

/// What one block's interior-point loop ended with.
struct BlockResult {
    status: SolveStatus,
    iterations: u32,
}

/// Group states and inputs into the connected components of the nonzeros of A and B.
fn components(problem: &MpcProblem) -> Vec<(Vec<usize>, Vec<usize>)> {
    let n = NX + NU;
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        let mut k = i;
        while p[k] != r {
            let nxt = p[k];
            p[k] = r;
            k = nxt;
        }
        r
    }
    let union = |p: &mut Vec<usize>, a: usize, b: usize| {
        let (ra, rb) = (find(p, a), find(p, b));
        if ra != rb {
            p[ra.max(rb)] = ra.min(rb);
        }
    };
    for r in 0..NX {
        for c in 0..NX {
            if problem.a[(r, c)] != 0.0 {
                union(&mut parent, r, c);
            }
        }
        for c in 0..NU {
            if problem.b[(r, c)] != 0.0 {
                union(&mut parent, r, NX + c);
            }
        }
    }
    let mut out: Vec<(Vec<usize>, Vec<usize>)> = Vec::new();
    let mut roots: Vec<usize> = Vec::new();
    for i in 0..n {
        let r = find(&mut parent, i);
        let k = match roots.iter().position(|&x| x == r) {
            Some(k) => k,
            None => {
                roots.push(r);
                out.push((Vec::new(), Vec::new()));
                roots.len() - 1
            }
        };
        if i < NX {
            out[k].0.push(i);
        } else {
            out[k].1.push(i - NX);
        }
    }
    out
}

impl RiccatiQp {
    /// Build the solver once: the block split and every buffer.
    pub fn new(problem: &MpcProblem) -> Self {
        let pr = problem.clone();
        let blocks = components(&pr)
            .into_iter()
            .map(|(sx, su)| Block::new(&pr, sx, su))
            .collect();
        RiccatiQp {
            problem: pr,
            blocks,
        }
    }

    /// The (states, inputs) of each independent block, for diagnosis.
    pub fn blocks(&self) -> Vec<(Vec<usize>, Vec<usize>)> {
        self.blocks
            .iter()
            .map(|b| (b.sx.clone(), b.su.clone()))
            .collect()
    }

    /// Flops of one interior-point iteration summed over the blocks (one Riccati
    /// factorisation, two right-hand sides), counted from the dense block sizes with the
    /// structural zeros of Ã and B̃ skipped as the kernels skip them.
    pub fn flops_per_iteration(&self) -> f64 {
        self.blocks.iter().map(|b| b.flops_per_iteration()).sum()
    }
}

impl Block {
    fn new(pr: &MpcProblem, sx: Vec<usize>, su: Vec<usize>) -> Self {
        let (n, m) = (pr.n, pr.m);
        let tail = m < n;
        let nx = sx.len();
        let nu = su.len();
        let nz = if tail { nx + nu } else { nx };
        let mut bidx = Vec::new();
        let mut blo = Vec::new();
        let mut bhi = Vec::new();
        for (k, &i) in BOUNDED.iter().enumerate() {
            if let Some(l) = sx.iter().position(|&s| s == i) {
                bidx.push(l);
                blo.push(pr.x_min[k]);
                bhi.push(pr.x_max[k]);
            }
        }
        let nb = bidx.len();
        let mut bmap = vec![usize::MAX; nx];
        for (k, &l) in bidx.iter().enumerate() {
            bmap[l] = k;
        }
        let mut a = vec![0.0; nx * nx];
        let mut b = vec![0.0; nx * nu];
        for (c, &sc) in sx.iter().enumerate() {
            for (r, &sr) in sx.iter().enumerate() {
                a[r + c * nx] = pr.a[(sr, sc)];
            }
        }
        for (c, &sc) in su.iter().enumerate() {
            for (r, &sr) in sx.iter().enumerate() {
                b[r + c * nx] = pr.b[(sr, sc)];
            }
        }
        // Junction [A; 0], [B; I] and tail [A B; 0 I] (only used when M < N).
        let mut aj = vec![0.0; nz * nx];
        let mut bj = vec![0.0; nz * nu];
        let mut at = vec![0.0; nz * nz];
        if tail {
            for c in 0..nx {
                for r in 0..nx {
                    aj[r + c * nz] = a[r + c * nx];
                    at[r + c * nz] = a[r + c * nx];
                }
            }
            for c in 0..nu {
                for r in 0..nx {
                    bj[r + c * nz] = b[r + c * nx];
                    at[r + (nx + c) * nz] = b[r + c * nx];
                }
                bj[nx + c + c * nz] = 1.0;
                at[nx + c + (nx + c) * nz] = 1.0;
            }
        }
        let w2 = sx.iter().map(|&i| 2.0 * pr.q[i]).collect();
        let p2 = sx.iter().map(|&i| 2.0 * pr.p[i]).collect();
        let r2 = su.iter().map(|&i| 2.0 * pr.r[i]).collect();
        let ulo = su.iter().map(|&i| pr.u_min[i] - pr.u0[i]).collect();
        let uhi = su.iter().map(|&i| pr.u_max[i] - pr.u0[i]).collect();
        let z = |len: usize| vec![0.0; len];
        Block {
            n,
            m,
            tail,
            nx,
            nu,
            nb,
            nz,
            sx,
            su,
            bidx,
            blo,
            bhi,
            bmap,
            st: Stages {
                m,
                tail,
                nx,
                nu,
                nz,
                a,
                b,
                aj,
                bj,
                at,
            },
            w2,
            p2,
            r2,
            ulo,
            uhi,
            l1: pr.soft_l1,
            l2: pr.soft_l2,
            rf: z((n + 1) * nx),
            u: z(m * nu),
            x: z((n + 1) * nx),
            sg: z(n * nb),
            pi: z(n * nx),
            us: z(m * nu * 2),
            ul: z(m * nu * 2),
            bs: z(n * nb * 3),
            bl: z(n * nb * 3),
            uis: z(m * nu * 2),
            bis: z(n * nb * 3),
            urp: z(m * nu * 2),
            brp: z(n * nb * 3),
            urc: z(m * nu * 2),
            brc: z(n * nb * 3),
            du: z(m * nu),
            dz: z((n + 1) * nz),
            dsg: z(n * nb),
            pin: z(n * nx),
            dus: z(m * nu * 2),
            dul: z(m * nu * 2),
            dbs: z(n * nb * 3),
            dbl: z(n * nb * 3),
            aus: z(m * nu * 2),
            aul: z(m * nu * 2),
            abs: z(n * nb * 3),
            abl: z(n * nb * 3),
            hd: z((n + 1) * nz),
            hg: z((n + 1) * nz),
            rd: z(m * nu),
            rg: z(m * nu),
            bv: z(n * nz),
            shy: z(n * nb),
            shs: z(n * nb),
            sgs: z(n * nb),
            pm: z((n + 1) * nz * nz),
            km: z(n * nu * nz),
            lre: z(n * nu * nu),
            pv: z((n + 1) * nz),
            kv: z(n * nu),
            pa: z(nz * nz),
            pb: z(nz * nu),
            gm: z(nz * nu),
            wv: z(nz),
            ge: z(nu),
        }
    }

    /// Dimension of the (augmented) state at stage j = 0…N.
    #[inline]
    fn dim(&self, j: usize) -> usize {
        if self.tail && j >= self.m {
            self.nz
        } else {
            self.nx
        }
    }

    fn flops_per_iteration(&self) -> f64 {
        let nnz = |v: &[f64]| v.iter().filter(|x| **x != 0.0).count() as f64;
        let mut f = 0.0;
        for j in 0..self.n {
            let (at, bt, ni, no, nu) = self.st.stage(j);
            let (na, nb) = (nnz(at), nnz(bt));
            let (ni, no, nu) = (ni as f64, no as f64, nu as f64);
            // Factorisation: PÃ, PB̃, ÃᵀPÃ (upper), B̃ᵀPB̃, B̃ᵀPÃ, Cholesky, K, GᵀK (upper).
            f += 2.0 * no * na + 2.0 * no * nb + ni * na + nu * nb + 2.0 * nb * ni;
            f += nu * nu * nu / 3.0 + 2.0 * nu * nu * ni + nu * ni * (ni + 1.0);
            // Two right-hand sides: backward (P b + p, B̃ᵀw, k, Ãᵀw, Kᵀg) and forward
            // (K Δz, Ã Δz, B̃ Δu, costate P Δz).
            let per_rhs = 2.0 * no * no
                + 2.0 * nb
                + 2.0 * nu * nu
                + 2.0 * na
                + 2.0 * nu * ni
                + 2.0 * nu * ni
                + 2.0 * na
                + 2.0 * nb
                + 2.0 * no * no;
            f += 2.0 * per_rhs;
        }
        f
    }

    /// The objective of this block's part of J (constants included), at the iterate.
    fn objective(&self) -> f64 {
        let (n, nx, nu) = (self.n, self.nx, self.nu);
        let mut f = 0.0;
        for j in 1..=n {
            let w = if j == n { &self.p2 } else { &self.w2 };
            for i in 0..nx {
                let e = self.x[j * nx + i] - self.rf[j * nx + i];
                f += 0.5 * w[i] * e * e;
            }
        }
        for j in 0..n {
            let iu = j.min(self.m - 1);
            for k in 0..nu {
                let v = self.u[iu * nu + k];
                f += 0.5 * self.r2[k] * v * v;
            }
        }
        for &s in &self.sg {
            f += self.l1 * s + self.l2 * s * s;
        }
        f
    }

    /// A strictly interior, dynamics-feasible starting point.
    fn init(&mut self) {
        let (n, m, nx, nu, nb) = (self.n, self.m, self.nx, self.nu, self.nb);
        for i in 0..m {
            for k in 0..nu {
                let (lo, hi) = (self.ulo[k], self.uhi[k]);
                let margin = 0.05 * (hi - lo);
                let v = if lo + margin < 0.0 && 0.0 < hi - margin {
                    0.0
                } else {
                    0.5 * (lo + hi)
                };
                self.u[i * nu + k] = v;
                let c = (i * nu + k) * 2;
                self.us[c] = hi - v;
                self.us[c + 1] = v - lo;
                self.ul[c] = 1.0;
                self.ul[c + 1] = 1.0;
            }
        }
        for j in 0..n {
            let iu = j.min(m - 1);
            for r in 0..nx {
                let mut s = 0.0;
                for c in 0..nx {
                    s += self.st.a[r + c * nx] * self.x[j * nx + c];
                }
                for c in 0..nu {
                    s += self.st.b[r + c * nx] * self.u[iu * nu + c];
                }
                self.x[(j + 1) * nx + r] = s;
            }
        }
        for j in 1..=n {
            for k in 0..nb {
                let y = self.x[j * nx + self.bidx[k]];
                let (lo, hi) = (self.blo[k], self.bhi[k]);
                let viol = (y - hi).max(lo - y).max(0.0);
                let s = viol + 1e-4 * (hi - lo).max(1e-3);
                let idx = (j - 1) * nb + k;
                self.sg[idx] = s;
                let c = idx * 3;
                self.bs[c] = hi + s - y;
                self.bs[c + 1] = y + s - lo;
                self.bs[c + 2] = s;
                self.bl[c] = 1.0;
                self.bl[c + 1] = 1.0;
                self.bl[c + 2] = self.l1.max(1.0);
            }
        }
        self.pi.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Primal residuals (stored) and the convergence test. Returns (converged, μ).
    fn residuals(&mut self) -> (bool, f64) {
        let (n, m, nx, nu, nb, nz) = (self.n, self.m, self.nx, self.nu, self.nb, self.nz);
        let mut rp: f64 = 0.0;
        let mut scale_p: f64 = 0.0;
        // Dynamics: b_j = −(x_{j+1} − A x_j − B u); augmented part 0.
        for j in 0..n {
            let iu = j.min(m - 1);
            for r in 0..nx {
                let mut s = self.x[(j + 1) * nx + r];
                for c in 0..nx {
                    s -= self.st.a[r + c * nx] * self.x[j * nx + c];
                }
                for c in 0..nu {
                    s -= self.st.b[r + c * nx] * self.u[iu * nu + c];
                }
                self.bv[j * nz + r] = -s;
                rp = rp.max(s.abs());
            }
            for r in nx..nz {
                self.bv[j * nz + r] = 0.0;
            }
        }
        for v in &self.x[..nx] {
            scale_p = scale_p.max(v.abs());
        }
        // Input boxes.
        for i in 0..m {
            for k in 0..nu {
                let c = (i * nu + k) * 2;
                let y = self.u[i * nu + k];
                self.urp[c] = y + self.us[c] - self.uhi[k];
                self.urp[c + 1] = -y + self.us[c + 1] + self.ulo[k];
                rp = rp.max(self.urp[c].abs()).max(self.urp[c + 1].abs());
                scale_p = scale_p.max(self.uhi[k].abs()).max(self.ulo[k].abs());
            }
        }
        for j in 1..=n {
            for k in 0..nb {
                let idx = (j - 1) * nb + k;
                let c = idx * 3;
                let y = self.x[j * nx + self.bidx[k]];
                let s = self.sg[idx];
                self.brp[c] = y - s + self.bs[c] - self.bhi[k];
                self.brp[c + 1] = -y - s + self.bs[c + 1] + self.blo[k];
                self.brp[c + 2] = -s + self.bs[c + 2];
                for t in 0..3 {
                    rp = rp.max(self.brp[c + t].abs());
                }
                scale_p = scale_p.max(self.bhi[k].abs()).max(self.blo[k].abs());
            }
        }
        let mut gap = 0.0;
        for (s, l) in self.us.iter().zip(&self.ul) {
            gap += s * l;
        }
        for (s, l) in self.bs.iter().zip(&self.bl) {
            gap += s * l;
        }
        let n_ineq = self.us.len() + self.bs.len();
        let mu = if n_ineq > 0 { gap / n_ineq as f64 } else { 0.0 };
        let f = self.objective();
        // The dual residual is only needed once the primal and gap tests pass.
        if !(rp <= EPS_FEAS * (1.0 + scale_p) && gap <= EPS_GAP * (1.0 + f.abs())) {
            return (false, mu);
        }
        // Dual residual ∇f + Eᵀπ + Cᵀλ.
        let mut rd: f64 = 0.0;
        let mut scale_d: f64 = 0.0;
        for j in 1..=n {
            let w = if j == n { &self.p2 } else { &self.w2 };
            for i in 0..nx {
                let mut g =
                    w[i] * (self.x[j * nx + i] - self.rf[j * nx + i]) + self.pi[(j - 1) * nx + i];
                scale_d = scale_d.max((w[i] * self.rf[j * nx + i]).abs());
                if j < n {
                    for r in 0..nx {
                        g -= self.st.a[r + i * nx] * self.pi[j * nx + r];
                    }
                }
                let k = self.bmap[i];
                if k != usize::MAX {
                    let c = ((j - 1) * nb + k) * 3;
                    g += self.bl[c] - self.bl[c + 1];
                }
                rd = rd.max(g.abs());
            }
            for k in 0..nb {
                let idx = (j - 1) * nb + k;
                let c = idx * 3;
                let g = 2.0 * self.l2 * self.sg[idx] + self.l1
                    - self.bl[c]
                    - self.bl[c + 1]
                    - self.bl[c + 2];
                rd = rd.max(g.abs());
            }
        }
        if nb > 0 {
            scale_d = scale_d.max(self.l1);
        }
        for i in 0..m {
            let mult = if i + 1 == m { (n - m + 1) as f64 } else { 1.0 };
            for k in 0..nu {
                let mut g = self.r2[k] * mult * self.u[i * nu + k];
                let c = (i * nu + k) * 2;
                g += self.ul[c] - self.ul[c + 1];
                let j_end = if i + 1 == m { n } else { i + 1 };
                for j in i..j_end {
                    for r in 0..nx {
                        g -= self.st.b[r + k * nx] * self.pi[j * nx + r];
                    }
                }
                rd = rd.max(g.abs());
            }
        }
        let ok = rd <= EPS_FEAS * (1.0 + scale_d);
        (ok, mu)
    }

    /// The diagonal Hessian of the Newton step's LQ problem and its Riccati factorisation.
    /// Returns false if a Cholesky factor fails.
    fn factor(&mut self) -> bool {
        let (n, m, nx, nu, nb, nz) = (self.n, self.m, self.nx, self.nu, self.nb, self.nz);
        for (i, s) in self.uis.iter_mut().zip(&self.us) {
            *i = 1.0 / s;
        }
        for (i, s) in self.bis.iter_mut().zip(&self.bs) {
            *i = 1.0 / s;
        }
        // State diagonals.
        for j in 1..=n {
            let w = if j == n { &self.p2 } else { &self.w2 };
            let o = j * nz;
            self.hd[o..o + nx].copy_from_slice(w);
            if self.tail && j >= m {
                for k in 0..nu {
                    self.hd[o + nx + k] = if j < n { self.r2[k] } else { 0.0 };
                }
            }
            for k in 0..nb {
                let idx = (j - 1) * nb + k;
                let c = idx * 3;
                let d0 = self.bl[c] * self.bis[c];
                let d1 = self.bl[c + 1] * self.bis[c + 1];
                let d2 = self.bl[c + 2] * self.bis[c + 2];
                let hyy = d0 + d1;
                let hys = d1 - d0;
                let hss = 2.0 * self.l2 + d0 + d1 + d2;
                self.shy[idx] = hys;
                self.shs[idx] = hss;
                self.hd[o + self.bidx[k]] += hyy - hys * hys / hss;
            }
        }
        for i in 0..m {
            for k in 0..nu {
                let c = (i * nu + k) * 2;
                self.rd[i * nu + k] =
                    self.r2[k] + self.ul[c] * self.uis[c] + self.ul[c + 1] * self.uis[c + 1];
            }
        }
        // Terminal P_N = diag(hd_N).
        let dn = self.dim(n);
        {
            let pn = &mut self.pm[n * nz * nz..n * nz * nz + dn * dn];
            pn.iter_mut().for_each(|v| *v = 0.0);
            for i in 0..dn {
                pn[i + i * dn] = self.hd[n * nz + i];
            }
        }
        let mut ok = true;
        for j in (0..n).rev() {
            let (at, bt, ni, no, nuj) = self.st.stage(j);
            let (pm_lo, pm_hi) = self.pm.split_at_mut((j + 1) * nz * nz);
            let s = StageFactor {
                pn: &pm_hi[..no * no],
                at,
                bt,
                rd: &self.rd[urange(j, nu, nuj)],
                hd: &self.hd[j * nz..j * nz + ni],
                ni,
                no,
                nuj,
            };
            let pj = if j > 0 {
                Some(&mut pm_lo[j * nz * nz..j * nz * nz + ni * ni])
            } else {
                None
            };
            let km = &mut self.km[j * nu * nz..j * nu * nz + nuj * ni];
            let lre = &mut self.lre[j * nu * nu..j * nu * nu + nuj * nuj];
            if !factor_stage(&s, pj, km, lre, &mut self.pa, &mut self.pb, &mut self.gm) {
                ok = false;
                break;
            }
        }
        ok
    }

    /// Gradient of the LQ problem for complementarity targets (urc, brc), then the
    /// Riccati solve and the recovery of every direction.
    fn solve_direction(&mut self) {
        let (n, m, nx, nu, nb, nz) = (self.n, self.m, self.nx, self.nu, self.nb, self.nz);
        // LQ gradient: ∇f + Cᵀλ + Cᵀ S⁻¹(Λ r_p − r_c), σ eliminated.
        for j in 1..=n {
            let w = if j == n { &self.p2 } else { &self.w2 };
            let o = j * nz;
            for i in 0..nx {
                self.hg[o + i] = w[i] * (self.x[j * nx + i] - self.rf[j * nx + i]);
            }
            if self.tail && j >= m {
                for k in 0..nu {
                    self.hg[o + nx + k] = if j < n {
                        self.r2[k] * self.u[(m - 1) * nu + k]
                    } else {
                        0.0
                    };
                }
            }
            for k in 0..nb {
                let idx = (j - 1) * nb + k;
                let c = idx * 3;
                let mut wv = [0.0; 3];
                for t in 0..3 {
                    wv[t] = (self.bl[c + t] * self.brp[c + t] - self.brc[c + t]) * self.bis[c + t];
                }
                let gy = self.bl[c] - self.bl[c + 1] + wv[0] - wv[1];
                let gs = 2.0 * self.l2 * self.sg[idx] + self.l1
                    - self.bl[c]
                    - self.bl[c + 1]
                    - self.bl[c + 2]
                    - wv[0]
                    - wv[1]
                    - wv[2];
                self.sgs[idx] = gs;
                self.hg[o + self.bidx[k]] += gy - self.shy[idx] * gs / self.shs[idx];
            }
        }
        for i in 0..m {
            for k in 0..nu {
                let c = (i * nu + k) * 2;
                let w0 = (self.ul[c] * self.urp[c] - self.urc[c]) * self.uis[c];
                let w1 = (self.ul[c + 1] * self.urp[c + 1] - self.urc[c + 1]) * self.uis[c + 1];
                self.rg[i * nu + k] =
                    self.r2[k] * self.u[i * nu + k] + self.ul[c] - self.ul[c + 1] + w0 - w1;
            }
        }
        // Backward vector pass.
        let dn = self.dim(n);
        self.pv[n * nz..n * nz + dn].copy_from_slice(&self.hg[n * nz..n * nz + dn]);
        for j in (0..n).rev() {
            let (at, bt, ni, no, nuj) = self.st.stage(j);
            let (pv_lo, pv_hi) = self.pv.split_at_mut((j + 1) * nz);
            let s = StageVec {
                pn: &self.pm[(j + 1) * nz * nz..(j + 1) * nz * nz + no * no],
                pnv: &pv_hi[..no],
                bj: &self.bv[j * nz..j * nz + no],
                at,
                bt,
                rg: &self.rg[urange(j, nu, nuj)],
                hg: &self.hg[j * nz..j * nz + ni],
                lre: &self.lre[j * nu * nu..j * nu * nu + nuj * nuj],
                km: &self.km[j * nu * nz..j * nu * nz + nuj * ni],
                ni,
                no,
                nuj,
            };
            let pj = if j > 0 {
                Some(&mut pv_lo[j * nz..j * nz + ni])
            } else {
                None
            };
            vec_stage_any(
                &s,
                &mut self.kv[j * nu..j * nu + nuj],
                pj,
                &mut self.wv,
                &mut self.ge,
            );
        }
        // Forward pass: Δu, Δz, new costates π⁺ = −(P Δz + p) (x-part).
        self.dz[..nx].iter_mut().for_each(|v| *v = 0.0);
        for j in 0..n {
            let (at, bt, ni, no, nuj) = self.st.stage(j);
            let (dz_lo, dz_hi) = self.dz.split_at_mut((j + 1) * nz);
            let s = StageFwd {
                at,
                bt,
                km: &self.km[j * nu * nz..j * nu * nz + nuj * ni],
                kv: &self.kv[j * nu..j * nu + nuj],
                dzj: &dz_lo[j * nz..j * nz + ni],
                bj: &self.bv[j * nz..j * nz + no],
                pn: &self.pm[(j + 1) * nz * nz..(j + 1) * nz * nz + no * no],
                pnv: &self.pv[(j + 1) * nz..(j + 1) * nz + no],
                ni,
                no,
                nuj,
            };
            fwd_stage_any(
                &s,
                &mut self.du[urange(j, nu, nuj)],
                &mut dz_hi[..no],
                &mut self.pin[j * nx..j * nx + nx],
            );
        }
        // Recover Δσ, Δs, Δλ.
        for i in 0..m {
            for k in 0..nu {
                let c = (i * nu + k) * 2;
                let dy = self.du[i * nu + k];
                self.dus[c] = -self.urp[c] - dy;
                self.dus[c + 1] = -self.urp[c + 1] + dy;
                for t in 0..2 {
                    self.dul[c + t] =
                        (-self.urc[c + t] - self.ul[c + t] * self.dus[c + t]) * self.uis[c + t];
                }
            }
        }
        for j in 1..=n {
            for k in 0..nb {
                let idx = (j - 1) * nb + k;
                let c = idx * 3;
                let dy = self.dz[j * nz + self.bidx[k]];
                let ds = -(self.sgs[idx] + self.shy[idx] * dy) / self.shs[idx];
                self.dsg[idx] = ds;
                self.dbs[c] = -self.brp[c] - dy + ds;
                self.dbs[c + 1] = -self.brp[c + 1] + dy + ds;
                self.dbs[c + 2] = -self.brp[c + 2] + ds;
                for t in 0..3 {
                    self.dbl[c + t] =
                        (-self.brc[c + t] - self.bl[c + t] * self.dbs[c + t]) * self.bis[c + t];
                }
            }
        }
    }

    /// Largest α ≤ 1 keeping s + αΔs ≥ 0 and λ + αΔλ ≥ 0.
    fn max_step(&self) -> f64 {
        min_ratio(&self.us, &self.dus)
            .min(min_ratio(&self.ul, &self.dul))
            .min(min_ratio(&self.bs, &self.dbs))
            .min(min_ratio(&self.bl, &self.dbl))
            .min(1.0)
    }

    fn solve(&mut self, deadline: Option<Instant>, max_iter: u32) -> BlockResult {
        self.init();
        let mut iter = 0u32;
        let n_ineq = (self.us.len() + self.bs.len()) as f64;
        loop {
            let (ok, mu) = self.residuals();
            if ok {
                return BlockResult {
                    status: SolveStatus::Solved,
                    iterations: iter,
                };
            }
            if !mu.is_finite() {
                return BlockResult {
                    status: SolveStatus::NumericalError,
                    iterations: iter,
                };
            }
            if iter >= max_iter {
                return BlockResult {
                    status: SolveStatus::MaxIterations,
                    iterations: iter,
                };
            }
            if let Some(d) = deadline {
                if Instant::now() >= d {
                    return BlockResult {
                        status: SolveStatus::MaxTime,
                        iterations: iter,
                    };
                }
            }
            if !self.factor() {
                return BlockResult {
                    status: SolveStatus::NumericalError,
                    iterations: iter,
                };
            }
            // Predictor.
            for (rc, (s, l)) in self.urc.iter_mut().zip(self.us.iter().zip(&self.ul)) {
                *rc = s * l;
            }
            for (rc, (s, l)) in self.brc.iter_mut().zip(self.bs.iter().zip(&self.bl)) {
                *rc = s * l;
            }
            self.solve_direction();
            let a_aff = self.max_step();
            let mut gap_aff = 0.0;
            for t in 0..self.us.len() {
                gap_aff += (self.us[t] + a_aff * self.dus[t]) * (self.ul[t] + a_aff * self.dul[t]);
            }
            for t in 0..self.bs.len() {
                gap_aff += (self.bs[t] + a_aff * self.dbs[t]) * (self.bl[t] + a_aff * self.dbl[t]);
            }
            let mu_aff = if n_ineq > 0.0 { gap_aff / n_ineq } else { 0.0 };
            let sigma = if mu > 0.0 {
                (mu_aff / mu).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };
            // Corrector: r_c = s∘λ + Δs_aff∘Δλ_aff − σμ.
            self.aus.copy_from_slice(&self.dus);
            self.aul.copy_from_slice(&self.dul);
            self.abs.copy_from_slice(&self.dbs);
            self.abl.copy_from_slice(&self.dbl);
            for t in 0..self.us.len() {
                self.urc[t] = self.us[t] * self.ul[t] + self.aus[t] * self.aul[t] - sigma * mu;
            }
            for t in 0..self.bs.len() {
                self.brc[t] = self.bs[t] * self.bl[t] + self.abs[t] * self.abl[t] - sigma * mu;
            }
            self.solve_direction();
            let alpha = (TAU * self.max_step()).min(1.0);
            // Update.
            let (nx, nz) = (self.nx, self.nz);
            for (u, d) in self.u.iter_mut().zip(&self.du) {
                *u += alpha * d;
            }
            for j in 1..=self.n {
                for i in 0..nx {
                    self.x[j * nx + i] += alpha * self.dz[j * nz + i];
                }
            }
            for (v, d) in self.sg.iter_mut().zip(&self.dsg) {
                *v += alpha * d;
            }
            for (v, d) in self.pi.iter_mut().zip(&self.pin) {
                *v += alpha * (d - *v);
            }
            for (v, d) in self.us.iter_mut().zip(&self.dus) {
                *v += alpha * d;
            }
            for (v, d) in self.ul.iter_mut().zip(&self.dul) {
                *v += alpha * d;
            }
            for (v, d) in self.bs.iter_mut().zip(&self.dbs) {
                *v += alpha * d;
            }
            for (v, d) in self.bl.iter_mut().zip(&self.dbl) {
                *v += alpha * d;
            }
            iter += 1;
        }
    }
}

/// Inputs of one stage of the Riccati factorisation (column-major slices).
struct StageFactor<'a> {
    /// P_{j+1} (no×no).
    pn: &'a [f64],
    /// Ã (no×ni), B̃ (no×nuj).
    at: &'a [f64],
    bt: &'a [f64],
    /// Input and state Hessian diagonals (nuj, ni).
    rd: &'a [f64],
    hd: &'a [f64],
    ni: usize,
    no: usize,
    nuj: usize,
}

/// One factorisation stage: K_j into `km`, the Cholesky factor of Re into `lre`, and
/// P_j into `pj` (skipped at stage 0). Fixed-size kernels for the block sizes of the
/// hover model (and of a fully coupled one), a runtime-size kernel otherwise.
fn factor_stage(
    s: &StageFactor,
    pj: Option<&mut [f64]>,
    km: &mut [f64],
    lre: &mut [f64],
    pa: &mut [f64],
    pb: &mut [f64],
    gm: &mut [f64],
) -> bool {
    macro_rules! fixed {
        ($(($no:literal, $ni:literal, $nu:literal)),*) => {
            match (s.no, s.ni, s.nuj) {
                $(($no, $ni, $nu) => return factor_fixed::<$no, $ni, $nu>(s, pj, km, lre),)*
                (no, ni, 0) if no == ni => {}
                _ => {}
            }
        };
    }
    fixed!(
        (5, 5, 1),
        (2, 2, 1),
        (1, 1, 1),
        (6, 5, 1),
        (3, 2, 1),
        (2, 1, 1),
        (13, 13, 4),
        (17, 13, 4)
    );
    macro_rules! tail {
        ($($no:literal),*) => {
            match (s.no, s.nuj) {
                $(($no, 0) => return factor_tail::<$no>(s, pj),)*
                _ => {}
            }
        };
    }
    tail!(6, 3, 2, 17);
    factor_dyn(s, pj, km, lre, pa, pb, gm)
}

fn factor_fixed<const NO: usize, const NI: usize, const NUJ: usize>(
    s: &StageFactor,
    pj: Option<&mut [f64]>,
    km: &mut [f64],
    lre: &mut [f64],
) -> bool {
    let p = SMatrixView::<f64, NO, NO>::from_slice(s.pn);
    let a = SMatrixView::<f64, NO, NI>::from_slice(s.at);
    let b = SMatrixView::<f64, NO, NUJ>::from_slice(s.bt);
    let pa = p * a;
    let pb = p * b;
    let mut re = b.transpose() * pb;
    for i in 0..NUJ {
        re[(i, i)] += s.rd[i];
    }
    let g = b.transpose() * pa;
    let Some(ch) = re.cholesky() else {
        return false;
    };
    let k = -ch.solve(&g);
    lre.copy_from_slice(ch.l_dirty().as_slice());
    km.copy_from_slice(k.as_slice());
    if let Some(pj) = pj {
        let mut pn = a.transpose() * pa + g.transpose() * k;
        for i in 0..NI {
            pn[(i, i)] += s.hd[i];
        }
        pn = (pn + pn.transpose()) * 0.5;
        pj.copy_from_slice(pn.as_slice());
    }
    true
}

fn factor_tail<const NO: usize>(s: &StageFactor, pj: Option<&mut [f64]>) -> bool {
    let p = SMatrixView::<f64, NO, NO>::from_slice(s.pn);
    let a = SMatrixView::<f64, NO, NO>::from_slice(s.at);
    if let Some(pj) = pj {
        let mut pn = a.transpose() * (p * a);
        for i in 0..NO {
            pn[(i, i)] += s.hd[i];
        }
        pn = (pn + pn.transpose()) * 0.5;
        pj.copy_from_slice(pn.as_slice());
    }
    true
}

/// Runtime-size factorisation stage, skipping the structural zeros of Ã and B̃.
fn factor_dyn(
    s: &StageFactor,
    pj: Option<&mut [f64]>,
    km: &mut [f64],
    lre: &mut [f64],
    pa: &mut [f64],
    pb: &mut [f64],
    gm: &mut [f64],
) -> bool {
    let (ni, no, nuj) = (s.ni, s.no, s.nuj);
    let (at, bt, pn) = (s.at, s.bt, s.pn);
    // PA = P Ã (no×ni), PB = P B̃ (no×nuj).
    for c in 0..ni {
        let col = &mut pa[c * no..c * no + no];
        col.iter_mut().for_each(|v| *v = 0.0);
        for l in 0..no {
            let alc = at[l + c * no];
            if alc != 0.0 {
                for (r, v) in col.iter_mut().enumerate() {
                    *v += pn[r + l * no] * alc;
                }
            }
        }
    }
    for c in 0..nuj {
        let col = &mut pb[c * no..c * no + no];
        col.iter_mut().for_each(|v| *v = 0.0);
        for l in 0..no {
            let blc = bt[l + c * no];
            if blc != 0.0 {
                for (r, v) in col.iter_mut().enumerate() {
                    *v += pn[r + l * no] * blc;
                }
            }
        }
    }
    // Re = diag(rd) + B̃ᵀ P B̃, Cholesky in place (lower).
    for c in 0..nuj {
        for r in c..nuj {
            let mut v = 0.0;
            for l in 0..no {
                v += bt[l + r * no] * pb[l + c * no];
            }
            if r == c {
                v += s.rd[r];
            }
            lre[r + c * nuj] = v;
        }
    }
    for c in 0..nuj {
        let mut d = lre[c + c * nuj];
        for l in 0..c {
            d -= lre[c + l * nuj] * lre[c + l * nuj];
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        lre[c + c * nuj] = d;
        for r in c + 1..nuj {
            let mut v = lre[r + c * nuj];
            for l in 0..c {
                v -= lre[r + l * nuj] * lre[c + l * nuj];
            }
            lre[r + c * nuj] = v / d;
        }
        for r in 0..c {
            lre[r + c * nuj] = 0.0;
        }
    }
    // G = B̃ᵀ P Ã (nuj×ni), K = −Re⁻¹ G.
    for c in 0..ni {
        for r in 0..nuj {
            let mut v = 0.0;
            for l in 0..no {
                v += bt[l + r * no] * pa[l + c * no];
            }
            gm[r + c * nuj] = v;
        }
        let kc = &mut km[c * nuj..c * nuj + nuj];
        kc.copy_from_slice(&gm[c * nuj..c * nuj + nuj]);
        chol_solve_neg(lre, nuj, kc);
    }
    // P_j = diag(hd) + ÃᵀPÃ + GᵀK.
    if let Some(pj) = pj {
        for c in 0..ni {
            for r in 0..=c {
                let mut v = 0.0;
                for l in 0..no {
                    let alr = at[l + r * no];
                    if alr != 0.0 {
                        v += alr * pa[l + c * no];
                    }
                }
                for l in 0..nuj {
                    v += gm[l + r * nuj] * km[l + c * nuj];
                }
                if r == c {
                    v += s.hd[r];
                }
                pj[r + c * ni] = v;
                pj[c + r * ni] = v;
            }
        }
    }
    true
}

/// Inputs of one stage of the backward vector pass.
struct StageVec<'a> {
    pn: &'a [f64],
    pnv: &'a [f64],
    bj: &'a [f64],
    at: &'a [f64],
    bt: &'a [f64],
    rg: &'a [f64],
    hg: &'a [f64],
    lre: &'a [f64],
    km: &'a [f64],
    ni: usize,
    no: usize,
    nuj: usize,
}

/// w = P b + p, g = r̃ + B̃ᵀw, k = −Re⁻¹g, p_j = q̃ + Ãᵀw + Kᵀg (p_j skipped at stage 0).
fn vec_stage(s: &StageVec, kv: &mut [f64], pj: Option<&mut [f64]>, wv: &mut [f64], ge: &mut [f64]) {
    let (ni, no, nuj) = (s.ni, s.no, s.nuj);
    let wv = &mut wv[..no];
    wv.copy_from_slice(s.pnv);
    for c in 0..no {
        let bc = s.bj[c];
        if bc != 0.0 {
            for (r, w) in wv.iter_mut().enumerate() {
                *w += s.pn[r + c * no] * bc;
            }
        }
    }
    for r in 0..nuj {
        let mut v = s.rg[r];
        for l in 0..no {
            v += s.bt[l + r * no] * wv[l];
        }
        ge[r] = v;
    }
    kv.copy_from_slice(&ge[..nuj]);
    chol_solve_neg(s.lre, nuj, kv);
    if let Some(pj) = pj {
        for r in 0..ni {
            let mut v = s.hg[r];
            for l in 0..no {
                v += s.at[l + r * no] * wv[l];
            }
            for l in 0..nuj {
                v += s.km[l + r * nuj] * ge[l];
            }
            pj[r] = v;
        }
    }
}

/// Inputs of one stage of the forward pass.
struct StageFwd<'a> {
    at: &'a [f64],
    bt: &'a [f64],
    km: &'a [f64],
    kv: &'a [f64],
    dzj: &'a [f64],
    bj: &'a [f64],
    pn: &'a [f64],
    pnv: &'a [f64],
    ni: usize,
    no: usize,
    nuj: usize,
}

/// Δu = KΔz + k, Δz⁺ = ÃΔz + B̃Δu + b, π⁺ = −(P⁺Δz⁺ + p⁺) on the first nx rows.
fn fwd_stage(s: &StageFwd, du: &mut [f64], dzn: &mut [f64], pin: &mut [f64]) {
    let (ni, no, nuj) = (s.ni, s.no, s.nuj);
    for r in 0..nuj {
        let mut v = s.kv[r];
        for c in 0..ni {
            v += s.km[r + c * nuj] * s.dzj[c];
        }
        du[r] = v;
    }
    dzn.copy_from_slice(s.bj);
    for c in 0..ni {
        let v = s.dzj[c];
        if v != 0.0 {
            for (r, d) in dzn.iter_mut().enumerate() {
                *d += s.at[r + c * no] * v;
            }
        }
    }
    for c in 0..nuj {
        let v = du[c];
        for (r, d) in dzn.iter_mut().enumerate() {
            *d += s.bt[r + c * no] * v;
        }
    }
    for (r, p) in pin.iter_mut().enumerate() {
        let mut v = s.pnv[r];
        for c in 0..no {
            v += s.pn[r + c * no] * dzn[c];
        }
        *p = -v;
    }
}

/// Fixed-size [`vec_stage`] for the common block sizes, runtime-size otherwise.
fn vec_stage_any(
    s: &StageVec,
    kv: &mut [f64],
    pj: Option<&mut [f64]>,
    wv: &mut [f64],
    ge: &mut [f64],
) {
    macro_rules! fixed {
        ($(($no:literal, $ni:literal, $nu:literal)),*) => {
            match (s.no, s.ni, s.nuj) {
                $(($no, $ni, $nu) => return vec_fixed::<$no, $ni, $nu>(s, kv, pj),)*
                _ => {}
            }
        };
    }
    fixed!(
        (5, 5, 1),
        (2, 2, 1),
        (1, 1, 1),
        (6, 5, 1),
        (3, 2, 1),
        (2, 1, 1),
        (6, 6, 0),
        (3, 3, 0),
        (2, 2, 0),
        (13, 13, 4),
        (17, 13, 4),
        (17, 17, 0)
    );
    vec_stage(s, kv, pj, wv, ge)
}

fn vec_fixed<const NO: usize, const NI: usize, const NUJ: usize>(
    s: &StageVec,
    kv: &mut [f64],
    pj: Option<&mut [f64]>,
) {
    let p = SMatrixView::<f64, NO, NO>::from_slice(s.pn);
    let w =
        p * SVectorView::<f64, NO>::from_slice(s.bj) + SVectorView::<f64, NO>::from_slice(s.pnv);
    let b = SMatrixView::<f64, NO, NUJ>::from_slice(s.bt);
    let g = SVectorView::<f64, NUJ>::from_slice(s.rg) + b.transpose() * w;
    kv.copy_from_slice(g.as_slice());
    chol_solve_neg(s.lre, NUJ, kv);
    if let Some(pj) = pj {
        let a = SMatrixView::<f64, NO, NI>::from_slice(s.at);
        let k = SMatrixView::<f64, NUJ, NI>::from_slice(s.km);
        let v = SVectorView::<f64, NI>::from_slice(s.hg) + a.transpose() * w + k.transpose() * g;
        pj.copy_from_slice(v.as_slice());
    }
}

/// Fixed-size [`fwd_stage`] for the common block sizes, runtime-size otherwise.
fn fwd_stage_any(s: &StageFwd, du: &mut [f64], dzn: &mut [f64], pin: &mut [f64]) {
    macro_rules! fixed {
        ($(($no:literal, $ni:literal, $nu:literal)),*) => {
            match (s.no, s.ni, s.nuj) {
                $(($no, $ni, $nu) => return fwd_fixed::<$no, $ni, $nu>(s, du, dzn, pin),)*
                _ => {}
            }
        };
    }
    fixed!(
        (5, 5, 1),
        (2, 2, 1),
        (1, 1, 1),
        (6, 5, 1),
        (3, 2, 1),
        (2, 1, 1),
        (6, 6, 0),
        (3, 3, 0),
        (2, 2, 0),
        (13, 13, 4),
        (17, 13, 4),
        (17, 17, 0)
    );
    fwd_stage(s, du, dzn, pin)
}

fn fwd_fixed<const NO: usize, const NI: usize, const NUJ: usize>(
    s: &StageFwd,
    du: &mut [f64],
    dzn: &mut [f64],
    pin: &mut [f64],
) {
    let dz = SVectorView::<f64, NI>::from_slice(s.dzj);
    let k = SMatrixView::<f64, NUJ, NI>::from_slice(s.km);
    let u = k * dz + SVectorView::<f64, NUJ>::from_slice(s.kv);
    let a = SMatrixView::<f64, NO, NI>::from_slice(s.at);
    let b = SMatrixView::<f64, NO, NUJ>::from_slice(s.bt);
    let zn = a * dz + b * u + SVectorView::<f64, NO>::from_slice(s.bj);
    let p = SMatrixView::<f64, NO, NO>::from_slice(s.pn);
    let c = p * zn + SVectorView::<f64, NO>::from_slice(s.pnv);
    du.copy_from_slice(u.as_slice());
    dzn.copy_from_slice(zn.as_slice());
    for (r, v) in pin.iter_mut().enumerate() {
        *v = -c[r];
    }
}

/// min over dᵢ < 0 of −vᵢ/dᵢ (∞ if none), with four independent accumulators so the
/// loop is not one long dependency chain.
fn min_ratio(v: &[f64], d: &[f64]) -> f64 {
    let mut acc = [f64::INFINITY; 4];
    let (vc, dc) = (v.chunks_exact(4), d.chunks_exact(4));
    let (vr, dr) = (vc.remainder(), dc.remainder());
    for (x, dx) in vc.zip(dc) {
        for l in 0..4 {
            let r = if dx[l] < 0.0 {
                -x[l] / dx[l]
            } else {
                f64::INFINITY
            };
            acc[l] = if r < acc[l] { r } else { acc[l] };
        }
    }
    for (x, dx) in vr.iter().zip(dr) {
        let r = if *dx < 0.0 { -x / dx } else { f64::INFINITY };
        acc[0] = if r < acc[0] { r } else { acc[0] };
    }
    acc[0].min(acc[1]).min(acc[2].min(acc[3]))
}

/// Solve L Lᵀ y = −y in place (L lower, column-major n×n).
#[inline]
fn chol_solve_neg(l: &[f64], n: usize, y: &mut [f64]) {
    if n == 1 {
        y[0] = -y[0] / (l[0] * l[0]);
        return;
    }
    for r in 0..n {
        let mut s = -y[r];
        for c in 0..r {
            s -= l[r + c * n] * y[c];
        }
        y[r] = s / l[r + r * n];
    }
    for r in (0..n).rev() {
        let mut s = y[r];
        for c in r + 1..n {
            s -= l[c + r * n] * y[c];
        }
        y[r] = s / l[r + r * n];
    }
}

impl QpSolver for RiccatiQp {
    fn name(&self) -> &'static str {
        "riccati"
    }

    fn solve(&mut self, x0: &State, refs: &[State], plan: &mut Plan) -> SolveInfo {
        let started = Instant::now();
        let pr = &self.problem;
        let deadline = if pr.time_limit_s.is_finite() && pr.time_limit_s >= 0.0 {
            started.checked_add(Duration::from_secs_f64(pr.time_limit_s))
        } else {
            None
        };
        let mut status = SolveStatus::Solved;
        let mut iterations = 0;
        for blk in self.blocks.iter_mut() {
            let nx = blk.nx;
            for (l, &s) in blk.sx.iter().enumerate() {
                blk.x[l] = x0[s];
                for j in 0..=pr.n {
                    blk.rf[j * nx + l] = refs[j][s];
                }
            }
            let r = blk.solve(deadline, pr.max_iterations);
            iterations = iterations.max(r.iterations);
            if r.status != SolveStatus::Solved && status == SolveStatus::Solved {
                status = r.status;
            }
        }
        plan.x[0] = *x0;
        for blk in &self.blocks {
            for (l, &s) in blk.sx.iter().enumerate() {
                for j in 1..=pr.n {
                    plan.x[j][s] = blk.x[j * blk.nx + l];
                }
            }
            for (l, &s) in blk.su.iter().enumerate() {
                for i in 0..pr.m {
                    plan.u[i][s] = pr.u0[s] + blk.u[i * blk.nu + l];
                }
            }
        }
        plan.objective = pr.objective(x0, refs, &plan.u);
        SolveInfo { status, iterations }
    }
}

/// The input slice of stage j (empty for the tail stages, which have no input).
#[inline]
fn urange(j: usize, nu: usize, nuj: usize) -> std::ops::Range<usize> {
    if nuj == 0 {
        0..0
    } else {
        j * nu..j * nu + nuj
    }
}
