//! What the supervisor records of a trip, as plain `Copy` data in the loop thread
//! ([`TripEvent`] with its typed [`TripDetail`]), and its human-readable text
//! ([`TripEvent::describe`]), formatted outside the loop.

use core::fmt;

use eha_hal::{ErrorKind, HalCall};
use serde::{Deserialize, Serialize};

use crate::Limits;

/// Why the supervisor took the rig to the safe state. The JSON names (snake case) are those
/// of the control protocol and of `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum TripReason {
    /// The operator's e-stop request (socket), latched until `reset`.
    EStop,
    /// |r - y| above the following error limit.
    FollowingError,
    /// The position or the reference outside the soft limits.
    SoftLimit,
    /// No new sample for too long, or a reading frozen while the pump is driven.
    SensorStale,
    /// The sample is invalid (NaN position, or flagged invalid by the device).
    SensorNotFinite,
    /// The position stepped further than the pump can move it.
    PositionJump,
    /// The command was clamped at the saturation for too long.
    CommandSaturation,
    /// The slew limiter was active for too long.
    SlewRate,
    /// A HAL call failed.
    BackendError,
    /// Too many overruns within a window of periods.
    OverrunBurst,
    /// The loop body panicked.
    LoopPanic,
    /// The controller returned NaN or infinity (a defect; its state is not to be trusted).
    CommandNotFinite,
    /// The rig's hardware e-stop input is asserted, latched until `reset`.
    #[serde(rename = "estop_input")]
    EStopInput,
    /// The device reported a fault with a sample.
    DeviceFault,
}

impl TripReason {
    /// Every reason, in a fixed order (new reasons are appended).
    pub const ALL: [TripReason; 14] = [
        TripReason::EStop,
        TripReason::FollowingError,
        TripReason::SoftLimit,
        TripReason::SensorStale,
        TripReason::SensorNotFinite,
        TripReason::PositionJump,
        TripReason::CommandSaturation,
        TripReason::SlewRate,
        TripReason::BackendError,
        TripReason::OverrunBurst,
        TripReason::LoopPanic,
        TripReason::CommandNotFinite,
        TripReason::EStopInput,
        TripReason::DeviceFault,
    ];

    /// The reason as the status shows it ("following error", ...).
    pub fn name(self) -> &'static str {
        match self {
            TripReason::EStop => "e-stop",
            TripReason::FollowingError => "following error",
            TripReason::SoftLimit => "soft limit",
            TripReason::SensorStale => "sensor stale",
            TripReason::SensorNotFinite => "sensor not finite",
            TripReason::PositionJump => "position jump",
            TripReason::CommandSaturation => "command saturation",
            TripReason::SlewRate => "slew rate",
            TripReason::BackendError => "backend error",
            TripReason::OverrunBurst => "overrun burst",
            TripReason::LoopPanic => "loop panic",
            TripReason::CommandNotFinite => "command not finite",
            TripReason::EStopInput => "e-stop input",
            TripReason::DeviceFault => "device fault",
        }
    }
}

/// Which quantity left the soft limits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SoftLimitSource {
    /// The measured position (checked in every state).
    Position,
    /// The reference (checked while armed).
    Reference,
}

/// Why the sensor is stale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StaleCause {
    /// The sample's sequence number did not advance.
    NoSample {
        /// Periods in a row without a new sample.
        periods: u32,
    },
    /// New samples kept the same reading while the pump was driven (a frozen counter).
    Frozen {
        /// New samples in a row with the same reading.
        periods: u32,
        /// The frozen reading [m].
        position_m: f64,
        /// |command| written before the last of them [V].
        command_v: f64,
    },
}

/// What was measured when a check tripped, by check. The reason is [`TripDetail::reason`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TripDetail {
    /// The operator's e-stop request.
    EStop,
    /// The hardware e-stop input was asserted.
    EStopInput,
    /// |r - y| above `min_ferror + ferror_per_speed |dr|`.
    FollowingError {
        /// |r - y| [m].
        error_m: f64,
        /// The limit at this reference speed [m].
        limit_m: f64,
        /// The reference speed dr [m/s].
        dr_m_per_s: f64,
    },
    /// A position or reference outside [min, max].
    SoftLimit {
        /// Which one left the band.
        which: SoftLimitSource,
        /// Its value [m].
        value_m: f64,
        /// The lower soft limit [m].
        min_m: f64,
        /// The upper soft limit [m].
        max_m: f64,
    },
    /// No new sample, or a frozen reading.
    SensorStale {
        /// Which of the two, with its numbers.
        cause: StaleCause,
    },
    /// The sample is not a measurement (flagged invalid, or not finite).
    SensorNotFinite {
        /// The position the sample carried [m] (NaN when flagged invalid).
        position_m: f64,
    },
    /// The device reported a fault with the sample.
    DeviceFault {
        /// The device's own fault code (see the backend's documentation).
        code: u32,
    },
    /// A position step the pump cannot make.
    PositionJump {
        /// |step| between the two samples [m].
        jump_m: f64,
        /// The largest step allowed over those periods [m].
        limit_m: f64,
        /// Plant periods between the two samples (sequence numbers).
        periods: u64,
    },
    /// The command saturated for longer than allowed.
    CommandSaturation {
        /// What the controller asked in the tripping period [V].
        requested_v: f64,
        /// Saturated periods in a row.
        periods: u64,
    },
    /// The slew limiter active for longer than allowed.
    SlewRate {
        /// The slew-limited command of the tripping period [V].
        command_v: f64,
        /// Slew-limited periods in a row.
        periods: u64,
    },
    /// A HAL call failed.
    Backend {
        /// The call.
        during: HalCall,
        /// How it failed.
        kind: ErrorKind,
    },
    /// Too many overruns within the window.
    OverrunBurst {
        /// Overruns counted within the window.
        overruns: u32,
        /// The window [periods].
        window: u32,
    },
    /// The loop body panicked.
    LoopPanic,
    /// The controller's output was NaN or infinite.
    CommandNotFinite {
        /// Bank id of the controller.
        controller: u8,
        /// What it returned [V].
        value: f64,
    },
}

impl TripDetail {
    /// The reason this detail belongs to.
    pub fn reason(&self) -> TripReason {
        match self {
            TripDetail::EStop => TripReason::EStop,
            TripDetail::EStopInput => TripReason::EStopInput,
            TripDetail::FollowingError { .. } => TripReason::FollowingError,
            TripDetail::SoftLimit { .. } => TripReason::SoftLimit,
            TripDetail::SensorStale { .. } => TripReason::SensorStale,
            TripDetail::SensorNotFinite { .. } => TripReason::SensorNotFinite,
            TripDetail::DeviceFault { .. } => TripReason::DeviceFault,
            TripDetail::PositionJump { .. } => TripReason::PositionJump,
            TripDetail::CommandSaturation { .. } => TripReason::CommandSaturation,
            TripDetail::SlewRate { .. } => TripReason::SlewRate,
            TripDetail::Backend { .. } => TripReason::BackendError,
            TripDetail::OverrunBurst { .. } => TripReason::OverrunBurst,
            TripDetail::LoopPanic => TripReason::LoopPanic,
            TripDetail::CommandNotFinite { .. } => TripReason::CommandNotFinite,
        }
    }
}

/// A trip as the loop records it: no `String`, so that recording it never allocates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TripEvent {
    /// What tripped, with the measured values.
    pub detail: TripDetail,
    /// Tick at which the condition was detected.
    pub tick: u64,
    /// Tick at which 0 V was first written after it; `None` until then (a condition found
    /// after the period's write is made safe by the next period's).
    pub safe_at_tick: Option<u64>,
}

impl TripEvent {
    /// Why it tripped.
    #[inline]
    pub fn reason(&self) -> TripReason {
        self.detail.reason()
    }

    /// The measured values that caused the trip, in words, with the limits they broke;
    /// `controllers` names the bank ids (for a controller's non-finite output). Formatting
    /// it (e.g. `to_string()`) is for outside the loop.
    pub fn describe<'a>(
        &'a self,
        limits: &'a Limits,
        controllers: &'a [&'a str],
    ) -> impl fmt::Display + 'a {
        TripText {
            detail: &self.detail,
            limits,
            controllers,
        }
    }
}

/// The text of a trip (see [`TripEvent::describe`]).
struct TripText<'a> {
    detail: &'a TripDetail,
    limits: &'a Limits,
    controllers: &'a [&'a str],
}

/// Metres as "12.345 mm".
struct Mm(f64);

impl fmt::Display for Mm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.3} mm", self.0 * 1e3)
    }
}

impl fmt::Display for TripText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let l = self.limits;
        let c = &l.config;
        match *self.detail {
            TripDetail::EStop => f.write_str("e-stop latched by an operator request"),
            TripDetail::EStopInput => {
                f.write_str("the rig's hardware e-stop input is asserted (latched until reset)")
            }
            TripDetail::FollowingError {
                error_m,
                limit_m,
                dr_m_per_s,
            } => write!(
                f,
                "following error |r - y| {} > limit {} ({} + {} s x |dr| {dr_m_per_s:.4} m/s)",
                Mm(error_m),
                Mm(limit_m),
                Mm(c.min_ferror),
                c.ferror_per_speed,
            ),
            TripDetail::SoftLimit {
                which,
                value_m,
                min_m,
                max_m,
            } => write!(
                f,
                "{} {value_m:.5} m outside the soft limits [{min_m}, {max_m}] m",
                match which {
                    SoftLimitSource::Position => "position",
                    SoftLimitSource::Reference => "reference",
                },
            ),
            TripDetail::SensorStale {
                cause:
                    StaleCause::Frozen {
                        periods,
                        position_m,
                        command_v,
                    },
            } => write!(
                f,
                "reading frozen at {position_m:.7} m for {periods} periods with new samples \
                 while the pump was commanded at least {} V (last |u| {command_v:.3} V)",
                c.frozen_min_volts
            ),
            TripDetail::SensorStale {
                cause: StaleCause::NoSample { periods },
            } => write!(
                f,
                "no new sample for {periods} periods (limit {})",
                c.stale_periods
            ),
            TripDetail::SensorNotFinite { position_m } => write!(
                f,
                "sensor reading {position_m} (the rig flagged the sample invalid)"
            ),
            TripDetail::DeviceFault { code } => {
                write!(f, "device fault code 0x{code:08x} reported with the sample")
            }
            TripDetail::PositionJump {
                jump_m,
                limit_m,
                periods,
            } => write!(
                f,
                "position stepped {} in {periods} period(s), more than the {} the pump's top \
                 speed allows ({} x {:.4} m/s)",
                Mm(jump_m),
                Mm(limit_m),
                c.jump_speed_factor,
                l.max_speed
            ),
            TripDetail::CommandSaturation {
                requested_v,
                periods,
            } => write!(
                f,
                "command clamped at +/-{} V for {periods} periods in a row (limit {} periods); \
                 the controller asked {requested_v:.3} V",
                l.max_volts, l.saturation_periods
            ),
            TripDetail::SlewRate { periods, .. } => write!(
                f,
                "slew limit {} V/period active for {periods} periods in a row (limit {} periods)",
                c.slew_v_per_period,
                l.slew_trip_periods.unwrap_or(0)
            ),
            TripDetail::CommandNotFinite { controller, value } => write!(
                f,
                "controller `{}` returned {value}",
                self.controllers
                    .get(usize::from(controller))
                    .copied()
                    .unwrap_or("?")
            ),
            TripDetail::Backend { during, kind } => {
                write!(f, "rig error ({kind}) while {during}")
            }
            TripDetail::OverrunBurst { overruns, window } => write!(
                f,
                "{overruns} overruns within {window} periods (limit {} within {})",
                c.overrun_burst, c.overrun_window
            ),
            TripDetail::LoopPanic => f.write_str("the control loop panicked"),
        }
    }
}
