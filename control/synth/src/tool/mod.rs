//! The `eha-synth` tool as a library: one entry point per design method, each returning a
//! gains file whose figures were verified independently of the synthesis (eha-control's
//! analysis). The binary (`src/bin/eha-synth.rs`) only parses arguments and writes files.

mod eha;
mod hpcs;
mod meta;

use std::time::{Duration, Instant};

use eha_config::{Config, ConfigError, GainsFile, HpcsConfig};

pub use meta::TOOL;

/// What is being designed for: the EHA rig (a full rig configuration) or the HPCS of
/// Appendix B (a design-only configuration).
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// The EHA rig, from a full rig configuration (plant parameters, sampling period).
    Eha(Box<Config>),
    /// The valve-controlled hydraulic positioning system (HPCS) of Appendix B, from a
    /// design-only configuration (H2 design only).
    Hpcs(HpcsConfig),
}

impl Target {
    /// Reads a configuration file: an HPCS design file has an `[hpcs]` table, anything else
    /// is read as a rig configuration (whose errors then name its fields).
    pub fn load(path: &std::path::Path) -> Result<Target, ConfigError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: origin.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parses a configuration from TOML text, as [`Target::load`] does; `origin` names the
    /// source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Target, ConfigError> {
        let is_hpcs = text
            .parse::<toml::Table>()
            .map(|t| t.contains_key("hpcs"))
            .unwrap_or(false);
        if is_hpcs {
            Ok(Target::Hpcs(HpcsConfig::from_toml_str(text, origin)?))
        } else {
            Ok(Target::Eha(Box::new(Config::from_toml_str(text, origin)?)))
        }
    }

    /// Short name for file names and messages.
    pub fn name(&self) -> &'static str {
        match self {
            Target::Eha(_) => "eha",
            Target::Hpcs(_) => "hpcs",
        }
    }

    /// The methods that apply to this target, in the order `--method all` runs them.
    pub fn methods(&self) -> &'static [Method] {
        match self {
            Target::Eha(_) => &Method::EHA,
            Target::Hpcs(_) => &[Method::H2],
        }
    }
}

/// A design method of `eha-synth --method`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// H-inf PI+FF (C.10) as static output feedback, by nonsmooth descent on the verified norm.
    HinfNonsmooth,
    /// H-inf PI+FF by cone complementarity linearisation of (C.15)-(C.17), as the thesis.
    HinfCcl,
    /// Ziegler-Nichols PI (ultimate gain and period on the exact ZOH model).
    ZnPi,
    /// Ziegler-Nichols PID.
    ZnPid,
    /// H2 model-reference dynamic output feedback (B.5)-(B.8).
    H2,
    /// Robust sliding surface by Theorem 1 (D.18)-(D.19) via CCL.
    RsmcTheorem1,
    /// Robust sliding surface with a decay-rate (disc) requirement on the sliding dynamics.
    RsmcDecay,
    /// The thesis's surface C = [1378.1 170.3], verified.
    RsmcThesis,
    /// Wang 2008-style surface from LQR (discrete Riccati).
    SmcLqr,
}

impl Method {
    /// The methods for the EHA rig, in the order `--method all` runs them.
    pub const EHA: [Method; 9] = [
        Method::HinfNonsmooth,
        Method::HinfCcl,
        Method::ZnPi,
        Method::ZnPid,
        Method::H2,
        Method::RsmcTheorem1,
        Method::RsmcDecay,
        Method::RsmcThesis,
        Method::SmcLqr,
    ];

    /// The name on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Method::HinfNonsmooth => "hinf-nonsmooth",
            Method::HinfCcl => "hinf-ccl",
            Method::ZnPi => "zn-pi",
            Method::ZnPid => "zn-pid",
            Method::H2 => "h2",
            Method::RsmcTheorem1 => "rsmc-theorem1",
            Method::RsmcDecay => "rsmc-decay",
            Method::RsmcThesis => "rsmc-thesis",
            Method::SmcLqr => "smc-lqr",
        }
    }
}

/// Design options; each applies to the methods named.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Design on the printed forward-Euler model (H-inf and sliding surfaces).
    pub euler: bool,
    /// Sliding-eigenvalue radius asked of `rsmc-decay`.
    pub radius: f64,
    /// H2: closed-loop decay rate [1/s] (`None`: (B.7) as printed). Default: 5/s for the EHA
    /// (the optimum otherwise leaves an unexcited pole next to z = 1), none for the HPCS.
    pub decay_rate: Option<f64>,
    /// EHA H2: the step [m] the reference model is matched to the pump's speed for.
    pub reference_step: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            euler: false,
            radius: eha::DEFAULT_RADIUS,
            decay_rate: None,
            reference_step: 0.01,
        }
    }
}

/// Why a synthesis failed; the message names the method and what went wrong.
#[derive(Debug, thiserror::Error)]
#[error("{method}: {message}")]
pub struct ToolError {
    /// The method's command-line name ([`Method::name`]).
    pub method: &'static str,
    /// What went wrong, formatted from the design's typed error.
    pub message: String,
}

impl ToolError {
    pub(crate) fn new(method: Method, e: impl std::fmt::Display) -> Self {
        Self {
            method: method.name(),
            message: e.to_string(),
        }
    }
}

/// A finished synthesis.
#[derive(Debug, Clone, PartialEq)]
pub struct Synthesis {
    /// The method that ran.
    pub method: Method,
    /// The gains file with the verified figures, ready to write.
    pub file: GainsFile,
    /// Wall time of the design and its verification.
    pub elapsed: Duration,
}

/// Runs `method` for `target`.
pub fn synthesise(
    target: &Target,
    method: Method,
    options: &Options,
) -> Result<Synthesis, ToolError> {
    let start = Instant::now();
    let file = match target {
        Target::Eha(config) => eha::synthesise(config, method, options)?,
        Target::Hpcs(config) => hpcs::synthesise(config, method, options)?,
    };
    Ok(Synthesis {
        method,
        file,
        elapsed: start.elapsed(),
    })
}
