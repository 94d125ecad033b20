//! `manifest.json`: what was run, by what, how fast and what failed, as a program reads it;
//! the identity of a resolved config. It writes what it is told and reads what it wrote.

use crate::sweep::plan::Plan;
use crate::sweep::record::Counts;
use std::path::Path;

/// The resolved config of a plan as JSON, and its hash.
pub fn resolved_config(plan: &Plan) -> (serde_json::Value, String) {
    let value = serde_json::to_value(&plan.base).unwrap_or(serde_json::Value::Null);
    let text = serde_json::to_string(&value).unwrap_or_default();
    (value, super::store::stable_hash(text.as_bytes()))
}

/// What a manifest says of a run beside its config.
#[derive(Debug, Clone)]
pub struct RunFacts<'a> {
    /// `cpu`, `gpu: <adapter> (...)`, `cpu (merged shards)`
    pub backend: &'a str,
    pub threads: usize,
    pub points: usize,
    /// every simulation of the folder
    pub counts: &'a Counts,
    /// what this process simulated
    pub ran: &'a Counts,
    pub wall_s: f64,
    pub simulations_per_s: f64,
    pub rk4_steps_per_s: f64,
    pub resumed_chunks: usize,
    pub peak_rss_mb: Option<f64>,
    /// a shard's index, count and point range
    pub shard: Option<(usize, usize, std::ops::Range<usize>)>,
}

/// The manifest of a run. Shards also record the study text so that `merge` can rebuild the
/// plan.
pub fn manifest(plan: &Plan, f: &RunFacts) -> String {
    let (config, hash) = resolved_config(plan);
    let mut manifest = serde_json::json!({
        "flexsweep_version": env!("CARGO_PKG_VERSION"),
        "config_file": plan.origin,
        "config_hash": hash,
        "config": config,
        "backend": f.backend,
        "threads": f.threads,
        "points": f.points,
        "models": plan.models,
        "axes": plan.axis_names(),
        "simulations": f.counts.items,
        "completed": f.counts.completed,
        "invalid": f.counts.invalid,
        "diverged": f.counts.diverged,
        "rk4_steps": f.counts.steps,
        "wall_time_s": f.wall_s,
        "simulations_per_s": f.simulations_per_s,
        "simulation_s": f.counts.sim_s,
        // share of thread time not spent inside simulations: planning, scheduling, output
        "engine_overhead": 1.0 - f.counts.sim_s / (f.wall_s * f.threads as f64).max(1e-9),
        "resumed_chunks": f.resumed_chunks,
        // the measured throughput, the unit of `sweep validate`'s estimate and `sweep bench`
        "rk4_steps_per_s": f.rk4_steps_per_s,
        "rate_by_backend": rate_by_backend(f.ran, f.threads),
        "peak_rss_mb": f.peak_rss_mb,
    });
    if let Some((k, n, range)) = &f.shard {
        manifest["shard"] = serde_json::json!({
            "index": k, "count": n, "first_point": range.start, "end_point": range.end,
        });
        manifest["study_text"] = serde_json::Value::String(plan.text.clone());
        manifest["study_sets"] = serde_json::to_value(&plan.sets).unwrap_or_default();
        manifest["study_base_dir"] = serde_json::Value::String(
            std::fs::canonicalize(plan.base_dir())
                .unwrap_or_else(|_| plan.base_dir().to_path_buf())
                .display()
                .to_string(),
        );
    }
    serde_json::to_string_pretty(&manifest).unwrap_or_default()
}

/// The simulations of each backend a run used, with their RK4 steps x simulations per second
/// while that backend was busy: for the CPU its threads' seconds inside simulations over the
/// thread count, for the GPU the time of its batches. Empty when this process ran nothing.
fn rate_by_backend(ran: &Counts, threads: usize) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    let cpu_s = (ran.sim_s - ran.gpu_sim_s).max(0.0) / threads.max(1) as f64;
    let rows = [
        (
            "cpu",
            ran.items - ran.gpu_items,
            ran.steps - ran.gpu_steps,
            cpu_s,
        ),
        ("gpu", ran.gpu_items, ran.gpu_steps, ran.gpu_sim_s),
    ];
    for (name, items, steps, busy_s) in rows {
        if steps == 0 {
            continue;
        }
        out.insert(
            name.into(),
            serde_json::json!({
                "simulations": items,
                "rk4_steps": steps,
                "busy_s": busy_s,
                "rk4_steps_per_s": steps as f64 / busy_s.max(1e-9),
            }),
        );
    }
    serde_json::Value::Object(out)
}

/// The manifest of a folder, if it has one that parses.
pub fn read(dir: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("manifest.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// The counts a manifest records (0 where it records none).
pub fn counts(m: &serde_json::Value) -> Counts {
    let n = |k: &str| m[k].as_u64().unwrap_or(0);
    Counts {
        items: n("simulations") as usize,
        completed: n("completed") as usize,
        invalid: n("invalid") as usize,
        diverged: n("diverged") as usize,
        steps: n("rk4_steps"),
        ..Counts::default()
    }
}

/// What a shard's manifest says of it, for `sweep merge`.
#[derive(Debug, Clone)]
pub struct ShardManifest {
    pub index: usize,
    pub count: usize,
    pub points: std::ops::Range<usize>,
    pub config_hash: serde_json::Value,
    pub study_text: String,
    pub study_sets: Vec<(String, String)>,
    pub study_base_dir: String,
    pub config_file: String,
    pub counts: Counts,
    pub wall_s: Option<f64>,
}

/// Read the manifest of shard folder `dir`; the error says why it is not one.
pub fn read_shard(dir: &Path) -> Result<ShardManifest, String> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "{}: {e} (is it a shard folder of `sweep run --shard`?)",
            path.display()
        )
    })?;
    let m: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let s = &m["shard"];
    let get = |k: &str| s[k].as_u64().map(|v| v as usize);
    let (Some(index), Some(count), Some(a), Some(b)) = (
        get("index"),
        get("count"),
        get("first_point"),
        get("end_point"),
    ) else {
        return Err(format!(
            "{} is not a shard's manifest (no `shard`)",
            path.display()
        ));
    };
    Ok(ShardManifest {
        index,
        count,
        points: a..b,
        config_hash: m["config_hash"].clone(),
        study_text: m["study_text"].as_str().unwrap_or_default().to_string(),
        study_sets: serde_json::from_value(m["study_sets"].clone()).unwrap_or_default(),
        study_base_dir: m["study_base_dir"].as_str().unwrap_or(".").to_string(),
        config_file: m["config_file"].as_str().unwrap_or("study").to_string(),
        counts: counts(&m),
        wall_s: m["wall_time_s"].as_f64(),
    })
}
