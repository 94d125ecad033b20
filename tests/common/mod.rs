//! Helpers shared by the GPU test files (`tests/gpu.rs`, `tests/gpu_exact.rs`).
#![allow(dead_code)]

use flexsweep::backend::gpu::GpuContext;
use flexsweep::config::Config;
use flexsweep::metrics::Metrics;
use flexsweep::simulate::{ModelRun, Scenario};
use std::path::Path;

pub fn paper_with(sets: &[(&str, &str)]) -> Scenario {
    let text = std::fs::read_to_string("sweeps/paper.toml").expect("sweeps/paper.toml");
    let sets: Vec<(String, String)> = sets
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
    let cfg = Config::from_toml_str(&text, "paper.toml", Path::new("sweeps"), &sets)
        .expect("paper config");
    Scenario::from_config(&cfg).expect("paper scenario")
}

/// `(name, value)` of every scalar metric, per joint where it has joints (`Option`s as 0/1 flag
/// and value).
pub fn flat(m: &Metrics) -> Vec<(String, f64)> {
    let mut v = Vec::new();
    let mut per = |name: &str, xs: &[f64]| {
        for (j, x) in xs.iter().enumerate() {
            v.push((format!("{name}_{}", j + 1), *x));
        }
    };
    per("err_max", &m.err_max);
    per("err_pct", &m.err_pct);
    per("paper_err", &m.paper_err);
    per("defl_max", &m.defl_max);
    per("tau_peak", &m.tau_peak);
    per("tau_rms", &m.tau_rms);
    per("stress_max", &m.stress_max);
    v.push(("tip_err_max".into(), m.tip_err_max));
    v.push(("tip_err_tf".into(), m.tip_err_tf));
    v.push(("work_net".into(), m.work_net));
    v.push(("work_pos".into(), m.work_pos));
    v.push((
        "residual_rigid_amp".into(),
        m.residual_rigid_amp.unwrap_or(f64::INFINITY),
    ));
    v.push(("defl_ratio_max".into(), m.defl_ratio_max));
    v.push((
        "residual_amp".into(),
        m.residual_amp.unwrap_or(f64::INFINITY),
    ));
    v.push(("settle_time".into(), m.settle_time.unwrap_or(f64::INFINITY)));
    v.push((
        "settled".into(),
        m.settled.map(|s| s as u8 as f64).unwrap_or(-1.0),
    ));
    v
}

pub fn cpu(s: &Scenario, model: &str) -> ModelRun {
    s.simulate(model, false).expect("cpu simulate")
}

/// A context on any adapter (lavapipe included), or None with the skip line; with
/// SWEEP_REQUIRE_GPU=1 no adapter is a failure.
pub fn gpu() -> Option<GpuContext> {
    match GpuContext::new(true) {
        Ok(ctx) => {
            eprintln!("adapter: {:?}", ctx.adapter_summary());
            Some(ctx)
        }
        Err(e) => {
            if std::env::var("SWEEP_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("SWEEP_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            eprintln!("skipped: no GPU adapter ({e})");
            None
        }
    }
}

/// A metric's key: its name without the joint number (`err_max_2` -> `err_max`).
pub fn key(name: &str) -> &str {
    name.trim_end_matches(|c: char| c == '_' || c.is_ascii_digit())
}

/// Per-metric worst differences `(key, abs, rel)` of `a` against `b`.
pub fn measure(acc: &mut Vec<(String, f64, f64)>, a: &Metrics, b: &Metrics) {
    for ((name, x), (_, y)) in flat(a).iter().zip(&flat(b)) {
        let d = if x == y || (x.is_nan() && y.is_nan()) {
            0.0
        } else {
            (x - y).abs()
        };
        let r = if y.abs() > 0.0 { d / y.abs() } else { d };
        match acc.iter_mut().find(|e| e.0 == key(name)) {
            Some(e) => {
                e.1 = e.1.max(d);
                e.2 = e.2.max(r);
            }
            None => acc.push((key(name).to_string(), d, r)),
        }
    }
}
