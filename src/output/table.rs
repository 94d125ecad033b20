//! The tables of a study as text: the columns and rows of `results.csv` and `domains.csv`, and
//! how a number or a grid value is written in a cell. It formats typed records; it never
//! simulates and never decides where a file goes.

use super::store::TableRows;
use crate::sweep::plan::{metric_columns, Plan, PointSetup};
use crate::sweep::record::{Chunk, Counts, ItemResult, PointDomain, Status};
use toml::Value;

/// Shortest text that reads back as the same f64 (Rust's `Display` and `LowerExp` both
/// round-trip): plain for 1e-4 <= |v| < 1e9 and zero, scientific otherwise, so that 1.7e-11
/// is not written with ten leading zeros. Empty when not finite.
pub fn fmt_num(v: f64) -> String {
    if !v.is_finite() {
        String::new()
    } else if v == 0.0 || (1e-4..1e9).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// A grid value as a CSV cell: numbers in Rust's shortest round-trip form (`3.4558`,
/// `200000000000`), strings bare, anything else as TOML writes it.
pub fn value_label(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Float(f) => format!("{f}"),
        Value::Integer(i) => i.to_string(),
        Value::Boolean(b) => b.to_string(),
        other => other.to_string(),
    }
}

fn opt(v: Option<f64>) -> String {
    v.map(fmt_num).unwrap_or_default()
}

/// Write CSV rows through `csv` with the project's settings (header written by the caller).
pub fn csv_writer<W: std::io::Write>(w: W) -> csv::Writer<W> {
    csv::WriterBuilder::new().has_headers(false).from_writer(w)
}

/// Header of `results.csv`.
pub fn results_header(plan: &Plan) -> Vec<String> {
    let mut h: Vec<String> = ["point", "model", "valid", "reason", "diverged"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    h.extend(plan.axis_names());
    h.extend(plan.derived_names.iter().cloned());
    h.extend(metric_columns(plan.n_links()));
    h
}

/// Header of `domains.csv`.
pub fn domains_header(plan: &Plan) -> Vec<String> {
    let mut h = vec!["point".to_string()];
    h.extend(plan.axis_names());
    h.extend(plan.derived_names.iter().cloned());
    h.extend(
        [
            "domain",
            "d_RR",
            "d_RF",
            "e_RR",
            "e_RF",
            "e_FF",
            "beyond_validity",
            "reason",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    h
}

/// The metric cells of a row, in [`metric_columns`] order (empty when there are no metrics).
fn metric_cells(n: usize, m: Option<&crate::metrics::Metrics>, r: &ItemResult) -> Vec<String> {
    let cols = metric_columns(n).len();
    let Some(m) = m else {
        return vec![String::new(); cols];
    };
    let mut c = Vec::with_capacity(cols);
    let v = |xs: &[f64]| xs.iter().map(|x| fmt_num(*x)).collect::<Vec<_>>();
    c.extend(v(&m.err_max));
    c.extend(v(&m.err_pct));
    c.extend(v(&m.paper_err));
    c.push(fmt_num(m.tip_err_max));
    c.push(fmt_num(m.tip_err_tf));
    c.extend(v(&m.defl_max));
    c.push(opt(m.residual_amp));
    c.push(opt(m.residual_rigid_amp));
    c.push(opt(m.settle_time));
    c.push(m.settled.map(|b| b.to_string()).unwrap_or_default());
    c.extend(v(&m.tau_peak));
    c.extend(v(&m.tau_rms));
    c.push(fmt_num(m.work_net));
    c.push(fmt_num(m.work_pos));
    c.extend(v(&m.stress_max));
    c.extend(m.yielded.iter().map(|b| b.to_string()));
    c.push(fmt_num(m.defl_ratio_max));
    c.push(m.beyond_validity.to_string());
    c.push(r.stats.steps.to_string());
    c.push(opt(r.stats.dt));
    c
}

/// The axis and derived cells of a point's rows.
fn point_cells(setup: &PointSetup) -> impl Iterator<Item = String> + '_ {
    let values = setup.values.iter().map(value_label);
    values.chain(setup.derived.iter().map(|v| fmt_num(*v)))
}

/// A row of `results.csv`.
pub fn results_row(plan: &Plan, setup: &PointSetup, r: &ItemResult) -> Vec<String> {
    let (valid, reason, diverged) = match &r.status {
        Status::Invalid(reason) => ("false", reason.clone(), "false"),
        Status::Diverged { t, reason } => (
            "true",
            format!("at t = {} s: {reason}", fmt_num(*t)),
            "true",
        ),
        Status::Completed => ("true", String::new(), "false"),
    };
    let mut row = vec![
        r.point.to_string(),
        plan.models[r.model].clone(),
        valid.into(),
        reason,
        diverged.into(),
    ];
    row.extend(point_cells(setup));
    row.extend(metric_cells(plan.n_links(), r.metrics.as_ref(), r));
    row
}

/// A row of `domains.csv`; `beyond_validity` is empty where the point has no verdict.
pub fn domains_row(point: usize, setup: &PointSetup, d: &PointDomain) -> Vec<String> {
    let mut row = vec![point.to_string()];
    row.extend(point_cells(setup));
    match &d.decision {
        Some(dd) => {
            row.push(dd.domain.as_str().into());
            row.extend([dd.d_rr, dd.d_rf, dd.e_rr, dd.e_rf, dd.e_ff].map(fmt_num));
            row.push(d.beyond_validity.to_string());
            row.push(String::new());
        }
        None => {
            row.extend(std::iter::repeat_n(String::new(), 7));
            row.push(d.reason.clone());
        }
    }
    row
}

/// Records as CSV text, each ending in a line break.
fn records(rows: impl Iterator<Item = Vec<String>>) -> (Vec<u8>, usize) {
    let mut w = csv_writer(Vec::new());
    let mut n = 0;
    for row in rows {
        // writing into memory cannot fail
        let _ = w.write_record(&row);
        n += 1;
    }
    (w.into_inner().unwrap_or_default(), n)
}

/// What a chunk adds to `results.csv` (every model of every point) and to `domains.csv` (every
/// point), in that order: the tables a study's store keeps.
pub fn chunk_rows(plan: &Plan, chunk: &Chunk) -> [TableRows; 2] {
    let n_models = plan.models.len();
    let keys = chunk.points.first().zip(chunk.points.last());
    let keys = keys.map(|(a, b)| (*a, *b));
    let (results, n_results) = records(
        chunk
            .results
            .iter()
            .enumerate()
            .map(|(i, r)| results_row(plan, &chunk.setups[i / n_models.max(1)], r)),
    );
    let (domains, n_domains) = records(
        chunk
            .points
            .iter()
            .zip(&chunk.setups)
            .zip(&chunk.domains)
            .map(|((p, s), d)| domains_row(*p, s, d)),
    );
    [
        TableRows {
            bytes: results,
            rows: n_results,
            keys,
        },
        TableRows {
            bytes: domains,
            rows: n_domains,
            keys,
        },
    ]
}

/// Wall seconds to write one row of results.csv as `sweep run` does and read it back as its
/// pictures do, on one thread: `rows` formatted into memory and parsed again (the cost model's
/// measure of the output, [`crate::sweep::cost::estimate`]).
pub fn row_seconds(plan: &Plan, rows: &[(PointSetup, ItemResult)]) -> f64 {
    if rows.is_empty() {
        return 0.0;
    }
    let repeat = 2000 / rows.len() + 1;
    let t0 = std::time::Instant::now();
    let mut w = csv_writer(Vec::new());
    for _ in 0..repeat {
        for (setup, r) in rows {
            let _ = w.write_record(results_row(plan, setup, r));
        }
    }
    let bytes = w.into_inner().unwrap_or_default();
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(bytes.as_slice());
    let mut sum = 0.0;
    for rec in reader.records().map_while(Result::ok) {
        sum += rec
            .iter()
            .filter_map(|f| f.parse::<f64>().ok())
            .filter(|x| x.is_finite())
            .sum::<f64>();
    }
    std::hint::black_box(sum);
    t0.elapsed().as_secs_f64() / (repeat * rows.len()) as f64
}

/// The counts of a headerless file of `results.csv` rows under `header`, read back from
/// their cells: only for the chunks of a journal written before chunks recorded their counts.
pub fn count_result_rows(header: &[String], bytes: &[u8]) -> Result<Counts, String> {
    let col = |n: &str| header.iter().position(|x| x == n).unwrap_or(0);
    let (cv, cd, cs) = (col("valid"), col("diverged"), col("steps"));
    let mut c = Counts::default();
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(bytes);
    for rec in r.records() {
        let rec = rec.map_err(|e| e.to_string())?;
        let cell = |k: usize| rec.get(k).unwrap_or("");
        c.items += 1;
        c.steps += cell(cs).parse::<u64>().unwrap_or(0);
        if cell(cv) == "false" {
            c.invalid += 1;
        } else if cell(cd) == "true" {
            c.diverged += 1;
        } else {
            c.completed += 1;
        }
    }
    Ok(c)
}
