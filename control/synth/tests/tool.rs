//! `eha_synth::tool`: every figure a gains file reports is recomputed here from the file's
//! gains alone with eha-control's analysis (a different algorithm where one exists: the
//! H-inf norm by a dense frequency sweep, where the tool verified by Hamiltonian bisection).

use eha_config::{Config, Gains, GainsFile, HpcsConfig};
use eha_control::analysis::{
    GeneralisedPlant, OutputFeedbackController, closed_loop, h2_norm, hinf_norm_sweep,
};
use eha_control::model::hpcs::{generalised_continuous_of, simulate_test_input};
use eha_control::model::nonlinear_d::Discretisation;
use eha_synth::h2::{EhaH2Plant, eha_generalised_zoh};
use eha_synth::hinf::{HinfProblem, HinfWeights};
use eha_synth::smc::{DesignModel, PlantModel, RegularForm, sliding_eigenvalues};
use eha_synth::tool::{Method, Options, Target, synthesise};
use nalgebra::{DMatrix, RowVector2};

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

fn matrix(rows: &[Vec<f64>]) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn controller_of(file: &GainsFile) -> OutputFeedbackController {
    let Gains::H2(h2) = &file.gains else {
        panic!("not an H2 gains file: {:?}", file.gains.controller())
    };
    let k = &h2.feedback;
    OutputFeedbackController::new(matrix(&k.a), matrix(&k.b), matrix(&k.c), matrix(&k.d)).unwrap()
}

/// The reference model the file carries is the generalised plant's own.
fn check_reference_model(plant: &GeneralisedPlant, file: &GainsFile) {
    let Gains::H2(h2) = &file.gains else { panic!() };
    let r = &h2.reference_model;
    assert_eq!(r.a[0][0], plant.a()[(3, 3)]);
    assert_eq!(r.b[0][0], plant.b1()[(3, 0)]);
    assert_eq!(r.c[0][0], plant.c2()[(0, 3)]);
    assert_eq!(r.d[0][0], 0.0);
}

fn eha() -> (Config, Target) {
    let c = Config::embedded_default();
    (c.clone(), Target::Eha(Box::new(c)))
}

#[test]
fn hinf_figures_agree_with_a_frequency_sweep_and_beat_the_thesis_gain() {
    let (config, target) = eha();
    let problem = HinfProblem::appendix_c(
        &config.eha_params(),
        config.period(),
        Discretisation::ExactZoh,
        HinfWeights::default(),
    )
    .unwrap();
    let thesis = hinf_norm_sweep(&problem.closed_loop_system([2428.6, 20.2, 2.8e4]).unwrap())
        .unwrap()
        .gamma;
    for method in [Method::HinfNonsmooth, Method::HinfCcl] {
        let s = synthesise(&target, method, &Options::default()).unwrap();
        let Gains::HinfPiFf(g) = &s.file.gains else {
            panic!()
        };
        let k = [g.kp, g.ki, g.kff];
        let sys = problem.closed_loop_system(k).unwrap();
        let swept = hinf_norm_sweep(&sys).unwrap().gamma;
        let reported = s.file.meta.verified.hinf_norm.unwrap();
        assert!(
            close(reported, swept, 1e-3),
            "{method:?}: file {reported} vs sweep {swept}"
        );
        let rho = sys.spectral_radius().unwrap();
        assert!(close(
            s.file.meta.verified.spectral_radius.unwrap(),
            rho,
            1e-9
        ));
        assert!(rho < 1.0);
        assert!(
            reported < thesis,
            "{method:?}: {reported} not below the thesis K's {thesis}"
        );
        assert_eq!(s.file.meta.plant_hash, config.plant_hash());
        println!(
            "{method:?}: K = {k:?}, H-inf {reported:.4} (sweep {swept:.4}, thesis K {thesis:.4})"
        );
    }
}

#[test]
fn eha_h2_figures_agree_with_the_gramian_and_the_file_runs_the_design() {
    let (config, target) = eha();
    let s = synthesise(&target, Method::H2, &Options::default()).unwrap();
    let w = &s.file.meta.weights;
    let spec = EhaH2Plant::matched_to_pump(
        &config.eha_params(),
        w["reference_step"].as_float().unwrap(),
        config.period(),
    )
    .unwrap();
    assert_eq!(
        spec.reference_bandwidth,
        w["reference_bandwidth"].as_float().unwrap()
    );
    let plant = eha_generalised_zoh(&config.eha_params(), &spec).unwrap();
    check_reference_model(&plant, &s.file);
    let cl = closed_loop(&plant, &controller_of(&s.file)).unwrap();
    let h2 = h2_norm(&cl).unwrap();
    let v = &s.file.meta.verified;
    assert!(close(v.h2_norm.unwrap(), h2, 1e-6), "{v:?} vs {h2}");
    assert!(close(
        v.spectral_radius.unwrap(),
        cl.spectral_radius().unwrap(),
        1e-9
    ));
    // Decay rate 5/s asked: every pole inside exp(-5 Ts).
    assert!(cl.spectral_radius().unwrap() < (-5.0 * config.period()).exp() + 1e-9);
    assert!(h2 >= v.h2_lower_bound.unwrap());
}

#[test]
fn hpcs_h2_tracks_b9_within_4_percent_above_its_lower_bound() {
    let config = HpcsConfig::embedded_default();
    let target = Target::Hpcs(config.clone());
    for ts in [0.03, 0.003] {
        let mut c = config.clone();
        c.hpcs.ts = ts;
        let s = synthesise(&Target::Hpcs(c.clone()), Method::H2, &Options::default()).unwrap();
        let plant = generalised_continuous_of(&c.params()).zoh(ts).unwrap();
        check_reference_model(&plant, &s.file);
        let k = controller_of(&s.file);
        let trace = simulate_test_input(&plant, &k, 6.0).unwrap();
        let tracking = trace.relative_tracking_error();
        let h2 = h2_norm(&closed_loop(&plant, &k).unwrap()).unwrap();
        let v = &s.file.meta.verified;
        // Independent lower bound |Cg1 Bg1d| (the first Markov parameter from w to e1).
        let bound = (plant.c1() * plant.b1()).norm();
        println!(
            "HPCS Ts {ts}: (B.9) tracking {:.3} %, H2 {h2:.6} >= |Cg1 Bg1d| {bound:.6}",
            100.0 * tracking
        );
        assert!(tracking <= 0.04, "thesis: within 4 %; got {tracking}");
        assert!(close(v.test_tracking_error.unwrap(), tracking, 1e-9));
        assert!(close(v.h2_norm.unwrap(), h2, 1e-6));
        assert!(h2 >= bound * (1.0 - 1e-9) && close(v.h2_lower_bound.unwrap(), bound, 1e-9));
        assert_eq!(s.file.meta.plant_hash, c.plant_hash());
    }
    // Methods that design the EHA are refused for the HPCS, naming the method.
    let e = synthesise(&target, Method::HinfCcl, &Options::default()).unwrap_err();
    assert!(
        e.to_string().contains("hinf-ccl") && e.to_string().contains("h2"),
        "{e}"
    );
}

#[test]
fn sliding_surfaces_agree_with_the_regular_form_eigenvalues() {
    let (config, target) = eha();
    let p = config.eha_params();
    for method in [
        Method::RsmcTheorem1,
        Method::RsmcDecay,
        Method::RsmcThesis,
        Method::SmcLqr,
    ] {
        for euler in [false, true] {
            let options = Options {
                euler,
                ..Options::default()
            };
            let s = synthesise(&target, method, &options).unwrap();
            let (c, wang) = match &s.file.gains {
                Gains::Rsmc(c) => (c, false),
                Gains::WangSmc(c) => (c, true),
                other => panic!("{other:?}"),
            };
            assert_eq!(wang, method == Method::SmcLqr);
            let model = if euler {
                DesignModel::Euler
            } else {
                DesignModel::Zoh
            };
            let rf =
                RegularForm::of(&PlantModel::new(&p, config.period(), model).unwrap()).unwrap();
            let eig = sliding_eigenvalues(&rf, &RowVector2::from(c.surface)).unwrap();
            let rho = eig.iter().map(|z| z.norm()).fold(0.0, f64::max);
            let v = &s.file.meta.verified;
            assert!(close(v.spectral_radius.unwrap(), rho, 1e-9), "{method:?}");
            assert!(rho < 1.0, "{method:?}: sliding dynamics not Schur");
            if method == Method::RsmcDecay {
                assert!(v.robust_spectral_radius.unwrap() <= options.radius * (1.0 + 1e-6));
            }
            if method == Method::RsmcThesis && euler {
                // The thesis's quoted eigenvalues on its (Euler, J = I) model.
                let mut m: Vec<f64> = eig.iter().map(|z| z.norm()).collect();
                m.sort_by(f64::total_cmp);
                assert!(
                    (m[1] - 0.99148).abs() < 5e-5 && (m[0] - 0.83822).abs() < 5e-5,
                    "{m:?}"
                );
            }
        }
    }
}

#[test]
fn bad_requests_are_errors_that_name_the_problem() {
    let (_, target) = eha();
    let impossible = Options {
        radius: 0.0,
        ..Options::default()
    };
    let e = synthesise(&target, Method::RsmcDecay, &impossible).unwrap_err();
    assert!(e.to_string().contains("rsmc-decay"), "{e}");
    let e = synthesise(
        &target,
        Method::ZnPi,
        &Options {
            euler: true,
            ..Options::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("--euler"), "{e}");
    // A plant file with a non-finite parameter is refused at load, naming the field.
    let text = eha_test_support::shipped_toml_replacing("mass = 20.0", "mass = nan");
    let e = Target::from_toml_str(&text, "rig.toml").unwrap_err();
    assert_eq!(e.field(), Some("plant.mass"), "{e}");
}

/// Largest relative difference between two gains tables' numbers (same keys required).
fn gains_difference(a: &toml::Value, b: &toml::Value) -> f64 {
    match (a, b) {
        (toml::Value::Float(x), toml::Value::Float(y)) => {
            (x - y).abs() / x.abs().max(y.abs()).max(1e-300)
        }
        (toml::Value::Array(x), toml::Value::Array(y)) => {
            assert_eq!(x.len(), y.len());
            x.iter()
                .zip(y)
                .map(|(x, y)| gains_difference(x, y))
                .fold(0.0, f64::max)
        }
        (toml::Value::Table(x), toml::Value::Table(y)) => {
            assert_eq!(x.keys().collect::<Vec<_>>(), y.keys().collect::<Vec<_>>());
            x.iter()
                .map(|(k, v)| gains_difference(v, &y[k]))
                .fold(0.0, f64::max)
        }
        (x, y) => {
            assert_eq!(x, y);
            0.0
        }
    }
}

/// What a fresh synthesis must reproduce of a shipped file (issue 9: reproducibility is about
/// verified properties, not bits). The CCL, the nonsmooth search and the LMI feasibility
/// problems have many answers, and on another CPU's BLAS kernels the solver may stop at
/// another one; what a user relies on is the verified figure.
#[derive(Debug, Clone, Copy)]
enum Reproduce {
    /// A unique answer (Ziegler-Nichols by eigenvalues, the DARE, the thesis's fixed surface):
    /// the gains themselves, to 1e-6.
    Exactly,
    /// A verified norm within 1 % of (or below) the shipped one, and stabilising.
    Norm,
    /// Stabilising sliding dynamics, robustly, and inside the radius the method was asked for.
    SlidingRadius,
}

fn reproduce(method: Method) -> Reproduce {
    match method {
        Method::ZnPi | Method::ZnPid | Method::RsmcThesis | Method::SmcLqr => Reproduce::Exactly,
        Method::HinfNonsmooth | Method::HinfCcl | Method::H2 => Reproduce::Norm,
        Method::RsmcTheorem1 | Method::RsmcDecay => Reproduce::SlidingRadius,
    }
}

#[test]
fn shipped_gains_are_what_the_tool_writes_for_the_shipped_configs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/shipped/gains");
    let targets = [
        (eha().1, "eha"),
        (Target::Hpcs(HpcsConfig::embedded_default()), "hpcs"),
    ];
    for (target, name) in targets {
        for method in target.methods() {
            let path = dir.join(format!("{name}-{}.toml", method.name()));
            let at = path.display();
            let shipped = GainsFile::load(&path)
                .unwrap_or_else(|e| panic!("{e} (run scripts/synth-shipped)"));
            let fresh = synthesise(&target, *method, &Options::default())
                .unwrap()
                .file;
            assert_eq!(shipped.meta.plant_hash, fresh.meta.plant_hash, "{at}");
            assert_eq!(shipped.meta.method, fresh.meta.method);
            let (s, f) = (&shipped.meta.verified, &fresh.meta.verified);
            match reproduce(*method) {
                Reproduce::Exactly => {
                    let to_value = |g: &Gains| toml::Value::try_from(g).unwrap();
                    let diff = gains_difference(&to_value(&shipped.gains), &to_value(&fresh.gains));
                    assert!(
                        diff < 1e-6,
                        "{at}: gains differ by {diff:e} from a fresh synthesis (run scripts/synth-shipped)"
                    );
                }
                Reproduce::Norm => {
                    let norm = |v: &eha_config::Verified| v.hinf_norm.or(v.h2_norm).unwrap();
                    assert!(
                        norm(f) <= 1.01 * norm(s),
                        "{at}: fresh verified norm {} vs shipped {}",
                        norm(f),
                        norm(s)
                    );
                    assert!(f.spectral_radius.unwrap() < 1.0, "{at}: {f:?}");
                }
                Reproduce::SlidingRadius => {
                    let required = shipped
                        .meta
                        .weights
                        .get("radius")
                        .and_then(|r| r.as_float())
                        .unwrap_or(1.0);
                    let robust = f.robust_spectral_radius.unwrap();
                    assert!(
                        f.spectral_radius.unwrap() <= robust && robust <= required.min(1.0),
                        "{at}: fresh {f:?}, required radius {required}"
                    );
                }
            }
        }
    }
    // ehad loads them: the hash matches the shipped rig configuration.
    let mut config = Config::embedded_default();
    for method in Method::EHA {
        let path = dir.join(format!("eha-{}.toml", method.name()));
        let file = GainsFile::load(&path).unwrap();
        config
            .apply_gains(&file, &path.display().to_string())
            .unwrap();
    }
}
