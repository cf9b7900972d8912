//! The safety supervisor of the eha rig: the rig's state and the checks of every period, in
//! the loop thread between the HAL read and the HAL write.
//!
//! States ([`SupervisorState`], ros2_control style): `Inactive` holds the rig at zero pump
//! speed, only `Armed` applies the controller's output, any trip goes to `Fault` (zero pump
//! speed) until an explicit `reset`, and only an explicit `arm` from a fault-free `Inactive`
//! moves the rig again.
//!
//! Each check trips at the tick it sees its condition. Conditions found before the period's
//! write (sensor, device fault, backend read, e-stop request or input, limits on the command)
//! make that very write 0 V; a condition found after it (an overrun burst, a failed write)
//! makes the next one 0 V. The trip is recorded as plain `Copy` data ([`TripEvent`] with a
//! typed [`TripDetail`]); its text is formatted outside the loop. Nothing here allocates,
//! locks, blocks or does I/O: the state is `Copy`, and the crate knows neither the loop nor
//! the control protocol (the protocol uses [`TripReason`] and [`SupervisorState`]).
//!
//! Which checks run when: the sensor checks (invalid sample, device fault, jump, stale,
//! frozen), the backend checks, the position's soft limits and both e-stops in every state
//! (a broken sensor is a fault even at rest); the following error, the reference's soft
//! limits, the command limits and the overrun burst only while armed.
//!
//! Staleness is counted from the samples' sequence numbers (the same `seq` as last period:
//! no new sample), not from [`SampleStatus::stale`](eha_hal::SampleStatus::stale); a backend
//! sets that flag exactly when the sequence number did not advance, so the two agree.

#![warn(missing_docs)]

mod limits;
mod trip;

use eha_hal::{ErrorKind, HalCall, Sample};
use serde::{Deserialize, Serialize};

pub use limits::{Limits, MAX_OVERRUN_BURST, SupervisorConfig};
pub use trip::{SoftLimitSource, StaleCause, TripDetail, TripEvent, TripReason};

/// The supervisor's state: only `Armed` applies the controller's output. The JSON names
/// (snake case) are the control protocol's `lifecycle`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SupervisorState {
    /// Configuration loaded, I/O not open yet.
    Unconfigured,
    /// I/O open, rig held at zero pump speed.
    Inactive,
    /// Controller output applied.
    Armed,
    /// A trip happened: zero pump speed until `reset`.
    Fault,
}

const MAX_BURST: usize = MAX_OVERRUN_BURST as usize;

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

/// The supervisor; `Copy`, so the loop can hand snapshots out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    limits: Limits,
    state: SupervisorState,
    /// The e-stop latch (set by the request and by the input; cleared by `reset`).
    estop: bool,
    trip: Option<TripEvent>,
    last_trip: Option<TripEvent>,
    trips: u64,
    // Sensor history.
    last_seq: Option<u64>,
    /// Sequence number and reading of the last valid sample.
    last_valid: Option<(u64, f64)>,
    stale_run: u32,
    frozen_run: u32,
    // Conditions as of this period (what `reset` checks).
    backend_failing: Option<HalCall>,
    sample_not_finite: bool,
    device_fault: Option<u32>,
    estop_input: bool,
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
            state: SupervisorState::Inactive,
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
            device_fault: None,
            estop_input: false,
            outside_soft: false,
            u_written: 0.0,
            saturated_run: 0,
            slew_run: 0,
            overrun_ticks: [0; MAX_BURST],
            overruns_seen: 0,
            now: 0,
        }
    }

    /// The limits it checks.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The current state.
    pub fn state(&self) -> SupervisorState {
        self.state
    }

    /// Only `Armed` applies the controller's output.
    #[inline]
    pub fn applies_command(&self) -> bool {
        self.state == SupervisorState::Armed
    }

    /// Whether the amplifier's enable output should be on: true only while commands are
    /// applied (armed, no trip).
    ///
    /// The loop's contract: whenever this goes false, it writes 0 V first and then drops the
    /// enable output, in that order, in the same period (so a trip found before the write is
    /// disabled in its own period, one found after it in the next); it raises the output again
    /// only once this is true again (after `arm`).
    #[inline]
    pub fn wants_enable(&self) -> bool {
        self.state == SupervisorState::Armed
    }

    /// Whether the e-stop is latched (by the request or the input) until `reset`.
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
    fn raise(&mut self, k: u64, detail: TripDetail) {
        if self.state == SupervisorState::Fault {
            return;
        }
        self.state = SupervisorState::Fault;
        self.trips += 1;
        self.trip = Some(TripEvent {
            detail,
            tick: k,
            // Made good by `on_written` (this period's write, or the next one's).
            safe_at_tick: None,
        });
    }

    // ---- the period, in order ----

    /// This period's sample: device fault, invalid, jump, stale, frozen and soft-limit
    /// checks. A sample with `status.valid == false` (or a non-finite position) is invalid
    /// (`SensorNotFinite`); one with `status.device_fault` trips `DeviceFault`, and the fault
    /// is a condition until a sample comes without it. Staleness counts periods with the same
    /// `seq` (see the crate's documentation).
    #[inline]
    pub fn on_sample(&mut self, k: u64, sample: &Sample) {
        self.now = k;
        if self.backend_failing == Some(HalCall::Read) {
            self.backend_failing = None;
        }
        let (seq, position) = (sample.seq, sample.position);
        let new_sample = self.last_seq != Some(seq);
        self.last_seq = Some(seq);
        if new_sample {
            self.stale_run = 0;
        } else {
            self.stale_run = self.stale_run.saturating_add(1);
        }

        self.device_fault = sample.status.device_fault;
        if let Some(code) = self.device_fault {
            self.raise(k, TripDetail::DeviceFault { code });
        }

        self.sample_not_finite = !sample.status.valid || !position.is_finite();
        if self.sample_not_finite {
            self.frozen_run = 0;
            self.raise(
                k,
                TripDetail::SensorNotFinite {
                    position_m: position,
                },
            );
            return;
        }

        let c = self.limits.config;
        if new_sample && let Some((seq0, pos0)) = self.last_valid {
            let periods = seq.saturating_sub(seq0).max(1);
            let step = (position - pos0).abs();
            let limit = self.limits.max_step_per_period * periods as f64;
            if step > limit {
                self.raise(
                    k,
                    TripDetail::PositionJump {
                        jump_m: step,
                        limit_m: limit,
                        periods,
                    },
                );
            }
            // A new reading equal to the last while the pump was driven: a frozen counter.
            if position == pos0 && self.u_written.abs() >= c.frozen_min_volts {
                self.frozen_run += 1;
            } else {
                self.frozen_run = 0;
            }
        }
        if new_sample {
            self.last_valid = Some((seq, position));
        }

        if self.stale_run >= c.stale_periods {
            let cause = StaleCause::NoSample {
                periods: self.stale_run,
            };
            self.raise(k, TripDetail::SensorStale { cause });
        }
        if self.frozen_run >= c.frozen_periods {
            let cause = StaleCause::Frozen {
                periods: self.frozen_run,
                position_m: position,
                command_v: self.u_written.abs(),
            };
            self.raise(k, TripDetail::SensorStale { cause });
        }

        self.outside_soft = !(c.soft_min..=c.soft_max).contains(&position);
        if self.outside_soft {
            self.raise(
                k,
                TripDetail::SoftLimit {
                    which: SoftLimitSource::Position,
                    value_m: position,
                    min_m: c.soft_min,
                    max_m: c.soft_max,
                },
            );
        }
    }

    /// The HAL read failed this period.
    #[inline]
    pub fn on_read_error(&mut self, k: u64, kind: ErrorKind) {
        self.now = k;
        self.backend_failing = Some(HalCall::Read);
        self.frozen_run = 0;
        self.raise(
            k,
            TripDetail::Backend {
                during: HalCall::Read,
                kind,
            },
        );
    }

    /// The rig's hardware e-stop input as read this period. Asserted, it latches the e-stop
    /// and trips `EStopInput` in every state (unless already in fault: the first trip is
    /// kept); `reset` is refused while it stays asserted.
    #[inline]
    pub fn on_estop_input(&mut self, k: u64, asserted: bool) {
        self.estop_input = asserted;
        if asserted {
            self.estop = true;
            self.raise(k, TripDetail::EStopInput);
        }
    }

    /// `arm`: `Inactive` -> `Armed`. The caller initialises the controller bumplessly from 0 V.
    #[inline]
    pub fn arm(&mut self, _k: u64) -> Result<Accepted, Refused> {
        match self.state {
            SupervisorState::Armed => return Ok(Accepted::Unchanged),
            SupervisorState::Unconfigured => return Err(Refused::NotConfigured),
            SupervisorState::Fault => {
                return Err(match self.trip {
                    Some(t) => Refused::InFault(t.reason()),
                    None if self.estop => Refused::EStopLatched,
                    None => Refused::InFault(TripReason::LoopPanic),
                });
            }
            SupervisorState::Inactive => {}
        }
        if self.estop {
            return Err(Refused::EStopLatched);
        }
        if let Some(reason) = self.active_condition() {
            return Err(Refused::ConditionActive(reason));
        }
        self.state = SupervisorState::Armed;
        self.saturated_run = 0;
        self.slew_run = 0;
        self.frozen_run = 0;
        self.overruns_seen = 0; // the burst window starts with this arming
        Ok(Accepted::Changed)
    }

    /// `disarm`: `Armed` -> `Inactive`; in any other state nothing changes.
    #[inline]
    pub fn disarm(&mut self, _k: u64) -> Accepted {
        if self.state == SupervisorState::Armed {
            self.state = SupervisorState::Inactive;
            Accepted::Changed
        } else {
            Accepted::Unchanged
        }
    }

    /// `estop` (the operator's request): latches, and trips unless already in fault.
    #[inline]
    pub fn estop(&mut self, k: u64) -> Accepted {
        let was = self.estop;
        self.estop = true;
        self.raise(k, TripDetail::EStop);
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
        if self.state != SupervisorState::Fault && !self.estop {
            return Ok(Accepted::Unchanged);
        }
        if let Some(reason) = self.active_condition() {
            return Err(Refused::ConditionActive(reason));
        }
        self.estop = false;
        if self.state == SupervisorState::Fault {
            self.state = SupervisorState::Inactive;
        }
        if let Some(t) = self.trip.take() {
            self.last_trip = Some(t);
        }
        self.saturated_run = 0;
        self.slew_run = 0;
        self.frozen_run = 0;
        Ok(Accepted::Changed)
    }

    /// A condition present now (the ones that can persist: an asserted e-stop input, a
    /// failing backend, a device fault, an invalid or stale sensor, a position outside the
    /// soft limits, an overrun burst in the window).
    pub fn active_condition(&self) -> Option<TripReason> {
        if self.estop_input {
            Some(TripReason::EStopInput)
        } else if self.backend_failing.is_some() {
            Some(TripReason::BackendError)
        } else if self.device_fault.is_some() {
            Some(TripReason::DeviceFault)
        } else if self.sample_not_finite {
            Some(TripReason::SensorNotFinite)
        } else if self.stale_run >= self.limits.config.stale_periods {
            Some(TripReason::SensorStale)
        } else if self.outside_soft {
            Some(TripReason::SoftLimit)
        } else if self.burst_in_window(self.now).is_some() {
            Some(TripReason::OverrunBurst)
        } else {
            None
        }
    }

    /// The command for this period from the controller's `u_raw` [V], with reference `r`
    /// [m], its speed `dr` [m/s], the position `y` [m] and the active controller's bank id:
    /// 0 V unless armed; the following error, the reference's soft limits, a non-finite
    /// output, saturation (clamp to +/- max_volts) and the slew limit. Returns the volts to
    /// write.
    #[inline]
    pub fn command(&mut self, k: u64, u_raw: f64, r: f64, dr: f64, y: f64, controller: u8) -> f64 {
        if self.state != SupervisorState::Armed {
            self.saturated_run = 0;
            self.slew_run = 0;
            return 0.0;
        }
        let l = self.limits;
        let c = l.config;
        if !(c.soft_min..=c.soft_max).contains(&r) {
            self.raise(
                k,
                TripDetail::SoftLimit {
                    which: SoftLimitSource::Reference,
                    value_m: r,
                    min_m: c.soft_min,
                    max_m: c.soft_max,
                },
            );
            return 0.0;
        }
        if y.is_finite() {
            let error = (r - y).abs();
            let limit = l.ferror_limit(dr);
            if error > limit {
                self.raise(
                    k,
                    TripDetail::FollowingError {
                        error_m: error,
                        limit_m: limit,
                        dr_m_per_s: dr,
                    },
                );
                return 0.0;
            }
        }
        if !u_raw.is_finite() {
            self.raise(
                k,
                TripDetail::CommandNotFinite {
                    controller,
                    value: u_raw,
                },
            );
            return 0.0;
        }
        let clamped = u_raw.clamp(-l.max_volts, l.max_volts);
        if u_raw.abs() >= l.max_volts {
            self.saturated_run += 1;
            if self.saturated_run > l.saturation_periods {
                self.raise(
                    k,
                    TripDetail::CommandSaturation {
                        requested_v: u_raw,
                        periods: self.saturated_run,
                    },
                );
                return 0.0;
            }
        } else {
            self.saturated_run = 0;
        }
        let step = clamped - self.u_written;
        let u = if step.abs() > c.slew_v_per_period {
            self.slew_run += 1;
            self.u_written + c.slew_v_per_period.copysign(step)
        } else {
            self.slew_run = 0;
            clamped
        };
        if let Some(limit) = l.slew_trip_periods
            && self.slew_run > limit
        {
            self.raise(
                k,
                TripDetail::SlewRate {
                    command_v: u,
                    periods: self.slew_run,
                },
            );
            return 0.0;
        }
        u
    }

    /// The period's write went out: `volts` (0 for the safe command).
    #[inline]
    pub fn on_written(&mut self, k: u64, volts: f64) {
        if self.backend_failing == Some(HalCall::Write) {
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
        self.backend_failing = Some(HalCall::Write);
        // Found after the write: unless the safe command that follows goes out, the next
        // period's write is the safe one.
        self.raise(
            k,
            TripDetail::Backend {
                during: HalCall::Write,
                kind,
            },
        );
    }

    /// After period `k`'s work: whether it overran into the next period. Counted only while
    /// armed: at rest the pump is at 0 V whatever the timing, and a burst while inactive
    /// (start-up page faults, a VM's scheduling stalls) must not leave the rig in fault
    /// before anyone armed it.
    #[inline]
    pub fn on_period_end(&mut self, k: u64, overran: bool) {
        if !overran || self.state != SupervisorState::Armed {
            return;
        }
        let burst = self.limits.config.overrun_burst as usize;
        self.overrun_ticks[(self.overruns_seen as usize) % burst] = k;
        self.overruns_seen += 1;
        if let Some(overruns) = self.burst_in_window(k) {
            let window = self.limits.config.overrun_window;
            self.raise(k, TripDetail::OverrunBurst { overruns, window });
        }
    }

    /// `overrun_burst` overruns within the `overrun_window` periods up to tick `k`?
    fn burst_in_window(&self, k: u64) -> Option<u32> {
        let c = &self.limits.config;
        let burst = c.overrun_burst as usize;
        if (self.overruns_seen as usize) < burst {
            return None;
        }
        // The oldest of the last `burst` overruns is the slot written next.
        let oldest = self.overrun_ticks[(self.overruns_seen as usize) % burst];
        (k.saturating_sub(oldest) < u64::from(c.overrun_window)).then_some(c.overrun_burst)
    }

    /// The loop body panicked: the caller has written the safe command at tick `k`.
    pub fn on_panic(&mut self, k: u64) {
        self.raise(k, TripDetail::LoopPanic);
        self.on_written(k, 0.0);
    }
}
