//! The files of a sweep: results.csv and domains.csv as rows arrive, then boundaries.csv,
//! heatmaps, the domain map and manifest.json. It reads finished rows; it never simulates.

use super::plot::{self, Curve};
use crate::metrics::Domain;
use crate::sweep::plan::{metric_unit, Plan, Reduce, Slice};
use crate::sweep::run::{csv_writer, domains_row, num, results_row, Chunk};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Per-point numbers kept in memory for the pictures and boundaries (a few bytes per point).
#[derive(Debug, Clone, Copy)]
pub struct PointSummary {
    /// 0 rigid, 1 semi-elastic, 2 flexible; None: no decision
    pub label: Option<u8>,
    pub d_rr: f32,
    pub d_rf: f32,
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
                    return Err(StudyError::Parse {
                        path: part.clone(),
                        message: "its header differs from this sweep's columns".into(),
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

/// The values that fall in one heatmap cell, combined as they arrive.
#[derive(Debug, Clone, Copy)]
struct Cell {
    sum: f64,
    count: u32,
    max: f64,
    min: f64,
}

impl Cell {
    const EMPTY: Cell = Cell {
        sum: 0.0,
        count: 0,
        max: f64::NEG_INFINITY,
        min: f64::INFINITY,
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
}

/// What the pictures, boundaries and the paper table need, read back from the final CSVs, so a
/// run, a resumed run and a merge of shards all draw from the same numbers.
pub struct FinishedStudy {
    pub summaries: Vec<Option<PointSummary>>,
    /// per heatmap, z in row-major (y outer, x inner); NaN = no value
    pub heatmap_cells: Vec<Vec<f64>>,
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

/// Read `results.csv` and `domains.csv` of `dir` into the summaries.
pub fn read_back(plan: &Plan, dir: &Path) -> Result<FinishedStudy, StudyError> {
    let n = plan.n_links();
    let dpath = dir.join("domains.csv");
    let mut summaries = vec![None; plan.n_points()];
    let mut rd = csv::Reader::from_path(&dpath).map_err(csv_io(&dpath))?;
    let h = rd.headers().map_err(csv_io(&dpath))?.clone();
    let (cp, cd, crr, crf) = (
        column(&h, "point", &dpath)?,
        column(&h, "domain", &dpath)?,
        column(&h, "d_RR", &dpath)?,
        column(&h, "d_RF", &dpath)?,
    );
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
        let f = |c: usize| rec[c].parse::<f64>().map_or(f32::NAN, |v| v as f32);
        summaries[p] = Some(PointSummary {
            label: match &rec[cd] {
                "rigid" => Some(0),
                "semi-elastic" => Some(1),
                "flexible" => Some(2),
                _ => None,
            },
            d_rr: f(crr),
            d_rf: f(crf),
        });
    }
    let rpath = dir.join("results.csv");
    let mut rr = csv::Reader::from_path(&rpath).map_err(csv_io(&rpath))?;
    let h = rr.headers().map_err(csv_io(&rpath))?.clone();
    let (cp, cm) = (column(&h, "point", &rpath)?, column(&h, "model", &rpath)?);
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
                let Ok(v) = rec[metric_cols[k]].parse::<f64>() else {
                    continue;
                };
                let nx = plan.grid.axes[hm.x_axis].values.len();
                let i = coords[hm.y_axis] * nx + coords[hm.x_axis];
                cells[k][i].add(v);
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
        comparison,
    })
}

/// One speed-domain boundary crossing along the first axis.
#[derive(Debug, Clone)]
pub struct Crossing {
    /// value indices of the other axes
    pub others: Vec<usize>,
    pub from: Domain,
    pub to: Domain,
    /// first-axis value of the crossing, interpolated on the deciding distance
    pub x: f64,
}

fn domain_of_label(l: u8) -> Domain {
    match l {
        0 => Domain::Rigid,
        1 => Domain::SemiElastic,
        _ => Domain::Flexible,
    }
}

/// Where, along the first axis, the label changes. The rigid/semi-elastic boundary is where
/// `d_RR` crosses `eps`, the semi-elastic/flexible one where `d_RF` does; both are interpolated
/// linearly between the two grid points that straddle them (clamped to that cell).
pub fn boundaries(plan: &Plan, summaries: &[Option<PointSummary>]) -> Vec<Crossing> {
    let mut out = vec![];
    if !plan.is_product() || plan.grid.axes.is_empty() {
        return out;
    }
    let eps = plan.base.metrics.eps;
    let axes = &plan.grid.axes;
    let nx = axes[0].values.len();
    let stride: usize = axes[1..].iter().map(|a| a.values.len()).product();
    let xs: Vec<f64> = axes[0]
        .values
        .iter()
        .map(|v| crate::sweep::grid::value_as_f64(v).unwrap_or(f64::NAN))
        .collect();
    for rest in 0..stride {
        let others = plan.coords(rest)[1..].to_vec();
        for i in 0..nx.saturating_sub(1) {
            let (a, b) = (i * stride + rest, (i + 1) * stride + rest);
            let (Some(sa), Some(sb)) = (summaries[a], summaries[b]) else {
                continue;
            };
            let (Some(la), Some(lb)) = (sa.label, sb.label) else {
                continue;
            };
            if la == lb {
                continue;
            }
            let cross = |da: f32, db: f32| {
                let (da, db) = (da as f64, db as f64);
                let s = if (db - da).abs() > 0.0 {
                    (eps - da) / (db - da)
                } else {
                    0.5
                };
                let s = if s.is_finite() {
                    s.clamp(0.0, 1.0)
                } else {
                    0.5
                };
                xs[i] + s * (xs[i + 1] - xs[i])
            };
            // Report each boundary the step passes, in the direction of travel.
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
                out.push(Crossing {
                    others: others.clone(),
                    from: domain_of_label(from),
                    to: domain_of_label(to),
                    x,
                });
            }
        }
    }
    out
}

/// Write `boundaries.csv`: the other axes, `from`, `to`, and the first axis's value.
pub fn write_boundaries(
    plan: &Plan,
    crossings: &[Crossing],
    path: &Path,
) -> Result<(), StudyError> {
    let names = plan.axis_names();
    let mut header: Vec<String> = names[1..].to_vec();
    header.extend(["from".to_string(), "to".to_string(), names[0].clone()]);
    let mut w = table(path, &header)?;
    for c in crossings {
        let mut row: Vec<String> = c
            .others
            .iter()
            .enumerate()
            .map(|(k, i)| crate::sweep::grid::value_label(&plan.grid.axes[k + 1].values[*i]))
            .collect();
        row.push(c.from.as_str().into());
        row.push(c.to.as_str().into());
        row.push(num(c.x));
        w.write_record(&row).map_err(csv_io(path))?;
    }
    w.flush().map_err(io(path))
}

/// Boundary curves in the plane of the first two axes (only for grids of exactly two axes),
/// in drawing coordinates (see [`drawn`]). Where the label changes several times along the
/// first axis, the curve follows the first change of each kind: the lowest first-axis value at
/// which the arm leaves (or enters) that domain.
pub fn boundary_curves(plan: &Plan, crossings: &[Crossing]) -> Vec<Curve> {
    if plan.grid.axes.len() != 2 {
        return vec![];
    }
    let ys = drawn(plan, 1);
    let (log_x, _) = axis_scale(plan, 0);
    let mut curves = vec![];
    for (from, to) in [
        (Domain::Rigid, Domain::SemiElastic),
        (Domain::SemiElastic, Domain::Flexible),
    ] {
        let mut first: std::collections::BTreeMap<usize, f64> = Default::default();
        for c in crossings
            .iter()
            .filter(|c| (c.from == from && c.to == to) || (c.from == to && c.to == from))
        {
            let e = first.entry(c.others[0]).or_insert(c.x);
            *e = e.min(c.x);
        }
        let pts: Vec<(f64, f64)> = first
            .into_iter()
            .map(|(iy, x)| (if log_x { x.log10() } else { x }, ys[iy]))
            .collect();
        if !pts.is_empty() {
            curves.push(Curve {
                label: format!("{} | {}", from.as_str(), to.as_str()),
                points: pts,
            });
        }
    }
    curves
}

/// Whether axis `k` is drawn on a log scale (a `log = true` range), and its drawn name.
fn axis_scale(plan: &Plan, k: usize) -> (bool, String) {
    let a = &plan.grid.axes[k];
    let log = a.range.as_ref().is_some_and(|r| r.log);
    (
        log,
        if log {
            format!("log10 {}", a.name)
        } else {
            a.name.clone()
        },
    )
}

/// Axis values as drawn: log10 of a log-spaced axis, so its cells are even.
fn drawn(plan: &Plan, k: usize) -> Vec<f64> {
    let (log, _) = axis_scale(plan, k);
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

/// Pivot CSVs, PNGs and SVGs of every heatmap, and the domain map of the first two axes.
/// Returns the files written.
pub fn write_pictures(
    plan: &Plan,
    finished: &FinishedStudy,
    crossings: &[Crossing],
    dir: &Path,
) -> Result<Vec<PathBuf>, StudyError> {
    let mut files = vec![];
    let curves = boundary_curves(plan, crossings);
    for (h, z) in plan.heatmaps.iter().zip(&finished.heatmap_cells) {
        let x = axis_numbers(plan, h.x_axis);
        let y = axis_numbers(plan, h.y_axis);
        let rows: Vec<Vec<f64>> = z.chunks(x.len().max(1)).map(|r| r.to_vec()).collect();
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
        let map = plot::Heatmap {
            x_name: h.spec.x.clone(),
            x,
            y_name: h.spec.y.clone(),
            y,
            z: rows,
            metric: h.spec.metric.clone(),
            unit: metric_unit(&h.spec.metric).to_string(),
            title: format!("{} of {}{slice}", h.spec.metric, h.spec.model),
        };
        let own_curves: &[Curve] = if h.x_axis == 0 && h.y_axis == 1 {
            &curves
        } else {
            &[]
        };
        // The pivot keeps the values; the picture draws log axes in log10.
        let picture = plot::Heatmap {
            x_name: axis_scale(plan, h.x_axis).1,
            x: drawn(plan, h.x_axis),
            y_name: axis_scale(plan, h.y_axis).1,
            y: drawn(plan, h.y_axis),
            ..map.clone()
        };
        for ext in ["csv", "png", "svg"] {
            let path = dir.join(format!("{}.{ext}", h.stem));
            if ext == "csv" {
                plot::write_pivot_csv(&map, &path)?;
            } else {
                plot::draw_heatmap(&picture, own_curves, &path)?;
            }
            files.push(path);
        }
    }
    if plan.is_product() && plan.grid.axes.len() >= 2 {
        let (nx, ny) = (
            plan.grid.axes[0].values.len(),
            plan.grid.axes[1].values.len(),
        );
        // Worst (most flexible) label over any further axes: the conservative reading.
        let mut labels: Vec<Vec<Option<u8>>> = vec![vec![None; nx]; ny];
        for (p, s) in finished.summaries.iter().enumerate() {
            let Some(Some(l)) = s.map(|s| s.label) else {
                continue;
            };
            let c = plan.coords(p);
            let cell = &mut labels[c[1]][c[0]];
            *cell = Some(cell.map_or(l, |old: u8| old.max(l)));
        }
        let title = if plan.grid.axes.len() > 2 {
            "speed domains (most flexible over the other axes)".to_string()
        } else {
            "speed domains".to_string()
        };
        for ext in ["png", "svg"] {
            let path = dir.join(format!("domain_map.{ext}"));
            plot::draw_domain_map(
                &axis_scale(plan, 0).1,
                &drawn(plan, 0),
                &axis_scale(plan, 1).1,
                &drawn(plan, 1),
                &labels,
                &curves,
                &title,
                &path,
            )?;
            files.push(path);
        }
    }
    Ok(files)
}

/// Write `bytes` to `path` through a temporary file and a rename, so a reader never sees half.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StudyError> {
    let tmp = path.with_extension("tmp");
    let mut f = File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Why `sweep plot` could not redraw: the input (exit 2) or the writing (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum RedrawError {
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error(transparent)]
    Write(#[from] StudyError),
}

impl RedrawError {
    pub fn is_bad_input(&self) -> bool {
        matches!(self, RedrawError::Input { .. })
    }
}

/// `sweep plot`: a heatmap of `metric` of `model` over columns `x` and `y` of a results.csv.
/// Several rows in one cell (a grid of more axes) are combined by `reduce`.
pub fn redraw_heatmap(
    results: &Path,
    x: &str,
    y: &str,
    metric: &str,
    model: &str,
    reduce: &str,
    out: &Path,
) -> Result<(), RedrawError> {
    let input = |message: String| RedrawError::Input {
        path: results.to_path_buf(),
        message,
    };
    let reduce = match reduce {
        "max" => Reduce::Max,
        "min" => Reduce::Min,
        "mean" => Reduce::Mean,
        other => {
            return Err(input(format!(
                "--reduce `{other}` is not one of max, min, mean"
            )))
        }
    };
    let mut reader = csv::Reader::from_path(results).map_err(|e| input(e.to_string()))?;
    let header = reader.headers().map_err(|e| input(e.to_string()))?.clone();
    let col = |name: &str| {
        header.iter().position(|h| h == name).ok_or_else(|| {
            let cols: Vec<&str> = header.iter().collect();
            input(format!("no column `{name}`; columns: {}", cols.join(", ")))
        })
    };
    let (cx, cy, cm, cmodel) = (col(x)?, col(y)?, col(metric)?, col("model")?);
    let mut cells: Vec<(f64, f64, f64)> = vec![];
    let mut models_seen = std::collections::BTreeSet::new();
    for (line, rec) in reader.records().enumerate() {
        let rec = rec.map_err(|e| input(format!("row {}: {e}", line + 2)))?;
        models_seen.insert(rec[cmodel].to_string());
        if &rec[cmodel] != model {
            continue;
        }
        let parse = |c: usize| rec[c].parse::<f64>().ok();
        let (Some(vx), Some(vy)) = (parse(cx), parse(cy)) else {
            return Err(input(format!(
                "row {}: `{x}`/`{y}` are not numbers",
                line + 2
            )));
        };
        cells.push((vx, vy, parse(cm).unwrap_or(f64::NAN)));
    }
    if cells.is_empty() {
        let seen: Vec<String> = models_seen.into_iter().collect();
        return Err(input(format!(
            "no rows of model `{model}` (models: {})",
            seen.join(", ")
        )));
    }
    let distinct = |k: usize| {
        let mut v: Vec<f64> = cells
            .iter()
            .map(|c| if k == 0 { c.0 } else { c.1 })
            .collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let (xs, ys) = (distinct(0), distinct(1));
    let mut acc = vec![vec![Cell::EMPTY; xs.len()]; ys.len()];
    for (vx, vy, v) in &cells {
        let ix = xs.iter().position(|a| a == vx).unwrap_or(0);
        let iy = ys.iter().position(|a| a == vy).unwrap_or(0);
        if v.is_finite() {
            acc[iy][ix].add(*v);
        }
    }
    let z = acc
        .iter()
        .map(|row| row.iter().map(|c| c.value(reduce)).collect())
        .collect();
    let map = plot::Heatmap {
        x_name: x.into(),
        x: xs,
        y_name: y.into(),
        y: ys,
        z,
        metric: metric.into(),
        unit: metric_unit(metric).into(),
        title: format!("{metric} of {model}"),
    };
    plot::draw_heatmap(&map, &[], out).map_err(|e| RedrawError::Write(e.into()))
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
