//! `sweep plot`: pictures redrawn from the files of a finished run (results.csv, domains.csv,
//! manifest.json), without the study file. It reads tables; it never simulates.

use super::labels::metric_unit;
use super::plot::{self, MapCell};
use super::{boundary, labels};
use std::path::{Path, PathBuf};

/// Why `sweep plot` could not redraw: the input (exit 2) or the writing (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum RedrawError {
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error(transparent)]
    Write(#[from] super::FileError),
}

impl RedrawError {
    pub fn is_bad_input(&self) -> bool {
        matches!(self, RedrawError::Input { .. })
    }
}

/// What `sweep plot` is asked to draw.
#[derive(Debug, Clone)]
pub struct Request {
    /// a results.csv, or the folder of a run holding one
    pub results: PathBuf,
    pub x: String,
    /// with `y`: a heatmap or a domain map; without: a profile along `x`
    pub y: Option<String>,
    /// the metric column (not needed with `domains`)
    pub metric: Option<String>,
    /// the model whose rows are drawn (a heatmap needs one; a profile draws all without)
    pub model: Option<String>,
    /// draw the speed domains (from domains.csv beside results.csv)
    pub domains: bool,
    /// several rows in one cell (a grid of more axes): max | min | mean
    pub reduce: String,
    pub out: PathBuf,
}

/// A CSV file read whole: header and rows.
struct Table {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<csv::StringRecord>,
}

impl Table {
    fn read(path: &Path) -> Result<Table, RedrawError> {
        let input = |message: String| RedrawError::Input {
            path: path.to_path_buf(),
            message,
        };
        let mut reader = csv::Reader::from_path(path).map_err(|e| input(e.to_string()))?;
        let header = reader
            .headers()
            .map_err(|e| input(e.to_string()))?
            .iter()
            .map(String::from)
            .collect();
        let rows = reader
            .records()
            .enumerate()
            .map(|(line, r)| r.map_err(|e| input(format!("row {}: {e}", line + 2))))
            .collect::<Result<_, _>>()?;
        Ok(Table {
            path: path.to_path_buf(),
            header,
            rows,
        })
    }

    fn input(&self, message: String) -> RedrawError {
        RedrawError::Input {
            path: self.path.clone(),
            message,
        }
    }

    /// The column `name`; where the run wrote it per joint (`t_acc_1`, `t_acc_2`, ...) with the
    /// same value for every joint in every row, the first of those.
    fn column(&self, name: &str) -> Result<usize, RedrawError> {
        if let Some(c) = self.header.iter().position(|h| h == name) {
            return Ok(c);
        }
        let per_joint: Vec<usize> = (1..)
            .map_while(|j| {
                let want = format!("{name}_{j}");
                self.header.iter().position(|h| *h == want)
            })
            .collect();
        if let Some(&first) = per_joint.first() {
            let shared = self
                .rows
                .iter()
                .all(|r| per_joint.iter().all(|&c| r[c] == r[first]));
            if shared {
                return Ok(first);
            }
            return Err(self.input(format!(
                "`{name}` differs from joint to joint here; choose one of {}",
                per_joint
                    .iter()
                    .map(|c| format!("`{}`", self.header[*c]))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        Err(self.input(format!(
            "no column `{name}`; columns: {}",
            self.header.join(", ")
        )))
    }
}

/// The run folder and its results.csv, from either.
fn locate(results: &Path) -> (PathBuf, PathBuf) {
    if results.is_dir() {
        (results.to_path_buf(), results.join("results.csv"))
    } else {
        (
            results
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_else(|| PathBuf::from(".")),
            results.to_path_buf(),
        )
    }
}

/// `eps` and the domain metric the run used, from its manifest.json.
fn rule_of(dir: &Path) -> Result<(f64, String), RedrawError> {
    let path = dir.join("manifest.json");
    let input = |message: String| RedrawError::Input {
        path: path.clone(),
        message,
    };
    let text = std::fs::read_to_string(&path)
        .map_err(|e| input(format!("{e} (the domain pictures need the run's manifest)")))?;
    let m: serde_json::Value = serde_json::from_str(&text).map_err(|e| input(e.to_string()))?;
    let metrics = &m["config"]["metrics"];
    match (metrics["eps"].as_f64(), metrics["domain_metric"].as_str()) {
        (Some(eps), Some(metric)) => Ok((eps, metric.to_string())),
        _ => Err(input("no config.metrics.eps / domain_metric".into())),
    }
}

/// The run's `[metrics] validity_ratio`, for the legend of the hatching, when its manifest says.
fn validity_ratio_of(dir: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(dir.join("manifest.json")).ok()?;
    let m: serde_json::Value = serde_json::from_str(&text).ok()?;
    m["config"]["metrics"]["validity_ratio"].as_f64()
}

/// Sorted distinct values of a numeric column. Empty cells (an impossible point has no
/// derived values) are left out; anything else that is not a number is bad input.
fn distinct(table: &Table, col: usize) -> Result<Vec<f64>, RedrawError> {
    let mut v = vec![];
    for (line, r) in table.rows.iter().enumerate() {
        if r[col].is_empty() {
            continue;
        }
        let x: f64 = r[col].parse().map_err(|_| {
            table.input(format!(
                "row {}: `{}` is not a number ({:?})",
                line + 2,
                table.header[col],
                &r[col]
            ))
        })?;
        v.push(x);
    }
    v.sort_by(f64::total_cmp);
    v.dedup();
    Ok(v)
}

/// Whether a grid axis was log-spaced: at least three positive values spanning a decade or more,
/// evenly spaced in log10 (what `log = true` writes).
pub fn looks_log_spaced(values: &[f64]) -> bool {
    if values.len() < 3 || values.iter().any(|v| *v <= 0.0) {
        return false;
    }
    let logs: Vec<f64> = values.iter().map(|v| v.log10()).collect();
    let span = logs[logs.len() - 1] - logs[0];
    let step = span / (logs.len() - 1) as f64;
    span >= 1.0 - 1e-9
        && logs
            .windows(2)
            .all(|w| ((w[1] - w[0]) - step).abs() <= 1e-6 * step.abs().max(1e-12))
}

fn axis(name: &str, values: Vec<f64>) -> plot::Axis {
    let log = looks_log_spaced(&values);
    plot::Axis::new(name, labels::axis_label(name, name, log), values, log)
}

/// The grid index of a cell's value; None for an empty cell (no coordinate: not drawn).
fn index_of(values: &[f64], cell: &str) -> Option<usize> {
    let v: f64 = cell.parse().ok()?;
    values.iter().position(|a| *a == v)
}

/// Draw what `req` asks for; returns a line saying what was written.
pub fn redraw(req: &Request) -> Result<String, RedrawError> {
    let (dir, results_path) = locate(&req.results);
    let reduce = match req.reduce.as_str() {
        "max" => crate::sweep::plan::Reduce::Max,
        "min" => crate::sweep::plan::Reduce::Min,
        "mean" => crate::sweep::plan::Reduce::Mean,
        other => {
            return Err(RedrawError::Input {
                path: results_path,
                message: format!("--reduce `{other}` is not one of max, min, mean"),
            })
        }
    };
    let write = |e: plot::PlotError| RedrawError::Write(e.into());
    let out = &req.out;
    match (&req.y, req.domains) {
        (Some(y), true) => {
            let table = Table::read(&dir.join("domains.csv"))?;
            let (eps, metric) = rule_of(&dir)?;
            let (cx, cy) = (table.column(&req.x)?, table.column(y)?);
            let (cd, cr) = (table.column("domain")?, table.column("reason")?);
            let (crr, crf) = (table.column("d_RR")?, table.column("d_RF")?);
            // absent from folders written before it existed: nothing is hatched then
            let cbeyond = table.header.iter().position(|h| h == "beyond_validity");
            let (xs, ys) = (distinct(&table, cx)?, distinct(&table, cy)?);
            let (nx, ny) = (xs.len(), ys.len());
            let mut cells = vec![vec![MapCell::Undecided; nx]; ny];
            let mut beyond = vec![vec![false; nx]; ny];
            let mut count = vec![0usize; nx * ny];
            let mut labels_ = vec![None; nx * ny];
            let (mut d_rr, mut d_rf) = (vec![f64::NAN; nx * ny], vec![f64::NAN; nx * ny]);
            let rank = |c: MapCell| match c {
                MapCell::Domain(l) => 10 + l as i32,
                MapCell::Diverged => 2,
                MapCell::Invalid => 1,
                MapCell::Undecided => 0,
            };
            for r in &table.rows {
                let (Some(ix), Some(iy)) = (index_of(&xs, &r[cx]), index_of(&ys, &r[cy])) else {
                    continue;
                };
                let state = super::readback::verdict_of(&r[cd], &r[cr]);
                if rank(state) > rank(cells[iy][ix]) {
                    cells[iy][ix] = state;
                }
                beyond[iy][ix] |= cbeyond.is_some_and(|c| &r[c] == "true");
                let k = iy * nx + ix;
                count[k] += 1;
                if let MapCell::Domain(l) = state {
                    labels_[k] = Some(l);
                }
                d_rr[k] = r[crr].parse().unwrap_or(f64::NAN);
                d_rf[k] = r[crf].parse().unwrap_or(f64::NAN);
            }
            let (x, y_axis) = (axis(&req.x, xs), axis(y, ys));
            // Curves only where each cell is one point: over further axes no slice bounds the
            // most flexible label.
            let curves: Vec<plot::Curve> = if count.iter().all(|c| *c == 1) {
                let field = boundary::LabelField {
                    nx,
                    ny,
                    labels: &labels_,
                    d_rr: &d_rr,
                    d_rf: &d_rf,
                    eps,
                };
                boundary::trace(&field)
                    .into_iter()
                    .map(|c| plot::Curve {
                        label: super::boundaries::pair_label(c.left, c.right),
                        points: c
                            .points
                            .iter()
                            .map(|(fx, fy)| (at(&x, *fx), at(&y_axis, *fy)))
                            .collect(),
                    })
                    .collect()
            } else {
                vec![]
            };
            let map = plot::DomainMap {
                x,
                y: y_axis,
                cells,
                title: format!("speed domains (eps = {eps} on {metric})"),
                beyond_validity: beyond,
                validity_ratio: validity_ratio_of(&dir),
            };
            plot::draw_domain_map(&map, &curves, out).map_err(write)?;
            Ok(format!("domain map written to {}", out.display()))
        }
        (Some(y), false) => {
            let table = Table::read(&results_path)?;
            let (metric, model) =
                match (&req.metric, &req.model) {
                    (Some(m), Some(model)) => (m, model),
                    _ => return Err(table.input(
                        "a heatmap needs --metric and --model (or --domains for the domain map)"
                            .into(),
                    )),
                };
            let (cx, cy, cm, cmodel) = (
                table.column(&req.x)?,
                table.column(y)?,
                table.column(metric)?,
                table.column("model")?,
            );
            // Why a cell is empty, when the table says (a results.csv does).
            let optional = |name: &str| table.header.iter().position(|h| h == name);
            let (cvalid, cdiv) = (optional("valid"), optional("diverged"));
            let cbeyond = optional("beyond_validity");
            let flag =
                |r: &csv::StringRecord, c: Option<usize>, v: &str| c.is_some_and(|c| &r[c] == v);
            let rows: Vec<&csv::StringRecord> =
                table.rows.iter().filter(|r| &r[cmodel] == model).collect();
            if rows.is_empty() {
                let mut seen: Vec<&str> = table.rows.iter().map(|r| &r[cmodel]).collect();
                seen.sort();
                seen.dedup();
                return Err(table.input(format!(
                    "no rows of model `{model}` (models: {})",
                    seen.join(", ")
                )));
            }
            let (xs, ys) = (distinct(&table, cx)?, distinct(&table, cy)?);
            let mut z = vec![vec![vec![]; xs.len()]; ys.len()];
            let mut gaps = vec![vec![MapCell::Undecided; xs.len()]; ys.len()];
            let mut beyond = vec![vec![false; xs.len()]; ys.len()];
            for r in rows {
                let (Some(ix), Some(iy)) = (index_of(&xs, &r[cx]), index_of(&ys, &r[cy])) else {
                    continue;
                };
                match r[cm].parse::<f64>() {
                    Ok(v) if v.is_finite() => {
                        z[iy][ix].push(v);
                        beyond[iy][ix] |= flag(r, cbeyond, "true");
                    }
                    _ if flag(r, cdiv, "true") => gaps[iy][ix] = MapCell::Diverged,
                    _ if flag(r, cvalid, "false") && gaps[iy][ix] != MapCell::Diverged => {
                        gaps[iy][ix] = MapCell::Invalid
                    }
                    _ => {}
                }
            }
            let z = z
                .iter()
                .map(|row| {
                    row.iter()
                        .map(|vs| {
                            if vs.is_empty() {
                                return f64::NAN;
                            }
                            match reduce {
                                crate::sweep::plan::Reduce::Max => {
                                    vs.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                                }
                                crate::sweep::plan::Reduce::Min => {
                                    vs.iter().copied().fold(f64::INFINITY, f64::min)
                                }
                                crate::sweep::plan::Reduce::Mean => {
                                    vs.iter().sum::<f64>() / vs.len() as f64
                                }
                            }
                        })
                        .collect()
                })
                .collect();
            let unit = metric_unit(metric);
            let map = plot::Heatmap {
                x: axis(&req.x, xs),
                y: axis(y, ys),
                z,
                status: gaps,
                bar_label: if unit.is_empty() {
                    metric.clone()
                } else {
                    format!("{metric} [{unit}]")
                },
                title: labels::metric_title(metric, model),
                beyond_validity: beyond,
                validity_ratio: validity_ratio_of(&dir),
            };
            plot::draw_heatmap(&map, &[], out).map_err(write)?;
            Ok(format!("heatmap written to {}", out.display()))
        }
        (None, domains) => {
            let table = Table::read(&results_path)?;
            let (cx, cmodel, cpoint) = (
                table.column(&req.x)?,
                table.column("model")?,
                table.column("point")?,
            );
            let xs = distinct(&table, cx)?;
            // The models in the order the run wrote them.
            let mut models: Vec<String> = vec![];
            for r in &table.rows {
                if !models.iter().any(|m| m == &r[cmodel]) {
                    models.push(r[cmodel].to_string());
                }
            }
            if let Some(m) = &req.model {
                if !models.contains(m) {
                    return Err(table.input(format!(
                        "no rows of model `{m}` (models: {})",
                        models.join(", ")
                    )));
                }
                models.retain(|x| x == m);
            }
            let n_links = models.first().map_or(0, |m| m.len());
            let (columns, band, rule) = if domains {
                let (eps, metric) = rule_of(&dir)?;
                let truth = crate::simulate::domain_models(n_links)[2].clone();
                let cols = super::readback::domain_metric_columns(&metric, n_links);
                (cols, Some((truth, eps)), Some((eps, metric)))
            } else {
                match &req.metric {
                    Some(m) => (vec![m.clone()], None, None),
                    None => {
                        return Err(
                            table.input("a profile along --x needs --metric (or --domains)".into())
                        )
                    }
                }
            };
            let cols: Vec<usize> = columns
                .iter()
                .map(|c| table.column(c))
                .collect::<Result<_, _>>()?;
            let mut values = vec![vec![vec![f64::NAN; xs.len()]; models.len()]; cols.len()];
            let mut point_at: Vec<Option<String>> = vec![None; xs.len()];
            for r in &table.rows {
                let Some(m) = models.iter().position(|m| m == &r[cmodel]) else {
                    continue;
                };
                let Some(i) = index_of(&xs, &r[cx]) else {
                    continue;
                };
                point_at[i] = Some(r[cpoint].to_string());
                for (k, c) in cols.iter().enumerate() {
                    values[k][m][i] = r[*c].parse().unwrap_or(f64::NAN);
                }
            }
            // Each point's domain, and whether it rests on a run beyond validity, when the run's
            // domains.csv is there.
            let mut cells = vec![MapCell::Undecided; xs.len()];
            let mut beyond = vec![false; xs.len()];
            if let Ok(d) = Table::read(&dir.join("domains.csv")) {
                let (dp, dd, dr) = (d.column("point")?, d.column("domain")?, d.column("reason")?);
                let db = d.header.iter().position(|h| h == "beyond_validity");
                for r in &d.rows {
                    if let Some(i) = point_at.iter().position(|p| p.as_deref() == Some(&r[dp])) {
                        cells[i] = super::readback::verdict_of(&r[dd], &r[dr]);
                        beyond[i] = db.is_some_and(|c| &r[c] == "true");
                    }
                }
            }
            let panels =
                super::pictures::profile_panels(&columns, &models, |k, m| values[k][m].clone());
            let title = match rule {
                Some((eps, metric)) => format!(
                    "speed domains along {}: {metric} of each model, eps = {eps}",
                    req.x
                ),
                None => format!("{} along {}", columns[0], req.x),
            };
            let profile = plot::Profile {
                x: axis(&req.x, xs),
                panels,
                cells,
                band,
                title,
                beyond_validity: beyond,
                validity_ratio: validity_ratio_of(&dir),
            };
            plot::draw_profile(&profile, out).map_err(write)?;
            Ok(format!("profile written to {}", out.display()))
        }
    }
}

/// The value of `axis` at fractional index `f`, linear between grid values as drawn.
fn at(axis: &plot::Axis, f: f64) -> f64 {
    let d: Vec<f64> = axis
        .values
        .iter()
        .map(|v| if axis.log { v.log10() } else { *v })
        .collect();
    let v = if d.len() < 2 {
        d.first().copied().unwrap_or(f64::NAN)
    } else {
        let i = (f.floor().max(0.0) as usize).min(d.len() - 2);
        d[i] + (f - i as f64) * (d[i + 1] - d[i])
    };
    if axis.log {
        10f64.powf(v)
    } else {
        v
    }
}
