//! Small semidefinite programmes with answers known in closed form. A wrong vectorisation
//! (order or sqrt(2) scaling) or a wrong sign convention changes every one of them.

#![allow(non_snake_case)]

use eha_synth::lmi::{Expr, Objective, Problem, SolveStatus, SolverSettings};
use nalgebra::DMatrix;

#[rustfmt::skip]
fn spd3() -> DMatrix<f64> {
    // distinct off-diagonal entries, so a permuted vectorisation gives another matrix
    DMatrix::from_row_slice(3, 3, &[
        4.0, 1.0, -0.5,
        1.0, 3.0, 0.7,
        -0.5, 0.7, 2.0,
    ])
}

fn min_eig(m: &DMatrix<f64>) -> f64 {
    m.clone().symmetric_eigenvalues().min()
}

fn max_eig(m: &DMatrix<f64>) -> f64 {
    m.clone().symmetric_eigenvalues().max()
}

/// min trace(C X) s.t. X >= I with C > 0 has the unique solution X = I.
#[test]
fn min_trace_over_x_above_identity_is_identity() {
    let C = spd3();
    let mut p = Problem::new("min trace(CX), X >= I");
    let X = p.sym("X", 3);
    p.ge0("X >= I", X - &DMatrix::<f64>::identity(3, 3))
        .unwrap();
    p.minimize(Objective::trace_with(&C, X)).unwrap();
    let s = p.solve(&SolverSettings::default()).unwrap();
    assert_eq!(s.status, SolveStatus::Solved);
    let Xv = s.value_sym(X).unwrap();
    assert!(
        (&Xv - DMatrix::<f64>::identity(3, 3)).abs().max() < 1e-6,
        "{Xv}"
    );
    assert!((s.objective - C.trace()).abs() < 1e-6);
    assert!(s.iterations > 0);
    assert!(s.worst_violation < 1e-6);
}

/// max t s.t. A - t I >= 0 gives t = lambda_min(A).
#[test]
fn max_t_below_a_is_smallest_eigenvalue() {
    let A = spd3();
    let mut p = Problem::new("lambda_min");
    let t = p.scalar("t");
    p.ge0("A - tI >= 0", &A - t.eye(3)).unwrap();
    p.maximize(t).unwrap();
    let s = p.solve(&SolverSettings::default()).unwrap();
    let tv = s.value(t).unwrap();
    assert!((tv - min_eig(&A)).abs() < 1e-7, "{tv} vs {}", min_eig(&A));
    // the same with the inequality written the other way round
    let mut p = Problem::new("lambda_max");
    let t = p.scalar("t");
    p.le0("A - tI <= 0", &A - t.eye(3)).unwrap();
    p.minimize(t).unwrap();
    let s = p.solve(&SolverSettings::default()).unwrap();
    assert!((s.value(t).unwrap() - max_eig(&A)).abs() < 1e-7);
}

/// min trace(X) s.t. trace(C X) = 1, X >= 0 gives 1 / lambda_max(C) at X = v v' / lambda_max.
#[test]
fn trace_equality_constraint_gives_rank_one_solution() {
    let C = spd3();
    let mut p = Problem::new("rank one");
    let X = p.sym("X", 3);
    p.equal("trace(CX) = 1", (&C * X).trace(), Expr::scalar(1.0))
        .unwrap();
    p.ge0("X >= 0", X).unwrap();
    p.minimize(Objective::trace(X)).unwrap();
    let s = p.solve(&SolverSettings::default()).unwrap();
    let eig = C.clone().symmetric_eigen();
    let k = eig.eigenvalues.imax();
    let v = eig.eigenvectors.column(k);
    let expected = v * v.transpose() / eig.eigenvalues[k];
    let Xv = s.value_sym(X).unwrap();
    assert!((s.objective - 1.0 / eig.eigenvalues[k]).abs() < 1e-7);
    assert!((&Xv - &expected).abs().max() < 1e-4, "{Xv} vs {expected}");
    let eq = s.check("trace(CX) = 1").unwrap();
    assert!(eq.violation < 1e-7);
}

/// Entries of a general matrix variable, fixed zeros, diagonal variables and equalities.
#[test]
fn structured_variables_and_equalities() {
    let mut p = Problem::new("structure");
    let free = DMatrix::from_row_slice(2, 3, &[true, false, true, false, true, false]);
    let K = p.mat_pattern("K", &free);
    let D = p.diag("D", 3);
    let target = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, -2.0, 0.0, 3.0, 0.0]);
    p.equal("K = target", K, &target).unwrap();
    p.equal(
        "D = diag(1,2,3)",
        D,
        DMatrix::from_diagonal(&nalgebra::dvector![1.0, 2.0, 3.0]),
    )
    .unwrap();
    let s = p.solve(&SolverSettings::default()).unwrap();
    assert!((s.value_mat(K).unwrap() - target).abs().max() < 1e-8);
    let Dv = s.value_sym(D).unwrap();
    assert!((Dv[(2, 2)] - 3.0).abs() < 1e-8 && Dv[(0, 1)] == 0.0);
    assert_eq!(p.num_params(), 3 + 3);
}

/// A 1x1 LMI goes to the non-negative cone; `nonneg` bounds a scalar.
#[test]
fn scalar_bounds() {
    let mut p = Problem::new("bounds");
    let g = p.scalar("g");
    p.nonneg("g >= 2", g - Expr::scalar(2.0)).unwrap();
    p.ge0("5 - g >= 0", Expr::scalar(5.0) - g).unwrap();
    p.minimize(g).unwrap();
    assert!(
        (p.solve(&SolverSettings::default())
            .unwrap()
            .value(g)
            .unwrap()
            - 2.0)
            .abs()
            < 1e-7
    );
    p.maximize(g).unwrap();
    assert!(
        (p.solve(&SolverSettings::default())
            .unwrap()
            .value(g)
            .unwrap()
            - 5.0)
            .abs()
            < 1e-7
    );
}
