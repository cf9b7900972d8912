//! Cone complementarity linearisation on static-output-feedback stabilisation: find K with
//! A + B K C Schur stable through
//! `[[-X, A + B K C], [*, -P]] < 0`, `[[X, I], [I, P]] >= 0`, `X P = I`
//! (the discrete Lyapunov inequality `Acl' P Acl < P` after a Schur complement, X = P^-1).

#![allow(non_snake_case)]

use eha_synth::ccl::{CclPair, CclSettings, CclStop, ccl};
use eha_synth::lmi::{LmiError, Mat, Problem, SymBlocks};
use nalgebra::DMatrix;

struct Plant {
    A: DMatrix<f64>,
    B: DMatrix<f64>,
    C: DMatrix<f64>,
}

/// Open-loop spectral radius 1.224; two measured states, one input. Only about 0.15 % of
/// the gains in [-3, 3]^2 stabilise it (best spectral radius about 0.945).
#[rustfmt::skip]
fn plant() -> Plant {
    Plant {
        A: DMatrix::from_row_slice(3, 3, &[
            1.2, 0.4, 0.0,
            0.1, 0.7, 0.5,
            0.0, -0.4, 1.05,
        ]),
        B: DMatrix::from_row_slice(3, 1, &[0.0, 1.0, 0.5]),
        C: DMatrix::from_row_slice(2, 3, &[
            1.0, 0.0, 0.0,
            0.0, 0.0, 1.0,
        ]),
    }
}

fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

fn sof_problem(pl: &Plant) -> (Problem, CclPair, Mat) {
    let mut p = Problem::new("SOF stabilisation");
    let X = p.sym("X", 3);
    let P = p.sym("P", 3);
    let K = p.mat("K", 1, 2);
    let acl = &pl.B * K * &pl.C + &pl.A;
    p.lt0(
        "[[-X, Acl], [*, -P]] < 0",
        SymBlocks::new(2).set(0, 0, -X).set(0, 1, acl).set(1, 1, -P),
    )
    .unwrap();
    (p, CclPair { x: X, y: P }, K)
}

#[test]
fn ccl_finds_a_stabilising_static_output_feedback() {
    let pl = plant();
    assert!(spectral_radius(&pl.A) > 1.2);
    let (p, pair, K) = sof_problem(&pl);
    let closed_loop = |k: &DMatrix<f64>| &pl.A + &pl.B * k * &pl.C;
    let report = ccl(&p, pair, &CclSettings::default(), |s| {
        let k = s.value_mat(K)?;
        let rho = spectral_radius(&closed_loop(&k));
        Ok((rho < 1.0).then_some((k, rho)))
    })
    .unwrap();
    assert_eq!(report.stop, CclStop::Accepted, "{:#?}", report.steps);
    assert!(report.converged());
    let (k, rho) = report.accepted.clone().unwrap();
    assert!(
        spectral_radius(&closed_loop(&k)) < 1.0 && rho < 1.0,
        "K = {k}, rho = {rho}"
    );
    // the accepted K is the one in the last solution
    assert_eq!(report.last.value_mat(K).unwrap(), k);
    // the objective t_k = trace(X_{k-1} P + P_{k-1} X) never increases and stays >= 2n
    let objectives: Vec<f64> = report.steps.iter().filter_map(|s| s.objective).collect();
    for w in objectives.windows(2) {
        assert!(
            w[1] <= w[0] * (1.0 + 1e-6),
            "objective rose: {objectives:?}"
        );
    }
    assert!(
        objectives.iter().all(|&t| t >= 6.0 * (1.0 - 1e-6)),
        "{objectives:?}"
    );
    assert!(report.steps.iter().all(|s| s.trace_gap >= -1e-6));
    assert_eq!(report.steps[0].objective, None);
    // the initial feasible point does not stabilise: the linearisation did the work
    assert!(!report.steps[0].accepted && report.steps.len() >= 2);
    assert!(report.steps.last().unwrap().accepted);
}

/// Without a callback the trace test alone stops the iteration, at X P = I.
#[test]
fn ccl_trace_gap_closes_without_callback() {
    let pl = plant();
    let (p, pair, K) = sof_problem(&pl);
    let settings = CclSettings {
        tol: 1e-5,
        max_iter: 200,
        ..CclSettings::default()
    };
    let report = ccl(&p, pair, &settings, |_| Ok(None::<()>)).unwrap();
    assert_eq!(report.stop, CclStop::TraceGap, "{:#?}", report.steps);
    let last = report.steps.last().unwrap();
    assert!(last.trace_gap <= 3.0 * 1e-5);
    let X = report.last.value_sym(pair.x).unwrap();
    let P = report.last.value_sym(pair.y).unwrap();
    assert!((&X * &P - DMatrix::<f64>::identity(3, 3)).abs().max() < 1e-2);
    // X P = I turns the LMI into Acl' P Acl < P: the gain stabilises
    let k = report.last.value_mat(K).unwrap();
    assert!(spectral_radius(&(&pl.A + &pl.B * k * &pl.C)) < 1.0);
}

/// A plant no static output feedback can stabilise (y = x1 only, K scalar, see below):
/// the iteration stops without acceptance rather than looping or panicking.
#[test]
fn ccl_reports_failure_on_a_non_stabilisable_plant() {
    // x+ = [[1.1, 1], [0, 0.9]] x + [0; 1] u, y = x1: A + B k C = [[1.1, 1], [k, 0.9]] has
    // trace 2 and determinant 0.99 - k; Schur stability needs |det| < 1 and 2 < 1 + det,
    // i.e. k > -0.01 and k < -0.01 at once.
    let A = DMatrix::from_row_slice(2, 2, &[1.1, 1.0, 0.0, 0.9]);
    let B = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let C = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
    let mut p = Problem::new("not SOF stabilisable");
    let X = p.sym("X", 2);
    let P = p.sym("P", 2);
    let K = p.mat("K", 1, 1);
    p.lt0(
        "[[-X, Acl], [*, -P]] < 0",
        SymBlocks::new(2)
            .set(0, 0, -X)
            .set(0, 1, &B * K * &C + &A)
            .set(1, 1, -P),
    )
    .unwrap();
    let settings = CclSettings {
        max_iter: 15,
        ..CclSettings::default()
    };
    match ccl(&p, CclPair { x: X, y: P }, &settings, |s| {
        let k = s.value_mat(K)?;
        Ok((spectral_radius(&(&A + &B * k * &C)) < 1.0).then_some(()))
    }) {
        Ok(report) => {
            assert!(report.accepted.is_none());
            assert!(!report.converged(), "{:?}", report.stop);
        }
        Err(e) => assert!(matches!(e, LmiError::Infeasible { .. }), "{e}"),
    }
}
