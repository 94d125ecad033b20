//! The pictures of a study: the pivot CSV, PNG and SVG of every heatmap, the domain map of the
//! first two axes and a one-axis study's profile, and `sweep simulate --plot`'s figures. It
//! lays out numbers read back from the tables; it never simulates.

use super::boundaries::{axis_is_log, axis_numbers, boundary_curves, Boundaries};
use super::plot::{self, Curve, MapCell};
use super::readback::{domain_metric_columns, FinishedStudy};
use super::table::value_label;
use super::{labels, FileError};
use crate::sweep::plan::{Plan, Slice};
use std::path::{Path, PathBuf};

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
) -> Result<Vec<PathBuf>, FileError> {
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
                                value_label(&plan.grid.axes[k].values[i])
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
        let unit = labels::metric_unit(&h.spec.metric);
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
            let unit = labels::metric_unit(col);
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

/// `sweep simulate --plot`: the paper's figures for one point, every model run.
pub fn draw_point_figures(
    runs: &[crate::simulate::ModelRun],
    n: usize,
    path: &Path,
) -> Result<(), FileError> {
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
