//! How a solve went: `V(b0)` per iteration (or per step to go, for a finite
//! horizon), read from the `series` of a `sperseus solve --report` file.

use plotters::prelude::*;
use serde_json::Value;

use super::{draw_err, PlotError, PALETTE};

/// `(iteration, V(b0))` of a report's series (points without a value are left out).
pub fn read_series(file: &str, text: &str) -> Result<Vec<(f64, f64)>, PlotError> {
    let j: Value = serde_json::from_str(text).map_err(|e| {
        PlotError::Input(format!(
            "{file}:{}:{}: not a solve report ({e})",
            e.line(),
            e.column()
        ))
    })?;
    let series = j["series"].as_array().ok_or_else(|| {
        PlotError::Input(format!(
            "{file}: no `series` in the report (written by `sperseus solve --report`)"
        ))
    })?;
    let pts: Vec<(f64, f64)> = series
        .iter()
        .filter_map(|p| Some((p["iteration"].as_f64()?, p["initial_value"].as_f64()?)))
        .collect();
    if pts.is_empty() {
        return Err(PlotError::Input(format!(
            "{file}: the report's series has no value at the initial belief"
        )));
    }
    Ok(pts)
}

/// Draws `V(b0)` against the iteration as SVG text.
pub fn render(points: &[(f64, f64)], title: &str) -> Result<String, PlotError> {
    let (x0, x1) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
    let (y0, y1) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.1), b.max(p.1))
        });
    let pad = ((y1 - y0) * 0.08).max(1e-6 * y1.abs().max(1.0));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(14)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(x0.min(x1 - 1.0)..x1.max(x0 + 1.0), (y0 - pad)..(y1 + pad))
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_label_formatter(&|x| format!("{x:.0}"))
            .x_desc("iteration")
            .y_desc("V(b0)")
            .draw()
            .map_err(draw_err)?;
        let colour = PALETTE[1];
        chart
            .draw_series(LineSeries::new(points.to_vec(), colour.stroke_width(2)))
            .map_err(draw_err)?
            .label("V(b0)")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 2, colour.filled())))
            .map_err(draw_err)?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()
            .map_err(draw_err)?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}
