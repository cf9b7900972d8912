//! Theorem 2 solved as the thesis says: (C.15)-(C.17) by cone complementarity linearisation
//! inside a decreasing sequence on gamma.
//!
//! For a fixed gamma the variables are P, Q (5x5 symmetric) and K (1x3):
//!
//! ```text
//!     [ -Q   Acl   Bcl    0    ]
//!     [  *   -P     0    Ccl'  ]  < 0      (C.15)     [ P  I ]
//!     [  *    *   -g I   Dcl'  ]                      [ I  Q ] >= 0   (C.16)   P Q = I  (C.17)
//!     [  *    *     *   -g I   ]
//! ```
//!
//! with (C.14)'s `Acl = Abar + Bbar K Cbar`, `Bcl = Bbar K Dbar + B1bar`, `Ccl = E + F K Cbar`,
//! `Dcl = D0 + F K Dbar` (affine in K). With `Q = P^-1` this is the discrete bounded real
//! lemma (C.18) after the congruence diag(P^-1, I, I, I), so it holds iff (C.14) is stable and
//! `|T|_inf < gamma`. CCL relaxes (C.17) to (C.16) and minimises `trace(P_k Q + Q_k P)`;
//! each linearised SDP's K is tested with the true closed-loop norm (the callback accepts as
//! soon as `|T_K|_inf < gamma`, the BMI's own meaning).
//!
//! Where the first linearisation is made ([`CclStart`]):
//! - `BestGain` (default): at `(P0, P0^-1)`, P0 a bounded-real certificate of the best gain so
//!   far (the start gain at first) at 1.01 times its norm. This is what "starting from a
//!   stabilising K" needs; the LMI layer's [`ccl`] takes no initial point, so [`ccl_from`]
//!   runs the same iteration (objective, stopping tests, log) from a given point.
//! - `Relaxation`: the LMI layer's [`ccl`] as it is, from the solver's point of the
//!   relaxation. That point has K close to 0 (an unstable loop) and a trace gap of about 5e5;
//!   on the EHA it needs about 30 iterations per gamma and gets much less far.
//!
//! The outer loop starts from a stabilising K0 (the Ziegler-Nichols PI by default), whose
//! verified norm gamma_0 the problem is known to reach, and asks CCL for
//! `gamma = ratio gamma_best` with `ratio = 0.9`; on success gamma_best becomes the new
//! gain's norm, on failure (CCL stalled, hit its iteration limit, or a solve failed) the
//! ratio moves halfway to 1 on a log scale (`ratio <- sqrt(ratio)`). It stops when
//! `1 - ratio < min_step`. A failure is not a proof that gamma is infeasible, except when the
//! convex relaxation itself is infeasible (recorded as `relaxation_infeasible`).
//!
//! Numerics: the LMI is written in balanced coordinates, which leave the norm unchanged: the
//! states are scaled by a diagonal similarity (Parlett-Reinsch balancing of the closed loop at
//! the start gain, powers of 2, the position fixed), and K = s .* Ks with s the magnitudes of the start gains and of the ideal
//! velocity feedforward, so that the entries of Ks are of order one.

use std::time::Duration;

use nalgebra::{DMatrix, DVector};

use super::error::HinfError;
use super::peak::peak;
use super::plant::HinfProblem;
use crate::ccl::{CclPair, CclSettings, CclStep, CclStop, ccl, ccl_from};
use crate::lmi::{Expr, Mat, Problem, Solution, SolveStatus, SolverSettings, SymBlocks};

/// Settings of [`hinf_pi_ff_ccl`](super::hinf_pi_ff_ccl).
#[derive(Debug, Clone, PartialEq)]
pub struct CclDesignSettings {
    /// The CCL run at each gamma (iteration limit, stopping tolerances, SDP settings).
    pub ccl: CclSettings,
    /// Start gain; `None` for the Ziegler-Nichols PI of the design model.
    pub start: Option<[f64; 3]>,
    /// Where each CCL run makes its first linearisation.
    pub start_point: CclStart,
    /// First ratio gamma / gamma_best asked for (in (0, 1)).
    pub ratio: f64,
    /// Stop when `1 - ratio < min_step`.
    pub min_step: f64,
    /// Largest number of gamma values tried.
    pub max_outer: usize,
    /// Write the LMI in balanced coordinates (off only for diagnosis).
    pub balance: bool,
    /// Relative agreement required between the accepted norm and eha-control's.
    pub verify_tol: f64,
}

impl Default for CclDesignSettings {
    fn default() -> Self {
        Self {
            ccl: CclSettings {
                max_iter: 30,
                tol: 1e-6,
                stall_tol: 1e-6,
                // Reduced accuracy is common near the optimum; the LMI layer still checks the
                // point and every gain is accepted on its true closed-loop norm only.
                solver: SolverSettings {
                    accept_almost_solved: true,
                    ..SolverSettings::default()
                },
                ..CclSettings::default()
            },
            start: None,
            start_point: CclStart::default(),
            ratio: 0.9,
            min_step: 2e-3,
            max_outer: 25,
            balance: true,
            verify_tol: 1e-6,
        }
    }
}

impl CclDesignSettings {
    /// Checks every field; the error names the field, its value and what is accepted.
    pub fn validate(&self) -> Result<(), HinfError> {
        let in_unit = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(HinfError::InvalidSetting {
                    field,
                    value: v.to_string(),
                    accepted: "a finite number in (0, 1)",
                })
            }
        };
        in_unit("ratio", self.ratio)?;
        in_unit("min_step", self.min_step)?;
        in_unit("verify_tol", self.verify_tol)?;
        if self.max_outer == 0 {
            return Err(HinfError::InvalidSetting {
                field: "max_outer",
                value: "0".into(),
                accepted: "at least 1",
            });
        }
        if let Some(k) = &self.start {
            super::plant::check_gain(k)?;
        }
        self.ccl.solver.validate()?;
        Ok(())
    }
}

/// The first linearisation point of each CCL run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CclStart {
    /// At the bounded-real certificate of the current best gain: `P0` from the BRL LMI with K
    /// fixed at `K_best` and gamma 1 % above its norm, `Q0 = P0^-1`, so that the first point
    /// satisfies (C.17) exactly and carries the stabilising start gain. The LMI layer's
    /// [`ccl`] takes no initial point, so this variant runs the same iteration here
    /// ([`ccl_from`]).
    #[default]
    BestGain,
    /// The LMI layer's [`ccl`] as it is: its first point is the solver's feasible point of the
    /// relaxation (C.15)-(C.16), which knows nothing of the start gain.
    Relaxation,
}

/// What the LMI layer reported for one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverRecord {
    /// clarabel's termination status.
    pub status: SolveStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// clarabel's primal residual.
    pub r_prim: f64,
    /// clarabel's dual residual.
    pub r_dual: f64,
    /// Objective at the returned point (for a CCL step its linearised trace).
    pub objective: f64,
    /// Largest relative violation of the independent eigenvalue check (negative: slack).
    pub worst_violation: f64,
    /// Wall time of the solve: assembly, set-up, clarabel and the check.
    pub solve_time: Duration,
}

impl From<&Solution> for SolverRecord {
    fn from(s: &Solution) -> Self {
        Self {
            status: s.status,
            iterations: s.iterations,
            r_prim: s.r_prim,
            r_dual: s.r_dual,
            objective: s.objective,
            worst_violation: s.worst_violation,
            solve_time: s.total_time,
        }
    }
}

/// One gamma of the outer sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct CclOuterStep {
    /// The gamma of (C.15).
    pub gamma: f64,
    /// Why CCL stopped at this gamma (`Accepted`: a K with `|T_K|_inf < gamma`).
    pub stop: CclStop,
    /// CCL's iteration log (empty when the initial solve failed).
    pub steps: Vec<CclStep>,
    /// The accepted gain and its peak gain.
    pub accepted: Option<([f64; 3], f64)>,
    /// The convex relaxation (C.15)-(C.16) is infeasible: gamma is a certified lower bound.
    pub relaxation_infeasible: bool,
    /// The last successful SDP of this gamma.
    pub solver: Option<SolverRecord>,
}

/// The iteration log of the CCL method.
#[derive(Debug, Clone, PartialEq)]
pub struct CclLog {
    /// One entry per gamma tried by the outer loop, in order.
    pub outer: Vec<CclOuterStep>,
    /// SDPs solved in total.
    pub sdp_solves: usize,
    /// The SDP that produced the returned gain (`None` if CCL never improved on the start).
    pub solver: Option<SolverRecord>,
    /// State and gain scalings used (x = T xs with T = diag(state_scales), K = s .* Ks).
    pub state_scales: [f64; 5],
    /// `s`: scale of each gain `[Kp Ki Kff]` (`K = s .* Ks`).
    pub gain_scales: [f64; 3],
}

/// The outcome of the outer loop (before verification).
pub(crate) struct CclOutcome {
    pub(crate) k: [f64; 3],
    pub(crate) gamma_solver: Option<f64>,
    pub(crate) log: CclLog,
}

/// The data of (C.15) in balanced coordinates: `xs = T^-1 xbar`, `K = Ks diag(s)`, active
/// rows of z only. `A + B Ks C` etc. are the scaled (C.14).
#[allow(non_snake_case)]
pub(crate) struct ScaledData {
    A: DMatrix<f64>,
    B: DMatrix<f64>,
    B1: DMatrix<f64>,
    C: DMatrix<f64>,
    D: DMatrix<f64>,
    E: DMatrix<f64>,
    D0: DMatrix<f64>,
    F: DMatrix<f64>,
}

#[allow(non_snake_case)]
impl ScaledData {
    pub(crate) fn new(problem: &HinfProblem, t: &[f64; 5], s: &[f64; 3]) -> Self {
        let aug = problem.augmented();
        let out = problem.output();
        let rows: Vec<usize> = (0..out.active.len()).filter(|&i| out.active[i]).collect();
        let dm = |m: &[f64], r: usize, c: usize| DMatrix::from_column_slice(r, c, m);
        let diag = |v: &[f64]| DMatrix::from_diagonal(&DVector::from_column_slice(v));
        let (T, S) = (diag(t), diag(s));
        let T_inv = diag(&t.map(|v| 1.0 / v));
        let pick =
            |m: DMatrix<f64>| DMatrix::from_fn(rows.len(), m.ncols(), |i, j| m[(rows[i], j)]);
        Self {
            A: &T_inv * dm(aug.abar.as_slice(), 5, 5) * &T,
            B: &T_inv * dm(aug.bbar.as_slice(), 5, 1),
            B1: &T_inv * dm(aug.b1bar.as_slice(), 5, 3),
            C: &S * dm(aug.cbar.as_slice(), 3, 5) * &T,
            D: &S * dm(aug.dbar.as_slice(), 3, 3),
            E: pick(dm(out.E.as_slice(), 3, 5)) * &T,
            D0: pick(dm(out.D0.as_slice(), 3, 3)),
            F: pick(dm(out.F.as_slice(), 3, 1)),
        }
    }

    fn q(&self) -> usize {
        self.E.nrows()
    }

    /// The LMI (C.15) at a fixed gamma, and the handles of P, Q and Ks.
    pub(crate) fn c15(&self, gamma: f64) -> Result<(Problem, CclPair, Mat), HinfError> {
        let mut lmi = Problem::new(format!("(C.15)-(C.16) at gamma = {gamma:.6e}"));
        let P = lmi.sym("P", 5);
        let Q = lmi.sym("Q", 5);
        let K = lmi.mat("Ks", 1, 3);
        let acl = &self.B * K * &self.C + &self.A;
        let bcl = &self.B * K * &self.D + &self.B1;
        let ccl_out = &self.F * K * &self.C + &self.E;
        let dcl = &self.F * K * &self.D + &self.D0;
        let c15 = SymBlocks::new(4)
            .set(0, 0, -Q)
            .set(0, 1, acl)
            .set(0, 2, bcl)
            .set(1, 1, -P)
            .set(1, 3, ccl_out.t())
            .set(2, 2, Expr::identity(3).scale(-gamma))
            .set(2, 3, dcl.t())
            .set(3, 3, Expr::identity(self.q()).scale(-gamma));
        lmi.lt0("(C.15)", c15)?;
        Ok((lmi, CclPair { x: P, y: Q }, K))
    }

    /// A bounded-real certificate of the fixed scaled gain `ks` at `gamma`: P > 0 with
    /// `[[A'PA - P, A'PB, C'], [*, B'PB - gamma I, D'], [*, *, -gamma I]] < 0` for the closed
    /// loop, i.e. (C.15) with `Q = P^-1` after a Schur complement. Returns `(P, P^-1)`.
    pub(crate) fn certificate(
        &self,
        ks: &[f64; 3],
        gamma: f64,
        settings: &crate::lmi::SolverSettings,
    ) -> Result<(DMatrix<f64>, DMatrix<f64>), HinfError> {
        let k = DMatrix::from_row_slice(1, 3, ks);
        let a = &self.A + &self.B * &k * &self.C;
        let b = &self.B1 + &self.B * &k * &self.D;
        let c = &self.E + &self.F * &k * &self.C;
        let d = &self.D0 + &self.F * &k * &self.D;
        let mut lmi = Problem::new(format!(
            "bounded real lemma of the start gain at gamma = {gamma:.6e}"
        ));
        let P = lmi.sym("P", 5);
        let (at, bt) = (a.transpose(), b.transpose());
        let brl = SymBlocks::new(3)
            .set(0, 0, &at * P * &a - P)
            .set(0, 1, &at * P * &b)
            .set(0, 2, Expr::constant(&c.transpose()))
            .set(1, 1, &bt * P * &b - Expr::identity(3).scale(gamma))
            .set(1, 2, Expr::constant(&d.transpose()))
            .set(2, 2, Expr::identity(self.q()).scale(-gamma));
        lmi.lt0("bounded real lemma", brl)?;
        lmi.gt0("P > 0", P)?;
        let sol = lmi.solve(settings)?;
        let p = sol.value_sym(P)?;
        let q = p.clone().try_inverse().ok_or(HinfError::InvalidSetting {
            field: "start gain",
            value: format!("{ks:?} (scaled)"),
            accepted: "a gain whose bounded-real certificate P is invertible",
        })?;
        Ok((p, (&q + q.transpose()) * 0.5))
    }
}

/// Diagonal similarity of the states from Parlett-Reinsch balancing (powers of 2) of the
/// closed loop (C.14) at the start gain, restricted to the plant states and the error sum (the
/// stored r_{k-1} has a zero row), normalised so that the position keeps unit scale; r_{k-1}
/// gets the position's scale.
pub(crate) fn state_scales(problem: &HinfProblem, k0: &[f64; 3]) -> [f64; 5] {
    const N: usize = 4;
    let acl = problem.augmented().closed_loop(*k0);
    let mut d = [1.0f64; N];
    for _ in 0..100 {
        let mut changed = false;
        for i in 0..N {
            let (mut c, mut r) = (0.0, 0.0);
            for j in (0..N).filter(|&j| j != i) {
                c += (acl[(j, i)] * d[i] / d[j]).abs();
                r += (acl[(i, j)] * d[j] / d[i]).abs();
            }
            if !(c > 0.0 && r > 0.0 && c.is_finite() && r.is_finite()) {
                continue;
            }
            let (mut f, mut cc, mut rr) = (1.0, c, r);
            while cc < rr / 2.0 {
                (cc, rr, f) = (cc * 2.0, rr / 2.0, f * 2.0);
            }
            while cc > rr * 2.0 {
                (cc, rr, f) = (cc / 2.0, rr * 2.0, f / 2.0);
            }
            if cc + rr < 0.95 * (c + r) {
                d[i] *= f;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    [1.0, d[1] / d[0], d[2] / d[0], d[3] / d[0], 1.0]
}

/// The certificate of the best gain is computed at this multiple of its norm.
const CERTIFICATE_MARGIN: f64 = 1.01;

/// The outer decreasing sequence on gamma (see the module documentation).
pub(crate) fn solve(
    problem: &HinfProblem,
    start: [f64; 3],
    start_gamma: f64,
    settings: &CclDesignSettings,
) -> Result<CclOutcome, HinfError> {
    let t = if settings.balance {
        state_scales(problem, &start)
    } else {
        [1.0; 5]
    };
    let s = if settings.balance {
        problem.gain_scales(&start)
    } else {
        [1.0; 3]
    };
    let mut log = CclLog {
        outer: Vec::new(),
        sdp_solves: 0,
        solver: None,
        state_scales: t,
        gain_scales: s,
    };
    let data = ScaledData::new(problem, &t, &s);
    let (mut k_best, mut gamma_best, mut gamma_solver) = (start, start_gamma, None);
    let mut ratio = settings.ratio;
    for _ in 0..settings.max_outer {
        if 1.0 - ratio < settings.min_step {
            break;
        }
        let gamma = ratio * gamma_best;
        let (mut lmi, pair, k_var) = data.c15(gamma)?;
        let accept = |sol: &Solution| {
            let ks = sol.value_mat(k_var)?;
            let k = [0, 1, 2].map(|j| ks[(0, j)] * s[j]);
            Ok(peak(problem, &k)
                .filter(|p| p.gamma < gamma)
                .map(|p| (k, p.gamma)))
        };
        let (outcome, extra_solves) = match settings.start_point {
            CclStart::Relaxation => (ccl(&lmi, pair, &settings.ccl, accept).map(Some), 0),
            CclStart::BestGain => {
                let ks = [0, 1, 2].map(|j| k_best[j] / s[j]);
                let run = data
                    .certificate(&ks, gamma_best * CERTIFICATE_MARGIN, &settings.ccl.solver)
                    .map_err(|e| match e {
                        HinfError::Lmi(e) => e,
                        other => crate::lmi::LmiError::Setup {
                            problem: "bounded real lemma of the start gain".into(),
                            message: other.to_string(),
                        },
                    })
                    .and_then(|(p0, q0)| {
                        let coupling = SymBlocks::new(2)
                            .set(0, 0, pair.x)
                            .set(0, 1, Expr::identity(5))
                            .set(1, 1, pair.y);
                        lmi.ge0("(C.16) [P I; I Q] >= 0", coupling)?;
                        ccl_from(&lmi, pair, p0, q0, &settings.ccl, accept)
                    });
                (run, 1)
            }
        };
        log.sdp_solves += extra_solves;
        let step = match outcome {
            Ok(Some(report)) => {
                log.sdp_solves += report
                    .steps
                    .iter()
                    .filter(|s| s.solver_iterations > 0)
                    .count();
                CclOuterStep {
                    gamma,
                    stop: report.stop.clone(),
                    solver: Some(SolverRecord::from(&report.last)),
                    steps: report.steps,
                    accepted: report.accepted,
                    relaxation_infeasible: false,
                }
            }
            Ok(None) => CclOuterStep {
                gamma,
                stop: CclStop::MaxIterations,
                steps: Vec::new(),
                accepted: None,
                relaxation_infeasible: false,
                solver: None,
            },
            Err(e) => {
                log.sdp_solves += 1;
                CclOuterStep {
                    gamma,
                    relaxation_infeasible: matches!(e, crate::lmi::LmiError::Infeasible { .. }),
                    stop: CclStop::SolverFailed(e),
                    steps: Vec::new(),
                    accepted: None,
                    solver: None,
                }
            }
        };
        if let Some((k, g)) = step.accepted {
            k_best = k;
            gamma_best = g;
            gamma_solver = Some(gamma);
            log.solver = step.solver;
        } else {
            ratio = ratio.sqrt();
        }
        log.outer.push(step);
    }
    Ok(CclOutcome {
        k: k_best,
        gamma_solver,
        log,
    })
}
