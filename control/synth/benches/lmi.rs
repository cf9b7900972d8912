//! Solve times of small LMI problems of the sizes the syntheses use. Each benchmark times
//! `Problem::solve` (standard-form assembly, clarabel set-up and solve, the independent
//! eigenvalue check); `build+solve` also times writing the problem. After criterion, one line
//! per problem gives clarabel's own solve time and its iteration count.
//!
//! - `lyapunov_3`: A'PA - P < 0, P > I, 3 states (feasibility; 6 unknowns, a 3x3 and a 3x3 cone)
//! - `brl_3x2x2`: minimise gamma subject to the bounded real lemma (C.18), 3 states, 2 inputs,
//!   2 outputs (7 unknowns, a 10x10 cone)
//! - `c15_ccl_step`: one CCL step for the PI+FF H-infinity design (C.15)-(C.16) on the
//!   Appendix C EHA model (exact ZOH, Ts = 1 ms): P, Q 5x5, K 1x3, gamma; a 14x14 and a 10x10
//!   cone, 34 unknowns, objective gamma + trace(Xk Q + Yk P)

#![allow(non_snake_case)]

use std::hint::black_box;

use criterion::Criterion;
use eha_control::EhaParams;
use eha_control::model::design::{appendix_c_zoh, pi_ff_augmented};
use eha_synth::lmi::{ConstMatrix, Expr, Objective, Problem, SolverSettings, SymBlocks};
use nalgebra::DMatrix;

fn dm<const R: usize, const C: usize>(rows: [[f64; C]; R]) -> DMatrix<f64> {
    DMatrix::from_fn(R, C, |i, j| rows[i][j])
}

fn lyapunov() -> Problem {
    let A = dm([[0.9, 1.5, 0.0], [0.0, 0.5, 2.0], [0.0, 0.0, -0.6]]);
    let mut p = Problem::new("lyapunov_3");
    let P = p.sym("P", 3);
    p.lt0("A'PA - P < 0", &A.transpose() * P * &A - P).unwrap();
    p.gt0("P > I", P - &DMatrix::<f64>::identity(3, 3)).unwrap();
    p
}

fn brl() -> Problem {
    let (r, w): (f64, f64) = (0.95, 0.3);
    let A = dm([
        [r * w.cos(), -r * w.sin(), 0.0],
        [r * w.sin(), r * w.cos(), 0.0],
        [0.2, 0.1, 0.5],
    ]);
    let B = dm([[1.0, 0.0], [0.0, 0.5], [0.3, 1.0]]);
    let C = dm([[0.4, -0.2, 1.0], [0.0, 0.7, 0.1]]);
    let D = dm([[0.1, 0.0], [0.05, -0.2]]);
    let mut p = Problem::new("brl_3x2x2");
    let P = p.sym("P", 3);
    let g = p.scalar("gamma");
    let lmi = SymBlocks::new(4)
        .set(0, 0, -P)
        .set(0, 1, P * &A)
        .set(0, 2, P * &B)
        .set(1, 1, -P)
        .set(1, 3, Expr::constant(&C.transpose()))
        .set(2, 2, -g.eye(2))
        .set(2, 3, Expr::constant(&D.transpose()))
        .set(3, 3, -g.eye(2));
    p.lt0("BRL", lmi).unwrap();
    p.gt0("P > 0", P).unwrap();
    p.minimize(g).unwrap();
    p
}

/// (C.15)-(C.16) with the CCL objective linearised at P_k = Q_k = I.
fn c15_step() -> Problem {
    let model = appendix_c_zoh(&EhaParams::default(), 1e-3).unwrap();
    let aug = pi_ff_augmented(&model, 1.0);
    let (Ab, Bb, B1, Cb, Db) = (
        aug.abar.to_dmatrix(),
        aug.bbar.to_dmatrix(),
        aug.b1bar.to_dmatrix(),
        aug.cbar.to_dmatrix(),
        aug.dbar.to_dmatrix(),
    );
    let E = dm([[0.0, 0.0, 0.0, 1.0, 0.0]]);
    let F = dm([[1e-3]]);
    let mut p = Problem::new("c15_ccl_step");
    let P = p.sym("P", 5);
    let Q = p.sym("Q", 5);
    let K = p.mat("K", 1, 3);
    let g = p.scalar("gamma");
    let acl = &Bb * K * &Cb + &Ab;
    let bcl = &Bb * K * &Db + &B1;
    let ccl = &F * K * &Cb + &E;
    let dcl = &F * K * &Db;
    let c15 = SymBlocks::new(4)
        .set(0, 0, -Q)
        .set(0, 1, acl)
        .set(0, 2, bcl)
        .set(1, 1, -P)
        .set(1, 3, ccl.t())
        .set(2, 2, -g.eye(3))
        .set(2, 3, dcl.t())
        .set(3, 3, -g.eye(1));
    p.lt0("(C.15)", c15).unwrap();
    let c16 = SymBlocks::new(2)
        .set(0, 0, P)
        .set(0, 1, Expr::identity(5))
        .set(1, 1, Q);
    p.gt0("(C.16)", c16).unwrap();
    let I5 = DMatrix::<f64>::identity(5, 5);
    p.minimize(
        Objective::scalar(g) + Objective::trace_with(&I5, Q) + Objective::trace_with(&I5, P),
    )
    .unwrap();
    p
}

/// Writes one benchmark problem.
type Builder = fn() -> Problem;

fn main() {
    let mut c = Criterion::default().configure_from_args();
    let settings = SolverSettings::default();
    let problems: [(&str, Builder); 3] = [
        ("lyapunov_3", lyapunov),
        ("brl_3x2x2", brl),
        ("c15_ccl_step", c15_step),
    ];
    for (name, build) in problems {
        let p = build();
        c.bench_function(&format!("solve/{name}"), |b| {
            b.iter(|| black_box(p.solve(&settings).unwrap()))
        });
        c.bench_function(&format!("build+solve/{name}"), |b| {
            b.iter(|| black_box(build().solve(&settings).unwrap()))
        });
    }
    c.final_summary();
    for (name, build) in problems {
        let s = build().solve(&settings).unwrap();
        println!(
            "{name}: {} unknowns, {} interior-point iterations, clarabel solve {:.1} us, total {:.1} us, worst violation {:.1e}",
            build().num_params(),
            s.iterations,
            s.solver_time.as_secs_f64() * 1e6,
            s.total_time.as_secs_f64() * 1e6,
            s.worst_violation,
        );
    }
}
