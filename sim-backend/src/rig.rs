//! [`SimRig`]: the deterministic simulated rig, independent of any transport. The truth
//! plant (docs/plant.md §3) behind a DAC on its input and an encoder on its output.

use eha_control::model::truth::{TruthConfig, TruthError, TruthPlant};
use eha_hal::msg::{SAMPLE_VALID, SampleMsg, TruthMsg};
use thiserror::Error;

use crate::dac::{Dac, DacError};
use crate::fault::{FaultPlan, FaultSpec};
use crate::sensor::{Encoder, Noise, SensorError, SensorModel};

/// Everything that defines a simulated rig.
#[derive(Debug, Clone, PartialEq)]
pub struct SimRigConfig {
    /// Parameters and initial state of the truth plant (docs/plant.md §3).
    pub truth: TruthConfig,
    /// Plant period Ts [s]: one `step` advances the plant by this much.
    pub period: f64,
    /// The encoder on the plant's output.
    pub sensor: SensorModel,
    /// Width of the DAC on the plant's input [bits] (2 to 24).
    pub dac_bits: u32,
    /// DAC range +/- max_volts [V].
    pub max_volts: f64,
    /// Faults injected into the sensor output (empty: none).
    pub faults: Vec<FaultSpec>,
}

impl SimRigConfig {
    /// The rig described by a daemon configuration file (the same file both processes read).
    pub fn from_config(c: &eha_config::Config) -> Self {
        use eha_config::NoiseKind;
        let a = c.sensor.noise.amplitude;
        let noise = match c.sensor.noise.kind {
            NoiseKind::None => Noise::None,
            NoiseKind::Uniform => Noise::Uniform { half_width: a },
            NoiseKind::Gaussian => Noise::Gaussian { sigma: a },
        };
        Self {
            truth: c.truth_config(),
            period: c.period(),
            sensor: SensorModel {
                resolution: c.sensor.resolution,
                noise,
                delay_samples: c.sensor.delay_samples,
                seed: c.sensor.seed,
            },
            dac_bits: c.actuator.dac_bits,
            max_volts: c.actuator.max_volts,
            faults: Vec::new(),
        }
    }
}

impl Default for SimRigConfig {
    /// The thesis plant at 1 kHz, a 0.1 um encoder without noise or delay, a 16-bit DAC over
    /// +/- 10 V (docs/plant.md §3.6).
    fn default() -> Self {
        Self {
            truth: TruthConfig::default(),
            period: 1e-3,
            sensor: SensorModel {
                resolution: 1e-7,
                noise: Noise::None,
                delay_samples: 0,
                seed: 1,
            },
            dac_bits: 16,
            max_volts: 10.0,
            faults: Vec::new(),
        }
    }
}

/// Why a rig could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// The plant parameters are not meaningful.
    #[error(transparent)]
    Truth(#[from] TruthError),
    /// The encoder settings are not meaningful.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// The DAC settings are not meaningful.
    #[error(transparent)]
    Dac(#[from] DacError),
    /// The plant period [s] is not finite or shorter than 1 us.
    #[error("rig `period` = {0}: expected a finite period > 0 s of at least 1 us")]
    Period(f64),
}

/// What the rig publishes for one period: the truth and the encoder sample of the same seq.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// The plant's true state, published on `eha/I/truth`.
    pub truth: TruthMsg,
    /// What the encoder counter reports, published on `eha/I/sample`.
    pub sample: SampleMsg,
}

/// The simulated rig. `reset` and `step` are allocation-free and deterministic: the same
/// configuration and commands give the same outputs, bit for bit.
#[derive(Debug)]
pub struct SimRig {
    cfg: SimRigConfig,
    plant: TruthPlant,
    dac: Dac,
    encoder: Encoder,
    faults: FaultPlan,
    period_ns: u64,
    seq: u64,
    last: Output,
}

impl SimRig {
    /// Checks `cfg`, builds plant, DAC, encoder and fault plan, and resets the rig (seq 0).
    pub fn new(cfg: SimRigConfig) -> Result<Self, SimError> {
        if !(cfg.period.is_finite() && cfg.period >= 1e-6) {
            return Err(SimError::Period(cfg.period));
        }
        let plant = TruthPlant::new(cfg.truth)?;
        let dac = Dac::new(cfg.dac_bits, cfg.max_volts)?;
        let encoder = Encoder::new(cfg.sensor)?;
        let faults = FaultPlan::new(&cfg.faults, cfg.period);
        let period_ns = (cfg.period * 1e9).round() as u64;
        let blank = SampleMsg {
            seq: 0,
            t_ns: 0,
            counts: 0,
            flags: 0,
            run: 0,
        };
        let blank_truth = TruthMsg {
            seq: 0,
            t_ns: 0,
            x: 0.0,
            v: 0.0,
            p1: 0.0,
            p2: 0.0,
            u_applied: 0.0,
        };
        let mut rig = Self {
            cfg,
            plant,
            dac,
            encoder,
            faults,
            period_ns,
            seq: 0,
            last: Output {
                truth: blank_truth,
                sample: blank,
            },
        };
        rig.reset();
        Ok(rig)
    }

    /// The configuration the rig was built with.
    pub fn config(&self) -> &SimRigConfig {
        &self.cfg
    }

    /// Plant period Ts [s].
    pub fn period(&self) -> f64 {
        self.cfg.period
    }

    /// Seq of the latest output.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// The latest output.
    pub fn last(&self) -> Output {
        self.last
    }

    /// Plant at rest at x0, noise generator back to its seed, delay line filled with the rest
    /// reading; returns the output with seq 0.
    pub fn reset(&mut self) -> Output {
        self.plant.reset();
        self.faults.reset();
        self.seq = 0;
        let x = self.plant.state().x;
        let r = self.encoder.reset(x);
        self.last = self.output(r.counts, r.valid, 0.0);
        self.last
    }

    /// Applies `volts` (through the DAC) for one period, advances the plant and returns the
    /// output with the next seq.
    pub fn step(&mut self, volts: f64) -> Output {
        let u = self.dac.output(volts);
        self.plant.step(u, self.cfg.period);
        self.seq += 1;
        let r = self.encoder.measure(self.plant.state().x);
        self.last = self.output(r.counts, r.valid, u);
        self.last
    }

    fn output(&mut self, counts: i64, valid: bool, u_applied: f64) -> Output {
        let f = self
            .faults
            .apply(self.seq, counts, valid, self.cfg.sensor.resolution);
        let t_ns = self.seq.saturating_mul(self.period_ns);
        let s = self.plant.state();
        Output {
            truth: TruthMsg {
                seq: self.seq,
                t_ns,
                x: s.x,
                v: s.v,
                p1: s.p1,
                p2: s.p2,
                u_applied,
            },
            sample: SampleMsg {
                seq: self.seq,
                t_ns,
                counts: if f.valid { f.counts } else { 0 },
                flags: if f.valid { SAMPLE_VALID } else { 0 },
                run: 0,
            },
        }
    }
}

#[cfg(test)]
mod tests;
