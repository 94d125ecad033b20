//! A sweep before it runs: the scenario document, its grid, the (point, model) items, what each
//! point resolves to and what it will cost. It knows nothing of threads, files or pictures.

use super::grid::{
    apply_point, closest, grid_line, grid_set, value_as_f64, Combine, Grid, GridError,
};
use crate::config::{self, parse_model, Config, ConfigError};
use crate::simulate::{Scenario, SimError};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use toml::{Table, Value};

/// Why a sweep cannot be planned. All of these are the user's input.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// boxed: a config error carries its file text's location and is large
    #[error(transparent)]
    Config(Box<ConfigError>),
    /// `line`: of the axis (or reserved key) in the file, of `[grid]` for the whole table.
    #[error("{origin}{}: {source}", line.map(|l| format!(", line {l}")).unwrap_or_default())]
    Grid {
        origin: String,
        line: Option<usize>,
        #[source]
        source: GridError,
    },
    #[error("{origin}: `sweep run` needs a [grid] table (for one point use `sweep simulate`)")]
    NoGrid { origin: String },
    #[error("{origin}: output.{path}: {message}")]
    Output {
        origin: String,
        path: String,
        message: String,
    },
    #[error("{origin}: simulation.models: {source}")]
    Model {
        origin: String,
        #[source]
        source: Box<ConfigError>,
    },
}

impl From<ConfigError> for PlanError {
    fn from(e: ConfigError) -> Self {
        PlanError::Config(Box::new(e))
    }
}

/// One `[[output.heatmap]]`: a metric of one model over two axes.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HeatmapSpec {
    /// axis name along x
    pub x: String,
    /// axis name along y
    pub y: String,
    /// a metric column of results.csv, e.g. `err_pct_2`, `tip_err_max`
    pub metric: String,
    /// model whose metric is drawn, e.g. `FF`
    pub model: String,
    /// fix the other axes at these values
    #[serde(default)]
    pub at: Option<Table>,
    /// or combine over them: `max`, `min`, `mean`
    #[serde(default)]
    pub reduce: Option<String>,
    /// file stem, default `heatmap_<metric>_<model>`
    #[serde(default)]
    pub name: Option<String>,
}

/// How a heatmap treats the axes it does not show.
#[derive(Debug, Clone, PartialEq)]
pub enum Slice {
    /// the value index of each axis (None for the two shown)
    At(Vec<Option<usize>>),
    Reduce(Reduce),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reduce {
    Max,
    Min,
    Mean,
}

/// A heatmap spec checked against the grid.
#[derive(Debug, Clone)]
pub struct Heatmap {
    pub spec: HeatmapSpec,
    pub x_axis: usize,
    pub y_axis: usize,
    pub model_index: usize,
    pub slice: Slice,
    pub stem: String,
}

#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputTable {
    #[serde(default)]
    heatmap: Vec<HeatmapSpec>,
}

/// A point of the grid, resolved.
#[derive(Debug, Clone)]
pub struct PointSetup {
    /// the values of the axes, in axis order
    pub values: Vec<Value>,
    /// the scenario, or why the point cannot exist
    pub scenario: Result<Scenario, String>,
    /// derived trajectory quantities, in [`Plan::derived_names`] order (NaN when invalid)
    pub derived: Vec<f64>,
}

/// The sweep: everything needed to run any item, in any order, on any thread.
#[derive(Debug)]
pub struct Plan {
    /// the file as given (for messages)
    pub origin: String,
    /// the scenario document with `--set` overrides applied
    pub doc: Table,
    /// the validated base scenario
    pub base: Config,
    pub grid: Grid,
    pub models: Vec<String>,
    pub heatmaps: Vec<Heatmap>,
    /// names of the derived columns (`vm_1`, `t_acc_1`, ..., `t_f` not given by the user)
    pub derived_names: Vec<String>,
    base_dir: PathBuf,
    /// the study's text and `--set` overrides, as given (a shard's manifest carries them)
    pub text: String,
    pub sets: Vec<(String, String)>,
    /// omega_max by (arm, model, initial state, q_start, actuation kind): a grid over the
    /// trajectory shares it across points
    step_cache: Mutex<HashMap<String, f64>>,
}

impl Plan {
    /// Read `path`, apply `sets`, validate the base scenario, expand the grid.
    pub fn load(path: &Path, sets: &[(String, String)]) -> Result<Plan, PlanError> {
        let (text, base_dir) = config::read_study(path)?;
        Plan::from_toml_str(&text, &path.display().to_string(), &base_dir, sets)
    }

    /// As [`Plan::load`] on text already read.
    pub fn from_toml_str(
        text: &str,
        origin: &str,
        base_dir: &Path,
        sets: &[(String, String)],
    ) -> Result<Plan, PlanError> {
        // The base must stand on its own: this gives errors with file, line and key.
        let base = Config::from_toml_str(text, origin, base_dir, sets)?;
        let mut doc: Table = text.parse().map_err(|_| ConfigError::Set {
            arg: origin.to_string(),
            message: "unreadable after validation".into(),
        })?;
        for (path, value) in sets {
            config::apply_set(&mut doc, path, value)?;
        }
        let origin_s = origin.to_string();
        let grid_table = base.grid.clone().ok_or_else(|| PlanError::NoGrid {
            origin: origin_s.clone(),
        })?;
        // An error in what a `--set grid...` wrote is the command line's, not the file's.
        let grid_error = |source: GridError| match grid_set(sets, source.path()) {
            Some((path, value)) => PlanError::Grid {
                origin: format!("--set `{path}={value}`"),
                line: None,
                source,
            },
            None => PlanError::Grid {
                origin: origin_s.clone(),
                line: grid_line(text, source.path()),
                source,
            },
        };
        let grid = Grid::from_table(&grid_table, &doc).map_err(grid_error)?;
        // Before anything runs: an axis that sets nothing would make every point invalid.
        check_axis_paths(&grid, &doc, base_dir).map_err(grid_error)?;
        let models = base.simulation.models.clone();
        for m in &models {
            parse_model(m, base.n_links()).map_err(|source| PlanError::Model {
                origin: origin_s.clone(),
                source: Box::new(source),
            })?;
        }
        let derived_names = derived_names(&base, &grid);
        let mut plan = Plan {
            origin: origin_s,
            doc,
            base,
            grid,
            models,
            heatmaps: vec![],
            derived_names,
            base_dir: base_dir.to_path_buf(),
            text: text.to_string(),
            sets: sets.to_vec(),
            step_cache: Mutex::new(HashMap::new()),
        };
        plan.heatmaps = plan.resolve_heatmaps()?;
        Ok(plan)
    }

    /// Where relative paths of the study start.
    pub fn base_dir(&self) -> &Path {
        &self.base_dir
    }

    pub fn n_points(&self) -> usize {
        self.grid.len()
    }

    pub fn n_items(&self) -> usize {
        self.grid.len() * self.models.len()
    }

    pub fn n_links(&self) -> usize {
        self.base.n_links()
    }

    /// Axis names, in grid order (the axis columns of every output).
    pub fn axis_names(&self) -> Vec<String> {
        self.grid.axes.iter().map(|a| a.name.clone()).collect()
    }

    /// Whether the grid is a Cartesian product (heatmaps, domain maps and boundaries need one).
    pub fn is_product(&self) -> bool {
        matches!(self.grid.combine, Combine::Product)
    }

    /// Axis value indices of a product-grid point (last axis fastest).
    pub fn coords(&self, point: usize) -> Vec<usize> {
        let mut rest = point;
        let mut c = vec![0; self.grid.axes.len()];
        for (k, axis) in self.grid.axes.iter().enumerate().rev() {
            let len = axis.values.len().max(1);
            c[k] = rest % len;
            rest /= len;
        }
        c
    }

    /// Axis values of a point as numbers (NaN for a non-numeric axis).
    pub fn axis_values(&self, point: usize) -> Vec<f64> {
        self.grid
            .point(point)
            .iter()
            .map(|v| value_as_f64(v).unwrap_or(f64::NAN))
            .collect()
    }

    /// Resolve one point: apply its overrides, validate, build the scenario. An impossible
    /// point is not an error of the sweep; it is a point with a reason.
    pub fn setup(&self, point: usize) -> PointSetup {
        let values = self.grid.point(point);
        let nan = vec![f64::NAN; self.derived_names.len()];
        let scenario = self
            .point_config(point)
            .and_then(|cfg| Scenario::from_config(&cfg).map_err(|e| e.to_string()));
        let derived = match &scenario {
            Ok(s) => self.derived_values(s),
            Err(_) => nan,
        };
        PointSetup {
            values,
            scenario,
            derived,
        }
    }

    /// The full config of one point.
    pub fn point_config(&self, point: usize) -> Result<Config, String> {
        let overrides = self.grid.overrides(point, &self.doc);
        let doc = apply_point(&self.doc, &overrides).map_err(|e| match e {
            // the point's value, not a `--set` the user gave
            ConfigError::Set { arg, message } => format!("grid value `{arg}`: {message}"),
            other => other.to_string(),
        })?;
        config::from_table(doc, &self.base_dir).map_err(|e| e.to_string())
    }

    fn derived_values(&self, s: &Scenario) -> Vec<f64> {
        let n = self.n_links();
        let mut out = Vec::with_capacity(self.derived_names.len());
        for name in &self.derived_names {
            let v = if name == "t_f" {
                s.trajectory.t_f()
            } else {
                let (key, j) = name.rsplit_once('_').expect("derived names are key_j");
                let j: usize = j.parse::<usize>().expect("joint index") - 1;
                match s.trajectory.trapezoid() {
                    Some(tz) if j < n => {
                        if key == "vm" {
                            tz[j].vm
                        } else {
                            tz[j].t_acc
                        }
                    }
                    _ => f64::NAN,
                }
            };
            out.push(v);
        }
        out
    }

    /// Estimated RK4 steps of one item, the cost unit of `validate` and of shard balancing:
    /// for RK4 the steps a completed run takes (`t_end / dt` and one more per interval a kink,
    /// a sample time or `t_f` splits), for Dormand-Prince `t_end / sample_dt`. The highest frequency is computed once per distinct arm and model.
    pub fn estimate_steps(&self, scenario: &Scenario, model: &str) -> Result<u64, SimError> {
        use crate::simulate::{Integrator, StepSize};
        let flexible = crate::simulate::parse_model(model, scenario.arm.links.len())?;
        let chain_for = || crate::arm::Chain::new(&scenario.arm, &flexible);
        let dt = match scenario.integrator {
            Integrator::Rk4(StepSize::Fixed(dt)) => dt.min(scenario.sample_dt),
            _ => {
                let key = format!(
                    "{:?}|{model}|{:?}|{:?}|{:?}",
                    scenario.arm,
                    scenario.initial,
                    scenario.trajectory.q_start(),
                    std::mem::discriminant(&scenario.actuation)
                );
                let cached = self
                    .step_cache
                    .lock()
                    .ok()
                    .and_then(|c| c.get(&key).copied());
                let dt = match cached {
                    Some(dt) => dt,
                    None => {
                        let chain = chain_for();
                        let x0 = scenario.initial_coordinates(&chain)?;
                        let (dt, _) = scenario.step_for(&chain, &x0);
                        if let Ok(mut c) = self.step_cache.lock() {
                            c.insert(key, dt);
                        }
                        dt
                    }
                };
                dt
            }
        };
        Ok(match scenario.integrator {
            // exactly what the run takes when it completes: equal steps between the stops
            // (kinks, samples, t_f), so a kink adds a step
            Integrator::Rk4(_) => {
                crate::integrate::rk4_step_count(dt, 0.0, scenario.t_end, &scenario.stops()) as u64
            }
            // adaptive: the steps are not known before the run; one per sample interval
            Integrator::Dopri5 { .. } => (scenario.t_end / dt).ceil().max(1.0) as u64,
        })
    }

    fn resolve_heatmaps(&self) -> Result<Vec<Heatmap>, PlanError> {
        let Some(table) = self.base.output.clone() else {
            return Ok(vec![]);
        };
        let fail = |path: String, message: String| PlanError::Output {
            origin: self.origin.clone(),
            path,
            message,
        };
        let out: OutputTable = Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| fail(String::new(), e.message().to_string()))?;
        let names = self.axis_names();
        let find = |what: &str, i: usize, name: &str| {
            names.iter().position(|n| n == name).ok_or_else(|| {
                fail(
                    format!("heatmap.{i}.{what}"),
                    format!(
                        "`{name}` is not an axis of the grid; axes: {}",
                        names.join(", ")
                    ),
                )
            })
        };
        let mut maps = vec![];
        for (i, spec) in out.heatmap.into_iter().enumerate() {
            let x_axis = find("x", i, &spec.x)?;
            let y_axis = find("y", i, &spec.y)?;
            if x_axis == y_axis {
                return Err(fail(
                    format!("heatmap.{i}.y"),
                    "x and y are the same axis".into(),
                ));
            }
            let model_index = self
                .models
                .iter()
                .position(|m| *m == spec.model)
                .ok_or_else(|| {
                    fail(
                        format!("heatmap.{i}.model"),
                        format!(
                            "`{}` is not among simulation.models ({})",
                            spec.model,
                            self.models.join(", ")
                        ),
                    )
                })?;
            let columns = metric_columns(self.n_links());
            if !columns.contains(&spec.metric) {
                let near = columns
                    .iter()
                    .min_by(|a, b| {
                        strsim::levenshtein(a, &spec.metric)
                            .cmp(&strsim::levenshtein(b, &spec.metric))
                    })
                    .cloned()
                    .unwrap_or_default();
                return Err(fail(
                    format!("heatmap.{i}.metric"),
                    format!(
                        "`{}` is not a metric column; did you mean `{near}`?",
                        spec.metric
                    ),
                ));
            }
            if !self.is_product() {
                return Err(fail(
                    format!("heatmap.{i}"),
                    "heatmaps need a product grid (not zip, `zip` groups or sample)".into(),
                ));
            }
            let others: Vec<usize> = (0..names.len())
                .filter(|k| *k != x_axis && *k != y_axis)
                .collect();
            let slice = match (&spec.at, &spec.reduce) {
                (Some(_), Some(_)) => {
                    return Err(fail(
                        format!("heatmap.{i}"),
                        "give `at` or `reduce`, not both".into(),
                    ))
                }
                (None, Some(r)) => Slice::Reduce(match r.as_str() {
                    "max" => Reduce::Max,
                    "min" => Reduce::Min,
                    "mean" => Reduce::Mean,
                    other => {
                        return Err(fail(
                            format!("heatmap.{i}.reduce"),
                            format!("`{other}` is not one of max, min, mean"),
                        ))
                    }
                }),
                (at, None) => {
                    let at = at.clone().unwrap_or_default();
                    let mut idx = vec![None; names.len()];
                    for (key, value) in &at {
                        let k = find("at", i, key)?;
                        if !others.contains(&k) {
                            return Err(fail(
                                format!("heatmap.{i}.at.{key}"),
                                "is shown on the map; `at` fixes the other axes".into(),
                            ));
                        }
                        let axis = &self.grid.axes[k];
                        let pos = axis.values.iter().position(|v| {
                            match (value_as_f64(v), value_as_f64(value)) {
                                (Some(a), Some(b)) => (a - b).abs() <= 1e-12 * a.abs().max(b.abs()),
                                _ => as_written(v) == as_written(value),
                            }
                        });
                        let Some(pos) = pos else {
                            let vals: Vec<String> = axis.values.iter().map(as_written).collect();
                            return Err(fail(
                                format!("heatmap.{i}.at.{key}"),
                                format!(
                                    "{} is not a value of the axis ({})",
                                    as_written(value),
                                    vals.join(", ")
                                ),
                            ));
                        };
                        idx[k] = Some(pos);
                    }
                    if let Some(k) = others.iter().find(|k| idx[**k].is_none()) {
                        return Err(fail(
                            format!("heatmap.{i}"),
                            format!(
                                "the grid has more axes than the map shows: give `at = {{ {} = ... }}` or `reduce = \"max\"`",
                                names[*k]
                            ),
                        ));
                    }
                    Slice::At(idx)
                }
            };
            let stem = spec
                .name
                .clone()
                .unwrap_or_else(|| format!("heatmap_{}_{}", spec.metric, spec.model));
            maps.push(Heatmap {
                spec,
                x_axis,
                y_axis,
                model_index,
                slice,
                stem,
            });
        }
        Ok(maps)
    }
}

/// A value as a message quotes it: a string bare, anything else as TOML writes it.
fn as_written(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Every axis must set a parameter of the scenario: each of its paths is followed through the
/// document (array indices in range, no key below a scalar) and set to the axis's first value,
/// and the schema must know every key on the way. A value that the schema refuses is the point's
/// business (an invalid point with its reason); a path that names nothing is the study's.
fn check_axis_paths(grid: &Grid, doc: &Table, base_dir: &Path) -> Result<(), GridError> {
    for axis in &grid.axes {
        let Some(value) = axis.values.first() else {
            continue;
        };
        let fail = |message: String| GridError::Invalid {
            path: axis.path.clone(),
            message,
        };
        let written: Vec<&str> = axis.path.split('.').collect();
        // `written` with segment `at` replaced, as the user would write the path
        let respell = |at: usize, with: &str| {
            let mut segs = written.clone();
            if at < segs.len() {
                segs[at] = with;
            }
            segs.join(".")
        };
        let mut probe = doc.clone();
        for target in axis.targets(doc) {
            let segs: Vec<&str> = target.split('.').collect();
            follow(doc, &segs, &respell).map_err(fail)?;
            config::set_value(&mut probe, &target, value.clone()).map_err(|e| match e {
                ConfigError::Set { message, .. } => fail(message),
                other => fail(other.to_string()),
            })?;
        }
        match config::from_table(probe, base_dir) {
            Err(ConfigError::UnknownKey {
                key,
                table,
                expected,
                ..
            }) => {
                let at = table.segments().len();
                let hint = match closest(&key, expected.iter().map(String::as_str)) {
                    Some(near) => format!("; did you mean `{}`?", respell(at, near)),
                    None => format!(
                        "; `{}` has: {}",
                        if at == 0 {
                            "the top level".to_string()
                        } else {
                            written[..at].join(".")
                        },
                        expected.join(", ")
                    ),
                };
                return Err(fail(format!(
                    "`{}` is not a parameter of the scenario: there is no key `{key}` {}{hint}",
                    axis.path,
                    if at == 0 {
                        "at the top level".to_string()
                    } else {
                        format!("in `{}`", written[..at].join("."))
                    }
                )));
            }
            // An axis that says again what the file says another way (`I` beside a `section`).
            Err(e @ ConfigError::Conflict { .. }) => return Err(fail(e.to_string())),
            // A table created on the way where the schema wants a value: the path goes too deep.
            Err(ConfigError::Schema { path, message, .. })
                if path.segments().len() < written.len() =>
            {
                let at = path.segments().len();
                return Err(fail(format!(
                    "`{}` cannot be set: the scenario has no table or list `{}` to go into \
                         ({message})",
                    axis.path,
                    written[..at].join(".")
                )));
            }
            _ => {}
        }
    }
    Ok(())
}

/// Follow `segs` through `doc` as far as it exists: every array entry named must exist and no
/// key may lie below a scalar. `respell(k, s)` is the axis path with segment `k` replaced by `s`.
fn follow(
    doc: &Table,
    segs: &[&str],
    respell: &dyn Fn(usize, &str) -> String,
) -> Result<(), String> {
    let mut node = match doc.get(segs[0]) {
        Some(v) => v,
        None => return Ok(()),
    };
    for (k, seg) in segs.iter().enumerate().skip(1) {
        let here = segs[..k].join(".");
        node = match node {
            Value::Table(t) => match t.get(*seg) {
                Some(v) => v,
                None => return Ok(()),
            },
            Value::Array(items) => {
                let len = items.len();
                let last = len.saturating_sub(1);
                match seg.parse::<usize>() {
                    Ok(i) if i < len => &items[i],
                    Ok(i) => {
                        return Err(format!(
                            "index {i} is past the end of `{here}` ({len} entr{}, indices from 0); \
                             did you mean `{}` (the last) or `{}` (every entry)?",
                            if len == 1 { "y" } else { "ies" },
                            respell(k, &last.to_string()),
                            respell(k, "*")
                        ))
                    }
                    Err(_) => {
                        return Err(format!(
                            "`{here}` is an array: `{seg}` must be an index from 0 to {last}, \
                             or `*` for every entry, e.g. `{}`",
                            respell(k, "*")
                        ))
                    }
                }
            }
            other => {
                return Err(format!(
                    "`{here}` is {} in the scenario, it has no `{seg}`",
                    match other {
                        Value::String(_) => "a string",
                        Value::Integer(_) | Value::Float(_) => "a number",
                        Value::Boolean(_) => "a boolean",
                        _ => "a value",
                    }
                ))
            }
        };
    }
    Ok(())
}

/// The trajectory columns derived rather than given: for a trapezoid, whichever of `vm`,
/// `t_acc` (per joint) and `t_f` neither the file nor a grid axis sets; `t_f` for other profiles.
fn derived_names(base: &Config, grid: &Grid) -> Vec<String> {
    let set_by_grid = |key: &str| {
        grid.axes.iter().any(|a| {
            a.path == format!("trajectory.{key}")
                || a.path.starts_with(&format!("trajectory.{key}."))
        })
    };
    let t = &base.trajectory;
    let n = base.n_links();
    let mut names = vec![];
    if matches!(t.profile, config::Profile::Trapezoidal) {
        if t.vm.is_none() && !set_by_grid("vm") {
            names.extend((1..=n).map(|j| format!("vm_{j}")));
        }
        if t.t_acc.is_none() && !set_by_grid("t_acc") {
            names.extend((1..=n).map(|j| format!("t_acc_{j}")));
        }
    }
    if t.t_f.is_none() && !set_by_grid("t_f") || !matches!(t.profile, config::Profile::Trapezoidal)
    {
        names.push("t_f".into());
    }
    names
}

/// Every metric column of results.csv, in order, for an `n`-link arm.
pub fn metric_columns(n: usize) -> Vec<String> {
    let per = |name: &'static str| (1..=n).map(move |j| format!("{name}_{j}"));
    let mut c: Vec<String> = vec![];
    c.extend(per("err_max"));
    c.extend(per("err_pct"));
    c.extend(per("paper_err"));
    c.push("tip_err_max".into());
    c.push("tip_err_tf".into());
    c.extend(per("defl_max"));
    c.push("residual_amp".into());
    c.push("residual_rigid_amp".into());
    c.push("settle_time".into());
    c.push("settled".into());
    c.extend(per("tau_peak"));
    c.extend(per("tau_rms"));
    c.push("work_net".into());
    c.push("work_pos".into());
    c.extend(per("stress_max"));
    c.extend(per("yielded"));
    c.push("defl_ratio_max".into());
    c.push("beyond_validity".into());
    c.push("steps".into());
    c.push("dt".into());
    c
}
