//! Builds the loop's parts from a configuration, outside the loop thread.

use eha_config::{Config, ControllerKind, ReferenceConfig};
use eha_control::controller::{Controller, HinfPiFf, HinfPiFfGains, Pid, PidGains};
use eha_control::estimator::{Ekf, EkfConfig};
use eha_control::reference::{QuasiStep, Reference, TableRef};

use crate::control_loop::LoopParts;

#[derive(Debug, thiserror::Error)]
pub enum AssembleError {
    #[error("controller `{name}`: {message}")]
    Controller { name: &'static str, message: String },
    #[error("estimator: {0}")]
    Estimator(String),
    #[error("reference: {0}")]
    Reference(String),
    #[error("cannot read reference file {path}: {source}")]
    ReferenceFile {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// The controller named by `kind`, with its gains from the configuration.
pub fn controller(
    config: &Config,
    kind: ControllerKind,
) -> Result<Box<dyn Controller>, AssembleError> {
    let ts = config.period();
    let max_volts = config.actuator.max_volts;
    let bad = |message: String| AssembleError::Controller {
        name: kind.name(),
        message,
    };
    Ok(match kind {
        ControllerKind::HinfPiFf => {
            let c = &config.controller.hinf_pi_ff;
            let gains = HinfPiFfGains {
                kp: c.kp,
                ki: c.ki,
                kff: c.kff,
                g: c.g,
            };
            let pi = HinfPiFf::new(gains).map_err(|e| bad(e.to_string()))?;
            Box::new(if c.anti_windup {
                pi.with_anti_windup(max_volts)
                    .map_err(|e| bad(e.to_string()))?
            } else {
                pi
            })
        }
        ControllerKind::Pid => {
            let c = &config.controller.pid;
            let gains = PidGains {
                kp: c.kp,
                ki: c.ki,
                kd: c.kd,
                derivative_filter_hz: c.derivative_filter_hz,
            };
            Box::new(Pid::new(gains, ts, max_volts).map_err(|e| bad(e.to_string()))?)
        }
        // TEMPORARY (this session): wired up by the run-time controllers work.
        ControllerKind::H2 | ControllerKind::Rsmc | ControllerKind::WangSmc => {
            return Err(bad("not wired into the daemon yet".into()));
        }
    })
}

/// The EKF tuned for the configured encoder.
pub fn estimator(config: &Config) -> Result<Ekf, AssembleError> {
    let mut cfg = EkfConfig::for_encoder(config.sensor.resolution, config.period());
    cfg.q = config.estimator.q;
    cfg.r = config.measurement_variance();
    Ekf::new(config.eha_params(), cfg, config.plant.x0)
        .map_err(|e| AssembleError::Estimator(e.to_string()))
}

/// The configured reference signal. CSV files are read here, never in the loop.
pub fn reference(config: &Config) -> Result<Reference, AssembleError> {
    let r = match &config.reference {
        ReferenceConfig::D4 { scale } => Reference::D4 { scale: *scale },
        ReferenceConfig::Sine { amplitude, freq_hz } => Reference::Sine {
            amplitude: *amplitude,
            freq_hz: *freq_hz,
        },
        ReferenceConfig::QuasiStep { steps, ramp } => Reference::QuasiStep(
            QuasiStep::new(
                0.0,
                &steps.iter().map(|[t, l]| (*t, *l)).collect::<Vec<_>>(),
                *ramp,
            )
            .map_err(|e| AssembleError::Reference(e.to_string()))?,
        ),
        ReferenceConfig::Csv { path } => {
            let text =
                std::fs::read_to_string(path).map_err(|source| AssembleError::ReferenceFile {
                    path: path.clone(),
                    source,
                })?;
            Reference::Table(
                TableRef::from_csv_str(&text)
                    .map_err(|e| AssembleError::Reference(format!("{path}: {e}")))?,
            )
        }
    };
    r.validate()
        .map_err(|e| AssembleError::Reference(e.to_string()))?;
    Ok(r)
}

/// Everything the loop runs.
pub fn parts(config: &Config) -> Result<LoopParts, AssembleError> {
    Ok(LoopParts {
        controller: controller(config, config.controller.kind)?,
        ekf: estimator(config)?,
        reference: reference(config)?,
    })
}

/// A short human name of the configured reference, for reports.
pub fn reference_label(config: &Config) -> String {
    match &config.reference {
        ReferenceConfig::D4 { scale } => format!("D.4 x{scale} ({:.3} m)", 0.1 * scale),
        ReferenceConfig::QuasiStep { steps, ramp } => {
            format!("quasi-step train ({} steps, {ramp} s ramps)", steps.len())
        }
        ReferenceConfig::Sine { amplitude, freq_hz } => {
            format!("sine {amplitude} m (1 - cos) at {freq_hz} Hz")
        }
        ReferenceConfig::Csv { path } => format!("CSV {path}"),
    }
}
