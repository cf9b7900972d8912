//! Closed loops of a generalised plant with an output-feedback controller (Appendix B) and of
//! the PI+FF static output feedback (Appendix C), as [`DiscreteSystem`]s for analysis and as
//! time-domain simulations.

use nalgebra::{DMatrix, DVector, RowVector3};

use super::AnalysisError;
use super::system::{DiscreteSystem, check_matrix, check_square, check_ts};
use crate::model::AugmentedSof;

/// Discrete generalised plant (B.2) with `D22 = 0`:
/// `x+ = A x + B1 w + B2 u`, `e1 = C1 x + D11 w + D12 u` (performance output),
/// `e2 = C2 x + D21 w` (measurement fed to the controller).
#[derive(Debug, Clone, PartialEq)]
pub struct GeneralisedPlant {
    a: DMatrix<f64>,
    b1: DMatrix<f64>,
    b2: DMatrix<f64>,
    c1: DMatrix<f64>,
    c2: DMatrix<f64>,
    d11: DMatrix<f64>,
    d12: DMatrix<f64>,
    d21: DMatrix<f64>,
    ts: f64,
}

impl GeneralisedPlant {
    /// Validates shapes (n states, nw exogenous inputs, nu controls, p1 performance outputs,
    /// p2 measurements, all >= 1), finiteness and `ts > 0`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        a: DMatrix<f64>,
        b1: DMatrix<f64>,
        b2: DMatrix<f64>,
        c1: DMatrix<f64>,
        c2: DMatrix<f64>,
        d11: DMatrix<f64>,
        d12: DMatrix<f64>,
        d21: DMatrix<f64>,
        ts: f64,
    ) -> Result<Self, AnalysisError> {
        check_ts(ts)?;
        let n = check_square("a", &a)?;
        let (nw, nu) = (b1.ncols().max(1), b2.ncols().max(1));
        let (p1, p2) = (c1.nrows().max(1), c2.nrows().max(1));
        check_matrix("b1", &b1, n, nw, "as many rows as A, at least one column")?;
        check_matrix("b2", &b2, n, nu, "as many rows as A, at least one column")?;
        check_matrix("c1", &c1, p1, n, "as many columns as A, at least one row")?;
        check_matrix("c2", &c2, p2, n, "as many columns as A, at least one row")?;
        check_matrix("d11", &d11, p1, nw, "rows of C1 x columns of B1")?;
        check_matrix("d12", &d12, p1, nu, "rows of C1 x columns of B2")?;
        check_matrix("d21", &d21, p2, nw, "rows of C2 x columns of B1")?;
        Ok(Self {
            a,
            b1,
            b2,
            c1,
            c2,
            d11,
            d12,
            d21,
            ts,
        })
    }

    /// State matrix A (n x n).
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    /// Exogenous-input matrix B1 (n x nw): how w drives the state.
    pub fn b1(&self) -> &DMatrix<f64> {
        &self.b1
    }
    /// Control-input matrix B2 (n x nu): how u drives the state.
    pub fn b2(&self) -> &DMatrix<f64> {
        &self.b2
    }
    /// Performance-output matrix C1 (p1 x n) of `e1`.
    pub fn c1(&self) -> &DMatrix<f64> {
        &self.c1
    }
    /// Measurement matrix C2 (p2 x n) of `e2`.
    pub fn c2(&self) -> &DMatrix<f64> {
        &self.c2
    }
    /// Feedthrough D11 (p1 x nw) from w to the performance output `e1`.
    pub fn d11(&self) -> &DMatrix<f64> {
        &self.d11
    }
    /// Feedthrough D12 (p1 x nu) from u to the performance output `e1`.
    pub fn d12(&self) -> &DMatrix<f64> {
        &self.d12
    }
    /// Feedthrough D21 (p2 x nw) from w to the measurement `e2`.
    pub fn d21(&self) -> &DMatrix<f64> {
        &self.d21
    }
    /// Sampling period [s].
    pub fn ts(&self) -> f64 {
        self.ts
    }
    /// Number of plant states n.
    pub fn states(&self) -> usize {
        self.a.nrows()
    }
    /// Number of exogenous inputs nw (columns of B1).
    pub fn exogenous_inputs(&self) -> usize {
        self.b1.ncols()
    }
    /// Number of control inputs nu (columns of B2).
    pub fn controls(&self) -> usize {
        self.b2.ncols()
    }
    /// Number of performance outputs p1 (rows of C1).
    pub fn performance_outputs(&self) -> usize {
        self.c1.nrows()
    }
    /// Number of measurements p2 (rows of C2).
    pub fn measurements(&self) -> usize {
        self.c2.nrows()
    }
}

/// Dynamic output-feedback controller (B.3): `xk+ = Ak xk + Bk e2`, `u = Ck xk + Dk e2`.
/// The order nk may be 0 (a static gain `u = Dk e2`).
#[derive(Debug, Clone, PartialEq)]
pub struct OutputFeedbackController {
    ak: DMatrix<f64>,
    bk: DMatrix<f64>,
    ck: DMatrix<f64>,
    dk: DMatrix<f64>,
}

impl OutputFeedbackController {
    /// Validates shapes (Ak nk x nk, Bk nk x p2, Ck nu x nk, Dk nu x p2) and finiteness.
    pub fn new(
        ak: DMatrix<f64>,
        bk: DMatrix<f64>,
        ck: DMatrix<f64>,
        dk: DMatrix<f64>,
    ) -> Result<Self, AnalysisError> {
        let nk = ak.nrows();
        check_matrix("ak", &ak, nk, nk, "a square matrix")?;
        let (nu, p2) = (dk.nrows(), dk.ncols());
        check_matrix("dk", &dk, nu, p2, "controls x measurements")?;
        check_matrix("bk", &bk, nk, p2, "rows of Ak x columns of Dk")?;
        check_matrix("ck", &ck, nu, nk, "rows of Dk x columns of Ak")?;
        Ok(Self { ak, bk, ck, dk })
    }

    /// Static gain `u = Dk e2` (order 0).
    pub fn static_gain(dk: DMatrix<f64>) -> Result<Self, AnalysisError> {
        let (nu, p2) = dk.shape();
        Self::new(
            DMatrix::zeros(0, 0),
            DMatrix::zeros(0, p2),
            DMatrix::zeros(nu, 0),
            dk,
        )
    }

    /// Controller state matrix Ak (nk x nk) of (B.3).
    pub fn ak(&self) -> &DMatrix<f64> {
        &self.ak
    }
    /// Controller input matrix Bk (nk x p2) of (B.3): how the measurement e2 drives xk.
    pub fn bk(&self) -> &DMatrix<f64> {
        &self.bk
    }
    /// Controller output matrix Ck (nu x nk) of (B.3).
    pub fn ck(&self) -> &DMatrix<f64> {
        &self.ck
    }
    /// Controller feedthrough Dk (nu x p2) of (B.3) from e2 to u.
    pub fn dk(&self) -> &DMatrix<f64> {
        &self.dk
    }
    /// Controller order nk.
    pub fn order(&self) -> usize {
        self.ak.nrows()
    }

    fn check_fits(&self, plant: &GeneralisedPlant) -> Result<(), AnalysisError> {
        check_matrix(
            "dk",
            &self.dk,
            plant.controls(),
            plant.measurements(),
            "controls x measurements of the plant",
        )
    }
}

/// The closed loop (B.4) from w to e1, states `[xg; xk]`:
/// `Acl = [[A + B2 Dk C2, B2 Ck], [Bk C2, Ak]]`, `Bcl = [B1 + B2 Dk D21; Bk D21]`,
/// `Ccl = [C1 + D12 Dk C2, D12 Ck]`, `Dcl = D11 + D12 Dk D21`.
pub fn closed_loop(
    plant: &GeneralisedPlant,
    controller: &OutputFeedbackController,
) -> Result<DiscreteSystem, AnalysisError> {
    controller.check_fits(plant)?;
    let (n, nk) = (plant.states(), controller.order());
    let (nw, p1) = (plant.exogenous_inputs(), plant.performance_outputs());
    let (b2, c2, d12, d21) = (plant.b2(), plant.c2(), plant.d12(), plant.d21());
    let (ak, bk, ck, dk) = (
        &controller.ak,
        &controller.bk,
        &controller.ck,
        &controller.dk,
    );
    let mut a = DMatrix::zeros(n + nk, n + nk);
    a.view_mut((0, 0), (n, n))
        .copy_from(&(plant.a() + b2 * dk * c2));
    a.view_mut((0, n), (n, nk)).copy_from(&(b2 * ck));
    a.view_mut((n, 0), (nk, n)).copy_from(&(bk * c2));
    a.view_mut((n, n), (nk, nk)).copy_from(ak);
    let mut b = DMatrix::zeros(n + nk, nw);
    b.view_mut((0, 0), (n, nw))
        .copy_from(&(plant.b1() + b2 * dk * d21));
    b.view_mut((n, 0), (nk, nw)).copy_from(&(bk * d21));
    let mut c = DMatrix::zeros(p1, n + nk);
    c.view_mut((0, 0), (p1, n))
        .copy_from(&(plant.c1() + d12 * dk * c2));
    c.view_mut((0, n), (p1, nk)).copy_from(&(d12 * ck));
    let d = plant.d11() + d12 * dk * d21;
    DiscreteSystem::new(a, b, c, d, plant.ts())
}

/// Time histories of a simulated closed loop, one column per sample k = 0..N-1.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopTrace {
    /// Plant states x_k (n x N).
    pub x: DMatrix<f64>,
    /// Controller states xk_k (nk x N).
    pub xk: DMatrix<f64>,
    /// Controls u_k (nu x N).
    pub u: DMatrix<f64>,
    /// Performance outputs e1_k (p1 x N).
    pub e1: DMatrix<f64>,
    /// Measurements e2_k (p2 x N).
    pub e2: DMatrix<f64>,
}

/// Simulates plant (B.2) and controller (B.3) step by step from zero initial states for the
/// exogenous sequence `w` (nw x N, held over each sample as the ZOH assumes).
pub fn simulate(
    plant: &GeneralisedPlant,
    controller: &OutputFeedbackController,
    w: &DMatrix<f64>,
) -> Result<ClosedLoopTrace, AnalysisError> {
    controller.check_fits(plant)?;
    let steps = w.ncols();
    check_matrix(
        "w",
        w,
        plant.exogenous_inputs(),
        steps,
        "one row per exogenous input",
    )?;
    let (n, nk, nu) = (plant.states(), controller.order(), plant.controls());
    let mut trace = ClosedLoopTrace {
        x: DMatrix::zeros(n, steps),
        xk: DMatrix::zeros(nk, steps),
        u: DMatrix::zeros(nu, steps),
        e1: DMatrix::zeros(plant.performance_outputs(), steps),
        e2: DMatrix::zeros(plant.measurements(), steps),
    };
    let mut x = DVector::zeros(n);
    let mut xk = DVector::zeros(nk);
    for k in 0..steps {
        let wk = w.column(k);
        let e2 = plant.c2() * &x + plant.d21() * wk;
        let u = &controller.ck * &xk + &controller.dk * &e2;
        let e1 = plant.c1() * &x + plant.d11() * wk + plant.d12() * &u;
        trace.x.set_column(k, &x);
        trace.xk.set_column(k, &xk);
        trace.u.set_column(k, &u);
        trace.e1.set_column(k, &e1);
        trace.e2.set_column(k, &e2);
        x = plant.a() * &x + plant.b1() * wk + plant.b2() * &u;
        xk = &controller.ak * &xk + &controller.bk * &e2;
    }
    Ok(trace)
}

/// The PI+FF closed loop (C.14) with the performance output (C.13) `z = E xbar + F u`:
/// `x+ = (Abar + Bbar K Cbar) x + (Bbar K Dbar + B1bar) w`,
/// `z = (E + F K Cbar) x + F K Dbar w`, with `w = [r, v1, v2]`.
/// `e` is q x 5 and `f` is q x 1; `ts` is the model's sampling period.
pub fn pi_ff_closed_loop(
    aug: &AugmentedSof,
    k: [f64; 3],
    e: &DMatrix<f64>,
    f: &DMatrix<f64>,
    ts: f64,
) -> Result<DiscreteSystem, AnalysisError> {
    let q = e.nrows().max(1);
    check_matrix("e", e, q, 5, "q x 5 (one column per augmented state)")?;
    check_matrix("f", f, q, 1, "q x 1 (as many rows as E)")?;
    let to_dyn = |m: &[f64], r: usize, c: usize| DMatrix::from_column_slice(r, c, m);
    let a = to_dyn(aug.closed_loop(k).as_slice(), 5, 5);
    let b = to_dyn(aug.closed_loop_exogenous(k).as_slice(), 5, 3);
    let k_row = to_dyn(RowVector3::from(k).as_slice(), 1, 3);
    let cbar = to_dyn(aug.cbar.as_slice(), 3, 5);
    let dbar = to_dyn(aug.dbar.as_slice(), 3, 3);
    let c = e + f * &k_row * cbar;
    let d = f * k_row * dbar;
    DiscreteSystem::new(a, b, c, d, ts)
}

/// The PI+FF closed loop (C.14) from `w = [r, v1, v2]` to the tracking error
/// `e_k = r_k - y_k - v2_k` (the first output of (C.11): `Cbar[0] xbar + Dbar[0] w`).
pub fn pi_ff_error_closed_loop(
    aug: &AugmentedSof,
    k: [f64; 3],
    ts: f64,
) -> Result<DiscreteSystem, AnalysisError> {
    let to_dyn = |m: &[f64], r: usize, c: usize| DMatrix::from_column_slice(r, c, m);
    DiscreteSystem::new(
        to_dyn(aug.closed_loop(k).as_slice(), 5, 5),
        to_dyn(aug.closed_loop_exogenous(k).as_slice(), 5, 3),
        to_dyn(aug.cbar.row(0).transpose().as_slice(), 1, 5),
        to_dyn(aug.dbar.row(0).transpose().as_slice(), 1, 3),
        ts,
    )
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy
mod tests {
    use super::*;

    fn dm(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    #[test]
    fn controller_shapes_are_checked() {
        let e = OutputFeedbackController::new(
            DMatrix::identity(2, 2),
            DMatrix::zeros(3, 1),
            DMatrix::zeros(1, 2),
            DMatrix::zeros(1, 1),
        );
        assert!(matches!(
            e,
            Err(AnalysisError::Shape {
                name: "bk",
                rows: 3,
                ..
            })
        ));
        let k = OutputFeedbackController::static_gain(dm(1, 1, &[2.0])).unwrap();
        assert_eq!(k.order(), 0);
        let plant = GeneralisedPlant::new(
            dm(1, 1, &[0.5]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[1.0]),
            dm(2, 1, &[1.0, 0.0]),
            dm(1, 1, &[0.0]),
            dm(1, 1, &[0.0]),
            dm(2, 1, &[0.0, 1.0]),
            0.1,
        )
        .unwrap();
        // Two measurements but a 1 x 1 Dk.
        assert!(matches!(
            closed_loop(&plant, &k),
            Err(AnalysisError::Shape { name: "dk", .. })
        ));
        assert!(matches!(
            GeneralisedPlant::new(
                dm(1, 1, &[0.5]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[1.0]),
                dm(1, 1, &[1.0]),
                dm(1, 2, &[0.0, 0.0]),
                dm(1, 1, &[0.0]),
                dm(1, 1, &[0.0]),
                0.1,
            ),
            Err(AnalysisError::Shape { name: "d11", .. })
        ));
    }

    #[test]
    fn simulation_matches_the_closed_loop_state_space() {
        // A 2-state plant with a 1-state controller, all D terms non-zero.
        let plant = GeneralisedPlant::new(
            dm(2, 2, &[0.9, 0.2, -0.1, 0.7]),
            dm(2, 1, &[1.0, 0.5]),
            dm(2, 1, &[0.0, 1.0]),
            dm(1, 2, &[1.0, -1.0]),
            dm(1, 2, &[0.5, 1.0]),
            dm(1, 1, &[0.1]),
            dm(1, 1, &[0.3]),
            dm(1, 1, &[-0.2]),
            0.01,
        )
        .unwrap();
        let k = OutputFeedbackController::new(
            dm(1, 1, &[0.4]),
            dm(1, 1, &[1.0]),
            dm(1, 1, &[-0.3]),
            dm(1, 1, &[-0.5]),
        )
        .unwrap();
        let cl = closed_loop(&plant, &k).unwrap();
        assert_eq!(cl.states(), 3);
        let w = DMatrix::from_fn(1, 40, |_, j| ((j as f64) * 0.37).sin());
        let trace = simulate(&plant, &k, &w).unwrap();
        let z = cl.simulate(&w, None).unwrap();
        for j in 0..40 {
            assert!((trace.e1[(0, j)] - z[(0, j)]).abs() < 1e-13, "{j}");
        }
        // By hand, step 0 -> 1: e2 = D21 w0 = 0 (w0 = 0); w1 = sin 0.37.
        let w1 = 0.37f64.sin();
        assert_eq!(trace.x[(0, 1)], 0.0);
        assert!((trace.e2[(0, 1)] - (-0.2 * w1)).abs() < 1e-15);
        assert!((trace.u[(0, 1)] - (-0.5 * -0.2 * w1)).abs() < 1e-15);
    }

    #[test]
    fn pi_ff_outputs_follow_c13_and_the_error_row() {
        use crate::EhaParams;
        use crate::model::design::{appendix_c_zoh, pi_ff_augmented};
        let model = appendix_c_zoh(&EhaParams::THESIS, 1e-3).unwrap();
        let (g, k) = (0.7, [2428.6, 20.2, 2.8e4]);
        let aug = pi_ff_augmented(&model, g);
        let e = dm(2, 5, &[0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        let f = dm(2, 1, &[0.0, 1e-3]);
        let z_sys = pi_ff_closed_loop(&aug, k, &e, &f, 1e-3).unwrap();
        let e_sys = pi_ff_error_closed_loop(&aug, k, 1e-3).unwrap();
        let w = DMatrix::from_fn(3, 50, |i, j| match i {
            0 => 0.01 * (0.1 * j as f64).sin(),
            1 => 0.1 * (0.3 * j as f64).cos(),
            _ => 1e-5 * (1.1 * j as f64).sin(),
        });
        let z = z_sys.simulate(&w, None).unwrap();
        let err = e_sys.simulate(&w, None).unwrap();
        // Direct simulation of (C.9)-(C.10).
        let (mut x, mut sum_e, mut r_prev) = (nalgebra::Vector3::zeros(), 0.0, 0.0);
        for j in 0..50 {
            let (r, v1, v2) = (w[(0, j)], w[(1, j)], w[(2, j)]);
            let e_k = r - (model.c * x)[0] - v2;
            let u = k[0] * e_k + k[1] * sum_e + k[2] * g * (r_prev - r);
            let tol = 1e-9 * (1.0 + u.abs());
            assert!((err[(0, j)] - e_k).abs() < 1e-12, "{j}");
            assert!((z[(0, j)] - sum_e).abs() < 1e-12, "{j}");
            assert!((z[(1, j)] - (x[0] + 1e-3 * u)).abs() < tol, "{j}");
            x = model.a * x + model.b * (u + v1);
            sum_e += e_k;
            r_prev = r;
        }
        assert!(matches!(
            pi_ff_closed_loop(&aug, k, &dm(1, 4, &[0.0; 4]), &dm(1, 1, &[0.0]), 1e-3),
            Err(AnalysisError::Shape { name: "e", .. })
        ));
        assert!(matches!(
            pi_ff_closed_loop(&aug, k, &e, &dm(1, 1, &[0.0]), 1e-3),
            Err(AnalysisError::Shape { name: "f", .. })
        ));
    }
}
