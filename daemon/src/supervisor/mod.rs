//! The safety supervisor: the rig's lifecycle and the checks of every period, in the loop
//! thread between the HAL read and the HAL write (ARCHITECTURE.md, "One control period").
//!
//! Lifecycle (ros2_control style, [`Lifecycle`]): `Inactive` holds the rig at zero pump
//! speed, only `Armed` applies the controller's output, any trip goes to `Fault` (zero pump
//! speed) until an explicit `reset`, and only an explicit `arm` from a fault-free `Inactive`
//! moves the rig again.
//!
//! Each check trips at the tick it sees its condition. Conditions found before the period's
//! write (sensor, backend read, limits on the command, e-stop) make that very write 0 V; a
//! condition found after it (an overrun burst, a failed write) makes the next one 0 V. The
//! trip is recorded as plain `Copy` data ([`TripEvent`]); its text is formatted outside the
//! loop. Nothing here allocates, locks or blocks: the state is `Copy`.
//!
//! Which checks run when: the sensor and backend checks, the position's soft limits and the
//! e-stop in every state (a broken sensor is a fault even at rest); the following error, the
//! reference's soft limits, the command limits and the overrun burst only while armed.

mod trip;

#[cfg(test)]
mod tests;

use eha_config::Config;
use eha_hal::ErrorKind;

use crate::control_loop::HalCall;
pub use crate::service::api::{Lifecycle, TripReason};
pub use trip::{
    REASONS, TripEvent, hal_code, hal_from_code, reason_code, reason_from_code, reason_name,
};
use trip::{SOFT_POSITION, SOFT_REFERENCE, STALE_FROZEN, STALE_NO_SAMPLE};

/// The supervisor's limits in loop units (periods, metres per period), derived once from
/// `[supervisor]`, the actuator and the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub soft_min: f64,
    pub soft_max: f64,
    pub min_ferror: f64,
    pub ferror_per_speed: f64,
    pub stale_periods: u32,
    pub frozen_periods: u32,
    pub frozen_min_volts: f64,
    pub jump_speed_factor: f64,
    /// The pump's top speed Dp Kv u_max / Ap [m/s] (PLANT.md 1.1).
    pub max_speed: f64,
    /// Largest position step per plant period before it is a jump [m].
    pub max_step_per_period: f64,
    pub max_volts: f64,
    /// Trip after more than this many saturated periods in a row.
    pub saturation_periods: u64,
    pub slew_per_period: f64,
    /// Trip after more than this many slew-limited periods in a row; `None`: never.
    pub slew_trip_periods: Option<u64>,
    pub overrun_burst: u32,
    pub overrun_window: u64,
}

impl Limits {
    pub fn from_config(config: &Config) -> Limits {
        let s = &config.supervisor;
        let ts = config.period();
        let max_speed = config.eha_params().max_speed();
        let periods = |t: f64| (t / ts).round().max(1.0) as u64;
        Limits {
            soft_min: s.soft_min,
            soft_max: s.soft_max,
            min_ferror: s.min_ferror,
            ferror_per_speed: s.ferror_per_speed,
            stale_periods: s.stale_periods,
            frozen_periods: s.frozen_periods,
            frozen_min_volts: s.frozen_min_volts,
            jump_speed_factor: s.jump_speed_factor,
            max_speed,
            max_step_per_period: s.jump_speed_factor * max_speed * ts,
            max_volts: config.actuator.max_volts,
            saturation_periods: periods(s.saturation_trip_s),
            slew_per_period: s.slew_v_per_period,
            slew_trip_periods: s.slew_trip_s.map(periods),
            overrun_burst: s.overrun_burst.clamp(1, MAX_BURST as u32),
            overrun_window: u64::from(s.overrun_window),
        }
    }

    /// |r - y| allowed at reference speed `dr`.
    #[inline]
    pub fn ferror_limit(&self, dr: f64) -> f64 {
        self.min_ferror + self.ferror_per_speed * dr.abs()
    }
}

const MAX_BURST: usize = eha_config::MAX_OVERRUN_BURST as usize;

/// Why a request was refused, as the loop says it (the service turns it into words).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// In `Fault` after this trip: `reset` first.
    InFault(TripReason),
    /// The e-stop is latched: `reset` first.
    EStopLatched,
    /// This condition is still present.
    ConditionActive(TripReason),
    /// The request needs an armed rig.
    NotArmed,
    /// I/O is not open yet.
    NotConfigured,
    /// The loop could not take the request now (a ring it needs is full): try again.
    Busy,
}

/// What the supervisor wants done after a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accepted {
    /// Nothing changed (e.g. `arm` while armed).
    Unchanged,
    /// The request changed the state.
    Changed,
}

/// The supervisor state; `Copy`, so the loop can hand snapshots out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    limits: Limits,
    state: Lifecycle,
    estop: bool,
    trip: Option<TripEvent>,
    last_trip: Option<TripEvent>,
    trips: u64,
    // Sensor history.
    last_seq: Option<u64>,
    /// Sequence number and reading of the last finite sample.
    last_valid: Option<(u64, f64)>,
    stale_run: u32,
    frozen_run: u32,
    // Conditions as of this period (what `reset` checks).
    backend_failing: Option<u64>,
    sample_not_finite: bool,
    outside_soft: bool,
    // Command history.
    u_written: f64,
    saturated_run: u64,
    slew_run: u64,
    overrun_ticks: [u64; MAX_BURST],
    overruns_seen: u64,
    /// The current period.
    now: u64,
}

impl Supervisor {
    /// A supervisor for a rig whose I/O is open: `Inactive`.
    pub fn new(limits: Limits) -> Supervisor {
        Supervisor {
            limits,
            state: Lifecycle::Inactive,
            estop: false,
            trip: None,
            last_trip: None,
            trips: 0,
            last_seq: None,
            last_valid: None,
            stale_run: 0,
            frozen_run: 0,
            backend_failing: None,
            sample_not_finite: false,
            outside_soft: false,
            u_written: 0.0,
            saturated_run: 0,
            slew_run: 0,
            overrun_ticks: [0; MAX_BURST],
            overruns_seen: 0,
            now: 0,
        }
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    pub fn state(&self) -> Lifecycle {
        self.state
    }

    /// Only `Armed` applies the controller's output.
    #[inline]
    pub fn applies_command(&self) -> bool {
        self.state == Lifecycle::Armed
    }

    pub fn estop_latched(&self) -> bool {
        self.estop
    }

    /// The trip that put the rig in `Fault` (cleared by `reset`).
    pub fn trip(&self) -> Option<TripEvent> {
        self.trip
    }

    /// The trip before the last `reset`.
    pub fn last_trip(&self) -> Option<TripEvent> {
        self.last_trip
    }

    /// Trips so far (times the rig went to `Fault`).
    pub fn trips(&self) -> u64 {
        self.trips
    }

    /// Goes to `Fault` unless already there (the first trip is the one kept). The trip is made
    /// safe by the next 0 V write: this period's if it comes before the write, else the next.
    fn raise(&mut self, k: u64, reason: TripReason, values: [f64; 3], count: u64) {
        if self.state == Lifecycle::Fault {
            return;
        }
        self.state = Lifecycle::Fault;
        self.trips += 1;
        self.trip = Some(TripEvent {
            reason,
            tick: k,
            // Made good by `on_written` (this period's write, or the next one's).
            safe_at_tick: None,
            values,
            count,
        });
    }

    // ---- the period, in order ----

    /// This period's sample: NaN, jump, stale, frozen and soft-limit checks.
    #[inline]
    pub fn on_sample(&mut self, k: u64, seq: u64, position: f64) {
        self.now = k;
        if self
            .backend_failing
            .is_some_and(|c| hal_from_code(c).0 == HalCall::Read)
        {
            self.backend_failing = None;
        }
        let new_sample = self.last_seq != Some(seq);
        self.last_seq = Some(seq);
        if new_sample {
            self.stale_run = 0;
        } else {
            self.stale_run = self.stale_run.saturating_add(1);
        }

        self.sample_not_finite = !position.is_finite();
        if self.sample_not_finite {
            self.frozen_run = 0;
            self.raise(k, TripReason::SensorNotFinite, [position, 0.0, 0.0], 0);
            return;
        }

        if new_sample && let Some((seq0, pos0)) = self.last_valid {
            let periods = seq.saturating_sub(seq0).max(1);
            let step = (position - pos0).abs();
            let limit = self.limits.max_step_per_period * periods as f64;
            if step > limit {
                self.raise(k, TripReason::PositionJump, [step, limit, 0.0], periods);
            }
            // A new reading equal to the last while the pump was driven: a frozen counter.
            if position == pos0 && self.u_written.abs() >= self.limits.frozen_min_volts {
                self.frozen_run += 1;
            } else {
                self.frozen_run = 0;
            }
        }
        if new_sample {
            self.last_valid = Some((seq, position));
        }

        if self.stale_run >= self.limits.stale_periods {
            self.raise(
                k,
                TripReason::SensorStale,
                [STALE_NO_SAMPLE, position, 0.0],
                u64::from(self.stale_run),
            );
        }
        if self.frozen_run >= self.limits.frozen_periods {
            self.raise(
                k,
                TripReason::SensorStale,
                [STALE_FROZEN, position, self.u_written.abs()],
                u64::from(self.frozen_run),
            );
        }

        self.outside_soft = !(self.limits.soft_min..=self.limits.soft_max).contains(&position);
        if self.outside_soft {
            let l = self.limits;
            self.raise(
                k,
                TripReason::SoftLimit,
                [position, l.soft_min, l.soft_max],
                SOFT_POSITION,
            );
        }
    }

    /// The HAL read failed this period.
    #[inline]
    pub fn on_read_error(&mut self, k: u64, kind: ErrorKind) {
        self.now = k;
        let code = hal_code(HalCall::Read, kind);
        self.backend_failing = Some(code);
        self.frozen_run = 0;
        self.raise(k, TripReason::BackendError, [0.0; 3], code);
    }

    /// `arm`: `Inactive` -> `Armed`. The caller initialises the controller bumplessly from 0 V.
    #[inline]
    pub fn arm(&mut self, _k: u64) -> Result<Accepted, Refused> {
        match self.state {
            Lifecycle::Armed => return Ok(Accepted::Unchanged),
            Lifecycle::Unconfigured => return Err(Refused::NotConfigured),
            Lifecycle::Fault => {
                return Err(match self.trip {
                    Some(t) => Refused::InFault(t.reason),
                    None if self.estop => Refused::EStopLatched,
                    None => Refused::InFault(TripReason::LoopPanic),
                });
            }
            Lifecycle::Inactive => {}
        }
        if self.estop {
            return Err(Refused::EStopLatched);
        }
        if let Some(reason) = self.active_condition() {
            return Err(Refused::ConditionActive(reason));
        }
        self.state = Lifecycle::Armed;
        self.saturated_run = 0;
        self.slew_run = 0;
        self.frozen_run = 0;
        self.overruns_seen = 0; // the burst window starts with this arming
        Ok(Accepted::Changed)
    }

    /// `disarm`: `Armed` -> `Inactive`; in any other state nothing changes.
    #[inline]
    pub fn disarm(&mut self, _k: u64) -> Accepted {
        if self.state == Lifecycle::Armed {
            self.state = Lifecycle::Inactive;
            Accepted::Changed
        } else {
            Accepted::Unchanged
        }
    }

    /// `estop`: latches, and trips unless already in fault.
    #[inline]
    pub fn estop(&mut self, k: u64) -> Accepted {
        let was = self.estop;
        self.estop = true;
        self.raise(k, TripReason::EStop, [0.0; 3], 0);
        if was {
            Accepted::Unchanged
        } else {
            Accepted::Changed
        }
    }

    /// `reset`: `Fault` -> `Inactive`, unlatching the e-stop, unless a trip condition is still
    /// present.
    #[inline]
    pub fn reset(&mut self, _k: u64) -> Result<Accepted, Refused> {
        if self.state != Lifecycle::Fault && !self.estop {
            return Ok(Accepted::Unchanged);
        }
        if let Some(reason) = self.active_condition() {
            return Err(Refused::ConditionActive(reason));
        }
        self.estop = false;
        if self.state == Lifecycle::Fault {
            self.state = Lifecycle::Inactive;
        }
        if let Some(t) = self.trip.take() {
            self.last_trip = Some(t);
        }
        self.saturated_run = 0;
        self.slew_run = 0;
        self.frozen_run = 0;
        Ok(Accepted::Changed)
    }

    /// A condition present now (the ones that can persist: a failing backend, an invalid or
    /// stale sensor, a position outside the soft limits, an overrun burst in the window).
    pub fn active_condition(&self) -> Option<TripReason> {
        if self.backend_failing.is_some() {
            Some(TripReason::BackendError)
        } else if self.sample_not_finite {
            Some(TripReason::SensorNotFinite)
        } else if self.stale_run >= self.limits.stale_periods {
            Some(TripReason::SensorStale)
        } else if self.outside_soft {
            Some(TripReason::SoftLimit)
        } else if self.burst_in_window(self.now).is_some() {
            Some(TripReason::OverrunBurst)
        } else {
            None
        }
    }

    /// The command for this period from the controller's `u_raw`: 0 V unless armed; the
    /// following error, the reference's soft limits, a non-finite output, saturation (clamp
    /// to +/- max_volts) and the slew limit. Returns the volts to write.
    #[inline]
    pub fn command(&mut self, k: u64, u_raw: f64, r: f64, dr: f64, y: f64, controller: u8) -> f64 {
        if self.state != Lifecycle::Armed {
            self.saturated_run = 0;
            self.slew_run = 0;
            return 0.0;
        }
        let l = self.limits;
        if !(l.soft_min..=l.soft_max).contains(&r) {
            self.raise(
                k,
                TripReason::SoftLimit,
                [r, l.soft_min, l.soft_max],
                SOFT_REFERENCE,
            );
            return 0.0;
        }
        if y.is_finite() {
            let error = (r - y).abs();
            let limit = l.ferror_limit(dr);
            if error > limit {
                self.raise(k, TripReason::FollowingError, [error, limit, dr], 0);
                return 0.0;
            }
        }
        if !u_raw.is_finite() {
            self.raise(
                k,
                TripReason::CommandNotFinite,
                [u_raw, 0.0, 0.0],
                u64::from(controller),
            );
            return 0.0;
        }
        let clamped = u_raw.clamp(-l.max_volts, l.max_volts);
        if u_raw.abs() >= l.max_volts {
            self.saturated_run += 1;
            if self.saturated_run > l.saturation_periods {
                self.raise(
                    k,
                    TripReason::CommandSaturation,
                    [u_raw, 0.0, 0.0],
                    self.saturated_run,
                );
                return 0.0;
            }
        } else {
            self.saturated_run = 0;
        }
        let step = clamped - self.u_written;
        let u = if step.abs() > l.slew_per_period {
            self.slew_run += 1;
            self.u_written + l.slew_per_period.copysign(step)
        } else {
            self.slew_run = 0;
            clamped
        };
        if let Some(limit) = l.slew_trip_periods
            && self.slew_run > limit
        {
            self.raise(k, TripReason::SlewRate, [u, 0.0, 0.0], self.slew_run);
            return 0.0;
        }
        u
    }

    /// The period's write went out: `volts` (0 for the safe command).
    #[inline]
    pub fn on_written(&mut self, k: u64, volts: f64) {
        if self
            .backend_failing
            .is_some_and(|c| hal_from_code(c).0 == HalCall::Write)
        {
            self.backend_failing = None;
        }
        self.u_written = volts;
        if volts == 0.0 {
            self.mark_safe(k);
        }
    }

    /// After a failed write, the safe command went out at tick `k` (the failure stays the
    /// condition: only a write of the normal command clears it).
    #[inline]
    pub fn on_safe_written_after_error(&mut self, k: u64) {
        self.u_written = 0.0;
        self.mark_safe(k);
    }

    /// The safe command went out at tick `k` outside the normal write (at the loop's end).
    pub fn on_safe_state(&mut self, k: u64) {
        self.mark_safe(k);
    }

    fn mark_safe(&mut self, k: u64) {
        if let Some(t) = self.trip.as_mut()
            && t.safe_at_tick.is_none()
        {
            t.safe_at_tick = Some(k);
        }
    }

    /// The period's write failed; the loop then tries the safe command.
    #[inline]
    pub fn on_write_error(&mut self, k: u64, kind: ErrorKind) {
        let code = hal_code(HalCall::Write, kind);
        self.backend_failing = Some(code);
        // Found after the write: unless the safe command that follows goes out, the next
        // period's write is the safe one.
        self.raise(k, TripReason::BackendError, [0.0; 3], code);
    }

    /// After period `k`'s work: whether it overran into the next period. Counted only while
    /// armed: at rest the pump is at 0 V whatever the timing, and a burst while inactive
    /// (start-up page faults, a VM's scheduling stalls) must not leave the rig in fault
    /// before anyone armed it.
    #[inline]
    pub fn on_period_end(&mut self, k: u64, overran: bool) {
        if !overran || self.state != Lifecycle::Armed {
            return;
        }
        let burst = self.limits.overrun_burst as usize;
        self.overrun_ticks[(self.overruns_seen as usize) % burst] = k;
        self.overruns_seen += 1;
        if let Some(count) = self.burst_in_window(k) {
            let window = self.limits.overrun_window as f64;
            self.raise(k, TripReason::OverrunBurst, [window, 0.0, 0.0], count);
        }
    }

    /// `overrun_burst` overruns within the `overrun_window` periods up to tick `k`?
    fn burst_in_window(&self, k: u64) -> Option<u64> {
        let burst = self.limits.overrun_burst as usize;
        if (self.overruns_seen as usize) < burst {
            return None;
        }
        // The oldest of the last `burst` overruns is the slot written next.
        let oldest = self.overrun_ticks[(self.overruns_seen as usize) % burst];
        (k.saturating_sub(oldest) < self.limits.overrun_window).then_some(burst as u64)
    }

    /// The loop body panicked: the caller has written the safe command at tick `k`.
    pub fn on_panic(&mut self, k: u64) {
        self.raise(k, TripReason::LoopPanic, [0.0; 3], 0);
        self.on_written(k, 0.0);
    }
}
