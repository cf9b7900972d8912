//! The thesis-style figure of a run (as Fig. 4.2): reference and position, tracking error,
//! and control volts, stacked over a shared time axis. SVG, so no fonts are needed.

use std::path::Path;

use plotters::prelude::*;

use crate::telemetry::TickRecord;

#[derive(Debug, thiserror::Error)]
#[error("cannot draw the plot {path}: {message}")]
pub struct PlotError {
    pub path: String,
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
