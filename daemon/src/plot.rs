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

/// Draws the figure; `title` heads it.
pub fn draw(path: &Path, records: &[TickRecord], title: &str) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let root = SVGBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| err(&e))?;
    let panels = root.split_evenly((3, 1));
    let t_end = records.last().map_or(1.0, |r| r.t.max(1e-3));

    // Position panel [mm].
    let (lo, hi) = range(
        records
            .iter()
            .flat_map(|r| [r.r * 1e3, r.x_true * 1e3, r.y * 1e3]),
    );
    let mut chart = ChartBuilder::on(&panels[0])
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .y_desc("position [mm]")
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            records.iter().map(|r| (r.t, r.r * 1e3)),
            &BLUE,
        ))
        .map_err(|e| err(&e))?
        .label("reference")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    let has_truth = records.iter().any(|r| r.x_true.is_finite());
    let position: Vec<(f64, f64)> = records
        .iter()
        .map(|r| (r.t, if has_truth { r.x_true } else { r.y } * 1e3))
        .filter(|(_, x)| x.is_finite())
        .collect();
    chart
        .draw_series(LineSeries::new(position, &RED))
        .map_err(|e| err(&e))?
        .label(if has_truth {
            "position (true)"
        } else {
            "position (measured)"
        })
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(|e| err(&e))?;

    // Error panel [mm].
    let (lo, hi) = range(records.iter().map(|r| r.e * 1e3));
    let mut chart = ChartBuilder::on(&panels[1])
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .y_desc("tracking error [mm]")
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            records
                .iter()
                .filter(|r| r.e.is_finite())
                .map(|r| (r.t, r.e * 1e3)),
            &BLACK,
        ))
        .map_err(|e| err(&e))?;

    // Control panel [V].
    let (lo, hi) = range(records.iter().map(|r| r.u));
    let mut chart = ChartBuilder::on(&panels[2])
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("time [s]")
        .y_desc("control [V]")
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            records.iter().map(|r| (r.t, r.u)),
            &GREEN.mix(0.9),
        ))
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
