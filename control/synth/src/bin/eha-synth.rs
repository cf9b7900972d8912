//! `eha-synth`: offline synthesis of the run-time controllers' gains from a rig (or HPCS
//! design) configuration. Writes gains files that `ehad --gains` loads; each records the plant
//! hash, the design model, the weights, the solver outcome and the closed-loop figures
//! verified independently (see `eha_synth::tool`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use eha_synth::tool::{Method, Options, Synthesis, Target, synthesise};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum MethodArg {
    /// H-inf PI+FF (C.10) as static output feedback, by nonsmooth descent on the verified norm.
    HinfNonsmooth,
    /// H-inf PI+FF by cone complementarity linearisation of (C.15)-(C.17), as the thesis does.
    HinfCcl,
    /// Ziegler-Nichols PI (ultimate gain and period on the exact ZOH model), run as PI+FF.
    ZnPi,
    /// Ziegler-Nichols PID.
    ZnPid,
    /// H2 model-reference dynamic output feedback (B.5)-(B.8) (EHA or HPCS).
    H2,
    /// Robust sliding surface by Theorem 1 (D.18)-(D.19) via CCL, for the RSMC.
    RsmcTheorem1,
    /// Robust sliding surface with the sliding eigenvalues inside --radius, for the RSMC.
    RsmcDecay,
    /// The thesis's surface C = [1378.1 170.3], verified, for the RSMC.
    RsmcThesis,
    /// Wang 2008-style LQR surface, for the Wang SMC baseline.
    SmcLqr,
    /// Every method that applies to the configuration, into --out-dir.
    All,
}

impl MethodArg {
    fn method(self) -> Option<Method> {
        Some(match self {
            MethodArg::HinfNonsmooth => Method::HinfNonsmooth,
            MethodArg::HinfCcl => Method::HinfCcl,
            MethodArg::ZnPi => Method::ZnPi,
            MethodArg::ZnPid => Method::ZnPid,
            MethodArg::H2 => Method::H2,
            MethodArg::RsmcTheorem1 => Method::RsmcTheorem1,
            MethodArg::RsmcDecay => Method::RsmcDecay,
            MethodArg::RsmcThesis => Method::RsmcThesis,
            MethodArg::SmcLqr => Method::SmcLqr,
            MethodArg::All => return None,
        })
    }
}

/// Offline synthesis of eha controller gains.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// Rig configuration, or an HPCS design configuration (a file with an [hpcs] table).
    /// Default: the built-in simulated EHA rig.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    #[arg(long, value_enum)]
    method: MethodArg,
    /// Where to write the gains file (one method).
    #[arg(long, value_name = "FILE", required_unless_present = "out_dir")]
    out: Option<PathBuf>,
    /// Directory for `--method all`: writes <target>-<method>.toml for each method.
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    out_dir: Option<PathBuf>,
    /// Design on the printed forward-Euler model instead of the exact ZOH one (H-inf, SMC).
    #[arg(long)]
    euler: bool,
    /// rsmc-decay: radius for the sliding eigenvalues (per period), in (0, 1).
    #[arg(long, default_value_t = Options::default().radius)]
    radius: f64,
    /// h2: closed-loop decay rate [1/s] (default: 5 for the EHA, none for the HPCS).
    #[arg(long, value_name = "PER_S")]
    decay_rate: Option<f64>,
    /// h2 (EHA): the step [m] for which the reference model asks the pump's full speed.
    #[arg(long, value_name = "M", default_value_t = Options::default().reference_step)]
    reference_step: f64,
}

fn describe(s: &Synthesis, path: &Path) -> String {
    let v = &s.file.meta.verified;
    let mut out = format!(
        "{:<15} -> {} ({:.3} s",
        s.method.name(),
        path.display(),
        s.elapsed.as_secs_f64()
    );
    if let Some(r) = v.spectral_radius {
        out += &format!("; spectral radius {r:.5}");
    }
    if let Some(r) = v.robust_spectral_radius {
        out += &format!(", robust {r:.5}");
        // Sliding dynamics: the slowest mode's time constant -Ts / ln|z|.
        let tau = -s.file.meta.ts / r.ln();
        out += &format!(" (slowest sliding time constant {tau:.4} s)");
    }
    if let Some(tau) = s
        .file
        .meta
        .weights
        .get("time_constant")
        .and_then(|t| t.as_float())
    {
        out += &format!(
            "; Theorem 1 (D.18)-(D.19) with the decay-rate region: sliding time constant <= {tau} s"
        );
    }
    if let Some(g) = v.hinf_norm {
        out += &format!("; verified H-inf norm {g:.4}");
    }
    if let Some(g) = v.h2_norm {
        out += &format!("; verified H2 norm {g:.6}");
    }
    if let Some(b) = v.h2_lower_bound {
        out += &format!(" (lower bound {b:.6})");
    }
    if let Some(e) = v.test_tracking_error {
        out += &format!("; (B.9) tracking error {:.3} %", 100.0 * e);
    }
    out + ")"
}

fn write(s: &Synthesis, path: &Path) -> Result<(), String> {
    std::fs::write(path, s.file.to_toml_string())
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let target = match &cli.config {
        Some(path) => match Target::load(path) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("eha-synth: {e}");
                return ExitCode::from(2);
            }
        },
        None => Target::Eha(Box::new(eha_config::Config::embedded_default())),
    };
    let options = Options {
        euler: cli.euler,
        radius: cli.radius,
        decay_rate: cli.decay_rate,
        reference_step: cli.reference_step,
    };
    let jobs: Vec<(Method, PathBuf)> = match (cli.method.method(), &cli.out, &cli.out_dir) {
        (Some(m), Some(out), _) => vec![(m, out.clone())],
        (None, _, Some(dir)) => {
            if let Err(e) = std::fs::create_dir_all(dir) {
                eprintln!("eha-synth: cannot create {}: {e}", dir.display());
                return ExitCode::FAILURE;
            }
            let skip_euler =
                |m: &Method| !cli.euler || !matches!(m, Method::ZnPi | Method::ZnPid | Method::H2);
            target
                .methods()
                .iter()
                .filter(|m| skip_euler(m))
                .map(|m| (*m, dir.join(format!("{}-{}.toml", target.name(), m.name()))))
                .collect()
        }
        (Some(_), None, _) => {
            eprintln!(
                "eha-synth: --out FILE is needed with a single method (--out-dir is for --method all)"
            );
            return ExitCode::from(2);
        }
        (None, _, None) => {
            eprintln!("eha-synth: --method all needs --out-dir DIR");
            return ExitCode::from(2);
        }
    };
    let started = std::time::Instant::now();
    let mut failed = 0;
    for (method, path) in &jobs {
        match synthesise(&target, *method, &options).map_err(|e| e.to_string()) {
            Ok(s) => match write(&s, path) {
                Ok(()) => println!("eha-synth: {}", describe(&s, path)),
                Err(e) => {
                    eprintln!("eha-synth: {e}");
                    failed += 1;
                }
            },
            Err(e) => {
                eprintln!("eha-synth: {e}");
                failed += 1;
            }
        }
    }
    if jobs.len() > 1 {
        println!(
            "eha-synth: {} of {} methods in {:.3} s",
            jobs.len() - failed,
            jobs.len(),
            started.elapsed().as_secs_f64()
        );
    }
    if failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
