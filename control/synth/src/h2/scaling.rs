//! Scaling of the generalised plant before the LMIs are solved, and back.
//!
//! The HPCS plant carries `Cg1 = [0 0 -422000 0.5]` next to `Bg2` entries of 1e-6; the EHA
//! model is in metres with a 1e-3 s period. The controller's input-output map does not depend
//! on the plant's state coordinates, and scaling u and e2 changes the controller's matrices in
//! a known way, so the LMIs are solved on
//!
//! `x = T x~`, `u = Su u~`, `e2 = Sy e2~`, `w = sw w~`, `e1 = sz e1~`:
//! `A~ = T^-1 A T`, `B1~ = T^-1 B1 sw`, `B2~ = T^-1 B2 Su`, `C1~ = C1 T / sz`, `C2~ = Sy^-1 C2 T`,
//! `D11~ = D11 sw / sz`, `D12~ = D12 Su / sz`, `D21~ = Sy^-1 D21 sw`,
//!
//! with T, Su, Sy diagonal and sw, sz scalars (a scalar on w and e1 scales the H2 norm by
//! `sz / sw` and leaves the optimal controller unchanged; per-channel factors would change the
//! norm being minimised). Every factor is a power of 2, so scaling and unscaling are exact.
//! A controller `(Ak~, Bk~, Ck~, Dk~)` from e2~ to u~ is `(Ak~, Bk~ Sy^-1, Su Ck~, Su Dk~ Sy^-1)`
//! from e2 to u.

use eha_control::analysis::{AnalysisError, GeneralisedPlant};
use nalgebra::{DMatrix, DVector};

/// Sweeps of the balancing iteration (it usually settles in 3 to 6).
const MAX_SWEEPS: usize = 40;

/// The factors of one scaling (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct PlantScaling {
    /// Diagonal of T: `x = T x~`.
    pub state: DVector<f64>,
    /// Diagonal of Su: `u = Su u~`.
    pub control: DVector<f64>,
    /// Diagonal of Sy: `e2 = Sy e2~`.
    pub measurement: DVector<f64>,
    /// `w = sw w~`.
    pub exogenous: f64,
    /// `e1 = sz e1~`.
    pub performance: f64,
}

/// The nearest power of 2 (exact scaling); 1 for a non-positive or non-finite factor.
fn pow2(f: f64) -> f64 {
    if f.is_finite() && f > 0.0 {
        2f64.powi(f.log2().round() as i32)
    } else {
        1.0
    }
}

fn norm_or_zero(v: impl Iterator<Item = f64>) -> f64 {
    v.map(|x| x * x).sum::<f64>().sqrt()
}

impl PlantScaling {
    /// No scaling.
    pub fn identity(plant: &GeneralisedPlant) -> Self {
        Self {
            state: DVector::from_element(plant.states(), 1.0),
            control: DVector::from_element(plant.controls(), 1.0),
            measurement: DVector::from_element(plant.measurements(), 1.0),
            exogenous: 1.0,
            performance: 1.0,
        }
    }

    /// Alternates two steps until no factor changes: (1) every column of `B2~` and row of
    /// `C2~` to unit norm, `B1~` and `C1~` to unit Frobenius norm; (2) Osborne balancing of
    /// the states on `[[A~, B~], [C~, 0]]` (the 2-norm of state i's row, off the diagonal and
    /// including its B entries, equals that of its column, including its C entries).
    pub fn balance(plant: &GeneralisedPlant) -> Self {
        let mut s = Self::identity(plant);
        for _ in 0..MAX_SWEEPS {
            let mut changed = false;
            let Ok(p) = s.apply(plant) else {
                return Self::identity(plant);
            };
            // (1) signals.
            for j in 0..p.controls() {
                let f = pow2(1.0 / p.b2().column(j).norm());
                changed |= f != 1.0;
                s.control[j] *= f;
            }
            for i in 0..p.measurements() {
                let f = pow2(p.c2().row(i).norm());
                changed |= f != 1.0;
                s.measurement[i] *= f;
            }
            let fw = pow2(1.0 / p.b1().norm());
            let fz = pow2(p.c1().norm());
            changed |= fw != 1.0 || fz != 1.0;
            s.exogenous *= fw;
            s.performance *= fz;
            // (2) states, one at a time on the current scaled data.
            let Ok(p) = s.apply(plant) else {
                return Self::identity(plant);
            };
            let (mut a, mut b, mut c) = (p.a().clone(), stack_b(&p), stack_c(&p));
            for i in 0..p.states() {
                let row = norm_or_zero(
                    (0..a.ncols())
                        .filter(|&j| j != i)
                        .map(|j| a[(i, j)])
                        .chain(b.row(i).iter().copied()),
                );
                let col = norm_or_zero(
                    (0..a.nrows())
                        .filter(|&j| j != i)
                        .map(|j| a[(j, i)])
                        .chain(c.column(i).iter().copied()),
                );
                if row == 0.0 || col == 0.0 {
                    continue;
                }
                let f = pow2((row / col).sqrt());
                if f != 1.0 {
                    changed = true;
                    s.state[i] *= f;
                    a.row_mut(i).scale_mut(1.0 / f);
                    a.column_mut(i).scale_mut(f);
                    b.row_mut(i).scale_mut(1.0 / f);
                    c.column_mut(i).scale_mut(f);
                }
            }
            if !changed {
                break;
            }
        }
        s
    }

    /// The scaled plant (see the module documentation).
    pub fn apply(&self, plant: &GeneralisedPlant) -> Result<GeneralisedPlant, AnalysisError> {
        let t = DMatrix::from_diagonal(&self.state);
        let t_inv = DMatrix::from_diagonal(&self.state.map(|d| 1.0 / d));
        let su = DMatrix::from_diagonal(&self.control);
        let sy_inv = DMatrix::from_diagonal(&self.measurement.map(|d| 1.0 / d));
        let (sw, sz) = (self.exogenous, self.performance);
        GeneralisedPlant::new(
            &t_inv * plant.a() * &t,
            &t_inv * plant.b1() * sw,
            &t_inv * plant.b2() * &su,
            plant.c1() * &t / sz,
            &sy_inv * plant.c2() * &t,
            plant.d11() * (sw / sz),
            plant.d12() * &su / sz,
            &sy_inv * plant.d21() * sw,
            plant.ts(),
        )
    }

    /// A controller designed on the scaled plant, as a controller of the original plant:
    /// `(Ak, Bk Sy^-1, Su Ck, Su Dk Sy^-1)`.
    pub fn unscale_controller(
        &self,
        ak: DMatrix<f64>,
        bk: DMatrix<f64>,
        ck: DMatrix<f64>,
        dk: DMatrix<f64>,
    ) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let su = DMatrix::from_diagonal(&self.control);
        let sy_inv = DMatrix::from_diagonal(&self.measurement.map(|d| 1.0 / d));
        (ak, bk * &sy_inv, &su * ck, &su * dk * &sy_inv)
    }

    /// The factor from the scaled plant's H2 norm to the original's: `sz / sw`.
    pub fn h2_factor(&self) -> f64 {
        self.performance / self.exogenous
    }
}

fn stack_b(p: &GeneralisedPlant) -> DMatrix<f64> {
    let mut b = DMatrix::zeros(p.states(), p.exogenous_inputs() + p.controls());
    b.columns_mut(0, p.exogenous_inputs()).copy_from(p.b1());
    b.columns_mut(p.exogenous_inputs(), p.controls())
        .copy_from(p.b2());
    b
}

fn stack_c(p: &GeneralisedPlant) -> DMatrix<f64> {
    let mut c = DMatrix::zeros(p.performance_outputs() + p.measurements(), p.states());
    c.rows_mut(0, p.performance_outputs()).copy_from(p.c1());
    c.rows_mut(p.performance_outputs(), p.measurements())
        .copy_from(p.c2());
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_control::analysis::{OutputFeedbackController, closed_loop, h2_norm};
    use eha_control::model::hpcs::generalised_zoh;

    /// Balancing brings the HPCS data (entries from 1e-6 to 4.2e5) within a few orders of
    /// magnitude, and every factor is a power of 2.
    #[test]
    fn balancing_the_hpcs_plant_compresses_its_dynamic_range() {
        let plant = generalised_zoh(0.003).unwrap();
        let s = PlantScaling::balance(&plant);
        let scaled = s.apply(&plant).unwrap();
        let range = |p: &GeneralisedPlant| {
            let all: Vec<f64> = [p.a(), p.b1(), p.b2(), p.c1(), p.c2()]
                .iter()
                .flat_map(|m| m.iter().map(|v| v.abs()).filter(|v| *v > 1e-14))
                .collect();
            let max = all.iter().copied().fold(0.0, f64::max);
            let min = all.iter().copied().fold(f64::INFINITY, f64::min);
            max / min
        };
        assert!(range(&plant) > 1e11, "{}", range(&plant));
        assert!(range(&scaled) < 1e5, "{}", range(&scaled));
        for f in s
            .state
            .iter()
            .chain(s.control.iter())
            .chain(s.measurement.iter())
        {
            assert_eq!(f.log2().fract(), 0.0, "{f}");
        }
    }

    /// Scaling a controller of the original plant into the scaled coordinates and back is
    /// exact, and its closed loop on the scaled plant has the same spectral radius and the H2
    /// norm divided by `sz / sw` (numpy, u = e2 at 0.03 s: H2 = 0.01762216715140531).
    #[test]
    fn controller_scaling_round_trips_and_preserves_the_closed_loop() {
        let plant = generalised_zoh(0.03).unwrap();
        let s = PlantScaling::balance(&plant);
        let scaled = s.apply(&plant).unwrap();
        let dm = |v: f64| DMatrix::from_element(1, 1, v);
        // u = e2 plus a weak, stable first-order term.
        let (ak, bk, ck, dk) = (dm(0.2), dm(1.0), dm(1e-3), dm(1.0));
        let (su, sy) = (s.control[0], s.measurement[0]);
        let tilde = (ak.clone(), &bk * sy, &ck / su, &dk * (sy / su));
        let back = s.unscale_controller(
            tilde.0.clone(),
            tilde.1.clone(),
            tilde.2.clone(),
            tilde.3.clone(),
        );
        assert_eq!(back, (ak.clone(), bk.clone(), ck.clone(), dk.clone()));
        let k = OutputFeedbackController::new(ak, bk, ck, dk).unwrap();
        let k_tilde = OutputFeedbackController::new(tilde.0, tilde.1, tilde.2, tilde.3).unwrap();
        let (cl, cl_s) = (
            closed_loop(&plant, &k).unwrap(),
            closed_loop(&scaled, &k_tilde).unwrap(),
        );
        let (r, r_s) = (
            cl.spectral_radius().unwrap(),
            cl_s.spectral_radius().unwrap(),
        );
        assert!(r < 1.0 && (r - r_s).abs() < 1e-9, "{r} vs {r_s}");
        let (h, h_s) = (h2_norm(&cl).unwrap(), h2_norm(&cl_s).unwrap());
        assert!((h - h_s * s.h2_factor()).abs() <= 1e-9 * h, "{h} vs {h_s}");
        // The static part alone is the numpy loop.
        let p = OutputFeedbackController::static_gain(dm(1.0)).unwrap();
        let h_p = h2_norm(&closed_loop(&plant, &p).unwrap()).unwrap();
        assert!((h_p - 0.01762216715140531).abs() < 1e-12);
    }
}
