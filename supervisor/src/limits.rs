//! The supervisor's limits: [`SupervisorConfig`] as the operator writes it (`[supervisor]` of
//! the configuration), and [`Limits`], the same plus what is derived from it in loop units,
//! built in one place ([`Limits::new`]).

use serde::{Deserialize, Serialize};

/// Most overruns a burst may count (the supervisor keeps their ticks in a fixed array).
pub const MAX_OVERRUN_BURST: u32 = 64;

/// The safety supervisor's limits as configured (`[supervisor]`). Every key may be omitted
/// (the default is the shipped value, see the configuration crate's `shipped/sim.toml` for
/// the reasons). The configuration crate validates them against the rest of the
/// configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Lower soft position limit [m] (mid-stroke is 0), inside the stroke: the measured
    /// position and the reference must stay in [soft_min, soft_max].
    pub soft_min: f64,
    /// Upper soft position limit [m].
    pub soft_max: f64,
    /// Following error limit at rest [m]: |r - y| <= min_ferror + ferror_per_speed |dr|
    /// (LinuxCNC's MIN_FERROR).
    pub min_ferror: f64,
    /// Growth of the following error limit with the reference speed [s] (m per m/s; the
    /// slope of LinuxCNC's FERROR ramp).
    pub ferror_per_speed: f64,
    /// Periods in a row without a new sample (same sequence number) before the sensor is
    /// stale [periods].
    pub stale_periods: u32,
    /// Periods in a row with a new sample but the same reading while the pump was commanded
    /// at least `frozen_min_volts` before the reading counts as frozen (also "stale")
    /// [periods].
    pub frozen_periods: u32,
    /// Smallest |command| under which an unchanged reading counts towards `frozen_periods`
    /// [V].
    pub frozen_min_volts: f64,
    /// A position step between two samples larger than this factor times what the pump's
    /// maximum speed allows in the periods between them is a sensor fault [1].
    pub jump_speed_factor: f64,
    /// Trip when the command has been clamped at +/- max_volts for longer than this [s].
    pub saturation_trip_s: f64,
    /// Slew-rate limit of the command [V per period] (a limiter).
    pub slew_v_per_period: f64,
    /// Trip when the slew limiter has been active for longer than this [s]; omitted: never.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slew_trip_s: Option<f64>,
    /// Trip on this many overruns within `overrun_window` periods (real-time mode)
    /// [overruns], 1 to [`MAX_OVERRUN_BURST`].
    pub overrun_burst: u32,
    /// The window of `overrun_burst` [periods].
    pub overrun_window: u32,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            soft_min: -0.055,
            soft_max: 0.055,
            min_ferror: 0.012,
            ferror_per_speed: 0.1,
            stale_periods: 100,
            frozen_periods: 25,
            frozen_min_volts: 1.0,
            jump_speed_factor: 3.0,
            saturation_trip_s: 0.5,
            slew_v_per_period: 20.0,
            slew_trip_s: None,
            overrun_burst: 50,
            overrun_window: 500,
        }
    }
}

/// The supervisor's limits in loop units: the configured ones and what follows from them,
/// the control period and the rig, derived once by [`Limits::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// The configured limits, `overrun_burst` clamped to 1..=[`MAX_OVERRUN_BURST`] (a valid
    /// configuration is already inside).
    pub config: SupervisorConfig,
    /// The pump's top speed Dp Kv u_max / Ap [m/s] (docs/plant.md §2.2).
    pub max_speed: f64,
    /// Largest position step per plant period before it is a jump [m]:
    /// `jump_speed_factor` x `max_speed` x Ts.
    pub max_step_per_period: f64,
    /// The command's saturation [V] (the actuator's `max_volts`).
    pub max_volts: f64,
    /// Trip after more than this many saturated periods in a row [periods]:
    /// `saturation_trip_s` / Ts, rounded, at least 1.
    pub saturation_periods: u64,
    /// Trip after more than this many slew-limited periods in a row [periods]:
    /// `slew_trip_s` / Ts, rounded, at least 1; `None`: never.
    pub slew_trip_periods: Option<u64>,
}

impl Limits {
    /// The limits for control period `period_s` [s], a pump whose top speed is
    /// `max_speed` [m/s] and a command saturated at +/- `max_volts` [V].
    pub fn new(config: SupervisorConfig, period_s: f64, max_speed: f64, max_volts: f64) -> Limits {
        let periods = |t: f64| (t / period_s).round().max(1.0) as u64;
        Limits {
            config: SupervisorConfig {
                overrun_burst: config.overrun_burst.clamp(1, MAX_OVERRUN_BURST),
                ..config
            },
            max_speed,
            max_step_per_period: config.jump_speed_factor * max_speed * period_s,
            max_volts,
            saturation_periods: periods(config.saturation_trip_s),
            slew_trip_periods: config.slew_trip_s.map(periods),
        }
    }

    /// |r - y| allowed at reference speed `dr` [m/s], in metres.
    #[inline]
    pub fn ferror_limit(&self, dr: f64) -> f64 {
        self.config.min_ferror + self.config.ferror_per_speed * dr.abs()
    }
}
