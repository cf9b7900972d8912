//! `eha-bench compare`: the thesis's Chapter 4 comparison through the real daemon and simulator.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use eha_bench::{Binaries, CompareOptions, FreqPlan, Status, compare};
use eha_config::Config;

/// Benchmarks of the eha controllers.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Every controller in every scenario (Ch. 4 and App. D), through ehad and eha-sim in
    /// lockstep; writes report.md, summary.json and SVG figures.
    Compare(CompareArgs),
}

#[derive(Debug, clap::Args)]
struct CompareArgs {
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "bench-out")]
    out: PathBuf,
    /// The reduced set for CI: a shorter frequency sweep (8 frequencies, 10..600 rad/s).
    #[arg(long)]
    quick: bool,
    /// Controllers to run, by label (default: all): hinf_pi_ff, pid, h2, rsmc, wang_smc and
    /// the NAMEs of --gains.
    #[arg(long, value_name = "A,B,..", value_delimiter = ',')]
    controllers: Option<Vec<String>>,
    /// Scenarios to run (default: all): quasi_step, sine, d4, d4_drift, d4_noise, freq.
    #[arg(long, value_name = "A,B,..", value_delimiter = ',')]
    scenarios: Option<Vec<String>>,
    /// An extra controller from a gains file written by eha-synth, labelled NAME (repeatable).
    #[arg(long, value_name = "NAME=FILE")]
    gains: Vec<String>,
    /// Rig configuration every run starts from. Default: the built-in simulated rig.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The ehad binary. Default: next to eha-bench.
    #[arg(long, value_name = "PATH")]
    ehad: Option<PathBuf>,
    /// The eha-sim binary. Default: next to eha-bench.
    #[arg(long, value_name = "PATH")]
    sim_bin: Option<PathBuf>,
    /// Runs at a time. Default: the number of CPUs.
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Half-width of the uniform sensor noise of the d4_noise scenario [um].
    #[arg(long, value_name = "UM", default_value_t = eha_bench::DEFAULT_NOISE_M * 1e6)]
    noise_um: f64,
}

fn options(a: CompareArgs) -> Result<CompareOptions, String> {
    let base = match &a.config {
        Some(p) => Config::load(p).map_err(|e| e.to_string())?,
        None => Config::embedded_default(),
    };
    let found = Binaries::next_to_current_exe();
    let bins = Binaries {
        ehad: a.ehad.unwrap_or(found.ehad),
        sim: a.sim_bin.unwrap_or(found.sim),
    };
    if !(a.noise_um.is_finite() && a.noise_um > 0.0 && a.noise_um <= 1000.0) {
        return Err(format!(
            "--noise-um {}: expected a half-width in (0, 1000] um",
            a.noise_um
        ));
    }
    let parallel = match a.jobs {
        Some(0) => return Err("--jobs 0: expected at least 1".into()),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    Ok(CompareOptions {
        out_dir: a.out,
        base,
        plan: if a.quick {
            FreqPlan::quick()
        } else {
            FreqPlan::full()
        },
        noise_m: a.noise_um * 1e-6,
        scenarios: a.scenarios,
        controllers: a.controllers,
        gains: a.gains,
        bins,
        parallel,
        progress: true,
        quick: a.quick,
    })
}

fn main() -> ExitCode {
    let Cmd::Compare(args) = Cli::parse().command;
    let opts = match options(args) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("eha-bench: {e}");
            return ExitCode::from(2);
        }
    };
    let c = match compare(&opts) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("eha-bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    for s in &c.scenarios {
        let cells: Vec<String> = s
            .rows
            .iter()
            .map(|r| match (&r.status, &r.frequency, r.rms()) {
                (_, Some(f), _) => format!("{} bw {}", r.label, f.bandwidth),
                (Status::Ok | Status::Fault, None, Some(rms)) => {
                    format!("{} {:.4} mm", r.label, rms * 1e3)
                }
                (Status::Skipped, ..) => format!("{} skipped", r.label),
                _ => format!("{} FAILED", r.label),
            })
            .collect();
        println!("{:<11} {}", s.id, cells.join(", "));
    }
    let failed = c
        .scenarios
        .iter()
        .flat_map(|s| &s.rows)
        .filter(|r| r.status == Status::Failed)
        .count();
    println!(
        "{} runs ({failed} failed), {:.1} simulated s, wall time {:.1} s",
        c.runs, c.simulated_s, c.wall_time_s
    );
    println!("report: {}", opts.out_dir.join("report.md").display());
    ExitCode::SUCCESS
}
