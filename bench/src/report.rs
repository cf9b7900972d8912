//! The comparison's report: DIR/report.md (tables per scenario, the bandwidth table, the
//! thesis's figures next to ours) and DIR/summary.json (every number).

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::compare::{Comparison, Row, ScenarioResult, Status};
use crate::freq::Crossing;

/// A figure of the thesis and what this comparison measured for it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ThesisCheck {
    /// The scenario id the figure belongs to.
    pub scenario: String,
    /// Where the thesis says it and what.
    pub claim: String,
    /// The thesis's figure, as text.
    pub thesis: String,
    /// Ours, as text.
    pub ours: String,
    /// Whether our figure agrees; None when a run needed for it produced no data.
    pub agrees: Option<bool>,
}

fn mm(v: f64) -> String {
    format!("{:.4}", v * 1e3)
}

/// Data rows of a scenario with a tracking figure.
fn measured(s: &ScenarioResult) -> impl Iterator<Item = (&Row, &crate::metrics::Tracking)> {
    s.rows
        .iter()
        .filter_map(|r| r.tracking.as_ref().map(|t| (r, t)))
}

fn axis_check(s: &ScenarioResult, limit: f64, figs: &str) -> ThesisCheck {
    let rows: Vec<_> = measured(s).collect();
    let ours = rows
        .iter()
        .map(|(r, t)| format!("{} {} mm", r.label, mm(t.max_abs_e)))
        .collect::<Vec<_>>()
        .join(", ");
    let rsmc = rows.iter().find(|(r, _)| r.label == "rsmc");
    ThesisCheck {
        scenario: s.id.clone(),
        claim: format!("{figs}: error axes +/-{:.0e} m (RSMC inside)", limit),
        thesis: format!("|e| < {} mm", limit * 1e3),
        ours: format!("max |e|: {ours}"),
        agrees: rsmc.map(|(_, t)| t.max_abs_e <= limit),
    }
}

fn best_check(s: &ScenarioResult, claim: &str) -> ThesisCheck {
    let mut rows: Vec<_> = measured(s).collect();
    rows.sort_by(|a, b| a.1.rms.total_cmp(&b.1.rms));
    let ours = rows
        .iter()
        .map(|(r, t)| format!("{} {}", r.label, mm(t.rms)))
        .collect::<Vec<_>>()
        .join(" < ");
    let has_rsmc = rows.iter().any(|(r, _)| r.label == "rsmc");
    ThesisCheck {
        scenario: s.id.clone(),
        claim: claim.to_string(),
        thesis: "RSMC lowest error".into(),
        ours: format!("RMS [mm]: {ours}"),
        agrees: has_rsmc.then(|| rows.first().is_some_and(|(r, _)| r.label == "rsmc")),
    }
}

fn d4_checks(s: &ScenarioResult, out: &mut Vec<ThesisCheck>) {
    let rms = |label: &str| s.rows.iter().find(|r| r.label == label).and_then(Row::rms);
    let (rsmc, wang) = (rms("rsmc"), rms("wang_smc"));
    let show = |v: Option<f64>| v.map_or("no data".to_string(), |v| format!("{v:.5} m"));
    out.push(ThesisCheck {
        scenario: s.id.clone(),
        claim: "D.5 (experiment): RSMC \"2-norm\" (an RMS)".into(),
        thesis: "0.0012 m".into(),
        ours: format!("RSMC RMS {}", show(rsmc)),
        agrees: rsmc.map(|v| v <= 1.2e-3),
    });
    out.push(ThesisCheck {
        scenario: s.id.clone(),
        claim: "D.5: Wang 2008 \"2-norm\"".into(),
        thesis: "0.0014 m".into(),
        ours: format!("Wang RMS {}", show(wang)),
        agrees: None,
    });
    let gain = rsmc.zip(wang).map(|(r, w)| 100.0 * (w - r) / w);
    out.push(ThesisCheck {
        scenario: s.id.clone(),
        claim: "D.5: RSMC improves on Wang 2008".into(),
        thesis: "14.3 % lower".into(),
        ours: gain.map_or("no data".into(), |g| format!("{g:.1} % lower")),
        agrees: gain.map(|g| g > 0.0),
    });
}

fn c4_check(s: &ScenarioResult) -> Option<ThesisCheck> {
    let (_, t) = measured(s).find(|(r, _)| r.label == "hinf_pi_ff")?;
    Some(ThesisCheck {
        scenario: s.id.clone(),
        claim: "C.4 / Ch. 3: H-inf PI+FF error under 3.6 % of the displacement (the thesis's \
                trajectory, Fig. C.5, is slower: 0.06 m in 6 s)"
            .into(),
        thesis: "< 3.6 %".into(),
        ours: format!(
            "hinf_pi_ff max |e| = {:.2} % of the travel",
            t.max_e_percent_of_travel
        ),
        agrees: Some(t.max_e_percent_of_travel < 3.6),
    })
}

fn freq_checks(s: &ScenarioResult, out: &mut Vec<ThesisCheck>) {
    let rsmc = s
        .rows
        .iter()
        .find(|r| r.label == "rsmc")
        .and_then(|r| r.frequency.as_ref());
    out.push(ThesisCheck {
        scenario: s.id.clone(),
        claim: "Fig. 4.7: RSMC flat up to 220 rad/s".into(),
        thesis: "-3 dB bandwidth >= 220 rad/s".into(),
        ours: rsmc.map_or("no data".into(), |f| {
            format!("RSMC -3 dB bandwidth {}", f.bandwidth)
        }),
        agrees: rsmc.map(|f| f.bandwidth.at_least().is_some_and(|w| w >= 220.0)),
    });
    let bands: Vec<(&str, Crossing)> = s
        .rows
        .iter()
        .filter_map(|r| r.frequency.as_ref().map(|f| (r.label.as_str(), f.band_3db)))
        .collect();
    let key = |c: Crossing| c.at_least().unwrap_or(0.0);
    let widest = bands
        .iter()
        .max_by(|a, b| key(a.1).total_cmp(&key(b.1)))
        .map(|b| b.0);
    out.push(ThesisCheck {
        scenario: s.id.clone(),
        claim: "Fig. 4.7: H-inf PI+FF has the widest +/-3 dB band".into(),
        thesis: "hinf_pi_ff widest".into(),
        ours: bands
            .iter()
            .map(|(l, c)| format!("{l} {c}"))
            .collect::<Vec<_>>()
            .join(", "),
        agrees: bands
            .iter()
            .any(|b| b.0 == "hinf_pi_ff")
            .then(|| widest == Some("hinf_pi_ff")),
    });
}

/// The thesis plots its control signals (Figs 4.1-4.6 (c)) on +/-10 V axes, the DAC's range:
/// what reaches the pump is saturated there. Ours: the applied maximum (at most the limit) and,
/// next to it, what each controller commanded before the saturation (docs/plant.md §7).
fn command_check(s: &ScenarioResult, max_volts: f64, figs: &str) -> Option<ThesisCheck> {
    let rows: Vec<_> = measured(s).collect();
    if rows.is_empty() {
        return None;
    }
    let ours = rows
        .iter()
        .map(|(r, t)| {
            format!(
                "{} {:.1} / {:.1} V",
                r.label, t.max_abs_u_commanded, t.max_abs_u_applied
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    // The supervisor clamps to the limit exactly; a hair of rounding is not a violation.
    let within = rows
        .iter()
        .all(|(_, t)| t.max_abs_u_applied <= max_volts * (1.0 + 1e-12));
    Some(ThesisCheck {
        scenario: s.id.clone(),
        claim: format!("{figs} (c): control signal within the DAC's +/-{max_volts} V"),
        thesis: format!("applied |u| <= {max_volts} V (plot axes)"),
        ours: format!("max |u| commanded / applied: {ours}"),
        agrees: Some(within),
    })
}

/// The thesis's figures next to ours, for the scenarios that were run.
pub fn thesis_checks(c: &Comparison) -> Vec<ThesisCheck> {
    let mut out = Vec::new();
    for s in &c.scenarios {
        match s.id.as_str() {
            "quasi_step" => out.extend(command_check(s, c.max_volts, "Figs 4.1-4.3")),
            "sine" => out.extend(command_check(s, c.max_volts, "Figs 4.4-4.6")),
            "d4" => out.extend(command_check(s, c.max_volts, "D.4 (Figs D.4-D.6)")),
            _ => {}
        }
        match s.id.as_str() {
            "quasi_step" => {
                out.push(axis_check(s, 4e-3, "Figs 4.1-4.3"));
                out.push(best_check(s, "Ch. 4.1: RSMC tracks the quasi-steps best"));
            }
            "sine" => {
                out.push(axis_check(s, 3e-3, "Figs 4.4-4.6"));
                out.push(best_check(s, "Ch. 4.2: RSMC tracks the sine best"));
                out.extend(c4_check(s));
            }
            // C.4 is checked on the sine only: D.4 and the quasi-steps ask more speed than
            // the pump has, so every controller's error there is set by saturation.
            "d4" | "d4_drift" | "d4_noise" => d4_checks(s, &mut out),
            "freq" => freq_checks(s, &mut out),
            _ => {}
        }
    }
    out
}

/// `|` would end a table cell.
fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

fn status_cell(r: &Row) -> String {
    match (&r.status, &r.message) {
        (Status::Ok, _) => "ok".into(),
        (Status::Fault, Some(m)) => format!("fault: {}", cell(m)),
        (Status::Failed, Some(m)) => format!("**failed**: {}", cell(m)),
        (Status::Skipped, Some(m)) => format!("skipped: {}", cell(m)),
        (s, None) => format!("{s:?}").to_lowercase(),
    }
}

fn tracking_table(md: &mut String, s: &ScenarioResult) {
    let settles = s
        .rows
        .iter()
        .filter_map(|r| r.tracking.as_ref())
        .find_map(|t| t.settle_from.map(|f| (f, t.settle_band)));
    let settle_head = match settles {
        Some((from, band)) => format!("settling from {from} s, +/-{} mm [s]", mm(band)),
        None => "settling".into(),
    };
    let _ = writeln!(
        md,
        "| controller | sqrt(sum e^2) [mm] | RMS [mm] | max \\|e\\| [mm] | max \\|e\\| / travel [%] | {settle_head} | max \\|u\\| commanded [V] | max \\|u\\| applied [V] | saturated [%] | status |"
    );
    let _ = writeln!(md, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|");
    for r in &s.rows {
        match &r.tracking {
            Some(t) => {
                let settle = match (t.settle_from, t.settling_time) {
                    (None, _) => "n/a".into(),
                    (Some(_), Some(v)) => format!("{v:.3}"),
                    (Some(_), None) => "not settled".into(),
                };
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {:.2} | {settle} | {:.2} | {:.2} | {:.1} | {} |",
                    r.label,
                    mm(t.sqrt_sum_e2),
                    mm(t.rms),
                    mm(t.max_abs_e),
                    t.max_e_percent_of_travel,
                    t.max_abs_u_commanded,
                    t.max_abs_u_applied,
                    100.0 * t.saturated_fraction,
                    status_cell(r)
                );
            }
            None => {
                let _ = writeln!(
                    md,
                    "| {} | – | – | – | – | – | – | – | – | {} |",
                    r.label,
                    status_cell(r)
                );
            }
        }
    }
}

/// Fit residual (relative to the amplitude) above which a response point is flagged.
const DISTORTED: f64 = 0.3;

fn freq_tables(md: &mut String, s: &ScenarioResult, c: &Comparison) {
    let _ = writeln!(
        md,
        "| controller | -3 dB bandwidth | +/-3 dB band | peak [dB] at [rad/s] | max \\|u\\| commanded [V] | max \\|u\\| applied [V] | saturated [%] | status |"
    );
    let _ = writeln!(md, "|---|---:|---:|---:|---:|---:|---:|---|");
    for r in &s.rows {
        match (&r.frequency, &r.tracking) {
            (Some(f), Some(t)) => {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {:+.2} at {:.0} | {:.2} | {:.2} | {:.1} | {} |",
                    r.label,
                    f.bandwidth,
                    f.band_3db,
                    f.peak_db,
                    f.peak_rad_s,
                    t.max_abs_u_commanded,
                    t.max_abs_u_applied,
                    100.0 * t.saturated_fraction,
                    status_cell(r)
                );
            }
            _ => {
                let _ = writeln!(
                    md,
                    "| {} | – | – | – | – | – | – | {} |",
                    r.label,
                    status_cell(r)
                );
            }
        }
    }
    let with: Vec<&Row> = s.rows.iter().filter(|r| r.frequency.is_some()).collect();
    let Some(first) = with.first().and_then(|r| r.frequency.as_ref()) else {
        return;
    };
    let limit = c.max_speed_m_s / c.freq_amplitude_m;
    let _ = writeln!(
        md,
        "\nAmplitude ratio [dB] / phase [deg] of x_true against r at each frequency. \
         `*`: above v_max / A = {limit:.0} rad/s the reference asks more speed than the pump's \
         {:.3} m/s, so the figure there is a large-signal one, not a linear one. `~`: x_true \
         was far from a sine (fit residual above {:.0} % of the fitted amplitude: stick-slip, \
         saturation), so treat the phase there with care.\n",
        c.max_speed_m_s,
        100.0 * DISTORTED
    );
    let mut head = "| w [rad/s] |".to_string();
    let mut rule = "|---:|".to_string();
    for r in &with {
        let _ = write!(head, " {} |", r.label);
        rule.push_str("---:|");
    }
    let _ = writeln!(md, "{head}\n{rule}");
    for (i, p) in first.points.iter().enumerate() {
        let mark = if p.omega > limit { "*" } else { "" };
        let mut line = format!("| {:.1}{mark} |", p.omega);
        for r in &with {
            let pts = &r.frequency.as_ref().expect("filtered").points;
            match pts.get(i).filter(|q| (q.omega - p.omega).abs() < 1e-9) {
                Some(q) => {
                    let mark = if q.distortion > DISTORTED { "~" } else { "" };
                    let _ = write!(line, " {mark}{:+.2} / {:.0} |", q.ratio_db, q.phase_deg);
                }
                None => line.push_str(" – |"),
            }
        }
        let _ = writeln!(md, "{line}");
    }
}

/// The report as Markdown.
pub fn markdown(c: &Comparison) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# eha-bench compare: the thesis's Chapter 4 comparison\n"
    );
    let _ = writeln!(
        md,
        "{} runs of `ehad` in lockstep against `eha-sim` ({} at a time{}): {:.1} simulated \
         seconds in {:.1} s wall time.\n",
        c.runs,
        c.parallel,
        if c.quick { ", --quick set" } else { "" },
        c.simulated_s,
        c.wall_time_s
    );
    let _ = writeln!(
        md,
        "Errors are e = r - x_true at every 1 ms sample (the simulator's true position). The \
         thesis's \"2-norm\" behaves like the RMS column (docs/plant.md §7). Sensor noise of the \
         `d4_noise` scenario: uniform +/-{:.1} um. The thesis's \"+/-0.004\" (D.7) has no unit and \
         cannot be metres (4 mm on a 20 mm move); +/-10 um is the noise floor of a good analogue \
         transducer on the 0.12 m stroke (about 0.01 % of full scale), 100 counts of the 0.1 um \
         encoder.\n",
        c.noise_m * 1e6
    );
    let _ = writeln!(md, "## Controllers\n");
    for ctl in &c.controllers {
        match &ctl.skipped {
            Some(why) => {
                let _ = writeln!(md, "- `{}`: skipped: {why}", ctl.label);
            }
            None => {
                let _ = writeln!(md, "- `{}`: {}", ctl.label, ctl.description);
            }
        }
    }
    let _ = writeln!(md, "\n## The thesis's figures next to ours\n");
    let _ = writeln!(md, "| scenario | claim | thesis | ours | agrees |");
    let _ = writeln!(md, "|---|---|---|---|---|");
    for t in &c.thesis_checks {
        let agrees = match t.agrees {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "–",
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {agrees} |",
            t.scenario,
            cell(&t.claim),
            cell(&t.thesis),
            cell(&t.ours)
        );
    }
    for s in &c.scenarios {
        let _ = writeln!(md, "\n## {}\n", s.title);
        let _ = writeln!(md, "Thesis: {}\n", s.thesis);
        if s.rows.iter().any(|r| r.frequency.is_some()) || s.id == "freq" {
            freq_tables(&mut md, s, c);
        } else {
            tracking_table(&mut md, s);
        }
        match (&s.plot, &s.plot_error) {
            (Some(p), _) => {
                let _ = writeln!(md, "\n![{}]({p})", s.id);
            }
            (None, Some(e)) => {
                let _ = writeln!(md, "\n(figure not drawn: {})", cell(e));
            }
            (None, None) => {
                let _ = writeln!(md, "\n(no run produced data to draw)");
            }
        }
    }
    md
}

/// Writes report.md and summary.json into `dir`.
pub fn write(c: &Comparison, dir: &Path) -> Result<(), String> {
    let put = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("cannot write {}: {e}", p.display()))
    };
    put("report.md", &markdown(c))?;
    let json = serde_json::to_string_pretty(c).map_err(|e| format!("summary.json: {e}"))?;
    put("summary.json", &json)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compare::FreqResult;
    use crate::freq::FreqPoint;
    use crate::metrics::Tracking;

    fn tracking(rms: f64) -> Tracking {
        // The commanded maximum grows with the error here so that rows differ.
        Tracking {
            sqrt_sum_e2: rms * 10.0,
            rms,
            max_abs_e: 3.0 * rms,
            max_e_percent_of_travel: 1.0,
            settling_time: Some(0.3),
            settle_from: Some(0.0),
            settle_band: 4e-4,
            max_abs_u_commanded: 10.0 + rms * 1e4,
            max_abs_u_applied: 10.0,
            saturated_fraction: 0.05,
            samples: 1000,
        }
    }

    fn row(label: &str, status: Status, rms: Option<f64>, message: Option<&str>) -> Row {
        Row {
            label: label.into(),
            status,
            message: message.map(str::to_string),
            run_dir: None,
            wall_s: None,
            tracking: rms.map(tracking),
            frequency: None,
        }
    }

    fn comparison() -> Comparison {
        let d4 = ScenarioResult {
            id: "d4".into(),
            title: "D.4".into(),
            thesis: "D.5".into(),
            duration_s: 1.0,
            rows: vec![
                row("rsmc", Status::Ok, Some(1.0e-3), None),
                row("wang_smc", Status::Ok, Some(1.25e-3), None),
                row("h2", Status::Failed, None, Some("controller `h2`: a | b")),
            ],
            plot: Some("d4.svg".into()),
            plot_error: None,
        };
        let point = |omega: f64, ratio_db: f64, distortion: f64| FreqPoint {
            omega,
            ratio: 10f64.powf(ratio_db / 20.0),
            ratio_db,
            phase_deg: -10.0,
            distortion,
        };
        let mut f = row("rsmc", Status::Ok, Some(1e-4), None);
        let points = vec![point(100.0, -0.5, 0.01), point(300.0, -1.0, 0.5)];
        f.frequency = Some(FreqResult {
            bandwidth: Crossing::Above(300.0),
            band_3db: Crossing::Above(300.0),
            peak_db: -0.5,
            peak_rad_s: 100.0,
            points,
        });
        let freq = ScenarioResult {
            id: "freq".into(),
            title: "Frequency response".into(),
            thesis: "Fig. 4.7".into(),
            duration_s: 2.0,
            rows: vec![f],
            plot: None,
            plot_error: Some("cannot draw".into()),
        };
        Comparison {
            quick: true,
            parallel: 2,
            runs: 4,
            wall_time_s: 1.5,
            simulated_s: 5.0,
            noise_m: 1e-5,
            max_speed_m_s: 0.137,
            max_volts: 10.0,
            freq_amplitude_m: 5e-4,
            controllers: Vec::new(),
            scenarios: vec![d4, freq],
            thesis_checks: Vec::new(),
        }
    }

    #[test]
    fn thesis_checks_compare_rsmc_with_wang_and_220_rad_s() {
        let checks = thesis_checks(&comparison());
        let find = |claim: &str| {
            checks
                .iter()
                .find(|c| c.claim.contains(claim))
                .unwrap_or_else(|| panic!("no check {claim}: {checks:?}"))
        };
        let two_norm = find("RSMC \"2-norm\"");
        assert_eq!(two_norm.agrees, Some(true), "{two_norm:?}");
        // (1.25 - 1.0) / 1.25 = 20 % lower.
        let gain = find("improves on Wang");
        assert_eq!(gain.ours, "20.0 % lower");
        assert_eq!(gain.agrees, Some(true));
        let flat = find("flat up to 220");
        assert_eq!(flat.agrees, Some(true), "{flat:?}");
        assert!(flat.ours.contains("> 300 rad/s"), "{flat:?}");
        // Commanded next to applied: rsmc 10 + 1e-3 * 1e4 = 20 V commanded, 10 V applied.
        let volts = find("control signal within");
        assert!(volts.ours.contains("rsmc 20.0 / 10.0 V"), "{volts:?}");
        assert_eq!(volts.agrees, Some(true), "{volts:?}");
        let mut over = comparison();
        over.scenarios[0].rows[0]
            .tracking
            .as_mut()
            .unwrap()
            .max_abs_u_applied = 10.5;
        let volts = thesis_checks(&over)
            .into_iter()
            .find(|c| c.claim.contains("control signal within"))
            .unwrap();
        assert_eq!(volts.agrees, Some(false), "{volts:?}");
    }

    #[test]
    fn markdown_has_every_row_escapes_cells_and_flags_points() {
        let mut c = comparison();
        c.thesis_checks = thesis_checks(&c);
        let md = markdown(&c);
        assert!(md.contains("4 runs of `ehad`"), "{md}");
        assert!(md.contains("| rsmc | 10.0000 | 1.0000 | 3.0000 |"), "{md}");
        // Commanded (20 V) next to applied (10 V).
        assert!(md.contains("| 0.300 | 20.00 | 10.00 | 5.0 | ok |"), "{md}");
        assert!(md.contains("max \\|u\\| commanded [V] | max \\|u\\| applied [V]"));
        assert!(
            md.contains("**failed**: controller `h2`: a \\| b"),
            "a pipe in a message must not split the cell:\n{md}"
        );
        assert!(md.contains("![d4](d4.svg)"));
        assert!(md.contains("(figure not drawn: cannot draw)"));
        // 300 rad/s is above v_max / A = 274 rad/s, and its fit is distorted.
        assert!(md.contains("| 300.0* | ~-1.00 / -10 |"), "{md}");
        assert!(md.contains("| 100.0 | -0.50 / -10 |"), "{md}");
    }
}
