//! Discrete Lyapunov equation `A X A' - X + Q = 0`, Gramians and the H2 norm.
//!
//! Two independent solvers:
//! - [`LyapunovMethod::Kronecker`]: `(A (x) A - I) vec(X) = -vec(Q)`, one LU of an n^2 x n^2
//!   matrix (20 736 entries at n = 12: fine for the small systems here);
//! - [`LyapunovMethod::Doubling`]: the Smith doubling iteration `X_{j+1} = X_j + A_j X_j A_j'`,
//!   `A_{j+1} = A_j^2` from `X_0 = Q`, `A_0 = A`, i.e. `X_j = sum_{i < 2^j} A^i Q A'^i`, which
//!   converges quadratically when A is Schur stable.
//!
//! [`dlyap`] uses Kronecker up to [`KRONECKER_MAX_STATES`] states and doubling above. Every
//! solution is checked by its residual.

use nalgebra::DMatrix;

use super::AnalysisError;
use super::system::{DiscreteSystem, balance, check_matrix, check_square};
use crate::model::design::spectral_radius;

/// Largest n for which [`dlyap`] uses the Kronecker solver.
pub const KRONECKER_MAX_STATES: usize = 12;
/// Accepted relative residual `|A X A' - X + Q| / (|A|^2 |X| + |Q|)` (Frobenius norms).
pub const LYAPUNOV_RESIDUAL_TOLERANCE: f64 = 1e-10;
const DOUBLING_MAX_ITERATIONS: usize = 100;

/// How to solve the discrete Lyapunov equation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LyapunovMethod {
    /// Vectorise: solve `(A (x) A - I) vec(X) = -vec(Q)` with one LU of an n^2 x n^2 matrix.
    Kronecker,
    /// Smith doubling iteration `X_{j+1} = X_j + A_j X_j A_j'`, `A_{j+1} = A_j^2`; needs A Schur
    /// stable.
    Doubling,
}

/// Solves `A X A' - X + Q = 0` for a Schur-stable A (Kronecker for n <= 12, else doubling).
pub fn dlyap(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    let method = if a.nrows() <= KRONECKER_MAX_STATES {
        LyapunovMethod::Kronecker
    } else {
        LyapunovMethod::Doubling
    };
    dlyap_with(a, q, method)
}

/// Solves `A X A' - X + Q = 0` with the given method; the result is symmetrised when Q is
/// symmetric. Errors: shapes, non-finite entries, A not Schur stable, a residual above
/// [`LYAPUNOV_RESIDUAL_TOLERANCE`].
pub fn dlyap_with(
    a: &DMatrix<f64>,
    q: &DMatrix<f64>,
    method: LyapunovMethod,
) -> Result<DMatrix<f64>, AnalysisError> {
    let n = check_square("a", a)?;
    check_matrix("q", q, n, n, "the size of A")?;
    let rho = spectral_radius(&balance(a))?;
    if rho >= 1.0 {
        return Err(AnalysisError::Unstable {
            spectral_radius: rho,
        });
    }
    let mut x = match method {
        LyapunovMethod::Kronecker => kronecker(a, q)?,
        LyapunovMethod::Doubling => doubling(a, q)?,
    };
    if q == &q.transpose() {
        x = (&x + x.transpose()) * 0.5;
    }
    let residual = lyapunov_residual(a, q, &x);
    if residual.is_finite() && residual <= LYAPUNOV_RESIDUAL_TOLERANCE {
        Ok(x)
    } else {
        Err(AnalysisError::Residual {
            what: "discrete Lyapunov equation",
            residual,
            tolerance: LYAPUNOV_RESIDUAL_TOLERANCE,
        })
    }
}

/// Relative residual `|A X A' - X + Q|_F / (|A|_F^2 |X|_F + |Q|_F)` (0 for Q = X = 0).
pub fn lyapunov_residual(a: &DMatrix<f64>, q: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
    let r = a * x * a.transpose() - x + q;
    let scale = a.norm_squared() * x.norm() + q.norm();
    if scale == 0.0 { 0.0 } else { r.norm() / scale }
}

fn kronecker(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    let n = a.nrows();
    // Column-major vec: vec(A X A') = (A (x) A) vec(X).
    let m = a.kronecker(a) - DMatrix::identity(n * n, n * n);
    let rhs = DMatrix::from_column_slice(n * n, 1, q.as_slice()) * -1.0;
    let v = m.lu().solve(&rhs).ok_or(AnalysisError::Singular {
        what: "Kronecker form of the Lyapunov equation",
    })?;
    Ok(DMatrix::from_column_slice(n, n, v.as_slice()))
}

fn doubling(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>, AnalysisError> {
    let mut x = q.clone();
    let mut ak = a.clone();
    for _ in 0..DOUBLING_MAX_ITERATIONS {
        let increment = &ak * &x * ak.transpose();
        x += &increment;
        let (inc, size) = (increment.norm(), x.norm());
        if !(inc.is_finite() && size.is_finite()) {
            break;
        }
        if inc <= f64::EPSILON * 1e-2 * size || size == 0.0 {
            return Ok(x);
        }
        ak = &ak * &ak;
    }
    Err(AnalysisError::NoConvergence {
        what: "Smith doubling iteration for the Lyapunov equation",
        iterations: DOUBLING_MAX_ITERATIONS,
    })
}

/// Controllability Gramian `Wc`: `A Wc A' - Wc + B B' = 0`.
pub fn controllability_gramian(sys: &DiscreteSystem) -> Result<DMatrix<f64>, AnalysisError> {
    dlyap(sys.a(), &(sys.b() * sys.b().transpose()))
}

/// Observability Gramian `Wo`: `A' Wo A - Wo + C' C = 0`.
pub fn observability_gramian(sys: &DiscreteSystem) -> Result<DMatrix<f64>, AnalysisError> {
    dlyap(&sys.a().transpose(), &(sys.c().transpose() * sys.c()))
}

/// H2 norm of a Schur-stable system, `sqrt(trace(C Wc C' + D D'))`: the root of the summed
/// squared impulse response `sum_k |h_k|_F^2` with `h_0 = D`, `h_k = C A^(k-1) B`.
pub fn h2_norm(sys: &DiscreteSystem) -> Result<f64, AnalysisError> {
    let wc = controllability_gramian(sys)?;
    let c = sys.c();
    let trace = (c * wc * c.transpose()).trace() + sys.d().norm_squared();
    Ok(trace.max(0.0).sqrt())
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy
mod tests {
    use super::*;
    use crate::EhaParams;
    use crate::model::design::{appendix_c_zoh, pi_ff_augmented};
    use approx::assert_relative_eq;

    fn dm(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    /// A lightly coupled, non-normal 6-state test matrix (spectral radius 0.95).
    #[rustfmt::skip]
    fn six_state() -> DMatrix<f64> {
        dm(6, 6, &[
            0.95, 3.0,  0.0,  0.0, 0.0,  0.0,
            0.0,  0.80, 1.0,  0.0, 0.0,  0.0,
            0.0,  0.0,  0.3, -0.9, 0.0,  0.0,
            0.0,  0.0,  0.9,  0.3, 0.0,  0.0,
            0.1,  0.0,  0.0,  0.0, -0.5, 2.0,
            0.0,  0.0,  0.0,  0.0, 0.0, -0.7,
        ])
    }

    fn thesis_closed_loop() -> (DMatrix<f64>, DMatrix<f64>) {
        let model = appendix_c_zoh(&EhaParams::THESIS, 1e-3).unwrap();
        let aug = pi_ff_augmented(&model, 1.0);
        let k = [2428.6, 20.2, 2.8e4];
        let a = aug.closed_loop(k);
        let b = aug.closed_loop_exogenous(k);
        (
            DMatrix::from_column_slice(5, 5, a.as_slice()),
            DMatrix::from_column_slice(5, 3, b.as_slice()),
        )
    }

    #[test]
    fn scalar_lyapunov_is_q_over_one_minus_a_squared() {
        for method in [LyapunovMethod::Kronecker, LyapunovMethod::Doubling] {
            let x = dlyap_with(&dm(1, 1, &[0.9]), &dm(1, 1, &[1.0]), method).unwrap();
            assert_relative_eq!(x[(0, 0)], 1.0 / 0.19, max_relative = 1e-13);
            let x = dlyap_with(&dm(1, 1, &[-0.999]), &dm(1, 1, &[2.0]), method).unwrap();
            assert_relative_eq!(x[(0, 0)], 2.0 / (1.0 - 0.998001), max_relative = 1e-10);
        }
    }

    #[test]
    fn kronecker_and_doubling_agree_and_have_small_residuals() {
        let a = six_state();
        let b = dm(
            6,
            2,
            &[1.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, -1.0, 1.0, 1.0],
        );
        let q = &b * b.transpose();
        let xk = dlyap_with(&a, &q, LyapunovMethod::Kronecker).unwrap();
        let xd = dlyap_with(&a, &q, LyapunovMethod::Doubling).unwrap();
        assert!(
            (&xk - &xd).norm() <= 1e-11 * xk.norm(),
            "{}",
            (&xk - &xd).norm()
        );
        assert!(lyapunov_residual(&a, &q, &xk) < 1e-14);
        assert!(lyapunov_residual(&a, &q, &xd) < 1e-14);
        // A non-symmetric Q is solved too (the equation is linear in X).
        let q2 = dm(
            6,
            6,
            &(0..36).map(|i| (i % 7) as f64 - 3.0).collect::<Vec<_>>(),
        );
        let x2k = dlyap_with(&a, &q2, LyapunovMethod::Kronecker).unwrap();
        let x2d = dlyap_with(&a, &q2, LyapunovMethod::Doubling).unwrap();
        assert!((&x2k - &x2d).norm() <= 1e-11 * x2k.norm());
    }

    #[test]
    fn thesis_closed_loop_gramian_matches_scipy() {
        // scipy.linalg.solve_discrete_lyapunov(Acl, Bcl Bcl') on (C.14) with the thesis K, ZOH
        // model at 1 ms, G = 1 (direct and a hand-written doubling agree to 4e-15):
        // W[2,2] = 5.640459459254050e+09, W[0,0] = 0.8711268059873101, W[3,3] = 56.64680949725164.
        let (a, b) = thesis_closed_loop();
        let q = &b * b.transpose();
        for method in [LyapunovMethod::Kronecker, LyapunovMethod::Doubling] {
            let w = dlyap_with(&a, &q, method).unwrap();
            assert_relative_eq!(w[(2, 2)], 5.640459459254050e9, max_relative = 1e-9);
            assert_relative_eq!(w[(0, 0)], 0.8711268059873101, max_relative = 1e-9);
            assert_relative_eq!(w[(3, 3)], 56.64680949725164, max_relative = 1e-9);
            assert_relative_eq!(w[(4, 4)], 1.0, max_relative = 1e-12);
        }
    }

    #[test]
    fn h2_of_a_first_order_system_is_analytic() {
        // G(z) = b/(z - a) + d: h_0 = d, h_k = b a^(k-1); |G|_2^2 = d^2 + b^2 / (1 - a^2).
        let (a, b, d) = (0.7, 2.0, 0.5);
        let sys = DiscreteSystem::new(
            dm(1, 1, &[a]),
            dm(1, 1, &[b]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[d]),
            0.1,
        )
        .unwrap();
        let exact = (d * d + b * b / (1.0 - a * a)).sqrt();
        assert_relative_eq!(h2_norm(&sys).unwrap(), exact, max_relative = 1e-14);
    }

    #[test]
    fn h2_agrees_with_the_observability_gramian_and_the_impulse_response() {
        let a = six_state();
        let b = dm(
            6,
            2,
            &[1.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, -1.0, 1.0, 1.0],
        );
        let c = dm(
            3,
            6,
            &(0..18)
                .map(|i| ((i * 5) % 11) as f64 / 5.0 - 1.0)
                .collect::<Vec<_>>(),
        );
        let d = dm(3, 2, &[0.1, 0.0, -0.2, 0.3, 0.0, 0.0]);
        let sys = DiscreteSystem::new(a.clone(), b.clone(), c.clone(), d.clone(), 0.01).unwrap();
        let h2 = h2_norm(&sys).unwrap();
        let wo = observability_gramian(&sys).unwrap();
        let dual = ((b.transpose() * wo * &b).trace() + d.norm_squared()).sqrt();
        assert_relative_eq!(h2, dual, max_relative = 1e-11);
        // Impulse response energy, summed until A^k has decayed (0.95^2000 ~ 1e-45).
        let (mut energy, mut akb) = (d.norm_squared(), b.clone());
        for _ in 0..2000 {
            energy += (&c * &akb).norm_squared();
            akb = &a * akb;
        }
        assert_relative_eq!(h2, energy.sqrt(), max_relative = 1e-11);
    }

    #[test]
    fn h2_of_the_thesis_closed_loop_matches_scipy() {
        // scipy: z = sum e (E = [0 0 0 1 0], F = 0): 7.526407476154197;
        //        z = e_k (first rows of Cbar, Dbar): 1.694439968245345.
        let (a, b) = thesis_closed_loop();
        let sum_e = DiscreteSystem::strictly_proper(
            a.clone(),
            b.clone(),
            dm(1, 5, &[0.0, 0.0, 0.0, 1.0, 0.0]),
            1e-3,
        )
        .unwrap();
        assert_relative_eq!(
            h2_norm(&sum_e).unwrap(),
            7.526407476154197,
            max_relative = 1e-9
        );
        let error = DiscreteSystem::new(
            a,
            b,
            dm(1, 5, &[-1.0, 0.0, 0.0, 0.0, 0.0]),
            dm(1, 3, &[1.0, 0.0, -1.0]),
            1e-3,
        )
        .unwrap();
        assert_relative_eq!(
            h2_norm(&error).unwrap(),
            1.694439968245345,
            max_relative = 1e-9
        );
    }

    #[test]
    fn unstable_and_malformed_inputs_are_typed_errors() {
        let unstable = dm(2, 2, &[1.0, 0.1, 0.0, 0.5]);
        assert!(matches!(
            dlyap(&unstable, &DMatrix::identity(2, 2)),
            Err(AnalysisError::Unstable { spectral_radius }) if (spectral_radius - 1.0).abs() < 1e-12
        ));
        let sys = DiscreteSystem::strictly_proper(
            dm(1, 1, &[-1.5]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            0.1,
        )
        .unwrap();
        assert!(matches!(h2_norm(&sys), Err(AnalysisError::Unstable { .. })));
        assert!(matches!(
            dlyap(&DMatrix::identity(2, 2), &DMatrix::identity(3, 3)),
            Err(AnalysisError::Shape { name: "q", .. })
        ));
        let mut q = DMatrix::identity(2, 2);
        q[(1, 0)] = f64::NAN;
        assert!(matches!(
            dlyap(&(DMatrix::identity(2, 2) * 0.5), &q),
            Err(AnalysisError::NonFinite {
                name: "q",
                row: 1,
                col: 0,
                ..
            })
        ));
    }
}
