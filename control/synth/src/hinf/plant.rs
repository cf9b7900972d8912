//! The H-infinity PI+FF problem: design model, augmented plant (C.11), controlled output (C.13),
//! closed loop (C.14), start gains, and the independent verification with eha-control.

use eha_control::EhaParams;
use eha_control::analysis::{
    DiscreteSystem, hinf_norm_hamiltonian, hinf_norm_sweep, pi_ff_closed_loop,
    pi_ff_error_closed_loop, ultimate_gain_of_model,
};
use eha_control::model::design::{
    appendix_c_euler, appendix_c_zoh, eigenvalues, pi_ff_augmented, spectral_radius,
};
use eha_control::model::nonlinear_d::Discretisation;
use eha_control::model::{AugmentedSof, DiscreteModel};
use nalgebra::{Complex, DMatrix, Matrix5, RowVector3, SMatrix};

use super::error::HinfError;
use super::weights::{HinfWeights, PerformanceOutput, Z_ROWS};

/// Which linear model of the EHA the design uses (docs/plant.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum DesignModel {
    /// Exact zero-order hold of the Appendix C model (the default).
    #[default]
    ExactZoh,
    /// The printed forward-Euler model (C.8); open-loop spectral radius 1.0185 at 1 ms, and the
    /// thesis K destabilises it (1.0345).
    PrintedEuler,
    /// A model given by the caller ([`HinfProblem::from_model`]).
    Custom,
}

/// The closed loop (C.14) with the stacked controlled output, fixed-size (no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ClosedLoop {
    pub(crate) a: Matrix5<f64>,
    pub(crate) b: SMatrix<f64, 5, 3>,
    pub(crate) c: SMatrix<f64, Z_ROWS, 5>,
    pub(crate) d: SMatrix<f64, Z_ROWS, 3>,
}

/// The independent figures of a gain K, all from eha-control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verification {
    /// Spectral radius of `Abar + Bbar K Cbar` (C.14).
    pub spectral_radius: f64,
    /// H-inf norm from w = [r, v1, v2] to z by Hamiltonian bisection (certified lower bound
    /// within 1e-10 of the upper bound).
    pub gamma_hamiltonian: f64,
    /// The same by a dense frequency sweep with golden-section refinement.
    pub gamma_sweep: f64,
    /// Peak frequency of the sweep (rad/s).
    pub peak_frequency: f64,
}

/// A PI plus feedforward H-inf design problem: a discrete design model, the augmented plant
/// (C.11) and the weights of (C.13).
#[derive(Debug, Clone, PartialEq)]
pub struct HinfProblem {
    model: DiscreteModel,
    kind: DesignModel,
    weights: HinfWeights,
    aug: AugmentedSof,
    output: PerformanceOutput,
}

impl HinfProblem {
    /// The Appendix C model of `params` at `ts`, exact ZOH or printed Euler.
    pub fn appendix_c(
        params: &EhaParams,
        ts: f64,
        discretisation: Discretisation,
        weights: HinfWeights,
    ) -> Result<Self, HinfError> {
        let (model, kind) = match discretisation {
            Discretisation::ExactZoh => (appendix_c_zoh(params, ts)?, DesignModel::ExactZoh),
            Discretisation::PrintedEuler => {
                (appendix_c_euler(params, ts)?, DesignModel::PrintedEuler)
            }
        };
        Self::build(model, kind, weights)
    }

    /// The thesis plant at 1 ms, exact ZOH, default weights.
    pub fn thesis_zoh() -> Result<Self, HinfError> {
        Self::appendix_c(
            &EhaParams::THESIS,
            1e-3,
            Discretisation::ExactZoh,
            HinfWeights::default(),
        )
    }

    /// Any 3-state SISO design model (checked for finiteness and, on the augmented plant,
    /// stabilisability).
    pub fn from_model(model: DiscreteModel, weights: HinfWeights) -> Result<Self, HinfError> {
        Self::build(model, DesignModel::Custom, weights)
    }

    fn build(
        model: DiscreteModel,
        kind: DesignModel,
        weights: HinfWeights,
    ) -> Result<Self, HinfError> {
        weights.validate()?;
        check_finite("a", model.a.as_slice())?;
        check_finite("b", model.b.as_slice())?;
        check_finite("c", model.c.as_slice())?;
        if !(model.ts.is_finite() && model.ts > 0.0) {
            return Err(HinfError::InvalidSetting {
                field: "model.ts",
                value: model.ts.to_string(),
                accepted: "a finite sampling period > 0 s",
            });
        }
        let aug = pi_ff_augmented(&model, weights.g);
        let output = weights.output(&model.c);
        let problem = Self {
            model,
            kind,
            weights,
            aug,
            output,
        };
        problem.check_stabilisable()?;
        Ok(problem)
    }

    /// The discrete plant model the problem was built from.
    pub fn model(&self) -> &DiscreteModel {
        &self.model
    }
    /// Which design model that is.
    pub fn kind(&self) -> DesignModel {
        self.kind
    }
    /// The weights of (C.11)/(C.13).
    pub fn weights(&self) -> &HinfWeights {
        &self.weights
    }
    /// The augmented plant (C.11).
    pub fn augmented(&self) -> &AugmentedSof {
        &self.aug
    }
    pub(crate) fn output(&self) -> &PerformanceOutput {
        &self.output
    }
    /// Sampling period of the model [s].
    pub fn ts(&self) -> f64 {
        self.model.ts
    }

    /// (C.14) with the stacked output: `Acl = Abar + Bbar K Cbar`, `Bcl = Bbar K Dbar + B1bar`,
    /// `Ccl = E + F K Cbar`, `Dcl = D0 + F K Dbar`.
    pub(crate) fn closed_loop(&self, k: &[f64; 3]) -> ClosedLoop {
        let k_row = RowVector3::from(*k);
        let out = &self.output;
        ClosedLoop {
            a: self.aug.closed_loop(*k),
            b: self.aug.closed_loop_exogenous(*k),
            c: out.E + out.F * k_row * self.aug.cbar,
            d: out.D0 + out.F * k_row * self.aug.dbar,
        }
    }

    /// Spectral radius of (C.14) (eha-control eigenvalues); `Ok(inf)` never: non-finite gains
    /// are an error.
    pub fn spectral_radius(&self, k: [f64; 3]) -> Result<f64, HinfError> {
        check_gain(&k)?;
        Ok(spectral_radius(&self.aug.closed_loop(k))?)
    }

    /// The closed loop from w = [r, v1, v2] to z = [R sum e; r_error e_k; F u] (active rows
    /// only), assembled from eha-control's (C.14) builders alone: [`pi_ff_closed_loop`] gives
    /// the sum-e and u rows from `E = R [0 I 0]` and F, [`pi_ff_error_closed_loop`] the error
    /// row. Independent of the fixed-size closed loop the searches use.
    pub fn closed_loop_system(&self, k: [f64; 3]) -> Result<DiscreteSystem, HinfError> {
        check_gain(&k)?;
        let w = &self.weights;
        let ts = self.ts();
        let mut e = DMatrix::zeros(2, 5);
        e[(0, 3)] = w.r;
        let f = DMatrix::from_column_slice(2, 1, &[0.0, w.f]);
        let (a, b, c, d, _) = pi_ff_closed_loop(&self.aug, k, &e, &f, ts)?.into_parts();
        let (_, _, ce, de, _) = pi_ff_error_closed_loop(&self.aug, k, ts)?.into_parts();
        let rows: Vec<(DMatrix<f64>, DMatrix<f64>)> = [
            (w.r != 0.0).then(|| (c.rows(0, 1).into_owned(), d.rows(0, 1).into_owned())),
            (w.r_error != 0.0).then(|| (ce * w.r_error, de * w.r_error)),
            (w.f != 0.0).then(|| (c.rows(1, 1).into_owned(), d.rows(1, 1).into_owned())),
        ]
        .into_iter()
        .flatten()
        .collect();
        let cz = DMatrix::from_fn(rows.len(), 5, |i, j| rows[i].0[(0, j)]);
        let dz = DMatrix::from_fn(rows.len(), 3, |i, j| rows[i].1[(0, j)]);
        Ok(DiscreteSystem::new(a, b, cz, dz, ts)?)
    }

    /// Spectral radius and H-inf norm (both methods) of the closed loop with gain `k`, from
    /// eha-control. An unstable loop is [`AnalysisError::Unstable`](eha_control::analysis::AnalysisError::Unstable).
    pub fn verify(&self, k: [f64; 3]) -> Result<Verification, HinfError> {
        let sys = self.closed_loop_system(k)?;
        let spectral_radius = sys.spectral_radius()?;
        sys.require_stable()?;
        let ham = hinf_norm_hamiltonian(&sys)?;
        let sweep = hinf_norm_sweep(&sys)?;
        Ok(Verification {
            spectral_radius,
            gamma_hamiltonian: ham.gamma,
            gamma_sweep: sweep.gamma,
            peak_frequency: sweep.peak_frequency,
        })
    }

    /// The Ziegler-Nichols PI of the design model (eha-control's ultimate gain), Kff = 0:
    /// `K = [0.45 Ku, 0.45 Ku Ts / (Tu / 1.2), 0]`.
    pub fn ziegler_nichols_start(&self) -> Result<[f64; 3], HinfError> {
        let zn = ultimate_gain_of_model(&self.model)
            .map_err(|e| HinfError::NoStabilisingStart {
                reason: format!("Ziegler-Nichols ultimate gain of the design model: {e}"),
            })?
            .zn_pi();
        Ok([zn.kp, zn.ki_per_sample, 0.0])
    }

    /// The ideal velocity feedforward in (C.10)'s units: `Kff = -1 / (G c_v)`, where
    /// `c_v = lim_{z -> 1} (z - 1) Cd (zI - Ad)^-1 Bd` is the position increment per sample
    /// per volt at constant speed (`Ts Dp Kv / Ap`; Kff = -73 100 for G = 1 at 1 ms), evaluated
    /// at `z = e^{j 1e-6}`. Meant for plants with an integrator (a scale for the search);
    /// `None` when the value is zero or not finite.
    pub fn ideal_feedforward(&self) -> Option<f64> {
        let theta: f64 = 1e-6;
        let z = Complex::from_polar(1.0, theta);
        let m = self.model.a.map(|v| Complex::new(-v, 0.0)) + Matrix3c::identity() * z;
        let x = m.lu().solve(&self.model.b.map(|v| Complex::new(v, 0.0)))?;
        let g = (self.model.c.map(|v| Complex::new(v, 0.0)) * x)[0];
        let cv = ((z - Complex::new(1.0, 0.0)) * g).re;
        (cv.is_finite() && cv != 0.0).then(|| -1.0 / (self.weights.g * cv))
    }

    /// Scales of the three gains used to normalise the decision variables: the magnitude of
    /// the start gain, or of the ideal feedforward for Kff.
    pub(crate) fn gain_scales(&self, start: &[f64; 3]) -> [f64; 3] {
        let ff = self.ideal_feedforward().map_or(0.0, f64::abs);
        let kp = if start[0] != 0.0 { start[0].abs() } else { 1.0 };
        let ki = if start[1] != 0.0 {
            start[1].abs()
        } else {
            kp * 1e-2
        };
        let kff = if ff > 0.0 {
            ff
        } else if start[2] != 0.0 {
            start[2].abs()
        } else {
            kp / self.weights.g.abs()
        };
        [kp, ki, kff]
    }

    /// PBH test on (Abar, Bbar): every mode with |z| >= 1 must be reachable from u.
    fn check_stabilisable(&self) -> Result<(), HinfError> {
        let (a, b) = (&self.aug.abar, &self.aug.bbar);
        let scale = a.abs().max().max(b.abs().max()).max(1.0);
        for z in eigenvalues(a)? {
            if z.norm() < 1.0 - 1e-9 {
                continue;
            }
            let m = DMatrix::from_fn(5, 6, |i, j| {
                if j < 5 {
                    Complex::new(a[(i, j)], 0.0) - if i == j { z } else { Complex::new(0.0, 0.0) }
                } else {
                    Complex::new(b[i], 0.0)
                }
            });
            let sigma = m.singular_values().min();
            if sigma <= 1e-10 * scale {
                return Err(HinfError::NotStabilisable {
                    re: z.re,
                    im: z.im,
                    modulus: z.norm(),
                    sigma,
                });
            }
        }
        Ok(())
    }
}

type Matrix3c = nalgebra::Matrix3<Complex<f64>>;

fn check_finite(matrix: &'static str, values: &[f64]) -> Result<(), HinfError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(HinfError::NonFiniteModel {
            matrix,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// Gains must be finite.
pub(crate) fn check_gain(k: &[f64; 3]) -> Result<(), HinfError> {
    for (field, value) in ["k[0] (Kp)", "k[1] (Ki)", "k[2] (Kff)"].into_iter().zip(k) {
        if !value.is_finite() {
            return Err(HinfError::InvalidSetting {
                field,
                value: value.to_string(),
                accepted: "a finite gain",
            });
        }
    }
    Ok(())
}
