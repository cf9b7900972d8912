//! H-infinity PI plus feedforward design as static output feedback (thesis Appendix C,
//! (C.9)-(C.19), Theorem 2).
//!
//! The PI+FF law (C.10) `u_k = Kp e_k + Ki sum_{i<k} e_i + Kff G (r_{k-1} - r_k)` is the static
//! output feedback `u = K ybar` (C.12) of the augmented plant (C.11) (eha-control's
//! [`pi_ff_augmented`](eha_control::model::design::pi_ff_augmented)); the design minimises the
//! H-inf norm of the closed loop (C.14) from `w = [r, v1, v2]` to the controlled output (C.13),
//! whose weights G, R, F are documented in [`weights`] (defaults G = 1, R = 1, F = 1e-3 m/V,
//! stacked as `z = [R sum e; F u]`).
//!
//! Figures (thesis plant, ZOH, default weights, w = [r, v1, v2] -> z): thesis K 69.797,
//! Ziegler-Nichols PI 83.183, CCL 41.947, nonsmooth 40.231 (K = [2441.3 0.128 -7738]). The
//! optimum has a very slow integral action (slowest pole 0.99995): with w unweighted, the
//! input disturbance v1 (V) counts little next to r and v2 (m), and the peak that limits the
//! design is the hydraulic resonance seen from r and v2.
//!
//! Design model: the exact ZOH of the Appendix C model by default
//! ([`DesignModel::ExactZoh`]); the printed Euler model (C.8) on request
//! (`HinfProblem::appendix_c(.., Discretisation::PrintedEuler, ..)`). The thesis K does not
//! stabilise the latter (spectral radius 1.0345).
//!
//! Two methods, both verified with eha-control (spectral radius, H-inf norm by Hamiltonian
//! bisection and by a frequency sweep):
//! - [`hinf_pi_ff_ccl`]: Theorem 2 as the thesis solves it, (C.15)-(C.17) by cone
//!   complementarity linearisation from a stabilising K (Ziegler-Nichols by default; the first
//!   linearisation at the gain's bounded-real certificate) with a decreasing sequence on gamma
//!   ([`ccl_design`]). It stalls a few percent above the nonsmooth optimum; the log says where.
//! - [`hinf_pi_ff_nonsmooth`]: BFGS with a weak Wolfe line search on the true closed-loop
//!   norm with its gradient at the peak frequency, from several starts ([`nonsmooth`]).

pub mod ccl_design;
mod error;
pub mod nonsmooth;
mod peak;
mod plant;
#[cfg(test)]
mod tests;
pub mod weights;

use std::time::{Duration, Instant};

use eha_control::controller::HinfPiFfGains;

pub use crate::ccl::ccl_from;
pub use ccl_design::{CclDesignSettings, CclLog, CclOuterStep, CclStart, SolverRecord};
pub use error::HinfError;
pub use nonsmooth::{NonsmoothLog, NonsmoothRun, NonsmoothSettings, NonsmoothStep, NonsmoothStop};
pub use plant::{DesignModel, HinfProblem, Verification};
pub use weights::HinfWeights;

/// The thesis result of (C.4): `K = [Kp Ki Kff] = [2428.6 20.2 2.8e4]` (with G = 1).
pub const THESIS_K: [f64; 3] = [2428.6, 20.2, 2.8e4];

/// Which method produced a design.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HinfMethod {
    /// (C.15)-(C.17) by cone complementarity linearisation.
    Ccl,
    /// Nonsmooth BFGS on the closed-loop norm.
    Nonsmooth,
}

/// The iteration log of either method.
#[derive(Debug, Clone, PartialEq)]
pub enum HinfLog {
    /// The outer gamma sequence of the CCL method with each CCL's log.
    Ccl(CclLog),
    /// The BFGS runs of the nonsmooth method.
    Nonsmooth(NonsmoothLog),
}

/// A verified H-inf PI+FF design.
#[derive(Debug, Clone, PartialEq)]
pub struct HinfDesign {
    /// `K = [Kp Ki Kff]` of (C.12) (Kp in V/m, Ki in V/m per sample, Kff with the weight G).
    pub k: [f64; 3],
    /// The closed-loop H-inf norm from w to z, from eha-control (Hamiltonian bisection).
    pub gamma_verified: f64,
    /// The method's own figure: for CCL the gamma of the LMI (C.15) at which the gain was
    /// accepted (an upper bound of `gamma_verified`; `None` when CCL never improved on the
    /// start); for the nonsmooth method the peak gain its own evaluation reached (equal to
    /// `gamma_verified` within the verification tolerance).
    pub gamma_solver: Option<f64>,
    /// Spectral radius of (C.14), from eha-control.
    pub spectral_radius: f64,
    /// Every independent figure.
    pub verification: Verification,
    /// The method that produced `k`.
    pub method: HinfMethod,
    /// The design model the gain was synthesised and verified on.
    pub model: DesignModel,
    /// The weights of (C.11)/(C.13).
    pub weights: HinfWeights,
    /// The stabilising gain the method started from (for the nonsmooth method: of its best
    /// run) and its verified norm.
    pub start: [f64; 3],
    /// Verified closed-loop H-inf norm of `start`.
    pub start_gamma: f64,
    /// CCL: SDPs solved (certificates included); nonsmooth: BFGS iterations over all runs.
    pub iterations: usize,
    /// The method's iteration log.
    pub log: HinfLog,
    /// Wall time of the whole design.
    pub elapsed: Duration,
}

impl HinfDesign {
    /// The gains in the run-time controller's form (eha-control's `HinfPiFf`).
    pub fn gains(&self) -> HinfPiFfGains {
        HinfPiFfGains {
            kp: self.k[0],
            ki: self.k[1],
            kff: self.k[2],
            g: self.weights.g,
        }
    }
}

/// `|a - b| <= tol max(|a|, |b|)`.
fn agrees(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs())
}

/// The start gain: the given one or the Ziegler-Nichols PI; it must stabilise (C.14).
fn start_gain(
    problem: &HinfProblem,
    given: Option<[f64; 3]>,
) -> Result<([f64; 3], &'static str), HinfError> {
    let (k, origin) = match given {
        Some(k) => (k, "given"),
        None => (problem.ziegler_nichols_start()?, "Ziegler-Nichols PI"),
    };
    let spectral_radius = problem.spectral_radius(k)?;
    if spectral_radius.is_nan() || spectral_radius >= 1.0 {
        return Err(HinfError::StartNotStabilising {
            k,
            origin,
            spectral_radius,
        });
    }
    Ok((k, origin))
}

/// Theorem 2 by CCL (see [`ccl_design`]): from `settings.start` (or the Ziegler-Nichols PI),
/// a decreasing sequence of gammas, each solved by CCL; the best accepted gain is verified
/// with eha-control. When no gamma is reached, the start gain is returned with
/// `gamma_solver = None` and the log shows why.
pub fn hinf_pi_ff_ccl(
    problem: &HinfProblem,
    settings: &CclDesignSettings,
) -> Result<HinfDesign, HinfError> {
    let started = Instant::now();
    settings.validate()?;
    let (start, _) = start_gain(problem, settings.start)?;
    let start_gamma = problem.verify(start)?.gamma_hamiltonian;
    let outcome = ccl_design::solve(problem, start, start_gamma, settings)?;
    let verification = problem.verify(outcome.k)?;
    if let Some(gamma) = outcome.gamma_solver
        && verification.gamma_hamiltonian > gamma * (1.0 + settings.verify_tol)
    {
        return Err(HinfError::VerificationMismatch {
            what: "CCL: the LMI's gamma (an upper bound of the closed-loop norm)",
            reported: gamma,
            verified: verification.gamma_hamiltonian,
            tolerance: settings.verify_tol,
        });
    }
    check_both_norms(&verification, settings.verify_tol)?;
    Ok(HinfDesign {
        k: outcome.k,
        gamma_verified: verification.gamma_hamiltonian,
        gamma_solver: outcome.gamma_solver,
        spectral_radius: verification.spectral_radius,
        verification,
        method: HinfMethod::Ccl,
        model: problem.kind(),
        weights: *problem.weights(),
        start,
        start_gamma,
        iterations: outcome.log.sdp_solves,
        log: HinfLog::Ccl(outcome.log),
        elapsed: started.elapsed(),
    })
}

/// The nonsmooth method (see [`nonsmooth`]): BFGS from every start (the defaults and
/// `settings.starts`), the best run verified with eha-control.
pub fn hinf_pi_ff_nonsmooth(
    problem: &HinfProblem,
    settings: &NonsmoothSettings,
) -> Result<HinfDesign, HinfError> {
    let started = Instant::now();
    settings.validate()?;
    let mut starts: Vec<([f64; 3], &'static str)> = Vec::new();
    let zn = if settings.default_starts {
        let zn = start_gain(problem, None)?.0;
        starts.push((zn, "Ziegler-Nichols PI"));
        if let Some(ff) = problem.ideal_feedforward() {
            starts.push((
                [zn[0], zn[1], 0.5 * ff],
                "Ziegler-Nichols PI + half the ideal feedforward",
            ));
        }
        if problem.spectral_radius(THESIS_K)? < 1.0 {
            starts.push((THESIS_K, "thesis K"));
        }
        Some(zn)
    } else {
        None
    };
    for k in &settings.starts {
        starts.push((start_gain(problem, Some(*k))?.0, "given"));
    }
    let scales = problem.gain_scales(&zn.unwrap_or(starts[0].0));
    let mut runs = Vec::with_capacity(starts.len());
    for (start, origin) in starts {
        runs.push(nonsmooth::run(problem, scales, start, origin, settings)?);
    }
    let best = (0..runs.len())
        .min_by(|&a, &b| runs[a].gamma_verified.total_cmp(&runs[b].gamma_verified))
        .unwrap_or(0);
    let run = &runs[best];
    let verification = problem.verify(run.k)?;
    if !agrees(
        run.gamma,
        verification.gamma_hamiltonian,
        settings.verify_tol,
    ) {
        return Err(HinfError::VerificationMismatch {
            what: "nonsmooth: the peak gain of the search",
            reported: run.gamma,
            verified: verification.gamma_hamiltonian,
            tolerance: settings.verify_tol,
        });
    }
    check_both_norms(&verification, settings.verify_tol)?;
    let (k, gamma_solver, start, start_gamma) = (run.k, run.gamma, run.start, run.start_gamma);
    let iterations = runs.iter().map(|r| r.iterations).sum();
    Ok(HinfDesign {
        k,
        gamma_verified: verification.gamma_hamiltonian,
        gamma_solver: Some(gamma_solver),
        spectral_radius: verification.spectral_radius,
        verification,
        method: HinfMethod::Nonsmooth,
        model: problem.kind(),
        weights: *problem.weights(),
        start,
        start_gamma,
        iterations,
        log: HinfLog::Nonsmooth(NonsmoothLog { runs, best, scales }),
        elapsed: started.elapsed(),
    })
}

/// The two independent norms of eha-control agree.
fn check_both_norms(v: &Verification, tol: f64) -> Result<(), HinfError> {
    if agrees(v.gamma_hamiltonian, v.gamma_sweep, tol) {
        Ok(())
    } else {
        Err(HinfError::VerificationMismatch {
            what: "H-inf norm by frequency sweep (against the Hamiltonian bisection)",
            reported: v.gamma_sweep,
            verified: v.gamma_hamiltonian,
            tolerance: tol,
        })
    }
}
