//! A link's cross-section by its dimensions (a rectangle, a round tube) and the `I`, area and
//! outer-fibre distance that follow from them; it knows nothing of beams or of how they bend.

use serde::{Deserialize, Serialize};

use super::{inconsistent, invalid, positive, ConfigError, KeyPath};

/// The shape of a link's cross-section.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SectionShape {
    /// A solid rectangle, `width` across the plane of motion, `thickness` in it (the
    /// direction the link bends in).
    Rectangle,
    /// A round tube of `outer_diameter` and `wall` (a solid rod: `wall = outer_diameter / 2`).
    Tube,
}

/// `section = { shape = "rectangle", width = .., thickness = .. }` or `{ shape = "tube",
/// outer_diameter = .., wall = .. }`, all in m: the `I`, `area` and `outer_fibre` of a link.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SectionConfig {
    pub shape: SectionShape,
    /// Rectangle: m, across the plane of motion, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
    /// Rectangle: m, in the plane of motion (the bending direction), > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thickness: Option<f64>,
    /// Tube: m, > 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outer_diameter: Option<f64>,
    /// Tube: m, wall thickness, > 0 and at most `outer_diameter / 2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall: Option<f64>,
}

impl SectionConfig {
    /// The dimensions this shape takes, with what each is.
    fn keys(shape: SectionShape) -> [(&'static str, &'static str); 2] {
        match shape {
            SectionShape::Rectangle => [
                ("width", "across the plane of motion, m"),
                ("thickness", "in the plane of motion, m"),
            ],
            SectionShape::Tube => [("outer_diameter", "m"), ("wall", "wall thickness, m")],
        }
    }

    fn dimension(&self, key: &str) -> Option<f64> {
        match key {
            "width" => self.width,
            "thickness" => self.thickness,
            "outer_diameter" => self.outer_diameter,
            "wall" => self.wall,
            _ => None,
        }
    }

    /// Rectangle `(width, thickness)`, tube `(outer_diameter, inner diameter)`; NaN where a
    /// dimension is missing (validation refuses that).
    fn pair(&self) -> (f64, f64) {
        let nan = f64::NAN;
        match self.shape {
            SectionShape::Rectangle => (self.width.unwrap_or(nan), self.thickness.unwrap_or(nan)),
            SectionShape::Tube => {
                let d = self.outer_diameter.unwrap_or(nan);
                (d, d - 2.0 * self.wall.unwrap_or(nan))
            }
        }
    }

    /// m^4, about the axis across the plane of motion: `b h^3 / 12`, `pi (D^4 - d^4) / 64`.
    pub fn second_moment(&self) -> f64 {
        let (a, b) = self.pair();
        match self.shape {
            SectionShape::Rectangle => a * b.powi(3) / 12.0,
            SectionShape::Tube => std::f64::consts::PI * (a.powi(4) - b.powi(4)) / 64.0,
        }
    }

    /// m^2: `b h`, `pi (D^2 - d^2) / 4`.
    pub fn area(&self) -> f64 {
        let (a, b) = self.pair();
        match self.shape {
            SectionShape::Rectangle => a * b,
            SectionShape::Tube => std::f64::consts::PI * (a * a - b * b) / 4.0,
        }
    }

    /// m, from the neutral axis to the outermost fibre: `h / 2`, `D / 2`.
    pub fn outer_fibre(&self) -> f64 {
        match self.shape {
            SectionShape::Rectangle => self.pair().1 / 2.0,
            SectionShape::Tube => self.pair().0 / 2.0,
        }
    }
}

/// A section's shape has exactly its two dimensions, each > 0; a tube's wall is at most half its
/// diameter; and the `I` and area they give are finite and > 0.
pub(super) fn validate_section(at: &KeyPath, section: &SectionConfig) -> Result<(), ConfigError> {
    let (shape, other) = match section.shape {
        SectionShape::Rectangle => ("rectangle", "tube"),
        SectionShape::Tube => ("tube", "rectangle"),
    };
    let wanted = SectionConfig::keys(section.shape);
    let listed = format!("`{}` and `{}`", wanted[0].0, wanted[1].0);
    for key in ["width", "thickness", "outer_diameter", "wall"] {
        if section.dimension(key).is_some() && !wanted.iter().any(|(k, _)| *k == key) {
            return Err(inconsistent(
                at.key(key),
                format!(
                    "shape = \"{shape}\" takes {listed}; `{key}` belongs to shape = \"{other}\""
                ),
            ));
        }
    }
    for (key, what) in wanted {
        let Some(value) = section.dimension(key) else {
            return Err(inconsistent(
                at.clone(),
                format!("shape = \"{shape}\" needs {listed} (m); `{key}` is missing"),
            ));
        };
        positive(at.key(key), value, what)?;
    }
    if let (SectionShape::Tube, Some(d), Some(wall)) =
        (section.shape, section.outer_diameter, section.wall)
    {
        if wall > d / 2.0 {
            return Err(invalid(
                at.key("wall"),
                wall,
                format!(
                    "must be at most outer_diameter / 2 = {} (a solid rod)",
                    d / 2.0
                ),
            ));
        }
    }
    positive(
        at.clone(),
        section.second_moment(),
        "the area moment of inertia the section gives, m^4",
    )?;
    positive(
        at.clone(),
        section.area(),
        "the cross-section area the section gives, m^2",
    )
}
