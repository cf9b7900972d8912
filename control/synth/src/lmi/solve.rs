//! From named LMIs to clarabel's standard form and back, with the independent check.
//!
//! clarabel solves `min 1/2 x'Px + q'x  s.t.  A x + s = b, s in K`. Here `P = 0`, `x` holds
//! the variables' parameters and every constraint becomes one block of rows of `A`, `b`:
//! - equality `E(x) = 0`: zero cone, rows `A = [E_p]`, `b = -E_0`;
//! - entrywise `E(x) >= 0` and 1x1 LMIs: non-negative cone, `s = E(x)`;
//! - an LMI `+-M(x) - eps I >= 0` of size k >= 2: `PSDTriangleConeT(k)`, `s = svec(F(x))`
//!   with `F(x) = F_0 + sum_p x_p F_p`, so `b = svec(F_0)` and column p of `A` is `-svec(F_p)`.

use std::ops::Range;
use std::time::{Duration, Instant};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, SupportedConeT, SupportedConeT::NonnegativeConeT,
    SupportedConeT::PSDTriangleConeT, SupportedConeT::ZeroConeT,
};
use nalgebra::DMatrix;

use super::error::LmiError;
use super::problem::{Constraint, ConstraintKind, Problem};
use super::settings::SolverSettings;
use super::solution::{ConstraintCheck, Solution, SolveStatus};
use super::svec::{svec_index, svec_len, svec_weight};

/// Which cone a constraint goes to, and its rows there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Placement {
    Zero,
    Nonneg,
    Psd(usize),
}

/// The standard-form data of a problem.
#[derive(Debug)]
struct Standard {
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    /// Rows of each constraint (for reading the infeasibility certificate).
    rows: Vec<Range<usize>>,
}

/// Triplets of `A` and the vector `b`, filled constraint by constraint.
#[derive(Default)]
struct Rows {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Rows {
    /// Appends the row `s_row = c0 + sum_p c_p x_p` (i.e. `b = c0`, `A = -c_p`).
    fn push(&mut self, c0: f64, coefs: impl Iterator<Item = (usize, f64)>) {
        let row = self.b.len();
        self.b.push(c0);
        for (p, c) in coefs {
            if c != 0.0 {
                self.i.push(row);
                self.j.push(p);
                self.v.push(-c);
            }
        }
    }
}

/// The margin `eps` of a constraint under `settings` (0 unless strict).
fn margin(c: &Constraint, settings: &SolverSettings) -> f64 {
    match c.kind {
        ConstraintKind::Lmi(sense) if sense.is_strict() => {
            let scale = if c.data_scale > 0.0 {
                c.data_scale
            } else {
                1.0
            };
            settings.strict_margin * scale
        }
        _ => 0.0,
    }
}

fn placement(c: &Constraint) -> Placement {
    match c.kind {
        ConstraintKind::Equality => Placement::Zero,
        ConstraintKind::NonNegative => Placement::Nonneg,
        ConstraintKind::Lmi(_) if c.affine.shape.rows == 1 => Placement::Nonneg,
        ConstraintKind::Lmi(_) => Placement::Psd(c.affine.shape.rows),
    }
}

/// The entries `(i, j)` that an equality or entrywise constraint turns into rows.
fn entry_rows(c: &Constraint) -> Vec<(usize, usize)> {
    let s = c.affine.shape;
    let symmetric = s.is_square() && c.affine.asymmetry().0 == 0.0;
    (0..s.cols)
        .flat_map(|j| (0..s.rows).map(move |i| (i, j)))
        .filter(|&(i, j)| !(symmetric && c.kind == ConstraintKind::Equality && i > j))
        .collect()
}

impl Problem {
    fn standard_form(&self, settings: &SolverSettings) -> Standard {
        let mut rows = Rows::default();
        let mut ranges = vec![0..0; self.constraints.len()];
        let mut cones = Vec::new();
        for pass in [Placement::Zero, Placement::Nonneg] {
            let start = rows.b.len();
            for (k, c) in self.constraints.iter().enumerate() {
                if placement(c) != pass {
                    continue;
                }
                let first = rows.b.len();
                // Equality rows store E(x) = 0 as s = -E(x) = 0; the sign is immaterial.
                let sign = match c.kind {
                    ConstraintKind::Lmi(sense) => sense.sign(),
                    _ => 1.0,
                };
                let eps = margin(c, settings);
                for (i, j) in entry_rows(c) {
                    let c0 = sign * c.affine.constant[(i, j)] - eps;
                    let coefs = c.affine.coefs.iter().map(|(p, m)| (*p, sign * m[(i, j)]));
                    rows.push(c0, coefs);
                }
                ranges[k] = first..rows.b.len();
            }
            let count = rows.b.len() - start;
            if count > 0 {
                cones.push(match pass {
                    Placement::Zero => ZeroConeT(count),
                    _ => NonnegativeConeT(count),
                });
            }
        }
        for (k, c) in self.constraints.iter().enumerate() {
            let Placement::Psd(n) = placement(c) else {
                continue;
            };
            let ConstraintKind::Lmi(sense) = c.kind else {
                continue;
            };
            let (sign, eps) = (sense.sign(), margin(c, settings));
            let first = rows.b.len();
            // Rows in svec order: (0,0), (0,1), (1,1), (0,2), ... scaled by sqrt(2) off the diagonal.
            for j in 0..n {
                for i in 0..=j {
                    debug_assert_eq!(rows.b.len() - first, svec_index(i, j));
                    let w = svec_weight(i, j);
                    let shift = if i == j { eps } else { 0.0 };
                    let c0 = w * (sign * c.affine.constant[(i, j)] - shift);
                    let coefs = c
                        .affine
                        .coefs
                        .iter()
                        .map(|(p, m)| (*p, w * sign * m[(i, j)]));
                    rows.push(c0, coefs);
                }
            }
            debug_assert_eq!(rows.b.len() - first, svec_len(n));
            ranges[k] = first..rows.b.len();
            cones.push(PSDTriangleConeT(n));
        }
        let m = rows.b.len();
        let a = CscMatrix::new_from_triplets(m, self.vars.n_params, rows.i, rows.j, rows.v);
        Standard {
            a,
            b: rows.b,
            cones,
            rows: ranges,
        }
    }

    /// Solves the problem and checks the returned point independently.
    ///
    /// The status is checked every time (clarabel fills the solution vector even when it
    /// fails): `Solved` (and `AlmostSolved` if accepted) lead to the check, infeasibility to
    /// [`LmiError::Infeasible`], dual infeasibility to [`LmiError::Unbounded`], anything else
    /// to [`LmiError::Inaccurate`]. The check evaluates every constraint from its expression
    /// (not from the solver's data) and takes eigenvalues; a constraint missed by more than
    /// its tolerance is [`LmiError::Violated`].
    pub fn solve(&self, settings: &SolverSettings) -> Result<Solution, LmiError> {
        settings.validate()?;
        let start = Instant::now();
        let n = self.vars.n_params;
        if n == 0 {
            return self.check_constant_problem(settings, start);
        }
        super::blas::single_threaded();
        let std = self.standard_form(settings);
        let mut q = vec![0.0; n];
        for (p, c) in &self.objective.coefs {
            q[*p] = *c;
        }
        let p = CscMatrix::zeros((n, n));
        let cs = DefaultSettings {
            verbose: settings.verbose,
            max_iter: settings.max_iter,
            tol_feas: settings.tol,
            tol_gap_abs: settings.tol,
            tol_gap_rel: settings.tol,
            time_limit: settings
                .time_limit
                .map_or(f64::INFINITY, |t| t.as_secs_f64()),
            ..DefaultSettings::default()
        };
        let mut solver =
            DefaultSolver::new(&p, &q, &std.a, &std.b, &std.cones, cs).map_err(|e| {
                LmiError::Setup {
                    problem: self.name().to_owned(),
                    message: e.to_string(),
                }
            })?;
        solver.solve();
        let out = &solver.solution;
        let status = SolveStatus::from(out.status);
        let stats = (out.iterations, out.r_prim, out.r_dual);
        match status {
            SolveStatus::Solved => {}
            SolveStatus::AlmostSolved if settings.accept_almost_solved => {}
            SolveStatus::InsufficientProgress
            | SolveStatus::MaxIterations
            | SolveStatus::MaxTime
            | SolveStatus::NumericalError
                if settings.accept_unconverged && out.x.iter().all(|v| v.is_finite()) =>
            {
                // Accepted only if the check below passes; otherwise the stop is reported.
            }
            SolveStatus::PrimalInfeasible | SolveStatus::AlmostPrimalInfeasible => {
                return Err(LmiError::Infeasible {
                    problem: self.name().to_owned(),
                    involved: self.certificate_support(&out.z, &std.rows),
                    reduced_accuracy: status == SolveStatus::AlmostPrimalInfeasible,
                });
            }
            SolveStatus::DualInfeasible | SolveStatus::AlmostDualInfeasible => {
                return Err(LmiError::Unbounded {
                    problem: self.name().to_owned(),
                });
            }
            _ => {
                return Err(LmiError::Inaccurate {
                    problem: self.name().to_owned(),
                    status,
                    iterations: stats.0,
                    r_prim: stats.1,
                    r_dual: stats.2,
                });
            }
        }
        if out.x.iter().any(|v| !v.is_finite()) {
            return Err(LmiError::NonFinite {
                at: format!("the solver's output for problem `{}`", self.name()),
            });
        }
        let x = out.x.clone();
        let converged = matches!(status, SolveStatus::Solved | SolveStatus::AlmostSolved);
        let checks = match self.verify(&x, settings) {
            Ok(checks) => checks,
            // A stop short of convergence whose point fails the check: report the stop.
            Err(_) if !converged => {
                return Err(LmiError::Inaccurate {
                    problem: self.name().to_owned(),
                    status,
                    iterations: stats.0,
                    r_prim: stats.1,
                    r_dual: stats.2,
                });
            }
            Err(e) => return Err(e),
        };
        Ok(Solution {
            objective: self.objective.eval(&x),
            worst_violation: worst(&checks),
            vars: self.vars.clone(),
            x,
            status,
            iterations: stats.0,
            r_prim: stats.1,
            r_dual: stats.2,
            solver_time: Duration::from_secs_f64(out.solve_time.max(0.0)),
            total_time: start.elapsed(),
            checks,
        })
    }

    /// A problem without unknowns: only the check.
    fn check_constant_problem(
        &self,
        settings: &SolverSettings,
        start: Instant,
    ) -> Result<Solution, LmiError> {
        let checks = self.evaluate(&[], settings)?;
        let failed: Vec<String> = checks
            .iter()
            .filter(|c| c.violation > c.tolerance)
            .map(|c| c.name.clone())
            .collect();
        if !failed.is_empty() {
            return Err(LmiError::Infeasible {
                problem: self.name().to_owned(),
                involved: failed,
                reduced_accuracy: false,
            });
        }
        Ok(Solution {
            objective: self.objective.eval(&[]),
            worst_violation: worst(&checks),
            vars: self.vars.clone(),
            x: Vec::new(),
            status: SolveStatus::Solved,
            iterations: 0,
            r_prim: 0.0,
            r_dual: 0.0,
            solver_time: Duration::ZERO,
            total_time: start.elapsed(),
            checks,
        })
    }

    /// The constraints carrying the infeasibility certificate `z`, largest share first.
    fn certificate_support(&self, z: &[f64], rows: &[Range<usize>]) -> Vec<String> {
        let weight: Vec<f64> = rows
            .iter()
            .map(|r| z[r.clone()].iter().fold(0.0_f64, |a, v| a.max(v.abs())))
            .collect();
        let top = weight.iter().copied().fold(0.0, f64::max);
        let mut involved: Vec<(f64, &str)> = weight
            .iter()
            .zip(&self.constraints)
            .filter(|(w, _)| top > 0.0 && **w > 1e-6 * top)
            .map(|(w, c)| (*w, c.name.as_str()))
            .collect();
        involved.sort_by(|a, b| b.0.total_cmp(&a.0));
        if involved.is_empty() {
            return self.constraint_names().map(str::to_owned).collect();
        }
        involved.into_iter().map(|(_, n)| n.to_owned()).collect()
    }

    /// The check of every constraint at `x`, or the first violated one as an error.
    fn verify(
        &self,
        x: &[f64],
        settings: &SolverSettings,
    ) -> Result<Vec<ConstraintCheck>, LmiError> {
        let checks = self.evaluate(x, settings)?;
        let failed = checks
            .iter()
            .filter(|c| c.violation > c.tolerance)
            .max_by(|a, b| (a.violation / a.tolerance).total_cmp(&(b.violation / b.tolerance)));
        if let Some(c) = failed {
            return Err(LmiError::Violated {
                lmi: c.name.clone(),
                violation: c.violation,
                tolerance: c.tolerance,
            });
        }
        Ok(checks)
    }

    /// Evaluates every constraint at `x` from its expression.
    fn evaluate(
        &self,
        x: &[f64],
        settings: &SolverSettings,
    ) -> Result<Vec<ConstraintCheck>, LmiError> {
        self.constraints
            .iter()
            .map(|c| {
                let m = c.expr.eval(&self.vars, x)?;
                if m.iter().any(|v| !v.is_finite()) {
                    return Err(LmiError::NonFinite {
                        at: format!("`{}` evaluated at the solver's output", c.name),
                    });
                }
                let max_abs = |m: &DMatrix<f64>| m.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
                let scale = c
                    .affine
                    .coefs
                    .iter()
                    .map(|(p, mp)| max_abs(mp) * x[*p].abs())
                    .fold(max_abs(&c.affine.constant), f64::max);
                let scale = if scale > 0.0 { scale } else { 1.0 };
                let value = match c.kind {
                    _ if m.is_empty() => f64::INFINITY,
                    ConstraintKind::Lmi(sense) => {
                        let s = (&m + m.transpose()) * (0.5 * sense.sign());
                        s.symmetric_eigenvalues().min()
                    }
                    ConstraintKind::NonNegative => m.min(),
                    ConstraintKind::Equality => -max_abs(&m),
                };
                let required = margin(c, settings);
                Ok(ConstraintCheck {
                    name: c.name.clone(),
                    kind: c.kind,
                    value,
                    required,
                    violation: required - value,
                    tolerance: settings.verify_tol * scale,
                    scale,
                })
            })
            .collect()
    }
}

fn worst(checks: &[ConstraintCheck]) -> f64 {
    checks
        .iter()
        .map(|c| c.violation / c.scale)
        .fold(f64::NEG_INFINITY, f64::max)
}
