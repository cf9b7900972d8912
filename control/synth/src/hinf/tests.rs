//! Tests of the H-inf PI+FF synthesis against eha-control's independent analysis and numpy.

#![allow(clippy::excessive_precision)] // numbers quoted verbatim from numpy/scipy

use std::sync::OnceLock;

use approx::assert_relative_eq;
use eha_control::EhaParams;
use eha_control::analysis::{hinf_norm_hamiltonian, hinf_norm_sweep};
use eha_control::model::DiscreteModel;
use eha_control::model::nonlinear_d::Discretisation;
use nalgebra::Vector3;

use super::ccl_design::CclStart;
use super::*;
use crate::ccl::CclStop;
use crate::lmi::SolveStatus;

const TS: f64 = 1e-3;

fn zoh(weights: HinfWeights) -> HinfProblem {
    HinfProblem::appendix_c(&EhaParams::THESIS, TS, Discretisation::ExactZoh, weights).unwrap()
}

fn euler() -> HinfProblem {
    HinfProblem::appendix_c(
        &EhaParams::THESIS,
        TS,
        Discretisation::PrintedEuler,
        HinfWeights::default(),
    )
    .unwrap()
}

/// Both designs on the default problem, computed once for all tests.
fn designs() -> &'static (HinfProblem, HinfDesign, HinfDesign) {
    static DESIGNS: OnceLock<(HinfProblem, HinfDesign, HinfDesign)> = OnceLock::new();
    DESIGNS.get_or_init(|| {
        let p = HinfProblem::thesis_zoh().unwrap();
        let nonsmooth = hinf_pi_ff_nonsmooth(&p, &NonsmoothSettings::default()).unwrap();
        let ccl = hinf_pi_ff_ccl(&p, &CclDesignSettings::default()).unwrap();
        (p, nonsmooth, ccl)
    })
}

/// The independent norm straight from eha-control, both ways, asserting they agree.
fn independent_norm(p: &HinfProblem, k: [f64; 3]) -> f64 {
    let sys = p.closed_loop_system(k).unwrap();
    let ham = hinf_norm_hamiltonian(&sys).unwrap().gamma;
    let sweep = hinf_norm_sweep(&sys).unwrap().gamma;
    assert_relative_eq!(ham, sweep, max_relative = 1e-7);
    ham
}

#[test]
fn thesis_k_has_a_finite_norm_on_zoh_and_is_unstable_on_printed_euler() {
    let p = zoh(HinfWeights::default());
    let v = p.verify(THESIS_K).unwrap();
    assert!(v.spectral_radius < 1.0, "{v:?}");
    assert_relative_eq!(v.spectral_radius, 0.99609, max_relative = 1e-5);
    // numpy: log sweep of 20000 points plus pole angles, refined with scipy's bounded search.
    assert_relative_eq!(v.gamma_hamiltonian, 69.79723512431332, max_relative = 1e-8);
    assert_relative_eq!(v.gamma_sweep, v.gamma_hamiltonian, max_relative = 1e-8);
    // The peak is the hydraulic resonance (279.7 rad/s open loop).
    assert_relative_eq!(v.peak_frequency, 276.33, max_relative = 1e-3);

    let e = euler();
    assert_eq!(e.kind(), DesignModel::PrintedEuler);
    let rho = e.spectral_radius(THESIS_K).unwrap();
    assert_relative_eq!(rho, 1.03446, max_relative = 1e-5);
    assert!(matches!(
        e.verify(THESIS_K),
        Err(HinfError::Analysis(
            eha_control::analysis::AnalysisError::Unstable { .. }
        ))
    ));
}

#[test]
fn norms_of_other_weights_agree_with_numpy() {
    let cases = [
        // (g, r, r_error, f, K, numpy norm)
        (1.0, 1.0, 1.0, 1e-3, THESIS_K, 71.40778141729174),
        // Only the error row: eha-control's own figure for e_k (15.0858...).
        (1.0, 0.0, 1.0, 0.0, THESIS_K, 15.08583839068767),
        // G = -3 with Kff / G: the same Kff G, the same loop, other weights.
        (
            -3.0,
            2.0,
            0.5,
            1e-2,
            [THESIS_K[0], THESIS_K[1], THESIS_K[2] / -3.0],
            536.3033321189472,
        ),
    ];
    for (g, r, r_error, f, k, numpy) in cases {
        let p = zoh(HinfWeights { g, r, r_error, f });
        let v = p.verify(k).unwrap();
        assert_relative_eq!(v.gamma_hamiltonian, numpy, max_relative = 1e-8);
        let fast = peak::peak(&p, &k).unwrap();
        assert_relative_eq!(fast.gamma, numpy, max_relative = 1e-9);
    }
}

#[test]
fn the_loop_depends_on_kff_g_only() {
    let k = [2000.0, 5.0, -8000.0];
    let base = zoh(HinfWeights::default()).verify(k).unwrap();
    for g in [0.5, -2.0, 1e3] {
        let p = zoh(HinfWeights {
            g,
            ..HinfWeights::default()
        });
        let v = p.verify([k[0], k[1], k[2] / g]).unwrap();
        assert_relative_eq!(
            v.gamma_hamiltonian,
            base.gamma_hamiltonian,
            max_relative = 1e-9
        );
        // Another Kff G is another loop.
        let other = p.verify(k).unwrap();
        assert!((other.gamma_hamiltonian - base.gamma_hamiltonian).abs() > 1e-3);
    }
}

#[test]
fn fixed_size_closed_loop_matches_eha_control() {
    let p = zoh(HinfWeights {
        g: 0.7,
        r: 2.0,
        r_error: 0.3,
        f: 1e-2,
    });
    let k = [1500.0, 3.0, 4e3];
    let mine = p.closed_loop(&k);
    let (a, b, c, d, _) = p.closed_loop_system(k).unwrap().into_parts();
    for i in 0..5 {
        for j in 0..5 {
            assert_eq!(mine.a[(i, j)], a[(i, j)]);
        }
        for j in 0..3 {
            assert_eq!(mine.b[(i, j)], b[(i, j)]);
        }
    }
    // All three rows are active here, in the same order.
    assert!(
        (mine.c - nalgebra::SMatrix::<f64, 3, 5>::from_iterator(c.iter().copied()))
            .abs()
            .max()
            < 1e-12
    );
    assert!(
        (mine.d - nalgebra::Matrix3::from_iterator(d.iter().copied()))
            .abs()
            .max()
            < 1e-12
    );
}

#[test]
fn peak_gradient_matches_finite_differences() {
    let p = zoh(HinfWeights {
        r_error: 0.5,
        ..HinfWeights::default()
    });
    for k in [THESIS_K, [1342.5, 71.0, 0.0], [2441.3, 0.128, -7738.6]] {
        let pk = peak::peak(&p, &k).unwrap();
        let (sigma, grad) = peak::gradient_at(&p, &k, pk.theta).unwrap();
        assert_relative_eq!(sigma, pk.gamma, max_relative = 1e-12);
        for j in 0..3 {
            // Central differences: truncation O(h^2), rounding ~1e-16 sigma / h.
            let h = 1e-5 * k[j].abs().max(1e3);
            let (mut up, mut down) = (k, k);
            up[j] += h;
            down[j] -= h;
            let at = |k: &[f64; 3]| peak::gradient_at(&p, k, pk.theta).unwrap().0;
            let fd = (at(&up) - at(&down)) / (2.0 * h);
            assert_relative_eq!(grad[j], fd, max_relative = 1e-5, epsilon = 1e-9);
            // At a peak the frequency shift does not enter: the same slope for the peak value.
            let fd_peak = (peak::peak(&p, &up).unwrap().gamma
                - peak::peak(&p, &down).unwrap().gamma)
                / (2.0 * h);
            assert_relative_eq!(grad[j], fd_peak, max_relative = 1e-4, epsilon = 1e-8);
        }
    }
}

#[test]
fn nonsmooth_design_beats_the_thesis_k_and_is_verified() {
    let (p, d, _) = designs();
    let thesis = independent_norm(p, THESIS_K);
    let verified = independent_norm(p, d.k);
    assert_eq!(d.method, HinfMethod::Nonsmooth);
    assert_eq!(d.model, DesignModel::ExactZoh);
    assert_relative_eq!(d.gamma_verified, verified, max_relative = 1e-9);
    assert!(verified < 0.6 * thesis, "{verified} vs thesis {thesis}");
    // numpy Nelder-Mead from five starts reaches 40.2323 at best (K = [2441.08 0.1284 -7751]).
    assert!(verified < 40.235, "{verified}");
    let solver = d.gamma_solver.unwrap();
    assert_relative_eq!(solver, verified, max_relative = 1e-6);
    assert_relative_eq!(d.verification.gamma_sweep, verified, max_relative = 1e-7);
    assert_relative_eq!(
        d.spectral_radius,
        p.spectral_radius(d.k).unwrap(),
        max_relative = 1e-12
    );
    assert!(d.spectral_radius < 1.0);
    // Every run's reported figures agree with eha-control, and the best one was picked.
    let HinfLog::Nonsmooth(log) = &d.log else {
        panic!("nonsmooth design with a {:?} log", d.log)
    };
    assert!(log.runs.len() >= 3);
    for run in &log.runs {
        assert_relative_eq!(run.gamma, independent_norm(p, run.k), max_relative = 1e-6);
        assert_relative_eq!(
            run.start_gamma,
            independent_norm(p, run.start),
            max_relative = 1e-9
        );
        assert!(run.gamma < run.start_gamma, "{run:?}");
        assert!(run.gamma_verified >= log.runs[log.best].gamma_verified);
        // The history descends.
        for w in run.history.windows(2) {
            assert!(w[1].gamma <= w[0].gamma * (1.0 + 1e-12), "{:?}", w);
        }
    }
    assert_eq!(
        d.iterations,
        log.runs.iter().map(|r| r.iterations).sum::<usize>()
    );
    // The run-time controller accepts the gains.
    d.gains().validate().unwrap();
}

#[test]
fn ccl_design_improves_on_its_start_and_the_lmi_gamma_bounds_the_verified_norm() {
    let (p, _, d) = designs();
    assert_eq!(d.method, HinfMethod::Ccl);
    let thesis = independent_norm(p, THESIS_K);
    let verified = independent_norm(p, d.k);
    assert_relative_eq!(d.gamma_verified, verified, max_relative = 1e-9);
    let gamma_lmi = d.gamma_solver.expect("CCL reached at least one gamma");
    assert!(verified <= gamma_lmi, "{verified} > LMI gamma {gamma_lmi}");
    assert!(verified < thesis, "{verified} vs thesis {thesis}");
    // Started from the Ziegler-Nichols PI and went below its norm.
    let zn = p.ziegler_nichols_start().unwrap();
    assert_eq!(d.start, zn);
    assert_relative_eq!(d.start_gamma, independent_norm(p, zn), max_relative = 1e-9);
    assert!(verified < 0.7 * d.start_gamma);
    let HinfLog::Ccl(log) = &d.log else {
        panic!("CCL design with a {:?} log", d.log)
    };
    // Every accepted gamma holds for the accepted gain (independently), each accepted step
    // lowers gamma, and the returned gain is the last accepted one.
    let mut previous = f64::INFINITY;
    let mut last_accepted = None;
    for step in &log.outer {
        match step.accepted {
            Some((k, g)) => {
                assert_eq!(step.stop, CclStop::Accepted);
                let norm = independent_norm(p, k);
                assert_relative_eq!(g, norm, max_relative = 1e-6);
                assert!(norm < step.gamma, "{norm} >= {}", step.gamma);
                assert!(norm < previous);
                previous = norm;
                last_accepted = Some((k, step.gamma));
            }
            None => assert_ne!(step.stop, CclStop::Accepted),
        }
    }
    assert_eq!(last_accepted, Some((d.k, gamma_lmi)));
    let status = log.solver.map(|s| s.status);
    assert!(
        matches!(
            status,
            Some(SolveStatus::Solved | SolveStatus::AlmostSolved)
        ),
        "{status:?}"
    );
    assert!(d.iterations >= log.outer.len());
}

#[test]
fn ccl_from_the_relaxation_reports_what_it_reaches() {
    // The LMI layer's ccl as it is: its first point knows nothing of the start gain.
    let p = HinfProblem::thesis_zoh().unwrap();
    let settings = CclDesignSettings {
        start_point: CclStart::Relaxation,
        max_outer: 2,
        ccl: crate::ccl::CclSettings {
            max_iter: 8,
            ..CclDesignSettings::default().ccl
        },
        ..CclDesignSettings::default()
    };
    let d = hinf_pi_ff_ccl(&p, &settings).unwrap();
    let HinfLog::Ccl(log) = &d.log else {
        panic!("{:?}", d.log)
    };
    assert_eq!(log.outer.len(), 2);
    match d.gamma_solver {
        // Stalled: the start gain comes back, with its own verified norm.
        None => {
            assert_eq!(d.k, d.start);
            assert_relative_eq!(d.gamma_verified, d.start_gamma, max_relative = 1e-12);
            assert!(log.outer.iter().all(|s| s.accepted.is_none()));
            assert_eq!(log.solver, None);
        }
        Some(g) => assert!(d.gamma_verified <= g),
    }
    for step in &log.outer {
        // Iteration 0 is the solver's point of the relaxation, then one SDP per iteration.
        assert!(step.steps.len() <= 9);
        assert!(step.steps.iter().all(|s| s.trace_gap > -1e-6));
    }
}

#[test]
fn no_pi_gain_stabilises_the_printed_euler_model() {
    // Kff does not move the poles (r_{k-1} has a zero row), and no (Kp, Ki) brings the
    // spectral radius below 1.0092 (numpy grid and Nelder-Mead): the Euler problem has no
    // solution, and the Ziegler-Nichols start does not exist.
    let e = euler();
    for k in [[452.4, 911.7, 0.0], [452.4, 911.7, -5e5]] {
        assert_relative_eq!(e.spectral_radius(k).unwrap(), 1.0093, max_relative = 1e-4);
    }
    assert!(matches!(
        hinf_pi_ff_nonsmooth(&e, &NonsmoothSettings::default()),
        Err(HinfError::NoStabilisingStart { .. })
    ));
    assert!(matches!(
        hinf_pi_ff_ccl(&e, &CclDesignSettings::default()),
        Err(HinfError::NoStabilisingStart { .. })
    ));
    // The thesis K as the start: named, with its spectral radius.
    let err = hinf_pi_ff_ccl(
        &e,
        &CclDesignSettings {
            start: Some(THESIS_K),
            ..CclDesignSettings::default()
        },
    )
    .unwrap_err();
    match err {
        HinfError::StartNotStabilising {
            k, spectral_radius, ..
        } => {
            assert_eq!(k, THESIS_K);
            assert_relative_eq!(spectral_radius, 1.03446, max_relative = 1e-5);
        }
        other => panic!("{other}"),
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let bad_weight = |w: HinfWeights| {
        HinfProblem::appendix_c(&EhaParams::THESIS, TS, Discretisation::ExactZoh, w).unwrap_err()
    };
    let d = HinfWeights::default();
    for (w, field) in [
        (HinfWeights { g: f64::NAN, ..d }, "g"),
        (HinfWeights { g: 0.0, ..d }, "g"),
        (
            HinfWeights {
                r: f64::INFINITY,
                ..d
            },
            "r",
        ),
        (HinfWeights { r_error: -1.0, ..d }, "r_error"),
        (HinfWeights { f: f64::NAN, ..d }, "f"),
    ] {
        match bad_weight(w) {
            HinfError::InvalidWeight { field: got, .. } => assert_eq!(got, field),
            other => panic!("{other}"),
        }
    }
    let zero = HinfWeights {
        r: 0.0,
        r_error: 0.0,
        f: 0.0,
        ..d
    };
    assert_eq!(bad_weight(zero), HinfError::ZeroPerformanceOutput);
    assert!(
        bad_weight(HinfWeights { g: f64::NAN, ..d })
            .to_string()
            .contains("`g` = NaN")
    );

    // A model whose input moves nothing: the integrators cannot be stabilised.
    let model = zoh(d).model().to_owned();
    let dead = DiscreteModel {
        b: Vector3::zeros(),
        ..model
    };
    let err = HinfProblem::from_model(dead, d).unwrap_err();
    assert!(
        matches!(err, HinfError::NotStabilisable { modulus, .. } if (modulus - 1.0).abs() < 1e-6),
        "{err}"
    );
    let mut nan = model;
    nan.a[(2, 1)] = f64::NAN;
    assert!(matches!(
        HinfProblem::from_model(nan, d),
        Err(HinfError::NonFiniteModel { matrix: "a", .. })
    ));
    // A custom model is fine and tagged as such.
    let custom = HinfProblem::from_model(model, d).unwrap();
    assert_eq!(custom.kind(), DesignModel::Custom);

    // Settings and start gains.
    let p = HinfProblem::thesis_zoh().unwrap();
    let ccl_with = |s: CclDesignSettings| hinf_pi_ff_ccl(&p, &s).unwrap_err();
    assert!(matches!(
        ccl_with(CclDesignSettings {
            ratio: 1.5,
            ..Default::default()
        }),
        HinfError::InvalidSetting { field: "ratio", .. }
    ));
    assert!(matches!(
        ccl_with(CclDesignSettings {
            start: Some([1.0, f64::NAN, 0.0]),
            ..Default::default()
        }),
        HinfError::InvalidSetting {
            field: "k[1] (Ki)",
            ..
        }
    ));
    // Negative integral gain: the loop is unstable.
    assert!(matches!(
        ccl_with(CclDesignSettings {
            start: Some([1000.0, -5.0, 0.0]),
            ..Default::default()
        }),
        HinfError::StartNotStabilising {
            origin: "given",
            ..
        }
    ));
    assert!(matches!(
        hinf_pi_ff_nonsmooth(
            &p,
            &NonsmoothSettings {
                max_iter: 0,
                ..Default::default()
            }
        ),
        Err(HinfError::InvalidSetting {
            field: "max_iter",
            ..
        })
    ));
    assert!(matches!(
        hinf_pi_ff_nonsmooth(
            &p,
            &NonsmoothSettings {
                default_starts: false,
                starts: vec![],
                ..Default::default()
            }
        ),
        Err(HinfError::InvalidSetting {
            field: "starts",
            ..
        })
    ));
    assert!(matches!(
        p.verify([f64::INFINITY, 0.0, 0.0]),
        Err(HinfError::InvalidSetting { .. })
    ));
}

#[test]
fn ideal_feedforward_is_the_pump_velocity_gain() {
    // Kff G = -Ap / (Dp Kv Ts): 73.1 V per m/s at 1 ms (docs/thesis-inconsistencies.md §7), for
    // G = 1 and G = 2.
    for g in [1.0, 2.0] {
        let p = zoh(HinfWeights {
            g,
            ..HinfWeights::default()
        });
        let ff = p.ideal_feedforward().unwrap();
        let ideal = -EhaParams::THESIS.velocity_feedforward_gain() / TS / g;
        assert_relative_eq!(ff, ideal, max_relative = 2e-3);
    }
}

/// Release timings (not asserted): `cargo test --release -p eha-synth hinf::tests::timings
/// -- --ignored --nocapture`.
#[test]
#[ignore]
fn timings() {
    let p = HinfProblem::thesis_zoh().unwrap();
    for _ in 0..2 {
        let d = hinf_pi_ff_nonsmooth(&p, &NonsmoothSettings::default()).unwrap();
        println!(
            "nonsmooth: K = {:?}, gamma {:.6}, {} iterations, {:?}",
            d.k, d.gamma_verified, d.iterations, d.elapsed
        );
        let d = hinf_pi_ff_ccl(&p, &CclDesignSettings::default()).unwrap();
        let HinfLog::Ccl(log) = &d.log else {
            unreachable!()
        };
        let times: Vec<f64> = log
            .outer
            .iter()
            .flat_map(|o| o.steps.iter())
            .filter(|s| s.solver_iterations > 0)
            .map(|s| s.solve_time.as_secs_f64() * 1e3)
            .collect();
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        let max = times.iter().copied().fold(0.0, f64::max);
        let min = times.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "ccl: K = {:?}, gamma {:.6} (LMI {:?}), {} SDPs, per SDP {min:.1}/{mean:.1}/{max:.1} ms (min/mean/max), {:?}",
            d.k, d.gamma_verified, d.gamma_solver, d.iterations, d.elapsed
        );
    }
}
