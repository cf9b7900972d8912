//! Designs for the EHA rig: H-inf PI+FF, Ziegler-Nichols PI/PID, H2, sliding surfaces.

use eha_config::{
    Config, Gains, GainsFile, H2Config, HinfPiFfConfig, PidConfig, SmcConfig, SmcModel,
    SmcUncertainty, StateSpaceConfig, Verified,
};
use eha_control::analysis::GeneralisedPlant;
use eha_control::model::design::{
    appendix_c_zoh, pi_ff_augmented, pid_closed_loop, spectral_radius,
};
use eha_control::model::nonlinear_d::Discretisation;
use nalgebra::{DMatrix, RowVector2};

use super::meta::{meta, solver_record, table};
use super::{Method, Options, ToolError};
use crate::h2::{EhaH2Plant, H2Design, H2Settings, eha_generalised_zoh, h2_model_reference};
use crate::hinf::{
    CclDesignSettings, HinfDesign, HinfLog, HinfProblem, HinfWeights, NonsmoothSettings,
    hinf_pi_ff_ccl, hinf_pi_ff_nonsmooth,
};
use crate::smc::{
    DesignModel, DiscRegion, LqrWeights, SurfaceDesign, SurfaceSettings, decay_rate_surface,
    given_surface, lqr_surface, robust_surface_theorem1_decay,
};

/// Default sliding-eigenvalue radius of `rsmc-decay`: 0.95 per 1 ms period, a sliding-mode
/// time constant of 20 ms (the thesis's surface has a slowest eigenvalue of 0.99148, 117 ms).
pub const DEFAULT_RADIUS: f64 = 0.95;

/// Sliding-mode time constant `rsmc-theorem1` asks for [s]: the eigenvalues of (D.17) inside
/// `|z| < exp(-Ts / 0.1 s)` (0.99005 at 1 ms) for every `|D| <= 1`, by (D.18)-(D.19) with the
/// decay rate. The thesis's surface C = [1378.1 170.3] (D.40) has its slow sliding pole at
/// about c1/c2 = 8.1 /s (0.99156 on the ZOH model: 118 ms), so 0.1 s is "at least as fast as
/// the thesis's surface"; Theorem 1 alone returned 72 s.
pub const THEOREM1_TIME_CONSTANT: f64 = 0.1;

/// Bound on the per-sample gain `|C diag(Ts^2, Ts)|` of `rsmc-theorem1`, about 3 x the
/// thesis's surface (0.17). Without it the CCL stops at the first point of the disc it reaches:
/// on the ZOH model `C = [438987 936.6]` (|Cs| = 1.03), sliding eigenvalue 0.4987 (1.4 ms), a
/// surface that multiplies position noise 300 x more than the thesis's.
pub const THEOREM1_MAX_GAIN: f64 = 0.5;

/// The thesis's surface (D.40).
pub const THESIS_SURFACE: [f64; 2] = [1378.1, 170.3];

/// The EHA H2 design's default closed-loop decay rate [1/s] (see `Options::decay_rate`).
pub const EHA_H2_DECAY_RATE: f64 = 5.0;

pub(crate) fn synthesise(
    config: &Config,
    method: Method,
    options: &Options,
) -> Result<GainsFile, ToolError> {
    let err = |e: &dyn std::fmt::Display| ToolError::new(method, e);
    let p = config.eha_params();
    let ts = config.period();
    let model = if options.euler { "euler" } else { "zoh" };
    let hash = config.plant_hash();
    let (meta, gains) = match method {
        Method::HinfNonsmooth | Method::HinfCcl => {
            let disc = if options.euler {
                Discretisation::PrintedEuler
            } else {
                Discretisation::ExactZoh
            };
            let problem = HinfProblem::appendix_c(&p, ts, disc, HinfWeights::default())
                .map_err(|e| err(&e))?;
            let (d, name) = if method == Method::HinfCcl {
                let d =
                    hinf_pi_ff_ccl(&problem, &CclDesignSettings::default()).map_err(|e| err(&e))?;
                (d, "hinf_sof_ccl")
            } else {
                let d = hinf_pi_ff_nonsmooth(&problem, &NonsmoothSettings::default())
                    .map_err(|e| err(&e))?;
                (d, "hinf_sof_nonsmooth")
            };
            (hinf_meta(&d, name, hash, model, ts), hinf_gains(&d))
        }
        Method::ZnPi | Method::ZnPid => {
            if options.euler {
                return Err(err(
                    &"--euler: Ziegler-Nichols is tuned on the exact ZOH model only",
                ));
            }
            let m = appendix_c_zoh(&p, ts).map_err(|e| err(&e))?;
            let u = eha_control::analysis::ultimate_gain_of_model(&m).map_err(|e| err(&e))?;
            let weights = table([("ku", u.ku.into()), ("tu", u.tu.into())]);
            let (gains, radius) = if method == Method::ZnPi {
                let g = u.zn_pi().pi_ff_gains();
                let cl = pi_ff_augmented(&m, g.g).closed_loop([g.kp, g.ki, g.kff]);
                let rho = spectral_radius(&cl).map_err(|e| err(&e))?;
                let gains = Gains::HinfPiFf(HinfPiFfConfig {
                    kp: g.kp,
                    ki: g.ki,
                    kff: g.kff,
                    g: g.g,
                    anti_windup: false,
                });
                (gains, Some(rho))
            } else {
                let fd = config.controller.pid.derivative_filter_hz;
                let g = u.zn_pid().pid_gains(fd);
                // Independent of the tuning rule: the PID as eha-control runs it (filtered
                // derivative on the measurement) closed around the exact ZOH model.
                let cl = pid_closed_loop(&m, &g).map_err(|e| err(&e))?;
                let rho = spectral_radius(&cl).map_err(|e| err(&e))?;
                let gains = Gains::Pid(PidConfig {
                    kp: g.kp,
                    ki: g.ki,
                    kd: g.kd,
                    derivative_filter_hz: fd,
                });
                (gains, Some(rho))
            };
            let verified = Verified {
                spectral_radius: radius,
                ..Verified::default()
            };
            let m = meta("ziegler_nichols", hash, model, ts, weights, None, verified);
            (m, gains)
        }
        Method::H2 => {
            if options.euler {
                return Err(err(&"--euler: the H2 design uses the exact ZOH model only"));
            }
            let spec =
                EhaH2Plant::matched_to_pump(&p, options.reference_step, ts).map_err(|e| err(&e))?;
            let plant = eha_generalised_zoh(&p, &spec).map_err(|e| err(&e))?;
            let decay = options.decay_rate.unwrap_or(EHA_H2_DECAY_RATE);
            // The EHA optimum is interior under the certificate bound (cond(S - Y X) about
            // 5e4), so no back-off: its centring margin is thin at 1 ms (see h2::solve).
            let settings = H2Settings {
                decay_rate: Some(decay),
                back_off: None,
                ..H2Settings::default()
            };
            let d = h2_model_reference(&plant, &settings).map_err(|e| err(&e))?;
            let weights = table([
                ("reference_step", options.reference_step.into()),
                ("reference_bandwidth", spec.reference_bandwidth.into()),
                ("control_weight", spec.control_weight.into()),
                ("decay_rate", decay.into()),
                ("strategy", d.strategy.to_string().into()),
                ("strategies_failed", (d.retries.len() as i64).into()),
            ]);
            let s = &d.solver;
            let verified = Verified {
                spectral_radius: Some(d.spectral_radius),
                h2_norm: Some(d.h2_verified),
                h2_lower_bound: Some(d.lower_bound),
                ..Verified::default()
            };
            let solver = Some(solver_record(s.status, s.iterations, s.r_prim, s.r_dual));
            let m = meta(
                "h2_model_reference",
                hash,
                model,
                ts,
                weights,
                solver,
                verified,
            );
            (m, Gains::H2(h2_gains(&plant, &d).map_err(|e| err(&e))?))
        }
        Method::RsmcTheorem1 | Method::RsmcDecay | Method::RsmcThesis | Method::SmcLqr => {
            let dm = if options.euler {
                DesignModel::Euler
            } else {
                DesignModel::Zoh
            };
            let s = SurfaceSettings::default();
            let (d, weights) = match method {
                Method::RsmcTheorem1 => {
                    // (D.18) alone leaves C free among the stabilising surfaces (the CCL
                    // returned a 72 s sliding time constant): ask for the decay rate too.
                    let tau = THEOREM1_TIME_CONSTANT;
                    let region = DiscRegion {
                        center: 0.0,
                        radius: (-ts / tau).exp(),
                        max_gain: Some(THEOREM1_MAX_GAIN),
                    };
                    (
                        robust_surface_theorem1_decay(&p, ts, dm, &region, &s)
                            .map_err(|e| err(&e))?,
                        table([
                            ("time_constant", tau.into()),
                            ("radius", region.radius.into()),
                            ("max_gain", THEOREM1_MAX_GAIN.into()),
                        ]),
                    )
                }
                Method::RsmcDecay => (
                    decay_rate_surface(&p, ts, dm, options.radius, &s).map_err(|e| err(&e))?,
                    table([("radius", options.radius.into())]),
                ),
                Method::RsmcThesis => {
                    let c = RowVector2::from(THESIS_SURFACE);
                    (
                        given_surface(&p, ts, dm, c, &s).map_err(|e| err(&e))?,
                        toml::Table::new(),
                    )
                }
                _ => {
                    let w = LqrWeights::default();
                    let d = lqr_surface(&p, ts, dm, &w, &s).map_err(|e| err(&e))?;
                    // `q` and `epsilon` are the reaching law's (smc_file); the LQR cost's
                    // weights get their own names, Q by rows.
                    let q: Vec<toml::Value> = w
                        .q
                        .row_iter()
                        .map(|row| {
                            let row: Vec<toml::Value> = row.iter().map(|v| (*v).into()).collect();
                            row.into()
                        })
                        .collect();
                    (d, table([("lqr_q", q.into()), ("lqr_r", w.r.into())]))
                }
            };
            smc_file(&d, method, weights, hash, model, ts)
        }
    };
    Ok(GainsFile {
        schema: eha_config::GAINS_SCHEMA,
        meta,
        gains,
    })
}

fn hinf_meta(
    d: &HinfDesign,
    name: &str,
    hash: String,
    model: &str,
    ts: f64,
) -> eha_config::GainsMeta {
    let w = d.weights;
    let weights = table([
        ("g", w.g.into()),
        ("r", w.r.into()),
        ("r_error", w.r_error.into()),
        ("f", w.f.into()),
    ]);
    let solver = match &d.log {
        HinfLog::Ccl(log) => log
            .solver
            .as_ref()
            .map(|s| solver_record(s.status, s.iterations, s.r_prim, s.r_dual)),
        HinfLog::Nonsmooth(_) => None,
    };
    let verified = Verified {
        spectral_radius: Some(d.spectral_radius),
        hinf_norm: Some(d.gamma_verified),
        ..Verified::default()
    };
    meta(name, hash, model, ts, weights, solver, verified)
}

fn hinf_gains(d: &HinfDesign) -> Gains {
    let g = d.gains();
    Gains::HinfPiFf(HinfPiFfConfig {
        kp: g.kp,
        ki: g.ki,
        kff: g.kff,
        g: g.g,
        anti_windup: false,
    })
}

fn smc_file(
    d: &SurfaceDesign,
    method: Method,
    mut weights: toml::Table,
    hash: String,
    model: &str,
    ts: f64,
) -> (eha_config::GainsMeta, Gains) {
    weights.insert("q".into(), d.reaching.q.into());
    weights.insert("epsilon".into(), d.reaching.epsilon.into());
    let name = match method {
        Method::RsmcTheorem1 => "smc_theorem1_ccl",
        Method::RsmcDecay => "smc_decay_rate",
        Method::RsmcThesis => "smc_thesis_surface",
        _ => "smc_lqr",
    };
    let solver = d
        .solver
        .as_ref()
        .map(|s| solver_record(s.status, s.iterations, s.r_prim, s.r_dual));
    let verified = Verified {
        spectral_radius: Some(d.spectral_radius),
        robust_spectral_radius: Some(d.robust_spectral_radius),
        ..Verified::default()
    };
    let wang = method == Method::SmcLqr;
    let config = SmcConfig {
        surface: [d.c[0], d.c[1]],
        model: if model == "euler" {
            SmcModel::Euler
        } else {
            SmcModel::Zoh
        },
        q: d.reaching.q,
        epsilon: d.reaching.epsilon,
        feedforward: true,
        uncertainty: if wang {
            SmcUncertainty::None
        } else {
            SmcUncertainty::PerStep
        },
    };
    let gains = if wang {
        Gains::WangSmc(config)
    } else {
        Gains::Rsmc(config)
    };
    (
        meta(name, hash, model, ts, weights, solver, verified),
        gains,
    )
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

/// The run-time form of an H2 design: the reference model taken out of the generalised plant
/// (its last state, driven by w alone and decoupled from the plant: checked) and (B.3).
pub(crate) fn h2_gains(plant: &GeneralisedPlant, d: &H2Design) -> Result<H2Config, String> {
    let n = plant.states();
    let r = n - 1;
    let (a, b1, b2, c2) = (plant.a(), plant.b1(), plant.b2(), plant.c2());
    let coupled = (0..r).any(|i| a[(i, r)] != 0.0 || a[(r, i)] != 0.0 || b1[(i, 0)] != 0.0)
        || b2[(r, 0)] != 0.0;
    if plant.exogenous_inputs() != 1 || plant.measurements() != 1 || coupled {
        return Err(
            "the generalised plant is not a plant plus a reference model in its last state \
             driven by w alone"
                .into(),
        );
    }
    let scalar = |v: f64| vec![vec![v]];
    Ok(H2Config {
        reference_model: StateSpaceConfig {
            a: scalar(a[(r, r)]),
            b: scalar(b1[(r, 0)]),
            c: scalar(c2[(0, r)]),
            d: scalar(0.0),
        },
        feedback: StateSpaceConfig {
            a: rows(&d.ak),
            b: rows(&d.bk),
            c: rows(&d.ck),
            d: rows(&d.dk),
        },
    })
}
