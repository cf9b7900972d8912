//! The HPCS design of Appendix B and the EHA construction, verified independently.
//!
//! Tracking measure (the thesis's "tracks within 4 %", docs/plant.md §5.3):
//! `max_k |y_k - yr_k| / max_k |yr_k|` over 6 s of the input (B.9), sampled at Ts
//! (`HpcsTrace::relative_tracking_error`).

use eha_control::EhaParams;
use eha_control::analysis::{
    DiscreteSystem, GeneralisedPlant, OutputFeedbackController, closed_loop, h2_norm,
    observability_gramian, simulate,
};
use eha_control::model::design::eigenvalues;
use eha_control::model::hpcs::{TS_APPENDIX_B, TS_CHAPTER_3, generalised_zoh, simulate_test_input};
use nalgebra::{Complex, DMatrix};

use super::*;
use crate::lmi::LmiError;

/// Simulated length of the (B.9) run (s).
const RUN: f64 = 6.0;

fn design(ts: f64, settings: &H2Settings) -> (GeneralisedPlant, H2Design) {
    let plant = generalised_zoh(ts).unwrap();
    let d = h2_model_reference(&plant, settings).unwrap();
    (plant, d)
}

/// Two more computations of the closed-loop H2 norm, independent of the LMI and of
/// `h2_norm` (controllability Gramian): `sqrt(trace(B' Wo B))` with the observability
/// Gramian, and `sqrt(sum_k |h_k|^2)` of the first `samples` impulse-response samples (a
/// partial sum: it approaches the norm from below).
fn other_h2(cl: &DiscreteSystem, samples: usize) -> (f64, f64) {
    let wo = observability_gramian(cl).unwrap();
    let by_wo = (cl.b().transpose() * wo * cl.b()).trace().sqrt();
    let mut w = DMatrix::zeros(1, samples);
    w[(0, 0)] = 1.0;
    let z = cl.simulate(&w, None).unwrap();
    (by_wo, z.iter().map(|v| v * v).sum::<f64>().sqrt())
}

/// `h2` agrees with the observability-Gramian value to 1e-9 and with the partial impulse
/// sum from below to `window_tol` (the optimum's nearly hidden pole next to z = 1 decays
/// over thousands of samples and adds a little to the tail).
fn assert_h2_agrees(cl: &DiscreteSystem, h2: f64, samples: usize, window_tol: f64) {
    let (by_wo, partial) = other_h2(cl, samples);
    assert!((by_wo - h2).abs() < 1e-9 * h2, "{by_wo} vs {h2}");
    assert!(partial <= h2 * (1.0 + 1e-12), "{partial} vs {h2}");
    assert!(h2 - partial < window_tol * h2, "{partial} vs {h2}");
}

fn p_controller(k: f64) -> OutputFeedbackController {
    OutputFeedbackController::static_gain(DMatrix::from_element(1, 1, k)).unwrap()
}

/// Issue 3, HPCS at Ts = 0.03 s: (B.9) through the synthesised closed loop, y tracks yr within
/// 4 %. The plant's ZOH zeros (-0.938, -0.101) are inside the unit circle, so the optimum
/// inverts the plant and the only error left is the one-sample delay: the error at the first
/// sample after the pulse starts is `Cg1 Bg1d` exactly (no controller can act earlier), and
/// nowhere is it much larger (3.11 % of the peak).
#[test]
fn hpcs_at_30_ms_tracks_b9_within_4_percent() {
    let (plant, d) = design(TS_APPENDIX_B, &H2Settings::default());
    let trace = simulate_test_input(&plant, &d.controller().unwrap(), RUN).unwrap();
    let rel = trace.relative_tracking_error();
    assert!(rel < 0.04, "relative tracking error {rel}");
    let onset = trace.w.iter().position(|&w| w == 1.0).unwrap();
    let first = trace.yr[onset + 1] - trace.y[onset + 1];
    assert!(
        (first - d.lower_bound).abs() < 1e-12,
        "{first} vs {}",
        d.lower_bound
    );
    assert!(trace.max_tracking_error() < 1.01 * d.lower_bound);
    // The pulse covers t = 1.02 .. 3.99 s on the 30 ms grid.
    assert_eq!(trace.w.iter().filter(|&&w| w == 1.0).count(), 100);
}

/// Issue 3, HPCS at Ts = 0.03 s: lower bound <= verified H2 <= LMI bound; the verified norm
/// agrees with an impulse-response sum; the optimum reaches the lower bound (plant zeros
/// inside the unit circle) and beats the proportional loop u = e2 (numpy: 0.01762).
#[test]
fn hpcs_at_30_ms_h2_figures_are_consistent() {
    let (plant, d) = design(TS_APPENDIX_B, &H2Settings::default());
    let lower = 0.5 * (1.0 - (-TS_APPENDIX_B).exp()); // |Cg1 Bg1d|
    assert!((d.lower_bound - lower).abs() < 1e-15);
    assert!(d.h2_verified >= d.lower_bound);
    assert!(d.h2_bound >= d.h2_verified);
    assert!(d.h2_bound <= (1.0 + 0.01_f64).sqrt() * d.h2_optimum * (1.0 + 1e-9));
    assert!(d.h2_verified < 1.001 * d.lower_bound, "{}", d.h2_verified);
    let cl = closed_loop(&plant, &d.controller().unwrap()).unwrap();
    let gramian = h2_norm(&cl).unwrap();
    assert!((gramian - d.h2_verified).abs() < 1e-15);
    assert_h2_agrees(&cl, gramian, 2_000, 1e-4);
    let p_loop = h2_norm(&closed_loop(&plant, &p_controller(1.0)).unwrap()).unwrap();
    assert!(d.h2_verified < 0.85 * p_loop);
    assert!(d.spectral_radius < 1.0 && d.ts == TS_APPENDIX_B);
    assert_eq!(d.solver.status, SolveStatus::Solved);
    assert!(d.optimum_solver.is_some());
}

/// Issue 3, HPCS at Ts = 0.003 s (Ch. 3): the same checks. The ZOH zero at -3.35 lies outside
/// the unit circle, so the plant cannot be inverted and the optimum stays clearly above the
/// lower bound (1.857e-3 against 1.498e-3); tracking is still well within 4 % (0.54 %).
#[test]
fn hpcs_at_3_ms_figures_and_tracking() {
    let (plant, d) = design(TS_CHAPTER_3, &H2Settings::default());
    let lower = 0.5 * (1.0 - (-TS_CHAPTER_3).exp());
    assert!((d.lower_bound - lower).abs() < 1e-15);
    assert!(d.h2_verified > 1.1 * d.lower_bound, "{}", d.h2_verified);
    assert!(d.h2_bound >= d.h2_verified);
    let cl = closed_loop(&plant, &d.controller().unwrap()).unwrap();
    assert_h2_agrees(&cl, d.h2_verified, 20_000, 1e-4);
    let p_loop = h2_norm(&closed_loop(&plant, &p_controller(1.0)).unwrap()).unwrap();
    assert!(
        d.h2_verified < 0.5 * p_loop,
        "{} vs {p_loop}",
        d.h2_verified
    );
    let trace = simulate_test_input(&plant, &d.controller().unwrap(), RUN).unwrap();
    let rel = trace.relative_tracking_error();
    assert!(rel < 0.04, "relative tracking error {rel}");
}

/// (B.7) as printed, optimum itself (no back-off) at 30 ms: the optimum inverts the plant.
/// The controller's zeros sit on the plant's poles (the integrator z = 1 and
/// -0.0990 +/- 0.0690i) and its poles on the plant's ZOH zeros (scipy: -0.93815347,
/// -0.10090601) and on the reference model's pole exp(-Ts) (its fourth pole and zero cancel
/// each other). The cancelled integrator leaves a closed-loop pole next to z = 1 that w does
/// not excite (fragile: no integral action left, a disturbance decays over hours). The
/// optimum lies where `S - Y X` is singular: its condition number is above 1e9 on every
/// BLAS kernel (1e10..3e12 measured), so whether the controller can be reconstructed from
/// it at all depends on rounding; where it can, the cancellations are checked. A
/// decay-rate requirement moves every pole inside `exp(-sigma Ts)` at almost no cost in H2
/// and tracking, and the default back-off gives a well-conditioned point on every kernel.
#[test]
fn printed_optimum_is_fragile_and_a_decay_rate_fixes_it() {
    let plant = generalised_zoh(TS_APPENDIX_B).unwrap();
    let scaling = PlantScaling::balance(&plant);
    let scaled = scaling.apply(&plant).unwrap();
    let (problem, vars) = lmis::build(&scaled, false, 1.0, Some(CERTIFICATE_BOUND), false).unwrap();
    let at_optimum = problem.solve(&H2Settings::default().solver).unwrap();
    let (x, y, s) = (
        at_optimum.value_mat(vars.x).unwrap(),
        at_optimum.value_mat(vars.y).unwrap(),
        at_optimum.value_mat(vars.s).unwrap(),
    );
    let sv = (&s - &y * &x).singular_values();
    let coupling = sv.max() / sv.min();
    assert!(coupling > 1e9, "cond(S - Y X) at the optimum: {coupling:e}");

    // The printed problem: no certificate bound (under the bound the cancellations are only
    // approximate, about 1e-3).
    let exact = H2Settings {
        back_off: None,
        certificate_bound: None,
        retry: false,
        ..H2Settings::default()
    };
    match h2_model_reference(&plant, &exact) {
        Ok(d) => assert_inverts_the_plant(&plant, &d),
        Err(SynthError::SingularCoupling {
            sigma_min,
            sigma_max,
            ..
        }) => assert!(sigma_max / sigma_min > 1e9),
        Err(e) => panic!("{e:?}"),
    }

    let sigma = 0.5; // 1/s; the reference model's pole is at 1/s and cannot move
    let damped = H2Settings {
        decay_rate: Some(sigma),
        ..H2Settings::default()
    };
    let (_, e) = design(TS_APPENDIX_B, &damped);
    let radius = (-sigma * TS_APPENDIX_B).exp();
    assert!(e.spectral_radius <= radius && e.pole_radius == radius);
    let h2_optimum = at_optimum.objective.sqrt() * scaling.h2_factor();
    assert!(
        e.h2_verified < 1.02 * h2_optimum,
        "{} vs {h2_optimum}",
        e.h2_verified
    );
    let trace = simulate_test_input(&plant, &e.controller().unwrap(), RUN).unwrap();
    assert!(trace.relative_tracking_error() < 0.04);
    // Every pole inside 0.985: 2000 samples (60 s) hold the whole impulse response.
    let cl = closed_loop(&plant, &e.controller().unwrap()).unwrap();
    assert_h2_agrees(&cl, e.h2_verified, 2_000, 1e-12);
}

/// The optimum's structure (see `printed_optimum_is_fragile_and_a_decay_rate_fixes_it`).
fn assert_inverts_the_plant(plant: &GeneralisedPlant, d: &H2Design) {
    assert!(matches!(
        d.solver.status,
        SolveStatus::Solved | SolveStatus::AlmostSolved | SolveStatus::InsufficientProgress
    ));
    assert!(d.spectral_radius > 0.9999, "{}", d.spectral_radius);
    assert!(d.h2_bound >= d.h2_verified && d.h2_verified >= d.lower_bound);
    assert_eq!(d.h2_optimum, d.h2_bound);
    assert!(d.optimum_solver.is_none());
    let near = |set: &[Complex<f64>], z: Complex<f64>| set.iter().any(|p| (p - z).norm() < 1e-4);
    let plant_poles = eigenvalues(&plant.a().view((0, 0), (3, 3)).into_owned()).unwrap();
    let zeros_k = eigenvalues(&(&d.ak - &d.bk * &d.ck / d.dk[(0, 0)])).unwrap();
    let poles_k = eigenvalues(&d.ak).unwrap();
    for p in &plant_poles {
        assert!(
            near(&zeros_k, *p),
            "plant pole {p} is not a controller zero: {zeros_k:?}"
        );
    }
    for z in [-0.93815347, -0.10090601, (-TS_APPENDIX_B).exp()] {
        assert!(
            near(&poles_k, Complex::new(z, 0.0)),
            "{z} not a controller pole: {poles_k:?}"
        );
    }
}

/// A decay rate beyond the reference model's pole (1/s) cannot be met: a typed error from
/// the solver, not a panic.
#[test]
fn impossible_decay_rate_is_reported_infeasible() {
    let plant = generalised_zoh(TS_APPENDIX_B).unwrap();
    let s = H2Settings {
        decay_rate: Some(2.0),
        ..H2Settings::default()
    };
    match h2_model_reference(&plant, &s) {
        Err(SynthError::Lmi(LmiError::Infeasible { .. })) => {}
        other => panic!("{other:?}"),
    }
}

/// The HPCS generalised plant with the reference model's pole replaced by `pole` (discrete)
/// and the measurement `c2`.
fn hpcs_variant(pole: f64, c2: Option<[f64; 4]>) -> GeneralisedPlant {
    let g = generalised_zoh(TS_APPENDIX_B).unwrap();
    let mut a = g.a().clone();
    a[(3, 3)] = pole;
    let c2 = c2.map_or(g.c2().clone(), |c| DMatrix::from_row_slice(1, 4, &c));
    GeneralisedPlant::new(
        a,
        g.b1().clone(),
        g.b2().clone(),
        g.c1().clone(),
        c2,
        g.d11().clone(),
        g.d12().clone(),
        g.d21().clone(),
        g.ts(),
    )
    .unwrap()
}

/// Issue 3: a plant that is not stabilisable (an unstable reference model, a mode u cannot
/// reach) gives a typed error naming the mode, before any solve; the LMIs alone (without the
/// PBH check) are infeasible too. An unseen integrator gives `NotDetectable`.
#[test]
fn unstabilisable_and_undetectable_plants_are_typed_errors() {
    let unstable_reference = hpcs_variant(1.05, None);
    match h2_model_reference(&unstable_reference, &H2Settings::default()) {
        Err(SynthError::NotStabilisable {
            re, im, modulus, ..
        }) => {
            assert!((re - 1.05).abs() < 1e-9 && im == 0.0 && (modulus - 1.05).abs() < 1e-9);
        }
        other => panic!("{other:?}"),
    }
    let scaled = PlantScaling::balance(&unstable_reference)
        .apply(&unstable_reference)
        .unwrap();
    let (problem, _) = lmis::build(&scaled, false, 1.0, Some(CERTIFICATE_BOUND), false).unwrap();
    assert!(matches!(
        problem.solve(&H2Settings::default().solver),
        Err(LmiError::Infeasible { .. })
    ));

    let blind = hpcs_variant((-TS_APPENDIX_B).exp(), Some([0.0, 0.0, 0.0, 0.5]));
    match h2_model_reference(&blind, &H2Settings::default()) {
        Err(SynthError::NotDetectable { re, .. }) => assert!((re - 1.0).abs() < 1e-9),
        other => panic!("{other:?}"),
    }
}

#[test]
fn bad_settings_and_feedthrough_are_typed_errors() {
    let plant = generalised_zoh(TS_APPENDIX_B).unwrap();
    let field_of = |s: H2Settings| match h2_model_reference(&plant, &s) {
        Err(SynthError::InvalidArgument { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    let base = H2Settings::default;
    assert_eq!(
        field_of(H2Settings {
            bound_tolerance: f64::NAN,
            ..base()
        }),
        "bound_tolerance"
    );
    assert_eq!(
        field_of(H2Settings {
            back_off: Some(0.0),
            ..base()
        }),
        "back_off"
    );
    assert_eq!(
        field_of(H2Settings {
            decay_rate: Some(f64::INFINITY),
            ..base()
        }),
        "decay_rate"
    );
    let mut solver = base();
    solver.solver.tol = -1.0;
    assert!(matches!(
        h2_model_reference(&plant, &solver),
        Err(SynthError::Lmi(LmiError::InvalidSetting {
            field: "tol",
            ..
        }))
    ));
    // D11 != 0 with D12 = D21 = 0: (B.8) cannot hold.
    let g = plant.clone();
    let direct = GeneralisedPlant::new(
        g.a().clone(),
        g.b1().clone(),
        g.b2().clone(),
        g.c1().clone(),
        g.c2().clone(),
        DMatrix::from_element(1, 1, 0.1),
        g.d12().clone(),
        g.d21().clone(),
        g.ts(),
    )
    .unwrap();
    assert!(matches!(
        h2_model_reference(&direct, &H2Settings::default()),
        Err(SynthError::FeedthroughNotCancellable { .. })
    ));
}

/// A step of 0.01 m in w (the commanded position) through the linear EHA loop:
/// `(max |xr - x| after the first sample, |xr - x| at the end, max |u|)`.
fn eha_step(
    plant: &GeneralisedPlant,
    k: &OutputFeedbackController,
    seconds: f64,
) -> (f64, f64, f64) {
    let n = (seconds / plant.ts()).round() as usize;
    let w = DMatrix::from_element(1, n, 0.01);
    let tr = simulate(plant, k, &w).unwrap();
    let err = |j: usize| tr.e2[(0, j)].abs();
    let peak = (2..n).map(err).fold(0.0, f64::max);
    let umax = tr.u.iter().fold(0.0_f64, |a, u| a.max(u.abs()));
    (peak, err(n - 1), umax)
}

/// The EHA construction (Appendix C and D models, reference matched to the pump, rho = 1e-4
/// m/V, decay rate 5/s, Ts = 1 ms): verified, stable within the requested radius, and on a
/// 0.01 m step the linear loop settles on the command (error below 1 um after 1 s), stays
/// within +/-10 V and follows the reference model to within 2.5 mm. Measured: Appendix C
/// H2 4.17e-2 (bound 4.42e-2), peak error 1.11 mm, |u| <= 7.7 V; Appendix D H2 6.59e-2
/// (bound 7.41e-2), 2.02 mm, 9.3 V; lower bound 1.36e-2 for both.
#[test]
fn eha_designs_are_verified_and_track_a_step() {
    let params = EhaParams::THESIS;
    for model in [EhaDesignModel::AppendixC, EhaDesignModel::AppendixD] {
        let spec = EhaH2Plant {
            model,
            ..EhaH2Plant::matched_to_pump(&params, 0.01, 0.001).unwrap()
        };
        assert!((spec.reference_bandwidth - params.max_speed() / 0.01).abs() < 1e-9);
        let plant = eha_generalised_zoh(&params, &spec).unwrap();
        assert_eq!(plant.performance_outputs(), 2);
        let settings = H2Settings {
            decay_rate: Some(5.0),
            ..H2Settings::default()
        };
        let d = h2_model_reference(&plant, &settings).unwrap();
        assert!(d.spectral_radius <= (-5.0_f64 * 0.001).exp());
        assert!(d.lower_bound <= d.h2_verified && d.h2_verified <= d.h2_bound);
        let (peak, last, umax) = eha_step(&plant, &d.controller().unwrap(), 1.0);
        assert!(last < 1e-6, "{model:?}: final error {last}");
        assert!(umax < 10.0, "{model:?}: |u| up to {umax} V");
        assert!(peak < 2.5e-3, "{model:?}: peak error {peak}");
    }
}

#[test]
fn eha_spec_is_validated() {
    let params = EhaParams::THESIS;
    assert!(matches!(
        EhaH2Plant::matched_to_pump(&params, 0.0, 0.001),
        Err(SynthError::InvalidArgument { field: "step", .. })
    ));
    let good = EhaH2Plant::matched_to_pump(&params, 0.01, 0.001).unwrap();
    for (bad, field) in [
        (
            EhaH2Plant {
                ts: f64::NAN,
                ..good
            },
            "ts",
        ),
        (
            EhaH2Plant {
                control_weight: -1.0,
                ..good
            },
            "control_weight",
        ),
        (
            EhaH2Plant {
                reference_bandwidth: 0.0,
                ..good
            },
            "reference_bandwidth",
        ),
    ] {
        match eha_generalised_zoh(&params, &bad) {
            Err(SynthError::InvalidArgument { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{other:?}"),
        }
    }
    let broken = EhaParams {
        mass: -1.0,
        ..params
    };
    assert!(matches!(
        eha_generalised_zoh(&broken, &good),
        Err(SynthError::Design(_))
    ));
    // The pure tracking error (rho = 0) has one performance output and D12 = 0.
    let pure = eha_generalised_zoh(
        &params,
        &EhaH2Plant {
            control_weight: 0.0,
            ..good
        },
    )
    .unwrap();
    assert_eq!(pure.performance_outputs(), 1);
    assert_eq!(pure.c1(), pure.c2());
}
