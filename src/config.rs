//! The TOML schema of a study, `--set` dotted-path overrides, and validation whose errors name file, line and key.
//! It checks ranges and presence of values; it knows nothing of how the physics uses them.
//!
//! # Loading
//!
//! [`Config::load`] reads a file, applies `--set` overrides to the parsed document, deserializes
//! it into [`Config`] and validates it. The sweep engine does the same per grid point with
//! [`apply_set`] (or [`set_value`]) on a parsed [`toml::Table`] and [`from_table`].
//!
//! # `--set` paths
//!
//! `path=value`, where `path` is a list of keys separated by `.`, with array entries addressed by
//! their index from 0: `arm.links.1.E=1e12`, `trajectory.q_end.1=1.0`, `simulation.dt=auto`.
//! The value is read as a TOML value (`1e-5`, `true`, `[1, 2]`, `"rk4"`); anything that is not a
//! TOML value and does not start with `[`, `{`, `"` or `'` is taken as a bare string, so
//! `simulation.integrator=rk4` works. A missing key of a table is inserted (missing intermediate
//! tables are created), so a misspelt key is reported by deserialization like one in the file.
//! An index past the end of an array, or a path through a scalar, is an error. A key written
//! quoted with dots in it (`"trajectory.t_f" = {..}` under `[grid]`) is one key: where a table
//! has no key equal to the next segment, the longest run of the next segments that, joined with
//! `.`, is a key of that table is followed instead (`grid.trajectory.t_f.from=0.5`).
//!
//! # Two ways to say one thing
//!
//! A link gives `I` and `area` (and optionally `outer_fibre`), or a `section` by its dimensions
//! ([`SectionConfig`]), from which the three follow; the payload is `payload_ratio` or
//! `payload_mass`. Giving both ways is a [`ConfigError::Conflict`], which names both keys, each
//! with its line or `--set`. Consumers read a link's values through [`LinkConfig::resolved_i`],
//! [`LinkConfig::resolved_area`] and [`LinkConfig::resolved_outer_fibre`].
//!
//! # Integers where numbers are expected
//!
//! A TOML integer (`E = 200000000000`, `kf = 0`) is accepted wherever the schema has an `f64`:
//! serde's `f64` accepts integers, and toml hands them over as integers, so no coercion pass is
//! needed (tests cover both the file and `--set`). The reverse is refused: `elements = 4.0` is a
//! type error, since a count must be a whole number.
//!
//! # Where errors point
//!
//! Syntax errors carry the line and column of the parser. Deserialization errors (unknown key,
//! wrong type, missing key, unknown variant) and validation errors carry the key path
//! (`arm.links[1].E`); [`Config::from_toml_str`] then maps that path to its line in the file, or to
//! the `--set` argument that last wrote it. Unknown keys and variants come with a "did you mean"
//! from the names the schema allows.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserializer, SeqAccess, Unexpected, Visitor};
use serde::{Deserialize, Serialize};
use toml::de::{DeTable, DeValue};
use toml::{Spanned, Table, Value};

mod section;
use section::validate_section;
pub use section::{SectionConfig, SectionShape};

/// Most keys in a `--set` or grid path.
pub const MAX_SET_DEPTH: usize = 16;
/// Most links an arm may have.
pub const MAX_LINKS: usize = 4;
/// Most beam elements per flexible link.
pub const MAX_ELEMENTS: usize = 32;
/// The metrics the speed-domain rule may compare, see `[metrics] domain_metric`.
pub const DOMAIN_METRICS: &[&str] = &["err_pct", "err_max", "tip_err_max"];

// ---------------------------------------------------------------------------------------------
// Schema
// ---------------------------------------------------------------------------------------------

/// One study: the arm, its reference motion, how it is driven, how it is simulated and judged.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub arm: ArmConfig,
    pub trajectory: TrajectoryConfig,
    #[serde(default)]
    pub actuation: ActuationConfig,
    #[serde(default)]
    pub simulation: SimulationConfig,
    #[serde(default)]
    pub metrics: MetricsConfig,
    /// Sweep axes, read by the sweep engine; not validated here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<Table>,
    /// Output options, read by the output writers; not validated here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output: Option<Table>,
    /// Directory of the config file; relative paths (the table trajectory's `file`) start here.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// The chain: links from the base outwards, one joint at the root of each link.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// m/s^2, gravity along -y; 0 for a horizontal arm.
    #[serde(default = "default_g")]
    pub g: f64,
    /// Payload point mass at the last tip, as a ratio to the mass of the last link; >= 0.
    /// At most one of `payload_ratio` and `payload_mass`; neither: no payload.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_ratio: Option<f64>,
    /// kg, >= 0: the payload point mass itself (instead of `payload_ratio`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_mass: Option<f64>,
    /// kg m^2, rotary inertia of the payload; >= 0.
    #[serde(default)]
    pub payload_inertia: f64,
    /// Geometric (centrifugal) stiffening from foreshortening, on or off.
    #[serde(default = "default_true")]
    pub foreshortening: bool,
    /// 1 to [`MAX_LINKS`] links, from the base.
    pub links: Vec<LinkConfig>,
    /// One joint per link, same order.
    pub joints: Vec<JointConfig>,
}

/// One link: a uniform beam (used as a rigid body in a rigid model).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// m, > 0.
    pub length: f64,
    /// Young's modulus, N/m^2, > 0.
    #[serde(rename = "E")]
    pub e_modulus: f64,
    /// Area moment of inertia for bending in the plane of motion, m^4, > 0. Given with `area`,
    /// or left out where `section` gives both ([`LinkConfig::resolved_i`]).
    #[serde(rename = "I", default, skip_serializing_if = "Option::is_none")]
    pub i_area: Option<f64>,
    /// Density, kg/m^3, > 0.
    pub rho: f64,
    /// Cross-section area, m^2, > 0; or left out where `section` gives it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub area: Option<f64>,
    /// Beam elements when flexible, 1 to [`MAX_ELEMENTS`].
    #[serde(default = "default_elements")]
    pub elements: usize,
    /// Modal reduction to this many modes, 1 to `2 * elements`; `None` keeps all nodal DOFs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modes: Option<usize>,
    /// Structural damping ratio of the first mode, 0 <= zeta < 1.
    #[serde(default)]
    pub zeta: f64,
    /// m, > 0, outer-fibre distance for the bending stress; `None` leaves the default to the physics.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outer_fibre: Option<f64>,
    /// Pa, > 0; `None`: no yield check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yield_strength: Option<f64>,
    /// How a flexible link's centreline moves: the floating-frame beam or the geometrically
    /// exact one (docs/physics.md, "Link kinematics: floating or exact").
    #[serde(default)]
    pub kinematics: Kinematics,
    /// The cross-section by its dimensions, instead of `I`, `area` and `outer_fibre`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub section: Option<SectionConfig>,
}

impl LinkConfig {
    /// m^4: the section's `I`, else `I` as given (NaN where neither is; validation refuses that).
    pub fn resolved_i(&self) -> f64 {
        match &self.section {
            Some(section) => section.second_moment(),
            None => self.i_area.unwrap_or(f64::NAN),
        }
    }

    /// m^2: the section's area, else `area` as given (NaN where neither is).
    pub fn resolved_area(&self) -> f64 {
        match &self.section {
            Some(section) => section.area(),
            None => self.area.unwrap_or(f64::NAN),
        }
    }

    /// m: the section's outer-fibre distance, else `outer_fibre` as given (`None`: the physics'
    /// default).
    pub fn resolved_outer_fibre(&self) -> Option<f64> {
        match &self.section {
            Some(section) => Some(section.outer_fibre()),
            None => self.outer_fibre,
        }
    }
}

/// Kinematics of a flexible link.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Kinematics {
    /// Floating frame, transverse deflection `w` with quadratic foreshortening (second order).
    #[default]
    Floating,
    /// Inextensible Euler-Bernoulli centreline, exact in its rotation `theta(s)`.
    Exact,
}

/// One revolute joint and the motor that drives it.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointConfig {
    /// N m/rad, >= 0, joint spring.
    #[serde(default)]
    pub kf: f64,
    /// N m s/rad, >= 0, viscous joint friction.
    #[serde(default)]
    pub friction: f64,
    /// kg, >= 0, point mass of this joint's motor at the tip of the previous link (no effect on joint 1).
    #[serde(default)]
    pub motor_mass: f64,
    /// kg m^2, >= 0, rotary inertia of that motor's housing at the tip of the previous link.
    #[serde(default)]
    pub motor_inertia: f64,
    /// kg m^2, >= 0, rotor and gearing reflected to the joint, turning with the link's base.
    #[serde(default)]
    pub hub_inertia: f64,
}

/// Shape of the reference motion.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    #[default]
    Trapezoidal,
    Quintic,
    /// Samples read from a CSV file.
    Table,
}

/// A value shared by all joints, or one per joint.
#[derive(Debug, Clone, Serialize, PartialEq)]
#[serde(untagged)]
pub enum OneOrMany {
    One(f64),
    Many(Vec<f64>),
}

impl OneOrMany {
    /// The values as written.
    pub fn to_vec(&self) -> Vec<f64> {
        match self {
            OneOrMany::One(v) => vec![*v],
            OneOrMany::Many(v) => v.clone(),
        }
    }

    /// One value per joint: a single value is repeated `n` times; `None` if the count is neither 1 nor `n`.
    pub fn per_joint(&self, n: usize) -> Option<Vec<f64>> {
        let values = self.to_vec();
        match values.len() {
            1 => Some(vec![values[0]; n]),
            len if len == n => Some(values),
            _ => None,
        }
    }
}

// Hand-written rather than `untagged`, whose error ("did not match any variant") names nothing.
impl<'de> Deserialize<'de> for OneOrMany {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct OneOrManyVisitor;
        impl<'de> Visitor<'de> for OneOrManyVisitor {
            type Value = OneOrMany;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or an array of numbers")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<OneOrMany, E> {
                Ok(OneOrMany::One(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<OneOrMany, E> {
                Ok(OneOrMany::One(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<OneOrMany, E> {
                Ok(OneOrMany::One(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<OneOrMany, A::Error> {
                let mut values = Vec::new();
                while let Some(v) = seq.next_element::<f64>()? {
                    values.push(v);
                }
                Ok(OneOrMany::Many(values))
            }
        }
        deserializer.deserialize_any(OneOrManyVisitor)
    }
}

/// The reference motion of the joints.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryConfig {
    #[serde(default)]
    pub profile: Profile,
    /// rad, one per joint; required unless `profile = "table"`.
    #[serde(default)]
    pub q_start: Vec<f64>,
    /// rad, one per joint; required unless `profile = "table"`.
    #[serde(default)]
    pub q_end: Vec<f64>,
    /// s, motion time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_f: Option<OneOrMany>,
    /// rad/s, cruise velocity of the trapezoid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vm: Option<OneOrMany>,
    /// s, acceleration (= deceleration) time of the trapezoid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_acc: Option<OneOrMany>,
    /// CSV of the table profile, relative to [`Config::base_dir`]; ignored by the other profiles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
}

/// How the joint torques are produced.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ActuationMode {
    /// The rigid model's inverse-dynamics torques, no feedback.
    #[default]
    OpenLoop,
    /// Those torques plus joint PD feedback with `kp`, `kd`.
    Pd,
    /// The joints follow the reference exactly; the torques are an output.
    Prescribed,
}

/// `[actuation]`.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ActuationConfig {
    #[serde(default)]
    pub mode: ActuationMode,
    /// N m/rad, >= 0, one for all joints or one per joint; required for `pd`, ignored otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp: Option<OneOrMany>,
    /// N m s/rad, >= 0, as `kp`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd: Option<OneOrMany>,
}

/// Time integration method.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum IntegratorKind {
    /// Classical fixed-step Runge-Kutta 4.
    #[default]
    Rk4,
    /// Adaptive Dormand-Prince 5(4).
    #[serde(alias = "dormand_prince")]
    Dopri5,
}

/// The keyword `"auto"` of [`StepSize`].
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum AutoKeyword {
    Auto,
}

/// `dt`: a fixed step in seconds, or `"auto"` (chosen from the highest natural frequency).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
#[serde(untagged)]
pub enum StepSize {
    Fixed(f64),
    Auto(AutoKeyword),
}

impl Default for StepSize {
    fn default() -> Self {
        StepSize::Auto(AutoKeyword::Auto)
    }
}

// Hand-written so that `dt = "fast"` says which values are allowed.
impl<'de> Deserialize<'de> for StepSize {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct StepSizeVisitor;
        impl Visitor<'_> for StepSizeVisitor {
            type Value = StepSize;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a step in seconds (a number > 0) or \"auto\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<StepSize, E> {
                Ok(StepSize::Fixed(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<StepSize, E> {
                Ok(StepSize::Fixed(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<StepSize, E> {
                Ok(StepSize::Fixed(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<StepSize, E> {
                if v == "auto" {
                    Ok(StepSize::Auto(AutoKeyword::Auto))
                } else {
                    Err(E::invalid_value(Unexpected::Str(v), &self))
                }
            }
        }
        deserializer.deserialize_any(StepSizeVisitor)
    }
}

/// The initial elastic state.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum InitialState {
    /// Static equilibrium under gravity with the joints held.
    #[default]
    Static,
    /// All elastic coordinates zero.
    Undeformed,
}

/// `[simulation]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SimulationConfig {
    /// Models to run, one letter per link from the base (`R` rigid, `F` flexible). When the file
    /// does not give them, [`from_table`] uses [`default_models`] for the arm's link count
    /// (`RR`, `RF`, `FF` for two links); the serde default is the two-link set.
    #[serde(default = "default_model_names")]
    pub models: Vec<String>,
    /// s, end of the simulated horizon; `None`: the trajectory's `t_f`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_end: Option<f64>,
    #[serde(default)]
    pub integrator: IntegratorKind,
    #[serde(default)]
    pub dt: StepSize,
    /// `dt = "auto"` picks `dt_safety / omega_max`; 0 < dt_safety < 2.8 (RK4's stability limit).
    #[serde(default = "default_dt_safety")]
    pub dt_safety: f64,
    /// Relative tolerance of the adaptive integrator, > 0.
    #[serde(default = "default_rtol")]
    pub rtol: f64,
    /// Absolute tolerance of the adaptive integrator, > 0.
    #[serde(default = "default_atol")]
    pub atol: f64,
    #[serde(default)]
    pub initial: InitialState,
    /// s, > 0, spacing of the recorded series.
    #[serde(default = "default_sample_dt")]
    pub sample_dt: f64,
    /// Upper bound on integrator steps of one simulation, >= 1.
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        SimulationConfig {
            models: default_model_names(),
            t_end: None,
            integrator: IntegratorKind::default(),
            dt: StepSize::default(),
            dt_safety: default_dt_safety(),
            rtol: default_rtol(),
            atol: default_atol(),
            initial: InitialState::default(),
            sample_dt: default_sample_dt(),
            max_steps: default_max_steps(),
        }
    }
}

/// `[metrics]`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MetricsConfig {
    /// m, > 0, tip band for the settling time.
    #[serde(default = "default_settle_band")]
    pub settle_band: f64,
    /// Metric of the speed-domain rule, one of [`DOMAIN_METRICS`].
    #[serde(default = "default_domain_metric")]
    pub domain_metric: String,
    /// > 0, tolerance of the domain rule in the metric's unit (percent for `err_pct`).
    #[serde(default = "default_eps")]
    pub eps: f64,
    /// The largest tip deflection over link length the model is trusted at (> 0); a run past
    /// it is flagged `beyond_validity` (default 10 %).
    #[serde(default = "default_validity_ratio")]
    pub validity_ratio: f64,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        MetricsConfig {
            settle_band: default_settle_band(),
            domain_metric: default_domain_metric(),
            eps: default_eps(),
            validity_ratio: default_validity_ratio(),
        }
    }
}

fn default_g() -> f64 {
    9.81
}
fn default_true() -> bool {
    true
}
fn default_elements() -> usize {
    4
}
fn default_model_names() -> Vec<String> {
    default_models(2)
}
fn default_dt_safety() -> f64 {
    0.2
}
fn default_rtol() -> f64 {
    1e-8
}
fn default_atol() -> f64 {
    1e-10
}
fn default_sample_dt() -> f64 {
    1e-3
}
fn default_max_steps() -> usize {
    50_000_000
}
fn default_settle_band() -> f64 {
    1e-3
}
fn default_domain_metric() -> String {
    "err_pct".to_string()
}
fn default_eps() -> f64 {
    1.0
}
fn default_validity_ratio() -> f64 {
    0.1
}

/// The paper's model set generalised to `n_links`: all rigid, last link flexible, all flexible
/// (`RR`, `RF`, `FF` for two links; `R`, `F` for one).
pub fn default_models(n_links: usize) -> Vec<String> {
    let n = n_links.max(1);
    let mut models = vec![
        "R".repeat(n),
        format!("{}F", "R".repeat(n - 1)),
        "F".repeat(n),
    ];
    models.dedup();
    models
}

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// One step of a key path: a table key or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PathSeg {
    Key(String),
    Index(usize),
}

/// Where a value sits in the document, displayed as `arm.links[1].E`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct KeyPath(Vec<PathSeg>);

impl KeyPath {
    pub fn root() -> Self {
        KeyPath(Vec::new())
    }
    pub fn segments(&self) -> &[PathSeg] {
        &self.0
    }
    pub fn is_root(&self) -> bool {
        self.0.is_empty()
    }
    fn key(&self, key: &str) -> Self {
        let mut segs = self.0.clone();
        segs.push(PathSeg::Key(key.to_string()));
        KeyPath(segs)
    }
    fn index(&self, index: usize) -> Self {
        let mut segs = self.0.clone();
        segs.push(PathSeg::Index(index));
        KeyPath(segs)
    }
    fn parent(&self) -> Self {
        KeyPath(self.0[..self.0.len().saturating_sub(1)].to_vec())
    }
}

/// Builds a path from literal keys (schema paths never need indices here).
fn kp(keys: &[&str]) -> KeyPath {
    KeyPath(keys.iter().map(|k| PathSeg::Key(k.to_string())).collect())
}

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        if self.0.is_empty() {
            return f.write_str("top level");
        }
        for (i, seg) in self.0.iter().enumerate() {
            match seg {
                PathSeg::Key(k) if i == 0 => write!(f, "{k}")?,
                PathSeg::Key(k) => write!(f, ".{k}")?,
                PathSeg::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// Where the offending value came from. Displays as a message prefix (`case.toml, line 7: `).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Location {
    /// Not known (a document built in memory, see [`from_table`]).
    #[default]
    Unknown,
    /// The file, but no line (a key that the file leaves to its default).
    File { origin: String },
    /// A line of the file, counted from 1.
    Line { origin: String, line: usize },
    /// A `--set path=value` argument.
    Set { arg: String },
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Location::Unknown => Ok(()),
            Location::File { origin } => write!(f, "{origin}: "),
            Location::Line { origin, line } => write!(f, "{origin}, line {line}: "),
            Location::Set { arg } => write!(f, "--set `{arg}`: "),
        }
    }
}

/// Everything that can be wrong with a configuration. Every variant is the user's input.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file `{}`: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{origin}, line {line}, column {column}: TOML syntax error: {message}")]
    Syntax {
        origin: String,
        line: usize,
        column: usize,
        message: String,
    },
    /// A malformed `--set` argument, or a path that cannot be followed.
    #[error("--set `{arg}`: {message}")]
    Set { arg: String, message: String },
    #[error(
        "{location}unknown key `{key}` {}{}",
        in_table(table),
        did_you_mean(key, expected)
    )]
    UnknownKey {
        key: String,
        table: KeyPath,
        /// The keys that table allows.
        expected: Vec<String>,
        location: Location,
    },
    /// Wrong type, missing key or unknown variant, as serde words it.
    #[error("{location}{path}: {message}{}", suggestion.as_ref().map(|s| format!("; did you mean `{s}`?")).unwrap_or_default())]
    Schema {
        path: KeyPath,
        message: String,
        suggestion: Option<String>,
        location: Location,
    },
    /// A value out of its allowed range.
    #[error("{location}{path} = {value}: {rule}")]
    Invalid {
        path: KeyPath,
        value: String,
        rule: String,
        location: Location,
    },
    /// Values that do not fit together (counts, required companions).
    #[error("{location}{path}: {message}")]
    Inconsistent {
        path: KeyPath,
        message: String,
        location: Location,
    },
    /// Two keys that say the same thing in two ways (a `section` and `I`, `payload_ratio` and
    /// `payload_mass`): both are named, each where it was written.
    #[error(
        "{location}{path} and {other}{} are both given: {message}",
        other_at(location, other_location)
    )]
    Conflict {
        path: KeyPath,
        other: KeyPath,
        message: String,
        location: Location,
        /// boxed: the error stays small enough to pass by value
        other_location: Box<Location>,
    },
    /// A model string that [`parse_model`] refuses.
    #[error("{message}")]
    Model { model: String, message: String },
}

/// Where the second key of a [`ConfigError::Conflict`] was written, as a short aside:
/// ` (line 12)` in the same file, ` (--set `path=value`)`.
fn other_at(primary: &Location, other: &Location) -> String {
    match (primary, other) {
        (
            Location::Line { origin: a, .. } | Location::File { origin: a },
            Location::Line { origin, line },
        ) if a == origin => {
            format!(" (line {line})")
        }
        (_, Location::Line { origin, line }) => format!(" ({origin}, line {line})"),
        (_, Location::Set { arg }) => format!(" (--set `{arg}`)"),
        _ => String::new(),
    }
}

fn in_table(table: &KeyPath) -> String {
    if table.is_root() {
        "at the top level".to_string()
    } else {
        format!("in `{table}`")
    }
}

fn did_you_mean(key: &str, expected: &[String]) -> String {
    match closest(key, expected.iter().map(String::as_str)) {
        Some(s) => format!("; did you mean `{s}`?"),
        None if expected.is_empty() => "; this table takes no keys".to_string(),
        None => format!(
            "; allowed: {}",
            expected
                .iter()
                .map(|e| format!("`{e}`"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The candidate most like `word` (case-insensitive Jaro-Winkler), if it is alike enough.
fn closest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let word = word.to_lowercase();
    candidates
        .into_iter()
        .map(|c| (strsim::jaro_winkler(&word, &c.to_lowercase()), c))
        .filter(|(score, _)| *score >= 0.8)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}

impl ConfigError {
    /// Whether the user's input is at fault (exit code "bad input"); true for every variant,
    /// including a config file that cannot be read.
    pub fn is_bad_input(&self) -> bool {
        match self {
            ConfigError::Io { .. }
            | ConfigError::Syntax { .. }
            | ConfigError::Set { .. }
            | ConfigError::UnknownKey { .. }
            | ConfigError::Schema { .. }
            | ConfigError::Invalid { .. }
            | ConfigError::Inconsistent { .. }
            | ConfigError::Conflict { .. }
            | ConfigError::Model { .. } => true,
        }
    }

    /// The key path the error is about, where it has one.
    pub fn path(&self) -> Option<KeyPath> {
        match self {
            ConfigError::UnknownKey { key, table, .. } => Some(table.key(key)),
            ConfigError::Schema { path, .. }
            | ConfigError::Invalid { path, .. }
            | ConfigError::Inconsistent { path, .. }
            | ConfigError::Conflict { path, .. } => Some(path.clone()),
            _ => None,
        }
    }

    fn location_mut(&mut self) -> Option<&mut Location> {
        match self {
            ConfigError::UnknownKey { location, .. }
            | ConfigError::Schema { location, .. }
            | ConfigError::Invalid { location, .. }
            | ConfigError::Inconsistent { location, .. }
            | ConfigError::Conflict { location, .. } => Some(location),
            _ => None,
        }
    }
}

fn invalid(path: KeyPath, value: impl fmt::Display, rule: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        path,
        value: value.to_string(),
        rule: rule.into(),
        location: Location::Unknown,
    }
}

fn inconsistent(path: KeyPath, message: impl Into<String>) -> ConfigError {
    ConfigError::Inconsistent {
        path,
        message: message.into(),
        location: Location::Unknown,
    }
}

fn conflict(path: KeyPath, other: KeyPath, message: impl Into<String>) -> ConfigError {
    ConfigError::Conflict {
        path,
        other,
        message: message.into(),
        location: Location::Unknown,
        other_location: Box::new(Location::Unknown),
    }
}

// ---------------------------------------------------------------------------------------------
// Loading
// ---------------------------------------------------------------------------------------------

/// A study file's text and the folder its relative paths start from.
pub fn read_study(path: &Path) -> Result<(String, PathBuf), ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let base_dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.to_path_buf(),
        _ => PathBuf::from("."),
    };
    Ok((text, base_dir))
}

impl Config {
    /// Read, apply overrides, deserialize, validate. `sets` are ("dotted.path", "value") pairs,
    /// applied in order. Relative paths in the file are taken from the file's directory.
    pub fn load(path: &Path, sets: &[(String, String)]) -> Result<Config, ConfigError> {
        let (text, base_dir) = read_study(path)?;
        Config::from_toml_str(&text, &path.display().to_string(), &base_dir, sets)
    }

    /// As [`Config::load`] on text already read; `origin` names the file in messages.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        base_dir: &Path,
        sets: &[(String, String)],
    ) -> Result<Config, ConfigError> {
        let spanned = DeTable::parse(text).map_err(|e| syntax_error(text, origin, &e))?;
        let mut doc: Table = text.parse().map_err(|e| syntax_error(text, origin, &e))?;
        for (path, value) in sets {
            apply_set(&mut doc, path, value)?;
        }
        from_table(doc, base_dir).map_err(|mut err| {
            let source = Source {
                origin,
                text,
                table: &spanned,
                sets,
            };
            if let (Some(path), Some(location)) = (err.path(), err.location_mut()) {
                *location = source.locate(&path);
            }
            if let ConfigError::Conflict {
                other,
                other_location,
                ..
            } = &mut err
            {
                **other_location = source.locate(other);
            }
            err
        })
    }

    /// Number of links of the arm.
    pub fn n_links(&self) -> usize {
        self.arm.links.len()
    }

    /// The table trajectory's CSV, resolved against [`Config::base_dir`].
    pub fn trajectory_file(&self) -> Option<PathBuf> {
        self.trajectory.file.as_ref().map(|f| self.base_dir.join(f))
    }

    /// What is allowed but is likely not what was meant, one message each (for `warning:` lines):
    /// a table trajectory whose reference starts moving while the arm starts at rest. A table
    /// that cannot be read gives no warning here (its error comes where the trajectory is built).
    pub fn warnings(&self) -> Vec<String> {
        use crate::trajectory::{sig, Trajectory};
        let mut out = Vec::new();
        let Some(file) = self
            .trajectory_file()
            .filter(|_| self.trajectory.profile == Profile::Table)
        else {
            return out;
        };
        let Some(start) = Trajectory::from_table_csv(&file)
            .ok()
            .and_then(|t| t.table_start())
        else {
            return out;
        };
        // Far from rest: more than a thousandth of the joint's mean speed over the table.
        let moving: Vec<usize> = (0..start.qd.len())
            .filter(|&j| start.qd[j].abs() > 1e-3 * start.mean_speed[j])
            .collect();
        if moving.is_empty() {
            return out;
        }
        let n = start.qd.len();
        let speeds = moving
            .iter()
            .map(|&j| format!("{} rad/s at joint {}", sig(start.qd[j]), j + 1))
            .collect::<Vec<_>>()
            .join(", ");
        let cure = if start.qd_given {
            "for a move from rest, give qd_j = 0 in its first row".to_string()
        } else if n == 1 {
            "for a move from rest, add a column qd_1 (rad/s) with 0 in the first row (the table is \
             then a cubic Hermite through q and qd)"
                .to_string()
        } else {
            format!(
                "for a move from rest, add columns qd_1..qd_{n} (rad/s) with 0 in the first row \
                 (the table is then a cubic Hermite through q and qd)"
            )
        };
        let written = self.trajectory.file.as_deref().unwrap_or(&file);
        out.push(format!(
            "trajectory.file `{}`{} starts at t = {} s with {speeds} while the arm starts at rest, \
             so every model starts behind the reference; {cure}",
            written.display(),
            if start.qd_given {
                ""
            } else {
                " gives positions only: its spline"
            },
            sig(start.t_0),
        ));
        out
    }

    /// Check ranges, counts and required companions. Errors carry the key path but no location
    /// ([`Config::from_toml_str`] adds it).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_arm()?;
        self.validate_trajectory()?;
        self.validate_actuation()?;
        self.validate_simulation()?;
        self.validate_metrics()
    }

    fn validate_arm(&self) -> Result<(), ConfigError> {
        let arm = &self.arm;
        non_negative(
            kp(&["arm", "g"]),
            arm.g,
            "gravity, m/s^2; 0 for a horizontal arm",
        )?;
        if arm.payload_ratio.is_some() && arm.payload_mass.is_some() {
            return Err(conflict(
                kp(&["arm", "payload_mass"]),
                kp(&["arm", "payload_ratio"]),
                "give the payload as `payload_mass` (kg) or as `payload_ratio` (a multiple of \
                 the last link's mass), not both",
            ));
        }
        if let Some(ratio) = arm.payload_ratio {
            non_negative(
                kp(&["arm", "payload_ratio"]),
                ratio,
                "payload mass / mass of the last link",
            )?;
        }
        if let Some(mass) = arm.payload_mass {
            non_negative(kp(&["arm", "payload_mass"]), mass, "payload mass, kg")?;
        }
        non_negative(
            kp(&["arm", "payload_inertia"]),
            arm.payload_inertia,
            "payload rotary inertia, kg m^2",
        )?;
        let n = arm.links.len();
        if n == 0 {
            return Err(inconsistent(
                kp(&["arm", "links"]),
                "the arm has no links; give 1 to 4 [[arm.links]] tables",
            ));
        }
        if n > MAX_LINKS {
            return Err(inconsistent(
                kp(&["arm", "links"]),
                format!("the arm has {n} links; at most {MAX_LINKS} are supported"),
            ));
        }
        if arm.joints.len() != n {
            return Err(inconsistent(
                kp(&["arm", "joints"]),
                format!(
                    "{} [[arm.joints]] for {n} [[arm.links]]; give one joint per link",
                    arm.joints.len()
                ),
            ));
        }
        let links = kp(&["arm", "links"]);
        for (i, link) in arm.links.iter().enumerate() {
            let at = links.index(i);
            positive(at.key("length"), link.length, "link length, m")?;
            positive(at.key("E"), link.e_modulus, "Young's modulus, N/m^2")?;
            match &link.section {
                Some(section) => {
                    for (key, given) in [
                        ("I", link.i_area.is_some()),
                        ("area", link.area.is_some()),
                        ("outer_fibre", link.outer_fibre.is_some()),
                    ] {
                        if given {
                            return Err(conflict(
                                at.key("section"),
                                at.key(key),
                                format!(
                                    "a section gives `I`, `area` and `outer_fibre`; \
                                     remove `{key}` or the section"
                                ),
                            ));
                        }
                    }
                    validate_section(&at.key("section"), section)?;
                }
                None => {
                    let sizes = [
                        ("I", link.i_area, "area moment of inertia, m^4"),
                        ("area", link.area, "cross-section area, m^2"),
                    ];
                    for (key, value, what) in sizes {
                        let Some(value) = value else {
                            return Err(inconsistent(
                                at.clone(),
                                format!(
                                    "`{key}` is missing: give `I` (m^4) and `area` (m^2), or \
                                     `section = {{ shape = \"rectangle\", width = .., thickness = .. }}` \
                                     (m)"
                                ),
                            ));
                        };
                        positive(at.key(key), value, what)?;
                    }
                }
            }
            positive(at.key("rho"), link.rho, "density, kg/m^3")?;
            if !(1..=MAX_ELEMENTS).contains(&link.elements) {
                return Err(invalid(
                    at.key("elements"),
                    link.elements,
                    format!("must be between 1 and {MAX_ELEMENTS} (beam elements per link)"),
                ));
            }
            if let Some(modes) = link.modes {
                let dofs = 2 * link.elements;
                if !(1..=dofs).contains(&modes) {
                    return Err(invalid(
                        at.key("modes"),
                        modes,
                        format!(
                            "must be between 1 and 2 * elements = {dofs} (the link's elastic DOFs)"
                        ),
                    ));
                }
            }
            if !(link.zeta >= 0.0 && link.zeta < 1.0) {
                return Err(invalid(
                    at.key("zeta"),
                    link.zeta,
                    "must be >= 0 and < 1 (damping ratio of the first mode)",
                ));
            }
            if let Some(c) = link.outer_fibre {
                positive(at.key("outer_fibre"), c, "outer-fibre distance, m")?;
            }
            if let Some(s) = link.yield_strength {
                positive(at.key("yield_strength"), s, "yield strength, Pa")?;
            }
        }
        let joints = kp(&["arm", "joints"]);
        for (i, joint) in arm.joints.iter().enumerate() {
            let at = joints.index(i);
            non_negative(at.key("kf"), joint.kf, "joint spring, N m/rad")?;
            non_negative(
                at.key("friction"),
                joint.friction,
                "viscous friction, N m s/rad",
            )?;
            non_negative(at.key("motor_mass"), joint.motor_mass, "motor mass, kg")?;
            non_negative(
                at.key("motor_inertia"),
                joint.motor_inertia,
                "motor housing inertia, kg m^2",
            )?;
            non_negative(
                at.key("hub_inertia"),
                joint.hub_inertia,
                "hub inertia, kg m^2",
            )?;
        }
        Ok(())
    }

    fn validate_trajectory(&self) -> Result<(), ConfigError> {
        let tr = &self.trajectory;
        let n = self.n_links();
        if tr.profile == Profile::Table {
            if tr.file.is_none() {
                return Err(inconsistent(
                    kp(&["trajectory", "file"]),
                    "profile = \"table\" needs `file`, a CSV of the reference (relative to the config file)",
                ));
            }
            // Only the header is read here, to check the count against the arm; a table that
            // cannot be read is reported, with its line, where the trajectory is built.
            let file = self.trajectory_file().unwrap_or_default();
            if let Ok(k) = crate::trajectory::Trajectory::table_joint_count(&file) {
                if k != n {
                    return Err(inconsistent(
                        kp(&["trajectory", "file"]),
                        format!(
                            "`{}` has {k} joint column{} (q_1..q_{k}) but the arm has {n} link{}; \
                             give one column q_j per joint",
                            file.display(),
                            if k == 1 { "" } else { "s" },
                            if n == 1 { "" } else { "s" },
                        ),
                    ));
                }
            }
            return Ok(());
        }
        for (key, q) in [("q_start", &tr.q_start), ("q_end", &tr.q_end)] {
            let path = kp(&["trajectory", key]);
            if q.len() != n {
                return Err(invalid(
                    path,
                    fmt_list(q),
                    format!("must have {n} entries, one per joint (rad)"),
                ));
            }
            if let Some(i) = q.iter().position(|v| !v.is_finite()) {
                return Err(invalid(path.index(i), q[i], "must be a finite angle (rad)"));
            }
        }
        let timing = [
            ("t_f", &tr.t_f, "motion time, s"),
            ("vm", &tr.vm, "cruise velocity, rad/s"),
            ("t_acc", &tr.t_acc, "acceleration time, s"),
        ];
        for (key, value, what) in timing {
            if let Some(value) = value {
                per_joint_positive(kp(&["trajectory", key]), value, n, what)?;
            }
        }
        let given: Vec<&str> = timing
            .iter()
            .filter(|(_, v, _)| v.is_some())
            .map(|(k, _, _)| *k)
            .collect();
        match tr.profile {
            Profile::Trapezoidal if given.len() < 2 => Err(inconsistent(
                kp(&["trajectory"]),
                format!(
                    "the trapezoidal profile needs two of `t_f`, `vm`, `t_acc` (given: {})",
                    if given.is_empty() {
                        "none".to_string()
                    } else {
                        given.join(", ")
                    }
                ),
            )),
            Profile::Quintic if tr.t_f.is_none() => Err(inconsistent(
                kp(&["trajectory", "t_f"]),
                "the quintic profile needs `t_f`, the motion time (s)",
            )),
            _ => Ok(()),
        }
    }

    fn validate_actuation(&self) -> Result<(), ConfigError> {
        let act = &self.actuation;
        if act.mode != ActuationMode::Pd {
            return Ok(());
        }
        let n = self.n_links();
        for (key, gain, what) in [
            ("kp", &act.kp, "proportional gain, N m/rad"),
            ("kd", &act.kd, "derivative gain, N m s/rad"),
        ] {
            let path = kp(&["actuation", key]);
            let Some(gain) = gain else {
                return Err(inconsistent(
                    path,
                    format!("mode = \"pd\" needs `{key}` ({what}), one value or one per joint"),
                ));
            };
            per_joint_count(&path, gain, n)?;
            for (i, v) in gain.to_vec().into_iter().enumerate() {
                if !(v.is_finite() && v >= 0.0) {
                    let at = match gain {
                        OneOrMany::One(_) => path.clone(),
                        OneOrMany::Many(_) => path.index(i),
                    };
                    return Err(invalid(at, v, format!("must be >= 0 ({what})")));
                }
            }
        }
        Ok(())
    }

    fn validate_simulation(&self) -> Result<(), ConfigError> {
        let sim = &self.simulation;
        let n = self.n_links();
        let models = kp(&["simulation", "models"]);
        if sim.models.is_empty() {
            return Err(invalid(
                models,
                "[]",
                "must name at least one model, e.g. [\"RR\", \"RF\", \"FF\"]",
            ));
        }
        for (i, model) in sim.models.iter().enumerate() {
            if let Err(ConfigError::Model { message, .. }) = parse_model(model, n) {
                return Err(inconsistent(models.index(i), message));
            }
            if sim.models[..i].contains(model) {
                return Err(invalid(
                    models.index(i),
                    format!("\"{model}\""),
                    "is listed twice",
                ));
            }
        }
        if let Some(t_end) = sim.t_end {
            positive(kp(&["simulation", "t_end"]), t_end, "end of the horizon, s")?;
        }
        if let StepSize::Fixed(dt) = sim.dt {
            positive(kp(&["simulation", "dt"]), dt, "time step, s; or \"auto\"")?;
        }
        if !(sim.dt_safety > 0.0 && sim.dt_safety < 2.8) {
            return Err(invalid(
                kp(&["simulation", "dt_safety"]),
                sim.dt_safety,
                "must be > 0 and < 2.8 (dt_auto = dt_safety / omega_max; RK4 is unstable from 2.83)",
            ));
        }
        positive(kp(&["simulation", "rtol"]), sim.rtol, "relative tolerance")?;
        positive(kp(&["simulation", "atol"]), sim.atol, "absolute tolerance")?;
        positive(
            kp(&["simulation", "sample_dt"]),
            sim.sample_dt,
            "sampling interval of the series, s",
        )?;
        if sim.max_steps == 0 {
            return Err(invalid(kp(&["simulation", "max_steps"]), 0, "must be >= 1"));
        }
        Ok(())
    }

    fn validate_metrics(&self) -> Result<(), ConfigError> {
        let m = &self.metrics;
        positive(
            kp(&["metrics", "settle_band"]),
            m.settle_band,
            "tip band for the settling time, m",
        )?;
        if !DOMAIN_METRICS.contains(&m.domain_metric.as_str()) {
            let allowed = DOMAIN_METRICS
                .iter()
                .map(|d| format!("`{d}`"))
                .collect::<Vec<_>>()
                .join(", ");
            let hint = closest(&m.domain_metric, DOMAIN_METRICS.iter().copied())
                .map(|s| format!("; did you mean `{s}`?"))
                .unwrap_or_default();
            return Err(invalid(
                kp(&["metrics", "domain_metric"]),
                format!("\"{}\"", m.domain_metric),
                format!("must be one of {allowed}{hint}"),
            ));
        }
        positive(
            kp(&["metrics", "eps"]),
            m.eps,
            "tolerance of the domain rule, in the unit of domain_metric",
        )?;
        positive(
            kp(&["metrics", "validity_ratio"]),
            m.validity_ratio,
            "largest tip deflection over link length the model is trusted at",
        )
    }
}

fn positive(path: KeyPath, value: f64, what: &str) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(path, value, format!("must be > 0 ({what})")))
    }
}

fn non_negative(path: KeyPath, value: f64, what: &str) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(path, value, format!("must be >= 0 ({what})")))
    }
}

fn per_joint_count(path: &KeyPath, value: &OneOrMany, n: usize) -> Result<(), ConfigError> {
    match value {
        OneOrMany::Many(v) if v.len() != 1 && v.len() != n => Err(invalid(
            path.clone(),
            fmt_list(v),
            format!("must be one value or {n}, one per joint"),
        )),
        _ => Ok(()),
    }
}

fn per_joint_positive(
    path: KeyPath,
    value: &OneOrMany,
    n: usize,
    what: &str,
) -> Result<(), ConfigError> {
    per_joint_count(&path, value, n)?;
    match value {
        OneOrMany::One(v) => positive(path, *v, what),
        OneOrMany::Many(vs) => vs
            .iter()
            .enumerate()
            .try_for_each(|(i, v)| positive(path.index(i), *v, what)),
    }
}

fn fmt_list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| v.to_string()).collect();
    format!("[{}]", items.join(", "))
}

/// Parse one `path=value` argument of `--set` (split at the first `=`; both sides trimmed).
pub fn parse_set(s: &str) -> Result<(String, String), ConfigError> {
    let err = |message: &str| ConfigError::Set {
        arg: s.to_string(),
        message: message.to_string(),
    };
    let (path, value) = s
        .split_once('=')
        .ok_or_else(|| err("expected `path=value`, e.g. `trajectory.vm=3.4558`"))?;
    let (path, value) = (path.trim(), value.trim());
    if path.is_empty() {
        return Err(err("the path before `=` is empty"));
    }
    if value.is_empty() {
        return Err(err("the value after `=` is empty"));
    }
    Ok((path.to_string(), value.to_string()))
}

/// Read a `--set` value: a TOML value, or else a bare string (see the module docs).
pub fn parse_value(value: &str) -> Result<Value, String> {
    let value = value.trim();
    match value.parse::<Value>() {
        Ok(v) => Ok(v),
        Err(_) if !value.is_empty() && !value.starts_with(['[', '{', '"', '\'']) => {
            Ok(Value::String(value.to_string()))
        }
        Err(e) if value.is_empty() => Err(format!("empty value ({})", e.message())),
        Err(e) => Err(format!("`{value}` is not a TOML value: {}", e.message())),
    }
}

/// Apply one override to a parsed document. Errors name the `--set` argument `path=value`.
pub fn apply_set(doc: &mut Table, path: &str, value: &str) -> Result<(), ConfigError> {
    let arg = || format!("{path}={value}");
    let parsed = parse_value(value).map_err(|message| ConfigError::Set {
        arg: arg(),
        message,
    })?;
    set_at(doc, path, parsed, &arg)
}

/// As [`apply_set`] with a value already parsed (a sweep's grid values are TOML values).
pub fn set_value(doc: &mut Table, path: &str, value: Value) -> Result<(), ConfigError> {
    let arg = format!("{path}={value}");
    set_at(doc, path, value, &|| arg.clone())
}

fn set_at(
    doc: &mut Table,
    path: &str,
    value: Value,
    arg: &dyn Fn() -> String,
) -> Result<(), ConfigError> {
    let fail = |message: String| ConfigError::Set {
        arg: arg(),
        message,
    };
    let segs: Vec<&str> = path.split('.').collect();
    if segs.iter().any(|s| s.is_empty()) {
        return Err(fail(format!("path `{path}` has an empty key")));
    }
    // No parameter lies deeper than a few keys; a deep path would only build nested tables
    // (and overflow the stack of the deserializer).
    if segs.len() > MAX_SET_DEPTH {
        return Err(fail(format!(
            "path has {} keys; no parameter is deeper than {MAX_SET_DEPTH}",
            segs.len()
        )));
    }
    // The root is a Table, not a Value; lend it to a Value for the walk and take it back.
    let mut root = Value::Table(std::mem::take(doc));
    let result = set_in(&mut root, &segs, value, &fail);
    if let Value::Table(table) = root {
        *doc = table;
    }
    result
}

fn set_in(
    root: &mut Value,
    segs: &[&str],
    value: Value,
    fail: &dyn Fn(String) -> ConfigError,
) -> Result<(), ConfigError> {
    let mut node = root;
    let mut value = Some(value);
    let mut i = 0;
    while i < segs.len() {
        let seg = &segs[i];
        let last = i + 1 == segs.len();
        let here = || segs[..i].join(".");
        node = match node {
            Value::Table(table) => {
                // A quoted key with dots in it (`"trajectory.t_f" = {..}` under [grid]) is one
                // key: where no key is the next segment but the next few joined are one, the
                // path goes into that key (`grid.trajectory.t_f.from`).
                let joined = || {
                    (2..=segs.len() - i)
                        .rev()
                        .map(|k| (segs[i..i + k].join("."), k))
                        .find(|(key, _)| table.contains_key(key))
                };
                let (key, taken) = match table.contains_key(*seg) {
                    true => (seg.to_string(), 1),
                    false => joined().unwrap_or_else(|| (seg.to_string(), 1)),
                };
                i += taken;
                if i == segs.len() {
                    table.insert(key, value.take().expect("set once"));
                    return Ok(());
                }
                table
                    .entry(key)
                    .or_insert_with(|| Value::Table(Table::new()))
            }
            Value::Array(items) => {
                let len = items.len();
                let index: usize = seg.parse().map_err(|_| {
                    fail(format!(
                        "`{}` is an array; expected an index from 0 to {}, found `{seg}`",
                        here(),
                        len.saturating_sub(1)
                    ))
                })?;
                let Some(item) = items.get_mut(index) else {
                    return Err(fail(format!(
                        "index {index} is past the end of `{}` ({len} entries)",
                        here()
                    )));
                };
                if last {
                    *item = value.take().expect("set once");
                    return Ok(());
                }
                i += 1;
                item
            }
            other => {
                return Err(fail(format!(
                    "`{}` is a {}, it has no `{seg}`",
                    here(),
                    other.type_str()
                )))
            }
        };
    }
    Ok(())
}

/// Deserialize and validate a document (overrides already applied); `base_dir` anchors relative
/// paths. Errors carry key paths but no line (there is no file text here).
pub fn from_table(doc: Table, base_dir: &Path) -> Result<Config, ConfigError> {
    let models_given = doc
        .get("simulation")
        .and_then(|s| s.get("models"))
        .is_some();
    let mut config: Config = match doc.clone().try_into() {
        Ok(config) => config,
        Err(err) => return Err(schema_error(&doc, &err)),
    };
    config.base_dir = base_dir.to_path_buf();
    if !models_given {
        config.simulation.models = default_models(config.n_links());
    }
    config.validate()?;
    Ok(config)
}

/// Model strings: 1 to 4 letters `R` (rigid) or `F` (flexible) from the base, as many as the
/// arm has links. Returns `true` for each flexible link.
pub fn parse_model(model: &str, n_links: usize) -> Result<Vec<bool>, ConfigError> {
    let fail = |message: String| ConfigError::Model {
        model: model.to_string(),
        message,
    };
    if model.is_empty() {
        return Err(fail(
            "model `` is empty; give one letter per link, R (rigid) or F (flexible), e.g. `RF`"
                .to_string(),
        ));
    }
    let mut flexible = Vec::with_capacity(model.len());
    for (i, c) in model.chars().enumerate() {
        match c {
            'R' => flexible.push(false),
            'F' => flexible.push(true),
            other => {
                return Err(fail(format!(
                "model `{model}`: letter `{other}` at position {} is not R (rigid) or F (flexible)",
                i + 1
            )))
            }
        }
    }
    if flexible.len() > MAX_LINKS {
        return Err(fail(format!(
            "model `{model}` names {} links; at most {MAX_LINKS} are supported",
            flexible.len()
        )));
    }
    if flexible.len() != n_links {
        return Err(fail(format!(
            "model `{model}` names {} links but the arm has {n_links}",
            flexible.len()
        )));
    }
    Ok(flexible)
}

// ---------------------------------------------------------------------------------------------
// Locating errors
// ---------------------------------------------------------------------------------------------

fn syntax_error(text: &str, origin: &str, err: &toml::de::Error) -> ConfigError {
    let offset = err.span().map_or(0, |s| s.start);
    let (line, column) = line_column(text, offset);
    ConfigError::Syntax {
        origin: origin.to_string(),
        line,
        column,
        message: err.message().to_string(),
    }
}

/// 1-based line and column (in characters) of a byte offset.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// Turn a deserialization error into a [`ConfigError`] with the key path.
///
/// Deserializing a [`Table`] gives errors without position. Only on this error path, the
/// document is rendered to TOML and deserialized again from the text, which gives the span of
/// the offending key or value; the span is then mapped back to a key path. The path, not the
/// span, is what survives: `Config::from_toml_str` maps it to the line of the original file.
fn schema_error(doc: &Table, first: &toml::de::Error) -> ConfigError {
    let mut message = first.message().to_string();
    let mut path = KeyPath::root();
    if let Ok(text) = toml::to_string(doc) {
        if let Err(err) = toml::from_str::<Config>(&text) {
            message = err.message().to_string();
            // An empty span is toml's mark for the document itself (a missing top-level key).
            if let (Some(span), Ok(table)) = (err.span(), DeTable::parse(&text)) {
                if !span.is_empty() {
                    path = path_at(table.get_ref(), span.start);
                }
            }
        }
    }
    let quoted: Vec<&str> = message.split('`').skip(1).step_by(2).collect();
    if message.starts_with("unknown field `") {
        let key = quoted.first().copied().unwrap_or_default().to_string();
        let table = match path.segments().last() {
            Some(PathSeg::Key(k)) if *k == key => path.parent(),
            _ => path,
        };
        return ConfigError::UnknownKey {
            key,
            table,
            expected: quoted.iter().skip(1).map(|s| s.to_string()).collect(),
            location: Location::Unknown,
        };
    }
    let suggestion = if message.starts_with("unknown variant `") {
        quoted
            .first()
            .and_then(|word| closest(word, quoted.iter().skip(1).copied()))
            .map(str::to_string)
    } else {
        None
    };
    ConfigError::Schema {
        path,
        message: plain_types(&message),
        suggestion,
        location: Location::Unknown,
    }
}

/// serde names Rust types; say what to write in TOML instead.
fn plain_types(message: &str) -> String {
    message
        .replace("expected f64", "expected a number")
        .replace("expected usize", "expected a whole number >= 0")
        .replace("expected a sequence", "expected an array")
        .replace("expected a map", "expected a table")
}

/// The deepest key path whose key or value span contains `offset`.
fn path_at(table: &DeTable, offset: usize) -> KeyPath {
    let mut best: Option<(usize, KeyPath)> = None;
    let mut consider = |span: Range<usize>, path: &KeyPath| {
        let hit = span.contains(&offset);
        let len = span.len();
        let better = match &best {
            None => true,
            Some((best_len, best_path)) => {
                len < *best_len || (len == *best_len && path.0.len() > best_path.0.len())
            }
        };
        if hit && better {
            best = Some((len, path.clone()));
        }
    };
    fn walk_table(
        table: &DeTable,
        prefix: &KeyPath,
        consider: &mut dyn FnMut(Range<usize>, &KeyPath),
    ) {
        for (key, value) in table.iter() {
            let path = prefix.key(key.get_ref());
            consider(key.span(), &path);
            walk_value(value, &path, consider);
        }
    }
    fn walk_value(
        value: &Spanned<DeValue>,
        path: &KeyPath,
        consider: &mut dyn FnMut(Range<usize>, &KeyPath),
    ) {
        consider(value.span(), path);
        match value.get_ref() {
            DeValue::Table(t) => walk_table(t, path, consider),
            DeValue::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    walk_value(item, &path.index(i), consider);
                }
            }
            _ => {}
        }
    }
    walk_table(table, &KeyPath::root(), &mut consider);
    best.map(|(_, p)| p).unwrap_or_default()
}

/// The original text and overrides, to say where a key path came from.
struct Source<'a> {
    origin: &'a str,
    text: &'a str,
    table: &'a Spanned<DeTable<'a>>,
    sets: &'a [(String, String)],
}

impl Source<'_> {
    /// The last `--set` that wrote this path or a table above it; else its line in the file;
    /// else a `--set` that created it; else the line of its deepest ancestor in the file.
    fn locate(&self, path: &KeyPath) -> Location {
        let set_location = |(p, v): &(String, String)| Location::Set {
            arg: format!("{p}={v}"),
        };
        let set_segs = |p: &str| -> Vec<String> { p.split('.').map(str::to_string).collect() };
        if let Some(set) = self
            .sets
            .iter()
            .rev()
            .find(|(p, _)| is_prefix(&set_segs(p), path.segments()))
        {
            return set_location(set);
        }
        let (found, span) = self.lookup(path);
        if found {
            if let Some(span) = span {
                return self.line(span.start);
            }
        }
        if let Some(set) = self.sets.iter().rev().find(|(p, _)| {
            let segs = set_segs(p);
            segs.len() > path.segments().len()
                && is_prefix(&segs[..path.segments().len()], path.segments())
        }) {
            return set_location(set);
        }
        match span {
            Some(span) => self.line(span.start),
            None => Location::File {
                origin: self.origin.to_string(),
            },
        }
    }

    fn line(&self, offset: usize) -> Location {
        Location::Line {
            origin: self.origin.to_string(),
            line: line_column(self.text, offset).0,
        }
    }

    /// Follow the path in the file: whether all of it exists, and the span of the deepest part
    /// that does (a key, an array entry, or the header of an array-of-tables entry).
    fn lookup(&self, path: &KeyPath) -> (bool, Option<Range<usize>>) {
        let mut span = None;
        let mut table: Option<&DeTable> = Some(self.table.get_ref());
        let mut array: Option<&[Spanned<DeValue>]> = None;
        for seg in path.segments() {
            let next = match (seg, table, array) {
                (PathSeg::Key(k), Some(t), _) => t
                    .iter()
                    .find(|(key, _)| key.get_ref() == k)
                    .map(|(key, value)| (key.span(), value)),
                (PathSeg::Index(i), _, Some(items)) => {
                    items.get(*i).map(|item| (item.span(), item))
                }
                _ => None,
            };
            let Some((s, value)) = next else {
                return (false, span);
            };
            span = Some(s);
            (table, array) = match value.get_ref() {
                DeValue::Table(t) => (Some(t), None),
                DeValue::Array(items) => (None, Some(&items[..])),
                _ => (None, None),
            };
        }
        (true, span)
    }
}

/// Whether a `--set` path (raw segments) is a prefix of, or equal to, a key path.
fn is_prefix(set: &[String], path: &[PathSeg]) -> bool {
    set.len() <= path.len()
        && set.iter().zip(path).all(|(s, p)| match p {
            PathSeg::Key(k) => s == k,
            PathSeg::Index(i) => s.parse::<usize>().ok() == Some(*i),
        })
}
