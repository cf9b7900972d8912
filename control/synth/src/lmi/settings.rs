//! Solver and verification settings.

use std::time::Duration;

use super::error::LmiError;

/// Settings of [`Problem::solve`](super::Problem::solve).
///
/// Tolerances are relative: clarabel scales its own by the norms of the data; the layer's
/// margins and checks are relative to each constraint's scale (the largest absolute entry of
/// its data, or of its terms at the returned point, see [`ConstraintCheck`](super::ConstraintCheck)).
#[derive(Debug, Clone, PartialEq)]
pub struct SolverSettings {
    /// Interior-point iteration limit (clarabel `max_iter`).
    pub max_iter: u32,
    /// Feasibility and duality-gap tolerance handed to clarabel (`tol_feas`, `tol_gap_abs`,
    /// `tol_gap_rel`).
    pub tol: f64,
    /// Strict inequalities `M > 0` / `M < 0` are imposed as `+-M >= eps I` with
    /// `eps = strict_margin * scale`, `scale` the largest absolute entry of the LMI's data.
    /// Keep it tiny so that minimising gamma reaches the infimum; raise it (well above
    /// `verify_tol`) when a certified margin is wanted.
    pub strict_margin: f64,
    /// The returned point is re-checked with eigenvalues; a constraint missing its requirement
    /// by more than `verify_tol * scale` is an error ([`LmiError::Violated`]).
    pub verify_tol: f64,
    /// Accept clarabel's `AlmostSolved` (reduced accuracy) when the independent check passes.
    pub accept_almost_solved: bool,
    /// Accept a point where clarabel stopped short (`InsufficientProgress`, `MaxIterations`,
    /// `MaxTime`, `NumericalError`) when it is finite and the independent check passes. The
    /// status is kept in the [`Solution`](super::Solution): the point is feasible (checked)
    /// but its objective may be above the optimum. Where clarabel stops on such nearly
    /// singular problems depends on rounding, i.e. on the BLAS kernels of the CPU; the check
    /// does not.
    pub accept_unconverged: bool,
    /// Wall-clock limit of one solve.
    pub time_limit: Option<Duration>,
    /// Let clarabel print its iteration log to stdout.
    pub verbose: bool,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            max_iter: 200,
            tol: 1e-8,
            strict_margin: 1e-9,
            verify_tol: 1e-6,
            accept_almost_solved: false,
            accept_unconverged: false,
            time_limit: None,
            verbose: false,
        }
    }
}

impl SolverSettings {
    /// Checks every field; the error names the field, its value and what is accepted.
    pub fn validate(&self) -> Result<(), LmiError> {
        let positive_small = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(LmiError::InvalidSetting {
                    field,
                    value: v.to_string(),
                    accepted: "a finite number in (0, 1)",
                })
            }
        };
        positive_small("tol", self.tol)?;
        positive_small("verify_tol", self.verify_tol)?;
        if !(self.strict_margin.is_finite() && (0.0..1.0).contains(&self.strict_margin)) {
            return Err(LmiError::InvalidSetting {
                field: "strict_margin",
                value: self.strict_margin.to_string(),
                accepted: "a finite number in [0, 1)",
            });
        }
        if self.max_iter == 0 {
            return Err(LmiError::InvalidSetting {
                field: "max_iter",
                value: "0".into(),
                accepted: "at least 1",
            });
        }
        if let Some(t) = self.time_limit
            && t.is_zero()
        {
            return Err(LmiError::InvalidSetting {
                field: "time_limit",
                value: format!("{t:?}"),
                accepted: "a positive duration or None",
            });
        }
        Ok(())
    }
}
