//! The end-of-run report: tracking metrics (docs/plant.md §7) and loop timing, as a table
//! for the terminal and as JSON next to the recording.

use std::fmt;

use eha_control::metrics::{TrackingMetrics, percentile, settling_time};

use crate::control_loop::LoopStats;
use crate::telemetry::TickRecord;

/// Percentiles of a timing series.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Percentiles {
    /// Median, in the series' unit.
    pub p50: f64,
    /// 99th percentile, in the series' unit.
    pub p99: f64,
    /// 99.9th percentile, in the series' unit.
    pub p999: f64,
    /// Largest value, in the series' unit.
    pub max: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles; zeros for an empty series.
    pub fn of(mut values: Vec<f64>) -> Percentiles {
        if values.is_empty() {
            return Percentiles::default();
        }
        values.sort_by(f64::total_cmp);
        Percentiles {
            p50: percentile(&values, 0.50),
            p99: percentile(&values, 0.99),
            p999: percentile(&values, 0.999),
            max: values[values.len() - 1],
        }
    }
}

/// Tracking figures of one run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Tracking {
    /// sqrt(sum e_k^2) [m].
    pub sqrt_sum_e2: f64,
    /// RMS error [m]: what the thesis calls its "2-norm".
    pub rms: f64,
    /// Largest tracking error |e| = |r - x| [m].
    pub max_abs_e: f64,
    /// Band used for the settling time [m].
    pub settling_band: f64,
    /// Last time |e| left the band [s]; None if it never entered it for good.
    pub settling_time: Option<f64>,
    /// max |u| the controllers commanded, before the saturation [V] (docs/plant.md §7's
    /// "max |u| commanded"; above the +/-10 V limit when a controller asks more than the pump
    /// can take).
    pub max_abs_u_commanded: f64,
    /// max |u| applied, the command written after the supervisor's limits [V]: at most the
    /// saturation limit.
    pub max_abs_u_applied: f64,
    /// Fraction of the periods (0 to 1) whose command was saturated.
    pub saturated_fraction: f64,
    /// Periods the figures are computed over.
    pub samples: u64,
}

/// Loop timing figures of one run (zero in lockstep, where the loop is not timed).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Timing {
    /// How late each period started after its scheduled time [us].
    pub lateness_us: Percentiles,
    /// Time the loop spent computing each period [ns].
    pub compute_ns: Percentiles,
    /// The loop's own counters (overruns, faults and the like).
    pub stats: LoopStats,
}

/// Computes the tracking metrics of a run. The settling band is 2 % of the largest |r|
/// but never below ten encoder counts, so that quantisation alone cannot keep the error out.
pub fn tracking(records: &[TickRecord], resolution: f64) -> Tracking {
    let mut m = TrackingMetrics::default();
    for rec in records {
        // u_raw: the controller's output before the supervisor's limits (0 V while not armed).
        m.push(rec.e, rec.u_raw, rec.u, rec.saturated);
    }
    let max_r = records.iter().map(|r| r.r.abs()).fold(0.0, f64::max);
    let band = (0.02 * max_r).max(10.0 * resolution);
    let t: Vec<f64> = records.iter().map(|r| r.t).collect();
    let e: Vec<f64> = records.iter().map(|r| r.e).collect();
    Tracking {
        sqrt_sum_e2: m.error_2norm(),
        rms: m.rms(),
        max_abs_e: m.max_abs_error(),
        settling_band: band,
        settling_time: settling_time(&t, &e, band),
        max_abs_u_commanded: m.max_abs_commanded(),
        max_abs_u_applied: m.max_abs_applied(),
        saturated_fraction: m.saturated_fraction(),
        samples: m.n(),
    }
}

/// The loop timing figures of a run: percentiles of the per-period lateness and compute
/// time, and the loop's counters.
pub fn timing(records: &[TickRecord], stats: LoopStats) -> Timing {
    Timing {
        lateness_us: Percentiles::of(
            records
                .iter()
                .map(|r| r.lateness_ns as f64 * 1e-3)
                .collect(),
        ),
        compute_ns: Percentiles::of(records.iter().map(|r| r.compute_ns as f64).collect()),
        stats,
    }
}

/// The estimator's health over a run (eha_control's `InnovationStats`).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct EstimatorReport {
    /// Measurements used in an update.
    pub updates: u64,
    /// Missing (non-finite) measurements, for which the filter only predicted.
    pub missing: u64,
    /// Measurements rejected by the innovation gate.
    pub gated: u64,
    /// Steps whose result was not finite or left the velocity envelope (filter restarted).
    pub numerical_faults: u64,
    /// Mean innovation [m].
    pub innovation_mean: f64,
    /// Mean normalised innovation squared.
    pub nis_mean: f64,
}

impl From<eha_control::estimator::InnovationStats> for EstimatorReport {
    fn from(s: eha_control::estimator::InnovationStats) -> Self {
        Self {
            updates: s.count,
            missing: s.missing,
            gated: s.gated,
            numerical_faults: s.numerical_faults,
            innovation_mean: s.mean,
            nis_mean: s.nis_mean,
        }
    }
}

/// Ticks after a switch over which the incoming controller's own period-to-period change is
/// measured, for comparison with the jump at the switch.
pub const SWITCH_WINDOW: usize = 50;

/// |u_k - u_{k-1}| statistics over a window of ticks [V].
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StepChange {
    /// Ticks in the window (fewer than [`SWITCH_WINDOW`] when the run or the next switch
    /// comes first).
    pub ticks: usize,
    /// Median change over the window [V].
    pub median: f64,
    /// Largest change over the window [V].
    pub max: f64,
}

/// One controller switch as the recording shows it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SwitchReport {
    /// Period index of the switch.
    pub tick: u64,
    /// Scheduled time of that period since the start of the run [s].
    pub t: f64,
    /// Name of the outgoing controller.
    pub from: String,
    /// Name of the incoming controller.
    pub to: String,
    /// Command jump |u_k - u_{k-1}| at the switch tick [V] (applied commands).
    pub jump: f64,
    /// The incoming controller's own |u_j - u_{j-1}| over the ticks after the switch tick.
    pub after: StepChange,
}

/// The switches of a run, from the per-tick controller ids (`names` by id; `initial`: the id
/// the run started with). A record marked `switched`, or whose id differs from the previous
/// record's, is a switch. Before the first record the command was 0 V (the loop's u_{-1}).
pub fn switches(records: &[TickRecord], names: &[String], initial: u8) -> Vec<SwitchReport> {
    let name = |id: u8| {
        names
            .get(usize::from(id))
            .cloned()
            .unwrap_or_else(|| format!("#{id}"))
    };
    // (controller, u) of the record before record i.
    let before = |i: usize| match i {
        0 => (initial, 0.0),
        _ => (records[i - 1].controller, records[i - 1].u),
    };
    let at: Vec<usize> = (0..records.len())
        .filter(|&i| records[i].switched || records[i].controller != before(i).0)
        .collect();
    at.iter()
        .enumerate()
        .map(|(n, &i)| {
            let end = at
                .get(n + 1)
                .copied()
                .unwrap_or(records.len())
                .min(i + 1 + SWITCH_WINDOW);
            let mut changes: Vec<f64> = (i + 1..end)
                .map(|j| (records[j].u - records[j - 1].u).abs())
                .collect();
            changes.sort_by(f64::total_cmp);
            let (from, u_before) = before(i);
            SwitchReport {
                tick: records[i].k,
                t: records[i].t,
                from: name(from),
                to: name(records[i].controller),
                jump: (records[i].u - u_before).abs(),
                after: StepChange {
                    ticks: changes.len(),
                    median: median(&changes),
                    max: changes.last().copied().unwrap_or(0.0),
                },
            }
        })
        .collect()
}

/// Median of sorted values; 0 for none.
fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    match n {
        0 => 0.0,
        _ if n % 2 == 1 => sorted[n / 2],
        _ => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    }
}

/// Everything a run reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    /// The controller the run started with.
    pub controller: String,
    /// Controller names by the id recorded per tick (the CSV's `controller` column).
    pub controllers: Vec<String>,
    /// Every controller switch of the run, in order.
    pub switches: Vec<SwitchReport>,
    /// The reference the run followed, as a short label.
    pub reference: String,
    /// How the simulator ran: `lockstep` or `realtime`.
    pub mode: String,
    /// Control period [s].
    pub period_s: f64,
    /// Simulated (rig) time the run covered [s].
    pub duration_s: f64,
    /// Tracking metrics.
    pub tracking: Tracking,
    /// Loop timing figures.
    pub timing: Timing,
    /// The EKF's innovations: a consistent filter has `nis_mean` about 1.
    pub estimator: EstimatorReport,
    /// What the operating system granted the loop thread (see [`crate::rt::RtReport`]).
    pub realtime: String,
    /// Wall-clock duration of the run [s].
    pub wall_time_s: f64,
    /// Simulated seconds per wall second.
    pub speed_vs_realtime: f64,
    /// Path of the run's CSV recording.
    pub csv: String,
    /// Path of the run's SVG figure.
    pub plot: String,
    /// The supervisor's trip, if one ended the run.
    pub trip: Option<crate::service::api::Trip>,
    /// What ended the run early (a trip or a loop fault), in words; `None`: it ran to the
    /// end.
    pub fault: Option<String>,
}

impl fmt::Display for RunSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let tr = &self.tracking;
        let ti = &self.timing;
        let mm = |v: f64| format!("{:.4} mm", v * 1e3);
        writeln!(
            f,
            "eha run: {} on {}, {} mode, {:.3} s ({} periods of {} ms)",
            self.controller,
            self.reference,
            self.mode,
            self.duration_s,
            tr.samples,
            self.period_s * 1e3
        )?;
        writeln!(f, "  {:<28} {}", "sqrt(sum e^2)", mm(tr.sqrt_sum_e2))?;
        writeln!(f, "  {:<28} {}", "RMS error", mm(tr.rms))?;
        writeln!(f, "  {:<28} {}", "max |e|", mm(tr.max_abs_e))?;
        let settle = match tr.settling_time {
            Some(t) => format!("{t:.3} s"),
            None => "not settled".to_string(),
        };
        writeln!(
            f,
            "  {:<28} {settle}",
            format!("settling (band {})", mm(tr.settling_band))
        )?;
        writeln!(
            f,
            "  {:<28} {:.3} V commanded, {:.3} V applied",
            "max |u|", tr.max_abs_u_commanded, tr.max_abs_u_applied
        )?;
        writeln!(
            f,
            "  {:<28} {:.1} %",
            "saturated",
            100.0 * tr.saturated_fraction
        )?;
        if self.mode == "lockstep" {
            writeln!(
                f,
                "  {:<28} n/a (lockstep: the loop follows the simulator, not the clock)",
                "loop lateness"
            )?;
        } else {
            let l = &ti.lateness_us;
            writeln!(
                f,
                "  {:<28} {:.1} / {:.1} / {:.1} / {:.1} us",
                "lateness p50/p99/p99.9/max", l.p50, l.p99, l.p999, l.max
            )?;
        }
        writeln!(
            f,
            "  {:<28} {} (missed periods {}, max {:.1} us)",
            "overruns",
            ti.stats.overruns,
            ti.stats.missed_periods,
            ti.stats.max_overrun_ns as f64 * 1e-3
        )?;
        let c = &ti.compute_ns;
        writeln!(
            f,
            "  {:<28} {:.0} / {:.0} / {:.0} ns",
            "compute p50/p99/max", c.p50, c.p99, c.max
        )?;
        writeln!(
            f,
            "  {:<28} {} dropped, {} stale samples",
            "telemetry", ti.stats.dropped_records, ti.stats.stale_samples
        )?;
        let e = &self.estimator;
        writeln!(
            f,
            "  {:<28} {} updates, {} missing, {} gated, {} faults; mean {:.2e} m, NIS {:.3}",
            "EKF innovations",
            e.updates,
            e.missing,
            e.gated,
            e.numerical_faults,
            e.innovation_mean,
            e.nis_mean
        )?;
        writeln!(f, "  {:<28} {}", "real-time", self.realtime)?;
        writeln!(
            f,
            "  {:<28} {:.3} s ({:.1}x real time)",
            "wall time", self.wall_time_s, self.speed_vs_realtime
        )?;
        if !self.switches.is_empty() {
            writeln!(
                f,
                "  switches: jump |u_k - u_k-1| at the switch tick, then the incoming controller's own"
            )?;
            writeln!(
                f,
                "    {:>7} {:>9}  {:<26} {:>10}   own |du| median / max after",
                "tick", "time", "from -> to", "jump"
            )?;
            for s in &self.switches {
                writeln!(
                    f,
                    "    {:>7} {:>7.3} s  {:<26} {:>8.4} V   {:.4} / {:.4} V ({} ticks)",
                    s.tick,
                    s.t,
                    format!("{} -> {}", s.from, s.to),
                    s.jump,
                    s.after.median,
                    s.after.max,
                    s.after.ticks
                )?;
            }
        }
        if let Some(fault) = &self.fault {
            writeln!(f, "  {:<28} {fault}", "FAULT")?;
        }
        writeln!(f, "  recording: {}", self.csv)?;
        write!(f, "  plot:      {}", self.plot)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicBool;

    use eha_config::{Config, ControllerKind, OverrunPolicy};
    use eha_hal::Lifecycle as _;
    use eha_sim::{InProcessRig, SimRigConfig};

    use super::*;
    use crate::control_loop::{LoopSettings, run_on_current_thread};

    /// One second of the shipped configuration (D.4 at 0.02 m) in lockstep on the in-process
    /// rig with `kind`: the records the loop pushed.
    fn d4_records(kind: ControllerKind) -> Vec<TickRecord> {
        let mut config = Config::embedded_default();
        config.controller.kind = kind;
        run_d4(&config, 1000)
    }

    fn run_d4(config: &Config, periods: u64) -> Vec<TickRecord> {
        let config = config.clone();
        let kind = config.controller.kind;
        let parts = crate::assemble::parts(&config).unwrap();
        let settings = LoopSettings {
            overrun_policy: OverrunPolicy::Skip,
            cpu: None,
            ..LoopSettings::for_run(&config, periods)
        };
        let mut rig = InProcessRig::new(SimRigConfig::from_config(&config)).unwrap();
        rig.configure().unwrap();
        rig.activate().unwrap();
        let (tx, mut rx) = crate::telemetry::ring(periods as usize);
        let stop = AtomicBool::new(false);
        let out = run_on_current_thread(rig, parts, settings, tx, &stop);
        assert!(out.fault.is_none(), "{kind:?}: {:?}", out.fault);
        std::iter::from_fn(|| rx.pop().ok()).collect()
    }

    /// docs/plant.md §7 asks for max |u| as commanded. D.4 at 0.02 m peaks at 0.2 m/s, 1.46 x
    /// the 0.137 m/s the pump gives at 10 V (docs/plant.md §6), so every controller saturates
    /// on it: the commanded figure must exceed the 10 V limit while the applied one stays at it
    /// (the independent check: RSMC 11.7 V, the thesis PI+FF 22.9 V). Both figures are
    /// also recomputed here straight from the records.
    #[test]
    fn max_u_is_reported_commanded_and_applied() {
        for kind in [ControllerKind::HinfPiFf, ControllerKind::Rsmc] {
            let records = d4_records(kind);
            let t = tracking(&records, 1e-7);
            let max_raw = records.iter().map(|r| r.u_raw.abs()).fold(0.0, f64::max);
            let max_written = records.iter().map(|r| r.u.abs()).fold(0.0, f64::max);
            println!(
                "{kind:?} on D.4: max |u| commanded {:.3} V, applied {:.3} V, saturated {:.1} %",
                t.max_abs_u_commanded,
                t.max_abs_u_applied,
                100.0 * t.saturated_fraction
            );
            assert_eq!(t.max_abs_u_commanded, max_raw);
            assert_eq!(t.max_abs_u_applied, max_written);
            assert!(
                t.max_abs_u_commanded > 10.5,
                "{kind:?}: commanded {} V: D.4 asks more than the pump's 10 V",
                t.max_abs_u_commanded
            );
            assert!(
                t.max_abs_u_applied <= 10.0 && t.max_abs_u_applied > 9.9,
                "{kind:?}: applied {} V",
                t.max_abs_u_applied
            );
            assert!(t.saturated_fraction > 0.0);
        }
    }

    /// Issue 9: the shipped `rsmc-theorem1` gains position the rig. Theorem 1 alone gave a
    /// sliding time constant of 72 s and left about 2.4 mm of the 20 mm D.4 step for the
    /// whole run; with the decay rate (0.1 s) the error after the reference stops (0.2 s)
    /// must die out: below 0.1 mm from 0.8 s on, i.e. 6 time constants after the stop, leaving
    /// room for the saturated transient.
    #[test]
    fn shipped_theorem1_gains_position_the_rig_on_d4() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/shipped/gains/eha-rsmc-theorem1.toml"
        );
        let file = eha_config::GainsFile::load(std::path::Path::new(path)).unwrap();
        let mut config = Config::embedded_default();
        config.apply_gains(&file, path).unwrap();
        let records = run_d4(&config, 1500);
        let late = records
            .iter()
            .filter(|r| r.t >= 0.8)
            .map(|r| r.e.abs())
            .fold(0.0, f64::max);
        let t = tracking(&records, 1e-7);
        println!(
            "rsmc-theorem1 gains on D.4: RMS {:.4} mm, max |e| after 0.8 s {:.4} mm, final e {:.4} mm",
            t.rms * 1e3,
            late * 1e3,
            records.last().unwrap().e * 1e3
        );
        assert!(late < 1e-4, "|e| after 0.8 s up to {late} m");
    }
}
