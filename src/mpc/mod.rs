//! Control (paper sections 3–4): references and trajectories, the LQR baseline, and the
//! constrained linear MPC with its QP solvers. Builds on `model`.
