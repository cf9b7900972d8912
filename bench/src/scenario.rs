//! The scenarios of the comparison (docs/plant.md §6 and §7, thesis Ch. 4 and App. D): which
//! reference, plant and sensor each run uses, and how its metrics are read.

use eha_config::{Config, NoiseKind, ReferenceConfig, SimMode};

/// What a scenario measures.
#[derive(Debug, Clone, PartialEq)]
pub enum Measure {
    /// Tracking metrics; the settling time, when meaningful, is taken from `settle_from` [s]
    /// into a band of `settle_band` [m].
    Tracking {
        /// Start of the settling-time count [s]; None: no settling time.
        settle_from: Option<f64>,
        /// Half-width of the settling band [m].
        settle_band: f64,
    },
    /// Amplitude ratio and phase per stepped-sine segment, -3 dB bandwidth.
    FrequencyResponse,
}

/// One scenario: a reference and plant/sensor settings, run for every controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Stable identifier (CLI, file names, JSON keys).
    pub id: &'static str,
    /// Heading in the report.
    pub title: String,
    /// The reference every controller tracks.
    pub reference: ReferenceConfig,
    /// Run length [s].
    pub duration: f64,
    /// Friction drift amplitude (plant.drift.amplitude; 0.1 = +/-10 %).
    pub drift: f64,
    /// Additive sensor noise (kind, amplitude [m]); None keeps the encoder noise-free.
    pub noise: Option<(NoiseKind, f64)>,
    /// How the run is read.
    pub measure: Measure,
    /// What the thesis shows for this scenario, for the report.
    pub thesis: &'static str,
}

/// The stepped-sine plan of the frequency-response scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct FreqPlan {
    /// Amplitude A of `A (1 - cos w t)` [m].
    pub amplitude: f64,
    /// Frequencies w, in the order run [rad/s].
    pub freqs_rad_s: Vec<f64>,
    /// Measured periods per frequency.
    pub cycles: u32,
    /// Settling periods per frequency (at least), and at least `settle_s` seconds.
    pub settle_cycles: u32,
    /// Least settling time per frequency [s].
    pub settle_s: f64,
}

/// `n` frequencies spaced evenly in log from `lo` to `hi` (both included).
pub fn log_spaced(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    match n {
        0 => Vec::new(),
        1 => vec![lo],
        _ => (0..n)
            .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64))
            .collect(),
    }
}

impl FreqPlan {
    /// The full sweep: 20 frequencies from 5 to 1000 rad/s at 0.5 mm, each after at least 4
    /// periods and 0.3 s of settling (about ten closed-loop time constants of the slowest loop
    /// here, the PID at about 30 rad/s), 8 measured periods: about 64 s per controller.
    pub fn full() -> Self {
        FreqPlan {
            amplitude: 5e-4,
            freqs_rad_s: log_spaced(5.0, 1000.0, 20),
            cycles: 8,
            settle_cycles: 4,
            settle_s: 0.3,
        }
    }

    /// The CI sweep: 8 frequencies from 10 to 600 rad/s, shorter settling.
    pub fn quick() -> Self {
        FreqPlan {
            amplitude: 5e-4,
            freqs_rad_s: log_spaced(10.0, 600.0, 8),
            cycles: 3,
            settle_cycles: 2,
            settle_s: 0.08,
        }
    }

    /// The stepped-sine reference of this plan.
    pub fn reference(&self) -> ReferenceConfig {
        ReferenceConfig::SteppedSine {
            amplitude: self.amplitude,
            freqs_rad_s: self.freqs_rad_s.clone(),
            cycles: self.cycles,
            settle_cycles: self.settle_cycles,
            settle_s: self.settle_s,
        }
    }

    /// Length of the sweep [s], from the same segment arithmetic ehad runs.
    pub fn duration(&self) -> Result<f64, String> {
        eha_control::reference::SteppedSine::new(
            self.amplitude,
            &self.freqs_rad_s,
            self.cycles,
            self.settle_cycles,
            self.settle_s,
        )
        .map(|s| s.duration())
        .map_err(|e| e.to_string())
    }
}

/// The sensor noise of the D.7 analogue: uniform +/-10 um. The thesis's "+/-0.004" has no unit
/// and cannot be metres (4 mm on a 20 mm move would swamp every controller, and its Fig. D.8 shows
/// errors far below that); +/-10 um is the noise floor of a good analogue position transducer
/// on this 0.12 m stroke (about 0.01 % of full scale, a few LSB of a 16-bit ADC at 1.8 um/LSB),
/// 100 counts of the 0.1 um encoder: large enough to reach the derivative and estimator paths,
/// small against the 0.4 mm settling band.
pub const DEFAULT_NOISE_M: f64 = 1e-5;

impl Scenario {
    /// Quasi-step train (Ch. 4, Figs 4.1-4.3): 0 -> 10 mm at 0.25 s, -> 0 at 1.25 s, -> 10 mm at
    /// 2.25 s, 50 ms quintic ramps, 3 s. Settling after the last step, 2 % of its height.
    pub fn quasi_step() -> Self {
        Scenario {
            id: "quasi_step",
            title: "Quasi-step train (0 -> 10 mm -> 0 -> 10 mm, 50 ms quintic ramps, 3 s)".into(),
            reference: ReferenceConfig::QuasiStep {
                steps: vec![[0.25, 0.01], [1.25, 0.0], [2.25, 0.01]],
                ramp: 0.05,
            },
            duration: 3.0,
            drift: 0.0,
            noise: None,
            measure: Measure::Tracking {
                settle_from: Some(2.25),
                settle_band: 2e-4,
            },
            thesis: "Figs 4.1-4.3: error axes +/-4e-3 m; RSMC tracks best, the linear \
                     controllers (H2, H-inf PI+FF) oscillate at the end of each stroke.",
        }
    }

    /// Sine `0.01 (1 - cos 2 pi t)`, 3 s (Ch. 4, Figs 4.4-4.6).
    pub fn sine() -> Self {
        Scenario {
            id: "sine",
            title: "Sine r = 0.01 (1 - cos 2 pi t), 1 Hz, 3 s".into(),
            reference: ReferenceConfig::Sine {
                amplitude: 0.01,
                freq_hz: 1.0,
            },
            duration: 3.0,
            drift: 0.0,
            noise: None,
            measure: Measure::Tracking {
                settle_from: None,
                settle_band: 0.0,
            },
            thesis: "Figs 4.4-4.6: error axes +/-3e-3 m; RSMC best, then H-inf PI+FF, then H2.",
        }
    }

    fn d4_base(id: &'static str, title: &str, thesis: &'static str) -> Self {
        Scenario {
            id,
            title: title.into(),
            reference: ReferenceConfig::D4 { scale: 0.2 },
            duration: 1.0,
            drift: 0.0,
            noise: None,
            // D.4 arrives at 0.02 m at 0.2 s: settling from t = 0 into 2 % of the travel.
            measure: Measure::Tracking {
                settle_from: Some(0.0),
                settle_band: 4e-4,
            },
            thesis,
        }
    }

    /// D.4 at scale 0.2 (0.02 m), nominal plant, 1 s.
    pub fn d4() -> Self {
        Self::d4_base(
            "d4",
            "D.4 at 0.02 m, nominal plant, 1 s",
            "D.5 (experiment): RSMC \"2-norm\" 0.0012 vs Wang 2008 0.0014, 14.3 % better \
             (the figure behaves like an RMS); C.4: H-inf PI+FF error under 3.6 % of the \
             displacement.",
        )
    }

    /// D.4 with the +/-10 % friction drift of D.2.2.
    pub fn d4_drift() -> Self {
        let mut s = Self::d4_base(
            "d4_drift",
            "D.4 at 0.02 m, friction drift +/-10 % (D.2.2), 1 s",
            "Figs D.4-D.6 (simulation with uncertainties): RSMC error below Wang 2008's; \
             D.5: 0.0012 vs 0.0014 (14.3 %).",
        );
        s.drift = 0.1;
        s
    }

    /// D.4 with drift and additive sensor noise (the D.7 analogue), uniform +/-`noise_m`.
    pub fn d4_noise(noise_m: f64) -> Self {
        let mut s = Self::d4_base(
            "d4_noise",
            &format!(
                "D.4 at 0.02 m, friction drift +/-10 % and sensor noise uniform +/-{:.1} um, 1 s",
                noise_m * 1e6
            ),
            "Figs D.7-D.8: with transducer noise the RSMC error stays acceptable and below \
             Wang 2008's.",
        );
        s.drift = 0.1;
        s.noise = Some((NoiseKind::Uniform, noise_m));
        s
    }

    /// Frequency response by stepped sines (Fig. 4.7).
    pub fn frequency_response(plan: &FreqPlan) -> Result<Self, String> {
        let duration = plan.duration()?;
        let (lo, hi) = (
            plan.freqs_rad_s
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min),
            plan.freqs_rad_s.iter().copied().fold(0.0, f64::max),
        );
        Ok(Scenario {
            id: "freq",
            title: format!(
                "Frequency response: stepped sines {:.2} mm (1 - cos), {} frequencies {lo:.0}..{hi:.0} rad/s",
                plan.amplitude * 1e3,
                plan.freqs_rad_s.len()
            ),
            reference: plan.reference(),
            // One period more than the sweep, so the last segment is recorded whole.
            duration: (duration * 1e3).ceil() / 1e3 + 1e-3,
            drift: 0.0,
            noise: None,
            measure: Measure::FrequencyResponse,
            thesis: "Fig. 4.7: RSMC flat up to 220 rad/s, then drops; H-inf PI+FF and H2 show \
                     a resonance peak; with a +/-3 dB band H-inf PI+FF has the widest bandwidth.",
        })
    }

    /// Every scenario, in report order.
    pub fn all(plan: &FreqPlan, noise_m: f64) -> Result<Vec<Self>, String> {
        Ok(vec![
            Self::quasi_step(),
            Self::sine(),
            Self::d4(),
            Self::d4_drift(),
            Self::d4_noise(noise_m),
            Self::frequency_response(plan)?,
        ])
    }

    /// The run configuration: `base` with this scenario's reference, plant and sensor fields,
    /// lockstep, its own shared-memory instance. Validated, so a bad scenario is caught here.
    pub fn config(&self, base: &Config, instance: &str) -> Result<Config, String> {
        let mut c = base.clone();
        c.reference = self.reference.clone();
        c.run.duration = self.duration;
        c.plant.drift.amplitude = self.drift;
        match self.noise {
            Some((kind, amplitude)) => {
                c.sensor.noise.kind = kind;
                c.sensor.noise.amplitude = amplitude;
            }
            None => {
                c.sensor.noise.kind = NoiseKind::None;
                c.sensor.noise.amplitude = 0.0;
            }
        }
        c.backend.sim.mode = SimMode::Lockstep;
        c.backend.sim.spawn = true;
        c.backend.sim.instance = instance.to_string();
        // Parallel runs: let the scheduler place each loop and simulator instead of pinning
        // every run's loop to the same CPU.
        c.control_loop.cpu = None;
        c.check(&format!("scenario {}", self.id))
            .map_err(|e| e.to_string())?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn log_spacing_hits_both_ends_with_a_constant_ratio() {
        let w = log_spaced(5.0, 1000.0, 18);
        assert_eq!(w.len(), 18);
        assert_relative_eq!(w[0], 5.0);
        assert_relative_eq!(w[17], 1000.0, max_relative = 1e-12);
        let q = w[1] / w[0];
        for p in w.windows(2) {
            assert_relative_eq!(p[1] / p[0], q, max_relative = 1e-12);
        }
    }

    #[test]
    fn every_scenario_makes_a_valid_lockstep_config() {
        let base = Config::embedded_default();
        for s in Scenario::all(&FreqPlan::full(), DEFAULT_NOISE_M).unwrap() {
            let c = s.config(&base, "bench-test").unwrap();
            assert_eq!(c.backend.sim.mode, SimMode::Lockstep);
            assert_eq!(c.run.duration, s.duration);
            // Round trip through TOML, as ehad reads it.
            let back = Config::from_toml_str(&c.to_toml_string(), "round trip").unwrap();
            assert_eq!(back, c);
        }
    }

    #[test]
    fn the_sweep_fits_in_minutes_and_records_its_last_segment() {
        let plan = FreqPlan::full();
        let s = Scenario::frequency_response(&plan).unwrap();
        let sweep = plan.duration().unwrap();
        assert!(s.duration > sweep && s.duration < sweep + 2e-3);
        assert!(sweep < 90.0, "{sweep} s");
    }

    #[test]
    fn a_bad_stepped_sine_is_refused_naming_the_field() {
        let base = Config::embedded_default();
        let mut plan = FreqPlan::quick();
        plan.freqs_rad_s[3] = 4000.0; // above Nyquist at 1 kHz (3141.6 rad/s)
        let mut c = base.clone();
        c.reference = plan.reference();
        let e = c.check("test").unwrap_err().to_string();
        assert!(
            e.contains("`reference.freqs_rad_s[3]` = 4000") && e.contains("Nyquist"),
            "{e}"
        );
        for (edit, field) in [
            (
                (|p: &mut FreqPlan| p.amplitude = 0.05) as fn(&mut FreqPlan),
                "reference.amplitude",
            ),
            (|p: &mut FreqPlan| p.cycles = 0, "reference.cycles"),
            (|p: &mut FreqPlan| p.settle_s = -1.0, "reference.settle_s"),
            (
                |p: &mut FreqPlan| p.freqs_rad_s.clear(),
                "reference.freqs_rad_s",
            ),
        ] {
            let mut p = FreqPlan::quick();
            edit(&mut p);
            c.reference = p.reference();
            let e = c.check("test").unwrap_err();
            assert_eq!(e.field(), Some(field), "{e}");
        }
    }

    #[test]
    fn a_stepped_sine_file_parses_with_and_without_settle_s() {
        let base = Config::embedded_default().to_toml_string();
        let i = base.find("[reference]").unwrap();
        let j = i + base[i..].find("\n[").unwrap_or(base.len() - i);
        let with = |body: &str| format!("{}[reference]\n{body}{}", &base[..i], &base[j..]);
        let text = with(
            "kind = \"stepped_sine\"\namplitude = 5e-4\nfreqs_rad_s = [10.0, 100.0]\n\
             cycles = 3\nsettle_cycles = 2\n",
        );
        let c = Config::from_toml_str(&text, "t").unwrap();
        assert!(matches!(
            c.reference,
            ReferenceConfig::SteppedSine { settle_s, .. } if settle_s == 0.0
        ));
        let typo = with(
            "kind = \"stepped_sine\"\namplitude = 5e-4\nfreqs_rad_s = [10.0]\ncycles = 3\n\
             settle_cycles = 2\nsetle_s = 1\n",
        );
        let e = Config::from_toml_str(&typo, "t").unwrap_err().to_string();
        assert!(e.contains("setle_s"), "{e}");
    }
}
