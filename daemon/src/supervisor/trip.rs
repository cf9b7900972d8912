//! What the supervisor records of a trip, as plain `Copy` data in the loop thread, and its
//! human-readable text, formatted outside the loop.

use eha_hal::ErrorKind;

use super::Limits;
use crate::control_loop::HalCall;
use crate::service::api::{Trip, TripReason};

/// A trip as the loop records it: no `String`, so that recording it never allocates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TripEvent {
    pub reason: TripReason,
    /// Tick at which the condition was detected.
    pub tick: u64,
    /// Tick at which 0 V was first written after it; `None` until then (a condition found
    /// after the period's write is made safe by the next period's).
    pub safe_at_tick: Option<u64>,
    /// The measured values, by reason (see [`TripEvent::detail`]).
    pub values: [f64; 3],
    /// A count (periods, overruns), a bank id or an encoded HAL error, by reason.
    pub count: u64,
}

/// `SoftLimit` trips: which quantity left the band (in `count`).
pub(crate) const SOFT_POSITION: u64 = 0;
pub(crate) const SOFT_REFERENCE: u64 = 1;
/// `SensorStale` trips: no new sample, or a frozen reading (in `values[0]`).
pub(crate) const STALE_NO_SAMPLE: f64 = 0.0;
pub(crate) const STALE_FROZEN: f64 = 1.0;

/// Every reason, in a fixed order: its index is the reason's code on the status board.
pub const REASONS: [TripReason; 12] = [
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
];

pub fn reason_code(reason: TripReason) -> u8 {
    REASONS.iter().position(|r| *r == reason).unwrap_or(0) as u8
}

pub fn reason_from_code(code: u8) -> TripReason {
    REASONS
        .get(usize::from(code))
        .copied()
        .unwrap_or(TripReason::LoopPanic)
}

const KINDS: [ErrorKind; 6] = [
    ErrorKind::Disconnected,
    ErrorKind::Timeout,
    ErrorKind::InvalidData,
    ErrorKind::NotActive,
    ErrorKind::Io,
    ErrorKind::Other,
];

/// A HAL failure as one number: the call in bit 8, the kind below.
pub fn hal_code(during: HalCall, kind: ErrorKind) -> u64 {
    let k = KINDS
        .iter()
        .position(|x| *x == kind)
        .unwrap_or(KINDS.len() - 1) as u64;
    let d = match during {
        HalCall::Read => 0,
        HalCall::Write => 1,
    };
    d << 8 | k
}

pub fn hal_from_code(code: u64) -> (HalCall, ErrorKind) {
    let during = if code >> 8 & 1 == 1 {
        HalCall::Write
    } else {
        HalCall::Read
    };
    let kind = KINDS
        .get((code & 0xff) as usize)
        .copied()
        .unwrap_or(ErrorKind::Other);
    (during, kind)
}

/// The reason as the status shows it.
pub fn reason_name(reason: TripReason) -> &'static str {
    match reason {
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
    }
}

fn mm(v: f64) -> String {
    format!("{:.3} mm", v * 1e3)
}

impl TripEvent {
    /// The measured values that caused the trip, in words. Allocates: outside the loop only.
    /// `controllers` names the bank ids (for a controller's non-finite output).
    pub fn detail(&self, limits: &Limits, controllers: &[&str]) -> String {
        let [a, b, c] = self.values;
        let n = self.count;
        match self.reason {
            TripReason::EStop => "e-stop latched by an operator request".to_string(),
            TripReason::FollowingError => format!(
                "following error |r - y| {} > limit {} ({} + {} s x |dr| {:.4} m/s)",
                mm(a),
                mm(b),
                mm(limits.min_ferror),
                limits.ferror_per_speed,
                c
            ),
            TripReason::SoftLimit => format!(
                "{} {:.5} m outside the soft limits [{}, {}] m",
                if n == SOFT_REFERENCE {
                    "reference"
                } else {
                    "position"
                },
                a,
                b,
                c
            ),
            TripReason::SensorStale if a == STALE_FROZEN => format!(
                "reading frozen at {b:.7} m for {n} periods with new samples while the pump \
                 was commanded at least {} V (last |u| {c:.3} V)",
                limits.frozen_min_volts
            ),
            TripReason::SensorStale => {
                format!(
                    "no new sample for {n} periods (limit {})",
                    limits.stale_periods
                )
            }
            TripReason::SensorNotFinite => {
                format!("sensor reading {a} (the rig flagged the sample invalid)")
            }
            TripReason::PositionJump => format!(
                "position stepped {} in {n} period(s), more than the {} the pump's top speed \
                 allows ({} x {:.4} m/s)",
                mm(a),
                mm(b),
                limits.jump_speed_factor,
                limits.max_speed
            ),
            TripReason::CommandSaturation => format!(
                "command clamped at +/-{} V for {n} periods in a row (limit {} periods); the \
                 controller asked {a:.3} V",
                limits.max_volts, limits.saturation_periods
            ),
            TripReason::SlewRate => format!(
                "slew limit {} V/period active for {n} periods in a row (limit {} periods)",
                limits.slew_per_period,
                limits.slew_trip_periods.unwrap_or(0)
            ),
            TripReason::CommandNotFinite => format!(
                "controller `{}` returned {a}",
                controllers.get(n as usize).copied().unwrap_or("?")
            ),
            TripReason::BackendError => {
                let (during, kind) = hal_from_code(n);
                let what = match during {
                    HalCall::Read => "reading the sensor",
                    HalCall::Write => "writing the actuator",
                };
                format!("rig error ({kind}) while {what}")
            }
            TripReason::OverrunBurst => format!(
                "{n} overruns within {} periods (limit {} within {})",
                a as u64, limits.overrun_burst, limits.overrun_window
            ),
            TripReason::LoopPanic => "the control loop panicked".to_string(),
        }
    }

    /// The protocol's view. A trip not yet made safe reports the next tick, where the loop
    /// writes 0 V (it cannot write anything else once in fault).
    pub fn to_trip(&self, limits: &Limits, controllers: &[&str]) -> Trip {
        Trip {
            reason: self.reason,
            tick: self.tick,
            safe_at_tick: self.safe_at_tick.unwrap_or(self.tick + 1),
            detail: self.detail(limits, controllers),
        }
    }
}
