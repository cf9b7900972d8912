//! The valve-controlled hydraulic positioning system of Appendix B (docs/plant.md §5).
//!
//! - Plant (B.1): `G(s) = 422000 / (s^3 + 141 s^2 + 12100 s)`, volts to volts, realised as
//!   `Ap = [[-141, -12100, 0], [1, 0, 0], [0, 1, 0]]`, `Bp = e1`, `Cp = [0 0 422000]`.
//! - Reference model: `xr' = -xr + w`, `yr = 0.5 xr`.
//! - Generalised plant: `xg = [xp; xr]`, `Ag = diag(Ap, -1)`, `Bg1 = e4`, `Bg2 = e1`,
//!   `Cg1 = Cg2 = [-Cp, Cr] = [0 0 -422000 0.5]` (both outputs are the tracking error
//!   `yr - y`), all D = 0; discretised exactly by ZOH ("step-invariant transformation").
//! - Ts: Appendix B says 0.03 s, Chapter 3 says 0.003 s; both are provided.
//!
//! The printed `Agd` is the ZOH at 0.03 s of a plant with `+12100` in place of `-12100` (an
//! unstable pole at +60.2 rad/s), and the printed `Bgd` is the ZOH of that same flipped plant
//! at **0.003 s**; neither matches the plant (B.1). See the tests.

use nalgebra::{DMatrix, Matrix3, Matrix4, RowVector3, RowVector4, SMatrix, Vector3, Vector4};

use super::design::zoh_dyn;
use crate::analysis::{
    AnalysisError, ClosedLoopTrace, GeneralisedPlant, OutputFeedbackController, simulate,
};

/// Gain of (B.1) [V/V s^3].
pub const PLANT_GAIN: f64 = 422_000.0;
/// `2 zeta wn` of (B.1) [1/s].
pub const PLANT_DAMPING: f64 = 141.0;
/// `wn^2` of (B.1) [1/s^2].
pub const PLANT_STIFFNESS: f64 = 12_100.0;
/// Output weight of the reference model, `yr = 0.5 xr`.
pub const REFERENCE_OUTPUT_GAIN: f64 = 0.5;
/// Sampling period of Appendix B [s].
pub const TS_APPENDIX_B: f64 = 0.03;
/// Sampling period of Chapter 3 [s].
pub const TS_CHAPTER_3: f64 = 0.003;

/// The HPCS design problem's numbers: `G(s) = gain / (s^3 + damping s^2 + stiffness s)` and
/// the reference model `xr' = -reference_pole xr + w`, `yr = reference_output_gain xr`
/// (printed: `xr' = -xr + w`, `yr = 0.5 xr`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HpcsParams {
    /// Plant gain of (B.1), the numerator of G(s) [V/V s^3] (422000 printed).
    pub gain: f64,
    /// `2 zeta wn` of (B.1), the coefficient of s^2 in the denominator [1/s] (141 printed).
    pub damping: f64,
    /// `wn^2` of (B.1), the coefficient of s in the denominator [1/s^2] (12100 printed).
    pub stiffness: f64,
    /// Reference-model pole [rad/s] (its input gain is 1, as printed: `xr' = -xr + w`).
    pub reference_pole: f64,
    /// Output gain Cr of the reference model, `yr = reference_output_gain xr`, dimensionless
    /// (0.5 printed).
    pub reference_output_gain: f64,
}

impl HpcsParams {
    /// Appendix B as printed (docs/plant.md §5.1).
    pub const THESIS: HpcsParams = HpcsParams {
        gain: PLANT_GAIN,
        damping: PLANT_DAMPING,
        stiffness: PLANT_STIFFNESS,
        reference_pole: 1.0,
        reference_output_gain: REFERENCE_OUTPUT_GAIN,
    };

    /// Every number finite; gain and reference pole > 0 (the rest may take any sign, as the
    /// misprinted plant with `-12100` shows).
    pub fn validate(&self) -> Result<(), AnalysisError> {
        for (name, value, positive) in [
            ("gain", self.gain, true),
            ("damping", self.damping, false),
            ("stiffness", self.stiffness, false),
            ("reference_pole", self.reference_pole, true),
            ("reference_output_gain", self.reference_output_gain, true),
        ] {
            if !value.is_finite() || (positive && value <= 0.0) {
                return Err(AnalysisError::Argument {
                    name,
                    value,
                    expected: if positive {
                        "a finite number > 0"
                    } else {
                        "a finite number"
                    },
                });
            }
        }
        Ok(())
    }
}

/// The continuous plant `(Ap, Bp, Cp)` of (B.1).
pub fn plant() -> (Matrix3<f64>, Vector3<f64>, RowVector3<f64>) {
    plant_of(&HpcsParams::THESIS)
}

/// The plant of `p` in the realisation of docs/plant.md §5.1.
#[rustfmt::skip]
fn plant_of(p: &HpcsParams) -> (Matrix3<f64>, Vector3<f64>, RowVector3<f64>) {
    (
        Matrix3::new(
            -p.damping, -p.stiffness, 0.0,
            1.0,        0.0,          0.0,
            0.0,        1.0,          0.0,
        ),
        Vector3::new(1.0, 0.0, 0.0),
        RowVector3::new(0.0, 0.0, p.gain),
    )
}

/// Continuous generalised plant of Appendix B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HpcsContinuous {
    /// `Ag = diag(Ap, -reference_pole)`: state matrix of `xg = [xp; xr]`.
    pub ag: Matrix4<f64>,
    /// `Bg1 = e4`: the reference input w drives the reference model only.
    pub bg1: Vector4<f64>,
    /// `Bg2 = e1`: the valve command u [V] drives the plant's first state.
    pub bg2: Vector4<f64>,
    /// `Cg1 = Cg2 = [0 0 -422000 0.5]`.
    pub cg: RowVector4<f64>,
}

/// The generalised plant of Appendix B: `xg = [xp; xr]`.
pub fn generalised_continuous() -> HpcsContinuous {
    generalised_continuous_of(&HpcsParams::THESIS)
}

/// The generalised plant with `s^2 + 141 s + stiffness` in the denominator (the printed
/// Agd/Bgd use `stiffness = -12100`).
#[cfg(test)]
fn generalised_continuous_with_stiffness(stiffness: f64) -> HpcsContinuous {
    generalised_continuous_of(&HpcsParams {
        stiffness,
        ..HpcsParams::THESIS
    })
}

/// The generalised plant of `p` (unvalidated: see [`HpcsParams::validate`]).
pub fn generalised_continuous_of(p: &HpcsParams) -> HpcsContinuous {
    let (ap, bp, cp) = plant_of(p);
    let mut ag = Matrix4::zeros();
    ag.fixed_view_mut::<3, 3>(0, 0).copy_from(&ap);
    ag[(3, 3)] = -p.reference_pole; // Ar
    let mut bg2 = Vector4::zeros();
    bg2.fixed_rows_mut::<3>(0).copy_from(&bp);
    let mut cg = RowVector4::zeros();
    cg.fixed_columns_mut::<3>(0).copy_from(&(-cp));
    cg[3] = p.reference_output_gain;
    HpcsContinuous {
        ag,
        bg1: Vector4::new(0.0, 0.0, 0.0, 1.0), // Br
        bg2,
        cg,
    }
}

impl HpcsContinuous {
    /// Exact ZOH ("step-invariant") discretisation:
    /// `Agd = e^{Ag Ts}`, `[Bg1d Bg2d] = int_0^Ts e^{Ag tau} dtau [Bg1 Bg2]`; C and D unchanged.
    pub fn zoh(&self, ts: f64) -> Result<GeneralisedPlant, AnalysisError> {
        let a = DMatrix::from_column_slice(4, 4, self.ag.as_slice());
        let mut b = DMatrix::zeros(4, 2);
        b.set_column(0, &self.bg1);
        b.set_column(1, &self.bg2);
        let (ad, bd) = zoh_dyn(&a, &b, ts)?;
        let c = DMatrix::from_column_slice(1, 4, self.cg.as_slice());
        GeneralisedPlant::new(
            ad,
            bd.columns(0, 1).into_owned(),
            bd.columns(1, 1).into_owned(),
            c.clone(),
            c,
            DMatrix::zeros(1, 1),
            DMatrix::zeros(1, 1),
            DMatrix::zeros(1, 1),
            ts,
        )
    }
}

/// The discrete generalised plant (B.2) of the HPCS at `ts`.
pub fn generalised_zoh(ts: f64) -> Result<GeneralisedPlant, AnalysisError> {
    generalised_continuous().zoh(ts)
}

/// `Agd` as printed in Appendix B (p. 100).
#[rustfmt::skip]
pub const PRINTED_AGD: Matrix4<f64> = Matrix4::new(
    1.4008, 281.31, 0.0, 0.0,
    0.0232, 4.6790, 0.0, 0.0,
    0.0003, 0.0661, 1.0, 0.0,
    0.0,    0.0,    0.0, 0.9701,
);

/// `[Bg1d Bg2d]` as printed in Appendix B (p. 100), with the factor 1e-3 applied.
#[rustfmt::skip]
pub const PRINTED_BGD: SMatrix<f64, 4, 2> = SMatrix::<f64, 4, 2>::new(
    0.0,       2.4907e-3,
    0.0,       0.0039e-3,
    0.0,       0.0,
    2.9955e-3, 0.0,
);

/// The test input (B.9): `w = 1` for `1 <= t <= 4` s, else 0.
pub fn test_input(t: f64) -> f64 {
    if (1.0..=4.0).contains(&t) { 1.0 } else { 0.0 }
}

/// Samples of (B.9) at `t_k = k ts`, `k = 0..=round(duration / ts)`, as a 1 x N row.
/// (Times are computed as `k ts` and compared with a 1e-9 s guard, so that 1 s and 4 s fall
/// inside the pulse despite rounding.)
pub fn test_input_series(ts: f64, duration: f64) -> Result<DMatrix<f64>, AnalysisError> {
    if !(ts.is_finite() && ts > 0.0) {
        return Err(AnalysisError::Argument {
            name: "ts",
            value: ts,
            expected: "a finite sampling period > 0 s",
        });
    }
    if !(duration.is_finite() && duration >= 0.0 && duration / ts < 1e8) {
        return Err(AnalysisError::Argument {
            name: "duration",
            value: duration,
            expected: "a finite duration >= 0 s of at most 1e8 samples",
        });
    }
    let n = (duration / ts).round() as usize + 1;
    Ok(DMatrix::from_fn(1, n, |_, k| {
        let t = k as f64 * ts;
        if (1.0 - 1e-9..=4.0 + 1e-9).contains(&t) {
            1.0
        } else {
            0.0
        }
    }))
}

/// A simulated tracking run of the HPCS.
#[derive(Debug, Clone, PartialEq)]
pub struct HpcsTrace {
    /// Sample times [s].
    pub t: Vec<f64>,
    /// Exogenous input w (B.9).
    pub w: Vec<f64>,
    /// Plant output `y = Cp xp` [V].
    pub y: Vec<f64>,
    /// Reference output `yr = 0.5 xr` [V].
    pub yr: Vec<f64>,
    /// Control u [V].
    pub u: Vec<f64>,
    /// The full closed-loop trace (states, controller states, outputs).
    pub raw: ClosedLoopTrace,
}

impl HpcsTrace {
    /// `max_k |y_k - yr_k|` [V].
    pub fn max_tracking_error(&self) -> f64 {
        self.y
            .iter()
            .zip(&self.yr)
            .map(|(y, r)| (y - r).abs())
            .fold(0.0, f64::max)
    }

    /// `max |y - yr| / max |yr|`: the thesis's "tracks within 4 %" reads as this <= 0.04.
    /// NaN when yr is identically 0.
    pub fn relative_tracking_error(&self) -> f64 {
        let peak = self.yr.iter().map(|r| r.abs()).fold(0.0, f64::max);
        if peak == 0.0 {
            f64::NAN
        } else {
            self.max_tracking_error() / peak
        }
    }
}

/// Runs the HPCS plant (discretised at `plant.ts()`) in closed loop with `controller` on the
/// test input (B.9) for `duration` seconds, from rest.
pub fn simulate_test_input(
    plant: &GeneralisedPlant,
    controller: &OutputFeedbackController,
    duration: f64,
) -> Result<HpcsTrace, AnalysisError> {
    if plant.states() != 4 || plant.exogenous_inputs() != 1 {
        return Err(AnalysisError::Shape {
            name: "plant.a",
            rows: plant.states(),
            cols: plant.exogenous_inputs(),
            expected_rows: 4,
            expected_cols: 1,
            reason: "the HPCS generalised plant: 4 states x 1 exogenous input",
        });
    }
    let ts = plant.ts();
    let w = test_input_series(ts, duration)?;
    let raw = simulate(plant, controller, &w)?;
    let n = w.ncols();
    Ok(HpcsTrace {
        t: (0..n).map(|k| k as f64 * ts).collect(),
        w: w.iter().copied().collect(),
        // yr is the reference state through Cg2's last entry, y = yr - e2 (both from the plant
        // given, so any HpcsParams works).
        yr: (0..n).map(|k| plant.c2()[(0, 3)] * raw.x[(3, k)]).collect(),
        y: (0..n)
            .map(|k| plant.c2()[(0, 3)] * raw.x[(3, k)] - raw.e2[(0, k)])
            .collect(),
        u: raw.u.row(0).iter().copied().collect(),
        raw,
    })
}

#[cfg(test)]
#[allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy
mod tests {
    use super::*;
    use crate::analysis::frequency::evaluate;
    use crate::analysis::{closed_loop, h2_norm};
    use approx::assert_relative_eq;
    use nalgebra::Complex;

    fn p_controller(k: f64) -> OutputFeedbackController {
        OutputFeedbackController::static_gain(DMatrix::from_element(1, 1, k)).unwrap()
    }

    #[test]
    fn realisation_has_the_transfer_function_b1() {
        let (ap, bp, cp) = plant();
        let to = |m: &[f64], r, c| DMatrix::from_column_slice(r, c, m);
        for s in [
            Complex::new(0.0, 10.0),
            Complex::new(2.0, 50.0),
            Complex::new(-30.0, 200.0),
        ] {
            let g = evaluate(
                &to(ap.as_slice(), 3, 3),
                &to(bp.as_slice(), 3, 1),
                &to(cp.as_slice(), 1, 3),
                &DMatrix::zeros(1, 1),
                s,
            )
            .unwrap()[(0, 0)];
            let exact = Complex::new(422_000.0, 0.0) / (s * s * s + s * s * 141.0 + s * 12_100.0);
            assert!((g - exact).norm() <= 1e-12 * exact.norm(), "{s}");
        }
        let c = generalised_continuous();
        assert_eq!(c.cg, RowVector4::new(0.0, 0.0, -422_000.0, 0.5));
        assert_eq!(c.ag[(3, 3)], -1.0);
        assert_eq!(c.bg1, Vector4::new(0.0, 0.0, 0.0, 1.0));
        assert_eq!(c.bg2, Vector4::new(1.0, 0.0, 0.0, 0.0));
    }

    #[test]
    fn zoh_matches_scipy_at_both_sampling_periods() {
        // scipy.linalg.expm of [[Ag, Bg], [0, 0]] Ts.
        #[rustfmt::skip]
        let cases = [
            (TS_APPENDIX_B,
             [-1.5655556719025385e-01, -9.8811917998713241e+00, 8.1662742147696813e-04,
              -4.1411100762001267e-02, 8.6067033120826476e-05, 1.2952079091513514e-02],
             [8.1662742147696867e-04, 8.6067033120826571e-05, 1.4089190833459901e-06],
             2.9554466451491825e-02),
            (TS_CHAPTER_3,
             [6.1418339437165281e-01, -2.9066902263893461e+01, 2.4022233275944999e-03,
              9.5289688356247737e-01, 3.8928195402911188e-06, 2.9511108827755483e-03],
             [2.4022233275945008e-03, 3.8928195402911180e-06, 4.0404229111116843e-09],
             2.9955044966270242e-03),
        ];
        for (ts, a, b2, b1) in cases {
            let g = generalised_zoh(ts).unwrap();
            let got = [
                g.a()[(0, 0)],
                g.a()[(0, 1)],
                g.a()[(1, 0)],
                g.a()[(1, 1)],
                g.a()[(2, 0)],
                g.a()[(2, 1)],
            ];
            for (x, y) in got.iter().zip(a) {
                assert_relative_eq!(*x, y, max_relative = 1e-10);
            }
            for (i, want) in b2.into_iter().enumerate() {
                assert_relative_eq!(g.b2()[(i, 0)], want, max_relative = 1e-10);
            }
            assert_relative_eq!(g.b1()[(3, 0)], b1, max_relative = 1e-12);
            assert_relative_eq!(g.a()[(3, 3)], (-ts).exp(), max_relative = 1e-14);
            assert_eq!(g.a()[(2, 2)], 1.0);
            assert_eq!(g.c1(), g.c2());
        }
    }

    /// The printed matrices are the ZOH of the plant with +12100 (truncated, not rounded, to
    /// the printed digits): Agd at Ts = 0.03 s and Bgd at Ts = 0.003 s.
    #[test]
    fn printed_agd_and_bgd_come_from_the_flipped_plant_at_two_different_periods() {
        let flipped = |ts| {
            generalised_continuous_with_stiffness(-PLANT_STIFFNESS)
                .zoh(ts)
                .unwrap()
        };
        let (f30, f3) = (flipped(0.03), flipped(0.003));
        // Agd: every entry except (4,4) is the flipped ZOH at 0.03 s truncated to the printed
        // digits (281.31 has two decimals, the rest four).
        for i in 0..3 {
            for j in 0..3 {
                let (printed, exact) = (PRINTED_AGD[(i, j)], f30.a()[(i, j)]);
                let unit = if printed.abs() > 100.0 { 1e-2 } else { 1e-4 };
                assert!(
                    (0.0..unit).contains(&(exact - printed)),
                    "({i},{j}) {printed} vs {exact}"
                );
            }
        }
        // (4,4) is e^{-0.03} = 0.970446 (it would print as 0.9704); the thesis has 0.9701.
        assert_relative_eq!(f30.a()[(3, 3)], 0.970_445_533_548_508, max_relative = 1e-12);
        assert!((PRINTED_AGD[(3, 3)] - f30.a()[(3, 3)]).abs() > 3e-4);
        // Bgd: the flipped ZOH at 0.003 s truncated to 4 decimals of 1e-3.
        let bgd = |g: &GeneralisedPlant, i: usize| [g.b1()[(i, 0)], g.b2()[(i, 0)]];
        for i in 0..4 {
            for (j, exact) in bgd(&f3, i).into_iter().enumerate() {
                let printed = PRINTED_BGD[(i, j)];
                assert!(
                    (0.0..1e-7).contains(&(exact - printed)),
                    "({i},{j}) {printed} vs {exact}"
                );
            }
        }
        // Neither matches the plant (B.1) at either period, nor the flipped plant at the other.
        let (t30, t3) = (
            generalised_zoh(0.03).unwrap(),
            generalised_zoh(0.003).unwrap(),
        );
        for g in [&t30, &t3, &f3] {
            assert!((g.a()[(0, 0)] - PRINTED_AGD[(0, 0)]).abs() > 0.5);
        }
        for g in [&t30, &t3, &f30] {
            let b = bgd(g, 0)[1];
            assert!(
                (b - PRINTED_BGD[(0, 1)]).abs() > 0.03 * PRINTED_BGD[(0, 1)],
                "{b}"
            );
        }
        // The flipped plant has an unstable pole: 60.15 rad/s (numpy roots of s^2 + 141 s - 12100).
        let rho = crate::model::design::spectral_radius(f30.a()).unwrap();
        assert_relative_eq!(rho, (60.153_166_82_f64 * 0.03).exp(), max_relative = 1e-8);
    }

    #[test]
    fn test_input_is_the_pulse_b9() {
        assert_eq!(test_input(0.999), 0.0);
        assert_eq!(test_input(1.0), 1.0);
        assert_eq!(test_input(4.0), 1.0);
        assert_eq!(test_input(4.001), 0.0);
        let w = test_input_series(0.5, 6.0).unwrap();
        assert_eq!(w.ncols(), 13);
        let ones: Vec<usize> = (0..13).filter(|&k| w[(0, k)] == 1.0).collect();
        assert_eq!(ones, vec![2, 3, 4, 5, 6, 7, 8]);
        // 0.001 s grid: k = 1000 and k = 4000 are in despite 1000 * 0.001 rounding.
        let w = test_input_series(0.001, 5.0).unwrap();
        assert_eq!(
            (w[(0, 999)], w[(0, 1000)], w[(0, 4000)], w[(0, 4001)]),
            (0.0, 1.0, 1.0, 0.0)
        );
        assert!(matches!(
            test_input_series(0.0, 1.0),
            Err(AnalysisError::Argument { name: "ts", .. })
        ));
        assert!(matches!(
            test_input_series(0.01, f64::NAN),
            Err(AnalysisError::Argument {
                name: "duration",
                ..
            })
        ));
    }

    /// The discrete simulation equals a fine RK4 integration of the continuous plant with the
    /// control and w held over each sample: the ZOH is exact.
    #[test]
    fn simulation_is_exact_against_a_sampled_data_rk4_integration() {
        let ts = TS_CHAPTER_3;
        let k = 1.0;
        let trace =
            simulate_test_input(&generalised_zoh(ts).unwrap(), &p_controller(k), 2.0).unwrap();
        let c = generalised_continuous();
        let mut x = Vector4::<f64>::zeros();
        let substeps = 100;
        let h = ts / substeps as f64;
        for step in 0..trace.t.len() {
            for i in 0..4 {
                let tol = 1e-9 * trace.raw.x.row(i).abs().max().max(1e-12);
                assert!(
                    (trace.raw.x[(i, step)] - x[i]).abs() <= tol,
                    "state {i} at step {step}"
                );
            }
            let (w, u) = (trace.w[step], k * (c.cg * x)[0]);
            assert_relative_eq!(trace.u[step], u, epsilon = 1e-9);
            let f = |x: &Vector4<f64>| c.ag * x + c.bg1 * w + c.bg2 * u;
            for _ in 0..substeps {
                let k1 = f(&x);
                let k2 = f(&(x + k1 * (h / 2.0)));
                let k3 = f(&(x + k2 * (h / 2.0)));
                let k4 = f(&(x + k3 * h));
                x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            }
        }
    }

    #[test]
    fn proportional_loop_tracks_like_numpy() {
        // numpy, same loop u = K e2 on the ZOH plant, 6 s of (B.9):
        // Ts = 0.003, K = 1: max|y - yr| / max|yr| = 0.0302564576347534, H2(w -> e1) =
        // 0.00415531023729766; Ts = 0.03, K = 1: 0.042794038694110144 and 0.01762216715140531;
        // Ts = 0.03, K = 2: unstable (spectral radius 1.012064678547584).
        for (ts, rel, h2) in [
            (TS_CHAPTER_3, 0.0302564576347534, 0.00415531023729766),
            (TS_APPENDIX_B, 0.042794038694110144, 0.01762216715140531),
        ] {
            let plant = generalised_zoh(ts).unwrap();
            let trace = simulate_test_input(&plant, &p_controller(1.0), 6.0).unwrap();
            assert_relative_eq!(trace.relative_tracking_error(), rel, max_relative = 1e-9);
            let cl = closed_loop(&plant, &p_controller(1.0)).unwrap();
            assert_relative_eq!(h2_norm(&cl).unwrap(), h2, max_relative = 1e-9);
            // e1 recorded by the simulation is yr - y.
            for k in (0..trace.t.len()).step_by(97) {
                assert_relative_eq!(
                    trace.raw.e1[(0, k)],
                    trace.yr[k] - trace.y[k],
                    epsilon = 1e-12
                );
            }
        }
        let plant = generalised_zoh(TS_APPENDIX_B).unwrap();
        let cl = closed_loop(&plant, &p_controller(2.0)).unwrap();
        assert_relative_eq!(
            cl.spectral_radius().unwrap(),
            1.012064678547584,
            max_relative = 1e-9
        );
        assert!(matches!(h2_norm(&cl), Err(AnalysisError::Unstable { .. })));
    }
}
