//! A simulated episode as a picture (Figure 4 of the robot-therapist paper):
//! the belief panel has one line per chosen `var=value` with its marginal
//! belief at each decision step (and, dashed, 1 where the true state has that
//! value); the event panel below has one row for the actions, one per
//! information-action factor (commits in colour, the null value in grey) and
//! one per observation variable (the observation received after the step's
//! action), each a labelled mark per step.
//!
//! Input: the JSON lines of `sperseus simulate --trace FILE` (one object per
//! step with `episode`, `step`, `state`, `action`, `ir`, `observation` and
//! `belief`).

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde_json::Value;

use super::{draw_err, PlotError, PALETTE};

/// One step of a trace, as read back from its JSON line.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Step index.
    pub step: u64,
    /// True state: (variable, value).
    pub state: Vec<(String, String)>,
    /// The action.
    pub action: String,
    /// IR choices: (factor, value).
    pub ir: Vec<(String, String)>,
    /// Observations received after the action: (variable, value).
    pub observation: Vec<(String, String)>,
    /// Marginal beliefs: (variable, [(value, probability)]).
    pub belief: Vec<(String, Vec<(String, f64)>)>,
}

impl Step {
    /// The belief on `var = value` (NaN when the trace has none).
    pub fn belief_of(&self, var: &str, value: &str) -> f64 {
        self.belief
            .iter()
            .find(|(v, _)| v == var)
            .and_then(|(_, d)| d.iter().find(|(x, _)| x == value))
            .map_or(f64::NAN, |x| x.1)
    }
}

fn pairs(v: &Value) -> Vec<(String, String)> {
    v.as_object()
        .map(|m| {
            m.iter()
                .map(|(k, x)| (k.clone(), x.as_str().unwrap_or_default().to_string()))
                .collect()
        })
        .unwrap_or_default()
}

/// Reads episode `episode` of a JSON-lines trace (`file` names it in errors).
pub fn read_episode(file: &str, text: &str, episode: u64) -> Result<Vec<Step>, PlotError> {
    let mut out = Vec::new();
    let mut episodes = std::collections::BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let j: Value = serde_json::from_str(line).map_err(|e| {
            PlotError::Input(format!(
                "{file}:{}:{}: not a trace line ({e}); expected the JSON lines of `simulate --trace`",
                i + 1,
                e.column()
            ))
        })?;
        let ep = j["episode"].as_u64().ok_or_else(|| {
            PlotError::Input(format!("{file}:{}: a trace line without `episode`", i + 1))
        })?;
        episodes.insert(ep);
        if ep != episode {
            continue;
        }
        let belief = j["belief"]
            .as_object()
            .map(|m| {
                m.iter()
                    .map(|(k, d)| {
                        let vals = d
                            .as_object()
                            .map(|dm| {
                                dm.iter()
                                    .map(|(x, p)| (x.clone(), p.as_f64().unwrap_or(f64::NAN)))
                                    .collect()
                            })
                            .unwrap_or_default();
                        (k.clone(), vals)
                    })
                    .collect()
            })
            .unwrap_or_default();
        out.push(Step {
            step: j["step"].as_u64().unwrap_or(out.len() as u64),
            state: pairs(&j["state"]),
            action: j["action"].as_str().unwrap_or_default().to_string(),
            ir: pairs(&j["ir"]),
            observation: pairs(&j["observation"]),
            belief,
        });
    }
    if out.is_empty() {
        let have: Vec<String> = episodes.iter().map(u64::to_string).collect();
        return Err(PlotError::Input(format!(
            "{file}: no step of episode {episode} (episodes in the trace: {})",
            if have.is_empty() {
                "none".to_string()
            } else {
                have.join(", ")
            }
        )));
    }
    Ok(out)
}

/// What to draw.
#[derive(Clone, Debug, Default)]
pub struct TraceOptions {
    /// `(var, value)` pairs whose beliefs are drawn; empty: every variable's
    /// first value, for the variables whose belief changes.
    pub series: Vec<(String, String)>,
    /// Horizontal reference lines (e.g. an IR threshold).
    pub thresholds: Vec<f64>,
    /// Title (default: the episode).
    pub title: Option<String>,
}

/// The series drawn for `steps` under `opts`: `(var, value)` pairs.
pub fn series_of(steps: &[Step], opts: &TraceOptions) -> Result<Vec<(String, String)>, PlotError> {
    let Some(first) = steps.first() else {
        return Err(PlotError::Input("an empty episode".into()));
    };
    if opts.series.is_empty() {
        let mut out = Vec::new();
        for (var, d) in &first.belief {
            let Some((value, _)) = d.first() else {
                continue;
            };
            let b0 = first.belief_of(var, value);
            if steps
                .iter()
                .any(|s| (s.belief_of(var, value) - b0).abs() > 1e-12)
            {
                out.push((var.clone(), value.clone()));
            }
        }
        return Ok(out);
    }
    let mut out = Vec::new();
    for (var, value) in &opts.series {
        let Some((_, d)) = first.belief.iter().find(|(v, _)| v == var) else {
            let have: Vec<&str> = first.belief.iter().map(|(v, _)| v.as_str()).collect();
            return Err(PlotError::Input(format!(
                "no state variable `{var}` in the trace (it has {})",
                have.join(", ")
            )));
        };
        if value.is_empty() {
            out.extend(d.iter().map(|(x, _)| (var.clone(), x.clone())));
        } else if d.iter().any(|(x, _)| x == value) {
            out.push((var.clone(), value.clone()));
        } else {
            let have: Vec<&str> = d.iter().map(|(x, _)| x.as_str()).collect();
            return Err(PlotError::Input(format!(
                "`{value}` is not a value of `{var}` (it has {})",
                have.join(", ")
            )));
        }
    }
    Ok(out)
}

const BELIEF_HEIGHT: u32 = 420;
const ROW_HEIGHT: u32 = 34;

/// The longest episode [`render`] draws (a column of about 95 pixels per step).
pub const MAX_STEPS: usize = 20_000;

/// Draws the episode `steps` (1 to [`MAX_STEPS`] steps) as SVG text.
pub fn render(steps: &[Step], opts: &TraceOptions) -> Result<String, PlotError> {
    if steps.len() > MAX_STEPS {
        return Err(PlotError::Input(format!(
            "an episode of {} steps is too long to draw (at most {MAX_STEPS}): pick a shorter one",
            steps.len()
        )));
    }
    let series = series_of(steps, opts)?;
    let mut rows: Vec<(String, Vec<(String, bool)>)> = Vec::new();
    rows.push((
        "action".into(),
        steps.iter().map(|s| (s.action.clone(), true)).collect(),
    ));
    for (k, (f, _)) in steps[0].ir.iter().enumerate() {
        rows.push((
            f.clone(),
            steps
                .iter()
                .map(|s| {
                    let v = s.ir.get(k).map(|x| x.1.clone()).unwrap_or_default();
                    let null = v.eq_ignore_ascii_case("null") || v.eq_ignore_ascii_case("none");
                    (v, !null)
                })
                .collect(),
        ));
    }
    for (k, (o, _)) in steps[0].observation.iter().enumerate() {
        rows.push((
            o.clone(),
            steps
                .iter()
                .map(|s| {
                    (
                        s.observation
                            .get(k)
                            .map(|x| x.1.clone())
                            .unwrap_or_default(),
                        true,
                    )
                })
                .collect(),
        ));
    }
    let n = steps.len();
    let width = (130 + 95 * n as u32).max(900);
    let height = BELIEF_HEIGHT + 60 + ROW_HEIGHT * rows.len() as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let (top, bottom) = root.split_vertically(BELIEF_HEIGHT);
        draw_beliefs(&top, steps, &series, opts)?;
        draw_events(&bottom, steps, &rows)?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

fn x_range(n: usize) -> std::ops::Range<f64> {
    -0.5..(n as f64 - 0.5)
}

fn draw_beliefs(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    steps: &[Step],
    series: &[(String, String)],
    opts: &TraceOptions,
) -> Result<(), PlotError> {
    let n = steps.len();
    let title = opts
        .title
        .clone()
        .unwrap_or_else(|| format!("Belief per decision step ({} steps)", steps.len()));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(32)
        .y_label_area_size(110)
        .build_cartesian_2d(x_range(n), -0.02f64..1.42)
        .map_err(draw_err)?;
    // The band above 1 holds the legend.
    chart
        .configure_mesh()
        .x_labels(n.min(40))
        .x_label_formatter(&|x| format!("{}", x.round() as i64))
        .y_labels(8)
        .y_label_formatter(&|y| {
            if *y <= 1.0 + 1e-9 {
                format!("{y:.1}")
            } else {
                String::new()
            }
        })
        .x_desc("decision step")
        .y_desc("belief")
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(draw_err)?;
    for &t in &opts.thresholds {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(-0.5, t), (n as f64 - 0.5, t)],
                4,
                4,
                BLACK.mix(0.4).stroke_width(1),
            ))
            .map_err(draw_err)?
            .label(format!("threshold {t}"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
    }
    for (k, (var, value)) in series.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let pts: Vec<(f64, f64)> = steps
            .iter()
            .enumerate()
            .map(|(i, s)| (i as f64, s.belief_of(var, value)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
            .map_err(draw_err)?
            .label(format!("b({var}={value})"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            .map_err(draw_err)?;
        // The true value, where the trace has the state.
        let truth: Vec<(f64, f64)> = steps
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                s.state
                    .iter()
                    .find(|(v, _)| v == var)
                    .map(|(_, x)| (i as f64, if x == value { 1.0 } else { 0.0 }))
            })
            .collect();
        if truth.len() == n {
            let mut stepped = Vec::with_capacity(2 * n);
            for (i, &(x, y)) in truth.iter().enumerate() {
                if i > 0 {
                    stepped.push((x - 0.5, truth[i - 1].1));
                    stepped.push((x - 0.5, y));
                }
                if i == 0 {
                    stepped.push((x - 0.5, y));
                }
                stepped.push((x, y));
            }
            stepped.push((n as f64 - 0.5, truth[n - 1].1));
            chart
                .draw_series(DashedLineSeries::new(
                    stepped,
                    6,
                    4,
                    colour.mix(0.6).stroke_width(1),
                ))
                .map_err(draw_err)?
                .label(format!("true {var}={value}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.mix(0.6)));
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

fn draw_events(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    steps: &[Step],
    rows: &[(String, Vec<(String, bool)>)],
) -> Result<(), PlotError> {
    let n = steps.len();
    let r = rows.len();
    let names: Vec<String> = rows.iter().map(|x| x.0.clone()).collect();
    let label = move |y: &f64| {
        let k = y.round();
        if (y - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
            names[r - 1 - k as usize].clone()
        } else {
            String::new()
        }
    };
    let mut chart = ChartBuilder::on(area)
        .margin_left(12)
        .margin_right(12)
        .margin_bottom(12)
        .x_label_area_size(28)
        .y_label_area_size(110)
        .build_cartesian_2d(x_range(n), -0.5f64..(r as f64 - 0.5))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n.min(40))
        .x_label_formatter(&|x| format!("{}", x.round() as i64))
        .y_labels(r)
        .y_label_formatter(&label)
        .draw()
        .map_err(draw_err)?;
    let font = ("sans-serif", 11).into_font();
    for (k, (_, marks)) in rows.iter().enumerate() {
        let y = (r - 1 - k) as f64;
        let colour = PALETTE[(k + 3) % PALETTE.len()];
        for (i, (text, strong)) in marks.iter().enumerate() {
            let c = if *strong {
                colour
            } else {
                RGBColor(170, 170, 170)
            };
            let x = i as f64;
            chart
                .draw_series(std::iter::once(Circle::new((x, y - 0.28), 2, c.filled())))
                .map_err(draw_err)?;
            let style = TextStyle::from(font.clone())
                .color(&c)
                .pos(Pos::new(HPos::Center, VPos::Center));
            chart
                .draw_series(std::iter::once(Text::new(
                    text.clone(),
                    (x, y + 0.05),
                    style,
                )))
                .map_err(draw_err)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(k: u64) -> Step {
        Step {
            step: k,
            state: vec![("x".into(), "a".into())],
            action: "go".into(),
            ir: Vec::new(),
            observation: Vec::new(),
            belief: vec![("x".into(), vec![("a".into(), 0.5), ("b".into(), 0.5)])],
        }
    }

    #[test]
    fn empty_and_overlong_episodes_are_errors() {
        let opts = TraceOptions::default();
        assert!(matches!(series_of(&[], &opts), Err(PlotError::Input(_))));
        assert!(matches!(render(&[], &opts), Err(PlotError::Input(_))));
        let long: Vec<Step> = (0..MAX_STEPS as u64 + 1).map(step).collect();
        match render(&long, &opts) {
            Err(PlotError::Input(m)) => assert!(m.contains("too long"), "{m}"),
            other => panic!("{:?}", other.map(|s| s.len())),
        }
        assert!(render(&long[..3], &opts).unwrap().starts_with("<svg"));
    }
}
