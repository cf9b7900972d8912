//! The thesis-style figure of a run (as Fig. 4.2): reference and position, tracking error,
//! and control volts, stacked over a shared time axis. SVG, so no fonts are needed.

use std::path::Path;

use plotters::prelude::*;

use crate::telemetry::TickRecord;

/// The figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw the plot {path}: {message}")]
pub struct PlotError {
    /// The SVG file that was to be written.
    pub path: String,
    /// What the plotting library reported.
    pub message: String,
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-9);
    (lo - pad, hi + pad)
}

/// One line of a panel: finite points only; `label` puts it in the legend.
struct Trace {
    label: Option<&'static str>,
    color: RGBAColor,
    points: Vec<(f64, f64)>,
}

impl Trace {
    fn new(
        label: Option<&'static str>,
        color: RGBColor,
        points: impl Iterator<Item = (f64, f64)>,
    ) -> Self {
        Trace {
            label,
            color: color.to_rgba(),
            points: points.filter(|(_, y)| y.is_finite()).collect(),
        }
    }
}

/// Draws one panel over [0, t_end] with its own y range.
fn panel(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    t_end: f64,
    y_desc: &str,
    x_desc: Option<&str>,
    traces: &[Trace],
) -> Result<(), String> {
    let (lo, hi) = range(traces.iter().flat_map(|t| t.points.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(if x_desc.is_some() { 40 } else { 30 })
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(|e| e.to_string())?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(y_desc);
    if let Some(x) = x_desc {
        mesh.x_desc(x);
    }
    mesh.draw().map_err(|e| e.to_string())?;
    for trace in traces {
        let color = trace.color;
        let series = chart
            .draw_series(LineSeries::new(trace.points.iter().copied(), color))
            .map_err(|e| e.to_string())?;
        if let Some(label) = trace.label {
            series
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
    }
    if traces.iter().any(|t| t.label.is_some()) {
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Draws the figure; `title` heads it.
pub fn draw(path: &Path, records: &[TickRecord], title: &str) -> Result<(), PlotError> {
    let err = |message: String| PlotError {
        path: path.display().to_string(),
        message,
    };
    let root = SVGBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((3, 1));
    let t_end = records.last().map_or(1.0, |r| r.t.max(1e-3));

    let has_truth = records.iter().any(|r| r.x_true.is_finite());
    let position = Trace::new(
        Some(if has_truth {
            "position (true)"
        } else {
            "position (measured)"
        }),
        RED,
        records
            .iter()
            .map(|r| (r.t, if has_truth { r.x_true } else { r.y } * 1e3)),
    );
    let reference = Trace::new(
        Some("reference"),
        BLUE,
        records.iter().map(|r| (r.t, r.r * 1e3)),
    );
    panel(
        &panels[0],
        t_end,
        "position [mm]",
        None,
        &[reference, position],
    )
    .map_err(err)?;
    let error = Trace::new(None, BLACK, records.iter().map(|r| (r.t, r.e * 1e3)));
    panel(&panels[1], t_end, "tracking error [mm]", None, &[error]).map_err(err)?;
    let volts = Trace::new(None, GREEN, records.iter().map(|r| (r.t, r.u)));
    panel(&panels[2], t_end, "control [V]", Some("time [s]"), &[volts]).map_err(err)?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Draws the figure of a recording's (or a run's) CSV file into `out_svg`.
pub fn draw_recording(csv: &Path, out_svg: &Path, title: &str) -> Result<(), PlotError> {
    let got = crate::recording::read_csv_tolerant(csv).map_err(|e| PlotError {
        path: out_svg.display().to_string(),
        message: e.to_string(),
    })?;
    if let Some(why) = &got.truncated {
        tracing::warn!("{why}");
    }
    let records = got.records;
    // Time from the first record: a recording starts anywhere in the run.
    let t0 = records.first().map_or(0.0, |r| r.t);
    let shifted: Vec<TickRecord> = records
        .into_iter()
        .map(|r| TickRecord { t: r.t - t0, ..r })
        .collect();
    draw(out_svg, &shifted, title)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_plots_three_panels_with_its_traces() {
        let dir = std::env::temp_dir().join(format!("eha-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("rec.csv");
        let svg = dir.join("rec.svg");
        let _ = std::fs::remove_file(&csv);
        let meta = crate::recording::RecordingMeta::new(vec!["pid".into()], 0.001, String::new());
        let mut w = crate::recording::RecordingWriter::create(&csv, false, &meta).unwrap();
        for k in 5000..6000u64 {
            let t = k as f64 * 1e-3;
            w.write(&TickRecord {
                k,
                t,
                r: 0.01 * t.sin(),
                x_true: 0.0099 * t.sin(),
                e: 1e-4 * t.sin(),
                u: 2.0 * t.cos(),
                ..Default::default()
            })
            .unwrap();
        }
        let _ = w.finish().unwrap();
        draw_recording(&csv, &svg, "recording test").unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        // plotters writes each text node's content on the line after its <text> tag.
        let lines: Vec<&str> = text.lines().collect();
        let labels: Vec<&str> = (1..lines.len())
            .filter(|&i| lines[i - 1].starts_with("<text"))
            .map(|i| lines[i].trim())
            .collect();
        for label in [
            "recording test",
            "position [mm]",
            "tracking error [mm]",
            "control [V]",
            "reference",
            "position (true)",
        ] {
            assert!(labels.contains(&label), "{label} missing from {labels:?}");
        }
        // The time axis starts at the first record (t = 5 s in the run): 0 to 1 s, not 5 to 6.
        assert!(labels.contains(&"0.9"), "{labels:?}");
        assert!(!labels.contains(&"5.5"), "{labels:?}");
        let bad = draw_recording(&dir.join("missing.csv"), &svg, "x").unwrap_err();
        assert!(bad.to_string().contains("missing.csv"), "{bad}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
