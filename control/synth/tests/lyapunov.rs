//! Discrete Lyapunov inequalities against eigenvalues and against the Lyapunov equation
//! solved independently through the Kronecker product.

#![allow(non_snake_case)]

use eha_synth::lmi::{LmiError, Objective, Problem, SolverSettings};
use nalgebra::DMatrix;

#[rustfmt::skip]
fn stable() -> DMatrix<f64> {
    // spectral radius 0.9, strongly non-normal (A'A - I is indefinite)
    DMatrix::from_row_slice(3, 3, &[
        0.9, 1.5, 0.0,
        0.0, 0.5, 2.0,
        0.0, 0.0, -0.6,
    ])
}

#[rustfmt::skip]
fn unstable() -> DMatrix<f64> {
    // eigenvalues 1.05, 0.5, -0.6
    DMatrix::from_row_slice(3, 3, &[
        1.05, 0.3, 0.0,
        0.0, 0.5, 0.2,
        0.1, 0.0, -0.6,
    ])
}

fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

fn lyapunov_feasibility(A: &DMatrix<f64>) -> (Problem, eha_synth::Sym) {
    let mut p = Problem::new("discrete Lyapunov");
    let P = p.sym("P", 3);
    p.lt0("A'PA - P < 0", &A.transpose() * P * A - P).unwrap();
    p.gt0("P > I", P - &DMatrix::<f64>::identity(3, 3)).unwrap();
    (p, P)
}

#[test]
fn schur_stable_a_has_a_lyapunov_matrix() {
    let A = stable();
    assert!(spectral_radius(&A) < 1.0);
    assert!(
        (A.transpose() * &A - DMatrix::<f64>::identity(3, 3))
            .symmetric_eigenvalues()
            .max()
            > 0.0
    );
    let (p, P) = lyapunov_feasibility(&A);
    let s = p.solve(&SolverSettings::default()).unwrap();
    let Pv = s.value_sym(P).unwrap();
    let decrease = A.transpose() * &Pv * &A - &Pv;
    assert!(decrease.symmetric_eigenvalues().max() < 0.0, "{decrease}");
    assert!(
        (&Pv - DMatrix::<f64>::identity(3, 3))
            .symmetric_eigenvalues()
            .min()
            > 0.0
    );
    // the layer's own check agrees with the eigenvalues computed here
    let c = s.check("A'PA - P < 0").unwrap();
    assert!((c.value + decrease.symmetric_eigenvalues().max()).abs() < 1e-9 * c.scale);
}

#[test]
fn unstable_a_is_reported_infeasible() {
    let A = unstable();
    assert!(spectral_radius(&A) > 1.0);
    let (p, _) = lyapunov_feasibility(&A);
    match p.solve(&SolverSettings::default()) {
        Err(LmiError::Infeasible {
            problem, involved, ..
        }) => {
            assert_eq!(problem, "discrete Lyapunov");
            assert!(
                involved.contains(&"A'PA - P < 0".to_owned()),
                "{involved:?}"
            );
        }
        other => panic!("expected Infeasible, got {other:?}"),
    }
}

/// P from (I - A' (x) A') vec(P) = vec(Q), i.e. P = A'PA + Q.
fn lyapunov_equation(A: &DMatrix<f64>, Q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = A.nrows();
    let At = A.transpose();
    let k = DMatrix::<f64>::identity(n * n, n * n) - At.kronecker(&At);
    let q = DMatrix::from_column_slice(n * n, 1, Q.as_slice());
    let p = k.lu().solve(&q).unwrap();
    DMatrix::from_column_slice(n, n, p.as_slice())
}

#[test]
fn min_trace_solution_is_the_lyapunov_equation_solution() {
    let A = stable();
    #[rustfmt::skip]
    let Q = DMatrix::from_row_slice(3, 3, &[
        2.0, 0.3, 0.0,
        0.3, 1.0, -0.2,
        0.0, -0.2, 0.5,
    ]);
    let expected = lyapunov_equation(&A, &Q);
    assert!(
        (A.transpose() * &expected * &A - &expected + &Q)
            .abs()
            .max()
            < 1e-10
    );

    let mut p = Problem::new("min trace Lyapunov");
    let P = p.sym("P", 3);
    p.le0("A'PA - P + Q <= 0", &A.transpose() * P * &A - P + &Q)
        .unwrap();
    p.minimize(Objective::trace(P)).unwrap();
    let s = p.solve(&SolverSettings::default()).unwrap();
    let Pv = s.value_sym(P).unwrap();
    let rel = (&Pv - &expected).abs().max() / expected.abs().max();
    assert!(rel < 1e-6, "relative error {rel:e}\n{Pv}\n{expected}");
}
