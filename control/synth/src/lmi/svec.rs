//! The scaled vectorisation of clarabel's `PSDTriangleConeT(n)`.
//!
//! clarabel stores a symmetric n x n matrix `S` as the vector of its upper triangle taken
//! column by column, `(S00, S01, S11, S02, S12, S22, ...)`, with every off-diagonal entry
//! multiplied by sqrt(2) so that `svec(A) . svec(B) = trace(A B)` (clarabel
//! `src/algebra/dense/matrix_math.rs`, `svec_to_mat` / `mat_to_svec`).

use std::f64::consts::SQRT_2;

use nalgebra::DMatrix;

/// Length of the vectorisation of an n x n symmetric matrix, n (n + 1) / 2.
pub const fn svec_len(n: usize) -> usize {
    n * (n + 1) / 2
}

/// Position of entry `(i, j)`, `i <= j`, in the vectorisation.
pub const fn svec_index(i: usize, j: usize) -> usize {
    j * (j + 1) / 2 + i
}

/// The weight of entry `(i, j)` in the vectorisation: 1 on the diagonal, sqrt(2) off it.
pub fn svec_weight(i: usize, j: usize) -> f64 {
    if i == j { 1.0 } else { SQRT_2 }
}

/// `svec(S)` from the upper triangle of a square matrix (the lower one is not read).
pub fn svec(s: &DMatrix<f64>) -> Vec<f64> {
    let n = s.nrows();
    let mut v = Vec::with_capacity(svec_len(n));
    for j in 0..n {
        for i in 0..=j {
            v.push(svec_weight(i, j) * s[(i, j)]);
        }
    }
    v
}

/// The symmetric matrix of a vectorisation; `None` if the length is not triangular.
pub fn smat(v: &[f64]) -> Option<DMatrix<f64>> {
    let n = (0..=v.len()).find(|&n| svec_len(n) >= v.len())?;
    if svec_len(n) != v.len() {
        return None;
    }
    let mut s = DMatrix::zeros(n, n);
    for j in 0..n {
        for i in 0..=j {
            let x = v[svec_index(i, j)] / svec_weight(i, j);
            s[(i, j)] = x;
            s[(j, i)] = x;
        }
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[rustfmt::skip]
    fn sample() -> DMatrix<f64> {
        DMatrix::from_row_slice(3, 3, &[
            1.0, 2.0, 4.0,
            2.0, 3.0, 5.0,
            4.0, 5.0, 6.0,
        ])
    }

    /// The order and scaling clarabel's own SDP example relies on (its constraint row
    /// `[1, 4, 3, 8, 10, 6]` is `trace(C X)` for this C).
    #[test]
    fn vectorisation_is_column_major_upper_triangle_scaled_by_sqrt2() {
        let v = svec(&sample());
        let r = SQRT_2;
        let expected = [1.0, 2.0 * r, 3.0, 4.0 * r, 5.0 * r, 6.0];
        for (a, b) in v.iter().zip(expected) {
            assert!((a - b).abs() < 1e-15, "{v:?}");
        }
        assert_eq!(svec_index(0, 2), 3);
        assert_eq!(svec_index(1, 2), 4);
        assert_eq!(svec_len(3), 6);
    }

    #[test]
    fn round_trip_and_inner_product() {
        let a = sample();
        #[rustfmt::skip]
        let b = DMatrix::from_row_slice(3, 3, &[
            -1.0, 0.5, 0.0,
            0.5, 2.0, -3.0,
            0.0, -3.0, 0.25,
        ]);
        assert!((smat(&svec(&a)).unwrap() - &a).abs().max() < 1e-15);
        let dot: f64 = svec(&a).iter().zip(svec(&b)).map(|(x, y)| x * y).sum();
        assert!((dot - (&a * &b).trace()).abs() < 1e-12);
        assert!(smat(&[1.0, 2.0]).is_none());
        assert_eq!(smat(&[]).unwrap().nrows(), 0);
    }
}
