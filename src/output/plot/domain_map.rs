//! The speed-domain map: each cell in its domain's colour or the grey of its gap, the boundary
//! curves over it and a legend of the domains. It draws labels it is given.

use super::frame::{
    check_shape, curve_legend, draw_curves, hatch, hatch_cells, map_frame, validity_label, MapGrid,
    HATCH_ON_LIGHT,
};
use super::{
    check_labels, check_log, gap_entries, text, to_file, to_rgb, Axis, Curve, Fault, Format,
    MapCell, Picture, PlotError, BUFFER_NAME, DOMAINS, MAP_SIZE,
};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// A domain map: `cells[iy][ix]` over the x values (columns) and y values (rows).
#[derive(Debug, Clone, Default)]
pub struct DomainMap {
    pub x: Axis,
    pub y: Axis,
    pub cells: Vec<Vec<MapCell>>,
    pub title: String,
    /// per cell whether its verdict rests on a run beyond the model's validity: drawn hatched;
    /// empty: none
    pub beyond_validity: Vec<Vec<bool>>,
    /// the run's `[metrics] validity_ratio`, named in the legend (None: not known)
    pub validity_ratio: Option<f64>,
}

/// Domain map: each cell in its domain's fixed colour or the grey of its gap; a legend names
/// the three domains and each kind of gap that occurs.
pub fn draw_domain_map(map: &DomainMap, curves: &[Curve], path: &Path) -> Result<(), PlotError> {
    let format = Format::from_path(path)?;
    let picture = DomainPicture::new(map, curves).map_err(|f| f.at(path))?;
    to_file(&picture, format, path, MAP_SIZE)
}

/// The domain map as `draw_domain_map` draws it, into an RGB buffer (3 bytes a pixel).
pub fn render_domain_map_rgb(
    map: &DomainMap,
    curves: &[Curve],
    (width, height): (u32, u32),
) -> Result<Vec<u8>, PlotError> {
    let picture = DomainPicture::new(map, curves).map_err(|f| f.at(Path::new(BUFFER_NAME)))?;
    to_rgb(&picture, (width, height))
}

pub(super) struct DomainPicture<'a> {
    map: &'a DomainMap,
    curves: &'a [Curve],
    grid: MapGrid,
}

impl<'a> DomainPicture<'a> {
    fn new(map: &'a DomainMap, curves: &'a [Curve]) -> Result<Self, Fault> {
        check_log(&map.x)?;
        check_log(&map.y)?;
        let grid = MapGrid::new(&map.x.drawn_values(), &map.y.drawn_values(), &map.cells)?;
        check_labels(map.cells.iter().flatten())?;
        if !map.beyond_validity.is_empty() {
            check_shape(&map.x.values, &map.y.values, &map.beyond_validity)?;
        }
        Ok(DomainPicture { map, curves, grid })
    }
}

/// Split `label` into lines no wider than `width` px in `style`.
pub(super) fn wrap<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    label: &str,
    style: &TextStyle,
    width: u32,
) -> Result<Vec<String>, Fault> {
    let mut lines: Vec<String> = vec![];
    for word in label.split(' ') {
        if let Some(last) = lines.last_mut() {
            let joined = format!("{last} {word}");
            if area.estimate_text_size(&joined, style)?.0 <= width {
                *last = joined;
                continue;
            }
        }
        lines.push(word.to_string());
    }
    Ok(lines)
}

impl Picture for DomainPicture<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Fault> {
        let m = self.map;
        let legend = curve_legend(self.curves);
        let (mut chart, side) = map_frame(root, &self.grid, (&m.x, &m.y), &m.title, &legend)?;
        chart.draw_series(self.grid.cells().map(|(xs, ys, iy, ix)| {
            Rectangle::new(
                [(xs.0, ys.0), (xs.1, ys.1)],
                m.cells[iy][ix].colour().filled(),
            )
        }))?;
        hatch_cells(&chart, &self.grid, &m.beyond_validity, |iy, ix| {
            m.cells[iy][ix].colour()
        })?;
        draw_curves(&mut chart, self.curves, (&m.x, &m.y))?;
        let mut entries: Vec<(String, RGBColor)> =
            DOMAINS.iter().map(|(n, c)| (n.to_string(), *c)).collect();
        entries.extend(
            gap_entries(m.cells.iter().flatten())
                .into_iter()
                .map(|(n, c)| (n.to_string(), c)),
        );
        let hatched = m.beyond_validity.iter().flatten().any(|b| *b);
        if hatched {
            entries.push((validity_label(m.validity_ratio), WHITE));
        }
        let n_entries = entries.len();
        let style = text(18.0).pos(Pos::new(HPos::Left, VPos::Top));
        let (side_w, _) = side.dim_in_pixel();
        let text_x = 24 + 26 + 10;
        let mut y = 14;
        for (k, (name, colour)) in entries.into_iter().enumerate() {
            let (x0, x1) = (24, 24 + 26);
            side.draw(&Rectangle::new([(x0, y), (x1, y + 20)], colour.filled()))?;
            if hatched && k + 1 == n_entries {
                hatch(&side, (x0, y), (x1, y + 20), HATCH_ON_LIGHT, 2)?;
            }
            side.draw(&Rectangle::new(
                [(x0, y), (x1, y + 20)],
                BLACK.stroke_width(1),
            ))?;
            for (k, line) in wrap(&side, &name, &style, side_w - text_x as u32 - 24)?
                .iter()
                .enumerate()
            {
                if k > 0 {
                    y += 21;
                }
                side.draw_text(line, &style, (text_x, y + 1))?;
            }
            y += 34;
        }
        Ok(())
    }
}
