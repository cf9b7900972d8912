//! The design model of the EHA and its regular form (D.13)-(D.14).
//!
//! `z = J x` with `J` nonsingular and `J B = [0; 0; B2]` (D.13). The thesis writes
//! `J' = [U2 U1]` and `Abar_11 = U2' A U2`, `Abar_12 = U2' A U1`, ... (D.14), which presupposes
//! `J^-1 = J'`: J is orthogonal. We take
//!
//! - `U1 = s B / |B|` with `s = sign(B(3))` (so `B2 = U1' B = s |B|`, positive for the EHA);
//! - `U2` = the first two columns of the *smallest rotation* `R` that takes `e3` to `U1`
//!   (Rodrigues: `R = I + K + K^2 / (1 + e3'U1)`, `K = [e3 x U1]_x`), and `J = R'`.
//!
//! For the printed Euler model `B = [0 0 1.07]'`, so `R = I` and `J = I`: `z1 = (x1, x2)`
//! (position, velocity), `z2 = x3`. This is the thesis's J: with it the thesis's
//! `C = [1378.1 170.3]` gives the sliding eigenvalues 0.99148 and 0.83822 it quotes, and
//! `B2 = 1.07`. (The thesis prints `B2 = 1` in (D.41); a J scaled to give it, `z2 = x3/1.07`,
//! would move those eigenvalues to 0.99151 and 0.82627, so the printed ones come from J = I
//! and the printed `B2` is not the one used.) For the
//! exact ZOH model `B` has small position and velocity components (1.8e-7, 5.4e-4, 1.09), and
//! the rotation keeps `U2` within 5e-4 of `[e1 e2]`, so `z1` is still (almost) position and
//! velocity and gains are comparable between the two models. (A Householder reflection would
//! also be orthogonal but flips the sign of the velocity coordinate.)
//!
//! The uncertainty `Delta A = G D H1` of (D.11)-(D.12) is the one derived for the Euler model
//! (`appendix_d_uncertainty`); for the ZOH model it is used as it is (it is the first-order
//! term in Ts of the exact change of `exp(Ac Ts)`). It is matched for the Euler model
//! (`U2' G = 0` exactly: docs/plant.md §4.3) and nearly matched for the ZOH model
//! (`|U2' G| = 5e-5`).

use crate::EhaParams;
use crate::model::design::{
    DiscreteModel, appendix_d_euler, appendix_d_uncertainty, appendix_d_zoh,
};
use nalgebra::{Matrix2, Matrix3, RowVector2, RowVector3, Vector2, Vector3};

use super::error::SlidingError;

/// Which discretisation of the Appendix D model a surface is designed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DesignModel {
    /// Exact zero-order hold of the continuous linear part (the default: docs/plant.md §4.4).
    #[default]
    Zoh,
    /// The printed forward-Euler model (D.8)/(D.10), for reproducing the thesis.
    Euler,
}

impl DesignModel {
    /// `"zoh"` or `"euler"`, as written to gains files.
    pub fn as_str(self) -> &'static str {
        match self {
            DesignModel::Zoh => "zoh",
            DesignModel::Euler => "euler",
        }
    }
}

/// The linear design model `x(k+1) = (A + G D H1) x(k) + B [u(k) + df]` of (D.10)-(D.12).
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantModel {
    /// Which discretisation A and B come from: exact ZOH (default) or the printed Euler (D.10).
    pub model: DesignModel,
    /// Sampling period Ts [s].
    pub ts: f64,
    /// Discrete state matrix A of (D.10) (Phi for the ZOH) acting on `[x, v, a]`.
    pub A: Matrix3<f64>,
    /// Input vector B of (D.10) [m, m/s, m/s^2 per V]; its third entry is 1.07 for the printed
    /// Euler model.
    pub B: Vector3<f64>,
    /// `G` of (D.12).
    pub G: Vector3<f64>,
    /// `H1` of (D.12) (with the signs the formula (D.11) gives).
    pub H1: RowVector3<f64>,
}

impl PlantModel {
    /// The Appendix D model of `p` at period `ts`.
    pub fn new(p: &EhaParams, ts: f64, model: DesignModel) -> Result<Self, SlidingError> {
        let discrete: DiscreteModel = match model {
            DesignModel::Zoh => appendix_d_zoh(p, ts)?,
            DesignModel::Euler => appendix_d_euler(p, ts)?,
        };
        let (g, h1) = appendix_d_uncertainty(p, ts)?;
        Ok(Self {
            model,
            ts,
            A: discrete.a,
            B: discrete.b,
            G: g,
            H1: h1,
        })
    }
}

/// The regular form (D.14) of a design model: `z = J x`, `Abar = J A J^-1` in blocks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegularForm {
    /// `J` of (D.13): orthogonal, `J' = [U2 U1]`.
    pub j: Matrix3<f64>,
    /// `J^-1 = J'`.
    pub j_inv: Matrix3<f64>,
    /// `Abar = J A J^-1` (D.27).
    pub a_bar: Matrix3<f64>,
    /// `Abar_11 = U2' A U2`.
    pub a11: Matrix2<f64>,
    /// `Abar_12 = U2' A U1`.
    pub a12: Vector2<f64>,
    /// `Abar_21 = U1' A U2`.
    pub a21: RowVector2<f64>,
    /// `Abar_22 = U1' A U1`.
    pub a22: f64,
    /// `B2` of (D.13): `J B = [0; 0; B2]`.
    pub b2: f64,
    /// `U2' G` (zero when the uncertainty is matched).
    pub u2_g: Vector2<f64>,
    /// `U1' G`.
    pub u1_g: f64,
    /// `H1 U2`.
    pub h1_u2: RowVector2<f64>,
    /// `H1 U1`.
    pub h1_u1: f64,
}

#[allow(non_snake_case)]
impl RegularForm {
    /// The regular form of `(A, B)` with the uncertainty `G D H1`, J as in the module doc.
    pub fn new(
        A: &Matrix3<f64>,
        B: &Vector3<f64>,
        G: &Vector3<f64>,
        H1: &RowVector3<f64>,
    ) -> Result<Self, SlidingError> {
        for (field, m) in [
            ("A", A.as_slice()),
            ("B", B.as_slice()),
            ("G", G.as_slice()),
            ("H1", H1.as_slice()),
        ] {
            if let Some(&value) = m.iter().find(|v| !v.is_finite()) {
                return Err(SlidingError::InvalidArgument {
                    field,
                    value,
                    accepted: "finite matrix entries",
                });
            }
        }
        let norm = B.norm();
        if norm == 0.0 {
            return Err(SlidingError::ZeroInput);
        }
        let s = if B[2] >= 0.0 { 1.0 } else { -1.0 };
        let u1 = B * (s / norm);
        let r = rotation_from_e3(&u1);
        let j = r.transpose();
        let j_inv = r;
        let a_bar = j * A * j_inv;
        let g_bar = j * G;
        let h1_bar = H1 * j_inv;
        Ok(Self {
            j,
            j_inv,
            a_bar,
            a11: a_bar.fixed_view::<2, 2>(0, 0).into_owned(),
            a12: a_bar.fixed_view::<2, 1>(0, 2).into_owned(),
            a21: a_bar.fixed_view::<1, 2>(2, 0).into_owned(),
            a22: a_bar[(2, 2)],
            b2: (j * B)[2],
            u2_g: g_bar.fixed_rows::<2>(0).into_owned(),
            u1_g: g_bar[2],
            h1_u2: h1_bar.fixed_columns::<2>(0).into_owned(),
            h1_u1: h1_bar[2],
        })
    }

    /// The regular form of a design model.
    pub fn of(plant: &PlantModel) -> Result<Self, SlidingError> {
        Self::new(&plant.A, &plant.B, &plant.G, &plant.H1)
    }

    /// `U2 = J'` columns 1..2 (3x2).
    pub fn u2(&self) -> nalgebra::Matrix3x2<f64> {
        self.j_inv.fixed_columns::<2>(0).into_owned()
    }

    /// `U1 = J'` column 3.
    pub fn u1(&self) -> Vector3<f64> {
        self.j_inv.column(2).into_owned()
    }

    /// Nominal sliding dynamics `Abar_11 - Abar_12 C` of (D.17).
    pub fn sliding_matrix(&self, c: &RowVector2<f64>) -> Matrix2<f64> {
        self.a11 - self.a12 * c
    }

    /// Sliding dynamics (D.17) for one value `d` of the uncertainty `D` (|d| <= 1):
    /// `(A11 + U2'G d H1 U2) - (A12 + U2'G d H1 U1) C`.
    pub fn sliding_matrix_uncertain(&self, c: &RowVector2<f64>, d: f64) -> Matrix2<f64> {
        self.sliding_matrix(c) + self.u2_g * (d * self.uncertainty_output(c))
    }

    /// `H1 U2 - H1 U1 C`, the output of the uncertainty channel in (D.18) (1x2).
    pub fn uncertainty_output(&self, c: &RowVector2<f64>) -> RowVector2<f64> {
        self.h1_u2 - c * self.h1_u1
    }

    /// True when `U2' G = 0`: the uncertainty does not reach the sliding dynamics (D.17).
    pub fn is_matched(&self) -> bool {
        self.u2_g.iter().all(|&v| v == 0.0)
    }

    /// `Cbar = [C 1]` of (D.16).
    pub fn c_bar(c: &RowVector2<f64>) -> RowVector3<f64> {
        RowVector3::new(c[0], c[1], 1.0)
    }

    /// The surface in the original coordinates: `S = Cbar z_e = (Cbar J) x_e`.
    pub fn surface_in_x(&self, c: &RowVector2<f64>) -> RowVector3<f64> {
        Self::c_bar(c) * self.j
    }
}

/// The smallest rotation `R` with `R e3 = t` (`|t| = 1`, `t(3) >= 0`): Rodrigues' formula
/// `R = I + K + K^2 / (1 + c)` with `K = [e3 x t]_x`, `c = e3't`; `R = I` when `t = e3`.
fn rotation_from_e3(t: &Vector3<f64>) -> Matrix3<f64> {
    let k = Vector3::z().cross(t);
    let c = t[2];
    let kx = k.cross_matrix();
    Matrix3::identity() + kx + kx * kx / (1.0 + c)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 1e-3;

    fn form(model: DesignModel) -> (PlantModel, RegularForm) {
        let plant = PlantModel::new(&EhaParams::THESIS, TS, model).unwrap();
        (plant, RegularForm::of(&plant).unwrap())
    }

    #[test]
    fn j_is_orthogonal_and_puts_b_in_the_last_coordinate() {
        for model in [DesignModel::Zoh, DesignModel::Euler] {
            let (plant, rf) = form(model);
            // J nonsingular, orthogonal, a proper rotation.
            assert!((rf.j * rf.j.transpose() - Matrix3::identity()).abs().max() < 1e-15);
            assert!((rf.j.determinant() - 1.0).abs() < 1e-14);
            // (D.13): J B = [0; 0; B2] with B2 = |B|.
            let jb = rf.j * plant.B;
            assert!(
                jb[0].abs() < 1e-18 && jb[1].abs() < 1e-18,
                "{model:?}: {jb}"
            );
            assert!((rf.b2 - plant.B.norm()).abs() < 1e-15 && rf.b2 > 0.0);
            // (D.14): J' = [U2 U1], Abar_ij = Ui' A Uj.
            let (u2, u1) = (rf.u2(), rf.u1());
            assert!((u2.transpose() * plant.A * u2 - rf.a11).abs().max() < 1e-14);
            assert!((u2.transpose() * plant.A * u1 - rf.a12).abs().max() < 1e-14);
            assert!((u1.transpose() * plant.A * u2 - rf.a21).abs().max() < 1e-14);
            assert!((u1.dot(&(plant.A * u1)) - rf.a22).abs() < 1e-14);
            assert!((rf.j * plant.A * rf.j_inv - rf.a_bar).abs().max() < 1e-14);
            // The uncertainty blocks of (D.14).
            assert!((u2.transpose() * plant.G - rf.u2_g).abs().max() < 1e-18);
            assert!((plant.H1 * u2 - rf.h1_u2).abs().max() < 1e-18);
        }
    }

    #[test]
    fn euler_model_gives_the_thesis_identity_transformation() {
        let (_, rf) = form(DesignModel::Euler);
        assert_eq!(rf.j, Matrix3::identity());
        assert!((rf.b2 - 1.07).abs() < 1e-12);
        // Abar_11 = [[1, Ts], [0, 1]], Abar_12 = [0; Ts]: z1 = (position, velocity).
        assert!((rf.a11 - Matrix2::new(1.0, TS, 0.0, 1.0)).abs().max() < 1e-15);
        assert!((rf.a12 - Vector2::new(0.0, TS)).abs().max() < 1e-15);
        // Matched uncertainty (docs/plant.md §4.3): U2' G = 0 exactly.
        assert!(rf.is_matched());
    }

    #[test]
    fn zoh_model_keeps_z1_close_to_position_and_velocity() {
        let (plant, rf) = form(DesignModel::Zoh);
        assert!(
            (rf.u2() - Matrix3::identity().fixed_columns::<2>(0))
                .abs()
                .max()
                < 1e-3
        );
        // B has small position/velocity components, so J is not the identity ...
        assert!(plant.B[1] > 1e-4);
        assert!((rf.j - Matrix3::identity()).abs().max() > 1e-4);
        // ... and the uncertainty is only nearly matched.
        assert!(!rf.is_matched());
        assert!(rf.u2_g.norm() < 1e-4 && rf.u1_g > 0.099);
    }

    #[test]
    fn rotation_handles_any_input_direction() {
        let h1 = RowVector3::new(0.0, 1.0, 2.0);
        for b in [
            Vector3::new(0.0, 0.0, -2.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.3, -0.4, -1e-3),
            Vector3::new(-1e-9, 1e-9, 1.0),
        ] {
            let rf = RegularForm::new(&Matrix3::identity(), &b, &b, &h1).unwrap();
            let jb = rf.j * b;
            assert!(jb.fixed_rows::<2>(0).norm() < 1e-15 * b.norm(), "{b}: {jb}");
            assert!((rf.b2.abs() - b.norm()).abs() < 1e-15);
            assert!((rf.j * rf.j.transpose() - Matrix3::identity()).abs().max() < 1e-14);
            assert!(rf.is_matched() || rf.u2_g.norm() < 1e-15);
        }
    }

    #[test]
    fn bad_models_are_typed_errors() {
        let h1 = RowVector3::zeros();
        assert_eq!(
            RegularForm::new(
                &Matrix3::identity(),
                &Vector3::zeros(),
                &Vector3::zeros(),
                &h1
            ),
            Err(SlidingError::ZeroInput)
        );
        let mut a = Matrix3::identity();
        a[(1, 2)] = f64::INFINITY;
        assert!(matches!(
            RegularForm::new(&a, &Vector3::z(), &Vector3::z(), &h1),
            Err(SlidingError::InvalidArgument { field: "A", .. })
        ));
        assert!(matches!(
            PlantModel::new(&EhaParams::THESIS, f64::NAN, DesignModel::Zoh),
            Err(SlidingError::Design(_))
        ));
        let mut p = EhaParams::THESIS;
        p.bulk_modulus = f64::NAN;
        assert!(matches!(
            PlantModel::new(&p, TS, DesignModel::Euler),
            Err(SlidingError::Design(_) | SlidingError::Param(_))
        ));
    }
}
