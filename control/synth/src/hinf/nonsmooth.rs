//! Nonsmooth descent on the true closed-loop H-inf norm of (C.14) over K in R^3, in the
//! spirit of MATLAB's `hinfstruct` and of HIFOO (Burke, Henrion, Lewis, Overton 2006):
//! BFGS with a weak Wolfe line search, which Lewis and Overton (2013) showed to work well on
//! nonsmooth, locally Lipschitz functions such as `K -> |T(K)|_inf`, restarted from several
//! stabilising gains.
//!
//! - Objective `f(K) = sup_theta sigma_max(T_K(e^{j theta}))`, +inf when (C.14) is not Schur
//!   stable (the stability barrier: f grows without bound as a pole nears the unit circle, and
//!   the line search never accepts an unstable point).
//! - Gradient at the peak frequency: `d sigma = Re(u' dT v)`, `dT = (F + C R Bbar) dK
//!   (Cbar R B + Dbar)` (module `peak`).
//! - Variables `x = K / s` with `s` the magnitudes of the Ziegler-Nichols gains and of the
//!   ideal velocity feedforward, so that the first step changes every gain by a few percent.
//! - Weak Wolfe line search (Armijo `c1 = 1e-4`, curvature `c2 = 0.5`) by doubling and
//!   bisection; BFGS update only when `s'y > 0`; when the line search fails (typical at a
//!   kink, where two peaks are equal) the inverse Hessian is reset and the run goes on, up to
//!   `resets` times.

use super::error::HinfError;
use super::peak::{gradient_at, peak};
use super::plant::HinfProblem;
use nalgebra::{Matrix3, Vector3};

/// Settings of [`hinf_pi_ff_nonsmooth`](super::hinf_pi_ff_nonsmooth).
#[derive(Debug, Clone, PartialEq)]
pub struct NonsmoothSettings {
    /// Include the default starts: the Ziegler-Nichols PI (Kff = 0), the same with half the
    /// ideal velocity feedforward, and the thesis K when it stabilises the model.
    pub default_starts: bool,
    /// Further start gains (each must stabilise (C.14)).
    pub starts: Vec<[f64; 3]>,
    /// BFGS iterations per start.
    pub max_iter: usize,
    /// Inverse-Hessian resets after a failed line search, per start.
    pub resets: usize,
    /// Stop a run when the relative decrease of f stays below this for 5 iterations.
    pub rel_tol: f64,
    /// Relative agreement required between this module's peak and eha-control's norm.
    pub verify_tol: f64,
}

impl Default for NonsmoothSettings {
    fn default() -> Self {
        Self {
            default_starts: true,
            starts: Vec::new(),
            max_iter: 200,
            resets: 3,
            rel_tol: 1e-9,
            verify_tol: 1e-6,
        }
    }
}

impl NonsmoothSettings {
    /// Checks every field; the error names the field, its value and what is accepted.
    pub fn validate(&self) -> Result<(), HinfError> {
        if self.max_iter == 0 {
            return Err(HinfError::InvalidSetting {
                field: "max_iter",
                value: "0".into(),
                accepted: "at least 1",
            });
        }
        for (field, v) in [("rel_tol", self.rel_tol), ("verify_tol", self.verify_tol)] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return Err(HinfError::InvalidSetting {
                    field,
                    value: v.to_string(),
                    accepted: "a finite number in (0, 1)",
                });
            }
        }
        if !self.default_starts && self.starts.is_empty() {
            return Err(HinfError::InvalidSetting {
                field: "starts",
                value: "[] with default_starts = false".into(),
                accepted: "at least one start gain",
            });
        }
        Ok(())
    }
}

/// One BFGS iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonsmoothStep {
    /// 1, 2, ... within the run.
    pub iteration: usize,
    /// Peak gain after the step (this module's evaluation).
    pub gamma: f64,
    /// Peak frequency (rad/s).
    pub peak_frequency: f64,
    /// The gain `[Kp Ki Kff]` of (C.12) after the step.
    pub k: [f64; 3],
    /// Line-search step length t (the step is `t d`).
    pub step_length: f64,
    /// Norm of the gradient in the scaled variables x = K / s.
    pub gradient_norm: f64,
    /// The inverse Hessian was reset before this iteration.
    pub reset: bool,
}

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NonsmoothStop {
    /// The relative decrease stayed below `rel_tol` for 5 iterations.
    Converged,
    /// The line search failed after every allowed reset (at a kink of f, typically a local
    /// minimiser where two frequency peaks are equal).
    LineSearchFailed,
    /// `max_iter` iterations without convergence.
    MaxIterations,
}

/// One run from one start.
#[derive(Debug, Clone, PartialEq)]
pub struct NonsmoothRun {
    /// The stabilising start gain `[Kp Ki Kff]`.
    pub start: [f64; 3],
    /// Where the start came from ("Ziegler-Nichols PI", "given", ...).
    pub origin: &'static str,
    /// Verified norm of the start (eha-control).
    pub start_gamma: f64,
    /// The gain the run ended with.
    pub k: [f64; 3],
    /// Final peak gain (this module's evaluation).
    pub gamma: f64,
    /// The same verified by eha-control (Hamiltonian bisection).
    pub gamma_verified: f64,
    /// BFGS iterations.
    pub iterations: usize,
    /// Objective evaluations (peak search + gradient).
    pub evaluations: usize,
    /// Why the run stopped.
    pub stop: NonsmoothStop,
    /// Every iteration, in order.
    pub history: Vec<NonsmoothStep>,
}

/// The iteration log of the nonsmooth method.
#[derive(Debug, Clone, PartialEq)]
pub struct NonsmoothLog {
    /// One run per start gain (default and given starts), in order.
    pub runs: Vec<NonsmoothRun>,
    /// Index of the best run.
    pub best: usize,
    /// The gain scales s (K = s x).
    pub scales: [f64; 3],
}

/// f and its gradient in the scaled variables.
struct Evaluation {
    f: f64,
    g: Vector3<f64>,
    theta: f64,
}

struct Objective<'a> {
    problem: &'a HinfProblem,
    scales: Vector3<f64>,
    evaluations: usize,
}

impl Objective<'_> {
    fn gain(&self, x: &Vector3<f64>) -> [f64; 3] {
        let k = x.component_mul(&self.scales);
        [k[0], k[1], k[2]]
    }

    fn eval(&mut self, x: &Vector3<f64>) -> Option<Evaluation> {
        self.evaluations += 1;
        let k = self.gain(x);
        let p = peak(self.problem, &k)?;
        let (_, grad_k) = gradient_at(self.problem, &k, p.theta)?;
        let g = Vector3::from(grad_k).component_mul(&self.scales);
        (p.gamma.is_finite() && g.iter().all(|v| v.is_finite())).then_some(Evaluation {
            f: p.gamma,
            g,
            theta: p.theta,
        })
    }
}

const C1: f64 = 1e-4;
const C2: f64 = 0.5;
const LINE_SEARCH_STEPS: usize = 40;
/// Size of the first step in the scaled variables (a few percent of each gain).
const FIRST_STEP: f64 = 0.05;
const PATIENCE: usize = 5;

/// Weak Wolfe line search. `Ok(t, eval)` on success; `Err(Some(..))` when only the Armijo
/// condition could be met (the step is still taken), `Err(None)` when no decrease was found.
#[allow(clippy::type_complexity)]
fn line_search(
    obj: &mut Objective<'_>,
    x: &Vector3<f64>,
    at: &Evaluation,
    d: &Vector3<f64>,
) -> Result<(f64, Evaluation), Option<(f64, Evaluation)>> {
    let gd = at.g.dot(d);
    if gd.is_nan() || gd >= 0.0 {
        return Err(None);
    }
    let (mut lo, mut hi, mut t) = (0.0, f64::INFINITY, 1.0);
    let mut armijo: Option<(f64, Evaluation)> = None;
    for _ in 0..LINE_SEARCH_STEPS {
        match obj.eval(&(x + d * t)) {
            Some(e) if e.f <= at.f + C1 * t * gd => {
                if e.g.dot(d) >= C2 * gd {
                    return Ok((t, e));
                }
                lo = t;
                armijo = Some((t, e));
            }
            _ => hi = t,
        }
        t = if hi.is_finite() {
            0.5 * (lo + hi)
        } else {
            2.0 * lo.max(t)
        };
    }
    Err(armijo)
}

/// BFGS from one start. `x0` must give a finite objective.
pub(crate) fn run(
    problem: &HinfProblem,
    scales: [f64; 3],
    start: [f64; 3],
    origin: &'static str,
    settings: &NonsmoothSettings,
) -> Result<NonsmoothRun, HinfError> {
    let mut obj = Objective {
        problem,
        scales: Vector3::from(scales),
        evaluations: 0,
    };
    let mut x = Vector3::from(start).component_div(&obj.scales);
    let Some(mut at) = obj.eval(&x) else {
        return Err(HinfError::StartNotStabilising {
            k: start,
            origin,
            spectral_radius: problem.spectral_radius(start)?,
        });
    };
    let start_gamma = problem.verify(start)?.gamma_hamiltonian;
    let initial_h = |g: &Vector3<f64>| Matrix3::identity() * (FIRST_STEP / g.norm().max(1e-300));
    let mut h = initial_h(&at.g);
    let mut fresh = true; // H not yet updated since the last reset
    let (mut resets, mut stalled) = (0, 0);
    let mut history = Vec::new();
    let mut stop = NonsmoothStop::MaxIterations;
    let mut reset_flag = false;
    for iteration in 1..=settings.max_iter {
        let d = -(h * at.g);
        let (t, next, wolfe) = match line_search(&mut obj, &x, &at, &d) {
            Ok((t, e)) => (t, e, true),
            Err(Some((t, e))) => (t, e, false),
            Err(None) => {
                if resets < settings.resets && !fresh {
                    resets += 1;
                    h = initial_h(&at.g);
                    fresh = true;
                    reset_flag = true;
                    continue;
                }
                stop = NonsmoothStop::LineSearchFailed;
                break;
            }
        };
        let s = d * t;
        let y = next.g - at.g;
        let sy = s.dot(&y);
        if wolfe && sy > 1e-14 * s.norm() * y.norm() {
            if fresh {
                // Shanno-Phua scaling of the first update.
                h = Matrix3::identity() * (sy / y.dot(&y));
                fresh = false;
            }
            let rho = 1.0 / sy;
            let v = Matrix3::identity() - s * y.transpose() * rho;
            h = v * h * v.transpose() + s * s.transpose() * rho;
        }
        let decrease = (at.f - next.f) / at.f.abs().max(f64::MIN_POSITIVE);
        x += s;
        at = next;
        history.push(NonsmoothStep {
            iteration,
            gamma: at.f,
            peak_frequency: at.theta / problem.ts(),
            k: obj.gain(&x),
            step_length: t,
            gradient_norm: at.g.norm(),
            reset: std::mem::take(&mut reset_flag),
        });
        stalled = if decrease < settings.rel_tol {
            stalled + 1
        } else {
            0
        };
        if stalled >= PATIENCE {
            stop = NonsmoothStop::Converged;
            break;
        }
    }
    let k = obj.gain(&x);
    let verified = problem.verify(k)?;
    Ok(NonsmoothRun {
        start,
        origin,
        start_gamma,
        k,
        gamma: at.f,
        gamma_verified: verified.gamma_hamiltonian,
        iterations: history.len(),
        evaluations: obj.evaluations,
        stop,
        history,
    })
}
