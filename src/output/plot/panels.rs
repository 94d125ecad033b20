//! The single-point figure of `sweep simulate --plot`: joint angles, errors, torques and tip
//! deflections against time, one colour per model and joint.

use super::frame::draw_title;
use super::{finite_runs, text, to_file, Fault, Format, Picture, PlotError, LINE_COLOURS};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::Path;

/// Per model, the time series of a single-point figure: outer Vec = joint or link index,
/// inner Vec = one value per entry of `t`. Angles in rad, torques in N m, deflections in m.
#[derive(Debug, Clone, Default)]
pub struct PanelSeries {
    pub model: String,
    pub t: Vec<f64>,
    pub q_ref: Vec<Vec<f64>>,
    pub q: Vec<Vec<f64>>,
    pub tau: Vec<Vec<f64>>,
    pub defl: Vec<Vec<f64>>,
}

/// Size of the single-point panel figure written to a file, pixels.
pub const PANEL_SIZE: (u32, u32) = (1400, 1000);

/// Single-point figure: 2x2 panels of joint angles against the reference, joint errors, joint
/// torques and the tip deflection of each flexible link (a link whose deflection is zero
/// throughout is taken as rigid and left out); one colour per model and joint.
pub fn draw_panels(series: &[PanelSeries], title: &str, path: &Path) -> Result<(), PlotError> {
    let format = Format::from_path(path)?;
    to_file(&PanelPicture { series, title }, format, path, PANEL_SIZE)
}

// ---------------------------------------------------------------------------------------
// The single-point panel figure

pub(super) struct PanelPicture<'a> {
    series: &'a [PanelSeries],
    title: &'a str,
}

/// One line of a panel; `label` None shares the legend entry of an earlier line.
pub(super) struct Line {
    label: Option<String>,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
    dashed: bool,
}

pub(super) fn timeline(t: &[f64], v: &[f64], scale: f64) -> Vec<(f64, f64)> {
    t.iter().zip(v).map(|(&t, &v)| (t, v * scale)).collect()
}

impl PanelPicture<'_> {
    fn colour(&self, model: usize, joint: usize) -> RGBColor {
        let joints = self
            .series
            .iter()
            .map(|s| s.q.len())
            .max()
            .unwrap_or(1)
            .max(1);
        LINE_COLOURS[(model * joints + joint) % LINE_COLOURS.len()]
    }

    fn angle_lines(&self) -> Vec<Line> {
        let mut lines = Vec::new();
        for (i, s) in self.series.iter().enumerate() {
            for (j, q) in s.q.iter().enumerate() {
                lines.push(Line {
                    label: Some(format!("{} q{}", s.model, j + 1)),
                    points: timeline(&s.t, q, 1.0),
                    colour: self.colour(i, j),
                    dashed: false,
                });
            }
        }
        // Every model follows the same reference: drawn once, from the first model, on top.
        if let Some(s) = self.series.iter().find(|s| !s.q_ref.is_empty()) {
            for (j, q_ref) in s.q_ref.iter().enumerate() {
                lines.push(Line {
                    label: (j == 0).then(|| "reference".to_string()),
                    points: timeline(&s.t, q_ref, 1.0),
                    colour: BLACK,
                    dashed: true,
                });
            }
        }
        lines
    }

    fn error_lines(&self) -> Vec<Line> {
        let mut lines = Vec::new();
        for (i, s) in self.series.iter().enumerate() {
            for (j, (q, q_ref)) in s.q.iter().zip(&s.q_ref).enumerate() {
                let error: Vec<f64> = q.iter().zip(q_ref).map(|(q, r)| q - r).collect();
                lines.push(Line {
                    label: Some(format!("{} e{}", s.model, j + 1)),
                    points: timeline(&s.t, &error, 1.0),
                    colour: self.colour(i, j),
                    dashed: false,
                });
            }
        }
        lines
    }

    fn torque_lines(&self) -> Vec<Line> {
        let mut lines = Vec::new();
        for (i, s) in self.series.iter().enumerate() {
            for (j, tau) in s.tau.iter().enumerate() {
                lines.push(Line {
                    label: Some(format!("{} τ{}", s.model, j + 1)),
                    points: timeline(&s.t, tau, 1.0),
                    colour: self.colour(i, j),
                    dashed: false,
                });
            }
        }
        lines
    }

    fn deflection_lines(&self) -> Vec<Line> {
        let mut lines = Vec::new();
        for (i, s) in self.series.iter().enumerate() {
            for (j, defl) in s.defl.iter().enumerate() {
                if defl.iter().all(|d| *d == 0.0) {
                    continue;
                }
                lines.push(Line {
                    label: Some(format!("{} link {}", s.model, j + 1)),
                    points: timeline(&s.t, defl, 1e3),
                    colour: self.colour(i, j),
                    dashed: false,
                });
            }
        }
        lines
    }
}

impl Picture for PanelPicture<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Fault> {
        root.fill(&WHITE)?;
        let (top, rest) = root.split_vertically(44);
        draw_title(&top, self.title)?;
        let areas = rest.split_evenly((2, 2));
        let panels = [
            (
                "joint angles",
                "q [rad]",
                self.angle_lines(),
                "no joint angles",
            ),
            (
                "joint errors",
                "q - q_ref [rad]",
                self.error_lines(),
                "no joint errors",
            ),
            (
                "joint torques",
                "τ [N m]",
                self.torque_lines(),
                "no joint torques",
            ),
            (
                "tip deflection",
                "deflection [mm]",
                self.deflection_lines(),
                "no flexible link",
            ),
        ];
        for (area, (caption, y_desc, lines, empty)) in areas.iter().zip(panels) {
            draw_panel(area, caption, y_desc, &lines, empty)?;
        }
        Ok(())
    }
}

/// A range over the finite values, padded by `pad` of its width; degenerate -> [v-1, v+1]
/// or [0, 1].
pub(super) fn padded_range(values: impl Iterator<Item = f64>, pad: f64) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    let (lo, hi) = if lo == hi {
        (lo - 1.0, hi + 1.0)
    } else {
        (lo, hi)
    };
    let margin = (hi - lo) * pad;
    if hi > lo && (hi - lo + 2.0 * margin).is_finite() {
        lo - margin..hi + margin
    } else {
        0.0..1.0
    }
}

pub(super) fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    lines: &[Line],
    empty: &str,
) -> Result<(), Fault> {
    let points = || lines.iter().flat_map(|l| l.points.iter());
    let x_range = padded_range(points().map(|p| p.0), 0.0);
    let y_range = padded_range(points().map(|p| p.1), 0.05);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, text(24.0))
        .margin(14)
        .set_label_area_size(LabelAreaPosition::Left, 84)
        .set_label_area_size(LabelAreaPosition::Bottom, 50)
        .build_cartesian_2d(x_range, y_range)?;
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(220, 220, 220))
        .light_line_style(RGBColor(242, 242, 242))
        .x_desc("t [s]")
        .y_desc(y_desc)
        .axis_desc_style(text(19.0))
        .label_style(text(16.0))
        .draw()?;
    let mut labelled = false;
    for line in lines {
        let style = line.colour.stroke_width(2);
        let mut label = line.label.clone();
        for run in finite_runs(&line.points) {
            let anno = if line.dashed {
                chart.draw_series(DashedLineSeries::new(run, 9, 6, style))?
            } else {
                chart.draw_series(LineSeries::new(run, style))?
            };
            if let Some(label) = label.take() {
                anno.label(label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
                labelled = true;
            }
        }
    }
    if labelled {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(text(16.0))
            .draw()?;
    }
    if lines.iter().all(|l| finite_runs(&l.points).is_empty()) {
        let plot = chart.plotting_area().strip_coord_spec();
        let (w, h) = plot.dim_in_pixel();
        let style = text(21.0).pos(Pos::new(HPos::Center, VPos::Center));
        plot.draw_text(empty, &style, (w as i32 / 2, h as i32 / 2))?;
    }
    Ok(())
}
