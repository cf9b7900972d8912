//! H2 model-reference designs of Appendix B (HPCS at Ts = 0.03 s and 0.003 s) and of the EHA,
//! with their verified figures and wall times.
//!
//! `cargo run --release -p eha-synth --example h2`
//!
//! Tracking error: `max |y - yr| / max |yr|` over 6 s of the input (B.9).

use std::time::{Duration, Instant};

use eha_control::EhaParams;
use eha_control::analysis::{GeneralisedPlant, simulate};
use eha_control::model::hpcs::{TS_APPENDIX_B, TS_CHAPTER_3, generalised_zoh, simulate_test_input};
use eha_synth::h2::{
    EhaDesignModel, EhaH2Plant, H2Design, H2Settings, SynthError, eha_generalised_zoh,
    h2_model_reference,
};
use nalgebra::DMatrix;

/// Repetitions for the timing (median reported).
const REPEATS: usize = 15;

fn timed(plant: &GeneralisedPlant, s: &H2Settings) -> Result<(H2Design, Duration), SynthError> {
    let mut times = Vec::with_capacity(REPEATS);
    let mut last = None;
    for _ in 0..REPEATS {
        let t = Instant::now();
        last = Some(h2_model_reference(plant, s)?);
        times.push(t.elapsed());
    }
    times.sort();
    Ok((last.expect("REPEATS > 0"), times[REPEATS / 2]))
}

fn report(name: &str, d: &H2Design, median: Duration) {
    let solves: Vec<String> = d
        .optimum_solver
        .iter()
        .chain(std::iter::once(&d.solver))
        .map(|r| {
            format!(
                "{:?} in {} it, clarabel {:.1} ms",
                r.status,
                r.iterations,
                r.solver_time.as_secs_f64() * 1e3
            )
        })
        .collect();
    println!("{name}");
    println!(
        "  H2: bound {:.6e}  optimum {:.6e}  verified {:.6e}  lower bound {:.6e}",
        d.h2_bound, d.h2_optimum, d.h2_verified, d.lower_bound
    );
    println!(
        "  spectral radius {:.7} (pole radius {:.7}), cond(S - YX) {:.2e}",
        d.spectral_radius, d.pole_radius, d.coupling_condition
    );
    println!("  solves: {}", solves.join("; "));
    let tols: Vec<String> = d
        .locate_attempts
        .iter()
        .map(|a| match &a.failure {
            None => format!("{:.0e} ok", a.tol),
            Some(e) => format!("{:.0e} failed ({e})", a.tol),
        })
        .collect();
    if !tols.is_empty() {
        println!("  optimum located with tol: {}", tols.join(", "));
    }
    println!(
        "  LMI layer total (assembly + solve + check): {:.1} ms",
        d.optimum_solver
            .iter()
            .chain(std::iter::once(&d.solver))
            .map(|r| r.total_time.as_secs_f64() * 1e3)
            .sum::<f64>()
    );
    println!(
        "  design time (median of {REPEATS}): {:.1} ms",
        median.as_secs_f64() * 1e3
    );
}

fn hpcs(ts: f64, label: &str, s: &H2Settings) -> Result<(), SynthError> {
    let plant = generalised_zoh(ts)?;
    let (d, t) = timed(&plant, s)?;
    report(&format!("HPCS Ts = {ts} s, {label}"), &d, t);
    let trace = simulate_test_input(&plant, &d.controller()?, 6.0)?;
    let umax = trace.u.iter().fold(0.0_f64, |a, u| a.max(u.abs()));
    println!(
        "  (B.9): max|y - yr| / max|yr| = {:.4} % (max|y - yr| = {:.4e} V), max|u| = {umax:.4} V",
        100.0 * trace.relative_tracking_error(),
        trace.max_tracking_error()
    );
    Ok(())
}

fn eha(model: EhaDesignModel) -> Result<(), SynthError> {
    let params = EhaParams::THESIS;
    let spec = EhaH2Plant {
        model,
        ..EhaH2Plant::matched_to_pump(&params, 0.01, 0.001)?
    };
    let plant = eha_generalised_zoh(&params, &spec)?;
    let s = H2Settings {
        decay_rate: Some(5.0),
        ..H2Settings::default()
    };
    let (d, t) = timed(&plant, &s)?;
    report(
        &format!(
            "EHA {model:?}, Ts = 1 ms, reference pole {:.2} rad/s, rho = {} m/V, decay 5/s",
            spec.reference_bandwidth, spec.control_weight
        ),
        &d,
        t,
    );
    let n = 1000;
    let tr = simulate(&plant, &d.controller()?, &DMatrix::from_element(1, n, 0.01))?;
    let peak = (2..n).map(|k| tr.e2[(0, k)].abs()).fold(0.0, f64::max);
    let umax = tr.u.iter().fold(0.0_f64, |a, u| a.max(u.abs()));
    println!(
        "  0.01 m step (linear model): max|xr - x| = {:.3} mm, |xr - x| at 1 s = {:.1e} m, max|u| = {umax:.2} V",
        peak * 1e3,
        tr.e2[(0, n - 1)].abs()
    );
    Ok(())
}

fn main() -> Result<(), SynthError> {
    let default = H2Settings::default();
    let printed = H2Settings {
        back_off: None,
        ..H2Settings::default()
    };
    let damped = H2Settings {
        decay_rate: Some(0.5),
        ..H2Settings::default()
    };
    for ts in [TS_APPENDIX_B, TS_CHAPTER_3] {
        hpcs(ts, "default (1 % back-off)", &default)?;
        hpcs(ts, "optimum itself (no back-off)", &printed)?;
        hpcs(ts, "decay rate 0.5/s", &damped)?;
    }
    eha(EhaDesignModel::AppendixC)?;
    eha(EhaDesignModel::AppendixD)?;
    Ok(())
}
