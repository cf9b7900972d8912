//! The controller from a solution of (B.5)-(B.8) (Appendix B, after Theorem 1):
//!
//! ```text
//! [Ak Bk]   [V^-1  -V^-1 Y B2] [Q - Y A X   F] [U^-1          0]
//! [Ck Dk] = [0      I        ] [L           R] [-C2 X U^-1    I]
//! ```
//!
//! with `V U = S - Y X` (printed `UV`), U and V from a singular value decomposition
//! `S - Y X = Us Sigma Vs'`: `V = Us Sigma^1/2`, `U = Sigma^1/2 Vs'` (balanced, so that
//! neither factor carries the whole conditioning). Multiplied out:
//! `Dk = R`, `Ck = (L - R C2 X) U^-1`, `Bk = V^-1 (F - Y B2 R)`,
//! `Ak = V^-1 (Q - Y A X - Y B2 L - F C2 X + Y B2 R C2 X) U^-1`.

use eha_control::analysis::GeneralisedPlant;
use nalgebra::DMatrix;

use super::error::SynthError;
use super::lmis::H2Variables;
use crate::lmi::Solution;

/// Largest accepted condition number of `S - Y X`.
pub const MAX_COUPLING_CONDITION: f64 = 1e12;

/// A full-order controller `(Ak, Bk, Ck, Dk)` and the condition number of `S - Y X`.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconstructed {
    /// `Ak` (n x n), in the scaled plant's coordinates.
    pub ak: DMatrix<f64>,
    /// `Bk` (n x ny), scaled coordinates.
    pub bk: DMatrix<f64>,
    /// `Ck` (nu x n), scaled coordinates.
    pub ck: DMatrix<f64>,
    /// `Dk = R` (nu x ny), scaled coordinates.
    pub dk: DMatrix<f64>,
    /// Condition number of `S - Y X = V U` (at most [`MAX_COUPLING_CONDITION`]).
    pub coupling_condition: f64,
}

/// The controller of `plant` from the solved variables.
#[allow(non_snake_case)]
pub fn controller(
    plant: &GeneralisedPlant,
    vars: &H2Variables,
    sol: &Solution,
) -> Result<Reconstructed, SynthError> {
    let (X, Y, S) = (
        sol.value_mat(vars.x)?,
        sol.value_mat(vars.y)?,
        sol.value_mat(vars.s)?,
    );
    let (Q, L, F, R) = (
        sol.value_mat(vars.q)?,
        sol.value_mat(vars.l)?,
        sol.value_mat(vars.f)?,
        sol.value_mat(vars.r)?,
    );
    let (A, B2, C2) = (plant.a(), plant.b2(), plant.c2());

    // V U = S - Y X by SVD.
    let coupling = &S - &Y * &X;
    let svd = coupling.svd(true, true);
    let sigma = &svd.singular_values;
    let sigma_max = sigma.max();
    let sigma_min = sigma.min();
    if !(sigma_min.is_finite() && sigma_max.is_finite())
        || sigma_min <= sigma_max / MAX_COUPLING_CONDITION
    {
        return Err(SynthError::SingularCoupling {
            sigma_min,
            sigma_max,
            max_condition: MAX_COUPLING_CONDITION,
        });
    }
    let (Some(us), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(SynthError::SingularCoupling {
            sigma_min,
            sigma_max,
            max_condition: MAX_COUPLING_CONDITION,
        });
    };
    let root = sigma.map(f64::sqrt);
    let inv_root = root.map(|s| 1.0 / s);
    // V^-1 = Sigma^-1/2 Us', U^-1 = Vs Sigma^-1/2.
    let v_inv = DMatrix::from_diagonal(&inv_root) * us.transpose();
    let u_inv = vt.transpose() * DMatrix::from_diagonal(&inv_root);

    let dk = R.clone();
    let ck = (&L - &R * C2 * &X) * &u_inv;
    let bk = &v_inv * (&F - &Y * B2 * &R);
    let middle = &Q - &Y * A * &X - &Y * B2 * &L - &F * C2 * &X + &Y * B2 * &R * C2 * &X;
    let ak = &v_inv * middle * &u_inv;
    Ok(Reconstructed {
        ak,
        bk,
        ck,
        dk,
        coupling_condition: sigma_max / sigma_min,
    })
}
