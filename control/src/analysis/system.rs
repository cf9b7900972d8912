//! A validated discrete-time state-space system of any (small) size.

use nalgebra::{Complex, DMatrix, DVector};

use super::AnalysisError;
use crate::model::design::{eigenvalues, spectral_radius};

/// `x_{k+1} = A x_k + B w_k`, `z_k = C x_k + D w_k`, sampled every `ts` seconds.
///
/// Built only through [`DiscreteSystem::new`], which checks the shapes (A n x n, B n x m,
/// C p x n, D p x m, n, m, p >= 1), that every entry is finite and that `ts > 0`; the analysis
/// functions therefore never see an inconsistent system.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteSystem {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    ts: f64,
}

/// Checks that `m` is `rows x cols` and finite.
pub(crate) fn check_matrix(
    name: &'static str,
    m: &DMatrix<f64>,
    rows: usize,
    cols: usize,
    reason: &'static str,
) -> Result<(), AnalysisError> {
    if m.shape() != (rows, cols) {
        return Err(AnalysisError::Shape {
            name,
            rows: m.nrows(),
            cols: m.ncols(),
            expected_rows: rows,
            expected_cols: cols,
            reason,
        });
    }
    check_finite(name, m)
}

/// Checks that every entry of `m` is finite.
pub(crate) fn check_finite(name: &'static str, m: &DMatrix<f64>) -> Result<(), AnalysisError> {
    for col in 0..m.ncols() {
        for row in 0..m.nrows() {
            let value = m[(row, col)];
            if !value.is_finite() {
                return Err(AnalysisError::NonFinite {
                    name,
                    row,
                    col,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Checks that `m` is square with at least one row, and finite; returns its size.
pub(crate) fn check_square(name: &'static str, m: &DMatrix<f64>) -> Result<usize, AnalysisError> {
    let n = m.nrows().max(1);
    check_matrix(name, m, n, n, "a non-empty square matrix")?;
    Ok(n)
}

pub(crate) fn check_ts(ts: f64) -> Result<(), AnalysisError> {
    if ts.is_finite() && ts > 0.0 {
        Ok(())
    } else {
        Err(AnalysisError::Argument {
            name: "ts",
            value: ts,
            expected: "a finite sampling period > 0 s",
        })
    }
}

impl DiscreteSystem {
    /// Validates and builds the system.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
        ts: f64,
    ) -> Result<Self, AnalysisError> {
        check_ts(ts)?;
        let n = check_square("a", &a)?;
        let m = b.ncols().max(1);
        let p = c.nrows().max(1);
        check_matrix("b", &b, n, m, "as many rows as A and at least one column")?;
        check_matrix("c", &c, p, n, "as many columns as A and at least one row")?;
        check_matrix("d", &d, p, m, "as many rows as C and as many columns as B")?;
        Ok(Self { a, b, c, d, ts })
    }

    /// Like [`DiscreteSystem::new`] with `D = 0`.
    pub fn strictly_proper(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        ts: f64,
    ) -> Result<Self, AnalysisError> {
        let d = DMatrix::zeros(c.nrows(), b.ncols());
        Self::new(a, b, c, d, ts)
    }

    /// State matrix A (n x n).
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    /// Input matrix B (n x m).
    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }
    /// Output matrix C (p x n).
    pub fn c(&self) -> &DMatrix<f64> {
        &self.c
    }
    /// Feedthrough matrix D (p x m).
    pub fn d(&self) -> &DMatrix<f64> {
        &self.d
    }
    /// Sampling period [s].
    pub fn ts(&self) -> f64 {
        self.ts
    }
    /// Number of states n.
    pub fn states(&self) -> usize {
        self.a.nrows()
    }
    /// Number of inputs m.
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }
    /// Number of outputs p.
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }
    /// Nyquist frequency pi / ts [rad/s].
    pub fn nyquist(&self) -> f64 {
        std::f64::consts::PI / self.ts
    }

    /// `(A, B, C, D, ts)`.
    pub fn into_parts(self) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, f64) {
        (self.a, self.b, self.c, self.d, self.ts)
    }

    /// Eigenvalues of A (computed on the balanced A).
    pub fn poles(&self) -> Result<Vec<Complex<f64>>, AnalysisError> {
        Ok(eigenvalues(&balance(&self.a))?)
    }

    /// Largest eigenvalue modulus of A (computed on the balanced A).
    pub fn spectral_radius(&self) -> Result<f64, AnalysisError> {
        Ok(spectral_radius(&balance(&self.a))?)
    }

    /// Schur stable: every eigenvalue of A strictly inside the unit circle.
    pub fn is_stable(&self) -> Result<bool, AnalysisError> {
        Ok(self.spectral_radius()? < 1.0)
    }

    /// `Ok(())` when Schur stable, else [`AnalysisError::Unstable`].
    pub fn require_stable(&self) -> Result<(), AnalysisError> {
        let spectral_radius = self.spectral_radius()?;
        if spectral_radius < 1.0 {
            Ok(())
        } else {
            Err(AnalysisError::Unstable { spectral_radius })
        }
    }

    /// Response to the input sequence `w` (one column per sample), from `x0` (or 0):
    /// returns the outputs `z_k`, one column per sample.
    pub fn simulate(
        &self,
        w: &DMatrix<f64>,
        x0: Option<&DVector<f64>>,
    ) -> Result<DMatrix<f64>, AnalysisError> {
        check_matrix("w", w, self.inputs(), w.ncols(), "one row per input")?;
        let mut x = match x0 {
            Some(x0) => {
                let as_matrix = DMatrix::from_column_slice(x0.len(), 1, x0.as_slice());
                check_matrix("x0", &as_matrix, self.states(), 1, "a column of n states")?;
                x0.clone()
            }
            None => DVector::zeros(self.states()),
        };
        let mut z = DMatrix::zeros(self.outputs(), w.ncols());
        for k in 0..w.ncols() {
            let wk = w.column(k);
            z.set_column(k, &(&self.c * &x + &self.d * wk));
            x = &self.a * &x + &self.b * wk;
        }
        Ok(z)
    }
}

/// Diagonal similarity balancing (Parlett-Reinsch, powers of 2): `D^-1 M D` with row and
/// column norms of comparable size. Preserves the eigenvalues and improves their accuracy
/// for badly scaled matrices (the EHA closed loop spans 1e-7 .. 3e4).
pub fn balance(m: &DMatrix<f64>) -> DMatrix<f64> {
    let mut a = m.clone();
    let n = a.nrows();
    for _ in 0..100 {
        let mut done = true;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in (0..n).filter(|&j| j != i) {
                c += a[(j, i)].abs();
                r += a[(i, j)].abs();
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            while c < r / 2.0 {
                f *= 2.0;
                c *= 4.0;
            }
            while c > r * 2.0 {
                f /= 2.0;
                c /= 4.0;
            }
            if (c + r) / f < 0.95 * s {
                done = false;
                a.row_mut(i).scale_mut(1.0 / f);
                a.column_mut(i).scale_mut(f);
            }
        }
        if done {
            break;
        }
    }
    a
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn ok_parts() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        (
            DMatrix::from_row_slice(2, 2, &[0.5, 0.1, 0.0, 0.2]),
            DMatrix::from_row_slice(2, 1, &[1.0, 0.0]),
            DMatrix::from_row_slice(1, 2, &[0.0, 1.0]),
            DMatrix::zeros(1, 1),
        )
    }

    #[test]
    fn new_accepts_consistent_shapes_and_reports_sizes() {
        let (a, b, c, d) = ok_parts();
        let s = DiscreteSystem::new(a, b, c, d, 0.01).unwrap();
        assert_eq!((s.states(), s.inputs(), s.outputs()), (2, 1, 1));
        assert!((s.nyquist() - 314.159_265_358_979_3).abs() < 1e-9);
        assert!(s.is_stable().unwrap());
        assert!((s.spectral_radius().unwrap() - 0.5).abs() < 1e-15);
    }

    #[test]
    fn new_names_the_bad_matrix() {
        let (a, b, c, d) = ok_parts();
        let e = DiscreteSystem::new(a.clone(), DMatrix::zeros(3, 1), c.clone(), d.clone(), 0.01);
        assert!(matches!(
            e,
            Err(AnalysisError::Shape {
                name: "b",
                rows: 3,
                expected_rows: 2,
                ..
            })
        ));
        let e = DiscreteSystem::new(a.clone(), b.clone(), c.clone(), DMatrix::zeros(2, 1), 0.01);
        assert!(matches!(e, Err(AnalysisError::Shape { name: "d", .. })));
        let e = DiscreteSystem::new(DMatrix::zeros(2, 3), b.clone(), c.clone(), d.clone(), 0.01);
        assert!(matches!(e, Err(AnalysisError::Shape { name: "a", .. })));
        let e = DiscreteSystem::new(DMatrix::zeros(0, 0), b.clone(), c.clone(), d.clone(), 0.01);
        assert!(matches!(e, Err(AnalysisError::Shape { name: "a", .. })));
        let mut bad = c.clone();
        bad[(0, 1)] = f64::INFINITY;
        let e = DiscreteSystem::new(a.clone(), b.clone(), bad, d.clone(), 0.01);
        assert!(matches!(
            e,
            Err(AnalysisError::NonFinite {
                name: "c",
                row: 0,
                col: 1,
                ..
            })
        ));
        for ts in [0.0, -1.0, f64::NAN] {
            let e = DiscreteSystem::new(a.clone(), b.clone(), c.clone(), d.clone(), ts);
            assert!(matches!(e, Err(AnalysisError::Argument { name: "ts", .. })));
        }
    }

    #[test]
    fn unstable_systems_are_reported_with_their_spectral_radius() {
        let (_, b, c, d) = ok_parts();
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.21, 0.0]);
        let s = DiscreteSystem::new(a, b, c, d, 0.01).unwrap();
        match s.require_stable() {
            Err(AnalysisError::Unstable { spectral_radius }) => {
                assert!((spectral_radius - 1.1).abs() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn simulate_gives_the_markov_parameters() {
        // A = [0.5 0.1; 0 0.2], B = e2, C = e1': h_0 = D, h_1 = CB = 0, h_2 = CAB = 0.1,
        // h_3 = C A^2 B = 0.5 * 0.1 + 0.1 * 0.2 = 0.07, h_4 = 0.5 * 0.07 + 0.1 * 0.04 = 0.039.
        let (a, _, _, _) = ok_parts();
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let c = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let d = DMatrix::from_element(1, 1, 0.3);
        let s = DiscreteSystem::new(a, b, c, d, 0.01).unwrap();
        let mut w = DMatrix::zeros(1, 5);
        w[(0, 0)] = 1.0;
        let z = s.simulate(&w, None).unwrap();
        for (k, h) in [0.3, 0.0, 0.1, 0.07, 0.039].into_iter().enumerate() {
            assert!((z[(0, k)] - h).abs() < 1e-15, "{k}: {}", z[(0, k)]);
        }
        assert!(matches!(
            s.simulate(&DMatrix::zeros(2, 3), None),
            Err(AnalysisError::Shape { name: "w", .. })
        ));
    }

    #[test]
    fn balancing_preserves_eigenvalues() {
        #[rustfmt::skip]
        let m = DMatrix::from_row_slice(3, 3, &[
            1.0,   1e6,  0.0,
            1e-6,  2.0,  1e4,
            0.0,   1e-4, 3.0,
        ]);
        let bal = balance(&m);
        assert!(bal.abs().max() < 1e3, "{bal}");
        let mut before: Vec<f64> = eigenvalues(&m).unwrap().iter().map(|z| z.re).collect();
        let mut after: Vec<f64> = eigenvalues(&bal).unwrap().iter().map(|z| z.re).collect();
        before.sort_by(f64::total_cmp);
        after.sort_by(f64::total_cmp);
        for (x, y) in before.iter().zip(&after) {
            assert_relative_eq!(x, y, max_relative = 1e-9);
        }
    }
}
