//! `eha-bench compare`: every controller in every scenario through the real daemon and
//! simulator, then metrics, figures and the report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use eha_config::Config;
use eha_control::reference::{Reference, SineSegment};
use serde::Serialize;

use crate::contender::{self, Contender, Entry};
use crate::freq::{self, Crossing, FreqPoint};
use crate::metrics::{self, Tracking};
use crate::plot::{self, Line};
use crate::report;
use crate::runner::{self, Binaries, Job, Outcome};
use crate::scenario::{FreqPlan, Measure, Scenario};

/// What to compare, and where the results go.
#[derive(Debug, Clone)]
pub struct CompareOptions {
    /// Directory for the report, the figures, summary.json and one directory per run.
    pub out_dir: PathBuf,
    /// The configuration every run starts from (the embedded simulated rig by default).
    pub base: Config,
    /// The stepped-sine plan of the frequency-response scenario.
    pub plan: FreqPlan,
    /// Half-width of the uniform sensor noise of the `d4_noise` scenario [m].
    pub noise_m: f64,
    /// Scenario ids to run (None: all).
    pub scenarios: Option<Vec<String>>,
    /// Controller labels to run (None: all).
    pub controllers: Option<Vec<String>>,
    /// `NAME=FILE` gains files, each an extra controller.
    pub gains: Vec<String>,
    /// The `ehad` and `eha-sim` executables the runs start.
    pub bins: Binaries,
    /// Runs at a time.
    pub parallel: usize,
    /// Print a line per finished run to stderr.
    pub progress: bool,
    /// Whether this is the reduced (CI) set, for the report.
    pub quick: bool,
}

/// A controller of the comparison as the report lists it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerInfo {
    /// Name in the tables and figures (`--controllers`).
    pub label: String,
    /// The controller kind `ehad` runs (`rsmc`, `pid`, ...); None when skipped.
    pub controller: Option<String>,
    /// What it is (the design behind its gains).
    pub description: String,
    /// The gains file handed to `ehad --gains`; None: the configuration's gains.
    pub gains_file: Option<String>,
    /// Why it was left out of every scenario; None when it ran.
    pub skipped: Option<String>,
}

/// A measured frequency response.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FreqResult {
    /// One point per stepped-sine frequency, in the plan's order.
    pub points: Vec<FreqPoint>,
    /// -3 dB bandwidth.
    pub bandwidth: Crossing,
    /// The +/-3 dB band (ends at a resonance peak too).
    pub band_3db: Crossing,
    /// Largest amplitude ratio of the points [dB] (above 0: a resonance).
    pub peak_db: f64,
    /// Frequency of that largest ratio [rad/s].
    pub peak_rad_s: f64,
}

/// How one controller's run in one scenario ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// The run completed and its recording was read.
    Ok,
    /// ehad stopped the loop on a fault; the metrics cover the recording up to it.
    Fault,
    /// ehad refused the run or failed before a recording (see the row's message).
    Failed,
    /// Not run: the controller was left out of the comparison.
    Skipped,
}

/// One controller in one scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// The controller's label.
    pub label: String,
    /// How the run ended.
    pub status: Status,
    /// ehad's message (failed), the fault text (fault) or why it was skipped.
    pub message: Option<String>,
    /// The run's directory (run.csv, run.svg, summary.json), relative to the output directory.
    pub run_dir: Option<String>,
    /// Wall time of the ehad process [s].
    pub wall_s: Option<f64>,
    /// Tracking metrics (tracking scenarios with data).
    pub tracking: Option<Tracking>,
    /// The measured frequency response (the frequency-response scenario with data).
    pub frequency: Option<FreqResult>,
}

impl Row {
    /// RMS error of a run that produced data.
    pub fn rms(&self) -> Option<f64> {
        self.tracking.as_ref().map(|t| t.rms)
    }
}

/// One scenario's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioResult {
    /// The scenario's stable identifier (see `Scenario::id`).
    pub id: String,
    /// Its heading in the report.
    pub title: String,
    /// What the thesis shows for it.
    pub thesis: String,
    /// Length of each run [s].
    pub duration_s: f64,
    /// One row per controller, in the comparison's order.
    pub rows: Vec<Row>,
    /// The figure, relative to the output directory.
    pub plot: Option<String>,
    /// Why the figure could not be drawn, if it could not.
    pub plot_error: Option<String>,
}

/// Everything a comparison produced (also written as summary.json).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// The reduced (CI) set was run.
    pub quick: bool,
    /// Runs at a time.
    pub parallel: usize,
    /// Number of ehad runs made (controllers times scenarios, less the skipped).
    pub runs: usize,
    /// Wall time of the whole comparison [s].
    pub wall_time_s: f64,
    /// Sum of the runs' simulated seconds.
    pub simulated_s: f64,
    /// Half-width of the `d4_noise` scenario's uniform sensor noise [m].
    pub noise_m: f64,
    /// Piston speed at full command [m/s] (`EhaParams::max_speed`), the limit references are checked against.
    pub max_speed_m_s: f64,
    /// The command saturation of the runs [V] (`actuator.max_volts`).
    pub max_volts: f64,
    /// Amplitude A of the frequency-response reference `A (1 - cos w t)` [m].
    pub freq_amplitude_m: f64,
    /// Every controller of the comparison, run or skipped.
    pub controllers: Vec<ControllerInfo>,
    /// Every scenario's results.
    pub scenarios: Vec<ScenarioResult>,
    /// The thesis's figures next to ours.
    pub thesis_checks: Vec<report::ThesisCheck>,
}

impl Comparison {
    /// The results of scenario `id`.
    pub fn scenario(&self, id: &str) -> Option<&ScenarioResult> {
        self.scenarios.iter().find(|s| s.id == id)
    }

    /// The row of controller `label` in scenario `scenario`.
    pub fn row(&self, scenario: &str, label: &str) -> Option<&Row> {
        self.scenario(scenario)?
            .rows
            .iter()
            .find(|r| r.label == label)
    }
}

fn select_scenarios(all: Vec<Scenario>, only: Option<&[String]>) -> Result<Vec<Scenario>, String> {
    let Some(only) = only else { return Ok(all) };
    let known: Vec<&str> = all.iter().map(|s| s.id).collect();
    if let Some(bad) = only.iter().find(|n| !known.contains(&n.as_str())) {
        return Err(format!(
            "--scenarios: unknown scenario {bad:?}: expected some of {}",
            known.join(", ")
        ));
    }
    Ok(all
        .into_iter()
        .filter(|s| only.iter().any(|n| n == s.id))
        .collect())
}

/// The stepped-sine segments of a run, from the reference ehad built for its configuration.
fn segments(config: &Config) -> Result<Vec<SineSegment>, String> {
    match eha_daemon::assemble::reference(config).map_err(|e| e.to_string())? {
        Reference::SteppedSine(s) => Ok(s.segments().to_vec()),
        other => Err(format!(
            "expected a stepped-sine reference, got {}",
            other.name()
        )),
    }
}

fn frequency_result(points: Vec<FreqPoint>) -> FreqResult {
    let (peak_db, peak_rad_s) =
        points
            .iter()
            .map(|p| (p.ratio_db, p.omega))
            .fold(
                (f64::NEG_INFINITY, f64::NAN),
                |a, b| if b.0 > a.0 { b } else { a },
            );
    FreqResult {
        bandwidth: freq::bandwidth(&points),
        band_3db: freq::band_3db(&points),
        peak_db,
        peak_rad_s,
        points,
    }
}

/// Runs the comparison and writes DIR/report.md, DIR/summary.json and the figures.
pub fn compare(opts: &CompareOptions) -> Result<Comparison, String> {
    let started = Instant::now();
    opts.bins.check()?;
    let scenarios = select_scenarios(
        Scenario::all(&opts.plan, opts.noise_m)?,
        opts.scenarios.as_deref(),
    )?;
    let extra = opts
        .gains
        .iter()
        .map(|g| contender::gains_contender(g))
        .collect::<Result<Vec<Contender>, String>>()?;
    let entries = contender::select(contender::entries(&extra), opts.controllers.as_deref())?;
    std::fs::create_dir_all(&opts.out_dir)
        .map_err(|e| format!("cannot create {}: {e}", opts.out_dir.display()))?;

    // Every (scenario, controller) run, configured and validated before any starts.
    let mut jobs = Vec::new();
    let mut index = Vec::new(); // (scenario, entry) of each job
    for (si, s) in scenarios.iter().enumerate() {
        for (ei, e) in entries.iter().enumerate() {
            let Entry::Run(c) = e else { continue };
            let instance = runner::instance_name(&format!("{}-{}", s.id, c.label));
            let mut config = s.config(&opts.base, &instance)?;
            if opts.parallel > 1 {
                // Measured on 2 CPUs: with two runs (a loop and a simulator each) at once,
                // lockstep waits that spin before blocking slow both down (3.7 s against 3.0 s
                // for the --quick set). Lockstep results do not depend on it.
                config.backend.sim.spin_us = 0;
            }
            let dir = opts.out_dir.join("runs").join(s.id).join(&c.label);
            jobs.push(Job {
                contender: c.clone(),
                config,
                dir,
            });
            index.push((si, ei));
        }
    }
    let total = jobs.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let progress = |i: usize, o: &Outcome| {
        if !opts.progress {
            return;
        }
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        let (si, _) = index[i];
        let what = match o {
            Outcome::Done(d) => match &d.fault {
                None => format!("ok ({:.2} s)", d.wall_s),
                Some(f) => format!("fault: {f}"),
            },
            Outcome::Failed(m) => format!("FAILED: {m}"),
        };
        eprintln!(
            "[{n}/{total}] {} / {}: {what}",
            scenarios[si].id, jobs[i].contender.label
        );
    };
    let outcomes = runner::run_all(&opts.bins, &jobs, opts.parallel, &progress);

    let mut results = Vec::with_capacity(scenarios.len());
    for (si, s) in scenarios.iter().enumerate() {
        let mut rows = Vec::new();
        for (ei, e) in entries.iter().enumerate() {
            let row = match e {
                Entry::Skipped { label, reason } => Row {
                    label: label.clone(),
                    status: Status::Skipped,
                    message: Some(reason.clone()),
                    run_dir: None,
                    wall_s: None,
                    tracking: None,
                    frequency: None,
                },
                Entry::Run(c) => {
                    let j = index
                        .iter()
                        .position(|&x| x == (si, ei))
                        .expect("every run entry has a job");
                    analyse(s, &jobs[j], &outcomes[j], &c.label, &opts.out_dir)
                }
            };
            rows.push(row);
        }
        let mut result = ScenarioResult {
            id: s.id.to_string(),
            title: s.title.clone(),
            thesis: s.thesis.to_string(),
            duration_s: s.duration,
            rows,
            plot: None,
            plot_error: None,
        };
        let data: Vec<Drawn<'_>> = index
            .iter()
            .enumerate()
            .filter(|(_, (s2, _))| *s2 == si)
            .filter_map(|(j, &(_, ei))| {
                outcomes[j].data().map(|d| Drawn {
                    label: &jobs[j].contender.label,
                    colour: ei,
                    data: d,
                })
            })
            .collect();
        let drawn = draw(s, &result, &data, &opts.out_dir);
        match drawn {
            Ok(name) => result.plot = name,
            Err(e) => result.plot_error = Some(e),
        }
        results.push(result);
    }

    let simulated_s = index
        .iter()
        .zip(&outcomes)
        .filter(|(_, o)| o.data().is_some())
        .map(|((si, _), _)| scenarios[*si].duration)
        .sum();
    let mut comparison = Comparison {
        quick: opts.quick,
        parallel: opts.parallel,
        runs: total,
        wall_time_s: 0.0,
        simulated_s,
        noise_m: opts.noise_m,
        max_speed_m_s: opts.base.eha_params().max_speed(),
        max_volts: opts.base.actuator.max_volts,
        freq_amplitude_m: opts.plan.amplitude,
        controllers: entries
            .iter()
            .map(|e| match e {
                Entry::Run(c) => ControllerInfo {
                    label: c.label.clone(),
                    controller: Some(c.kind.name().to_string()),
                    description: c.description.clone(),
                    gains_file: c.gains.as_ref().map(|p| p.display().to_string()),
                    skipped: None,
                },
                Entry::Skipped { label, reason } => ControllerInfo {
                    label: label.clone(),
                    controller: None,
                    description: String::new(),
                    gains_file: None,
                    skipped: Some(reason.clone()),
                },
            })
            .collect(),
        scenarios: results,
        thesis_checks: Vec::new(),
    };
    comparison.thesis_checks = report::thesis_checks(&comparison);
    comparison.wall_time_s = started.elapsed().as_secs_f64();
    report::write(&comparison, &opts.out_dir)?;
    Ok(comparison)
}

fn relative(path: &Path, base: &Path) -> String {
    path.strip_prefix(base)
        .unwrap_or(path)
        .display()
        .to_string()
}

fn analyse(s: &Scenario, job: &Job, outcome: &Outcome, label: &str, out: &Path) -> Row {
    let mut row = Row {
        label: label.to_string(),
        status: Status::Failed,
        message: None,
        run_dir: Some(relative(&job.dir, out)),
        wall_s: None,
        tracking: None,
        frequency: None,
    };
    let data = match outcome {
        Outcome::Failed(m) => {
            row.message = Some(m.clone());
            return row;
        }
        Outcome::Done(d) => d,
    };
    row.wall_s = Some(data.wall_s);
    (row.status, row.message) = match &data.fault {
        None => (Status::Ok, None),
        Some(f) => (Status::Fault, Some(f.clone())),
    };
    match &s.measure {
        Measure::Tracking {
            settle_from,
            settle_band,
        } => {
            row.tracking = Some(metrics::tracking(&data.series, *settle_from, *settle_band));
        }
        Measure::FrequencyResponse => {
            // The time-domain figures too (max |u|, saturation say whether the sweep stayed linear).
            row.tracking = Some(metrics::tracking(&data.series, None, 0.0));
            match segments(&job.config) {
                Ok(segs) => {
                    row.frequency = Some(frequency_result(freq::response(&data.series, &segs)));
                }
                Err(e) => {
                    row.status = Status::Failed;
                    row.message = Some(e);
                }
            }
        }
    }
    row
}

/// A run to draw, with its controller's colour (its index in the controller list).
struct Drawn<'a> {
    label: &'a str,
    colour: usize,
    data: &'a runner::RunData,
}

/// Draws a scenario's figure; Ok(None) when no run produced data.
fn draw(
    s: &Scenario,
    result: &ScenarioResult,
    data: &[Drawn<'_>],
    out: &Path,
) -> Result<Option<String>, String> {
    let Some(first) = data.first() else {
        return Ok(None);
    };
    let name = format!("{}.svg", s.id);
    let path = out.join(&name);
    match s.measure {
        Measure::Tracking { .. } => {
            let ser = &first.data.series;
            let reference = Line::new(
                "reference",
                0,
                ser.t.iter().copied().zip(ser.r.iter().copied()),
            );
            let col = |f: &dyn Fn(&runner::RunData) -> &[f64]| -> Vec<Line> {
                data.iter()
                    .map(|d| {
                        let t = d.data.series.t.iter().copied();
                        Line::new(d.label, d.colour, t.zip(f(d.data).iter().copied()))
                    })
                    .collect()
            };
            plot::tracking_figure(
                &path,
                &s.title,
                &reference,
                &col(&|d| &d.series.x_true),
                &col(&|d| &d.series.e),
                &col(&|d| &d.series.u),
            )?;
        }
        Measure::FrequencyResponse => {
            // Row i is controller i: its colour.
            let rows: Vec<(usize, &Row)> = result
                .rows
                .iter()
                .enumerate()
                .filter(|(_, r)| r.frequency.is_some())
                .collect();
            let line = |f: &dyn Fn(&FreqPoint) -> f64| -> Vec<Line> {
                rows.iter()
                    .map(|(i, r)| {
                        let pts = &r.frequency.as_ref().expect("filtered").points;
                        Line::new(&r.label, *i, pts.iter().map(|p| (p.omega, f(p))))
                    })
                    .collect()
            };
            plot::bode_figure(
                &path,
                &format!("Closed loop x_true / r, {}", s.title),
                &line(&|p| p.ratio_db),
                &line(&|p| p.phase_deg),
            )?;
        }
    }
    Ok(Some(name))
}
