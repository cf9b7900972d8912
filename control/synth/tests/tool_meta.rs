//! What the gains files of `zn-pid`, `smc-lqr` and `rsmc-theorem1` record in `[meta]`, each
//! figure recomputed here by another route than the tool's: a simulation of the PID controller
//! itself, a Riccati iteration, closed-form 2x2 eigenvalues. Plus the gains-file round trip.

use eha_config::{Config, Gains, GainsFile};
use eha_control::controller::{Pid, PidGains};
use eha_control::model::design::appendix_c_zoh;
use eha_control::testing::regulate;
use eha_synth::smc::{DesignModel, PlantModel, RegularForm};
use eha_synth::tool::{Method, Options, Target, synthesise};
use nalgebra::{Matrix2, RowVector2, Vector2};

fn eha() -> (Config, Target) {
    let c = Config::embedded_default();
    (c.clone(), Target::Eha(Box::new(c)))
}

/// The file survives writing and reading back unchanged.
fn round_trip(file: &GainsFile) -> GainsFile {
    let text = file.to_toml_string();
    let back = GainsFile::from_toml_str(&text, "round trip").unwrap();
    assert_eq!(&back, file, "{text}");
    back
}

/// Spectral radius of the small-signal PID loop estimated from a simulation of the controller
/// (eha-control's `Pid`) on the exact ZOH model: the decay of the peak |y| over successive
/// windows, far from the limits. Independent of any closed-loop matrix or eigenvalue routine.
fn simulated_decay(gains: PidGains, ts: f64) -> f64 {
    let m = appendix_c_zoh(&eha_control::EhaParams::THESIS, ts).unwrap();
    let mut pid = Pid::new(gains, ts, 1e12).unwrap();
    const WINDOW: usize = 200;
    const WINDOWS: usize = 20;
    let mut peaks = [0.0_f64; WINDOWS];
    let x0 = nalgebra::Vector3::new(1e-3, 0.0, 0.0);
    regulate(&mut pid, &m, x0, WINDOW * WINDOWS, |tick| {
        let peak = &mut peaks[tick.k / WINDOW];
        *peak = peak.max(tick.y.abs());
    });
    // Skip the first windows (faster modes still present); per-sample ratio of the peaks.
    let (a, b) = (peaks[5], peaks[WINDOWS - 1]);
    (b / a).powf(1.0 / ((WINDOWS - 1 - 5) * WINDOW) as f64)
}

#[test]
fn zn_pid_file_records_a_spectral_radius_that_a_simulation_of_the_pid_confirms() {
    let (config, target) = eha();
    let s = synthesise(&target, Method::ZnPid, &Options::default()).unwrap();
    let file = round_trip(&s.file);
    let rho = file
        .meta
        .verified
        .spectral_radius
        .expect("zn-pid records its closed-loop spectral radius");
    let Gains::Pid(g) = &file.gains else {
        panic!("{:?}", file.gains)
    };
    let gains = PidGains {
        kp: g.kp,
        ki: g.ki,
        kd: g.kd,
        derivative_filter_hz: g.derivative_filter_hz,
    };
    let sim = simulated_decay(gains, config.period());
    println!("zn-pid: file spectral radius {rho:.6}, simulated decay {sim:.6} per sample");
    assert!(rho < 1.0, "Z-N PID closed loop not stable: {rho}");
    assert!((sim - rho).abs() < 2e-4, "file {rho} vs simulated {sim}");
    // The ultimate gain and period are recorded as before.
    assert!(file.meta.weights["ku"].as_float().unwrap() > 0.0);
    assert!(file.meta.weights["tu"].as_float().unwrap() > 0.0);
}

#[test]
fn smc_lqr_file_records_the_q_and_r_its_surface_is_optimal_for() {
    let (config, target) = eha();
    let s = synthesise(&target, Method::SmcLqr, &Options::default()).unwrap();
    let file = round_trip(&s.file);
    let w = &file.meta.weights;
    let q_rows = w["lqr_q"].as_array().expect("lqr_q: Q by rows");
    let q = Matrix2::from_fn(|i, j| q_rows[i].as_array().unwrap()[j].as_float().unwrap());
    let r = w["lqr_r"].as_float().unwrap();
    // Q = diag(1378.1^2, 170.3^2 - 2 * 1378.1), r = 1 (the thesis-matched weights).
    assert_eq!(q[(0, 0)], 1378.1 * 1378.1);
    assert_eq!(q[(1, 1)], 170.3 * 170.3 - 2.0 * 1378.1);
    assert_eq!((q[(0, 1)], q[(1, 0)], r), (0.0, 0.0, 1.0));
    // The reaching law's q is still there under its own name.
    assert_eq!(w["q"].as_float(), Some(100.0));
    // Riccati difference iteration on (A11, A12) with the recorded Q, r gives the surface.
    let plant = PlantModel::new(&config.eha_params(), config.period(), DesignModel::Zoh).unwrap();
    let rf = RegularForm::of(&plant).unwrap();
    let (a, b) = (rf.a11, rf.a12);
    let mut p = q;
    let mut k = RowVector2::zeros();
    for _ in 0..200_000 {
        let s = r + (b.transpose() * p * b)[0];
        k = (b.transpose() * p * a) / s;
        let next = q + a.transpose() * p * a - a.transpose() * p * b * k;
        let done = (next - p).abs().max() <= 1e-13 * p.abs().max();
        p = (next + next.transpose()) * 0.5;
        if done {
            break;
        }
    }
    let Gains::WangSmc(c) = &file.gains else {
        panic!("{:?}", file.gains)
    };
    for i in 0..2 {
        assert!(
            (k[i] - c.surface[i]).abs() <= 1e-6 * c.surface[i].abs(),
            "Riccati {k} vs file {:?}",
            c.surface
        );
    }
}

/// Eigenvalue moduli of a real 2x2 matrix from its trace and determinant.
fn moduli(m: &Matrix2<f64>) -> [f64; 2] {
    let (tr, det) = (m.trace(), m.determinant());
    let disc = tr * tr - 4.0 * det;
    if disc >= 0.0 {
        let s = disc.sqrt();
        [((tr + s) / 2.0).abs(), ((tr - s) / 2.0).abs()]
    } else {
        [det.sqrt(); 2]
    }
}

/// The thesis's surface C = [1378.1 170.3] (D.40) has its slow sliding pole at about
/// c1/c2 = 8.1 /s (exactly -8.5 /s for s^2 + 170.3 s + 1378.1: a 118 ms time constant). A
/// surface that positions the rig at least as fast asks a sliding time constant of at most
/// 0.1 s, i.e. every sliding eigenvalue inside |z| <= exp(-Ts / 0.1 s) = 0.99005 at 1 ms.
/// Theorem 1 as printed returned 0.999986 (72 s).
#[test]
fn theorem1_surface_has_a_sliding_time_constant_of_at_most_100_ms() {
    let (config, target) = eha();
    let ts = config.period();
    for euler in [false, true] {
        let options = Options {
            euler,
            ..Options::default()
        };
        let s = synthesise(&target, Method::RsmcTheorem1, &options).unwrap();
        let file = round_trip(&s.file);
        let w = &file.meta.weights;
        assert_eq!(w["time_constant"].as_float(), Some(0.1));
        let rho = (-ts / 0.1_f64).exp();
        assert!((w["radius"].as_float().unwrap() - rho).abs() < 1e-15);
        let Gains::Rsmc(c) = &file.gains else {
            panic!("{:?}", file.gains)
        };
        let model = if euler {
            DesignModel::Euler
        } else {
            DesignModel::Zoh
        };
        let rf =
            RegularForm::of(&PlantModel::new(&config.eha_params(), ts, model).unwrap()).unwrap();
        let c = RowVector2::from(c.surface);
        // Nominal and every sampled |D| <= 1, by the closed-form 2x2 eigenvalues.
        let mut worst = 0.0_f64;
        for d in (0..=40).map(|i| -1.0 + 0.05 * f64::from(i)) {
            let acl = rf.a11 - rf.a12 * c + rf.u2_g * (d * (rf.h1_u2 - c * rf.h1_u1));
            worst = moduli(&acl).into_iter().fold(worst, f64::max);
        }
        let tau = -ts / worst.ln();
        println!(
            "rsmc-theorem1 ({}): C = [{:.3} {:.3}], slowest sliding eigenvalue {worst:.6}, time constant {tau:.4} s",
            if euler { "euler" } else { "zoh" },
            c[0],
            c[1]
        );
        assert!(
            worst <= rho + 1e-6,
            "sliding eigenvalue {worst} outside {rho}"
        );
        assert!(tau <= 0.1 + 1e-4, "time constant {tau} s");
        let v = &file.meta.verified;
        assert!((v.robust_spectral_radius.unwrap() - worst).abs() < 1e-6);
        // The per-sample gain bound the file records holds (|[c1 Ts^2, c2 Ts]| = 0.17 for D.40).
        let max_gain = w["max_gain"].as_float().unwrap();
        let gain = Vector2::new(c[0] * ts * ts, c[1] * ts).norm();
        assert!(
            gain <= max_gain * (1.0 + 1e-6),
            "per-sample gain {gain} > {max_gain}"
        );
    }
}
