//! The speed-domain boundaries of a study: the crossings along one axis, or the curves of
//! [`super::boundary::trace`] in the plane of the first two axes, and `boundaries.csv`. It
//! reads verdicts and axes; it never simulates.

use super::readback::PointSummary;
use super::table::{csv_writer, fmt_num, value_label};
use super::{boundary, plot::Curve, FileError};
use crate::metrics::Domain;
use crate::sweep::grid::value_as_f64;
use crate::sweep::plan::Plan;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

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
pub fn write_boundaries(plan: &Plan, b: &Boundaries, path: &Path) -> Result<(), FileError> {
    let names = plan.axis_names();
    if names.len() == 1 {
        let header = ["from".to_string(), "to".to_string(), names[0].clone()];
        let mut w = table(path, &header)?;
        for c in &b.crossings {
            w.write_record([c.from.as_str().into(), c.to.as_str().into(), fmt_num(c.x)])
                .map_err(super::csv_io(path))?;
        }
        return w.flush().map_err(super::io(path));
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
            .map(|(k, v)| value_label(&plan.grid.axes[k + 2].values[*v]))
            .collect();
        lead.extend([
            (i + 1).to_string(),
            domain_of_label(c.left).as_str().into(),
            domain_of_label(c.right).as_str().into(),
            c.closed.to_string(),
        ]);
        for (v, (x, y)) in c.points.iter().enumerate() {
            let mut row = lead.clone();
            row.extend([v.to_string(), fmt_num(*x), fmt_num(*y)]);
            w.write_record(&row).map_err(super::csv_io(path))?;
        }
    }
    w.flush().map_err(super::io(path))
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
pub(super) fn axis_is_log(plan: &Plan, k: usize) -> bool {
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

pub(super) fn axis_numbers(plan: &Plan, k: usize) -> Vec<f64> {
    plan.grid.axes[k]
        .values
        .iter()
        .enumerate()
        .map(|(i, v)| value_as_f64(v).unwrap_or(i as f64))
        .collect()
}

/// Create a file for a CSV table and write its header.
fn table(path: &Path, header: &[String]) -> Result<csv::Writer<BufWriter<File>>, FileError> {
    let f = File::create(path).map_err(super::io(path))?;
    let mut w = csv_writer(BufWriter::new(f));
    w.write_record(header).map_err(super::csv_io(path))?;
    Ok(w)
}
