//! Builds the loop's parts from a configuration, outside the loop thread.

use eha_config::{Config, ControllerKind, ReferenceConfig};
use eha_control::controller::{Controller, HinfPiFf, HinfPiFfGains, Pid, PidGains};
use eha_control::estimator::{Ekf, EkfConfig};
use eha_control::reference::{QuasiStep, Reference, TableRef};

use crate::control_loop::LoopParts;

/// Why the loop's parts could not be built from the configuration.
#[derive(Debug, thiserror::Error)]
pub enum AssembleError {
    /// The controller refused its gains or settings.
    #[error("controller `{name}`: {message}")]
    Controller {
        /// The controller kind, e.g. `pid`.
        name: &'static str,
        /// The controller's reason.
        message: String,
    },
    /// The EKF refused its settings (the reason is given).
    #[error("estimator: {0}")]
    Estimator(String),
    /// The reference is not usable (the reason is given).
    #[error("reference: {0}")]
    Reference(String),
    /// The reference table file could not be read.
    #[error("cannot read reference file {path}: {source}")]
    ReferenceFile {
        /// The file's path.
        path: String,
        /// The error of reading it.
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
        ControllerKind::H2 => {
            use eha_control::controller::{H2Block, H2Controller, SisoStateSpace};
            let Some(h2) = &config.controller.h2 else {
                return Err(bad(
                    "no [controller.h2] matrices in the configuration: design them with \
                     `eha-synth --method h2` and load the gains file with --gains"
                        .into(),
                ));
            };
            let block = |ss: &eha_config::StateSpaceConfig, role: H2Block| {
                SisoStateSpace::from_rows(&ss.a, &ss.b, &ss.c, &ss.d)
                    .map_err(|e| bad(e.in_block(role).to_string()))
            };
            let reference_model = block(&h2.reference_model, H2Block::ReferenceModel)?;
            let k = block(&h2.feedback, H2Block::Controller)?;
            Box::new(H2Controller::new(reference_model, k).map_err(|e| bad(e.to_string()))?)
        }
        ControllerKind::Rsmc | ControllerKind::WangSmc => {
            use eha_config::{SmcModel, SmcUncertainty};
            use eha_control::controller::{SlidingMode, SlidingModeSettings, SlidingUncertainty};
            use eha_control::sliding::DesignModel;
            let c = if kind == ControllerKind::Rsmc {
                &config.controller.rsmc
            } else {
                &config.controller.wang_smc
            };
            let settings = SlidingModeSettings {
                surface: c.surface,
                model: match c.model {
                    SmcModel::Zoh => DesignModel::Zoh,
                    SmcModel::Euler => DesignModel::Euler,
                },
                q: c.q,
                epsilon: c.epsilon,
                feedforward: c.feedforward,
                uncertainty: match c.uncertainty {
                    SmcUncertainty::PerStep => SlidingUncertainty::PerStep,
                    SmcUncertainty::Envelope => SlidingUncertainty::Envelope,
                    SmcUncertainty::None => SlidingUncertainty::None,
                },
            };
            Box::new(
                SlidingMode::new(kind.name(), &config.eha_params(), ts, settings)
                    .map_err(|e| bad(e.to_string()))?,
            )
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
    reference_from(&config.reference)
}

/// A reference signal from its configuration (checked against the rest of the configuration
/// by `Config::check`). CSV files are read here, never in the loop.
pub fn reference_from(reference: &ReferenceConfig) -> Result<Reference, AssembleError> {
    let r = match reference {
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
        ReferenceConfig::SteppedSine {
            amplitude,
            freqs_rad_s,
            cycles,
            settle_cycles,
            settle_s,
        } => Reference::SteppedSine(
            eha_control::reference::SteppedSine::new(
                *amplitude,
                freqs_rad_s,
                *cycles,
                *settle_cycles,
                *settle_s,
            )
            .map_err(|e| AssembleError::Reference(e.to_string()))?,
        ),
        ReferenceConfig::Chirp {
            amplitude,
            f0_hz,
            f1_hz,
            duration,
        } => Reference::Chirp(
            eha_control::reference::Chirp::new(*amplitude, *f0_hz, *f1_hz, *duration)
                .map_err(|e| AssembleError::Reference(e.to_string()))?,
        ),
    };
    r.validate()
        .map_err(|e| AssembleError::Reference(e.to_string()))?;
    Ok(r)
}

/// Everything the loop runs: the bank of every controller the configuration can build, with
/// the configured one active, and the configured reference from tick 0; no switch schedule,
/// no request ports and no status board (the caller adds them).
pub fn parts(config: &Config) -> Result<LoopParts, AssembleError> {
    Ok(LoopParts {
        bank: crate::control_loop::ControllerBank::from_config(config)?,
        ekf: estimator(config)?,
        reference: Some(reference(config)?),
        schedule: Vec::new(),
        port: None,
        commands: None,
        safety: None,
        board: None,
        heartbeat: None,
    })
}

/// A short human name of the configured reference, for reports.
pub fn reference_label(config: &Config) -> String {
    label_of(&config.reference)
}

/// A short human name of a reference, for reports and the service's status.
pub fn label_of(reference: &ReferenceConfig) -> String {
    match reference {
        ReferenceConfig::D4 { scale } => format!("D.4 x{scale} ({:.3} m)", 0.1 * scale),
        ReferenceConfig::QuasiStep { steps, ramp } => {
            format!("quasi-step train ({} steps, {ramp} s ramps)", steps.len())
        }
        ReferenceConfig::Sine { amplitude, freq_hz } => {
            format!("sine {amplitude} m (1 - cos) at {freq_hz} Hz")
        }
        ReferenceConfig::Csv { path } => format!("CSV {path}"),
        ReferenceConfig::SteppedSine {
            amplitude,
            freqs_rad_s,
            ..
        } => {
            let (lo, hi) = freqs_rad_s
                .iter()
                .fold((f64::INFINITY, 0.0_f64), |(lo, hi), w| {
                    (lo.min(*w), hi.max(*w))
                });
            format!(
                "stepped sines {amplitude} m (1 - cos), {} frequencies {lo}..{hi} rad/s",
                freqs_rad_s.len()
            )
        }
        ReferenceConfig::Chirp {
            amplitude,
            f0_hz,
            f1_hz,
            duration,
        } => format!("chirp {amplitude} m (1 - cos), {f0_hz} -> {f1_hz} Hz in {duration} s"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chirp_configuration_builds_its_reference_and_label() {
        let cfg = ReferenceConfig::Chirp {
            amplitude: 0.002,
            f0_hz: 0.5,
            f1_hz: 20.0,
            duration: 4.0,
        };
        let built = reference_from(&cfg).unwrap();
        let direct = eha_control::reference::Chirp::new(0.002, 0.5, 20.0, 4.0).unwrap();
        assert_eq!(built, Reference::Chirp(direct));
        assert_eq!(built.at(1.3), direct.at(1.3));
        assert_eq!(
            label_of(&cfg),
            "chirp 0.002 m (1 - cos), 0.5 -> 20 Hz in 4 s"
        );
        // Refused by the maths as well (the configuration's checks come first in practice).
        let bad = ReferenceConfig::Chirp {
            amplitude: 0.002,
            f0_hz: 0.5,
            f1_hz: 20.0,
            duration: -1.0,
        };
        let e = reference_from(&bad).unwrap_err().to_string();
        assert!(e.contains("duration"), "{e}");
    }
}
