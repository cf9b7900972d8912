//! Gains files: what the offline synthesis (`eha-synth`) writes and `ehad` loads. Each file
//! records the plant it was designed for (a hash of the parameters that define the model), so a
//! daemon never runs gains designed for another rig.

use serde::{Deserialize, Serialize};

use crate::{Config, ConfigError, ControllerKind, H2Config, HinfPiFfConfig, PidConfig, SmcConfig};

/// Schema version of gains files this build reads and writes.
pub const GAINS_SCHEMA: u32 = 1;

/// A gains file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsFile {
    /// Schema version of the file; this build reads [`GAINS_SCHEMA`].
    pub schema: u32,
    /// How the gains were obtained and checked.
    pub meta: GainsMeta,
    /// The gains, tagged by their controller.
    pub gains: Gains,
}

/// How the gains were obtained and verified.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsMeta {
    /// The synthesis method, e.g. `hinf_sof_ccl`, `hinf_sof_nonsmooth`, `ziegler_nichols`, `thesis`.
    pub method: String,
    /// `Config::plant_hash` of the plant the gains were designed for.
    pub plant_hash: String,
    /// The design model: `zoh` (exact discretisation) or `euler` (as printed).
    pub model: String,
    /// Control period the gains are for [s].
    pub ts: f64,
    /// The design weights, as the method names them.
    #[serde(default)]
    pub weights: toml::Table,
    /// Solver outcome, for methods that solve an optimisation problem.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<SolverRecord>,
    /// Closed-loop figures computed independently of the synthesis.
    pub verified: Verified,
    /// Tool and version that wrote the file.
    pub tool: String,
    /// When it was written (RFC 3339, UTC).
    pub created: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// What the optimisation solver reported.
pub struct SolverRecord {
    /// Final status, as the solver names it (e.g. `Solved`).
    pub status: String,
    /// Iterations it took.
    pub iterations: u32,
    /// Primal residual at the end (feasibility of the constraints).
    pub primal_residual: f64,
    /// Dual residual at the end.
    pub dual_residual: f64,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// Closed-loop figures recomputed from the gains, independently of the synthesis; each only
/// where it applies to the method.
pub struct Verified {
    /// Closed-loop spectral radius on the design model (for PID gains: the filtered-derivative
    /// PID as `ehad` runs it, closed around the exact ZOH model, away from the limits); for
    /// sliding-mode gains the spectral radius of the sliding dynamics (D.17).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spectral_radius: Option<f64>,
    /// Sliding-mode gains: the largest spectral radius of (D.17) over the uncertainty |D| <= 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robust_spectral_radius: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// H-inf norm of the closed loop's performance channel on the design model.
    pub hinf_norm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// H2 norm of the closed loop (B.2)+(B.3) on the design model.
    pub h2_norm: Option<f64>,
    /// H2: the controller-independent lower bound of the closed-loop H2 norm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h2_lower_bound: Option<f64>,
    /// HPCS H2: `max|y - yr| / max|yr|` on the test input (B.9), simulated on the design model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub test_tracking_error: Option<f64>,
}

/// The gains themselves, tagged by the controller they are for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "controller", rename_all = "snake_case", deny_unknown_fields)]
pub enum Gains {
    /// For `hinf_pi_ff`.
    HinfPiFf(HinfPiFfConfig),
    /// For `pid`.
    Pid(PidConfig),
    /// For `h2`.
    H2(H2Config),
    /// For `rsmc`.
    Rsmc(SmcConfig),
    /// For `wang_smc`.
    WangSmc(SmcConfig),
}

impl Gains {
    /// The controller these gains are for.
    pub fn controller(&self) -> ControllerKind {
        match self {
            Gains::HinfPiFf(_) => ControllerKind::HinfPiFf,
            Gains::Pid(_) => ControllerKind::Pid,
            Gains::H2(_) => ControllerKind::H2,
            Gains::Rsmc(_) => ControllerKind::Rsmc,
            Gains::WangSmc(_) => ControllerKind::WangSmc,
        }
    }
}

impl Config {
    /// A hash of everything that defines the design model: the plant parameters, the actuator
    /// limit and the control period. Written as `sha256:<hex>`.
    pub fn plant_hash(&self) -> String {
        let p = self.eha_params();
        // `{:?}` of f64 is the shortest text that round-trips, so equal values hash equally.
        let canonical = format!(
            "eha-plant/1 mass={:?} piston_area={:?} pump_displacement={:?} bulk_modulus={:?} \
             leakage={:?} viscous_friction={:?} a1={:?} a2={:?} a3={:?} printed_ts={:?} \
             printed_a32={:?} printed_b3={:?} stroke={:?} accumulator_pressure={:?} \
             max_volts={:?} rate_hz={:?}",
            p.mass,
            p.piston_area,
            p.pump_displacement,
            p.bulk_modulus,
            p.leakage,
            p.viscous_friction,
            p.a1,
            p.a2,
            p.a3,
            p.printed_ts,
            p.printed_a32,
            p.printed_b3,
            p.stroke,
            p.accumulator_pressure,
            p.max_volts,
            self.control_loop.rate_hz,
        );
        sha256_tag(&canonical)
    }

    /// Puts the gains of a file into this configuration and selects its controller, after
    /// checking that the file was designed for this plant.
    pub fn apply_gains(&mut self, file: &GainsFile, origin: &str) -> Result<(), ConfigError> {
        let ours = self.plant_hash();
        if file.meta.plant_hash != ours {
            return Err(ConfigError::Invalid {
                origin: origin.to_string(),
                field: "meta.plant_hash".into(),
                value: file.meta.plant_hash.clone(),
                expected: format!(
                    "the hash of this configuration's plant, {ours} (the gains were designed for another plant or period: run eha-synth for this config)"
                ),
            });
        }
        match &file.gains {
            Gains::HinfPiFf(g) => self.controller.hinf_pi_ff = g.clone(),
            Gains::Pid(g) => self.controller.pid = g.clone(),
            Gains::H2(g) => self.controller.h2 = Some(g.clone()),
            Gains::Rsmc(g) => self.controller.rsmc = g.clone(),
            Gains::WangSmc(g) => self.controller.wang_smc = g.clone(),
        }
        self.controller.kind = file.gains.controller();
        self.check(origin)
    }
}

/// `sha256:<hex>` of a canonical text.
pub(crate) fn sha256_tag(canonical: &str) -> String {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(canonical.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    format!("sha256:{hex}")
}

impl GainsFile {
    /// Reads and parses a gains file; errors name the file.
    pub fn load(path: &std::path::Path) -> Result<GainsFile, ConfigError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: origin.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parses a gains file's text; `origin` names it in errors. Refuses another schema.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<GainsFile, ConfigError> {
        let file: GainsFile = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        if file.schema != GAINS_SCHEMA {
            return Err(ConfigError::Invalid {
                origin: origin.to_string(),
                field: "schema".into(),
                value: file.schema.to_string(),
                expected: format!("{GAINS_SCHEMA} (the gains schema this build reads)"),
            });
        }
        Ok(file)
    }

    /// The file as TOML text.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a gains file always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn thesis_file(config: &Config) -> GainsFile {
        GainsFile {
            schema: GAINS_SCHEMA,
            meta: GainsMeta {
                method: "thesis".into(),
                plant_hash: config.plant_hash(),
                model: "zoh".into(),
                ts: config.period(),
                weights: toml::Table::new(),
                solver: None,
                verified: Verified {
                    spectral_radius: Some(0.99609),
                    ..Verified::default()
                },
                tool: "test".into(),
                created: "2026-12-14T00:00:00Z".into(),
            },
            gains: Gains::HinfPiFf(HinfPiFfConfig {
                kp: 1000.0,
                ki: 10.0,
                kff: 0.0,
                g: 1.0,
                anti_windup: true,
            }),
        }
    }

    #[test]
    fn plant_hash_changes_with_the_plant_and_the_period_only() {
        let a = Config::embedded_default();
        let mut b = a.clone();
        b.reference = crate::ReferenceConfig::Sine {
            amplitude: 0.01,
            freq_hz: 1.0,
        };
        assert_eq!(
            a.plant_hash(),
            b.plant_hash(),
            "the reference is not part of the plant"
        );
        b.plant.mass = 20.5;
        assert_ne!(a.plant_hash(), b.plant_hash());
        let mut c = a.clone();
        c.control_loop.rate_hz = 500.0;
        assert_ne!(a.plant_hash(), c.plant_hash());
        assert!(a.plant_hash().starts_with("sha256:") && a.plant_hash().len() == 7 + 64);
    }

    #[test]
    fn gains_round_trip_and_apply() {
        let mut config = Config::embedded_default();
        config.controller.kind = ControllerKind::Pid;
        let file = thesis_file(&config);
        let again = GainsFile::from_toml_str(&file.to_toml_string(), "g.toml").unwrap();
        assert_eq!(again, file);
        config.apply_gains(&again, "g.toml").unwrap();
        assert_eq!(config.controller.kind, ControllerKind::HinfPiFf);
        assert_eq!(config.controller.hinf_pi_ff.kp, 1000.0);
    }

    #[test]
    fn gains_for_another_plant_are_refused_naming_both_hashes() {
        let config = Config::embedded_default();
        let file = thesis_file(&config);
        let mut other = config.clone();
        other.plant.bulk_modulus = 1.5e8;
        let e = other.apply_gains(&file, "g.toml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains(&config.plant_hash()) && msg.contains(&other.plant_hash()),
            "{msg}"
        );
        assert_eq!(e.field(), Some("meta.plant_hash"));
    }

    #[test]
    fn bad_gains_are_refused() {
        let mut config = Config::embedded_default();
        let mut file = thesis_file(&config);
        file.gains = Gains::HinfPiFf(HinfPiFfConfig {
            kp: f64::NAN,
            ki: 0.0,
            kff: 0.0,
            g: 1.0,
            anti_windup: false,
        });
        let e = config.apply_gains(&file, "g.toml").unwrap_err();
        assert_eq!(e.field(), Some("controller.hinf_pi_ff.kp"), "{e}");
        let e = GainsFile::from_toml_str("schema = 7\n", "g.toml").unwrap_err();
        assert!(e.to_string().contains("g.toml"), "{e}");
    }
}
