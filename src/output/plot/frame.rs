//! The frame every chart shares: the cells of a map and their layout, the title, legends,
//! boundary curves and the hatching of points beyond validity. No picture of its own.

use super::ticks::{fitted_ticks, label_of, ticked, trim_decimals, TickedAxis};
use super::{finite_runs, text, Axis, Fault, MIN_CELLS_PX, TICK_FONT};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;

/// A polyline in data coordinates (axis values, not their logarithms) drawn over a heatmap or
/// domain map, with a legend label (e.g. "rigid | semi-elastic"). Non-finite points break the
/// line. Curves with the same label share one legend entry and one dash pattern.
#[derive(Debug, Clone, Default)]
pub struct Curve {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

// Layout of heatmaps and domain maps, pixels: a band on top for the title and two rows of
// legend, a band on the right for the colour bar or the class legend, label areas left and
// below the cells. `map_plot_area` derives the cells' rectangle from these alone.
pub(super) const TOP_BAND: i32 = 104;
pub(super) const SIDE_BAND: i32 = 214;
pub(super) const LEFT_LABELS: i32 = 92;
pub(super) const BOTTOM_LABELS: i32 = 64;

/// The mark of a point beyond validity: "/" hatching, lines `x + y = c` in the picture's
/// pixels for `c` a multiple of the spacing (so that neighbouring cells' lines join), two
/// pixels wide on maps, one behind a profile's lines.
pub const HATCH_SPACING: i32 = 10;
pub(super) const HATCH_ON_LIGHT: RGBColor = RGBColor(40, 40, 40);
pub(super) const HATCH_ON_DARK: RGBColor = RGBColor(230, 230, 230);
pub(super) const PROFILE_HATCH: RGBColor = RGBColor(120, 120, 120);

/// The colour of the hatching over a map cell of colour `fill`: dark over light cells, light
/// over dark ones (the low end of viridis), never the black or white of the boundary curves.
pub fn hatch_colour(fill: (u8, u8, u8)) -> (u8, u8, u8) {
    let luma = 0.299 * fill.0 as f64 + 0.587 * fill.1 as f64 + 0.114 * fill.2 as f64;
    let c = if luma < 80.0 {
        HATCH_ON_DARK
    } else {
        HATCH_ON_LIGHT
    };
    (c.0, c.1, c.2)
}

/// The colour of the hatching behind a profile's lines.
pub fn profile_hatch_colour() -> (u8, u8, u8) {
    (PROFILE_HATCH.0, PROFILE_HATCH.1, PROFILE_HATCH.2)
}

/// The legend's words for the hatching.
pub(super) fn validity_label(ratio: Option<f64>) -> String {
    match ratio {
        Some(r) if r.is_finite() => format!(
            "beyond validity: a link bends > {} % of its length",
            trim_decimals(&format!("{:.3}", 100.0 * r))
        ),
        _ => "beyond validity (defl_ratio_max > validity_ratio)".into(),
    }
}

/// Whether cell (iy, ix) is marked in a per-cell table (empty or short: not marked).
pub(super) fn marked(beyond: &[Vec<bool>], iy: usize, ix: usize) -> bool {
    beyond
        .get(iy)
        .and_then(|r| r.get(ix))
        .copied()
        .unwrap_or(false)
}

/// Hatch the pixels `[x0, x1) x [y0, y1)` of `area` (in its own pixels) with lines `lines`
/// pixels wide, in phase with the whole picture.
pub(super) fn hatch<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (x0, y0): (i32, i32),
    (x1, y1): (i32, i32),
    colour: RGBColor,
    lines: i32,
) -> Result<(), Fault> {
    let (bx, by) = area.get_base_pixel();
    let w = area.dim_in_pixel().0 as i32;
    // inclusive corners in the picture's pixels
    let (ax0, ay0, ax1, ay1) = (x0 + bx, y0 + by, x1 - 1 + bx, y1 - 1 + by);
    if ax1 < ax0 || ay1 < ay0 {
        return Ok(());
    }
    let mut c = (ax0 + ay0).div_euclid(HATCH_SPACING) * HATCH_SPACING;
    while c <= ax1 + ay1 {
        for c in c..c + lines {
            // the diagonal x + y = c inside the rectangle; plotters' rasterizer leaves out a
            // line's last pixel, so the line runs one pixel on (or the cells' edges show a
            // seam), unless that leaves the area, which would clip it off its 45 degrees
            let (xa, xb) = (ax0.max(c - ay1), ax1.min(c - ay0));
            if xa <= xb {
                let on = xb + 1 - bx < w && c - xb - 1 - by >= 0;
                let end = if on { xb + 1 } else { xb };
                area.draw(&PathElement::new(
                    vec![(xa - bx, c - xa - by), (end - bx, c - end - by)],
                    colour.stroke_width(1),
                ))?;
            }
        }
        c += HATCH_SPACING;
    }
    Ok(())
}

/// Hatch the cells of `chart` that `beyond` marks, each in the colour that reads over `fill`.
pub(super) fn hatch_cells<DB: DrawingBackend>(
    chart: &MapChart<'_, DB>,
    grid: &MapGrid,
    beyond: &[Vec<bool>],
    fill: impl Fn(usize, usize) -> RGBColor,
) -> Result<(), Fault> {
    let area = chart.plotting_area().strip_coord_spec();
    let (ox, oy) = area.get_base_pixel();
    for (xs, ys, iy, ix) in grid.cells() {
        if !marked(beyond, iy, ix) {
            continue;
        }
        // the cell's pixels as the filled rectangle covers them
        let (ax, ay) = chart.backend_coord(&(xs.0, ys.1));
        let (bx, by) = chart.backend_coord(&(xs.1, ys.0));
        let f = fill(iy, ix);
        let (r, g, b) = hatch_colour((f.0, f.1, f.2));
        hatch(
            &area,
            (ax.min(bx) - ox, ay.min(by) - oy),
            (ax.max(bx) - ox, ay.max(by) - oy),
            RGBColor(r, g, b),
            2,
        )?;
    }
    Ok(())
}

/// Pixel columns and rows (end exclusive) where the cells of a heatmap or domain map land in a
/// `width` x `height` picture. Public so that a test can find a cell's pixels.
pub fn map_plot_area(width: u32, height: u32) -> (Range<i32>, Range<i32>) {
    let (w, h) = (width as i32, height as i32);
    (LEFT_LABELS..w - SIDE_BAND, TOP_BAND..h - BOTTOM_LABELS)
}

// ---------------------------------------------------------------------------------------
// Heatmaps and domain maps

/// Cells of a map: per x value and per y value the span its cell covers, and the axis ranges.
pub(super) struct MapGrid {
    x_cells: Vec<(f64, f64)>,
    y_cells: Vec<(f64, f64)>,
    x_range: Range<f64>,
    y_range: Range<f64>,
}

impl MapGrid {
    pub(super) fn new<T>(x: &[f64], y: &[f64], rows: &[Vec<T>]) -> Result<MapGrid, Fault> {
        check_shape(x, y, rows)?;
        for (name, values) in [("x", x), ("y", y)] {
            if values.is_empty() {
                return Err(Fault::Data(format!("no {name} values")));
            }
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(Fault::Data(format!("{name} value {v} is not finite")));
            }
        }
        let (x_cells, y_cells) = (cell_spans(x), cell_spans(y));
        let (x_range, y_range) = (span_range(&x_cells), span_range(&y_cells));
        if !(x_range.end - x_range.start).is_finite() || !(y_range.end - y_range.start).is_finite()
        {
            return Err(Fault::Data("grid values too large to draw".into()));
        }
        Ok(MapGrid {
            x_cells,
            y_cells,
            x_range,
            y_range,
        })
    }

    /// Every cell as (x span, y span, row index, column index).
    pub(super) fn cells(
        &self,
    ) -> impl Iterator<Item = ((f64, f64), (f64, f64), usize, usize)> + '_ {
        self.y_cells.iter().enumerate().flat_map(move |(iy, ys)| {
            self.x_cells
                .iter()
                .enumerate()
                .map(move |(ix, xs)| (*xs, *ys, iy, ix))
        })
    }
}

pub(super) fn check_shape<T>(x: &[f64], y: &[f64], rows: &[Vec<T>]) -> Result<(), Fault> {
    if rows.len() != y.len() {
        return Err(Fault::Data(format!(
            "{} rows of values for {} y values",
            rows.len(),
            y.len()
        )));
    }
    if let Some((iy, row)) = rows.iter().enumerate().find(|(_, r)| r.len() != x.len()) {
        return Err(Fault::Data(format!(
            "row {iy} has {} values for {} x values",
            row.len(),
            x.len()
        )));
    }
    Ok(())
}

/// The span each grid value's cell covers: from the midpoint with its lower neighbour to the
/// midpoint with its upper one (in sorted order, so non-uniform and unsorted grids work); the
/// outer cells reach as far out as in; a lone value (or all values equal) gets a unit width.
pub(super) fn cell_spans(values: &[f64]) -> Vec<(f64, f64)> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let sorted: Vec<f64> = order.iter().map(|&i| values[i]).collect();
    let n = sorted.len();
    let mut spans = vec![(0.0, 0.0); n];
    let lone = n < 2 || sorted[n - 1] <= sorted[0];
    for (k, &i) in order.iter().enumerate() {
        let v = sorted[k];
        spans[i] = if lone {
            (v - 0.5, v + 0.5)
        } else {
            let lo = if k > 0 {
                sorted[k - 1] + (v - sorted[k - 1]) / 2.0
            } else {
                v - (sorted[1] - v) / 2.0
            };
            let hi = if k + 1 < n {
                v + (sorted[k + 1] - v) / 2.0
            } else {
                v + (v - sorted[n - 2]) / 2.0
            };
            (lo, hi)
        };
    }
    spans
}

pub(super) fn span_range(spans: &[(f64, f64)]) -> Range<f64> {
    let lo = spans.iter().map(|s| s.0).fold(f64::INFINITY, f64::min);
    let hi = spans.iter().map(|s| s.1).fold(f64::NEG_INFINITY, f64::max);
    lo..hi
}

pub(super) type MapCoord = TickedAxis;
pub(super) type MapChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<MapCoord, MapCoord>>;

/// What a legend entry shows beside its label.
#[derive(Debug, Clone, Copy)]
pub(super) enum Swatch {
    /// a black line on a white halo, solid or dashed (on, off) px, as curves are drawn
    Curve(Option<(u32, u32)>),
    /// a coloured line with a marker, as profile series are drawn
    Series(RGBColor),
    /// a filled box
    Fill(RGBColor),
    /// a box of `background` hatched in `colour` with lines of that many pixels
    Hatch {
        background: RGBColor,
        colour: RGBColor,
        lines: i32,
    },
}

#[derive(Debug, Clone)]
pub(super) struct LegendEntry {
    pub(super) label: String,
    pub(super) swatch: Swatch,
}

/// Every distinct curve label once, in order of appearance, with its dash pattern.
pub(super) fn curve_styles(curves: &[Curve]) -> Vec<(&str, Option<(u32, u32)>)> {
    let mut out: Vec<(&str, Option<(u32, u32)>)> = vec![];
    for c in curves {
        if !out.iter().any(|(l, _)| *l == c.label) {
            let dash = curve_dash(out.len());
            out.push((&c.label, dash));
        }
    }
    out
}

pub(super) fn curve_legend(curves: &[Curve]) -> Vec<LegendEntry> {
    curve_styles(curves)
        .into_iter()
        .map(|(label, dash)| LegendEntry {
            label: label.to_string(),
            swatch: Swatch::Curve(dash),
        })
        .collect()
}

/// The frame shared by heatmaps and domain maps: white ground, title and legend on top,
/// labelled axes with fitted ticks. Returns the chart to draw cells into and the band on the
/// right.
pub(super) fn map_frame<'a, DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    grid: &MapGrid,
    (x, y): (&Axis, &Axis),
    title: &str,
    legend: &[LegendEntry],
) -> Result<(MapChart<'a, DB>, DrawingArea<DB, Shift>), Fault> {
    let (w, h) = root.dim_in_pixel();
    let (w, h) = (w as i32, h as i32);
    if w < LEFT_LABELS + SIDE_BAND + MIN_CELLS_PX || h < TOP_BAND + BOTTOM_LABELS + MIN_CELLS_PX {
        return Err(Fault::Data(format!(
            "{w}x{h} pixels is too small for a map"
        )));
    }
    root.fill(&WHITE)?;
    let (top, rest) = root.split_vertically(TOP_BAND);
    let (main, side) = rest.split_horizontally(w - SIDE_BAND);
    draw_title(&top, title)?;
    draw_legend(&top, legend, LEFT_LABELS, (50, 82))?;
    let (cols, rows) = map_plot_area(w as u32, h as u32);
    let xt = fitted_ticks(root, &grid.x_range, x.log, cols.end - cols.start, false)?;
    let yt = fitted_ticks(root, &grid.y_range, y.log, rows.end - rows.start, true)?;
    let mut chart = ChartBuilder::on(&main)
        .set_label_area_size(LabelAreaPosition::Left, LEFT_LABELS)
        .set_label_area_size(LabelAreaPosition::Bottom, BOTTOM_LABELS)
        .build_cartesian_2d(ticked(&grid.x_range, &xt), ticked(&grid.y_range, &yt))?;
    debug_assert_eq!(
        chart.plotting_area().get_pixel_range(),
        (cols, rows),
        "map_plot_area must describe the layout drawn here"
    );
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(&x.label)
        .y_desc(&y.label)
        .x_label_formatter(&|v| label_of(&xt, *v))
        .y_label_formatter(&|v| label_of(&yt, *v))
        .axis_desc_style(text(21.0))
        .label_style(text(TICK_FONT))
        .draw()?;
    Ok((chart, side))
}

pub(super) fn draw_title<DB: DrawingBackend>(
    top: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<(), Fault> {
    let (w, _) = top.dim_in_pixel();
    // A long title shrinks rather than running off the picture.
    let mut size = 26.0;
    while size > 14.0 && top.estimate_text_size(title, &text(size))?.0 as i32 > w as i32 - 20 {
        size -= 1.0;
    }
    let style = text(size).pos(Pos::new(HPos::Center, VPos::Top));
    top.draw_text(title, &style, (w as i32 / 2, 8))?;
    Ok(())
}

/// Curves alternate solid, dashed, dotted, so that several stay apart in black.
pub(super) fn curve_dash(i: usize) -> Option<(u32, u32)> {
    [None, Some((14, 7)), Some((4, 5))][i % 3]
}

/// Thick black lines on a white halo read on dark and light cells alike.
pub(super) fn draw_curves<DB: DrawingBackend>(
    chart: &mut MapChart<'_, DB>,
    curves: &[Curve],
    (x, y): (&Axis, &Axis),
) -> Result<(), Fault> {
    let styles = curve_styles(curves);
    for curve in curves {
        let dash = styles
            .iter()
            .find(|(l, _)| *l == curve.label)
            .and_then(|s| s.1);
        let drawn: Vec<(f64, f64)> = curve
            .points
            .iter()
            .map(|(a, b)| (x.drawn(*a), y.drawn(*b)))
            .collect();
        for run in finite_runs(&drawn) {
            chart.draw_series(LineSeries::new(run.clone(), WHITE.stroke_width(7)))?;
            let style = BLACK.stroke_width(3);
            match dash {
                None => chart.draw_series(LineSeries::new(run, style))?,
                Some((on, off)) => chart.draw_series(DashedLineSeries::new(run, on, off, style))?,
            };
        }
    }
    Ok(())
}

/// Where each entry of a legend goes in rows starting at `left` at heights `rows`, in a font
/// that lets all of them fit: positions (x, row) and the font size.
pub(super) fn legend_layout<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    left: i32,
    rows: usize,
) -> Result<(Vec<(i32, usize)>, f64), Fault> {
    let (w, _) = area.dim_in_pixel();
    let right = w as i32 - 12;
    let mut size = 18.0;
    loop {
        let mut out = vec![];
        let (mut x, mut row) = (left, 0);
        for e in entries {
            let (tw, _) = area.estimate_text_size(&e.label, &text(size))?;
            let width = 40 + 8 + tw as i32;
            if x + width > right && x > left {
                x = left;
                row += 1;
            }
            out.push((x, row));
            x += width + 26;
        }
        if row < rows || size <= 11.0 {
            return Ok((out, size));
        }
        size -= 1.0;
    }
}

/// Legend entries in up to two rows at heights `ys`, from `left`.
pub(super) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[LegendEntry],
    left: i32,
    ys: (i32, i32),
) -> Result<(), Fault> {
    let (places, size) = legend_layout(area, entries, left, 2)?;
    let style = text(size).pos(Pos::new(HPos::Left, VPos::Center));
    for (e, (x, row)) in entries.iter().zip(places) {
        let y = if row == 0 {
            ys.0
        } else {
            ys.1 + (ys.1 - ys.0) * (row as i32 - 1)
        };
        let sample = 40;
        match e.swatch {
            Swatch::Curve(dash) => {
                area.draw(&PathElement::new(
                    vec![(x, y), (x + sample, y)],
                    WHITE.stroke_width(7),
                ))?;
                let pieces = match dash {
                    None => vec![(x, x + sample)],
                    Some((on, off)) => (0..)
                        .map(|k| x + k * (on + off) as i32)
                        .take_while(|a| *a < x + sample)
                        .map(|a| (a, (a + on as i32).min(x + sample)))
                        .collect(),
                };
                for (a, b) in pieces {
                    area.draw(&PathElement::new(
                        vec![(a, y), (b, y)],
                        BLACK.stroke_width(3),
                    ))?;
                }
            }
            Swatch::Series(c) => {
                area.draw(&PathElement::new(
                    vec![(x, y), (x + sample, y)],
                    c.stroke_width(2),
                ))?;
                area.draw(&Circle::new((x + sample / 2, y), 4, c.filled()))?;
            }
            Swatch::Fill(c) => {
                let r = [(x + 6, y - 9), (x + sample - 6, y + 9)];
                area.draw(&Rectangle::new(r, c.filled()))?;
                area.draw(&Rectangle::new(r, BLACK.stroke_width(1)))?;
            }
            Swatch::Hatch {
                background,
                colour,
                lines,
            } => {
                let r = [(x + 6, y - 9), (x + sample - 6, y + 9)];
                area.draw(&Rectangle::new(r, background.filled()))?;
                hatch(area, r[0], r[1], colour, lines)?;
                area.draw(&Rectangle::new(r, BLACK.stroke_width(1)))?;
            }
        }
        area.draw_text(&e.label, &style, (x + sample + 8, y))?;
    }
    Ok(())
}

/// The legend entry of the hatching on maps.
pub(super) fn validity_entry(ratio: Option<f64>) -> LegendEntry {
    LegendEntry {
        label: validity_label(ratio),
        swatch: Swatch::Hatch {
            background: WHITE,
            colour: HATCH_ON_LIGHT,
            lines: 2,
        },
    }
}
