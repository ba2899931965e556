//! Pictures as SVG, drawn with the `plotters` crate (its SVG backend only):
//!
//! - [`trace`]: a simulated episode like Figure 4 of the robot-therapist paper:
//!   per decision step the marginal beliefs of chosen state variables as
//!   lines (and their true values, dashed), and the actions, information
//!   actions and observations as labelled marks below (`sperseus plot trace`).
//! - [`convergence`]: `V(b0)` per iteration of a solve, from the report's
//!   `series` (`sperseus plot convergence`).
//!
//! Both return the SVG text; [`write_svg`] stores it atomically.

use std::path::Path;

use plotters::style::RGBColor;

pub mod convergence;
pub mod trace;

/// Errors of a plot.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The input file could not be read or written.
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    /// The input is not what the plot reads.
    #[error("{0}")]
    Input(String),
    /// Drawing failed.
    #[error("drawing: {0}")]
    Draw(String),
}

/// Colours of successive series (colour-blind safe, Okabe and Ito).
pub(crate) const PALETTE: [RGBColor; 7] = [
    RGBColor(213, 94, 0),
    RGBColor(0, 114, 178),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(100, 100, 100),
];

pub(crate) fn draw_err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

/// Writes `svg` to `path` atomically.
pub fn write_svg(path: &Path, svg: &str) -> Result<(), PlotError> {
    crate::policy::write_atomic(path, svg.as_bytes())
        .map_err(|e| PlotError::Input(format!("{}: {e}", path.display())))
}
