//! Every check trips at the tick its condition appears, with its reason, and the rig gets 0 V
//! in that period (conditions found before the write) or the next (found after it); `arm`
//! and `reset` are refused when they must be. Limits are the shipped ones, with the expected
//! trip ticks worked out here from the configuration's numbers.

use eha_config::Config;
use eha_hal::{ErrorKind, Sample, SampleStatus};
use eha_supervisor::*;

fn limits() -> Limits {
    Config::embedded_default().supervisor_limits()
}

/// A valid sample without a device fault.
fn sample(seq: u64, position: f64) -> Sample {
    Sample {
        seq,
        t: seq as f64 * 1e-3,
        position,
        status: SampleStatus {
            valid: position.is_finite(),
            ..SampleStatus::FRESH
        },
    }
}

/// One period as the loop runs it: sample, command, write (0 V unless armed), period end.
struct Rig {
    sup: Supervisor,
    k: u64,
    seq: u64,
    x: f64,
}

impl Rig {
    fn new() -> Rig {
        Rig {
            sup: Supervisor::new(limits()),
            k: 0,
            seq: 0,
            x: 0.0,
        }
    }

    fn armed() -> Rig {
        let mut r = Rig::new();
        r.period(0.0, 0.0, 0.0);
        r.sup.arm(r.k).unwrap();
        r
    }

    /// A period with a new sample at `self.x`; returns the volts written.
    fn period(&mut self, u_raw: f64, r: f64, dr: f64) -> f64 {
        let (seq, x) = (self.seq, self.x);
        self.period_with(seq, x, u_raw, r, dr, false)
    }

    fn period_with(&mut self, seq: u64, x: f64, u_raw: f64, r: f64, dr: f64, overran: bool) -> f64 {
        let k = self.k;
        self.sup.on_sample(k, &sample(seq, x));
        let u = self.sup.command(k, u_raw, r, dr, x, 0);
        let written = if self.sup.applies_command() { u } else { 0.0 };
        self.sup.on_written(k, written);
        self.sup.on_period_end(k, overran);
        self.k += 1;
        self.seq = seq + 1;
        written
    }

    /// A period with the piston moving on by 1 um (a driven piston, not a frozen reading).
    fn drive(&mut self, u_raw: f64) -> f64 {
        self.x += 1e-6;
        let r = self.x;
        self.period(u_raw, r, 0.0)
    }

    fn trip(&self) -> TripEvent {
        self.sup.trip().expect("a trip")
    }
}

#[test]
fn limits_come_from_the_configuration() {
    let l = limits();
    // 3 x Dp Kv 10 V / Ap = 3 x 0.137 m/s over 1 ms (docs/plant.md §2.2).
    assert!((l.max_speed - 0.137).abs() < 1e-3, "{}", l.max_speed);
    assert!((l.max_step_per_period - 3.0 * l.max_speed * 1e-3).abs() < 1e-15);
    assert_eq!(l.saturation_periods, 500);
    assert_eq!(l.slew_trip_periods, None);
    assert_eq!((l.config.soft_min, l.config.soft_max), (-0.055, 0.055));
    assert!((l.ferror_limit(-0.1) - (0.012 + 0.1 * 0.1)).abs() < 1e-15);
}

#[test]
fn starts_inactive_and_writes_nothing_until_armed() {
    let mut r = Rig::new();
    assert_eq!(r.sup.state(), SupervisorState::Inactive);
    assert_eq!(r.period(5.0, 0.0, 0.0), 0.0);
    assert_eq!(r.sup.arm(r.k), Ok(Accepted::Changed));
    assert_eq!(r.sup.arm(r.k), Ok(Accepted::Unchanged));
    assert_eq!(r.period(5.0, 0.0, 0.0), 5.0);
    assert_eq!(r.sup.disarm(r.k), Accepted::Changed);
    assert_eq!(r.period(5.0, 0.0, 0.0), 0.0);
    assert_eq!(r.sup.trips(), 0);
}

#[test]
fn a_non_finite_sample_trips_in_its_own_period_and_blocks_reset_while_it_lasts() {
    let mut r = Rig::armed();
    for _ in 0..10 {
        assert_eq!(r.period(2.0, 0.0, 0.0), 2.0);
    }
    let k = r.k;
    r.x = f64::NAN;
    assert_eq!(r.period(2.0, 0.0, 0.0), 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::SensorNotFinite, k, Some(k))
    );
    assert_eq!(r.sup.state(), SupervisorState::Fault);
    assert_eq!(
        r.sup.arm(r.k),
        Err(Refused::InFault(TripReason::SensorNotFinite))
    );
    r.period(0.0, 0.0, 0.0);
    assert_eq!(
        r.sup.reset(r.k),
        Err(Refused::ConditionActive(TripReason::SensorNotFinite))
    );
    r.x = 0.0;
    r.period(0.0, 0.0, 0.0);
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
    assert_eq!(r.sup.state(), SupervisorState::Inactive);
    assert_eq!(r.sup.last_trip().unwrap().tick, k);
    assert_eq!(r.sup.arm(r.k), Ok(Accepted::Changed));
}

#[test]
fn a_jump_beyond_what_the_pump_allows_trips_and_a_fast_move_does_not() {
    let l = limits();
    let mut r = Rig::armed();
    // Moving at the pump's top speed, and then 2.9x it, is physics; 3.01x is not.
    for factor in [1.0, 2.9] {
        r.x += factor * l.max_speed * 1e-3;
        r.period(10.0, r.x, 0.0);
    }
    assert!(r.sup.trip().is_none());
    let k = r.k;
    r.x += 3.01 * l.max_speed * 1e-3;
    assert_eq!(r.period(10.0, r.x, 0.0), 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::PositionJump, k, Some(k))
    );
    assert!(
        matches!(t.detail, TripDetail::PositionJump { periods: 1, jump_m, limit_m }
            if jump_m > limit_m && limit_m == l.max_step_per_period),
        "{t:?}"
    );
    // The new reading is the baseline: reset is allowed, and the next period is no jump.
    r.period(0.0, 0.0, 0.0);
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
    r.period(0.0, 0.0, 0.0);
    assert!(r.sup.trip().is_none());
}

#[test]
fn the_jump_limit_grows_with_the_periods_between_samples() {
    let l = limits();
    let mut r = Rig::armed();
    // Two plant periods since the last sample (one stale period in real time): twice the step.
    let step = 1.9 * l.max_step_per_period;
    let seq = r.seq + 1;
    let x = r.x + step;
    r.period_with(seq, x, 1.0, x, 0.0, false);
    assert!(r.sup.trip().is_none(), "{:?}", r.sup.trip());
}

#[test]
fn a_stale_sensor_trips_after_stale_periods_without_a_new_sample() {
    let l = limits();
    let mut r = Rig::armed();
    r.period(0.5, 0.0, 0.0);
    let seq = r.seq;
    // The sample of period `seq`, then again and again: the stale_periods-th repeat trips.
    r.period_with(seq, 0.0, 0.5, 0.0, 0.0, false);
    let first_repeat = r.k;
    for i in 0..l.config.stale_periods - 1 {
        r.period_with(seq, 0.0, 0.5, 0.0, 0.0, false);
        assert!(r.sup.trip().is_none(), "tripped after {} repeats", i + 1);
    }
    r.period_with(seq, 0.0, 0.5, 0.0, 0.0, false);
    let t = r.trip();
    let expect = first_repeat + u64::from(l.config.stale_periods) - 1;
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::SensorStale, expect, Some(expect))
    );
    assert_eq!(
        t.detail,
        TripDetail::SensorStale {
            cause: StaleCause::NoSample {
                periods: l.config.stale_periods
            }
        }
    );
    assert_eq!(
        r.sup.reset(r.k),
        Err(Refused::ConditionActive(TripReason::SensorStale))
    );
    r.period_with(seq + 1, 0.0, 0.0, 0.0, 0.0, false);
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
}

#[test]
fn a_single_stale_period_is_tolerated() {
    // Real time sees about 2 % single stale periods (unsynchronised clocks).
    let mut r = Rig::armed();
    for _ in 0..200 {
        let seq = r.seq;
        r.period_with(seq, 0.0, 0.5, 0.0, 0.0, false);
        r.period_with(seq, 0.0, 0.5, 0.0, 0.0, false);
    }
    assert!(r.sup.trip().is_none());
}

#[test]
fn a_frozen_reading_while_the_pump_is_driven_trips_and_one_at_rest_does_not() {
    let l = limits();
    // At rest (0 V, or below frozen_min_volts): a constant reading is a stopped piston.
    let mut r = Rig::armed();
    for _ in 0..10 * l.config.frozen_periods {
        r.period(0.5 * l.config.frozen_min_volts, 0.0, 0.0);
    }
    assert!(r.sup.trip().is_none());
    // Driven: the frozen_periods-th new sample with the same reading trips.
    r.period(2.0, 0.0, 0.0);
    let first = r.k;
    for _ in 1..l.config.frozen_periods {
        r.period(2.0, 0.0, 0.0);
        assert!(r.sup.trip().is_none());
    }
    r.period(2.0, 0.0, 0.0);
    let t = r.trip();
    let expect = first + u64::from(l.config.frozen_periods) - 1;
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::SensorStale, expect, Some(expect))
    );
    assert!(
        t.describe(&l, &["pid"]).to_string().contains("frozen"),
        "{}",
        t.describe(&l, &["pid"]).to_string()
    );
}

#[test]
fn leaving_the_soft_limits_trips_for_the_position_and_for_the_reference() {
    let l = limits();
    let mut r = Rig::new();
    r.x = l.config.soft_max;
    r.period(0.0, l.config.soft_max, 0.0);
    r.sup.arm(r.k).unwrap();
    r.period(0.0, l.config.soft_max, 0.0);
    assert!(r.sup.trip().is_none(), "the limit itself is inside");
    r.x = l.config.soft_max + 1e-6;
    let k = r.k;
    assert_eq!(r.period(3.0, l.config.soft_max, 0.0), 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::SoftLimit, k, Some(k))
    );
    assert!(t.describe(&l, &[]).to_string().starts_with("position"));
    r.period(0.0, 0.0, 0.0);
    assert_eq!(
        r.sup.reset(r.k),
        Err(Refused::ConditionActive(TripReason::SoftLimit))
    );
    assert_eq!(r.sup.arm(r.k), Err(Refused::InFault(TripReason::SoftLimit)));

    // The reference leaving the band trips before the piston follows it.
    let mut r = Rig::armed();
    let k = r.k;
    assert_eq!(r.period(3.0, l.config.soft_min - 1e-6, 0.0), 0.0);
    let t = r.trip();
    assert_eq!((t.reason(), t.tick), (TripReason::SoftLimit, k));
    assert!(t.describe(&l, &[]).to_string().starts_with("reference"));
    // Only the position persists: the reference is gone with the disarm.
    r.period(0.0, 0.0, 0.0);
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
}

#[test]
fn the_following_error_limit_grows_with_the_reference_speed() {
    let l = limits();
    let mut r = Rig::armed();
    // At 0.1 m/s the limit is 12 mm + 10 mm: 21 mm is inside, at rest 12.1 mm is not.
    r.period(1.0, 0.021, 0.1);
    assert!(r.sup.trip().is_none());
    r.period(1.0, 0.0119, 0.0);
    assert!(r.sup.trip().is_none());
    let k = r.k;
    assert_eq!(r.period(1.0, l.config.min_ferror + 1e-4, 0.0), 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::FollowingError, k, Some(k))
    );
    let TripDetail::FollowingError {
        error_m,
        limit_m,
        dr_m_per_s,
    } = t.detail
    else {
        panic!("{t:?}")
    };
    assert!((error_m - (l.config.min_ferror + 1e-4)).abs() < 1e-15);
    assert_eq!((limit_m, dr_m_per_s), (l.config.min_ferror, 0.0));
    // Not a persisting condition: reset goes through.
    r.period(0.0, 0.0, 0.0);
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
}

#[test]
fn the_following_error_is_not_checked_while_inactive() {
    let mut r = Rig::new();
    for _ in 0..10 {
        r.period(0.0, 0.05, 0.0);
    }
    assert!(r.sup.trip().is_none());
}

#[test]
fn saturation_clamps_and_trips_after_the_configured_time() {
    let l = limits();
    let mut r = Rig::armed();
    let first = r.k;
    for i in 0..l.saturation_periods {
        assert_eq!(r.drive(-25.0), -l.max_volts, "period {i}");
    }
    assert!(r.sup.trip().is_none());
    // An unsaturated period restarts the count.
    r.drive(9.0);
    for _ in 0..l.saturation_periods {
        r.drive(25.0);
    }
    assert!(r.sup.trip().is_none());
    let k = r.k;
    assert_eq!(r.drive(25.0), 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::CommandSaturation, k, Some(k))
    );
    assert_eq!(k, first + 2 * l.saturation_periods + 1);
    assert_eq!(
        t.detail,
        TripDetail::CommandSaturation {
            requested_v: 25.0,
            periods: l.saturation_periods + 1
        }
    );
}

#[test]
fn the_slew_limiter_limits_and_trips_only_when_configured() {
    let mut config = Config::embedded_default();
    config.supervisor.slew_v_per_period = 0.5;
    let mut l = config.supervisor_limits();
    let mut r = Rig::armed();
    r.sup = Supervisor::new(l);
    r.sup.arm(r.k).unwrap();
    // From 0 V to 2 V at 0.5 V per period.
    let got: Vec<f64> = (0..6).map(|_| r.period(2.0, 0.0, 0.0)).collect();
    assert_eq!(got, [0.5, 1.0, 1.5, 2.0, 2.0, 2.0]);
    assert!(r.sup.trip().is_none());

    config.supervisor.slew_trip_s = Some(0.003);
    l = config.supervisor_limits();
    assert_eq!(l.slew_trip_periods, Some(3));
    let mut r = Rig::armed();
    r.sup = Supervisor::new(l);
    r.sup.arm(r.k).unwrap();
    let first = r.k;
    // Limited in every period: the fourth is longer than 3 ms.
    let got: Vec<f64> = (0..5).map(|_| r.period(-5.0, 0.0, 0.0)).collect();
    assert_eq!(got, [-0.5, -1.0, -1.5, 0.0, 0.0]);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::SlewRate, first + 3, Some(first + 3))
    );
}

#[test]
fn a_non_finite_command_trips_in_its_own_period() {
    let mut r = Rig::armed();
    let k = r.k;
    assert_eq!(r.period(f64::INFINITY, 0.0, 0.0), 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::CommandNotFinite, k, Some(k))
    );
    assert_eq!(
        t.describe(&limits(), &["pid"]).to_string(),
        "controller `pid` returned inf"
    );
}

#[test]
fn an_overrun_burst_trips_after_the_write_and_is_safe_the_next_period() {
    let l = limits();
    let mut r = Rig::armed();
    // Every other period overruns: the burst-th one within the window trips at its own end.
    let mut tripped_at = None;
    for i in 0..=(2 * l.config.overrun_burst) {
        let overran = i % 2 == 1;
        let (seq, x) = (r.seq, r.x);
        let k = r.k;
        let written = r.period_with(seq, x, 0.5, 0.0, 0.0, overran);
        if tripped_at.is_none() && r.sup.trip().is_some() {
            tripped_at = Some(k);
            // Found after this period's write: it still carried the command.
            assert_eq!(written, 0.5);
        }
    }
    let k = tripped_at.expect("a trip");
    let t = r.trip();
    assert_eq!(t.reason(), TripReason::OverrunBurst);
    assert_eq!(t.tick, k);
    assert_eq!(t.safe_at_tick, Some(k + 1));
    // The burst is the condition until it leaves the window.
    assert_eq!(
        r.sup.reset(r.k),
        Err(Refused::ConditionActive(TripReason::OverrunBurst))
    );
    for _ in 0..l.config.overrun_window {
        r.period(0.0, 0.0, 0.0);
    }
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
}

#[test]
fn sparse_overruns_do_not_trip() {
    let l = limits();
    let mut r = Rig::armed();
    // One overrun every window / (burst - 1) periods: never `burst` in one window.
    let window = u64::from(l.config.overrun_window);
    let every = window / u64::from(l.config.overrun_burst - 1) + 1;
    for i in 0..(20 * window) {
        let (seq, x) = (r.seq, r.x);
        r.period_with(seq, x, 0.5, 0.0, 0.0, i % every == 0);
    }
    assert!(r.sup.trip().is_none(), "{:?}", r.sup.trip());
}

#[test]
fn backend_errors_trip_and_persist_until_the_backend_answers() {
    let mut r = Rig::armed();
    let k = r.k;
    r.sup.on_read_error(k, ErrorKind::Timeout);
    assert_eq!(r.sup.command(k, 1.0, 0.0, 0.0, f64::NAN, 0), 0.0);
    r.sup.on_written(k, 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::BackendError, k, Some(k))
    );
    assert_eq!(
        t.describe(&limits(), &[]).to_string(),
        "rig error (timeout) while reading the sensor"
    );
    assert_eq!(
        r.sup.reset(k),
        Err(Refused::ConditionActive(TripReason::BackendError))
    );
    r.k += 1;
    r.period(0.0, 0.0, 0.0);
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));

    // A failed write is found after it: the safe command that follows makes it safe.
    let mut r = Rig::armed();
    let k = r.k;
    r.sup.on_sample(k, &sample(r.seq, 0.0));
    r.sup.command(k, 1.0, 0.0, 0.0, 0.0, 0);
    r.sup.on_write_error(k, ErrorKind::Disconnected);
    assert_eq!(r.trip().safe_at_tick, None);
    r.sup.on_safe_written_after_error(k);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.safe_at_tick),
        (TripReason::BackendError, Some(k))
    );
    assert!(
        t.describe(&limits(), &[])
            .to_string()
            .contains("writing the actuator")
    );
    // Still failing as far as the supervisor knows: only a good normal write clears it.
    assert_eq!(
        r.sup.reset(k),
        Err(Refused::ConditionActive(TripReason::BackendError))
    );
}

#[test]
fn the_estop_latches_until_reset_and_arm_is_refused_meanwhile() {
    let mut r = Rig::armed();
    r.period(2.0, 0.0, 0.0);
    let k = r.k;
    r.sup.on_sample(k, &sample(r.seq, 0.0));
    assert_eq!(r.sup.estop(k), Accepted::Changed);
    assert_eq!(r.sup.command(k, 2.0, 0.0, 0.0, 0.0, 0), 0.0);
    r.sup.on_written(k, 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::EStop, k, Some(k))
    );
    assert!(r.sup.estop_latched());
    assert_eq!(r.sup.arm(k), Err(Refused::InFault(TripReason::EStop)));
    assert_eq!(r.sup.estop(k), Accepted::Unchanged);
    assert_eq!(r.sup.reset(k), Ok(Accepted::Changed));
    assert!(!r.sup.estop_latched());
    assert_eq!(r.sup.arm(k), Ok(Accepted::Changed));
}

#[test]
fn the_first_trip_is_kept_and_an_estop_in_fault_still_latches() {
    let mut r = Rig::armed();
    r.x = f64::NAN;
    r.period(1.0, 0.0, 0.0);
    r.sup.estop(r.k);
    assert_eq!(r.trip().reason(), TripReason::SensorNotFinite);
    assert!(r.sup.estop_latched());
    assert_eq!(r.sup.trips(), 1);
}

#[test]
fn sensor_checks_trip_while_inactive_too() {
    let mut r = Rig::new();
    r.period(0.0, 0.0, 0.0);
    r.x = 0.01;
    r.period(0.0, 0.0, 0.0);
    assert_eq!(r.trip().reason(), TripReason::PositionJump);
    assert_eq!(
        r.sup.arm(r.k),
        Err(Refused::InFault(TripReason::PositionJump))
    );
}

#[test]
fn every_reason_has_a_name_and_its_protocol_spelling() {
    for reason in TripReason::ALL {
        assert!(!reason.name().is_empty());
    }
    let json = |r: TripReason| serde_json::to_string(&r).unwrap();
    assert_eq!(json(TripReason::EStop), "\"e_stop\"");
    assert_eq!(json(TripReason::EStopInput), "\"estop_input\"");
    assert_eq!(json(TripReason::DeviceFault), "\"device_fault\"");
    assert_eq!(json(TripReason::FollowingError), "\"following_error\"");
    let state = |s: SupervisorState| serde_json::to_string(&s).unwrap();
    assert_eq!(state(SupervisorState::Unconfigured), "\"unconfigured\"");
    assert_eq!(state(SupervisorState::Fault), "\"fault\"");
}

/// The frozen-reading check's premise on the simulated rig (the truth plant of docs/plant.md §3
/// with the 0.1 um encoder): `frozen_min_volts` from rest changes the reading within a third
/// of `frozen_periods`, so a reading unchanged for `frozen_periods` under that command is the
/// counter, not the piston. Also with the +/-10 % friction drift of D.2.2.
#[test]
fn frozen_min_volts_moves_the_piston_well_within_frozen_periods() {
    use eha_hal::pacing::RigPacing;
    use eha_hal::{Actuator, Lifecycle as _, PositionSensor};
    use eha_sim::{InProcessRig, SimRigConfig};
    let mut config = Config::embedded_default();
    let l = config.supervisor_limits();
    for (drift, lag) in [(0.0, 0.0), (0.1, 0.0), (0.0, 0.005), (0.0, 0.02)] {
        config.plant.drift.amplitude = drift;
        config.plant.motor_lag = lag;
        for sign in [1.0, -1.0] {
            let mut rig = InProcessRig::new(SimRigConfig::from_config(&config)).unwrap();
            rig.configure().unwrap();
            rig.activate().unwrap();
            let y0 = rig.read().unwrap().position;
            let mut periods = None;
            for k in 1..=u64::from(l.config.frozen_periods) {
                rig.write(sign * l.config.frozen_min_volts).unwrap();
                rig.await_period().unwrap();
                if rig.read().unwrap().position != y0 {
                    periods = Some(k);
                    break;
                }
            }
            let periods = periods.expect("the reading changes within frozen_periods");
            println!(
                "{} V from rest (drift {drift}, motor lag {lag} s): the reading changes after \
                 {periods} periods (frozen_periods {})",
                sign * l.config.frozen_min_volts,
                l.config.frozen_periods
            );
            assert!(
                3 * periods <= u64::from(l.config.frozen_periods),
                "{periods} periods at {} V",
                sign * l.config.frozen_min_volts
            );
        }
    }
}

#[test]
fn overruns_while_inactive_do_not_trip() {
    let l = limits();
    let mut r = Rig::new();
    for _ in 0..(4 * l.config.overrun_burst) {
        let (seq, x) = (r.seq, r.x);
        r.period_with(seq, x, 0.5, 0.0, 0.0, true);
    }
    assert!(r.sup.trip().is_none(), "{:?}", r.sup.trip());
    assert_eq!(r.sup.state(), SupervisorState::Inactive);
}

// ---- the inputs of the HAL's capabilities: sample status, e-stop input, enable output ----

impl Rig {
    /// A period with this sample (status and all); returns the volts written.
    fn period_sample(&mut self, s: Sample, u_raw: f64) -> f64 {
        let k = self.k;
        self.sup.on_sample(k, &s);
        let u = self.sup.command(k, u_raw, s.position, 0.0, s.position, 0);
        let written = if self.sup.applies_command() { u } else { 0.0 };
        self.sup.on_written(k, written);
        self.sup.on_period_end(k, false);
        self.k += 1;
        self.seq = s.seq + 1;
        written
    }
}

fn faulty(seq: u64, position: f64, code: u32) -> Sample {
    Sample {
        status: SampleStatus {
            device_fault: Some(code),
            ..SampleStatus::FRESH
        },
        ..sample(seq, position)
    }
}

#[test]
fn a_device_fault_trips_even_while_disarmed_and_blocks_reset_while_reported() {
    let mut r = Rig::new();
    r.period(0.0, 0.0, 0.0);
    let k = r.k;
    assert_eq!(r.period_sample(faulty(r.seq, 0.0, 0x8130), 0.0), 0.0);
    let t = r.trip();
    assert_eq!(
        (t.detail, t.tick, t.safe_at_tick),
        (TripDetail::DeviceFault { code: 0x8130 }, k, Some(k))
    );
    assert_eq!(t.reason(), TripReason::DeviceFault);
    assert_eq!(
        t.describe(&limits(), &[]).to_string(),
        "device fault code 0x00008130 reported with the sample"
    );
    assert_eq!(r.sup.state(), SupervisorState::Fault);
    assert_eq!(
        r.sup.arm(r.k),
        Err(Refused::InFault(TripReason::DeviceFault))
    );
    // Still reported: the condition persists.
    r.period_sample(faulty(r.seq, 0.0, 0x8130), 0.0);
    assert_eq!(
        r.sup.reset(r.k),
        Err(Refused::ConditionActive(TripReason::DeviceFault))
    );
    // A sample without it clears the condition.
    r.period(0.0, 0.0, 0.0);
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
    assert_eq!(r.sup.arm(r.k), Ok(Accepted::Changed));
}

#[test]
fn a_device_fault_while_armed_makes_that_periods_write_zero() {
    let mut r = Rig::armed();
    assert_eq!(r.period(2.0, 0.0, 0.0), 2.0);
    let k = r.k;
    assert_eq!(r.period_sample(faulty(r.seq, 0.0, 7), 2.0), 0.0);
    assert_eq!(
        (r.trip().reason(), r.trip().safe_at_tick),
        (TripReason::DeviceFault, Some(k))
    );
}

#[test]
fn a_sample_flagged_invalid_trips_like_a_nan_position() {
    let mut r = Rig::armed();
    r.period(1.0, 0.0, 0.0);
    let k = r.k;
    // Flagged invalid with a finite (stale) position: the flag decides.
    let flagged = Sample {
        status: SampleStatus {
            valid: false,
            ..SampleStatus::FRESH
        },
        ..sample(r.seq, 0.0)
    };
    assert_eq!(r.period_sample(flagged, 1.0), 0.0);
    let t = r.trip();
    assert_eq!(
        (t.reason(), t.tick, t.safe_at_tick),
        (TripReason::SensorNotFinite, k, Some(k))
    );
    r.period_sample(flagged, 0.0);
    assert_eq!(
        r.sup.reset(r.k),
        Err(Refused::ConditionActive(TripReason::SensorNotFinite))
    );
    r.period(0.0, 0.0, 0.0);
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
}

#[test]
fn the_estop_input_latches_in_every_state_and_reset_waits_for_its_release() {
    // Disarmed: it trips and latches all the same.
    let mut r = Rig::new();
    r.period(0.0, 0.0, 0.0);
    let k = r.k;
    r.sup.on_estop_input(k, true);
    r.period(0.0, 0.0, 0.0);
    let t = r.trip();
    assert_eq!(
        (t.detail, t.tick, t.safe_at_tick),
        (TripDetail::EStopInput, k, Some(k))
    );
    assert_eq!(t.reason(), TripReason::EStopInput);
    assert!(r.sup.estop_latched());
    assert!(!r.sup.wants_enable());
    assert_eq!(
        r.sup.arm(r.k),
        Err(Refused::InFault(TripReason::EStopInput))
    );
    // Refused while still asserted, period after period.
    for _ in 0..3 {
        r.sup.on_estop_input(r.k, true);
        assert_eq!(
            r.sup.reset(r.k),
            Err(Refused::ConditionActive(TripReason::EStopInput))
        );
        r.period(0.0, 0.0, 0.0);
    }
    assert_eq!(r.sup.trips(), 1);
    // Released: the latch stays until reset, which now goes through.
    r.sup.on_estop_input(r.k, false);
    assert_eq!(r.sup.state(), SupervisorState::Fault);
    assert!(r.sup.estop_latched());
    assert_eq!(r.sup.reset(r.k), Ok(Accepted::Changed));
    assert!(!r.sup.estop_latched());
    assert_eq!(r.sup.arm(r.k), Ok(Accepted::Changed));

    // Armed: the period's write is 0 V.
    let mut r = Rig::armed();
    assert_eq!(r.period(2.0, 0.0, 0.0), 2.0);
    let k = r.k;
    r.sup.on_estop_input(k, true);
    assert_eq!(r.period(2.0, 0.0, 0.0), 0.0);
    assert_eq!(
        (r.trip().reason(), r.trip().safe_at_tick),
        (TripReason::EStopInput, Some(k))
    );

    // In fault already: the first trip is kept, the input still latches and blocks reset.
    let mut r = Rig::armed();
    r.x = f64::NAN;
    r.period(1.0, 0.0, 0.0);
    r.x = 0.0;
    r.period(0.0, 0.0, 0.0);
    r.sup.on_estop_input(r.k, true);
    assert_eq!(r.trip().reason(), TripReason::SensorNotFinite);
    assert!(r.sup.estop_latched());
    assert_eq!(
        r.sup.reset(r.k),
        Err(Refused::ConditionActive(TripReason::EStopInput))
    );
}

/// Drives a fresh supervisor into one kind of trip; returns it with the trip.
fn tripped(reason: TripReason) -> Rig {
    let l = limits();
    let mut r = Rig::armed();
    r.period(1.0, 0.0, 0.0);
    let k = r.k;
    match reason {
        TripReason::EStop => {
            r.sup.estop(k);
        }
        TripReason::EStopInput => r.sup.on_estop_input(k, true),
        TripReason::FollowingError => {
            r.period(1.0, 2.0 * l.config.min_ferror, 0.0);
        }
        TripReason::SoftLimit => {
            r.period(1.0, l.config.soft_max + 1e-3, 0.0);
        }
        TripReason::SensorStale => {
            let seq = r.seq;
            for _ in 0..=l.config.stale_periods {
                r.period_with(seq, 0.0, 0.5, 0.0, 0.0, false);
            }
        }
        TripReason::SensorNotFinite => {
            r.x = f64::NAN;
            r.period(1.0, 0.0, 0.0);
        }
        TripReason::PositionJump => {
            r.x += 2.0 * l.max_step_per_period;
            r.period(1.0, r.x, 0.0);
        }
        TripReason::CommandSaturation => {
            for _ in 0..=l.saturation_periods {
                r.drive(25.0);
            }
        }
        TripReason::SlewRate => {
            let mut config = Config::embedded_default();
            config.supervisor.slew_v_per_period = 0.1;
            config.supervisor.slew_trip_s = Some(0.002);
            r = Rig::new();
            r.sup = Supervisor::new(config.supervisor_limits());
            r.period(0.0, 0.0, 0.0);
            r.sup.arm(r.k).unwrap();
            for _ in 0..5 {
                r.period(5.0, 0.0, 0.0);
            }
        }
        TripReason::BackendError => r.sup.on_read_error(k, ErrorKind::Disconnected),
        TripReason::OverrunBurst => {
            for _ in 0..l.config.overrun_burst {
                let (seq, x) = (r.seq, r.x);
                r.period_with(seq, x, 0.5, 0.0, 0.0, true);
            }
        }
        TripReason::LoopPanic => r.sup.on_panic(k),
        TripReason::CommandNotFinite => {
            r.period(f64::NAN, 0.0, 0.0);
        }
        TripReason::DeviceFault => {
            let s = faulty(r.seq, r.x, 1);
            r.period_sample(s, 1.0);
        }
        other => panic!("no way to trip {other:?} here"),
    }
    r
}

#[test]
fn the_enable_output_is_wanted_only_while_armed_and_never_after_a_trip() {
    let mut r = Rig::new();
    assert!(!r.sup.wants_enable(), "inactive");
    r.period(0.0, 0.0, 0.0);
    r.sup.arm(r.k).unwrap();
    assert!(r.sup.wants_enable(), "armed");
    r.sup.disarm(r.k);
    assert!(!r.sup.wants_enable(), "disarmed");

    for reason in TripReason::ALL {
        let mut r = tripped(reason);
        let t = r
            .sup
            .trip()
            .unwrap_or_else(|| panic!("{reason:?} did not trip"));
        assert_eq!(t.reason(), reason);
        assert!(!r.sup.wants_enable(), "{reason:?}");
        assert!(!r.sup.applies_command(), "{reason:?}");
        // And it stays off in the periods that follow, until reset and arm.
        r.period(1.0, 0.0, 0.0);
        assert!(!r.sup.wants_enable(), "{reason:?}, a period later");
    }
}
