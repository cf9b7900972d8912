//! Design configuration of the HPCS of Appendix B (offline synthesis only).

use eha_control::model::hpcs::HpcsParams;
use serde::{Deserialize, Serialize};

use crate::ConfigError;

/// The shipped HPCS design configuration.
pub const EMBEDDED_HPCS: &str = include_str!("../shipped/hpcs.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// A design configuration of the Appendix B HPCS (`eha-synth --config hpcs.toml`).
pub struct HpcsConfig {
    /// Schema version; this build reads 1.
    pub schema: u32,
    /// `[hpcs]`: the plant, the reference model and the period.
    pub hpcs: HpcsPlantConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// The Appendix B plant `G(s) = plant_gain / (s^3 + plant_damping s^2 + plant_stiffness s)`
/// (volts in, LVDT volts out) and the reference model `xr' = -reference_pole xr + w`,
/// `yr = reference_output_gain xr` of (B.2).
pub struct HpcsPlantConfig {
    /// Numerator of G(s) [1/s^3].
    pub plant_gain: f64,
    /// s^2 coefficient of G(s)'s denominator [1/s].
    pub plant_damping: f64,
    /// s coefficient of G(s)'s denominator [1/s^2].
    pub plant_stiffness: f64,
    /// Pole of the reference model [rad/s].
    pub reference_pole: f64,
    /// Output gain of the reference model.
    pub reference_output_gain: f64,
    /// Sampling period [s].
    pub ts: f64,
}

impl HpcsConfig {
    /// Reads, parses and validates a file.
    pub fn load(path: &std::path::Path) -> Result<HpcsConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<HpcsConfig, ConfigError> {
        let config: HpcsConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        config.check(origin)?;
        Ok(config)
    }

    /// The shipped Appendix B configuration.
    pub fn embedded_default() -> HpcsConfig {
        Self::from_toml_str(EMBEDDED_HPCS, "embedded hpcs.toml")
            .expect("the embedded hpcs.toml is valid (tested)")
    }

    fn check(&self, origin: &str) -> Result<(), ConfigError> {
        let invalid = |field: &str, value: String, expected: &str| ConfigError::Invalid {
            origin: origin.to_string(),
            field: field.into(),
            value,
            expected: expected.into(),
        };
        if self.schema != 1 {
            return Err(invalid(
                "schema",
                self.schema.to_string(),
                "1 (the HPCS schema this build reads)",
            ));
        }
        self.params().validate().map_err(|e| match e {
            eha_control::analysis::AnalysisError::Argument {
                name,
                value,
                expected,
            } => invalid(&hpcs_field(name), value.to_string(), expected),
            other => invalid("hpcs", String::new(), &other.to_string()),
        })?;
        let ts = self.hpcs.ts;
        if !(ts.is_finite() && ts > 0.0 && ts <= 1.0) {
            return Err(invalid(
                "hpcs.ts",
                ts.to_string(),
                "a sampling period in (0, 1] s",
            ));
        }
        Ok(())
    }

    /// The parameters as the maths crate takes them.
    pub fn params(&self) -> HpcsParams {
        let h = &self.hpcs;
        HpcsParams {
            gain: h.plant_gain,
            damping: h.plant_damping,
            stiffness: h.plant_stiffness,
            reference_pole: h.reference_pole,
            reference_output_gain: h.reference_output_gain,
        }
    }

    /// Hash of everything that defines the design model, as `Config::plant_hash` does for the EHA.
    pub fn plant_hash(&self) -> String {
        let h = &self.hpcs;
        crate::gains::sha256_tag(&format!(
            "hpcs-plant/1 gain={:?} damping={:?} stiffness={:?} reference_pole={:?} \
             reference_output_gain={:?} ts={:?}",
            h.plant_gain,
            h.plant_damping,
            h.plant_stiffness,
            h.reference_pole,
            h.reference_output_gain,
            h.ts
        ))
    }
}

/// The TOML key of an `HpcsParams` field.
fn hpcs_field(name: &str) -> String {
    let key = match name {
        "gain" | "damping" | "stiffness" => format!("plant_{name}"),
        other => other.to_string(),
    };
    format!("hpcs.{key}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_is_the_thesis_plant() {
        let c = HpcsConfig::embedded_default();
        assert_eq!(c.params(), HpcsParams::THESIS);
        assert_eq!(c.hpcs.ts, eha_control::model::hpcs::TS_APPENDIX_B);
    }

    #[test]
    fn bad_values_name_the_field() {
        let text = EMBEDDED_HPCS.replace("plant_gain = 422000.0", "plant_gain = -1.0");
        let e = HpcsConfig::from_toml_str(&text, "h.toml").unwrap_err();
        assert_eq!(e.field(), Some("hpcs.plant_gain"), "{e}");
        let text = EMBEDDED_HPCS.replace("ts = 0.03", "ts = nan");
        let e = HpcsConfig::from_toml_str(&text, "h.toml").unwrap_err();
        assert_eq!(e.field(), Some("hpcs.ts"), "{e}");
        let e = HpcsConfig::from_toml_str("schema = 1\n", "h.toml").unwrap_err();
        assert!(e.to_string().contains("h.toml"), "{e}");
    }

    #[test]
    fn hash_follows_the_period() {
        let a = HpcsConfig::embedded_default();
        let mut b = a.clone();
        b.hpcs.ts = 0.003;
        assert_ne!(a.plant_hash(), b.plant_hash());
    }
}
