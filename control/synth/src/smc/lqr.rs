//! Baseline sliding surface in the style of Wang et al. 2008: the LQR of the regular-form
//! subsystem.
//!
//! On the surface the reduced system `z1(k+1) = A11 z1(k) + A12 z2(k)` (D.14) is driven by
//! `z2` as if it were an input; the surface `z2 = -C z1` is chosen as the discrete LQR gain
//! minimising `sum z1' Q z1 + r z2^2` (Utkin and Young 1978; discrete form as in Wang 2008),
//! so `C = K = (r + A12' P A12)^-1 A12' P A11` from the DARE (eha-control's `dlqr`), and the
//! sliding dynamics `A11 - A12 C` are Schur stable by construction.
//!
//! **Default weights** ([`LqrWeights::THESIS_MATCHED`]): `Q = diag(c1^2, c2^2 - 2 c1)`,
//! `r = 1` with `(c1, c2)` the thesis's `[1378.1 170.3]`. For the continuous double integrator
//! `z1'' = z2` (what `(A11, A12)` discretises) these are exactly the weights whose LQR gain is
//! `[c1 c2]` (the ARE gives `K = [sqrt(q1/r), sqrt(q2/r + 2 sqrt(q1/r))]`), so the baseline has
//! the thesis surface's bandwidth and differs from it only by being optimal for a cost rather
//! than feasible for (D.18). Wang 2008's own weights are not in the thesis.

use eha_control::EhaParams;
use eha_control::analysis::dlqr;
use nalgebra::{DMatrix, Matrix2, RowVector2};

use super::error::{SmcError, check_arg};
use super::regular_form::{DesignModel, PlantModel, RegularForm};
use super::surface::{Finish, SurfaceDesign, SurfaceMethod, SurfaceSettings};

/// Weights of `sum z1' Q z1 + r z2^2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqrWeights {
    /// Symmetric positive semidefinite, on `z1` (~ position (m), velocity [m/s]).
    pub q: Matrix2<f64>,
    /// `> 0`, on `z2` (~ acceleration [m/s^2]).
    pub r: f64,
}

impl LqrWeights {
    /// `Q = diag(1378.1^2, 170.3^2 - 2 * 1378.1)`, `r = 1` (module doc).
    pub const THESIS_MATCHED: LqrWeights = LqrWeights {
        q: Matrix2::new(1378.1 * 1378.1, 0.0, 0.0, 170.3 * 170.3 - 2.0 * 1378.1),
        r: 1.0,
    };

    fn validate(&self) -> Result<(), SmcError> {
        for &v in self.q.iter() {
            check_arg("q", v, |_| true, "finite entries")?;
        }
        let asym = (self.q[(0, 1)] - self.q[(1, 0)]).abs();
        check_arg(
            "q (max |Q - Q'|)",
            asym,
            |a| a <= 1e-12 * self.q.abs().max(),
            "a symmetric Q",
        )?;
        let min_eig = self.q.symmetric_eigenvalues().min();
        check_arg(
            "q (smallest eigenvalue)",
            min_eig,
            |e| e >= 0.0,
            "a positive semidefinite Q",
        )?;
        check_arg("r", self.r, |r| r > 0.0, "a finite number > 0")
    }
}

impl Default for LqrWeights {
    fn default() -> Self {
        Self::THESIS_MATCHED
    }
}

/// The LQR surface (module doc), verified like every other design.
pub fn lqr_surface(
    p: &EhaParams,
    ts: f64,
    model: DesignModel,
    weights: &LqrWeights,
    settings: &SurfaceSettings,
) -> Result<SurfaceDesign, SmcError> {
    weights.validate()?;
    let plant = PlantModel::new(p, ts, model)?;
    let rf = RegularForm::of(&plant)?;
    let a = DMatrix::from_column_slice(2, 2, rf.a11.as_slice());
    let b = DMatrix::from_column_slice(2, 1, rf.a12.as_slice());
    let q = DMatrix::from_column_slice(2, 2, weights.q.as_slice());
    let r = DMatrix::from_element(1, 1, weights.r);
    let (k, _) = dlqr(&a, &b, &q, &r)?;
    let c = RowVector2::new(k[(0, 0)], k[(0, 1)]);
    let design = Finish {
        p,
        plant: &plant,
        rf: &rf,
        settings,
    }
    .design(
        SurfaceMethod::Lqr {
            q: weights.q,
            r: weights.r,
        },
        c,
        None,
        None,
        None,
    )?;
    if design.spectral_radius >= 1.0 {
        return Err(SmcError::VerificationFailed {
            design: "LQR sliding surface",
            what: "spectral radius",
            value: design.spectral_radius,
            required: 1.0,
        });
    }
    Ok(design)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 1e-3;

    #[test]
    fn lqr_surface_is_stable_and_near_the_thesis_bandwidth() {
        for model in [DesignModel::Euler, DesignModel::Zoh] {
            let d = lqr_surface(
                &EhaParams::THESIS,
                TS,
                model,
                &LqrWeights::default(),
                &Default::default(),
            )
            .unwrap();
            let eig = d.regular_form.sliding_matrix(&d.c).complex_eigenvalues();
            assert!(eig.iter().all(|z| z.norm() < 1.0), "{eig}");
            // Continuous design with these weights: poles at -8.5 and -161.8 rad/s, i.e.
            // exp(-8.5 Ts) = 0.9915 and exp(-161.8 Ts) = 0.85; the discrete LQR lands there
            // (scipy: 0.99152, 0.85078 Euler; 0.99152, 0.84987 ZOH).
            let mut moduli: Vec<f64> = eig.iter().map(|z| z.norm()).collect();
            moduli.sort_by(|a, b| b.total_cmp(a));
            assert!((moduli[0] - 0.99152).abs() < 5e-5, "{moduli:?}");
            assert!((moduli[1] - 0.850).abs() < 2e-3, "{moduli:?}");
            // scipy.linalg.solve_discrete_are: K = [1265.72 157.71] (Euler), [1265.05 156.32] (ZOH).
            let expected = match model {
                DesignModel::Euler => [1265.72326, 157.70557],
                DesignModel::Zoh => [1265.05267, 156.31570],
            };
            assert!(
                (d.c[0] - expected[0]).abs() < 1e-3 && (d.c[1] - expected[1]).abs() < 1e-4,
                "{}",
                d.c
            );
            assert!(d.theorem1.is_some());
        }
    }

    #[test]
    fn heavier_position_weight_gives_a_faster_surface() {
        let slow = lqr_surface(
            &EhaParams::THESIS,
            TS,
            DesignModel::Zoh,
            &LqrWeights::default(),
            &Default::default(),
        )
        .unwrap();
        let mut w = LqrWeights::default();
        w.q[(0, 0)] *= 100.0;
        let fast = lqr_surface(
            &EhaParams::THESIS,
            TS,
            DesignModel::Zoh,
            &w,
            &Default::default(),
        )
        .unwrap();
        assert!(fast.spectral_radius < slow.spectral_radius);
        assert!(fast.c[0] > slow.c[0]);
    }

    #[test]
    fn bad_weights_are_typed_errors() {
        let p = EhaParams::THESIS;
        let s = SurfaceSettings::default();
        let w = LqrWeights {
            r: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            lqr_surface(&p, TS, DesignModel::Zoh, &w, &s),
            Err(SmcError::InvalidArgument { field: "r", .. })
        ));
        let mut w = LqrWeights::default();
        w.q[(1, 1)] = f64::NAN;
        assert!(matches!(
            lqr_surface(&p, TS, DesignModel::Zoh, &w, &s),
            Err(SmcError::InvalidArgument { field: "q", .. })
        ));
        let w = LqrWeights {
            q: Matrix2::new(1.0, 2.0, 2.0, 1.0),
            ..Default::default()
        };
        assert!(matches!(
            lqr_surface(&p, TS, DesignModel::Zoh, &w, &s),
            Err(SmcError::InvalidArgument {
                field: "q (smallest eigenvalue)",
                ..
            })
        ));
        // Q = 0 leaves the marginally stable rigid-body pair undetectable: no stabilising DARE
        // solution, reported by the analysis layer.
        let w = LqrWeights {
            q: Matrix2::zeros(),
            r: 1.0,
        };
        let e = lqr_surface(&p, TS, DesignModel::Euler, &w, &s).unwrap_err();
        assert!(matches!(e, SmcError::Analysis(_)), "{e}");
    }
}
