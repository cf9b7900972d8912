//! H-inf PI plus feedforward design (thesis Appendix C) by both methods, with figures and
//! wall times: `cargo run --release -p eha-synth --example hinf [-- --log]`.
//! `--log` prints the CCL iteration log; `--relaxation` also runs CCL from the LMI layer's
//! own starting point.

use std::time::Instant;

use eha_control::EhaParams;
use eha_control::model::nonlinear_d::Discretisation;
use eha_synth::hinf::ccl_design::CclStart;
use eha_synth::hinf::{
    CclDesignSettings, HinfDesign, HinfError, HinfLog, HinfProblem, HinfWeights, NonsmoothSettings,
    THESIS_K, hinf_pi_ff_ccl, hinf_pi_ff_nonsmooth,
};

fn main() -> Result<(), HinfError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let show_log = args.iter().any(|a| a == "--log");
    let weights = HinfWeights::default();
    let problem = HinfProblem::thesis_zoh()?;
    println!("model: exact ZOH of Appendix C at 1 ms; weights {weights:?}");

    let thesis = problem.verify(THESIS_K)?;
    println!(
        "thesis K {THESIS_K:?}: |T|inf = {:.6} (sweep {:.6}) at {:.1} rad/s, spectral radius {:.6}",
        thesis.gamma_hamiltonian, thesis.gamma_sweep, thesis.peak_frequency, thesis.spectral_radius
    );
    let euler = HinfProblem::appendix_c(
        &EhaParams::THESIS,
        1e-3,
        Discretisation::PrintedEuler,
        weights,
    )?;
    println!(
        "thesis K on the printed Euler model: spectral radius {:.6}",
        euler.spectral_radius(THESIS_K)?
    );
    match hinf_pi_ff_nonsmooth(&euler, &NonsmoothSettings::default()) {
        Ok(d) => println!("printed Euler model: {:?}", d.k),
        Err(e) => println!("printed Euler model: {e}"),
    }
    let zn = problem.ziegler_nichols_start()?;
    println!(
        "Ziegler-Nichols PI {zn:?}: |T|inf = {:.6}",
        problem.verify(zn)?.gamma_hamiltonian
    );

    let started = Instant::now();
    let nonsmooth = hinf_pi_ff_nonsmooth(&problem, &NonsmoothSettings::default())?;
    report("nonsmooth BFGS", &nonsmooth);
    if let HinfLog::Nonsmooth(log) = &nonsmooth.log {
        for run in &log.runs {
            println!(
                "    from {} {:?} ({:.4}): {:?} -> {:.6}, {} iterations, {} evaluations, {:?}",
                run.origin,
                run.start,
                run.start_gamma,
                run.k,
                run.gamma_verified,
                run.iterations,
                run.evaluations,
                run.stop
            );
        }
    }
    let ccl = hinf_pi_ff_ccl(&problem, &CclDesignSettings::default())?;
    report("CCL from the best gain", &ccl);
    print_ccl(&ccl, show_log);
    println!("both designs: {:?}", started.elapsed());

    if args.iter().any(|a| a == "--relaxation") {
        let settings = CclDesignSettings {
            start_point: CclStart::Relaxation,
            ..CclDesignSettings::default()
        };
        let d = hinf_pi_ff_ccl(&problem, &settings)?;
        report("CCL from the relaxation (LMI layer's ccl)", &d);
        print_ccl(&d, show_log);
    }
    Ok(())
}

fn report(name: &str, d: &HinfDesign) {
    println!(
        "{name}: K = [{:.4} {:.6} {:.4}], |T|inf = {:.6} (sweep {:.6}, method {:?}), spectral \
         radius {:.6}, from {:?} ({:.4}), {} iterations, {:?}",
        d.k[0],
        d.k[1],
        d.k[2],
        d.gamma_verified,
        d.verification.gamma_sweep,
        d.gamma_solver,
        d.spectral_radius,
        d.start,
        d.start_gamma,
        d.iterations,
        d.elapsed
    );
}

fn print_ccl(d: &HinfDesign, show_log: bool) {
    let HinfLog::Ccl(log) = &d.log else { return };
    let times: Vec<f64> = log
        .outer
        .iter()
        .flat_map(|o| o.steps.iter())
        .filter(|s| s.solver_iterations > 0)
        .map(|s| s.solve_time.as_secs_f64() * 1e3)
        .collect();
    if !times.is_empty() {
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        let max = times.iter().copied().fold(0.0, f64::max);
        println!(
            "    {} SDPs, {} gammas; SDP {mean:.1} ms mean, {max:.1} ms max",
            log.sdp_solves,
            log.outer.len()
        );
    }
    for o in &log.outer {
        println!(
            "    gamma {:.5}: {:?} after {} CCL iterations{}",
            o.gamma,
            o.stop,
            o.steps.len().saturating_sub(1),
            o.accepted
                .map(|(_, g)| format!(", accepted |T|inf = {g:.5}"))
                .unwrap_or_default()
        );
        if show_log {
            for s in &o.steps {
                println!(
                    "        {:>2} objective {:?} trace gap {:.3e} {:?} ({} solver iterations, {:?})",
                    s.iteration,
                    s.objective,
                    s.trace_gap,
                    s.status,
                    s.solver_iterations,
                    s.solve_time
                );
            }
        }
    }
}
