//! Pictures and pivot tables of sweep results: heatmaps ([`heatmap`]), speed-domain maps
//! ([`domain_map`]), one-axis profiles ([`profile`]) and single-point panels ([`panels`]), on a
//! shared chart frame ([`frame`], [`ticks`]). It knows nothing of simulations, only numbers, names
//! and labels; text is embedded Noto Sans.

mod domain_map;
mod frame;
mod heatmap;
mod panels;
mod profile;
mod ticks;

pub use domain_map::{draw_domain_map, render_domain_map_rgb, DomainMap};
pub use frame::{hatch_colour, map_plot_area, profile_hatch_colour, Curve, HATCH_SPACING};
pub use heatmap::{draw_heatmap, render_heatmap_rgb, write_pivot_csv, Heatmap};
pub use panels::{draw_panels, PanelSeries, PANEL_SIZE};
pub use profile::{
    draw_profile, profile_background, profile_plot_area, profile_size, render_profile_rgb, Profile,
    ProfilePanel, PROFILE_WIDTH,
};

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::register_font;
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

/// Name of the buffer in errors of the `render_*_rgb` functions, which write no file.
const BUFFER_NAME: &str = "<rgb buffer>";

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
