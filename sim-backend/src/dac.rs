//! The pump command's digital-to-analogue converter: bipolar, `bits` wide over
//! +/- `max_volts` (docs/plant.md §3.6: 16 bits over +/- 10 V), as the PCI-DAS1602/16 in offset
//! binary: code c in [-2^(bits-1), 2^(bits-1) - 1] gives c * LSB with LSB = 2 max / 2^bits.
//! Zero volts is a code, so a zero command is exactly zero; full positive scale is one LSB short.

use thiserror::Error;

/// A DAC setting that is not meaningful, named with its value and what is accepted.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("DAC `{field}` = {value}: expected {expected}")]
pub struct DacError {
    /// The offending setting: `dac_bits` or `max_volts`.
    pub field: &'static str,
    /// Its value (bits, or [V]).
    pub value: f64,
    /// What the setting must be instead.
    pub expected: &'static str,
}

/// The simulated DAC: quantises a command to its codes and saturates it at its range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dac {
    lsb: f64,
    min_code: f64,
    max_code: f64,
}

impl Dac {
    /// A DAC `bits` wide (2 to 24) over +/- `max_volts` [V] (finite, > 0).
    pub fn new(bits: u32, max_volts: f64) -> Result<Self, DacError> {
        if !(2..=24).contains(&bits) {
            return Err(DacError {
                field: "dac_bits",
                value: f64::from(bits),
                expected: "an integer from 2 to 24",
            });
        }
        if !(max_volts.is_finite() && max_volts > 0.0) {
            return Err(DacError {
                field: "max_volts",
                value: max_volts,
                expected: "a finite voltage > 0 V",
            });
        }
        let half = f64::from(1u32 << (bits - 1));
        Ok(Self {
            lsb: max_volts / half,
            min_code: -half,
            max_code: half - 1.0,
        })
    }

    /// Volts per code [V]: `max_volts / 2^(bits-1)`.
    pub fn lsb(&self) -> f64 {
        self.lsb
    }

    /// The voltage the DAC puts out for the command `volts`: rounded to the nearest code and
    /// saturated at the code range. A non-finite command gives 0 V (the safe output).
    pub fn output(&self, volts: f64) -> f64 {
        if !volts.is_finite() {
            return 0.0;
        }
        (volts / self.lsb)
            .round()
            .clamp(self.min_code, self.max_code)
            * self.lsb
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_bits_over_ten_volts() {
        let dac = Dac::new(16, 10.0).unwrap();
        let lsb = 20.0 / 65536.0;
        assert_eq!(dac.lsb(), lsb);
        assert_eq!(dac.output(0.0), 0.0);
        // Below half an LSB rounds to zero, above it to one LSB.
        assert_eq!(dac.output(0.49 * lsb), 0.0);
        assert_eq!(dac.output(0.51 * lsb), lsb);
        assert_eq!(dac.output(-0.51 * lsb), -lsb);
        assert_eq!(dac.output(10.0), 10.0 - lsb);
        assert_eq!(dac.output(25.0), 10.0 - lsb);
        assert_eq!(dac.output(-10.0), -10.0);
        assert_eq!(dac.output(-25.0), -10.0);
        assert_eq!(dac.output(f64::NAN), 0.0);
        assert_eq!(dac.output(f64::INFINITY), 0.0);
        // Every output is a whole number of LSBs and within half an LSB of the command.
        for i in 0..1000 {
            let u = -9.9 + 0.0198 * f64::from(i);
            let y = dac.output(u);
            assert!((y - u).abs() <= 0.5 * lsb + 1e-15);
            assert_eq!((y / lsb).fract(), 0.0);
        }
    }

    #[test]
    fn bad_settings_are_named() {
        assert_eq!(Dac::new(1, 10.0).unwrap_err().field, "dac_bits");
        assert_eq!(Dac::new(25, 10.0).unwrap_err().field, "dac_bits");
        assert_eq!(Dac::new(16, 0.0).unwrap_err().field, "max_volts");
        assert_eq!(Dac::new(16, f64::NAN).unwrap_err().field, "max_volts");
    }
}
