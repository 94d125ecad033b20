//! Words and numbers for the terminal: rates and durations at a readable precision, a model
//! structure and a backend by name, the paper's comparison table. It formats; it measures
//! nothing.

use super::readback::Comparison;
use crate::sweep::cost::Structure;
use crate::sweep::engine::Engine;
use crate::sweep::plan::Plan;
use std::fmt::Write as _;

/// A number with 3 significant digits, as rates and step counts are shown: `0.300`, `12.3`,
/// `1100`, `2.73e8` (scientific from a million, or below a thousandth).
pub fn sig3(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0".into();
    }
    let e = x.abs().log10().floor() as i32;
    if !(-3..6).contains(&e) {
        return format!("{x:.2e}");
    }
    let unit = 10f64.powi(e - 2);
    let rounded = (x / unit).round() * unit;
    // rounding up may add a digit (999.6 -> 1000): one decimal fewer then
    let e = rounded.abs().log10().floor() as i32;
    if e >= 6 {
        return format!("{rounded:.2e}");
    }
    format!("{rounded:.*}", (2 - e).max(0) as usize)
}

/// Seconds as `0.42 s`, `42 s`, `3 min 20 s`, `2 h 05 min`.
pub fn duration(s: f64) -> String {
    if s < 10.0 {
        return format!("{} s", sig3(s.max(0.0)));
    }
    let s = s.round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}

/// A model structure in words: `FF (2 modes of 4 el. | 2 modes of 4 el., foreshortening, open
/// loop, rk4)`.
pub fn structure(s: &Structure) -> String {
    let links: Vec<String> = s
        .links
        .iter()
        .filter_map(|l| {
            l.map(|(e, m)| match m {
                Some(m) => format!("{m} mode{} of {e} el.", if m == 1 { "" } else { "s" }),
                None => format!("full FE {e} el."),
            })
        })
        .collect();
    let mut parts = vec![];
    if links.is_empty() {
        parts.push("rigid".to_string());
    } else {
        parts.push(links.join(" | "));
        if s.foreshortening {
            parts.push("foreshortening".into());
        }
    }
    parts.push(s.actuation.into());
    parts.push(s.integrator.into());
    format!("{} ({})", s.model, parts.join(", "))
}

/// Where a sweep simulates, for the manifest and the journal: `cpu`, or `gpu: <adapter>
/// (<api>, <driver>, <type>)`.
pub fn engine(e: &Engine) -> String {
    match e {
        Engine::Cpu => "cpu".into(),
        Engine::Gpu { ctx, .. } => {
            let a = ctx.adapter_summary();
            format!(
                "gpu: {} ({}, {}, {})",
                a.name, a.backend, a.driver, a.device_type
            )
        }
    }
}

/// The paper's comparison: per point and joint, RF's and FF's errors and how much better RF
/// tracks, in percentage points and relative to FF; for `err_pct` (max over the move) and for
/// the paper's own `paper_err` (at t_f).
pub fn comparison_table(plan: &Plan, rows: &[Comparison]) -> String {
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
