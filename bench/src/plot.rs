//! The comparison's figures as SVG: per scenario the tracking response, the error and the
//! control signal of every controller overlaid (the analogues of Figs 4.1-4.6), and a Bode
//! plot of every controller's measured closed loop (Fig. 4.7).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

/// One controller's line; `colour` indexes the palette, so that a controller keeps its colour
/// in every figure even when other runs failed.
#[derive(Debug, Clone)]
pub struct Line {
    /// Legend text.
    pub label: String,
    /// Index into the palette (wraps around).
    pub colour: usize,
    /// (x, y) in the figure's units, in drawing order.
    pub points: Vec<(f64, f64)>,
}

impl Line {
    /// Keeps finite points only (plotters cannot place NaN).
    pub fn new(label: &str, colour: usize, points: impl Iterator<Item = (f64, f64)>) -> Self {
        Line {
            label: label.to_string(),
            colour,
            points: points
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect(),
        }
    }
}

/// Distinct colours for up to eight controllers, then repeated.
const PALETTE: [RGBColor; 12] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0xe3, 0x77, 0xc2),
    RGBColor(0x17, 0xbe, 0xcf),
    RGBColor(0xbc, 0xbd, 0x22),
    RGBColor(0x7f, 0x7f, 0x7f),
    RGBColor(0x00, 0x00, 0x80),
    RGBColor(0x80, 0x00, 0x40),
];

/// The colour of the i-th controller, the same in every figure.
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn range(lines: &[(&Line, RGBColor)]) -> (f64, f64) {
    let (lo, hi) = lines
        .iter()
        .flat_map(|(l, _)| l.points.iter().map(|p| p.1))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-9);
    (lo - pad, hi + pad)
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// One panel over [x0, x1]; `legend` draws the labels.
fn panel(
    area: &Area<'_>,
    x: (f64, f64),
    y_desc: &str,
    x_desc: Option<&str>,
    lines: &[(&Line, RGBColor)],
    legend: bool,
) -> Result<(), String> {
    let (lo, hi) = range(lines);
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(if x_desc.is_some() { 40 } else { 30 })
        .y_label_area_size(64)
        .build_cartesian_2d(x.0..x.1, lo..hi)
        .map_err(|e| e.to_string())?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(y_desc);
    if let Some(d) = x_desc {
        mesh.x_desc(d);
    }
    mesh.draw().map_err(|e| e.to_string())?;
    for (line, colour) in lines {
        let c = *colour;
        let s = chart
            .draw_series(LineSeries::new(line.points.iter().copied(), c))
            .map_err(|e| e.to_string())?;
        if legend {
            s.label(line.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        }
    }
    if legend {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.85))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The three stacked panels of a scenario: position (reference in black), error, control.
/// `reference` in metres, `positions`/`errors` in metres, `controls` in volts; one line per
/// controller, in colour order.
pub fn tracking_figure(
    path: &Path,
    title: &str,
    reference: &Line,
    positions: &[Line],
    errors: &[Line],
    controls: &[Line],
) -> Result<(), String> {
    let err = |e: String| format!("cannot draw {}: {e}", path.display());
    let root = SVGBackend::new(path, (1100, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((3, 1));
    let t_end = reference.points.last().map_or(1.0, |p| p.0.max(1e-3));
    let mm = |l: &Line| Line {
        label: l.label.clone(),
        colour: l.colour,
        points: l.points.iter().map(|&(t, v)| (t, v * 1e3)).collect(),
    };
    let reference_mm = Line {
        label: "reference".into(),
        ..mm(reference)
    };
    let positions: Vec<Line> = positions.iter().map(mm).collect();
    let mut pos: Vec<(&Line, RGBColor)> = vec![(&reference_mm, BLACK)];
    pos.extend(positions.iter().map(|l| (l, colour(l.colour))));
    panel(&panels[0], (0.0, t_end), "position [mm]", None, &pos, true).map_err(err)?;
    let errors: Vec<Line> = errors.iter().map(mm).collect();
    let e: Vec<_> = errors.iter().map(|l| (l, colour(l.colour))).collect();
    panel(
        &panels[1],
        (0.0, t_end),
        "tracking error [mm]",
        None,
        &e,
        false,
    )
    .map_err(err)?;
    let u: Vec<_> = controls.iter().map(|l| (l, colour(l.colour))).collect();
    panel(
        &panels[2],
        (0.0, t_end),
        "control [V]",
        Some("time [s]"),
        &u,
        false,
    )
    .map_err(err)?;
    root.present().map_err(|e| err(e.to_string()))
}

/// Bode plot: magnitude [dB] and phase [deg] against log frequency, markers at the measured
/// frequencies, a -3 dB guide line. `lines` hold (rad/s, dB) and (rad/s, deg).
pub fn bode_figure(
    path: &Path,
    title: &str,
    magnitude: &[Line],
    phase: &[Line],
) -> Result<(), String> {
    let err = |e: String| format!("cannot draw {}: {e}", path.display());
    let root = SVGBackend::new(path, (1100, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| err(e.to_string()))?;
    let (top, bottom) = root.split_vertically(520);
    let all = magnitude.iter().chain(phase).flat_map(|l| l.points.iter());
    let (wlo, whi) = all.fold((f64::INFINITY, 0.0_f64), |(lo, hi), p| {
        (lo.min(p.0), hi.max(p.0))
    });
    let (wlo, whi) = if wlo.is_finite() && whi > wlo {
        (wlo / 1.2, whi * 1.2)
    } else {
        (1.0, 1000.0)
    };
    let draw = |area: &Area<'_>,
                lines: &[Line],
                y_desc: &str,
                x_desc: Option<&str>,
                guide: Option<f64>|
     -> Result<(), String> {
        let coloured: Vec<_> = lines.iter().map(|l| (l, colour(l.colour))).collect();
        let (mut lo, mut hi) = range(&coloured);
        if let Some(g) = guide {
            lo = lo.min(g - 1.0);
            hi = hi.max(g + 1.0);
        }
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(if x_desc.is_some() { 40 } else { 30 })
            .y_label_area_size(64)
            .build_cartesian_2d((wlo..whi).log_scale(), lo..hi)
            .map_err(|e| e.to_string())?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(y_desc)
            .x_labels(12)
            .x_label_formatter(&|w| format!("{w:.0}"))
            .light_line_style(WHITE.mix(0.0));
        if let Some(d) = x_desc {
            mesh.x_desc(d);
        }
        mesh.draw().map_err(|e| e.to_string())?;
        if let Some(g) = guide {
            chart
                .draw_series(LineSeries::new(
                    [(wlo, g), (whi, g)],
                    BLACK.mix(0.4).stroke_width(1),
                ))
                .map_err(|e| e.to_string())?
                .label("-3 dB")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
        }
        for (line, c) in &coloured {
            let c = *c;
            chart
                .draw_series(LineSeries::new(line.points.iter().copied(), c))
                .map_err(|e| e.to_string())?
                .label(line.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
            chart
                .draw_series(line.points.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(|e| e.to_string())?;
        }
        if guide.is_some() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerLeft)
                .border_style(BLACK)
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    };
    draw(
        &top,
        magnitude,
        "|X/R| [dB]",
        None,
        Some(crate::freq::MINUS_3DB),
    )
    .map_err(err)?;
    draw(
        &bottom,
        phase,
        "phase [deg]",
        Some("frequency [rad/s]"),
        None,
    )
    .map_err(err)?;
    root.present().map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_are_written_as_svg() {
        let dir = tempfile::tempdir().unwrap();
        let t = || (0..100).map(|k| k as f64 * 0.01);
        let r = Line::new("r", 0, t().map(|x| (x, 0.01 * x)));
        let p = vec![
            Line::new("a", 0, t().map(|x| (x, 0.009 * x))),
            Line::new("b", 3, t().map(|x| (x, f64::NAN))),
        ];
        let path = dir.path().join("t.svg");
        tracking_figure(&path, "test", &r, &p, &p, &p).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("position [mm]"));
        let m = vec![Line::new(
            "a",
            1,
            [(5.0, 0.0), (100.0, -1.0), (1000.0, -20.0)].into_iter(),
        )];
        let path = dir.path().join("b.svg");
        bode_figure(&path, "bode", &m, &m).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.contains("-3 dB") && svg.contains("frequency [rad/s]"));
    }
}
