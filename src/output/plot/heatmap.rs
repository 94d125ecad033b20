//! A heatmap: one metric over two axes in viridis with its colour bar, the gaps in grey, and its
//! pivot CSV. It draws numbers it is given; where they come from is not its business.

use super::frame::{
    check_shape, curve_legend, draw_curves, hatch_cells, map_frame, validity_entry, LegendEntry,
    MapGrid, Swatch, BOTTOM_LABELS,
};
use super::ticks::{fitted_ticks, label_of, ticked};
use super::{
    check_log, gap_entries, text, to_file, to_rgb, Axis, Curve, Fault, Format, MapCell, Picture,
    PlotError, BUFFER_NAME, MAP_SIZE, NAN_GREY, TICK_FONT,
};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// A heatmap's data: `z[iy][ix]` over x values (columns) and y values (rows); NaN = no value,
/// drawn in the grey of `status[iy][ix]` (invalid light, diverged dark; mid grey when `status`
/// is empty or says nothing).
#[derive(Debug, Clone, Default)]
pub struct Heatmap {
    pub x: Axis,
    pub y: Axis,
    pub z: Vec<Vec<f64>>,
    /// per cell why it has no value; empty: unknown
    pub status: Vec<Vec<MapCell>>,
    /// the colour bar's label, e.g. "err_pct_2 [%]"
    pub bar_label: String,
    pub title: String,
    /// per cell whether its value comes from a run beyond the model's validity: drawn hatched;
    /// empty: none
    pub beyond_validity: Vec<Vec<bool>>,
    /// the run's `[metrics] validity_ratio`, named in the legend (None: not known)
    pub validity_ratio: Option<f64>,
}

/// Draw a heatmap with its colour bar and curves; the format follows the extension of `path`.
pub fn draw_heatmap(h: &Heatmap, curves: &[Curve], path: &Path) -> Result<(), PlotError> {
    let format = Format::from_path(path)?;
    let picture = HeatmapPicture::new(h, curves).map_err(|f| f.at(path))?;
    to_file(&picture, format, path, MAP_SIZE)
}

/// The heatmap as `draw_heatmap` draws it, into an RGB buffer (3 bytes a pixel, rows top down).
pub fn render_heatmap_rgb(
    h: &Heatmap,
    curves: &[Curve],
    width: u32,
    height: u32,
) -> Result<Vec<u8>, PlotError> {
    let picture = HeatmapPicture::new(h, curves).map_err(|f| f.at(Path::new(BUFFER_NAME)))?;
    to_rgb(&picture, (width, height))
}

/// The pivot CSV of a heatmap: header `y_name\x_name`, then the x values; each row the y value,
/// then the z values. Numbers round-trip (Rust's `{}`); NaN (any non-finite) is an empty cell.
pub fn write_pivot_csv(h: &Heatmap, path: &Path) -> Result<(), PlotError> {
    check_shape(&h.x.values, &h.y.values, &h.z).map_err(|f| f.at(path))?;
    let csv_err = |source| PlotError::Csv {
        path: path.into(),
        source,
    };
    let mut w = csv::Writer::from_path(path).map_err(csv_err)?;
    let mut header = vec![format!("{}\\{}", h.y.name, h.x.name)];
    header.extend(h.x.values.iter().map(|v| crate::output::fmt_num(*v)));
    w.write_record(&header).map_err(csv_err)?;
    for (y, row) in h.y.values.iter().zip(&h.z) {
        let mut record = vec![crate::output::fmt_num(*y)];
        record.extend(row.iter().map(|v| crate::output::fmt_num(*v)));
        w.write_record(&record).map_err(csv_err)?;
    }
    w.flush().map_err(|e| csv_err(e.into()))
}

/// The range the colour bar spans: the finite values' extent; all equal -> [v-1, v+1];
/// none finite (or a span too large for f64) -> [0, 1].
pub(super) fn colour_range(z: &[Vec<f64>]) -> (f64, f64) {
    let finite = z.iter().flatten().copied().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let (lo, hi) = if lo == hi {
        (lo - 1.0, hi + 1.0)
    } else {
        (lo, hi)
    };
    if hi > lo && (hi - lo).is_finite() {
        (lo, hi)
    } else {
        (0.0, 1.0)
    }
}

/// Viridis at `t` in [0, 1] (clamped; a non-finite `t` gets the middle colour).
pub(super) fn viridis(t: f64) -> RGBColor {
    ViridisRGB::get_color(if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.5
    })
}

pub(super) struct HeatmapPicture<'a> {
    heatmap: &'a Heatmap,
    grid: MapGrid,
    curves: &'a [Curve],
}

impl<'a> HeatmapPicture<'a> {
    fn new(heatmap: &'a Heatmap, curves: &'a [Curve]) -> Result<Self, Fault> {
        check_log(&heatmap.x)?;
        check_log(&heatmap.y)?;
        let grid = MapGrid::new(
            &heatmap.x.drawn_values(),
            &heatmap.y.drawn_values(),
            &heatmap.z,
        )?;
        if !heatmap.status.is_empty() {
            check_shape(&heatmap.x.values, &heatmap.y.values, &heatmap.status)?;
        }
        if !heatmap.beyond_validity.is_empty() {
            check_shape(
                &heatmap.x.values,
                &heatmap.y.values,
                &heatmap.beyond_validity,
            )?;
        }
        Ok(HeatmapPicture {
            heatmap,
            grid,
            curves,
        })
    }

    fn gap(&self, iy: usize, ix: usize) -> MapCell {
        self.heatmap
            .status
            .get(iy)
            .and_then(|r| r.get(ix))
            .copied()
            .unwrap_or(MapCell::Undecided)
    }
}

impl Picture for HeatmapPicture<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Fault> {
        let h = self.heatmap;
        let gaps: Vec<MapCell> = self
            .grid
            .cells()
            .filter(|(_, _, iy, ix)| !h.z[*iy][*ix].is_finite())
            .map(|(_, _, iy, ix)| match self.gap(iy, ix) {
                // a gap with a domain verdict (a metric left empty) is plainly "no value"
                MapCell::Domain(_) => MapCell::Undecided,
                g => g,
            })
            .collect();
        let mut legend = curve_legend(self.curves);
        legend.extend(
            gap_entries(gaps.iter())
                .into_iter()
                .map(|(l, c)| LegendEntry {
                    label: l.to_string(),
                    swatch: Swatch::Fill(c),
                }),
        );
        if h.beyond_validity.iter().flatten().any(|b| *b) {
            legend.push(validity_entry(h.validity_ratio));
        }
        let (mut chart, side) = map_frame(root, &self.grid, (&h.x, &h.y), &h.title, &legend)?;
        let (lo, hi) = colour_range(&h.z);
        let fill = |iy: usize, ix: usize| {
            let z = h.z[iy][ix];
            if z.is_finite() {
                viridis((z - lo) / (hi - lo))
            } else {
                match self.gap(iy, ix) {
                    MapCell::Domain(_) => NAN_GREY,
                    g => g.colour(),
                }
            }
        };
        chart.draw_series(self.grid.cells().map(|(xs, ys, iy, ix)| {
            Rectangle::new([(xs.0, ys.0), (xs.1, ys.1)], fill(iy, ix).filled())
        }))?;
        hatch_cells(&chart, &self.grid, &h.beyond_validity, fill)?;
        draw_curves(&mut chart, self.curves, (&h.x, &h.y))?;
        draw_colour_bar(&side, (lo, hi), &h.bar_label)
    }
}

/// The colour bar in the right band, as tall as the cells, ticks on its right, label beside.
pub(super) fn draw_colour_bar<DB: DrawingBackend>(
    side: &DrawingArea<DB, Shift>,
    (lo, hi): (f64, f64),
    label: &str,
) -> Result<(), Fault> {
    const GAP: i32 = 24;
    const BAR: i32 = 26;
    const TICKS: i32 = 84;
    let zone = side.margin(0, BOTTOM_LABELS, GAP, 0);
    let (bar_area, label_area) = zone.split_horizontally(BAR + TICKS);
    let (_, bar_h) = bar_area.dim_in_pixel();
    let ticks = fitted_ticks(&bar_area, &(lo..hi), false, bar_h as i32, true)?;
    let mut bar = ChartBuilder::on(&bar_area)
        .set_label_area_size(LabelAreaPosition::Right, TICKS)
        .build_cartesian_2d(0.0..1.0, ticked(&(lo..hi), &ticks))?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        // ticks outward, so that the labels keep clear of the bar's edge
        .set_tick_mark_size(LabelAreaPosition::Right, 6)
        .y_label_formatter(&|v| label_of(&ticks, *v))
        .label_style(text(TICK_FONT))
        .draw()?;
    const STEPS: usize = 256;
    let step = (hi - lo) / STEPS as f64;
    bar.draw_series((0..STEPS).map(|k| {
        let v0 = lo + step * k as f64;
        let colour = viridis((k as f64 + 0.5) / STEPS as f64);
        Rectangle::new([(0.0, v0), (1.0, v0 + step)], colour.filled())
    }))?;
    bar.plotting_area().draw(&Rectangle::new(
        [(0.0, lo), (1.0, hi)],
        BLACK.stroke_width(1),
    ))?;
    let (_, label_h) = label_area.dim_in_pixel();
    let mut size = 21.0;
    while size > 12.0 && label_area.estimate_text_size(label, &text(size))?.0 > label_h - 8 {
        size -= 1.0;
    }
    let style = text(size)
        .pos(Pos::new(HPos::Center, VPos::Center))
        .transform(FontTransform::Rotate270);
    label_area.draw_text(label, &style, (22, label_h as i32 / 2))?;
    Ok(())
}
