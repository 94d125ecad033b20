//! Helpers shared by test files: the paper arm and the elastica cantilever as scenarios, the
//! metrics of a run as a flat list, and the GPU tests' comparisons and adapter rule.
#![allow(dead_code)]

use flexsweep::backend::gpu::{GpuContext, TOLERANCES};
use flexsweep::backend::packed::pack;
use flexsweep::backend::twin;
use flexsweep::config::Config;
use flexsweep::metrics::Metrics;
use flexsweep::simulate::{ModelRun, Outcome, Scenario};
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

/// A horizontal cantilever of `EI = 1 N m^2`, `L = 1 m`, near-massless (`rho A = 1e-8 kg/m`),
/// with a payload of weight `P = k EI / L^2` at its tip.
pub fn elastica_config(k: f64, elements: usize, kinematics: &str) -> String {
    let link_mass = 1e-6 * 1e-2 * 1.0;
    let payload = k / 9.81;
    format!(
        r#"
[arm]
g = 9.81
payload_ratio = {ratio}
[[arm.links]]
length = 1.0
E = 1.0e3
I = 1.0e-3
rho = 1.0e-6
area = 1.0e-2
elements = {elements}
kinematics = "{kinematics}"
[[arm.joints]]
[trajectory]
profile = "quintic"
q_start = [0.0]
q_end = [0.1]
t_f = 1.0
[simulation]
models = ["F"]
initial = "static"
"#,
        ratio = payload / link_mass
    )
}

/// Every metric of `a` within `abs + rel |b|` of `b`, per metric key from `tol`; returns the
/// worst relative difference, or the first violation.
pub fn within(a: &Metrics, b: &Metrics, tol: &dyn Fn(&str) -> (f64, f64)) -> Result<f64, String> {
    let mut worst: f64 = 0.0;
    for ((name, x), (_, y)) in flat(a).iter().zip(&flat(b)) {
        if x == y || (x.is_nan() && y.is_nan()) {
            continue;
        }
        let (abs, rel) = tol(key(name));
        let d = (x - y).abs();
        if d.is_nan() || d > abs + rel * y.abs() {
            return Err(format!(
                "{name}: {x:e} vs {y:e} (diff {d:.2e}, allowed {abs:e} + {rel:e} |b|)"
            ));
        }
        if y.abs() > 0.0 {
            worst = worst.max(d / y.abs());
        }
    }
    if a.yielded != b.yielded {
        return Err(format!("yielded {:?} vs {:?}", a.yielded, b.yielded));
    }
    Ok(worst)
}

/// The tolerance `(abs, rel)` the GPU is held to on a metric key (`gpu::TOLERANCES`).
pub fn gpu_tolerance(k: &str) -> (f64, f64) {
    TOLERANCES
        .iter()
        .find(|t| t.0 == k)
        .map(|t| (t.1, t.2))
        .unwrap_or_else(|| panic!("no tolerance for {k}"))
}

/// `model` at `scenario` on the twin in f32 (the GPU's arithmetic) and in f64: their metrics
/// `(f32, f64)`, after printing the measured differences of this case and adding them to `acc`
/// (see [`measure`]).
pub fn twin_f32_and_f64(
    name: &str,
    scenario: &Scenario,
    model: &str,
    acc: &mut Vec<(String, f64, f64)>,
) -> (Metrics, Metrics) {
    let job = pack(scenario, model).expect("pack");
    let hi = twin::simulate::<f64>(&job, 997);
    let lo = twin::simulate::<f32>(&job, 997);
    assert_eq!(lo.outcome, Outcome::Completed, "{name}");
    let (a, b) = (lo.metrics.unwrap(), hi.metrics.unwrap());
    let mut one = Vec::new();
    measure(&mut one, &a, &b);
    eprintln!(
        "{name}: {:?}",
        one.iter()
            .filter(|e| e.1 > 0.0)
            .map(|e| format!("{} {:.1e}/{:.1e}", e.0, e.1, e.2))
            .collect::<Vec<_>>()
    );
    measure(acc, &a, &b);
    (a, b)
}
