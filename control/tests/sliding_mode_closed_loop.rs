//! The run-time sliding-mode law in closed loop with the truth plant (docs/plant.md §3, RK4 with
//! 20 sub-steps) and the EKF, run as the daemon's loop runs it: 1 kHz, encoder quantised to
//! 0.1 um, EKF update with the previous command, command clamped to +/-10 V, error
//! `e = r - x_true` at every sample (docs/plant.md §7).
//!
//! `cargo test -p eha-control --test sliding_mode_closed_loop -- --nocapture` prints the
//! figures of every variant.

use eha_control::EhaParams;
use eha_control::controller::{
    ControlInput, Controller, HinfPiFf, HinfPiFfGains, SlidingMode, SlidingModeSettings,
    SlidingUncertainty,
};
use eha_control::estimator::{Ekf, EkfConfig};
use eha_control::metrics::TrackingMetrics;
use eha_control::model::{FrictionDrift, TruthConfig, TruthPlant};
use eha_control::reference::Reference;

const TS: f64 = 1e-3;
const RESOLUTION: f64 = 1e-7;
const MAX_VOLTS: f64 = 10.0;

/// The thesis's experimental "2-norm" of its RSMC on the 0.02 m D.4 reference, which behaves
/// like an RMS (docs/plant.md §7).
const THESIS_D4_RMS: f64 = 1.2e-3;

/// The LQR surface of the Wang 2008-style baseline (eha-synth --method smc-lqr, ZOH model,
/// as shipped in config/shipped/sim.toml).
const WANG_SURFACE: [f64; 2] = [1265.05, 156.316];

fn run(
    ctrl: &mut dyn Controller,
    reference: &Reference,
    seconds: f64,
    drift: FrictionDrift,
) -> TrackingMetrics {
    let params = EhaParams::THESIS;
    let mut plant = TruthPlant::new(TruthConfig {
        drift,
        ..TruthConfig::default()
    })
    .unwrap();
    let mut ekf = Ekf::new(params, EkfConfig::for_encoder(RESOLUTION, TS), 0.0).unwrap();
    let mut metrics = TrackingMetrics::new();
    let mut u_prev = 0.0;
    let n = (seconds / TS).round() as u64;
    for k in 0..n {
        let t = k as f64 * TS;
        let x_true = plant.state().x;
        let y = (x_true / RESOLUTION).round() * RESOLUTION;
        let estimate = ekf.step(y, u_prev);
        let reference_now = reference.at(t);
        let input = ControlInput {
            t,
            reference: reference_now,
            reference_next: reference.at(t + TS),
            measured: y,
            estimate,
            u_prev,
        };
        let u_raw = ctrl.step(&input);
        assert!(u_raw.is_finite(), "{} at t = {t}: {u_raw}", ctrl.name());
        let u = u_raw.clamp(-MAX_VOLTS, MAX_VOLTS);
        metrics.push(reference_now.r - x_true, u_raw, u, u_raw.abs() >= MAX_VOLTS);
        plant.step(u, TS);
        u_prev = u;
    }
    metrics
}

fn sliding(
    name: &'static str,
    surface: [f64; 2],
    ff: bool,
    unc: SlidingUncertainty,
) -> SlidingMode {
    let settings = SlidingModeSettings {
        surface,
        feedforward: ff,
        uncertainty: unc,
        ..SlidingModeSettings::THESIS_RSMC
    };
    SlidingMode::new(name, &EhaParams::THESIS, TS, settings).unwrap()
}

fn rsmc() -> SlidingMode {
    sliding(
        "rsmc",
        SlidingModeSettings::THESIS_RSMC.surface,
        true,
        SlidingUncertainty::PerStep,
    )
}

fn thesis_pi_ff() -> HinfPiFf {
    HinfPiFf::new(HinfPiFfGains::THESIS).unwrap()
}

fn sine() -> Reference {
    Reference::sine(0.01, 1.0).unwrap()
}

fn d4() -> Reference {
    Reference::d4(0.2).unwrap()
}

fn report(label: &str, m: &TrackingMetrics) {
    println!(
        "{label:<44} RMS {:9.3e} m  max|e| {:9.3e} m  max|u| commanded {:5.2} V, applied {:5.2} V  saturated {:5.1} %",
        m.rms(),
        m.max_abs_error(),
        m.max_abs_commanded(),
        m.max_abs_applied(),
        100.0 * m.saturated_fraction()
    );
}

#[test]
fn rsmc_beats_the_thesis_pi_ff_on_the_sine() {
    // The thesis (Ch. 4) claims its RSMC tracks better than the H-inf PI+FF of Appendix C.
    let smc = run(&mut rsmc(), &sine(), 3.0, FrictionDrift::default());
    let pi = run(&mut thesis_pi_ff(), &sine(), 3.0, FrictionDrift::default());
    report("sine 10 mm 1 Hz, RSMC (ff, per step)", &smc);
    report("sine 10 mm 1 Hz, H-inf PI+FF (thesis K)", &pi);
    assert!(
        smc.rms() < pi.rms(),
        "RSMC {} vs PI+FF {}",
        smc.rms(),
        pi.rms()
    );
}

#[test]
fn rsmc_meets_the_thesis_figure_on_d4() {
    // 0.02 m D.4 peaks at 0.2 m/s, above the pump's 0.137 m/s: every controller saturates.
    let m = run(&mut rsmc(), &d4(), 1.0, FrictionDrift::default());
    report("D.4 0.02 m, RSMC (ff, per step)", &m);
    assert!(
        m.saturated_count() > 0,
        "D.4 at 0.02 m must saturate the pump"
    );
    assert!(
        m.rms() <= THESIS_D4_RMS,
        "RMS {} above the thesis's {THESIS_D4_RMS}",
        m.rms()
    );
}

#[test]
fn rsmc_beats_the_wang_baseline_on_d4() {
    // D.5: the thesis's RSMC (its surface, per-step bounds) improves the "2-norm" on the
    // 0.02 m D.4 reference over Wang 2008 (LQR surface, no uncertainty bounds).
    let ours = run(&mut rsmc(), &d4(), 1.0, FrictionDrift::thesis_ten_percent());
    let mut wang = sliding("wang_smc", WANG_SURFACE, true, SlidingUncertainty::None);
    let theirs = run(&mut wang, &d4(), 1.0, FrictionDrift::thesis_ten_percent());
    report("D.4 0.02 m, 10 % drift, RSMC", &ours);
    report("D.4 0.02 m, 10 % drift, Wang SMC", &theirs);
    assert!(
        ours.rms() < theirs.rms(),
        "{} vs {}",
        ours.rms(),
        theirs.rms()
    );
}

#[test]
fn figures_of_every_variant() {
    let variants = [
        ("ff", true, SlidingUncertainty::PerStep),
        ("ff", true, SlidingUncertainty::Envelope),
        ("ff", true, SlidingUncertainty::None),
        ("printed", false, SlidingUncertainty::PerStep),
        ("printed", false, SlidingUncertainty::Envelope),
        ("printed", false, SlidingUncertainty::None),
    ];
    for (plant_label, drift) in [
        ("nominal", FrictionDrift::default()),
        ("10 % drift", FrictionDrift::thesis_ten_percent()),
    ] {
        for (ref_label, reference, seconds) in [("D.4 0.02 m", d4(), 1.0), ("sine", sine(), 3.0)] {
            println!("--- {ref_label}, {plant_label} plant, {seconds} s");
            for (name, surface) in [
                ("rsmc", SlidingModeSettings::THESIS_RSMC.surface),
                ("wang_smc", WANG_SURFACE),
            ] {
                let mut rms = [0.0; 6];
                for (i, (ff_label, ff, unc)) in variants.into_iter().enumerate() {
                    let mut c = sliding(name, surface, ff, unc);
                    let m = run(&mut c, &reference, seconds, drift);
                    report(&format!("{name} {ff_label} {unc:?}"), &m);
                    rms[i] = m.rms();
                }
                // docs/thesis-inconsistencies.md §11: (D.26) as printed lacks the reference
                // feedforward; with the desired state at k+1 every variant tracks better.
                for i in 0..3 {
                    assert!(rms[i] < rms[i + 3], "{name} {ref_label}: {rms:?}");
                }
            }
            let m = run(&mut thesis_pi_ff(), &reference, seconds, drift);
            report("hinf_pi_ff (thesis K)", &m);
        }
    }
}
