//! What a person reads and a program parses: the tables of a study ([`table`]) and the store
//! that keeps them ([`store`]), their pictures, boundaries and manifest, progress and terminal
//! text, metrics tables and time series of one point. It formats and files results; it never
//! computes physics and never runs a simulation. It reads [`crate::sweep`]'s typed records;
//! nothing below it reads it.

pub mod boundaries;
pub mod boundary;
pub mod campbell;
pub mod labels;
pub mod manifest;
pub mod pictures;
pub mod plot;
pub mod progress;
pub mod readback;
pub mod redraw;
pub mod store;
pub mod table;
pub mod text;

pub use table::fmt_num;

use crate::metrics::{DomainDecision, Metrics};
use crate::simulate::{ModelRun, Outcome};
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

/// An error while writing or reading back the files of a study: which file and why.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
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

fn io(path: &Path) -> impl Fn(std::io::Error) -> FileError + '_ {
    move |source| FileError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn csv_io(path: &Path) -> impl Fn(csv::Error) -> FileError + '_ {
    move |e| FileError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// Header of the series CSV: `model,t`, per joint `q_ref_j,q_j,qd_j,tau_j`,
/// `tip_x,tip_y,tip_ref_x,tip_ref_y`, per link `defl_j`.
pub fn series_header(n: usize) -> Vec<String> {
    let mut h = vec!["model".to_string(), "t".to_string()];
    for j in 1..=n {
        for name in ["q_ref", "q", "qd", "tau"] {
            h.push(format!("{name}_{j}"));
        }
    }
    h.extend(["tip_x", "tip_y", "tip_ref_x", "tip_ref_y"].map(String::from));
    h.extend((1..=n).map(|j| format!("defl_{j}")));
    h
}

/// Write the series of every run that has one (rows of all models, one after the other).
pub fn write_series<W: Write>(out: W, n: usize, runs: &[ModelRun]) -> csv::Result<()> {
    let mut w = csv::Writer::from_writer(out);
    w.write_record(series_header(n))?;
    for run in runs {
        let Some(series) = &run.series else { continue };
        for s in &series.rows {
            let mut rec = vec![run.model.clone(), fmt_num(s.t)];
            for j in 0..n {
                rec.extend([s.q_ref[j], s.q[j], s.qd[j], s.tau[j]].map(fmt_num));
            }
            rec.extend([s.tip[0], s.tip[1], s.tip_ref[0], s.tip_ref[1]].map(fmt_num));
            rec.extend(s.defl.iter().map(|d| fmt_num(*d)));
            w.write_record(&rec)?;
        }
    }
    w.flush()?;
    Ok(())
}

/// A readable per-model metrics table.
pub fn metrics_table(runs: &[ModelRun]) -> String {
    let mut out = String::new();
    for run in runs {
        let _ = writeln!(
            out,
            "model {}  ({} steps, dt {}, omega_max {:.1} rad/s)",
            run.model,
            run.stats.steps,
            run.stats
                .dt
                .map(|d| format!("{d:.3e} s"))
                .unwrap_or_else(|| "adaptive".into()),
            run.stats.omega_max
        );
        match (&run.outcome, &run.metrics) {
            (Outcome::Diverged { t, reason }, _) => {
                let _ = writeln!(out, "  DIVERGED at t = {t:.6} s: {reason}");
            }
            (Outcome::Completed, Some(m)) => write_metrics(&mut out, m),
            (Outcome::Completed, None) => {}
        }
    }
    out
}

/// `exact` runs (a point whose flexible links have exact kinematics) beside `floating` runs of
/// the same models at the same point with every link floating: per model the joints'
/// `err_max` and `err_pct`, then `tip_err_max` and `defl_ratio_max`.
pub fn kinematics_table(exact: &[ModelRun], floating: &[ModelRun]) -> String {
    let mut out = String::from(
        "exact links beside floating ones (the same point, every link kinematics = \"floating\"):\n",
    );
    let _ = writeln!(
        out,
        "  {:<6} {:<16} {:>12} {:>12} {:>9}",
        "model", "metric", "exact", "floating", "change"
    );
    for (e, f) in exact.iter().zip(floating) {
        let (Some(me), Some(mf)) = (&e.metrics, &f.metrics) else {
            let why = |r: &ModelRun| match &r.outcome {
                Outcome::Diverged { t, .. } => format!("diverged at t = {t:.4} s"),
                Outcome::Completed => "completed".into(),
            };
            let _ = writeln!(
                out,
                "  {:<6} exact {}, floating {}",
                e.model,
                why(e),
                why(f)
            );
            continue;
        };
        let mut row = |name: String, a: f64, b: f64, fmt: fn(f64) -> String| {
            let change = if b != 0.0 {
                format!("{:+.1} %", 100.0 * (a - b) / b.abs())
            } else {
                "-".into()
            };
            let _ = writeln!(
                out,
                "  {:<6} {:<16} {:>12} {:>12} {:>9}",
                e.model,
                name,
                fmt(a),
                fmt(b),
                change
            );
        };
        let sci: fn(f64) -> String = |v| format!("{v:.4e}");
        let fix: fn(f64) -> String = |v| format!("{v:.4}");
        for j in 0..me.err_max.len() {
            row(
                format!("err_max_{} rad", j + 1),
                me.err_max[j],
                mf.err_max[j],
                sci,
            );
        }
        for j in 0..me.err_pct.len() {
            row(
                format!("err_pct_{}", j + 1),
                me.err_pct[j],
                mf.err_pct[j],
                fix,
            );
        }
        row("tip_err_max m".into(), me.tip_err_max, mf.tip_err_max, sci);
        row(
            "defl_ratio_max".into(),
            me.defl_ratio_max,
            mf.defl_ratio_max,
            fix,
        );
    }
    out
}

fn write_metrics(out: &mut String, m: &Metrics) {
    let n = m.err_max.len();
    let _ = writeln!(
        out,
        "  {:<6} {:>12} {:>9} {:>11} {:>11} {:>11} {:>11} {:>12}",
        "joint",
        "err_max rad",
        "err_pct",
        "paper_err%",
        "tau_peak Nm",
        "tau_rms Nm",
        "defl_max m",
        "stress_max Pa"
    );
    for j in 0..n {
        let _ = writeln!(
            out,
            "  {:<6} {:>12.4e} {:>9.4} {:>11.4} {:>11.4} {:>11.4} {:>11.3e} {:>12.3e}{}",
            j + 1,
            m.err_max[j],
            m.err_pct[j],
            m.paper_err[j],
            m.tau_peak[j],
            m.tau_rms[j],
            m.defl_max[j],
            m.stress_max[j],
            if m.yielded[j] { "  YIELDED" } else { "" }
        );
    }
    let _ = writeln!(
        out,
        "  tip_err_max {:.4e} m, tip_err_tf {:.4e} m, work_net {:.4} J, work_pos {:.4} J",
        m.tip_err_max, m.tip_err_tf, m.work_net, m.work_pos
    );
    let _ = writeln!(
        out,
        "  defl_ratio_max {:.4} (largest tip deflection / link length){}",
        m.defl_ratio_max,
        if m.beyond_validity {
            "  BEYOND VALIDITY: the beam model is trusted to moderate deflections only"
        } else {
            ""
        }
    );
    if let Some(r) = m.residual_amp {
        let settle = match (m.settled, m.settle_time) {
            (Some(true), Some(t)) => format!("{t:.4} s"),
            _ => "not settled".into(),
        };
        let _ = writeln!(
            out,
            "  residual_amp {r:.4e} m about the rest pose, settle_time {settle}; {:.4e} m about the rigid pose",
            m.residual_rigid_amp.unwrap_or(f64::NAN)
        );
    }
}

/// The domain label and the numbers behind it.
pub fn domain_line(d: &DomainDecision, metric: &str, eps: f64) -> String {
    format!(
        "speed domain: {}  (d_RR = {:.4}, d_RF = {:.4} on {metric}, eps = {eps}; e_RR = {:.4} %, e_RF = {:.4} %, e_FF = {:.4} %)",
        d.domain, d.d_rr, d.d_rf, d.e_rr, d.e_rf, d.e_ff
    )
}
