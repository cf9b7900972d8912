//! The position sensor of the simulated rig (docs/plant.md §3.6): a Gurley LE18-style linear
//! encoder read by a quadrature counter. Position is counted from x = 0 at the reference
//! mark, `counts = round((x + n) / resolution)` with optional additive noise n, and the
//! reading may reach the daemon a whole number of periods late.

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal, Uniform};
use thiserror::Error;

/// A sensor setting that is not meaningful, named with its value and what is accepted.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("sensor `{field}` = {value}: expected {expected}")]
pub struct SensorError {
    /// The offending setting: `resolution`, `delay_samples` or `noise.amplitude`.
    pub field: &'static str,
    /// Its value ([m per count], periods, or [m]).
    pub value: f64,
    /// What the setting must be instead.
    pub expected: &'static str,
}

/// Additive measurement noise [m].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Noise {
    /// No noise: the reading is the quantised true position.
    None,
    /// Uniform on [-half_width, +half_width].
    Uniform {
        /// Half the width of the distribution [m], finite and >= 0.
        half_width: f64,
    },
    /// Zero-mean Gaussian with standard deviation sigma.
    Gaussian {
        /// Standard deviation [m], finite and >= 0.
        sigma: f64,
    },
}

/// Settings of the simulated encoder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Encoder resolution [m per count].
    pub resolution: f64,
    /// Noise added to the true position before quantisation.
    pub noise: Noise,
    /// Transport delay in whole periods.
    pub delay_samples: u32,
    /// Seed of the noise generator (runs are reproducible).
    pub seed: u64,
}

/// Largest accepted delay (the ring is allocated once, at construction).
pub const MAX_DELAY_SAMPLES: u32 = 100_000;

/// One raw reading of the counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reading {
    /// Encoder counts from the reference mark (0 when not valid).
    pub counts: i64,
    /// False when the position was not finite (the counter has nothing sensible to report).
    pub valid: bool,
}

enum NoiseSource {
    None,
    Uniform(Uniform<f64>),
    Gaussian(Normal<f64>),
}

impl core::fmt::Debug for NoiseSource {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            NoiseSource::None => "None",
            NoiseSource::Uniform(_) => "Uniform",
            NoiseSource::Gaussian(_) => "Gaussian",
        })
    }
}

/// Encoder, noise and delay; allocation-free after construction.
#[derive(Debug)]
pub struct Encoder {
    model: SensorModel,
    inv_resolution: f64,
    noise: NoiseSource,
    rng: StdRng,
    /// The last `delay_samples + 1` readings; `head` is the newest.
    ring: Box<[Reading]>,
    head: usize,
}

impl Encoder {
    /// Checks `model` and allocates the delay line; the readings start invalid until the
    /// first [`reset`](Self::reset).
    pub fn new(model: SensorModel) -> Result<Self, SensorError> {
        if !(model.resolution.is_finite() && model.resolution > 0.0) {
            return Err(SensorError {
                field: "resolution",
                value: model.resolution,
                expected: "a finite resolution > 0 m per count",
            });
        }
        if model.delay_samples > MAX_DELAY_SAMPLES {
            return Err(SensorError {
                field: "delay_samples",
                value: f64::from(model.delay_samples),
                expected: "at most 100000 periods",
            });
        }
        let bad_amplitude = |value: f64| SensorError {
            field: "noise.amplitude",
            value,
            expected: "a finite amplitude >= 0 m",
        };
        let noise = match model.noise {
            Noise::None => NoiseSource::None,
            Noise::Uniform { half_width: w } => {
                if !(w.is_finite() && w >= 0.0) {
                    return Err(bad_amplitude(w));
                }
                if w == 0.0 {
                    NoiseSource::None
                } else {
                    NoiseSource::Uniform(
                        Uniform::new_inclusive(-w, w).map_err(|_| bad_amplitude(w))?,
                    )
                }
            }
            Noise::Gaussian { sigma } => {
                if !(sigma.is_finite() && sigma >= 0.0) {
                    return Err(bad_amplitude(sigma));
                }
                if sigma == 0.0 {
                    NoiseSource::None
                } else {
                    NoiseSource::Gaussian(
                        Normal::new(0.0, sigma).map_err(|_| bad_amplitude(sigma))?,
                    )
                }
            }
        };
        let len = model.delay_samples as usize + 1;
        let blank = Reading {
            counts: 0,
            valid: false,
        };
        Ok(Self {
            model,
            inv_resolution: 1.0 / model.resolution,
            noise,
            rng: StdRng::seed_from_u64(model.seed),
            ring: vec![blank; len].into_boxed_slice(),
            head: 0,
        })
    }

    /// The settings the encoder was built with.
    pub fn model(&self) -> &SensorModel {
        &self.model
    }

    /// Back to the seed, with the delay line filled with the reading of `x` (the rig has been
    /// at rest there since before the run).
    pub fn reset(&mut self, x: f64) -> Reading {
        self.rng = StdRng::seed_from_u64(self.model.seed);
        let r = self.quantise(x);
        self.ring.fill(r);
        self.head = 0;
        r
    }

    /// Measures `x` now and returns what the counter reports this period (the reading of
    /// `delay_samples` periods ago).
    pub fn measure(&mut self, x: f64) -> Reading {
        let r = self.quantise(x);
        let n = self.ring.len();
        self.head = (self.head + 1) % n;
        self.ring[self.head] = r;
        // The oldest entry is the one after the head.
        self.ring[(self.head + 1) % n]
    }

    fn quantise(&mut self, x: f64) -> Reading {
        let noise = match &self.noise {
            NoiseSource::None => 0.0,
            NoiseSource::Uniform(d) => d.sample(&mut self.rng),
            NoiseSource::Gaussian(d) => d.sample(&mut self.rng),
        };
        let c = ((x + noise) * self.inv_resolution).round();
        if c.is_finite() {
            // `as` saturates at the i64 range, like a counter at its limit.
            Reading {
                counts: c as i64,
                valid: true,
            }
        } else {
            Reading {
                counts: 0,
                valid: false,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(noise: Noise, delay: u32, seed: u64) -> SensorModel {
        SensorModel {
            resolution: 1e-6,
            noise,
            delay_samples: delay,
            seed,
        }
    }

    #[test]
    fn quantises_to_the_nearest_count_from_the_reference_mark() {
        let mut e = Encoder::new(model(Noise::None, 0, 1)).unwrap();
        assert_eq!(
            e.reset(0.0),
            Reading {
                counts: 0,
                valid: true
            }
        );
        assert_eq!(e.measure(0.4e-6).counts, 0);
        assert_eq!(e.measure(0.6e-6).counts, 1);
        assert_eq!(e.measure(-0.6e-6).counts, -1);
        assert_eq!(e.measure(0.0123456).counts, 12346);
        assert!(!e.measure(f64::NAN).valid);
    }

    #[test]
    fn delay_returns_the_reading_of_d_periods_ago() {
        let mut e = Encoder::new(model(Noise::None, 3, 1)).unwrap();
        e.reset(0.0);
        let out: Vec<i64> = (1..=8)
            .map(|k| e.measure(f64::from(k) * 1e-6).counts)
            .collect();
        // Periods 1..3 still report the rest reading, then 1, 2, ... counts.
        assert_eq!(out, [0, 0, 0, 1, 2, 3, 4, 5]);
    }

    #[test]
    fn uniform_noise_is_bounded_and_reproducible() {
        let w = 5e-6;
        let mut a = Encoder::new(model(Noise::Uniform { half_width: w }, 0, 7)).unwrap();
        let mut b = Encoder::new(model(Noise::Uniform { half_width: w }, 0, 7)).unwrap();
        a.reset(0.0);
        b.reset(0.0);
        let mut distinct = std::collections::BTreeSet::new();
        for _ in 0..2000 {
            let (ra, rb) = (a.measure(0.0), b.measure(0.0));
            assert_eq!(ra, rb);
            assert!(ra.counts.abs() <= 5, "{ra:?}");
            distinct.insert(ra.counts);
        }
        // All of -5..=5 show up: it is noise, not a constant.
        assert_eq!(distinct.len(), 11);
    }

    #[test]
    fn gaussian_noise_has_the_configured_sigma() {
        let sigma = 20e-6;
        let mut e = Encoder::new(model(Noise::Gaussian { sigma }, 0, 3)).unwrap();
        e.reset(0.0);
        let n = 20_000;
        let xs: Vec<f64> = (0..n)
            .map(|_| e.measure(0.0).counts as f64 * 1e-6)
            .collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 4.0 * sigma / (n as f64).sqrt(), "mean {mean}");
        // Quantisation adds res^2/12, negligible here.
        assert!(
            (var.sqrt() / sigma - 1.0).abs() < 0.03,
            "sigma {}",
            var.sqrt()
        );
    }

    #[test]
    fn reset_replays_the_same_noise() {
        let mut e = Encoder::new(model(Noise::Gaussian { sigma: 1e-5 }, 2, 11)).unwrap();
        e.reset(0.0);
        let first: Vec<i64> = (0..50).map(|_| e.measure(0.0).counts).collect();
        e.reset(0.0);
        let again: Vec<i64> = (0..50).map(|_| e.measure(0.0).counts).collect();
        assert_eq!(first, again);
    }

    #[test]
    fn bad_settings_are_named() {
        let mut m = model(Noise::None, 0, 1);
        m.resolution = 0.0;
        assert_eq!(Encoder::new(m).unwrap_err().field, "resolution");
        let m = model(Noise::Gaussian { sigma: -1.0 }, 0, 1);
        assert_eq!(Encoder::new(m).unwrap_err().field, "noise.amplitude");
        let m = model(
            Noise::Uniform {
                half_width: f64::NAN,
            },
            0,
            1,
        );
        assert_eq!(Encoder::new(m).unwrap_err().field, "noise.amplitude");
        let m = model(Noise::None, MAX_DELAY_SAMPLES + 1, 1);
        assert_eq!(Encoder::new(m).unwrap_err().field, "delay_samples");
    }
}
