//! The files of a sweep: results.csv and domains.csv as rows arrive, then boundaries.csv,
//! heatmaps, the domain map and manifest.json. It reads finished rows; it never simulates.

use super::plot::{self, Curve, MapCell};
use super::{boundary, labels};
use crate::metrics::Domain;
use crate::sweep::plan::{metric_unit, Plan, Reduce, Slice};
use crate::sweep::run::{csv_writer, domains_row, num, results_row, Chunk};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Per-point numbers kept in memory for the pictures and boundaries (a few bytes per point;
/// the distances in full, so that a boundary lies exactly where they cross eps).
#[derive(Debug, Clone, Copy)]
pub struct PointSummary {
    /// 0 rigid, 1 semi-elastic, 2 flexible; None: no decision
    pub label: Option<u8>,
    /// the label, or why there is none
    pub state: MapCell,
    pub d_rr: f64,
    pub d_rf: f64,
    /// the verdict rests on a run beyond the model's validity (domains.csv `beyond_validity`)
    pub beyond_validity: bool,
}

/// An error while writing the files of a sweep: which file and why.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> StudyError + '_ {
    move |source| StudyError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn csv_io(path: &Path) -> impl Fn(csv::Error) -> StudyError + '_ {
    move |e| StudyError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// Create a file for a CSV table and write its header.
fn table(path: &Path, header: &[String]) -> Result<csv::Writer<BufWriter<File>>, StudyError> {
    let f = File::create(path).map_err(io(path))?;
    let mut w = csv_writer(BufWriter::new(f));
    w.write_record(header).map_err(csv_io(path))?;
    Ok(w)
}

/// The two row files of one chunk, without headers.
pub fn chunk_paths(partial: &Path, index: usize) -> (PathBuf, PathBuf) {
    (
        partial.join(format!("chunk-{index:07}.results.csv")),
        partial.join(format!("chunk-{index:07}.domains.csv")),
    )
}

/// Write a chunk's rows durably: both files are synced to disk before this returns, so a
/// journal line written afterwards never points at rows that a crash could lose.
pub fn write_chunk(plan: &Plan, partial: &Path, chunk: &Chunk) -> Result<(), StudyError> {
    let (rp, dp) = chunk_paths(partial, chunk.index);
    let n_models = plan.models.len();
    for (path, is_results) in [(&rp, true), (&dp, false)] {
        let f = File::create(path).map_err(io(path))?;
        let mut w = csv_writer(BufWriter::new(f));
        for (b, point) in chunk.points.iter().enumerate() {
            if is_results {
                for r in &chunk.results[b * n_models..(b + 1) * n_models] {
                    w.write_record(results_row(plan, &chunk.setups[b], r))
                        .map_err(csv_io(path))?;
                }
            } else {
                w.write_record(domains_row(*point, &chunk.setups[b], &chunk.domains[b]))
                    .map_err(csv_io(path))?;
            }
        }
        let inner = w
            .into_inner()
            .map_err(|e| StudyError::Io {
                path: path.clone(),
                source: std::io::Error::other(e.to_string()),
            })?
            .into_inner()
            .map_err(|e| StudyError::Io {
                path: path.clone(),
                source: e.into_error(),
            })?;
        inner.sync_all().map_err(io(path))?;
    }
    Ok(())
}

/// Concatenate row files (no headers, or with a header to drop) into `path` under `header`,
/// through a temporary file and a rename.
pub fn concatenate(
    path: &Path,
    header: &[String],
    parts: &[PathBuf],
    parts_have_header: bool,
) -> Result<(), StudyError> {
    let tmp = path.with_extension("csv.tmp");
    {
        let mut w = table(&tmp, header)?;
        w.flush().map_err(io(&tmp))?;
        let mut out = w.into_inner().map_err(|e| StudyError::Io {
            path: tmp.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        for part in parts {
            let f = File::open(part).map_err(io(part))?;
            let mut reader = std::io::BufReader::new(f);
            if parts_have_header {
                let mut first = String::new();
                std::io::BufRead::read_line(&mut reader, &mut first).map_err(io(part))?;
                let want = format!("{}\n", header.join(","));
                if first != want {
                    let found: Vec<String> = first
                        .trim_end_matches(['\n', '\r'])
                        .split(',')
                        .map(str::to_string)
                        .collect();
                    let how = columns_differ(&found, header)
                        .unwrap_or_else(|| "the same names, quoted differently".into());
                    return Err(StudyError::Parse {
                        path: part.clone(),
                        message: format!("its header differs from this sweep's columns: {how}"),
                    });
                }
            }
            std::io::copy(&mut reader, &mut out).map_err(io(part))?;
        }
        out.flush().map_err(io(&tmp))?;
        out.get_ref().sync_all().map_err(io(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// How the columns `found` in a file differ from the columns `want` this binary writes, in
/// words (`None` when they are the same): those missing, those it does not write, or the same
/// set in another order. What `sweep run --resume` and `sweep merge` say before they refuse to
/// mix rows of two layouts.
pub fn columns_differ(found: &[String], want: &[String]) -> Option<String> {
    if found == want {
        return None;
    }
    let list = |v: Vec<&String>| {
        v.iter()
            .map(|c| format!("`{c}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let missing: Vec<&String> = want.iter().filter(|c| !found.contains(c)).collect();
    let extra: Vec<&String> = found.iter().filter(|c| !want.contains(c)).collect();
    let mut parts = vec![];
    if !missing.is_empty() {
        parts.push(format!("it lacks {}", list(missing)));
    }
    if !extra.is_empty() {
        parts.push(format!(
            "it has {} that this binary does not write",
            list(extra)
        ));
    }
    if parts.is_empty() {
        parts.push(format!(
            "its columns are in another order (this binary writes {})",
            list(want.iter().collect())
        ));
    }
    Some(parts.join("; "))
}

/// The header row of a CSV file.
pub fn read_header(path: &Path) -> Result<Vec<String>, StudyError> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(path)
        .map_err(csv_io(path))?;
    let h = r.headers().map_err(csv_io(path))?;
    Ok(h.iter().map(str::to_string).collect())
}

/// The number of fields of each row of a headerless row file (a chunk's), checked against
/// `want`: `Some(n)` for the first row of another length.
pub fn row_length_differs(path: &Path, want: usize) -> Result<Option<usize>, StudyError> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_path(path)
        .map_err(csv_io(path))?;
    for rec in r.records() {
        let n = rec.map_err(csv_io(path))?.len();
        if n != want {
            return Ok(Some(n));
        }
    }
    Ok(None)
}

/// The values that fall in one heatmap cell, combined as they arrive, and why others did not.
#[derive(Debug, Clone, Copy)]
struct Cell {
    sum: f64,
    count: u32,
    max: f64,
    min: f64,
    invalid: u32,
    diverged: u32,
    /// a value that fell in it came from a run beyond the model's validity
    beyond: bool,
}

impl Cell {
    const EMPTY: Cell = Cell {
        sum: 0.0,
        count: 0,
        max: f64::NEG_INFINITY,
        min: f64::INFINITY,
        invalid: 0,
        diverged: 0,
        beyond: false,
    };

    fn add(&mut self, v: f64) {
        self.sum += v;
        self.count += 1;
        self.max = self.max.max(v);
        self.min = self.min.min(v);
    }

    /// The cell's value; NaN (drawn grey) when nothing fell in it.
    fn value(&self, reduce: Reduce) -> f64 {
        if self.count == 0 {
            return f64::NAN;
        }
        match reduce {
            Reduce::Max => self.max,
            Reduce::Min => self.min,
            Reduce::Mean => self.sum / self.count as f64,
        }
    }

    /// Why an empty cell is empty: a diverged run outranks an impossible point.
    fn gap(&self) -> MapCell {
        if self.diverged > 0 {
            MapCell::Diverged
        } else if self.invalid > 0 {
            MapCell::Invalid
        } else {
            MapCell::Undecided
        }
    }
}

/// A point's verdict from a `domains.csv` row: its domain, or why it has none.
pub fn verdict_of(domain: &str, reason: &str) -> MapCell {
    match domain {
        "rigid" => MapCell::Domain(0),
        "semi-elastic" => MapCell::Domain(1),
        "flexible" => MapCell::Domain(2),
        _ if reason.starts_with("invalid") => MapCell::Invalid,
        _ if reason.contains("diverged") => MapCell::Diverged,
        _ => MapCell::Undecided,
    }
}

/// What the pictures, boundaries and the paper table need, read back from the final CSVs, so a
/// run, a resumed run and a merge of shards all draw from the same numbers.
pub struct FinishedStudy {
    pub summaries: Vec<Option<PointSummary>>,
    /// per heatmap, z in row-major (y outer, x inner); NaN = no value
    pub heatmap_cells: Vec<Vec<f64>>,
    /// per heatmap, why a cell has no value (same order as `heatmap_cells`)
    pub heatmap_gaps: Vec<Vec<MapCell>>,
    /// per heatmap, whether a value in the cell came from a run beyond validity (same order)
    pub heatmap_beyond: Vec<Vec<bool>>,
    /// one-axis studies: per point, per model of the plan, the domain metric's values (per
    /// joint, or the tip error alone); NaN where the model has none
    pub profile: Vec<Vec<Vec<f64>>>,
    pub comparison: Vec<Comparison>,
}

/// One point of the paper's comparison: per joint, RF's and FF's `err_pct` and `paper_err`.
#[derive(Debug, Clone)]
pub struct Comparison {
    pub point: usize,
    pub labels: Vec<String>,
    pub rf_pct: Vec<f64>,
    pub ff_pct: Vec<f64>,
    pub rf_paper: Vec<f64>,
    pub ff_paper: Vec<f64>,
}

fn column(header: &csv::StringRecord, name: &str, path: &Path) -> Result<usize, StudyError> {
    header
        .iter()
        .position(|h| h == name)
        .ok_or_else(|| StudyError::Parse {
            path: path.to_path_buf(),
            message: format!("no column `{name}`"),
        })
}

/// The columns of the domain metric: per joint `err_pct_j` / `err_max_j`, or `tip_err_max`.
pub fn domain_metric_columns(metric: &str, n: usize) -> Vec<String> {
    match metric {
        "tip_err_max" => vec!["tip_err_max".into()],
        m => (1..=n).map(|j| format!("{m}_{j}")).collect(),
    }
}

/// Read `results.csv` and `domains.csv` of `dir` into the summaries.
pub fn read_back(plan: &Plan, dir: &Path) -> Result<FinishedStudy, StudyError> {
    let n = plan.n_links();
    let dpath = dir.join("domains.csv");
    let mut summaries = vec![None; plan.n_points()];
    let mut rd = csv::Reader::from_path(&dpath).map_err(csv_io(&dpath))?;
    let h = rd.headers().map_err(csv_io(&dpath))?.clone();
    let (cp, cd, crr, crf, creason) = (
        column(&h, "point", &dpath)?,
        column(&h, "domain", &dpath)?,
        column(&h, "d_RR", &dpath)?,
        column(&h, "d_RF", &dpath)?,
        column(&h, "reason", &dpath)?,
    );
    // A folder written before the column existed reads as nothing beyond validity.
    let cbeyond = h.iter().position(|c| c == "beyond_validity");
    let bad = |path: &Path, line: usize| StudyError::Parse {
        path: path.to_path_buf(),
        message: format!("row {line} is not a row of this sweep"),
    };
    for (line, rec) in rd.records().enumerate() {
        let rec = rec.map_err(csv_io(&dpath))?;
        let p: usize = rec[cp].parse().map_err(|_| bad(&dpath, line + 2))?;
        if p >= summaries.len() {
            return Err(bad(&dpath, line + 2));
        }
        let f = |c: usize| rec[c].parse::<f64>().unwrap_or(f64::NAN);
        let state = verdict_of(&rec[cd], &rec[creason]);
        summaries[p] = Some(PointSummary {
            label: match state {
                MapCell::Domain(l) => Some(l),
                _ => None,
            },
            state,
            d_rr: f(crr),
            d_rf: f(crf),
            beyond_validity: cbeyond.is_some_and(|c| &rec[c] == "true"),
        });
    }
    let rpath = dir.join("results.csv");
    let mut rr = csv::Reader::from_path(&rpath).map_err(csv_io(&rpath))?;
    let h = rr.headers().map_err(csv_io(&rpath))?.clone();
    let (cp, cm) = (column(&h, "point", &rpath)?, column(&h, "model", &rpath)?);
    let (cvalid, cdiv) = (
        column(&h, "valid", &rpath)?,
        column(&h, "diverged", &rpath)?,
    );
    let cbeyond = h.iter().position(|c| c == "beyond_validity");
    let metric_cols: Vec<usize> = plan
        .heatmaps
        .iter()
        .map(|hm| column(&h, &hm.spec.metric, &rpath))
        .collect::<Result<_, _>>()?;
    let per = |name: &str| -> Result<Vec<usize>, StudyError> {
        (1..=n)
            .map(|j| column(&h, &format!("{name}_{j}"), &rpath))
            .collect()
    };
    let (c_pct, c_paper) = (per("err_pct")?, per("paper_err")?);
    let one_axis = plan.is_product() && plan.grid.axes.len() == 1;
    let c_profile: Vec<usize> = if one_axis {
        domain_metric_columns(&plan.base.metrics.domain_metric, n)
            .iter()
            .map(|c| column(&h, c, &rpath))
            .collect::<Result<_, _>>()?
    } else {
        vec![]
    };
    let mut profile: Vec<Vec<Vec<f64>>> = if one_axis {
        vec![vec![vec![f64::NAN; c_profile.len()]; plan.models.len()]; plan.n_points()]
    } else {
        vec![]
    };
    let mut cells: Vec<Vec<Cell>> = plan
        .heatmaps
        .iter()
        .map(|hm| {
            let n = plan.grid.axes[hm.x_axis].values.len() * plan.grid.axes[hm.y_axis].values.len();
            vec![Cell::EMPTY; n]
        })
        .collect();
    let wanted = crate::simulate::domain_models(n);
    let small = plan.n_points() <= 50;
    // per point: RF's and FF's (err_pct, paper_err) per joint
    type Errors = Option<(Vec<f64>, Vec<f64>)>;
    let mut rf_ff: std::collections::BTreeMap<usize, [Errors; 2]> = Default::default();
    for (line, rec) in rr.records().enumerate() {
        let rec = rec.map_err(csv_io(&rpath))?;
        let p: usize = rec[cp].parse().map_err(|_| bad(&rpath, line + 2))?;
        if p >= plan.n_points() {
            return Err(bad(&rpath, line + 2));
        }
        let model = &rec[cm];
        if one_axis {
            if let Some(m) = plan.models.iter().position(|x| x == model) {
                for (k, c) in c_profile.iter().enumerate() {
                    profile[p][m][k] = rec[*c].parse::<f64>().unwrap_or(f64::NAN);
                }
            }
        }
        if plan.is_product() && !plan.heatmaps.is_empty() {
            let coords = plan.coords(p);
            for (k, hm) in plan.heatmaps.iter().enumerate() {
                if plan.models[hm.model_index] != model {
                    continue;
                }
                if let Slice::At(at) = &hm.slice {
                    if at
                        .iter()
                        .zip(&coords)
                        .any(|(a, c)| a.is_some_and(|a| a != *c))
                    {
                        continue;
                    }
                }
                let nx = plan.grid.axes[hm.x_axis].values.len();
                let cell = &mut cells[k][coords[hm.y_axis] * nx + coords[hm.x_axis]];
                match rec[metric_cols[k]].parse::<f64>() {
                    Ok(v) => {
                        cell.add(v);
                        cell.beyond |= cbeyond.is_some_and(|c| &rec[c] == "true");
                    }
                    Err(_) if &rec[cvalid] == "false" => cell.invalid += 1,
                    Err(_) if &rec[cdiv] == "true" => cell.diverged += 1,
                    Err(_) => {}
                }
            }
        }
        if small {
            let slot = if model == wanted[1] {
                0
            } else if model == wanted[2] {
                1
            } else {
                continue;
            };
            let vals = |cols: &[usize]| {
                cols.iter()
                    .map(|c| rec[*c].parse::<f64>().ok())
                    .collect::<Option<Vec<f64>>>()
            };
            if let (Some(pct), Some(paper)) = (vals(&c_pct), vals(&c_paper)) {
                rf_ff.entry(p).or_default()[slot] = Some((pct, paper));
            }
        }
    }
    let heatmap_cells = plan
        .heatmaps
        .iter()
        .zip(&cells)
        .map(|(hm, cells)| {
            let reduce = match hm.slice {
                Slice::Reduce(r) => r,
                Slice::At(_) => Reduce::Max,
            };
            cells.iter().map(|c| c.value(reduce)).collect()
        })
        .collect();
    let heatmap_gaps = cells
        .iter()
        .map(|cells| cells.iter().map(Cell::gap).collect())
        .collect();
    let heatmap_beyond = cells
        .iter()
        .map(|cells| cells.iter().map(|c| c.beyond).collect())
        .collect();
    let comparison = rf_ff
        .into_iter()
        .filter_map(|(point, [rf, ff])| {
            let (rf, ff) = (rf?, ff?);
            Some(Comparison {
                point,
                labels: plan.setup_labels(point),
                rf_pct: rf.0,
                ff_pct: ff.0,
                rf_paper: rf.1,
                ff_paper: ff.1,
            })
        })
        .collect();
    Ok(FinishedStudy {
        summaries,
        heatmap_cells,
        heatmap_gaps,
        heatmap_beyond,
        profile,
        comparison,
    })
}

/// One speed-domain boundary of a one-axis study: the label changes between two grid points.
#[derive(Debug, Clone)]
pub struct Crossing {
    pub from: Domain,
    pub to: Domain,
    /// the axis value of the crossing, interpolated on the deciding distance
    pub x: f64,
}

/// The speed-domain boundaries of a study: points along a single axis, or curves in the plane
/// of the first two axes, one set per combination of the further axes.
#[derive(Debug, Clone, Default)]
pub struct Boundaries {
    pub crossings: Vec<Crossing>,
    /// (value indices of the axes after the first two, the curve in axis values)
    pub curves: Vec<(Vec<usize>, boundary::BoundaryCurve)>,
}

/// The legend label of a boundary between two domains, e.g. "rigid | semi-elastic".
pub fn pair_label(left: u8, right: u8) -> String {
    format!(
        "{} | {}",
        domain_of_label(left).as_str(),
        domain_of_label(right).as_str()
    )
}

fn domain_of_label(l: u8) -> Domain {
    match l {
        0 => Domain::Rigid,
        1 => Domain::SemiElastic,
        _ => Domain::Flexible,
    }
}

/// Where the speed domain changes. A boundary of the rigid domain is where `d_RR` crosses
/// `eps`, the semi-elastic/flexible one where `d_RF` does, interpolated linearly between the
/// grid points that straddle it (log-spaced axes in log10). One axis: the crossings along it.
/// Two or more: the curves of [`boundary::trace`] in the plane of the first two axes.
pub fn boundaries(plan: &Plan, summaries: &[Option<PointSummary>]) -> Boundaries {
    let mut out = Boundaries::default();
    if !plan.is_product() || plan.grid.axes.is_empty() {
        return out;
    }
    let eps = plan.base.metrics.eps;
    let axes = &plan.grid.axes;
    let nx = axes[0].values.len();
    if axes.len() == 1 {
        let xs = drawn(plan, 0);
        for i in 0..nx.saturating_sub(1) {
            let (Some(sa), Some(sb)) = (summaries[i], summaries[i + 1]) else {
                continue;
            };
            let (Some(la), Some(lb)) = (sa.label, sb.label) else {
                continue;
            };
            if la == lb {
                continue;
            }
            let cross = |da: f64, db: f64| {
                let s = ((eps - da) / (db - da)).clamp(0.0, 1.0);
                let s = if s.is_finite() { s } else { 0.5 };
                undrawn(plan, 0, xs[i] + s * (xs[i + 1] - xs[i]))
            };
            // Each boundary the step passes, in the direction of travel.
            let (lo, hi) = (la.min(lb), la.max(lb));
            let mut steps = vec![];
            if lo == 0 && hi >= 1 {
                steps.push((0u8, 1u8, cross(sa.d_rr, sb.d_rr)));
            }
            if lo <= 1 && hi == 2 {
                steps.push((1, 2, cross(sa.d_rf, sb.d_rf)));
            }
            if la > lb {
                steps.reverse();
            }
            for (p, q, x) in steps {
                let (from, to) = if la < lb { (p, q) } else { (q, p) };
                out.crossings.push(Crossing {
                    from: domain_of_label(from),
                    to: domain_of_label(to),
                    x,
                });
            }
        }
        return out;
    }
    let ny = axes[1].values.len();
    let stride: usize = axes[2..].iter().map(|a| a.values.len()).product();
    for rest in 0..stride {
        let others = if axes.len() > 2 {
            plan.coords(rest)[2..].to_vec()
        } else {
            vec![]
        };
        let mut labels = vec![None; nx * ny];
        let mut d_rr = vec![f64::NAN; nx * ny];
        let mut d_rf = vec![f64::NAN; nx * ny];
        for iy in 0..ny {
            for ix in 0..nx {
                // the point's index: the first axis varies slowest
                let p = (ix * ny + iy) * stride + rest;
                if let Some(s) = summaries[p] {
                    let k = iy * nx + ix;
                    labels[k] = s.label;
                    d_rr[k] = s.d_rr;
                    d_rf[k] = s.d_rf;
                }
            }
        }
        let field = boundary::LabelField {
            nx,
            ny,
            labels: &labels,
            d_rr: &d_rr,
            d_rf: &d_rf,
            eps,
        };
        for mut c in boundary::trace(&field) {
            for pt in &mut c.points {
                *pt = (at_index(plan, 0, pt.0), at_index(plan, 1, pt.1));
            }
            out.curves.push((others.clone(), c));
        }
    }
    out
}

/// The value of axis `k` at fractional grid index `f`, interpolated linearly between the grid
/// values as drawn (in log10 on a log axis).
fn at_index(plan: &Plan, k: usize, f: f64) -> f64 {
    let d = drawn(plan, k);
    if d.len() < 2 {
        return undrawn(plan, k, d.first().copied().unwrap_or(f64::NAN));
    }
    let i = (f.floor().max(0.0) as usize).min(d.len() - 2);
    let t = f - i as f64;
    undrawn(plan, k, d[i] + t * (d[i + 1] - d[i]))
}

/// A drawn coordinate back to an axis value.
fn undrawn(plan: &Plan, k: usize, v: f64) -> f64 {
    if axis_is_log(plan, k) {
        10f64.powf(v)
    } else {
        v
    }
}

/// Write `boundaries.csv`. One axis: `from`, `to` and the axis value of each crossing. Two or
/// more: one row per vertex: the further axes' values, `curve` (a number per polyline),
/// `left` and `right` (the domains on each side walking along it), `closed`, `vertex`, and
/// the first two axes' values.
pub fn write_boundaries(plan: &Plan, b: &Boundaries, path: &Path) -> Result<(), StudyError> {
    let names = plan.axis_names();
    if names.len() == 1 {
        let header = ["from".to_string(), "to".to_string(), names[0].clone()];
        let mut w = table(path, &header)?;
        for c in &b.crossings {
            w.write_record([c.from.as_str().into(), c.to.as_str().into(), num(c.x)])
                .map_err(csv_io(path))?;
        }
        return w.flush().map_err(io(path));
    }
    let mut header: Vec<String> = names[2..].to_vec();
    header.extend(
        ["curve", "left", "right", "closed", "vertex"]
            .iter()
            .map(|s| s.to_string()),
    );
    header.extend([names[0].clone(), names[1].clone()]);
    let mut w = table(path, &header)?;
    for (i, (others, c)) in b.curves.iter().enumerate() {
        let mut lead: Vec<String> = others
            .iter()
            .enumerate()
            .map(|(k, v)| crate::sweep::grid::value_label(&plan.grid.axes[k + 2].values[*v]))
            .collect();
        lead.extend([
            (i + 1).to_string(),
            domain_of_label(c.left).as_str().into(),
            domain_of_label(c.right).as_str().into(),
            c.closed.to_string(),
        ]);
        for (v, (x, y)) in c.points.iter().enumerate() {
            let mut row = lead.clone();
            row.extend([v.to_string(), num(*x), num(*y)]);
            w.write_record(&row).map_err(csv_io(path))?;
        }
    }
    w.flush().map_err(io(path))
}

/// The curves a domain map of exactly two axes draws: every boundary, labelled by its pair.
/// With more axes the map shows the most flexible label over them, which no single slice's
/// curves bound, so it draws none (they are in boundaries.csv).
pub fn boundary_curves(plan: &Plan, b: &Boundaries) -> Vec<Curve> {
    if plan.grid.axes.len() != 2 {
        return vec![];
    }
    b.curves
        .iter()
        .map(|(_, c)| Curve {
            label: pair_label(c.left, c.right),
            points: c.points.clone(),
        })
        .collect()
}

/// Whether axis `k` is drawn on a log scale (a `log = true` range).
fn axis_is_log(plan: &Plan, k: usize) -> bool {
    plan.grid.axes[k].range.as_ref().is_some_and(|r| r.log)
}

/// Axis values as drawn: log10 of a log-spaced axis, so its cells are even.
fn drawn(plan: &Plan, k: usize) -> Vec<f64> {
    let log = axis_is_log(plan, k);
    axis_numbers(plan, k)
        .into_iter()
        .map(|v| if log { v.log10() } else { v })
        .collect()
}

fn axis_numbers(plan: &Plan, k: usize) -> Vec<f64> {
    plan.grid.axes[k]
        .values
        .iter()
        .enumerate()
        .map(|(i, v)| crate::sweep::grid::value_as_f64(v).unwrap_or(i as f64))
        .collect()
}

/// Axis `k` of the grid for a picture: its values, its label with unit, its scale.
fn plot_axis(plan: &Plan, k: usize) -> plot::Axis {
    let a = &plan.grid.axes[k];
    let log = axis_is_log(plan, k);
    plot::Axis::new(
        &a.name,
        labels::axis_label(&a.name, &a.path, log),
        axis_numbers(plan, k),
        log,
    )
}

/// Pivot CSVs, PNGs and SVGs of every heatmap, the domain map of the first two axes, and for a
/// one-axis study its profile. Returns the files written.
pub fn write_pictures(
    plan: &Plan,
    finished: &FinishedStudy,
    bounds: &Boundaries,
    dir: &Path,
) -> Result<Vec<PathBuf>, StudyError> {
    let mut files = vec![];
    let curves = boundary_curves(plan, bounds);
    let ratio = Some(plan.base.metrics.validity_ratio);
    for (((h, z), gaps), beyond) in plan
        .heatmaps
        .iter()
        .zip(&finished.heatmap_cells)
        .zip(&finished.heatmap_gaps)
        .zip(&finished.heatmap_beyond)
    {
        let (x, y) = (plot_axis(plan, h.x_axis), plot_axis(plan, h.y_axis));
        let nx = x.values.len().max(1);
        let rows: Vec<Vec<f64>> = z.chunks(nx).map(|r| r.to_vec()).collect();
        let status: Vec<Vec<MapCell>> = gaps.chunks(nx).map(|r| r.to_vec()).collect();
        let beyond: Vec<Vec<bool>> = beyond.chunks(nx).map(|r| r.to_vec()).collect();
        let slice = match &h.slice {
            Slice::Reduce(r) => format!(", {} over other axes", format!("{r:?}").to_lowercase()),
            Slice::At(at) => {
                let fixed: Vec<String> = at
                    .iter()
                    .enumerate()
                    .filter_map(|(k, i)| {
                        i.map(|i| {
                            format!(
                                "{} = {}",
                                plan.grid.axes[k].name,
                                crate::sweep::grid::value_label(&plan.grid.axes[k].values[i])
                            )
                        })
                    })
                    .collect();
                if fixed.is_empty() {
                    String::new()
                } else {
                    format!(", {}", fixed.join(", "))
                }
            }
        };
        let unit = metric_unit(&h.spec.metric);
        let map = plot::Heatmap {
            x,
            y,
            z: rows,
            status,
            bar_label: if unit.is_empty() {
                h.spec.metric.clone()
            } else {
                format!("{} [{unit}]", h.spec.metric)
            },
            title: format!(
                "{}{slice}",
                labels::metric_title(&h.spec.metric, &h.spec.model)
            ),
            beyond_validity: beyond,
            validity_ratio: ratio,
        };
        let own_curves: &[Curve] = if h.x_axis == 0 && h.y_axis == 1 {
            &curves
        } else {
            &[]
        };
        for ext in ["csv", "png", "svg"] {
            let path = dir.join(format!("{}.{ext}", h.stem));
            if ext == "csv" {
                plot::write_pivot_csv(&map, &path)?;
            } else {
                plot::draw_heatmap(&map, own_curves, &path)?;
            }
            files.push(path);
        }
    }
    if plan.is_product() && plan.grid.axes.len() >= 2 {
        let (nx, ny) = (
            plan.grid.axes[0].values.len(),
            plan.grid.axes[1].values.len(),
        );
        // Worst (most flexible) label over any further axes: the conservative reading; a cell
        // without any verdict shows why (diverged outranks impossible).
        let mut cells: Vec<Vec<MapCell>> = vec![vec![MapCell::Undecided; nx]; ny];
        // Hatched where any point of the cell has a verdict beyond validity.
        let mut beyond = vec![vec![false; nx]; ny];
        let rank = |c: MapCell| match c {
            MapCell::Domain(l) => 10 + l as i32,
            MapCell::Diverged => 2,
            MapCell::Invalid => 1,
            MapCell::Undecided => 0,
        };
        for (p, s) in finished.summaries.iter().enumerate() {
            let Some(s) = s else { continue };
            let c = plan.coords(p);
            let cell = &mut cells[c[1]][c[0]];
            if rank(s.state) > rank(*cell) {
                *cell = s.state;
            }
            beyond[c[1]][c[0]] |= s.beyond_validity;
        }
        let title = if plan.grid.axes.len() > 2 {
            let others: Vec<&str> = plan.grid.axes[2..]
                .iter()
                .map(|a| a.name.as_str())
                .collect();
            format!(
                "speed domains, most flexible over {} (boundaries per slice in boundaries.csv)",
                others.join(", ")
            )
        } else {
            format!(
                "speed domains (eps = {} on {})",
                plan.base.metrics.eps, plan.base.metrics.domain_metric
            )
        };
        let map = plot::DomainMap {
            x: plot_axis(plan, 0),
            y: plot_axis(plan, 1),
            cells,
            title,
            beyond_validity: beyond,
            validity_ratio: ratio,
        };
        for ext in ["png", "svg"] {
            let path = dir.join(format!("domain_map.{ext}"));
            plot::draw_domain_map(&map, &curves, &path)?;
            files.push(path);
        }
    }
    if plan.is_product() && plan.grid.axes.len() == 1 && !finished.profile.is_empty() {
        let profile = one_axis_profile(plan, finished);
        for ext in ["png", "svg"] {
            let path = dir.join(format!("domain_profile.{ext}"));
            plot::draw_profile(&profile, &path)?;
            files.push(path);
        }
    }
    Ok(files)
}

/// The panels of a domain profile: one per column of the domain metric (per joint, or the
/// tip), each model's values along the axis; `values(k, m)`: column `k` of model `m`, one
/// value per point (NaN = none). A study and `sweep plot` draw their profiles with these.
pub fn profile_panels(
    columns: &[String],
    models: &[String],
    values: impl Fn(usize, usize) -> Vec<f64>,
) -> Vec<plot::ProfilePanel> {
    columns
        .iter()
        .enumerate()
        .map(|(k, col)| {
            let unit = metric_unit(col);
            plot::ProfilePanel {
                y_label: if unit.is_empty() {
                    col.clone()
                } else {
                    format!("{col} [{unit}]")
                },
                caption: labels::metric_title(col, ""),
                series: models
                    .iter()
                    .enumerate()
                    .map(|(m, name)| (name.clone(), values(k, m)))
                    .collect(),
            }
        })
        .collect()
}

/// The profile of a one-axis study: per joint (or the tip), the domain metric of every model
/// against the axis, the band of +-eps around the truth model, each point's domain behind,
/// hatched where the verdict rests on a run beyond validity.
fn one_axis_profile(plan: &Plan, finished: &FinishedStudy) -> plot::Profile {
    let n = plan.n_links();
    let metric = &plan.base.metrics.domain_metric;
    let columns = domain_metric_columns(metric, n);
    let truth = crate::simulate::domain_models(n)[2].clone();
    let panels = profile_panels(&columns, &plan.models, |k, m| {
        finished.profile.iter().map(|per| per[m][k]).collect()
    });
    let cells = finished
        .summaries
        .iter()
        .map(|s| s.map_or(MapCell::Undecided, |s| s.state))
        .collect();
    let beyond_validity = finished
        .summaries
        .iter()
        .map(|s| s.is_some_and(|s| s.beyond_validity))
        .collect();
    let eps = plan.base.metrics.eps;
    plot::Profile {
        x: plot_axis(plan, 0),
        panels,
        cells,
        band: plan.models.contains(&truth).then(|| (truth.clone(), eps)),
        title: format!(
            "speed domains along {}: rigid where {} is within eps = {eps} of {truth}, semi-elastic where {} is",
            plan.grid.axes[0].name,
            crate::simulate::domain_models(n)[0],
            crate::simulate::domain_models(n)[1],
        ),
        beyond_validity,
        validity_ratio: Some(plan.base.metrics.validity_ratio),
    }
}

/// Write `bytes` to `path` through a temporary file and a rename, so a reader never sees half.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StudyError> {
    let tmp = path.with_extension("tmp");
    let mut f = File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// `sweep simulate --plot`: the paper's figures for one point, every model run.
pub fn draw_point_figures(
    runs: &[crate::simulate::ModelRun],
    n: usize,
    path: &Path,
) -> Result<(), StudyError> {
    let series: Vec<plot::PanelSeries> = runs
        .iter()
        .filter_map(|r| {
            let rows = &r.series.as_ref()?.rows;
            let col = |f: &dyn Fn(&crate::metrics::Sample, usize) -> f64| {
                (0..n)
                    .map(|j| rows.iter().map(|s| f(s, j)).collect())
                    .collect::<Vec<Vec<f64>>>()
            };
            Some(plot::PanelSeries {
                model: r.model.clone(),
                t: rows.iter().map(|s| s.t).collect(),
                q_ref: col(&|s, j| s.q_ref[j]),
                q: col(&|s, j| s.q[j]),
                tau: col(&|s, j| s.tau[j]),
                defl: col(&|s, j| s.defl[j]),
            })
        })
        .collect();
    plot::draw_panels(
        &series,
        "joint angles, errors, torques and tip deflections",
        path,
    )?;
    Ok(())
}

/// The paper's comparison: per point and joint, RF's and FF's errors and how much better RF
/// tracks, in percentage points and relative to FF; for `err_pct` (max over the move) and for
/// the paper's own `paper_err` (at t_f).
pub fn comparison_table(plan: &Plan, rows: &[Comparison]) -> String {
    use std::fmt::Write as _;
    let names = plan.axis_names().join(", ");
    let mut out = String::new();
    let _ = writeln!(
        out,
        "paper comparison: RF against FF per joint (better by = e_FF - e_RF in points; rel = that / e_FF)"
    );
    let _ = writeln!(
        out,
        "  {names:<16} joint | err_pct %: RF      FF   better   rel % | paper_err % at t_f: RF      FF   better   rel %"
    );
    for c in rows {
        for j in 0..c.rf_pct.len().min(c.ff_pct.len()) {
            let rel = |a: f64, b: f64| 100.0 * (b - a) / b;
            let _ = writeln!(
                out,
                "  {:<16} {:>5} | {:>13.3} {:>7.3} {:>8.3} {:>7.1} | {:>22.3} {:>7.3} {:>8.3} {:>7.1}",
                if j == 0 { c.labels.join(", ") } else { String::new() },
                j + 1,
                c.rf_pct[j],
                c.ff_pct[j],
                c.ff_pct[j] - c.rf_pct[j],
                rel(c.rf_pct[j], c.ff_pct[j]),
                c.rf_paper[j],
                c.ff_paper[j],
                c.ff_paper[j] - c.rf_paper[j],
                rel(c.rf_paper[j], c.ff_paper[j]),
            );
        }
    }
    out
}
