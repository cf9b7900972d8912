//! Bad input and failed solves come back as typed errors that name the constraint and the
//! block; nothing panics.

#![allow(non_snake_case)]

use eha_synth::lmi::{
    Expr, LmiError, Objective, Problem, Shape, SolveStatus, SolverSettings, SymBlocks,
};
use nalgebra::DMatrix;

fn eye(n: usize) -> DMatrix<f64> {
    DMatrix::identity(n, n)
}

#[test]
fn block_of_the_wrong_size_names_lmi_and_block() {
    let mut p = Problem::new("dims");
    let P = p.sym("P", 3);
    let wrong = DMatrix::<f64>::zeros(2, 3); // row 0 of blocks is 3 high
    let err = p
        .lt0(
            "(C.15)",
            SymBlocks::new(2)
                .set(0, 0, -P)
                .set(0, 1, &wrong)
                .set(1, 1, -P),
        )
        .unwrap_err();
    assert_eq!(
        err,
        LmiError::Dimension {
            lmi: "(C.15)".into(),
            block: "block (0,1)".into(),
            expected: Shape::new(3, 3),
            got: Shape::new(2, 3),
        }
    );
    assert!(err.to_string().contains("(C.15)") && err.to_string().contains("block (0,1)"));
}

#[test]
fn mismatch_inside_an_expression_names_the_operation() {
    let mut p = Problem::new("dims");
    let P = p.sym("P", 3);
    let K = p.mat("K", 1, 2);
    let B = DMatrix::<f64>::zeros(3, 1);
    let err = p
        .lt0(
            "(D.18)",
            SymBlocks::new(2).set(0, 0, -P).set(1, 1, P + &B * K),
        )
        .unwrap_err();
    match err {
        LmiError::Dimension {
            lmi,
            block,
            expected,
            got,
        } => {
            assert_eq!(lmi, "(D.18)");
            assert_eq!(block, "block (1,1), in addition");
            assert_eq!((expected, got), (Shape::new(3, 3), Shape::new(3, 2)));
        }
        e => panic!("{e:?}"),
    }
    // a left factor that does not fit
    let err = p.gt0("P K", &B * P).unwrap_err();
    assert!(
        matches!(err, LmiError::Dimension { ref block, .. } if block.contains("left multiplication")),
        "{err}"
    );
    // a non-square LMI
    let err = p.gt0("K > 0", K).unwrap_err();
    assert!(
        matches!(err, LmiError::Dimension { got, .. } if got == Shape::new(1, 2)),
        "{err}"
    );
}

#[test]
fn non_finite_data_is_refused_with_its_place() {
    let mut p = Problem::new("nan");
    let P = p.sym("P", 2);
    let mut A = eye(2);
    A[(0, 1)] = f64::NAN;
    let err = p
        .lt0(
            "Lyap",
            SymBlocks::new(2)
                .set(0, 0, -P)
                .set(0, 1, P * &A)
                .set(1, 1, -P),
        )
        .unwrap_err();
    assert!(
        matches!(&err, LmiError::NonFinite { at } if at.contains("Lyap") && at.contains("block (0,1)")),
        "{err}"
    );
    // finite factors whose product overflows
    let big = eye(2) * 1e300;
    let err = p.lt0("overflow", &big * P * &big).unwrap_err();
    assert!(
        matches!(&err, LmiError::NonFinite { at } if at.contains("overflow")),
        "{err}"
    );
    let err = p.minimize(Objective::trace_with(&A, P)).unwrap_err();
    assert!(matches!(err, LmiError::NonFinite { .. }), "{err}");
}

#[test]
fn non_symmetric_diagonal_block_is_refused() {
    let mut p = Problem::new("asym");
    let P = p.sym("P", 2);
    let A = DMatrix::from_row_slice(2, 2, &[0.5, 1.0, 0.0, 0.3]);
    // `A P` where `A P + P A'` was meant
    let err = p
        .lt0("Lyap", SymBlocks::new(2).set(0, 0, &A * P).set(1, 1, -P))
        .unwrap_err();
    assert!(
        matches!(&err, LmiError::NotSymmetric { lmi, block, .. } if lmi == "Lyap" && block == "block (0,0)"),
        "{err}"
    );
    // the intended form is accepted
    p.lt0("Lyap ok", (&A * P).he()).unwrap();
}

#[test]
fn malformed_block_grids_are_refused() {
    let mut p = Problem::new("grid");
    let P = p.sym("P", 2);
    let twice = SymBlocks::new(2)
        .set(0, 0, P)
        .set(0, 1, P)
        .set(1, 0, P)
        .set(1, 1, P);
    assert!(matches!(
        p.ge0("twice", twice),
        Err(LmiError::Blocks { .. })
    ));
    let outside = SymBlocks::new(2).set(0, 0, P).set(2, 2, P);
    assert!(matches!(
        p.ge0("outside", outside),
        Err(LmiError::Blocks { .. })
    ));
    let unsized_row = SymBlocks::new(2).set(0, 0, P);
    assert!(
        matches!(p.ge0("unsized", unsized_row), Err(LmiError::Blocks { ref problem, .. }) if problem.contains("row 1"))
    );
    // with the size given the zero row is fine (and makes the LMI infeasible for > 0)
    p.ge0("sized", SymBlocks::new(2).set(0, 0, P).size(1, 1))
        .unwrap();
    // a lower block stands for its transpose above the diagonal
    let B = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    p.ge0(
        "lower",
        SymBlocks::new(2)
            .set(0, 0, P)
            .set(1, 0, &B)
            .set(1, 1, Expr::identity(1)),
    )
    .unwrap();
}

#[test]
fn variables_of_another_problem_are_refused() {
    let mut a = Problem::new("a");
    let mut b = Problem::new("b");
    let _ = a.sym("X", 2);
    let Y = b.sym("Y", 2);
    let err = a.gt0("Y > 0", Y).unwrap_err();
    assert!(
        matches!(&err, LmiError::ForeignVariable { problem, .. } if problem == "a"),
        "{err}"
    );
    b.gt0("Y > 0", Y - &eye(2)).unwrap();
    b.minimize(Objective::trace(Y)).unwrap();
    let s = b.solve(&SolverSettings::default()).unwrap();
    let Z = a.sym("Z", 2);
    assert!(matches!(
        s.value_sym(Z),
        Err(LmiError::ForeignVariable { .. })
    ));
}

#[test]
fn unbounded_objective_is_reported() {
    let mut p = Problem::new("unbounded");
    let g = p.scalar("gamma");
    let P = p.sym("P", 2);
    p.gt0("P > 0", P).unwrap();
    p.ge0("gamma I - P >= 0", g.eye(2) - P).unwrap();
    p.maximize(g).unwrap();
    assert_eq!(
        p.solve(&SolverSettings::default()).unwrap_err(),
        LmiError::Unbounded {
            problem: "unbounded".into()
        }
    );
}

#[test]
fn iteration_limit_is_inaccurate_not_solved() {
    let mut p = Problem::new("limit");
    let P = p.sym("P", 3);
    let A = DMatrix::from_row_slice(3, 3, &[0.9, 1.5, 0.0, 0.0, 0.5, 2.0, 0.0, 0.0, -0.6]);
    p.le0("Lyap", &A.transpose() * P * &A - P + &eye(3))
        .unwrap();
    p.minimize(Objective::trace(P)).unwrap();
    let settings = SolverSettings {
        max_iter: 2,
        ..SolverSettings::default()
    };
    match p.solve(&settings).unwrap_err() {
        LmiError::Inaccurate {
            status, iterations, ..
        } => {
            // clarabel calls a stop at the limit `AlmostSolved` when the reduced tolerances hold
            assert!(
                matches!(
                    status,
                    SolveStatus::MaxIterations | SolveStatus::AlmostSolved
                ),
                "{status:?}"
            );
            assert_eq!(iterations, 2);
        }
        e => panic!("{e:?}"),
    }
}

/// The independent check catches a point that misses a constraint by more than allowed:
/// with a loose solver tolerance (1e-2) the minimum-trace Lyapunov matrix misses its LMI by
/// about 1e-4 of its scale, 100 times the default check tolerance.
#[test]
fn independent_check_reports_violations() {
    let A = DMatrix::from_row_slice(3, 3, &[0.9, 1.5, 0.0, 0.0, 0.5, 2.0, 0.0, 0.0, -0.6]);
    let mut p = Problem::new("check");
    let P = p.sym("P", 3);
    let x = p.scalar("x");
    p.equal("x = 1", x, Expr::scalar(1.0)).unwrap();
    p.le0("Lyap", &A.transpose() * P * &A - P + x.eye(3))
        .unwrap();
    p.minimize(Objective::trace(P)).unwrap();
    let loose = SolverSettings {
        tol: 1e-2,
        ..SolverSettings::default()
    };
    match p.solve(&loose) {
        Err(LmiError::Violated {
            lmi,
            violation,
            tolerance,
        }) => {
            assert_eq!(lmi, "Lyap");
            assert!(violation > tolerance);
        }
        other => panic!("expected Violated, got {other:?}"),
    }
    let s = p.solve(&SolverSettings::default()).unwrap();
    assert!(s.checks.iter().all(|c| c.violation <= c.tolerance));
    assert!(s.worst_violation <= 1e-6);
}

#[test]
fn invalid_settings_are_refused() {
    let mut p = Problem::new("settings");
    let P = p.sym("P", 2);
    p.gt0("P > 0", P).unwrap();
    for (bad, field) in [
        (
            SolverSettings {
                tol: -1.0,
                ..SolverSettings::default()
            },
            "tol",
        ),
        (
            SolverSettings {
                verify_tol: f64::NAN,
                ..SolverSettings::default()
            },
            "verify_tol",
        ),
        (
            SolverSettings {
                strict_margin: 2.0,
                ..SolverSettings::default()
            },
            "strict_margin",
        ),
        (
            SolverSettings {
                max_iter: 0,
                ..SolverSettings::default()
            },
            "max_iter",
        ),
    ] {
        assert!(
            matches!(p.solve(&bad), Err(LmiError::InvalidSetting { field: f, .. }) if f == field)
        );
    }
}
