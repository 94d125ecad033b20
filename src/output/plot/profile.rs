//! A one-axis profile: per panel each model's value along the axis, the band of +-eps around
//! the truth model and each point's domain behind. It draws numbers it is given.

use super::frame::{cell_spans, span_range};
use super::frame::{
    draw_legend, draw_title, hatch, validity_label, LegendEntry, Swatch, PROFILE_HATCH,
};
use super::panels::padded_range;
use super::ticks::{fitted_ticks, label_of, ticked, trim_decimals};
use super::{
    check_labels, check_log, finite_runs, gap_entries, text, to_file, to_rgb, Axis, Fault, Format,
    MapCell, Picture, PlotError, BUFFER_NAME, DIVERGED_GREY, DOMAINS, INVALID_GREY, LINE_COLOURS,
    NAN_GREY, TICK_FONT,
};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::Path;

/// A one-axis study drawn as profiles: one panel per quantity (e.g. per joint), each model's
/// value against the axis, a shaded band of +-`band` around the truth model's values (the
/// tolerance of the domain rule), and the background of each point in its domain's colour.
#[derive(Debug, Clone, Default)]
pub struct Profile {
    pub x: Axis,
    pub panels: Vec<ProfilePanel>,
    /// per x value: its domain, or why it has none
    pub cells: Vec<MapCell>,
    /// the model the band surrounds (e.g. FF) and the band's half width in the panels' unit
    pub band: Option<(String, f64)>,
    pub title: String,
    /// per x value whether its verdict rests on a run beyond the model's validity: its
    /// background is hatched; empty: none
    pub beyond_validity: Vec<bool>,
    /// the run's `[metrics] validity_ratio`, named in the legend (None: not known)
    pub validity_ratio: Option<f64>,
}

/// One panel of a [`Profile`]: per model its values (one per x value; NaN = none).
#[derive(Debug, Clone, Default)]
pub struct ProfilePanel {
    pub y_label: String,
    pub caption: String,
    pub series: Vec<(String, Vec<f64>)>,
}

/// Width of a profile picture, and the height of its header and of each panel, pixels.
pub const PROFILE_WIDTH: u32 = 1100;
pub(super) const PROFILE_HEADER: u32 = 100;
pub(super) const PROFILE_PANEL: u32 = 330;

/// The size `draw_profile` gives a profile of `panels` panels.
pub fn profile_size(panels: usize) -> (u32, u32) {
    (
        PROFILE_WIDTH,
        PROFILE_HEADER + PROFILE_PANEL * panels.max(1) as u32,
    )
}

/// Draw a one-axis profile (see [`Profile`]); the format follows the extension of `path`.
pub fn draw_profile(p: &Profile, path: &Path) -> Result<(), PlotError> {
    let format = Format::from_path(path)?;
    let picture = ProfilePicture::new(p).map_err(|f| f.at(path))?;
    to_file(&picture, format, path, profile_size(p.panels.len()))
}

/// The profile as `draw_profile` draws it, into an RGB buffer (3 bytes a pixel).
pub fn render_profile_rgb(p: &Profile) -> Result<Vec<u8>, PlotError> {
    let picture = ProfilePicture::new(p).map_err(|f| f.at(Path::new(BUFFER_NAME)))?;
    to_rgb(&picture, profile_size(p.panels.len()))
}

/// Pixel columns and the rows of panel `k` (end exclusive) where a profile's plotting area
/// lands. Public so that a test can find a point's pixels.
pub fn profile_plot_area(panels: usize, k: usize) -> (Range<i32>, Range<i32>) {
    let (w, _) = profile_size(panels);
    let top = PROFILE_HEADER as i32 + PROFILE_PANEL as i32 * k as i32;
    (
        PROFILE_LEFT..w as i32 - PROFILE_RIGHT,
        top + PROFILE_CAPTION..top + PROFILE_PANEL as i32 - PROFILE_BOTTOM,
    )
}

pub(super) const PROFILE_LEFT: i32 = 100;
pub(super) const PROFILE_RIGHT: i32 = 30;
pub(super) const PROFILE_CAPTION: i32 = 40;
pub(super) const PROFILE_BOTTOM: i32 = 62;
pub(super) const BAND_COLOUR: RGBColor = RGBColor(60, 60, 60);

/// `c` at `alpha` over white, as an opaque colour: the background of a point's domain.
pub(super) fn tint(c: RGBColor, alpha: f64) -> RGBColor {
    let mix = |a: u8| (255.0 - alpha * (255.0 - a as f64)).round() as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

/// The background of a profile at a point: its domain's colour, lightened; the greys of the
/// gaps, so that an impossible point and a diverged one never look alike.
pub fn profile_background(cell: MapCell) -> (u8, u8, u8) {
    let c = match cell {
        MapCell::Domain(_) => tint(cell.colour(), 0.30),
        MapCell::Invalid => INVALID_GREY,
        MapCell::Diverged => tint(DIVERGED_GREY, 0.6),
        MapCell::Undecided => tint(NAN_GREY, 0.5),
    };
    (c.0, c.1, c.2)
}

pub(super) struct ProfilePicture<'a> {
    profile: &'a Profile,
    x_cells: Vec<(f64, f64)>,
    x_range: Range<f64>,
}

impl<'a> ProfilePicture<'a> {
    fn new(profile: &'a Profile) -> Result<Self, Fault> {
        check_log(&profile.x)?;
        let x = profile.x.drawn_values();
        if x.is_empty() {
            return Err(Fault::Data("no x values".into()));
        }
        if let Some(v) = x.iter().find(|v| !v.is_finite()) {
            return Err(Fault::Data(format!("x value {v} is not finite")));
        }
        if profile.cells.len() != x.len() {
            return Err(Fault::Data(format!(
                "{} domain cells for {} x values",
                profile.cells.len(),
                x.len()
            )));
        }
        for p in &profile.panels {
            if let Some((m, v)) = p.series.iter().find(|(_, v)| v.len() != x.len()) {
                return Err(Fault::Data(format!(
                    "model {m} has {} values for {} x values",
                    v.len(),
                    x.len()
                )));
            }
        }
        check_labels(profile.cells.iter())?;
        if !profile.beyond_validity.is_empty() && profile.beyond_validity.len() != x.len() {
            return Err(Fault::Data(format!(
                "{} validity marks for {} x values",
                profile.beyond_validity.len(),
                x.len()
            )));
        }
        let x_cells = cell_spans(&x);
        let x_range = span_range(&x_cells);
        Ok(ProfilePicture {
            profile,
            x_cells,
            x_range,
        })
    }

    fn models(&self) -> Vec<&str> {
        let mut out: Vec<&str> = vec![];
        for p in &self.profile.panels {
            for (m, _) in &p.series {
                if !out.contains(&m.as_str()) {
                    out.push(m);
                }
            }
        }
        out
    }

    fn colour_of(&self, model: &str) -> RGBColor {
        let i = self.models().iter().position(|m| *m == model).unwrap_or(0);
        LINE_COLOURS[i % LINE_COLOURS.len()]
    }
}

impl Picture for ProfilePicture<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Fault> {
        let p = self.profile;
        root.fill(&WHITE)?;
        let (top, rest) = root.split_vertically(PROFILE_HEADER);
        draw_title(&top, &p.title)?;
        let mut legend: Vec<LegendEntry> = self
            .models()
            .into_iter()
            .map(|m| LegendEntry {
                label: m.to_string(),
                swatch: Swatch::Series(self.colour_of(m)),
            })
            .collect();
        if let Some((truth, eps)) = &p.band {
            legend.push(LegendEntry {
                label: format!("{truth} ± eps ({})", trim_decimals(&format!("{eps}"))),
                swatch: Swatch::Fill(tint(BAND_COLOUR, 0.3)),
            });
        }
        for (l, (name, colour)) in DOMAINS.iter().enumerate() {
            if p.cells.contains(&MapCell::Domain(l as u8)) {
                legend.push(LegendEntry {
                    label: name.to_string(),
                    swatch: Swatch::Fill(tint(*colour, 0.30)),
                });
            }
        }
        for (name, _) in gap_entries(p.cells.iter()) {
            let cell = [MapCell::Invalid, MapCell::Diverged, MapCell::Undecided]
                .into_iter()
                .find(|c| c.gap_name() == Some(name))
                .unwrap_or(MapCell::Undecided);
            let (r, g, b) = profile_background(cell);
            legend.push(LegendEntry {
                label: name.to_string(),
                swatch: Swatch::Fill(RGBColor(r, g, b)),
            });
        }
        if p.beyond_validity.iter().any(|b| *b) {
            legend.push(LegendEntry {
                label: validity_label(p.validity_ratio),
                swatch: Swatch::Hatch {
                    background: WHITE,
                    colour: PROFILE_HATCH,
                    lines: 1,
                },
            });
        }
        draw_legend(&top, &legend, PROFILE_LEFT, (54, 82))?;
        let panels = rest.split_evenly((p.panels.len().max(1), 1));
        for (k, (area, panel)) in panels.iter().zip(&p.panels).enumerate() {
            self.draw_panel(area, panel, k)?;
        }
        Ok(())
    }
}

impl ProfilePicture<'_> {
    fn draw_panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        panel: &ProfilePanel,
        k: usize,
    ) -> Result<(), Fault> {
        let p = self.profile;
        let (caption, body) = area.split_vertically(PROFILE_CAPTION);
        let (cw, _) = caption.dim_in_pixel();
        caption.draw_text(
            &panel.caption,
            &text(21.0).pos(Pos::new(HPos::Center, VPos::Center)),
            (cw as i32 / 2, PROFILE_CAPTION / 2 + 2),
        )?;
        let xd = p.x.drawn_values();
        let band: Option<(&Vec<f64>, f64)> = p.band.as_ref().and_then(|(truth, eps)| {
            panel
                .series
                .iter()
                .find(|(m, _)| m == truth)
                .map(|(_, v)| (v, *eps))
        });
        let values = panel.series.iter().flat_map(|(_, v)| v.iter().copied());
        let band_values = band
            .iter()
            .flat_map(|(v, eps)| v.iter().flat_map(move |t| [t - eps, t + eps]));
        let y_range = padded_range(values.chain(band_values), 0.06);
        let (w, _) = body.dim_in_pixel();
        let x_px = w as i32 - PROFILE_LEFT - PROFILE_RIGHT;
        let (_, bh) = body.dim_in_pixel();
        let y_px = bh as i32 - PROFILE_BOTTOM;
        let xt = fitted_ticks(&body, &self.x_range, p.x.log, x_px, false)?;
        let yt = fitted_ticks(&body, &y_range, false, y_px, true)?;
        let mut chart = ChartBuilder::on(&body)
            .margin_right(PROFILE_RIGHT)
            .set_label_area_size(LabelAreaPosition::Left, PROFILE_LEFT)
            .set_label_area_size(LabelAreaPosition::Bottom, PROFILE_BOTTOM)
            .build_cartesian_2d(ticked(&self.x_range, &xt), ticked(&y_range, &yt))?;
        debug_assert_eq!(
            chart.plotting_area().get_pixel_range(),
            profile_plot_area(p.panels.len(), k),
            "profile_plot_area must describe the layout drawn here"
        );
        // Backgrounds first: the domain of each point.
        chart.draw_series(self.x_cells.iter().zip(&p.cells).map(|(xs, cell)| {
            let (r, g, b) = profile_background(*cell);
            Rectangle::new(
                [(xs.0, y_range.start), (xs.1, y_range.end)],
                RGBColor(r, g, b).filled(),
            )
        }))?;
        // Then the hatching of the points beyond validity, over their whole height.
        let plot_area = chart.plotting_area().strip_coord_spec();
        let (ox, oy) = plot_area.get_base_pixel();
        for (xs, _) in self
            .x_cells
            .iter()
            .zip(&p.cells)
            .enumerate()
            .filter(|(i, _)| p.beyond_validity.get(*i).copied().unwrap_or(false))
            .map(|(_, c)| c)
        {
            let (ax, ay) = chart.backend_coord(&(xs.0, y_range.end));
            let (bx, by) = chart.backend_coord(&(xs.1, y_range.start));
            hatch(
                &plot_area,
                (ax.min(bx) - ox, ay.min(by) - oy),
                (ax.max(bx) - ox, ay.max(by) - oy),
                PROFILE_HATCH,
                1,
            )?;
        }
        chart
            .configure_mesh()
            .x_desc(&p.x.label)
            .y_desc(&panel.y_label)
            .x_label_formatter(&|v| label_of(&xt, *v))
            .y_label_formatter(&|v| label_of(&yt, *v))
            .bold_line_style(RGBColor(200, 200, 200).mix(0.6))
            .light_line_style(TRANSPARENT)
            .axis_desc_style(text(19.0))
            .label_style(text(TICK_FONT))
            .draw()?;
        if let Some((truth, eps)) = band {
            let pts: Vec<(f64, f64)> = xd.iter().copied().zip(truth.iter().copied()).collect();
            for run in finite_runs(&pts).into_iter().chain(
                // a lone finite point still gets its band, as wide as its cell
                pts.iter()
                    .enumerate()
                    .filter(|(i, (_, t))| {
                        t.is_finite()
                            && (*i == 0 || !pts[i - 1].1.is_finite())
                            && (*i + 1 == pts.len() || !pts[i + 1].1.is_finite())
                    })
                    .map(|(i, (_, t))| vec![(self.x_cells[i].0, *t), (self.x_cells[i].1, *t)]),
            ) {
                let mut poly: Vec<(f64, f64)> = run.iter().map(|(x, t)| (*x, t + eps)).collect();
                poly.extend(run.iter().rev().map(|(x, t)| (*x, t - eps)));
                chart.draw_series(std::iter::once(Polygon::new(
                    poly,
                    BAND_COLOUR.mix(0.3).filled(),
                )))?;
            }
        }
        for (model, v) in &panel.series {
            let colour = self.colour_of(model);
            let pts: Vec<(f64, f64)> = xd.iter().copied().zip(v.iter().copied()).collect();
            for run in finite_runs(&pts) {
                chart.draw_series(LineSeries::new(run, colour.stroke_width(2)))?;
            }
            chart.draw_series(
                pts.iter()
                    .filter(|(_, y)| y.is_finite())
                    .map(|(x, y)| Circle::new((*x, *y), 4, colour.filled())),
            )?;
        }
        Ok(())
    }
}
