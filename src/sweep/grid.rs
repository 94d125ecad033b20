//! Grid expansion: the `[grid]` table of a study read into axes, its points, and the `--set`-style
//! overrides of each point. It knows TOML values and dotted paths only, nothing of what they mean.
//!
//! # The `[grid]` table
//!
//! Each key is a dotted parameter path, as `--set` takes it (`trajectory.vm`, `arm.links.1.E`),
//! where a segment `*` stands for every entry of that array in the scenario
//! (`arm.links.*.E` sets `arm.links.0.E`, `arm.links.1.E`, ...). Its value is one of
//!
//! - a list of values: `trajectory.vm = [3.4558, 4.0841, 4.7124]`, `actuation.mode = ["open_loop", "pd"]`;
//! - a linear range, both ends included: `{ from = 3.0, to = 5.0, steps = 5 }` (`steps = 1` gives `from`);
//! - a geometric range: `{ from = 1e9, to = 1e12, steps = 4, log = true }` (`from`, `to` > 0);
//! - a list with a name for the outputs: `{ values = [1e10, 2e11], name = "E_all" }`; a range may
//!   carry `name` too.
//!
//! A path may be written as one quoted key, `"arm.links.*.E" = [..]`, or with TOML dotted keys,
//! `arm.links."*".E = [..]`, which TOML turns into nested tables: nested tables under `[grid]` are
//! walked, their keys joined with `.`, down to a list or to a table that holds `from` or `values`
//! (or any other axis key); that is an axis. Both spellings give the same grid.
//!
//! Three keys at the top of `[grid]` are reserved:
//!
//! - `combine = "product"` (the default: every combination) or `"zip"` (the i-th values of all
//!   axes together; the axes must have equal lengths);
//! - `zip = [["a", "b"], ...]`: groups of axes that move together inside a product. Each group
//!   lists two or more axes, each by its path as written under `[grid]` (`"trajectory.vm"`) or by
//!   its name (`vm`); the axes of a group have equal lengths and take their i-th values together,
//!   and the group is crossed with every other axis and group. An axis is in at most one group.
//!   `zip` goes with `combine = "product"` (or no `combine`), not with `"zip"` or `sample`;
//!   `zip = []` is a plain product. Such a grid is [`Combine::Grouped`];
//! - `sample = { n = 64, seed = 0, method = "lhs" }` draws `n` random points instead. Every axis must
//!   then be a range `{ from, to }` (`steps` is not needed and is ignored; `log = true` draws
//!   log-uniformly). `method = "lhs"` (the default) is a Latin hypercube, `"uniform"` independent
//!   uniform draws. `seed` (default 0) seeds a [`ChaCha8Rng`], so a study is reproducible.
//!   `sample` and `combine` do not go together.
//!
//! # Axis names and order
//!
//! An axis is named by the last key of its path (`trajectory.vm` -> `vm`, `arm.links.*.E` -> `E`;
//! trailing indices are kept, `trajectory.q_end.1` -> `q_end.1`) unless it gives `name`. Two axes
//! of the same name are an error.
//!
//! Axes are in the order the file writes them (the project's `toml` keeps table order,
//! `preserve_order`): the first axis is the x of the domain map and of the boundaries, the
//! second its y. Points are row-major: the last axis varies fastest. With `zip` groups the points
//! are row-major over the *dimensions* ([`Grid::dimensions`]): each group is one dimension, in
//! the place of its first axis in axis order, and each other axis is one; the last dimension
//! varies fastest. For axes `t_f` (3 values), `width`, `thickness` (2 each) with `zip =
//! [["width", "thickness"]]` the 6 points are `(t_f_0, w_0, h_0), (t_f_0, w_1, h_1), (t_f_1, w_0,
//! h_0), ...`. The axis columns of the outputs stay in axis order.
//!
//! # Sampling, exactly
//!
//! So that a seed means the same points for as long as ChaCha8's stream does (whatever `rand`
//! version is in use), the draws are made here from `next_u64` alone: a uniform `u` in [0, 1) is
//! `(next_u64 >> 11) * 2^-53`; a permutation is Fisher-Yates from the top, with an unbiased
//! (rejection) index. Latin hypercube: for each axis in order, a permutation `perm` of the `n`
//! strata, then for `i` in `0..n` one `u`: point `i` is at `(perm[i] + u) / n` of the range.
//! Uniform: for each point, one `u` per axis in order (so the first points do not depend on `n`).
//! A fraction `f` of the range is `from + (to - from) f`, or `from (to / from)^f` when `log = true`.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use toml::{Table, Value};

use crate::config::{set_value, ConfigError};

/// Most values of one axis (`steps`, a list, or `sample.n`); the points of a product may be more.
pub const MAX_AXIS_VALUES: usize = 1_000_000;

/// Most values all axes of one grid may hold together (a memory bound checked before any
/// value is built).
pub const MAX_TOTAL_VALUES: usize = 4_000_000;

/// Keys of an axis given as a table.
const AXIS_KEYS: &[&str] = &["from", "to", "steps", "log", "values", "name"];
/// Keys of `sample`.
const SAMPLE_KEYS: &[&str] = &["n", "seed", "method"];
/// Reserved keys at the top of `[grid]`.
const RESERVED_KEYS: &[&str] = &["combine", "sample", "zip"];
const COMBINE_NAMES: &[&str] = &["product", "zip"];
const METHOD_NAMES: &[&str] = &["lhs", "uniform"];

/// One swept parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Its column name in outputs.
    pub name: String,
    /// The dotted path as written in `[grid]`, possibly with `*` segments.
    pub path: String,
    /// Its values, in order. For `sample`, the `n` drawn values: point `i` takes `values[i]`.
    pub values: Vec<Value>,
    /// The range it was given as, if it was one (for a log scale in plots, bounds in manifests).
    pub range: Option<AxisRange>,
}

impl Axis {
    /// The concrete paths this axis sets in `doc`: its own path, or one per entry of each `*`
    /// (a `*` that does not expand is kept as written).
    pub fn targets(&self, doc: &Table) -> Vec<String> {
        expand_path(&self.path, doc).unwrap_or_else(|_| vec![self.path.clone()])
    }
}

/// An axis given as `{ from, to, steps, log }`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisRange {
    pub from: f64,
    pub to: f64,
    /// `None` only for a sampled axis that did not give it.
    pub steps: Option<usize>,
    /// Geometric spacing (log-uniform draws when sampling).
    pub log: bool,
}

impl AxisRange {
    /// The point at fraction `f` of the way from `from` to `to` (0 <= f <= 1).
    fn at(&self, f: f64) -> f64 {
        if self.log {
            self.from * (self.to / self.from).powf(f)
        } else {
            self.from + (self.to - self.from) * f
        }
    }

    /// The `steps` values, both ends exact.
    fn grid_values(&self, steps: usize) -> Vec<f64> {
        let last = steps - 1;
        (0..steps)
            .map(|i| match i {
                0 => self.from,
                i if i == last => self.to,
                // `(to - from) * i / last` rounds once less than `* (i / last)` for whole spans.
                i if !self.log => self.from + (self.to - self.from) * i as f64 / last as f64,
                i => self.at(i as f64 / last as f64),
            })
            .collect()
    }

    /// The point at fraction `f`, kept inside the range against rounding at the ends.
    fn draw_at(&self, f: f64) -> f64 {
        let (lo, hi) = if self.from <= self.to {
            (self.from, self.to)
        } else {
            (self.to, self.from)
        };
        self.at(f).clamp(lo, hi)
    }
}

/// How Latin hypercube or uniform points are drawn, see the module docs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum SampleMethod {
    /// Latin hypercube: each axis's `n` draws fall one in each of `n` equal strata.
    #[default]
    Lhs,
    /// Independent uniform draws.
    Uniform,
}

/// How the axes' values make points.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Combine {
    /// Every combination, row-major, last axis fastest.
    #[default]
    Product,
    /// The i-th values of all axes together.
    Zip,
    /// Every combination of the `zip` groups (the i-th values of a group's axes together) and
    /// the other axes, row-major: a group takes the place of its first axis.
    Grouped,
    /// `n` random points; the drawn values are the axes' `values`.
    Sample {
        n: usize,
        seed: u64,
        method: SampleMethod,
    },
}

/// The axes of a sweep and how they combine into points.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// In the order the file writes them (see the module docs).
    pub axes: Vec<Axis>,
    pub combine: Combine,
    /// The dimensions of the points, each a list of axes (indices into `axes`) that take their
    /// i-th values together, in the order they vary (the last fastest): one per axis for a
    /// product, a `zip` group as one, all axes as one for `combine = "zip"` and `sample`.
    dims: Vec<Vec<usize>>,
}

impl Grid {
    /// Read the `[grid]` table. `doc` is the whole scenario document, against whose arrays the
    /// `*` segments are checked (each must stand for a non-empty array of the scenario).
    pub fn from_table(grid: &Table, doc: &Table) -> Result<Grid, GridError> {
        let sample = grid.get("sample").map(parse_sample).transpose()?;
        let mut combine = match (grid.get("combine"), sample) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "combine",
                    "give `combine` or `sample`, not both: `sample` draws its own points",
                ))
            }
            (Some(value), None) => parse_combine(value)?,
            (None, Some(sample)) => sample,
            (None, None) => Combine::Product,
        };
        let zip_groups = grid.get("zip").map(parse_zip).transpose()?;
        if let Some(groups) = &zip_groups {
            match combine {
                Combine::Sample { .. } => {
                    return Err(invalid(
                        "zip",
                        "give `sample` or `zip`, not both: `sample` draws its own points",
                    ))
                }
                Combine::Zip => {
                    return Err(invalid(
                        "zip",
                        "give `combine = \"zip\"` (every axis together) or `zip` groups, not both",
                    ))
                }
                Combine::Product | Combine::Grouped if !groups.is_empty() => {
                    combine = Combine::Grouped
                }
                _ => {}
            }
        }
        let sampling = matches!(combine, Combine::Sample { .. });

        let mut specs = Vec::new();
        collect_axes(grid, "", &mut specs)?;
        if specs.is_empty() {
            return Err(GridError::NoAxes);
        }
        let mut by_path: Vec<&String> = specs.iter().map(|s| &s.path).collect();
        by_path.sort();
        if let Some(pair) = by_path.windows(2).find(|w| w[0] == w[1]) {
            return Err(GridError::DuplicatePath {
                path: pair[0].clone(),
            });
        }

        // Values held by all axes together: a bound on memory, checked over every axis before
        // any value is built, so that refusing many huge axes allocates none of them.
        let mut total_values = 0usize;
        for spec in &specs {
            total_values = total_values.saturating_add(match &spec.source {
                Source::List(v) => v.len(),
                Source::Range(_) if sampling => 0,
                Source::Range(r) => r.steps.unwrap_or(0),
            });
            if total_values > MAX_TOTAL_VALUES {
                return Err(invalid(
                    &spec.path,
                    format!("the axes hold more than {MAX_TOTAL_VALUES} values in all"),
                ));
            }
        }
        if matches!(combine, Combine::Product) {
            // Also before any value is built: a product that overflows is refused at once (a
            // grid of `zip` groups is counted once its groups are known, below).
            let spec_lengths: Vec<(String, usize)> = specs
                .iter()
                .map(|spec| {
                    let n = match &spec.source {
                        Source::List(v) => v.len(),
                        Source::Range(r) => r.steps.unwrap_or(1),
                    };
                    (spec.path.clone(), n)
                })
                .collect();
            let total = spec_lengths
                .iter()
                .try_fold(1usize, |acc, (_, n)| acc.checked_mul(*n));
            if total.is_none() {
                return Err(GridError::TooManyPoints {
                    lengths: spec_lengths,
                });
            }
        }

        let mut names: HashMap<String, String> = HashMap::new();
        let mut axes = Vec::with_capacity(specs.len());
        for spec in specs {
            check_path(&spec.path)?;
            if matches!(spec.path.split('.').next(), Some("grid" | "output")) {
                return Err(invalid(
                    &spec.path,
                    "an axis sets a parameter of the scenario; [grid] and [output] are not parameters",
                ));
            }
            let name = spec.name.unwrap_or_else(|| default_name(&spec.path));
            if let Some(first) = names.insert(name.clone(), spec.path.clone()) {
                return Err(GridError::DuplicateName {
                    name,
                    first,
                    second: spec.path,
                });
            }
            let (values, range) = match spec.source {
                Source::List(_) if sampling => {
                    return Err(invalid(
                        &spec.path,
                        "with `sample`, every axis must be a range `{ from = .., to = .. }`; found a list of values",
                    ));
                }
                Source::List(values) => (values, None),
                Source::Range(range) if sampling => (Vec::new(), Some(range)),
                Source::Range(range) => {
                    let Some(steps) = range.steps else {
                        return Err(invalid(
                            &spec.path,
                            "`steps` is missing: a range is `{ from = .., to = .., steps = .. }`",
                        ));
                    };
                    let values = range
                        .grid_values(steps)
                        .into_iter()
                        .map(Value::Float)
                        .collect();
                    (values, Some(range))
                }
            };
            axes.push(Axis {
                name,
                path: spec.path,
                values,
                range,
            });
        }

        check_targets(&axes, doc)?;

        let dims = match combine {
            Combine::Product => (0..axes.len()).map(|k| vec![k]).collect(),
            Combine::Grouped => group_dims(&axes, zip_groups.as_deref().unwrap_or_default())?,
            Combine::Zip | Combine::Sample { .. } => vec![(0..axes.len()).collect()],
        };
        match combine {
            Combine::Product | Combine::Grouped => {
                let total = dims.iter().try_fold(1usize, |acc, dim: &Vec<usize>| {
                    acc.checked_mul(axes[dim[0]].values.len())
                });
                if total.is_none() {
                    return Err(GridError::TooManyPoints {
                        lengths: lengths(&axes),
                    });
                }
            }
            Combine::Zip => {
                let first = axes[0].values.len();
                if axes.iter().any(|axis| axis.values.len() != first) {
                    return Err(GridError::ZipLengths {
                        lengths: lengths(&axes),
                    });
                }
            }
            Combine::Sample { n, seed, method } => {
                if n.saturating_mul(axes.len()) > MAX_TOTAL_VALUES {
                    return Err(invalid(
                        "sample",
                        format!(
                            "{n} draws on {} axes are more than {MAX_TOTAL_VALUES} values in all",
                            axes.len()
                        ),
                    ));
                }
                let ranges: Vec<AxisRange> = axes
                    .iter()
                    .map(|axis| axis.range.expect("sampled axes are ranges"))
                    .collect();
                let columns = draw(&ranges, n, seed, method);
                for (axis, column) in axes.iter_mut().zip(columns) {
                    axis.values = column.into_iter().map(Value::Float).collect();
                }
            }
        }
        Ok(Grid {
            axes,
            combine,
            dims,
        })
    }

    /// Number of points (saturating at `usize::MAX`, which [`Grid::from_table`] never reaches).
    pub fn len(&self) -> usize {
        self.dims
            .iter()
            .try_fold(1usize, |acc, dim| {
                acc.checked_mul(self.axes[dim[0]].values.len())
            })
            .unwrap_or(usize::MAX)
    }

    /// The dimensions of the points: lists of axes (indices into `axes`) that take their i-th
    /// values together, the last varying fastest (see [`Grid`]'s `dims`).
    pub fn dimensions(&self) -> &[Vec<usize>] {
        &self.dims
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values of point `index`, one per axis in axis order. Panics if `index >= len()`.
    pub fn point(&self, index: usize) -> Vec<Value> {
        let len = self.len();
        assert!(
            index < len,
            "grid point {index} is out of range: the grid has {len} points"
        );
        // Row-major over the dimensions, the last fastest; each axis of a dimension at its index.
        let mut at = vec![0; self.axes.len()];
        let mut rest = index;
        for dim in self.dims.iter().rev() {
            let n = self.axes[dim[0]].values.len();
            for &k in dim {
                at[k] = rest % n;
            }
            rest /= n;
        }
        self.axes
            .iter()
            .zip(at)
            .map(|(axis, i)| axis.values[i].clone())
            .collect()
    }

    /// All points in order.
    pub fn points(&self) -> impl Iterator<Item = Vec<Value>> + '_ {
        (0..self.len()).map(|index| self.point(index))
    }

    /// The `(path, value)` overrides of point `index`, with each `*` expanded to every index of
    /// that array in `doc` (`arm.links.*.E` -> `arm.links.0.E`, `arm.links.1.E`), in axis order.
    /// A `*` that `doc` cannot expand is passed through as written, so that [`apply_point`]
    /// reports it.
    pub fn overrides(&self, index: usize, doc: &Table) -> Vec<(String, Value)> {
        self.axes
            .iter()
            .zip(self.point(index))
            .flat_map(|(axis, value)| {
                let targets =
                    expand_path(&axis.path, doc).unwrap_or_else(|_| vec![axis.path.clone()]);
                targets.into_iter().map(move |path| (path, value.clone()))
            })
            .collect()
    }

    /// The axes' names, in axis order.
    pub fn names(&self) -> Vec<&str> {
        self.axes.iter().map(|axis| axis.name.as_str()).collect()
    }

    /// The axes' paths as written, in axis order.
    pub fn paths(&self) -> Vec<&str> {
        self.axes.iter().map(|axis| axis.path.as_str()).collect()
    }
}

/// A copy of `doc` with a point's overrides applied (see [`set_value`]).
pub fn apply_point(doc: &Table, overrides: &[(String, Value)]) -> Result<Table, ConfigError> {
    let mut out = doc.clone();
    for (path, value) in overrides {
        set_value(&mut out, path, value.clone())?;
    }
    Ok(out)
}

/// A number's value; `None` for anything else.
pub fn value_as_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Integer(i) => Some(*i as f64),
        Value::Float(f) => Some(*f),
        _ => None,
    }
}

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// What can be wrong with a `[grid]` table. Every variant is the user's input; `path` is the key
/// under `[grid]` (`trajectory.vm`, `sample.n`), shown as `grid.trajectory.vm`.
#[derive(Debug, thiserror::Error)]
pub enum GridError {
    #[error(
        "the [grid] table has no axes; give one, e.g. `trajectory.vm = [3.4558, 4.7124]` or \
         `trajectory.vm = {{ from = 3.0, to = 5.0, steps = 5 }}`"
    )]
    NoAxes,
    #[error("grid axis `{path}` has no values; give at least one")]
    EmptyAxis { path: String },
    #[error(
        "{}: unknown key `{key}`{}",
        grid_key(path),
        did_you_mean(key, allowed)
    )]
    UnknownKey {
        path: String,
        key: String,
        /// The keys allowed there.
        allowed: Vec<String>,
    },
    /// A value of the wrong type or out of range, a path that cannot be followed.
    #[error("{}: {message}", grid_key(path))]
    Invalid { path: String, message: String },
    #[error(
        "grid axes `{first}` and `{second}` are both named `{name}`; name one of them, e.g. \
         `\"{second}\" = {{ values = [..], name = \"...\" }}`"
    )]
    DuplicateName {
        name: String,
        first: String,
        second: String,
    },
    #[error("grid axis `{path}` is given twice (as a quoted key and as nested tables); keep one")]
    DuplicatePath { path: String },
    #[error(
        "grid axes `{first}` and `{second}` both set `{target}`; a parameter may be swept by \
         one axis only"
    )]
    Overlap {
        first: String,
        second: String,
        target: String,
    },
    #[error(
        "grid: combine = \"zip\" pairs axes of equal length, but {}; give them equal lengths or \
         use combine = \"product\"",
        fmt_lengths(lengths)
    )]
    ZipLengths { lengths: Vec<(String, usize)> },
    #[error(
        "grid: the product of the axes' lengths overflows ({}); use fewer values, or `sample`",
        fmt_lengths(lengths)
    )]
    TooManyPoints { lengths: Vec<(String, usize)> },
    #[error(
        "grid.zip: group {} zips axes of equal length, but {}; give them equal lengths",
        group + 1,
        fmt_lengths(lengths)
    )]
    GroupLengths {
        /// from 0, in the order `zip` lists the groups
        group: usize,
        lengths: Vec<(String, usize)>,
    },
}

impl GridError {
    /// The key under `[grid]` the error is about (`trajectory.vm`, `sample.n`), if one.
    pub fn path(&self) -> Option<&str> {
        match self {
            GridError::EmptyAxis { path }
            | GridError::UnknownKey { path, .. }
            | GridError::Invalid { path, .. }
            | GridError::DuplicatePath { path } => Some(path).filter(|p| !p.is_empty()),
            GridError::DuplicateName { second, .. } | GridError::Overlap { second, .. } => {
                Some(second)
            }
            GridError::GroupLengths { .. } => return Some("zip"),
            GridError::NoAxes | GridError::ZipLengths { .. } | GridError::TooManyPoints { .. } => {
                None
            }
        }
        .map(String::as_str)
    }
}

/// The 1-based line in a study's `text` of the `[grid]` key `path` (`trajectory.vm`, written as
/// one quoted key or as dotted/nested keys), or of the deepest part of it the file writes; of the
/// `[grid]` header when `path` is `None`. `None` where the file does not write it (a `--set`).
pub fn grid_line(text: &str, path: Option<&str>) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    fn find(table: &DeTable, prefix: &str, path: &str) -> Option<usize> {
        for (key, value) in table.iter() {
            let here = if prefix.is_empty() {
                key.get_ref().to_string()
            } else {
                format!("{prefix}.{}", key.get_ref())
            };
            if here == path {
                return Some(key.span().start);
            }
            if path.starts_with(&format!("{here}.")) {
                return match value.get_ref() {
                    DeValue::Table(t) => find(t, &here, path).or(Some(key.span().start)),
                    _ => Some(key.span().start),
                };
            }
        }
        None
    }
    let doc = DeTable::parse(text).ok()?;
    let (key, value) = doc.get_ref().iter().find(|(k, _)| k.get_ref() == "grid")?;
    let offset = match (path, value.get_ref()) {
        (None, _) => key.span().start,
        (Some(path), DeValue::Table(t)) => find(t, "", path)?,
        (Some(_), _) => return None,
    };
    let before = text.get(..offset).unwrap_or(text);
    Some(before.matches('\n').count() + 1)
}

/// The last `--set` (as `(path, value)`) that wrote the `[grid]` key `path` (`trajectory.t_f`),
/// a key inside it (`grid.trajectory.t_f.from`) or a table above it (`grid`); for an error about
/// the whole grid (`path` is `None`), the last `--set` of anything under `grid`. `None` where the
/// file alone is to blame.
pub fn grid_set<'a>(
    sets: &'a [(String, String)],
    path: Option<&str>,
) -> Option<&'a (String, String)> {
    sets.iter().rev().find(|(set, _)| {
        let rel = match set.strip_prefix("grid") {
            Some("") => "",
            Some(rest) => match rest.strip_prefix('.') {
                Some(rel) => rel,
                None => return false,
            },
            None => return false,
        };
        match path {
            None => true,
            Some(path) => {
                rel.is_empty()
                    || rel == path
                    || rel.starts_with(&format!("{path}."))
                    || path.starts_with(&format!("{rel}."))
            }
        }
    })
}

fn grid_key(path: &str) -> String {
    if path.is_empty() {
        "grid".to_string()
    } else {
        format!("grid.{path}")
    }
}

fn did_you_mean(key: &str, allowed: &[String]) -> String {
    let list = allowed
        .iter()
        .map(|a| format!("`{a}`"))
        .collect::<Vec<_>>()
        .join(", ");
    match closest(key, allowed.iter().map(String::as_str)) {
        Some(s) => format!("; did you mean `{s}`? (allowed: {list})"),
        None => format!("; allowed: {list}"),
    }
}

/// The candidate most like `word`: case-insensitive Jaro-Winkler >= 0.8 as `config` suggests
/// keys, or one edit or swap away, which catches short words (`zpi` -> `zip`) that Jaro-Winkler
/// scores low.
pub(crate) fn closest<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<&'a str> {
    let word = word.to_lowercase();
    candidates
        .into_iter()
        .map(|c| {
            let c_lower = c.to_lowercase();
            let score = strsim::jaro_winkler(&word, &c_lower);
            let near = strsim::damerau_levenshtein(&word, &c_lower) <= 1;
            (score, near, c)
        })
        .filter(|(score, near, _)| *score >= 0.8 || *near)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, _, c)| c)
}

fn fmt_lengths(lengths: &[(String, usize)]) -> String {
    lengths
        .iter()
        .map(|(path, n)| format!("`{path}` has {n} value{}", if *n == 1 { "" } else { "s" }))
        .collect::<Vec<_>>()
        .join(", ")
}

fn lengths(axes: &[Axis]) -> Vec<(String, usize)> {
    axes.iter()
        .map(|axis| (axis.path.clone(), axis.values.len()))
        .collect()
}

fn invalid(path: &str, message: impl Into<String>) -> GridError {
    GridError::Invalid {
        path: path.to_string(),
        message: message.into(),
    }
}

fn unknown_key(path: &str, key: &str, allowed: &[&str]) -> GridError {
    GridError::UnknownKey {
        path: path.to_string(),
        key: key.to_string(),
        allowed: allowed.iter().map(|a| a.to_string()).collect(),
    }
}

// ---------------------------------------------------------------------------------------------
// Reading the table
// ---------------------------------------------------------------------------------------------

/// An axis as read, before its values are made.
struct AxisSpec {
    path: String,
    name: Option<String>,
    source: Source,
}

enum Source {
    List(Vec<Value>),
    Range(AxisRange),
}

/// Walk `[grid]` (or a table nested in it at `prefix`) and read every axis below it.
fn collect_axes(table: &Table, prefix: &str, out: &mut Vec<AxisSpec>) -> Result<(), GridError> {
    let top = prefix.is_empty();
    for (key, value) in table {
        if top && RESERVED_KEYS.contains(&key.as_str()) {
            continue;
        }
        let path = if top {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        // A misspelt reserved key would otherwise read as an axis or as a stray scalar.
        let looks_reserved = top
            && closest(key, RESERVED_KEYS.iter().copied()).is_some()
            && match value {
                // `zpi = [["a", "b"]]`: groups of axis names, not a list of values
                Value::Array(items) => {
                    !items.is_empty()
                        && items.iter().all(|item| {
                            matches!(item, Value::Array(names) if names.iter().all(Value::is_str))
                        })
                }
                Value::Table(t) => {
                    !t.is_empty() && t.keys().all(|k| SAMPLE_KEYS.contains(&k.as_str()))
                }
                _ => true,
            };
        if looks_reserved {
            return Err(unknown_key("", key, RESERVED_KEYS));
        }
        match value {
            Value::Array(items) => out.push(AxisSpec {
                path: path.clone(),
                name: None,
                source: Source::List(list_values(&path, items)?),
            }),
            Value::Table(t) if is_axis_table(t) => out.push(axis_table(&path, t)?),
            Value::Table(t) => collect_axes(t, &path, out)?,
            other => {
                return Err(invalid(
                    &path,
                    format!(
                        "found {}, but an axis is a list `[..]`, a range `{{ from = .., to = .., \
                         steps = .. }}` or `{{ values = [..], name = \"..\" }}`",
                        describe(other)
                    ),
                ))
            }
        }
    }
    Ok(())
}

/// A table that is an axis, not a level of a dotted path: it has an axis key, or it is empty, or
/// it holds only scalars under a key like an axis key (a range with misspelt keys).
fn is_axis_table(table: &Table) -> bool {
    let all_scalars = !table
        .values()
        .any(|v| matches!(v, Value::Table(_) | Value::Array(_)));
    table.keys().any(|k| AXIS_KEYS.contains(&k.as_str()))
        || table.is_empty()
        || (all_scalars
            && table
                .keys()
                .any(|k| closest(k, AXIS_KEYS.iter().copied()).is_some()))
}

fn axis_table(path: &str, table: &Table) -> Result<AxisSpec, GridError> {
    if let Some(key) = table.keys().find(|k| !AXIS_KEYS.contains(&k.as_str())) {
        return Err(unknown_key(path, key, AXIS_KEYS));
    }
    let name = match table.get("name") {
        None => None,
        Some(Value::String(s)) if !s.trim().is_empty() => Some(s.trim().to_string()),
        Some(other) => {
            return Err(invalid(
                path,
                format!(
                    "`name` must be a non-empty string, found {}",
                    describe(other)
                ),
            ))
        }
    };
    if let Some(values) = table.get("values") {
        if let Some(key) = ["from", "to", "steps", "log"]
            .iter()
            .find(|k| table.contains_key(**k))
        {
            return Err(invalid(
                path,
                format!(
                    "`values` lists the values itself; it does not go with `{key}` (give either \
                     `values = [..]` or `from`, `to`, `steps`)"
                ),
            ));
        }
        let Value::Array(items) = values else {
            return Err(invalid(
                path,
                format!("`values` must be a list `[..]`, found {}", describe(values)),
            ));
        };
        return Ok(AxisSpec {
            path: path.to_string(),
            name,
            source: Source::List(list_values(path, items)?),
        });
    }
    let number = |key: &str| -> Result<f64, GridError> {
        match table.get(key) {
            None => Err(invalid(
                path,
                format!(
                    "`{key}` is missing: an axis is a range `{{ from = .., to = .., steps = .. }}` \
                     or `{{ values = [..] }}`"
                ),
            )),
            Some(Value::Integer(i)) => Ok(*i as f64),
            Some(Value::Float(f)) if f.is_finite() => Ok(*f),
            Some(other) => Err(invalid(
                path,
                format!("`{key}` must be a finite number, found {}", describe(other)),
            )),
        }
    };
    let from = number("from")?;
    let to = number("to")?;
    let log = match table.get("log") {
        None => false,
        Some(Value::Boolean(b)) => *b,
        Some(other) => {
            return Err(invalid(
                path,
                format!("`log` must be true or false, found {}", describe(other)),
            ))
        }
    };
    if log && (from <= 0.0 || to <= 0.0) {
        return Err(invalid(
            path,
            format!(
                "with `log = true`, `from` and `to` must be > 0, found from = {from}, to = {to}"
            ),
        ));
    }
    let steps = table
        .get("steps")
        .map(|v| positive_count(path, "steps", v))
        .transpose()?;
    Ok(AxisSpec {
        path: path.to_string(),
        name,
        source: Source::Range(AxisRange {
            from,
            to,
            steps,
            log,
        }),
    })
}

/// A whole number from 1 to [`MAX_AXIS_VALUES`].
fn positive_count(path: &str, key: &str, value: &Value) -> Result<usize, GridError> {
    match value {
        Value::Integer(i) if *i >= 1 && *i as u64 <= MAX_AXIS_VALUES as u64 => Ok(*i as usize),
        Value::Integer(i) if *i >= 1 => Err(invalid(
            path,
            format!("`{key}` may be at most {MAX_AXIS_VALUES}, found {i}"),
        )),
        other => Err(invalid(
            path,
            format!(
                "`{key}` must be a positive integer, found {}",
                describe(other)
            ),
        )),
    }
}

/// The values of a list axis: at least one, of one kind (numbers, strings, booleans or arrays).
fn list_values(path: &str, items: &[Value]) -> Result<Vec<Value>, GridError> {
    if items.is_empty() {
        return Err(GridError::EmptyAxis {
            path: path.to_string(),
        });
    }
    if items.len() > MAX_AXIS_VALUES {
        return Err(invalid(
            path,
            format!(
                "{} values; an axis may have at most {MAX_AXIS_VALUES}",
                items.len()
            ),
        ));
    }
    let kind = |v: &Value| match v {
        Value::Integer(_) | Value::Float(_) => Some("a number"),
        Value::String(_) => Some("a string"),
        Value::Boolean(_) => Some("a boolean"),
        Value::Array(_) => Some("an array"),
        Value::Table(_) | Value::Datetime(_) => None,
    };
    let first = &items[0];
    for item in items {
        let Some(this) = kind(item) else {
            return Err(invalid(
                path,
                format!(
                    "values must be numbers, strings, booleans or arrays, found {}",
                    describe(item)
                ),
            ));
        };
        if Some(this) != kind(first) {
            return Err(invalid(
                path,
                format!(
                    "values mix {} and {this} ({first} and {item}); give values of one kind",
                    kind(first).unwrap_or("?")
                ),
            ));
        }
    }
    Ok(items.to_vec())
}

fn parse_combine(value: &Value) -> Result<Combine, GridError> {
    match value {
        Value::String(s) if s == "product" => Ok(Combine::Product),
        Value::String(s) if s == "zip" => Ok(Combine::Zip),
        Value::String(s) => Err(invalid(
            "combine",
            format!(
                "`{s}` is not a way to combine axes{}",
                one_of(s, COMBINE_NAMES)
            ),
        )),
        other => Err(invalid(
            "combine",
            format!("must be \"product\" or \"zip\", found {}", describe(other)),
        )),
    }
}

/// `zip = [["a", "b"], ["c", "d", "e"]]`: groups of two or more axes, each named by its path
/// as written under `[grid]` or by its name; resolved against the axes by [`group_dims`].
fn parse_zip(value: &Value) -> Result<Vec<Vec<String>>, GridError> {
    let example =
        "e.g. `zip = [[\"arm.links.0.section.width\", \"arm.links.0.section.thickness\"]]`";
    let Value::Array(groups) = value else {
        return Err(invalid(
            "zip",
            format!(
                "must be a list of groups, each a list of two or more axes ({example}); found {}",
                describe(value)
            ),
        ));
    };
    groups
        .iter()
        .enumerate()
        .map(|(g, group)| {
            let names = match group {
                Value::Array(items) => items
                    .iter()
                    .map(|item| match item {
                        Value::String(s) => Ok(s.clone()),
                        other => Err(other),
                    })
                    .collect::<Result<Vec<String>, &Value>>(),
                other => Err(other),
            };
            match names {
                Ok(names) if names.len() >= 2 => Ok(names),
                Ok(names) => Err(invalid(
                    "zip",
                    format!(
                        "group {} lists {} ax{}; a group zips two or more axes ({example})",
                        g + 1,
                        names.len(),
                        if names.len() == 1 { "is" } else { "es" }
                    ),
                )),
                Err(found) => Err(invalid(
                    "zip",
                    format!(
                        "group {} must be a list of axis names or paths (strings), found {} \
                         ({example})",
                        g + 1,
                        describe(found)
                    ),
                )),
            }
        })
        .collect()
}

/// The dimensions of a grid with `zip` groups: every axis named by a group (by its path as
/// written, or else by its name), in at most one group, the axes of a group of equal length; a
/// group sits where its first axis (in axis order) is, its axes in axis order, and every other
/// axis is a dimension of its own.
fn group_dims(axes: &[Axis], groups: &[Vec<String>]) -> Result<Vec<Vec<usize>>, GridError> {
    let mut group_of: Vec<Option<usize>> = vec![None; axes.len()];
    for (g, group) in groups.iter().enumerate() {
        for entry in group {
            let k = axes
                .iter()
                .position(|a| a.path == *entry)
                .or_else(|| axes.iter().position(|a| a.name == *entry));
            let Some(k) = k else {
                let known: Vec<String> = axes
                    .iter()
                    .map(|a| format!("`{}` ({})", a.path, a.name))
                    .collect();
                let candidates = axes.iter().flat_map(|a| [a.path.as_str(), a.name.as_str()]);
                let hint = closest(entry, candidates)
                    .map(|c| format!("did you mean `{c}`? "))
                    .unwrap_or_default();
                return Err(invalid(
                    "zip",
                    format!(
                        "group {}: `{entry}` is not an axis of the grid; {hint}axes (path and \
                         name): {}",
                        g + 1,
                        known.join(", ")
                    ),
                ));
            };
            match group_of[k] {
                Some(h) if h == g => {
                    return Err(invalid(
                        "zip",
                        format!("group {}: `{entry}` is listed twice", g + 1),
                    ))
                }
                Some(h) => {
                    return Err(invalid(
                        "zip",
                        format!(
                            "`{entry}` is in groups {} and {}; an axis is zipped in one group",
                            h + 1,
                            g + 1
                        ),
                    ))
                }
                None => group_of[k] = Some(g),
            }
        }
    }
    for g in 0..groups.len() {
        let members: Vec<usize> = (0..axes.len())
            .filter(|&k| group_of[k] == Some(g))
            .collect();
        let first = axes[members[0]].values.len();
        if members.iter().any(|&k| axes[k].values.len() != first) {
            return Err(GridError::GroupLengths {
                group: g,
                lengths: members
                    .iter()
                    .map(|&k| (axes[k].path.clone(), axes[k].values.len()))
                    .collect(),
            });
        }
    }
    let mut dims: Vec<Vec<usize>> = Vec::new();
    let mut placed = vec![false; groups.len()];
    for k in 0..axes.len() {
        match group_of[k] {
            None => dims.push(vec![k]),
            Some(g) if !placed[g] => {
                placed[g] = true;
                dims.push(
                    (k..axes.len())
                        .filter(|&m| group_of[m] == Some(g))
                        .collect(),
                );
            }
            Some(_) => {}
        }
    }
    Ok(dims)
}

fn parse_sample(value: &Value) -> Result<Combine, GridError> {
    let Value::Table(table) = value else {
        return Err(invalid(
            "sample",
            format!(
                "must be a table `{{ n = .., seed = .., method = \"lhs\" }}`, found {}",
                describe(value)
            ),
        ));
    };
    if let Some(key) = table.keys().find(|k| !SAMPLE_KEYS.contains(&k.as_str())) {
        return Err(unknown_key("sample", key, SAMPLE_KEYS));
    }
    let n = match table.get("n") {
        Some(v) => positive_count("sample", "n", v)?,
        None => return Err(invalid("sample", "`n` is missing: how many points to draw")),
    };
    let seed = match table.get("seed") {
        None => 0,
        Some(Value::Integer(i)) if *i >= 0 => *i as u64,
        Some(other) => {
            return Err(invalid(
                "sample",
                format!("`seed` must be an integer >= 0, found {}", describe(other)),
            ))
        }
    };
    let method = match table.get("method") {
        None => SampleMethod::Lhs,
        Some(Value::String(s)) if s == "lhs" => SampleMethod::Lhs,
        Some(Value::String(s)) if s == "uniform" => SampleMethod::Uniform,
        Some(Value::String(s)) => {
            return Err(invalid(
                "sample.method",
                format!("`{s}` is not a sampling method{}", one_of(s, METHOD_NAMES)),
            ))
        }
        Some(other) => {
            return Err(invalid(
                "sample.method",
                format!("must be \"lhs\" or \"uniform\", found {}", describe(other)),
            ))
        }
    };
    Ok(Combine::Sample { n, seed, method })
}

/// "; did you mean `x`? (allowed: ...)" or "; allowed: ..." for a word among fixed names.
fn one_of(word: &str, names: &[&str]) -> String {
    did_you_mean(
        word,
        &names.iter().map(|n| n.to_string()).collect::<Vec<_>>(),
    )
}

/// A value as the user wrote it, with its type: `-3 (an integer)`.
fn describe(value: &Value) -> String {
    let kind = match value {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a number",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => return "a table".to_string(),
    };
    format!("{value} ({kind})")
}

// ---------------------------------------------------------------------------------------------
// Paths
// ---------------------------------------------------------------------------------------------

/// The last key of the path, with any indices after it (`*` dropped).
fn default_name(path: &str) -> String {
    let segs: Vec<&str> = path.split('.').collect();
    let is_key = |s: &&str| *s != "*" && s.parse::<usize>().is_err();
    let start = segs.iter().rposition(is_key).unwrap_or(0);
    segs[start..]
        .iter()
        .filter(|s| **s != "*")
        .copied()
        .collect::<Vec<_>>()
        .join(".")
}

fn check_path(path: &str) -> Result<(), GridError> {
    for seg in path.split('.') {
        if seg.is_empty() {
            return Err(invalid(
                path,
                format!(
                    "the path `{path}` has an empty key; write keys separated by single dots, \
                     e.g. `arm.links.1.E`"
                ),
            ));
        }
        if seg != "*" && seg.contains('*') {
            return Err(invalid(
                path,
                format!("`{seg}`: `*` stands for a whole key (every entry of an array), as in `arm.links.*.E`"),
            ));
        }
    }
    Ok(())
}

/// The concrete paths a path stands for in `doc`: itself without `*`, else one per array entry.
fn expand_path(path: &str, doc: &Table) -> Result<Vec<String>, String> {
    let segs: Vec<String> = path.split('.').map(str::to_string).collect();
    let mut out = Vec::new();
    expand_into(segs, doc, &mut out)?;
    Ok(out)
}

fn expand_into(segs: Vec<String>, doc: &Table, out: &mut Vec<String>) -> Result<(), String> {
    let Some(star) = segs.iter().position(|s| s == "*") else {
        out.push(segs.join("."));
        return Ok(());
    };
    let prefix = segs[..star].join(".");
    let len = match lookup(doc, &segs[..star]) {
        Some(Value::Array(items)) if !items.is_empty() => items.len(),
        Some(Value::Array(_)) => {
            return Err(format!(
                "`{prefix}` is empty in the scenario, so `*` has no entries to stand for"
            ))
        }
        Some(other) => {
            return Err(format!(
                "`{prefix}` is {} in the scenario, not an array; `*` stands for every entry of an array",
                describe(other)
            ))
        }
        None if star == 0 => {
            return Err(
                "`*` cannot be the first key: the scenario's top level is a table".to_string(),
            )
        }
        None => {
            return Err(format!(
                "`{prefix}` is not in the scenario, so `*` has no entries to stand for"
            ))
        }
    };
    for index in 0..len {
        let mut concrete = segs.clone();
        concrete[star] = index.to_string();
        expand_into(concrete, doc, out)?;
    }
    Ok(())
}

/// The value at a path of keys and array indices, if all of it exists.
fn lookup<'a>(doc: &'a Table, segs: &[String]) -> Option<&'a Value> {
    let (first, rest) = segs.split_first()?;
    let mut node = doc.get(first)?;
    for seg in rest {
        node = match node {
            Value::Table(t) => t.get(seg)?,
            Value::Array(items) => items.get(seg.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(node)
}

/// Every `*` must expand in `doc`, and no two axes may set the same parameter (or one inside
/// another's). Sorting the targets puts every target right after the targets that are prefixes
/// of it, so one pass with a stack of the open prefixes finds any overlap in O(T log T) for T
/// targets: a `*` over a long array makes T large, and comparing all pairs would be quadratic.
fn check_targets(axes: &[Axis], doc: &Table) -> Result<(), GridError> {
    let mut targets: Vec<(Vec<String>, usize)> = Vec::new();
    for (index, axis) in axes.iter().enumerate() {
        let expanded = expand_path(&axis.path, doc).map_err(|m| invalid(&axis.path, m))?;
        for target in expanded {
            targets.push((target.split('.').map(str::to_string).collect(), index));
        }
    }
    targets.sort();
    // Targets that are prefixes of the current one, shortest first.
    let mut open: Vec<&(Vec<String>, usize)> = Vec::new();
    for current in &targets {
        while open
            .last()
            .is_some_and(|prefix| !current.0.starts_with(&prefix.0))
        {
            open.pop();
        }
        if let Some(other) = open.iter().find(|prefix| prefix.1 != current.1) {
            let (first, second) = (other.1.min(current.1), other.1.max(current.1));
            return Err(GridError::Overlap {
                first: axes[first].path.clone(),
                second: axes[second].path.clone(),
                target: other.0.join("."),
            });
        }
        open.push(current);
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Sampling
// ---------------------------------------------------------------------------------------------

/// `n` draws per range, one column per range, as the module docs describe.
fn draw(ranges: &[AxisRange], n: usize, seed: u64, method: SampleMethod) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    match method {
        SampleMethod::Lhs => ranges
            .iter()
            .map(|range| {
                let strata = permutation(n, &mut rng);
                strata
                    .iter()
                    .map(|&stratum| range.draw_at((stratum as f64 + unit(&mut rng)) / n as f64))
                    .collect()
            })
            .collect(),
        SampleMethod::Uniform => {
            let mut columns = vec![Vec::with_capacity(n); ranges.len()];
            for _ in 0..n {
                for (column, range) in columns.iter_mut().zip(ranges) {
                    column.push(range.draw_at(unit(&mut rng)));
                }
            }
            columns
        }
    }
}

/// Uniform in [0, 1) from the top 53 bits.
fn unit(rng: &mut impl Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform in `0..bound` (bound > 0), without modulo bias: reject the low `2^64 mod bound` values.
fn below(rng: &mut impl Rng, bound: u64) -> u64 {
    let threshold = bound.wrapping_neg() % bound;
    loop {
        let x = rng.next_u64();
        if x >= threshold {
            return x % bound;
        }
    }
}

/// A random permutation of `0..n`, Fisher-Yates from the top.
fn permutation(n: usize, rng: &mut impl Rng) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = below(rng, i as u64 + 1) as usize;
        perm.swap(i, j);
    }
    perm
}
