//! EHA parameters (docs/plant.md §2) and the quantities derived from them.
//!
//! V0 and Kv are not typed in: the thesis prints only the discrete entries A(3,2) and B(3) of
//! the Appendix D model, so both are backed out of those printed numbers here.

use thiserror::Error;

/// A parameter that is not physically meaningful, named with its value and the accepted range.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("parameter `{field}` = {value}: expected {expected}")]
pub struct ParamError {
    /// The field's name in [`EhaParams`] (the `[plant]` key of eha-config, except
    /// `max_volts`, which is `actuator.max_volts` there).
    pub field: &'static str,
    /// The value refused.
    pub value: f64,
    /// What an accepted value is, in words.
    pub expected: &'static str,
}

/// Physical parameters of the pump-controlled EHA. SI units; the control input is volts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EhaParams {
    /// Moving mass M [kg].
    pub mass: f64,
    /// Piston area Ap [m^2].
    pub piston_area: f64,
    /// Pump displacement Dp [m^3/rad].
    pub pump_displacement: f64,
    /// Effective bulk modulus beta_e [Pa].
    pub bulk_modulus: f64,
    /// Lumped cross-port leakage coefficient CT [m^3/(s Pa)].
    pub leakage: f64,
    /// Linear viscous friction eta of Appendix C [N s/m].
    pub viscous_friction: f64,
    /// Quadratic friction coefficient a1 of (D.4), `Ff = a2 v + sgn(v)(a1 v^2 + a3)`
    /// [N s^2/m^2]; a documented estimate (the thesis prints no value).
    pub a1: f64,
    /// Linear friction coefficient a2 of (D.4) [N s/m]; negative in the thesis (-1450): the
    /// friction falls with speed at low speeds.
    pub a2: f64,
    /// Coulomb friction a3 of (D.4) [N]; a documented estimate.
    pub a3: f64,
    /// Sampling period of the printed Appendix D model [s].
    pub printed_ts: f64,
    /// Printed A(3,2) of the Appendix D model (-78.10), from which V0 is derived.
    pub printed_a32: f64,
    /// Printed B(3) of the Appendix D model (1.07 per volt), from which Kv is derived.
    pub printed_b3: f64,
    /// Full stroke [m]; the piston moves +/- stroke/2 about mid-stroke.
    pub stroke: f64,
    /// Make-up accumulator pressure P_acc [Pa].
    pub accumulator_pressure: f64,
    /// Command saturation [V].
    pub max_volts: f64,
}

impl EhaParams {
    /// The thesis's values (docs/plant.md §2.1); a1 and a3 are the documented estimates.
    pub const THESIS: EhaParams = EhaParams {
        mass: 20.0,
        piston_area: 5.05e-4,
        pump_displacement: 1.6925e-7,
        bulk_modulus: 2.1e8,
        leakage: 5e-13,
        viscous_friction: 760.0,
        a1: 28776.0,
        a2: -1450.0,
        a3: 29.0,
        printed_ts: 0.001,
        printed_a32: -78.10,
        printed_b3: 1.07,
        stroke: 0.12,
        accumulator_pressure: 344_738.0,
        max_volts: 10.0,
    };

    /// Checks every field; the first bad one is named.
    pub fn validate(&self) -> Result<(), ParamError> {
        let positive = [
            ("mass", self.mass),
            ("piston_area", self.piston_area),
            ("pump_displacement", self.pump_displacement),
            ("bulk_modulus", self.bulk_modulus),
            ("printed_ts", self.printed_ts),
            ("printed_b3", self.printed_b3),
            ("stroke", self.stroke),
            ("accumulator_pressure", self.accumulator_pressure),
            ("max_volts", self.max_volts),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ParamError {
                    field,
                    value,
                    expected: "a finite number > 0",
                });
            }
        }
        let non_negative = [
            ("leakage", self.leakage),
            ("viscous_friction", self.viscous_friction),
            ("a1", self.a1),
            ("a3", self.a3),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ParamError {
                    field,
                    value,
                    expected: "a finite number >= 0",
                });
            }
        }
        if !self.a2.is_finite() {
            return Err(ParamError {
                field: "a2",
                value: self.a2,
                expected: "a finite number",
            });
        }
        if !(self.printed_a32.is_finite() && self.printed_a32 < 0.0) {
            return Err(ParamError {
                field: "printed_a32",
                value: self.printed_a32,
                expected: "a finite number < 0 (a stiffness term)",
            });
        }
        let v0 = self.v0();
        if !(v0.is_finite() && v0 > 0.0) {
            return Err(ParamError {
                field: "printed_a32",
                value: self.printed_a32,
                expected: "a value giving a positive chamber volume V0 (2 Ap^2 + a2 CT > 0)",
            });
        }
        if self.piston_area * self.stroke / 2.0 >= v0 {
            return Err(ParamError {
                field: "stroke",
                value: self.stroke,
                expected: "a stroke whose half-swept volume Ap*stroke/2 is below V0",
            });
        }
        Ok(())
    }

    /// Chamber volume at mid-stroke V0 [m^3], from the printed A(3,2) of (D.7):
    /// A(3,2) = -Ts (2 Ap^2 + a2 CT) beta_e / (M V0).
    pub fn v0(&self) -> f64 {
        let ap = self.piston_area;
        -self.printed_ts * (2.0 * ap * ap + self.a2 * self.leakage) * self.bulk_modulus
            / (self.mass * self.printed_a32)
    }

    /// Pump speed per volt Kv [rad/s/V], from the printed B(3) of (D.10):
    /// B(3) = 2 Ts Ap Dp beta_e / (M V0) per rad/s, times Kv per volt.
    pub fn kv(&self) -> f64 {
        let per_rad_s =
            2.0 * self.printed_ts * self.piston_area * self.pump_displacement * self.bulk_modulus
                / (self.mass * self.v0());
        self.printed_b3 / per_rad_s
    }

    /// Piston speed at full command [m/s]: Dp Kv u_max / Ap.
    pub fn max_speed(&self) -> f64 {
        self.pump_displacement * self.kv() * self.max_volts / self.piston_area
    }

    /// Hydraulic natural frequency sqrt(2 beta_e Ap^2 / (M V0)) [rad/s].
    pub fn hydraulic_natural_frequency(&self) -> f64 {
        (2.0 * self.bulk_modulus * self.piston_area * self.piston_area / (self.mass * self.v0()))
            .sqrt()
    }

    /// Ideal velocity feedforward gain Ap / (Dp Kv) [V per m/s] (docs/plant.md §2.2).
    pub fn velocity_feedforward_gain(&self) -> f64 {
        self.piston_area / (self.pump_displacement * self.kv())
    }
}

impl Default for EhaParams {
    fn default() -> Self {
        Self::THESIS
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn v0_and_kv_come_out_of_the_printed_model() {
        let p = EhaParams::THESIS;
        p.validate().unwrap();
        assert_relative_eq!(p.v0(), 6.8475e-5, max_relative = 1e-4);
        assert_relative_eq!(p.kv(), 40.82, max_relative = 1e-4);
    }

    #[test]
    fn derived_speed_and_frequency_match_plant_md() {
        let p = EhaParams::THESIS;
        assert_relative_eq!(p.max_speed(), 0.137, max_relative = 2e-3);
        assert_relative_eq!(p.hydraulic_natural_frequency(), 279.7, max_relative = 1e-3);
        assert_relative_eq!(p.velocity_feedforward_gain(), 73.1, max_relative = 1e-3);
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut p = EhaParams::THESIS;
        p.mass = f64::NAN;
        let e = p.validate().unwrap_err();
        assert_eq!(e.field, "mass");
        assert!(e.to_string().contains("mass"), "{e}");

        let mut p = EhaParams::THESIS;
        p.printed_a32 = 5.0;
        assert_eq!(p.validate().unwrap_err().field, "printed_a32");

        let mut p = EhaParams::THESIS;
        p.stroke = 1.0;
        assert_eq!(p.validate().unwrap_err().field, "stroke");
    }
}
