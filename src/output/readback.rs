//! What the pictures, the boundaries and the paper's table need, read back from a study's
//! final CSVs, so that a run, a resumed run and a merge of shards all draw from the same
//! numbers. It parses tables; it never simulates.

use super::plot::MapCell;
use super::FileError;
use crate::sweep::plan::{Plan, Reduce, Slice};
use std::path::Path;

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

fn csv_io(path: &Path) -> impl Fn(csv::Error) -> FileError + '_ {
    move |e| FileError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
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

fn column(header: &csv::StringRecord, name: &str, path: &Path) -> Result<usize, FileError> {
    header
        .iter()
        .position(|h| h == name)
        .ok_or_else(|| FileError::Parse {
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
pub fn read_back(plan: &Plan, dir: &Path) -> Result<FinishedStudy, FileError> {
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
    let bad = |path: &Path, line: usize| FileError::Parse {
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
    let per = |name: &str| -> Result<Vec<usize>, FileError> {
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
                labels: plan
                    .grid
                    .point(point)
                    .iter()
                    .map(super::table::value_label)
                    .collect(),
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
