//! Pictures and pivot tables of sweep results: heatmaps, speed-domain maps, one-axis profiles,
//! single-point panels. It knows nothing of simulations, only numbers, names and labels; text is
//! embedded Noto Sans.

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::register_font;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// One axis of a map or profile: its label (with unit, e.g. "E [Pa], log"), the grid values
/// and whether they are drawn on a log scale (then every value must be positive).
#[derive(Debug, Clone, Default)]
pub struct Axis {
    /// the bare name, for CSV headers (e.g. "E")
    pub name: String,
    pub label: String,
    pub values: Vec<f64>,
    pub log: bool,
}

impl Axis {
    pub fn new(name: &str, label: impl Into<String>, values: Vec<f64>, log: bool) -> Axis {
        Axis {
            name: name.to_string(),
            label: label.into(),
            values,
            log,
        }
    }

    /// A value as drawn: log10 on a log axis.
    fn drawn(&self, v: f64) -> f64 {
        if self.log {
            v.log10()
        } else {
            v
        }
    }

    fn drawn_values(&self) -> Vec<f64> {
        self.values.iter().map(|v| self.drawn(*v)).collect()
    }
}

/// What a cell of a map, or a point of a profile, shows when it has no number of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapCell {
    /// a speed domain: 0 rigid, 1 semi-elastic, 2 flexible
    Domain(u8),
    /// the point cannot exist (e.g. an impossible trapezoid): nothing was simulated
    Invalid,
    /// a model ran away (e.g. a link deflected more than its length)
    Diverged,
    /// no verdict for another reason (a model missing), or no row at all
    Undecided,
}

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

/// A polyline in data coordinates (axis values, not their logarithms) drawn over a heatmap or
/// domain map, with a legend label (e.g. "rigid | semi-elastic"). Non-finite points break the
/// line. Curves with the same label share one legend entry and one dash pattern.
#[derive(Debug, Clone, Default)]
pub struct Curve {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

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

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Png,
    Svg,
}

impl Format {
    /// `.png` or `.svg` (any case); anything else is an error naming the path.
    pub fn from_path(path: &Path) -> Result<Format, PlotError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("png") => Ok(Format::Png),
            Some("svg") => Ok(Format::Svg),
            _ => Err(PlotError::Format { path: path.into() }),
        }
    }
}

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

/// Why a picture or table was not written. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{}: unknown picture format; name the file .png or .svg", path.display())]
    Format { path: PathBuf },
    #[error("{}: cannot plot: {detail}", path.display())]
    Data { path: PathBuf, detail: String },
    #[error("{}: drawing failed: {message}", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("{}: the embedded Noto Sans font could not be loaded", path.display())]
    Font { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Csv {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
}

/// Size of heatmap and domain-map pictures written to a file, pixels.
pub const MAP_SIZE: (u32, u32) = (900, 700);
/// Size of the single-point panel figure written to a file, pixels.
pub const PANEL_SIZE: (u32, u32) = (1400, 1000);
/// Width of a profile picture, and the height of its header and of each panel, pixels.
pub const PROFILE_WIDTH: u32 = 1100;
const PROFILE_HEADER: u32 = 100;
const PROFILE_PANEL: u32 = 330;

/// Name of the buffer in errors of the `render_*_rgb` functions, which write no file.
const BUFFER_NAME: &str = "<rgb buffer>";

// Layout of heatmaps and domain maps, pixels: a band on top for the title and two rows of
// legend, a band on the right for the colour bar or the class legend, label areas left and
// below the cells. `map_plot_area` derives the cells' rectangle from these alone.
const TOP_BAND: i32 = 104;
const SIDE_BAND: i32 = 214;
const LEFT_LABELS: i32 = 92;
const BOTTOM_LABELS: i32 = 64;
const MIN_CELLS_PX: i32 = 60;
const MAX_SIDE_PX: u32 = 20_000;
const TICK_FONT: f64 = 17.0;

/// Greys of cells without a value: light for a point that cannot exist, dark for a run that
/// diverged, between for anything else; none of them is a domain colour or white.
const INVALID_GREY: RGBColor = RGBColor(214, 214, 214);
const DIVERGED_GREY: RGBColor = RGBColor(88, 88, 88);
const NAN_GREY: RGBColor = RGBColor(160, 160, 160);
const RIGID_COLOUR: RGBColor = RGBColor(32, 150, 160);
const SEMI_ELASTIC_COLOUR: RGBColor = RGBColor(245, 170, 20);
const FLEXIBLE_COLOUR: RGBColor = RGBColor(210, 45, 40);
/// Domain names by label: 0 rigid, 1 semi-elastic, 2 flexible.
const DOMAINS: [(&str, RGBColor); 3] = [
    ("rigid", RIGID_COLOUR),
    ("semi-elastic", SEMI_ELASTIC_COLOUR),
    ("flexible", FLEXIBLE_COLOUR),
];
/// The mark of a point beyond validity: "/" hatching, lines `x + y = c` in the picture's
/// pixels for `c` a multiple of the spacing (so that neighbouring cells' lines join), two
/// pixels wide on maps, one behind a profile's lines.
pub const HATCH_SPACING: i32 = 10;
const HATCH_ON_LIGHT: RGBColor = RGBColor(40, 40, 40);
const HATCH_ON_DARK: RGBColor = RGBColor(230, 230, 230);
const PROFILE_HATCH: RGBColor = RGBColor(120, 120, 120);
const INVALID_NAME: &str = "impossible point (not simulated)";
const DIVERGED_NAME: &str = "diverged (a model ran away)";
const UNDECIDED_NAME: &str = "no verdict";
/// Line colours of the panel figure (matplotlib's tab10).
const LINE_COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

impl MapCell {
    fn colour(self) -> RGBColor {
        match self {
            MapCell::Domain(l) => DOMAINS.get(l as usize).map_or(NAN_GREY, |d| d.1),
            MapCell::Invalid => INVALID_GREY,
            MapCell::Diverged => DIVERGED_GREY,
            MapCell::Undecided => NAN_GREY,
        }
    }

    fn gap_name(self) -> Option<&'static str> {
        match self {
            MapCell::Domain(_) => None,
            MapCell::Invalid => Some(INVALID_NAME),
            MapCell::Diverged => Some(DIVERGED_NAME),
            MapCell::Undecided => Some(UNDECIDED_NAME),
        }
    }
}

/// The legend entries of the gaps that occur among `cells`, in a fixed order.
fn gap_entries<'a>(cells: impl Iterator<Item = &'a MapCell>) -> Vec<(&'static str, RGBColor)> {
    let mut seen = [false; 3];
    for c in cells {
        match c {
            MapCell::Invalid => seen[0] = true,
            MapCell::Diverged => seen[1] = true,
            MapCell::Undecided => seen[2] = true,
            MapCell::Domain(_) => {}
        }
    }
    [MapCell::Invalid, MapCell::Diverged, MapCell::Undecided]
        .into_iter()
        .zip(seen)
        .filter(|(_, s)| *s)
        .map(|(c, _)| (c.gap_name().unwrap_or_default(), c.colour()))
        .collect()
}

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
fn validity_label(ratio: Option<f64>) -> String {
    match ratio {
        Some(r) if r.is_finite() => format!(
            "beyond validity: a link bends > {} % of its length",
            trim_decimals(&format!("{:.3}", 100.0 * r))
        ),
        _ => "beyond validity (defl_ratio_max > validity_ratio)".into(),
    }
}

/// Whether cell (iy, ix) is marked in a per-cell table (empty or short: not marked).
fn marked(beyond: &[Vec<bool>], iy: usize, ix: usize) -> bool {
    beyond
        .get(iy)
        .and_then(|r| r.get(ix))
        .copied()
        .unwrap_or(false)
}

/// Hatch the pixels `[x0, x1) x [y0, y1)` of `area` (in its own pixels) with lines `lines`
/// pixels wide, in phase with the whole picture.
fn hatch<DB: DrawingBackend>(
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
fn hatch_cells<DB: DrawingBackend>(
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
    header.extend(h.x.values.iter().map(|v| super::fmt_num(*v)));
    w.write_record(&header).map_err(csv_err)?;
    for (y, row) in h.y.values.iter().zip(&h.z) {
        let mut record = vec![super::fmt_num(*y)];
        record.extend(row.iter().map(|v| super::fmt_num(*v)));
        w.write_record(&record).map_err(csv_err)?;
    }
    w.flush().map_err(|e| csv_err(e.into()))
}

/// Single-point figure: 2x2 panels of joint angles against the reference, joint errors, joint
/// torques and the tip deflection of each flexible link (a link whose deflection is zero
/// throughout is taken as rigid and left out); one colour per model and joint.
pub fn draw_panels(series: &[PanelSeries], title: &str, path: &Path) -> Result<(), PlotError> {
    let format = Format::from_path(path)?;
    to_file(&PanelPicture { series, title }, format, path, PANEL_SIZE)
}

// ---------------------------------------------------------------------------------------
// Backends: each picture is drawn once, generic over the backend.

/// A drawing fault before it is tied to a file name.
enum Fault {
    Data(String),
    Draw(String),
}

impl Fault {
    fn at(self, path: &Path) -> PlotError {
        match self {
            Fault::Data(detail) => PlotError::Data {
                path: path.into(),
                detail,
            },
            Fault::Draw(message) => PlotError::Draw {
                path: path.into(),
                message,
            },
        }
    }
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for Fault {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Fault::Draw(e.to_string())
    }
}

/// A picture that can be drawn on any plotters backend.
trait Picture {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Fault>;
}

fn to_file(
    picture: &impl Picture,
    format: Format,
    path: &Path,
    size: (u32, u32),
) -> Result<(), PlotError> {
    ensure_font(path)?;
    let drawn = match format {
        Format::Png => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            picture.draw(&root).and_then(|()| Ok(root.present()?))
        }
        Format::Svg => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            picture.draw(&root).and_then(|()| Ok(root.present()?))
        }
    };
    drawn.map_err(|f| f.at(path))
}

fn to_rgb(picture: &impl Picture, (width, height): (u32, u32)) -> Result<Vec<u8>, PlotError> {
    let path = Path::new(BUFFER_NAME);
    ensure_font(path)?;
    if width > MAX_SIDE_PX || height > MAX_SIDE_PX {
        return Err(Fault::Data(format!("{width}x{height} pixels is too large")).at(path));
    }
    let mut buf = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        picture
            .draw(&root)
            .and_then(|()| Ok(root.present()?))
            .map_err(|f| f.at(path))?;
    }
    Ok(buf)
}

/// plotters' `ab_glyph` text has no system fonts to fall back on (CI machines have none):
/// every text style here asks for "sans-serif", registered once from the embedded Noto Sans.
pub(super) fn ensure_font(path: &Path) -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        register_font("sans-serif", FontStyle::Normal, ttf_noto_sans::REGULAR).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font { path: path.into() })
    }
}

pub(super) fn text(size: f64) -> TextStyle<'static> {
    TextStyle::from(FontDesc::new(
        FontFamily::SansSerif,
        size,
        FontStyle::Normal,
    ))
    .color(&BLACK)
}

// ---------------------------------------------------------------------------------------
// Heatmaps and domain maps

/// Cells of a map: per x value and per y value the span its cell covers, and the axis ranges.
struct MapGrid {
    x_cells: Vec<(f64, f64)>,
    y_cells: Vec<(f64, f64)>,
    x_range: Range<f64>,
    y_range: Range<f64>,
}

impl MapGrid {
    fn new<T>(x: &[f64], y: &[f64], rows: &[Vec<T>]) -> Result<MapGrid, Fault> {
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
    fn cells(&self) -> impl Iterator<Item = ((f64, f64), (f64, f64), usize, usize)> + '_ {
        self.y_cells.iter().enumerate().flat_map(move |(iy, ys)| {
            self.x_cells
                .iter()
                .enumerate()
                .map(move |(ix, xs)| (*xs, *ys, iy, ix))
        })
    }
}

fn check_shape<T>(x: &[f64], y: &[f64], rows: &[Vec<T>]) -> Result<(), Fault> {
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
fn cell_spans(values: &[f64]) -> Vec<(f64, f64)> {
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

fn span_range(spans: &[(f64, f64)]) -> Range<f64> {
    let lo = spans.iter().map(|s| s.0).fold(f64::INFINITY, f64::min);
    let hi = spans.iter().map(|s| s.1).fold(f64::NEG_INFINITY, f64::max);
    lo..hi
}

/// The range the colour bar spans: the finite values' extent; all equal -> [v-1, v+1];
/// none finite (or a span too large for f64) -> [0, 1].
fn colour_range(z: &[Vec<f64>]) -> (f64, f64) {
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
fn viridis(t: f64) -> RGBColor {
    ViridisRGB::get_color(if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.5
    })
}

// ---------------------------------------------------------------------------------------
// Ticks: chosen here rather than by plotters, so that labels never collide and never print
// "3500000000.0".

/// Tick positions (in drawn coordinates) and their labels along one axis.
#[derive(Debug, Clone, PartialEq)]
struct Ticks {
    at: Vec<f64>,
    labels: Vec<String>,
}

/// Steps 1, 2, 5 x 10^k, from fine to coarse, around a range of width `span`.
fn nice_steps(span: f64) -> Vec<f64> {
    let k0 = span.log10().floor() as i32 - 3;
    (k0..k0 + 6)
        .flat_map(|k| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(k)))
        .collect()
}

/// A number at the precision a tick step asks for: "0.25", "40", "3.5e9", "2e-5", never
/// "-0" or "3500000000.0".
fn tick_text(v: f64, step: f64) -> String {
    if v.abs() < step * 1e-6 {
        return "0".into();
    }
    let k = step.log10().floor() as i32;
    let magnitude = v.abs().log10().floor() as i32;
    if magnitude >= 5 || magnitude <= -4 {
        let digits = (magnitude - k).clamp(0, 6) as usize;
        let s = format!("{v:.digits$e}");
        // "3.50e9" -> "3.5e9"
        match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
            }
            _ => s,
        }
    } else {
        let decimals = (-k).max(0) as usize;
        format!("{v:.decimals$}")
    }
}

/// A positive value at three significant digits, as an axis of log10 values labels it.
fn log_tick_text(log10_value: f64) -> String {
    let v = 10f64.powf(log10_value);
    let magnitude = v.log10().floor() as i32;
    let step = 10f64.powi(magnitude - 2);
    let rounded = (v / step).round() * step;
    trim_decimals(&tick_text(rounded, step))
}

/// "0.250" -> "0.25", "2.0e10" -> "2e10", "40" stays.
fn trim_decimals(s: &str) -> String {
    let (m, e) = match s.split_once('e') {
        Some((m, e)) => (m, Some(e)),
        None => (s, None),
    };
    let m = if m.contains('.') {
        m.trim_end_matches('0').trim_end_matches('.')
    } else {
        m
    };
    match e {
        Some(e) => format!("{m}e{e}"),
        None => m.to_string(),
    }
}

/// Linear ticks over `lo..hi` with the finest 1-2-5 step that leaves at most `max` ticks.
fn linear_ticks(lo: f64, hi: f64, max: usize) -> Ticks {
    let span = hi - lo;
    if !(span > 0.0 && span.is_finite()) {
        return Ticks {
            at: vec![lo],
            labels: vec![tick_text(lo, lo.abs().max(1.0))],
        };
    }
    for step in nice_steps(span) {
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        if last - first < max as i64 {
            let at: Vec<f64> = (first..=last).map(|i| i as f64 * step).collect();
            let labels = at.iter().map(|v| tick_text(*v, step)).collect();
            return Ticks { at, labels };
        }
    }
    Ticks {
        at: vec![lo, hi],
        labels: vec![tick_text(lo, span), tick_text(hi, span)],
    }
}

/// Ticks of an axis drawn in log10 over `lo..hi`: every decade (or every 2nd, 5th, ...), with
/// 2 and 5 in between when few decades fit; labels are the values themselves.
fn log_ticks(lo: f64, hi: f64, max: usize) -> Ticks {
    let label = |at: Vec<f64>| Ticks {
        labels: at.iter().map(|v| log_tick_text(*v)).collect(),
        at,
    };
    let decades: Vec<f64> = ((lo.ceil() as i64)..=(hi.floor() as i64))
        .map(|k| k as f64)
        .collect();
    let with_between: Vec<f64> = ((lo.floor() as i64)..=(hi.ceil() as i64))
        .flat_map(|k| [1.0f64, 2.0, 5.0].map(|m| k as f64 + m.log10()))
        .filter(|v| *v >= lo - 1e-9 && *v <= hi + 1e-9)
        .collect();
    if with_between.len() <= max && decades.len() < 3 && with_between.len() >= 2 {
        return label(with_between);
    }
    if decades.len() >= 2 {
        for every in [1, 2, 5, 10, 20, 50] {
            let picked: Vec<f64> = decades
                .iter()
                .copied()
                .filter(|k| (*k as i64).rem_euclid(every) == 0)
                .collect();
            if picked.len() <= max && !picked.is_empty() {
                return label(picked);
            }
        }
    }
    // Less than a decade: linear ticks in log space, labelled with their values.
    let lin = linear_ticks(lo, hi, max);
    label(lin.at)
}

/// The ticks of one axis whose labels, in `style`, fit `pixels` without touching: as many as
/// fit, at most 12.
fn fitted_ticks<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    range: &Range<f64>,
    log: bool,
    pixels: i32,
    vertical: bool,
) -> Result<Ticks, Fault> {
    let style = text(TICK_FONT);
    let mut max = 12;
    loop {
        let ticks = if log {
            log_ticks(range.start, range.end, max)
        } else {
            linear_ticks(range.start, range.end, max)
        };
        if max <= 2 {
            return Ok(ticks);
        }
        let span = range.end - range.start;
        let px = |v: f64| (v - range.start) / span * pixels as f64;
        let mut sizes = vec![];
        for l in &ticks.labels {
            let (w, h) = area.estimate_text_size(l, &style)?;
            sizes.push(if vertical { h as f64 } else { w as f64 });
        }
        let fits = ticks.at.windows(2).zip(sizes.windows(2)).all(|(a, s)| {
            let gap = if vertical { 10.0 } else { 16.0 };
            px(a[1]) - px(a[0]) >= (s[0] + s[1]) / 2.0 + gap
        });
        if fits {
            return Ok(ticks);
        }
        max -= 1;
    }
}

/// Label of a drawn-coordinate value `v` from the ticks (the key points are exactly these).
fn label_of(ticks: &Ticks, v: f64) -> String {
    ticks
        .at
        .iter()
        .position(|a| (a - v).abs() <= 1e-9 * (1.0 + a.abs()))
        .map(|i| ticks.labels[i].clone())
        .unwrap_or_default()
}

/// An f64 axis whose ticks are exactly the given positions, so that [`fitted_ticks`] decides
/// them (plotters' own choice can collide). Labels come from a formatter, never from `Debug`.
struct TickedAxis {
    inner: RangedCoordf64,
    ticks: Vec<f64>,
}

fn ticked(range: &Range<f64>, ticks: &Ticks) -> TickedAxis {
    TickedAxis {
        inner: range.clone().into(),
        ticks: ticks.at.clone(),
    }
}

impl Ranged for TickedAxis {
    type ValueType = f64;
    type FormatOption = DefaultFormatting;

    fn range(&self) -> Range<f64> {
        self.inner.range()
    }

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        self.ticks.clone()
    }
}

type MapCoord = TickedAxis;
type MapChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<MapCoord, MapCoord>>;

/// What a legend entry shows beside its label.
#[derive(Debug, Clone, Copy)]
enum Swatch {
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
struct LegendEntry {
    label: String,
    swatch: Swatch,
}

/// Every distinct curve label once, in order of appearance, with its dash pattern.
fn curve_styles(curves: &[Curve]) -> Vec<(&str, Option<(u32, u32)>)> {
    let mut out: Vec<(&str, Option<(u32, u32)>)> = vec![];
    for c in curves {
        if !out.iter().any(|(l, _)| *l == c.label) {
            let dash = curve_dash(out.len());
            out.push((&c.label, dash));
        }
    }
    out
}

fn curve_legend(curves: &[Curve]) -> Vec<LegendEntry> {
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
fn map_frame<'a, DB: DrawingBackend>(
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

fn draw_title<DB: DrawingBackend>(top: &DrawingArea<DB, Shift>, title: &str) -> Result<(), Fault> {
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
fn curve_dash(i: usize) -> Option<(u32, u32)> {
    [None, Some((14, 7)), Some((4, 5))][i % 3]
}

/// Thick black lines on a white halo read on dark and light cells alike.
fn draw_curves<DB: DrawingBackend>(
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
fn legend_layout<DB: DrawingBackend>(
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
fn draw_legend<DB: DrawingBackend>(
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

/// Consecutive finite points of a polyline; a non-finite point breaks it.
fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|(a, b)| !(a.is_finite() && b.is_finite()))
        .filter(|run| run.len() > 1)
        .map(<[_]>::to_vec)
        .collect()
}

/// A log axis needs positive values; anything else is a data fault naming the axis.
fn check_log(axis: &Axis) -> Result<(), Fault> {
    if axis.log {
        if let Some(v) = axis.values.iter().find(|v| v.is_nan() || **v <= 0.0) {
            return Err(Fault::Data(format!(
                "axis `{}` is log-scaled but has the value {v}",
                axis.label
            )));
        }
    }
    Ok(())
}

struct HeatmapPicture<'a> {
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

/// The legend entry of the hatching on maps.
fn validity_entry(ratio: Option<f64>) -> LegendEntry {
    LegendEntry {
        label: validity_label(ratio),
        swatch: Swatch::Hatch {
            background: WHITE,
            colour: HATCH_ON_LIGHT,
            lines: 2,
        },
    }
}

/// The colour bar in the right band, as tall as the cells, ticks on its right, label beside.
fn draw_colour_bar<DB: DrawingBackend>(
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

struct DomainPicture<'a> {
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

fn check_labels<'a>(cells: impl Iterator<Item = &'a MapCell>) -> Result<(), Fault> {
    for c in cells {
        if let MapCell::Domain(l) = c {
            if *l as usize >= DOMAINS.len() {
                return Err(Fault::Data(format!(
                    "domain label {l}: only 0 (rigid), 1 (semi-elastic), 2 (flexible)"
                )));
            }
        }
    }
    Ok(())
}

/// Split `label` into lines no wider than `width` px in `style`.
fn wrap<DB: DrawingBackend>(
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

// ---------------------------------------------------------------------------------------
// One-axis profiles

const PROFILE_LEFT: i32 = 100;
const PROFILE_RIGHT: i32 = 30;
const PROFILE_CAPTION: i32 = 40;
const PROFILE_BOTTOM: i32 = 62;
const BAND_COLOUR: RGBColor = RGBColor(60, 60, 60);

/// `c` at `alpha` over white, as an opaque colour: the background of a point's domain.
fn tint(c: RGBColor, alpha: f64) -> RGBColor {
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

struct ProfilePicture<'a> {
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

// ---------------------------------------------------------------------------------------
// The single-point panel figure

struct PanelPicture<'a> {
    series: &'a [PanelSeries],
    title: &'a str,
}

/// One line of a panel; `label` None shares the legend entry of an earlier line.
struct Line {
    label: Option<String>,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
    dashed: bool,
}

fn timeline(t: &[f64], v: &[f64], scale: f64) -> Vec<(f64, f64)> {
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
fn padded_range(values: impl Iterator<Item = f64>, pad: f64) -> Range<f64> {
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

fn draw_panel<DB: DrawingBackend>(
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
