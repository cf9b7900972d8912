//! `eha-synth`: offline synthesis of the run-time controllers' gains from a rig configuration.
//! Writes a gains file that `ehad --gains` loads; the file records the plant hash, the design
//! model, the weights, the solver outcome and the closed-loop figures verified independently.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use eha_config::{
    Config, Gains, GainsFile, GainsMeta, HinfPiFfConfig, PidConfig, SolverRecord, Verified,
};
use eha_control::model::design::appendix_c_zoh;
use eha_control::model::nonlinear_d::Discretisation;
use eha_synth::hinf::{
    CclDesignSettings, HinfDesign, HinfLog, HinfProblem, HinfWeights, NonsmoothSettings,
    hinf_pi_ff_ccl, hinf_pi_ff_nonsmooth,
};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Method {
    /// H-inf PI+FF (C.10) as static output feedback, by nonsmooth descent on the verified norm.
    HinfNonsmooth,
    /// H-inf PI+FF by cone complementarity linearisation of (C.15)-(C.17).
    HinfCcl,
    /// Ziegler-Nichols PI (ultimate gain and period on the exact ZOH model), as a PI+FF without FF.
    ZnPi,
    /// Ziegler-Nichols PID.
    ZnPid,
}

/// Offline synthesis of eha controller gains.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// Rig configuration (TOML). Default: the built-in simulated rig.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    #[arg(long, value_enum)]
    method: Method,
    /// Where to write the gains file.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Design on the printed forward-Euler model instead of the exact ZOH one (H-inf only).
    #[arg(long)]
    euler: bool,
}

fn hinf_meta(config: &Config, d: &HinfDesign, method: &str, model: &str) -> GainsMeta {
    let mut weights = toml::Table::new();
    weights.insert("g".into(), d.weights.g.into());
    weights.insert("r".into(), d.weights.r.into());
    weights.insert("r_error".into(), d.weights.r_error.into());
    weights.insert("f".into(), d.weights.f.into());
    let solver = match &d.log {
        HinfLog::Ccl(log) => log.solver.as_ref().map(|s| SolverRecord {
            status: format!("{:?}", s.status),
            iterations: s.iterations,
            primal_residual: s.r_prim,
            dual_residual: s.r_dual,
        }),
        HinfLog::Nonsmooth(_) => None,
    };
    GainsMeta {
        method: method.into(),
        plant_hash: config.plant_hash(),
        model: model.into(),
        ts: config.period(),
        weights,
        solver,
        verified: Verified {
            spectral_radius: Some(d.spectral_radius),
            hinf_norm: Some(d.gamma_verified),
            h2_norm: None,
        },
        tool: format!("eha-synth {}", env!("CARGO_PKG_VERSION")),
        created: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
    }
}

fn synthesise(config: &Config, cli: &Cli) -> Result<GainsFile, String> {
    let p = config.eha_params();
    let ts = config.period();
    let (disc, model) = if cli.euler {
        (Discretisation::PrintedEuler, "euler")
    } else {
        (Discretisation::ExactZoh, "zoh")
    };
    let (meta, gains) = match cli.method {
        Method::HinfNonsmooth | Method::HinfCcl => {
            let problem = HinfProblem::appendix_c(&p, ts, disc, HinfWeights::default())
                .map_err(|e| e.to_string())?;
            let (d, name) = match cli.method {
                Method::HinfCcl => (
                    hinf_pi_ff_ccl(&problem, &CclDesignSettings::default())
                        .map_err(|e| e.to_string())?,
                    "hinf_sof_ccl",
                ),
                _ => (
                    hinf_pi_ff_nonsmooth(&problem, &NonsmoothSettings::default())
                        .map_err(|e| e.to_string())?,
                    "hinf_sof_nonsmooth",
                ),
            };
            let g = d.gains();
            let gains = Gains::HinfPiFf(HinfPiFfConfig {
                kp: g.kp,
                ki: g.ki,
                kff: g.kff,
                g: g.g,
                anti_windup: false,
            });
            (hinf_meta(config, &d, name, model), gains)
        }
        Method::ZnPi | Method::ZnPid => {
            if cli.euler {
                return Err("--euler: Ziegler-Nichols is tuned on the exact ZOH model only".into());
            }
            let m = appendix_c_zoh(&p, ts).map_err(|e| e.to_string())?;
            let u = eha_control::analysis::ultimate_gain_of_model(&m).map_err(|e| e.to_string())?;
            let mut weights = toml::Table::new();
            weights.insert("ku".into(), u.ku.into());
            weights.insert("tu".into(), u.tu.into());
            let mut spectral_radius = None;
            let gains = match cli.method {
                Method::ZnPi => {
                    let g = u.zn_pi().pi_ff_gains();
                    let aug = eha_control::model::design::pi_ff_augmented(&m, g.g);
                    let cl = aug.closed_loop([g.kp, g.ki, g.kff]);
                    spectral_radius = Some(
                        eha_control::model::design::spectral_radius(&cl)
                            .map_err(|e| e.to_string())?,
                    );
                    Gains::HinfPiFf(HinfPiFfConfig {
                        kp: g.kp,
                        ki: g.ki,
                        kff: g.kff,
                        g: g.g,
                        anti_windup: false,
                    })
                }
                _ => {
                    let fd = config.controller.pid.derivative_filter_hz;
                    let g = u.zn_pid().pid_gains(fd);
                    Gains::Pid(PidConfig {
                        kp: g.kp,
                        ki: g.ki,
                        kd: g.kd,
                        derivative_filter_hz: fd,
                    })
                }
            };
            let meta = GainsMeta {
                method: "ziegler_nichols".into(),
                plant_hash: config.plant_hash(),
                model: model.into(),
                ts,
                weights,
                solver: None,
                verified: Verified {
                    spectral_radius,
                    hinf_norm: None,
                    h2_norm: None,
                },
                tool: format!("eha-synth {}", env!("CARGO_PKG_VERSION")),
                created: humantime::format_rfc3339_seconds(std::time::SystemTime::now())
                    .to_string(),
            };
            (meta, gains)
        }
    };
    Ok(GainsFile {
        schema: eha_config::GAINS_SCHEMA,
        meta,
        gains,
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let config = match &cli.config {
        Some(path) => match Config::load(path) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("eha-synth: {e}");
                return ExitCode::from(2);
            }
        },
        None => Config::embedded_default(),
    };
    let started = std::time::Instant::now();
    let file = match synthesise(&config, &cli) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("eha-synth: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = std::fs::write(&cli.out, file.to_toml_string()) {
        eprintln!("eha-synth: cannot write {}: {e}", cli.out.display());
        return ExitCode::FAILURE;
    }
    let v = &file.meta.verified;
    println!(
        "eha-synth: {} -> {} ({:.3} s{}{})",
        file.meta.method,
        cli.out.display(),
        started.elapsed().as_secs_f64(),
        v.spectral_radius
            .map_or(String::new(), |r| format!("; spectral radius {r:.5}")),
        v.hinf_norm
            .map_or(String::new(), |g| format!(", verified H-inf norm {g:.4}")),
    );
    ExitCode::SUCCESS
}
