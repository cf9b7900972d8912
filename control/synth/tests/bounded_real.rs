//! The discrete bounded real lemma in the form of (C.18) against an H-infinity norm computed
//! here by a dense frequency sweep on the unit circle.

#![allow(non_snake_case)]

use eha_synth::lmi::{Expr, Problem, SolverSettings, SymBlocks};
use nalgebra::{Complex, DMatrix};

struct System {
    A: DMatrix<f64>,
    B: DMatrix<f64>,
    C: DMatrix<f64>,
    D: DMatrix<f64>,
}

/// A lightly damped pair of poles at 0.95 exp(+-0.3j) and a real pole at 0.5, two inputs,
/// two outputs, a direct feedthrough.
#[rustfmt::skip]
fn system() -> System {
    let (r, w): (f64, f64) = (0.95, 0.3);
    System {
        A: DMatrix::from_row_slice(3, 3, &[
            r * w.cos(), -r * w.sin(), 0.0,
            r * w.sin(), r * w.cos(), 0.0,
            0.2, 0.1, 0.5,
        ]),
        B: DMatrix::from_row_slice(3, 2, &[
            1.0, 0.0,
            0.0, 0.5,
            0.3, 1.0,
        ]),
        C: DMatrix::from_row_slice(2, 3, &[
            0.4, -0.2, 1.0,
            0.0, 0.7, 0.1,
        ]),
        D: DMatrix::from_row_slice(2, 2, &[
            0.1, 0.0,
            0.05, -0.2,
        ]),
    }
}

/// Largest singular value of C (zI - A)^-1 B + D at z = exp(j w).
fn gain(s: &System, w: f64) -> f64 {
    let c = |m: &DMatrix<f64>| m.map(|v| Complex::new(v, 0.0));
    let n = s.A.nrows();
    let z = Complex::from_polar(1.0, w);
    let zi_a = DMatrix::<Complex<f64>>::identity(n, n) * z - c(&s.A);
    let x = zi_a.lu().solve(&c(&s.B)).unwrap();
    let g = c(&s.C) * x + c(&s.D);
    g.singular_values().max()
}

/// Dense sweep of [0, pi], then golden-section refinement around the best sample.
fn hinf_norm_by_sweep(s: &System) -> f64 {
    let n = 4_000;
    let h = std::f64::consts::PI / n as f64;
    let best = (0..=n)
        .map(|k| k as f64 * h)
        .max_by(|a, b| gain(s, *a).total_cmp(&gain(s, *b)))
        .unwrap();
    let (mut a, mut b) = ((best - h).max(0.0), (best + h).min(std::f64::consts::PI));
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..60 {
        let (c, d) = (b - phi * (b - a), a + phi * (b - a));
        if gain(s, c) > gain(s, d) {
            b = d;
        } else {
            a = c;
        }
    }
    gain(s, 0.5 * (a + b))
        .max(gain(s, 0.0))
        .max(gain(s, std::f64::consts::PI))
}

#[test]
fn bounded_real_lemma_gamma_matches_frequency_sweep() {
    let s = system();
    let (n, m, p) = (3, 2, 2);
    let mut prob = Problem::new("discrete BRL");
    let P = prob.sym("P", n);
    let g = prob.scalar("gamma");
    // (C.18) with K = 0: [[-P, PA, PB, 0], [*, -P, 0, C'], [*, *, -gI, D'], [*, *, *, -gI]] < 0
    let brl = SymBlocks::new(4)
        .set(0, 0, -P)
        .set(0, 1, P * &s.A)
        .set(0, 2, P * &s.B)
        .set(1, 1, -P)
        .set(1, 3, Expr::constant(&s.C.transpose()))
        .set(2, 2, -g.eye(m))
        .set(2, 3, Expr::constant(&s.D.transpose()))
        .set(3, 3, -g.eye(p));
    prob.lt0("BRL (C.18)", brl).unwrap();
    prob.gt0("P > 0", P).unwrap();
    prob.minimize(g).unwrap();
    let sol = prob.solve(&SolverSettings::default()).unwrap();
    let gamma = sol.value(g).unwrap();
    let sweep = hinf_norm_by_sweep(&s);
    let rel = (gamma - sweep).abs() / sweep;
    assert!(
        rel < 1e-4,
        "gamma {gamma} vs sweep {sweep} (relative {rel:e})"
    );
    assert!(
        sweep > 2.0,
        "the test system should have a resonant peak, got {sweep}"
    );
}
