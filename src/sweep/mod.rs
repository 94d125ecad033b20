//! Sweeps: grid expansion ([`grid`]), the plan of (point, model) items ([`plan`]), their
//! execution ([`run`]) and a whole study from file to folder ([`run_study`]).

pub mod cost;
pub mod grid;
pub mod plan;
pub mod refine;
pub mod run;
pub mod slurm;

use crate::output::study::{self, StudyError};
use plan::Plan;
use run::{Counts, RunOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// How a study is run.
#[derive(Debug, Clone)]
pub struct StudyOptions {
    pub out_dir: PathBuf,
    /// replace an existing result folder
    pub force: bool,
    /// continue an interrupted run in `out_dir`, doing only the missing chunks
    pub resume: bool,
    /// run only shard `k` of `n` (0-based)
    pub shard: Option<(usize, usize)>,
    pub run: RunOptions,
}

/// What a finished study reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StudyReport {
    pub points: usize,
    pub counts: Counts,
    pub wall_s: f64,
    pub simulations_per_s: f64,
    pub threads: usize,
    pub files: Vec<PathBuf>,
    /// chunks found done in the journal and skipped
    pub resumed_chunks: usize,
    /// the paper's comparison, small grids only
    #[serde(skip)]
    pub comparison: Vec<study::Comparison>,
    /// what this process simulated (`counts` also holds chunks done before a resume)
    pub ran: Counts,
    /// RK4 steps x simulations per second: `ran`'s steps over the wall time (for a merge, all
    /// steps over the shards' wall times summed)
    pub rk4_steps_per_s: f64,
}

/// Why a study failed after it was planned.
#[derive(Debug, thiserror::Error)]
pub enum StudyRunError {
    #[error("output folder {0} already holds results; pass --resume to continue it or --force to replace it")]
    Exists(PathBuf),
    #[error("cannot resume in {dir}: {reason}")]
    Resume { dir: PathBuf, reason: String },
    #[error("cannot create output folder {path}: {source}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("--shard {k}/{n}: {message}")]
    Shard { k: usize, n: usize, message: String },
    #[error("merge: {0}")]
    Merge(String),
    #[error(transparent)]
    Write(#[from] StudyError),
    #[error("writing results: {0}")]
    Io(#[from] std::io::Error),
}

impl StudyRunError {
    /// The user's input (exit 2) rather than a failure while running (exit 1).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, StudyRunError::Write(_) | StudyRunError::Io(_))
    }
}

/// A stable 64-bit FNV-1a hash, as hex: the identity of a resolved config across runs,
/// machines and Rust versions (std's hasher promises none of these).
pub fn stable_hash(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    format!("{h:016x}")
}

/// The resolved config of a plan as JSON, and its hash.
pub fn resolved_config(plan: &Plan) -> (serde_json::Value, String) {
    let value = serde_json::to_value(&plan.base).unwrap_or(serde_json::Value::Null);
    let text = serde_json::to_string(&value).unwrap_or_default();
    (value, stable_hash(text.as_bytes()))
}

/// Shard `k` of `n`: a contiguous range of points whose estimated cost (RK4 steps over all
/// models; at least 1 per point) is about `1/n` of the total. Every shard computes the same
/// partition, so the `n` ranges cover every point exactly once, in order: shard `k` starts
/// where shard `k - 1` ends, an empty shard (more shards than points) included, so that merge
/// can check that the ranges follow one another.
pub fn shard_range(costs: &[u64], k: usize, n: usize) -> std::ops::Range<usize> {
    let total: u128 = costs.iter().map(|c| (*c).max(1) as u128).sum();
    let mut before: u128 = 0;
    let mut start = None;
    let mut end = costs.len();
    for (p, c) in costs.iter().enumerate() {
        let c = (*c).max(1) as u128;
        // the shard of a point: where its cost's midpoint falls
        let mid2 = 2 * before + c;
        let shard = ((mid2 * n as u128) / (2 * total.max(1))).min(n as u128 - 1) as usize;
        if shard == k && start.is_none() {
            start = Some(p);
        }
        if shard > k {
            end = p;
            break;
        }
        before += c;
    }
    match start {
        Some(s) => s..end.max(s),
        // no point falls in shard k: it is empty where shard k + 1 starts
        None => end..end,
    }
}

/// Estimated cost of every point (0 for an invalid one), in parallel.
pub fn point_costs(plan: &Plan) -> Vec<u64> {
    use rayon::prelude::*;
    (0..plan.n_points())
        .into_par_iter()
        .map(|p| match plan.setup(p).scenario {
            Ok(s) => plan
                .models
                .iter()
                .map(|m| plan.estimate_steps(&s, m).unwrap_or(0))
                .sum(),
            Err(_) => 0,
        })
        .collect()
}

const PARTIAL: &str = ".partial";

/// The journal of a run in progress: its first line names the config and the chunking, each
/// further line a chunk whose rows are on disk.
fn journal_header(
    hash: &str,
    points: &std::ops::Range<usize>,
    chunk_points: usize,
    engine: &str,
) -> String {
    format!(
        "flexsweep journal v1 config {hash} points {}..{} chunk_points {chunk_points} backend {engine}",
        points.start, points.end
    )
}

/// Run the plan's points (or one shard of them) into `options.out_dir`: results.csv,
/// domains.csv, boundaries.csv, heatmaps, domain map and manifest.json. Rows are written
/// durably chunk by chunk with a journal, so `resume` after a crash does only what is missing.
pub fn run_study(
    plan: &Plan,
    options: &StudyOptions,
    engine: &run::Engine,
) -> Result<StudyReport, StudyRunError> {
    let dir = &options.out_dir;
    let partial = dir.join(PARTIAL);
    let journal_path = partial.join("journal");
    let has_results = dir.join("results.csv").exists() || journal_path.exists();
    if has_results && !options.force && !options.resume {
        return Err(StudyRunError::Exists(dir.clone()));
    }
    let start = std::time::Instant::now();
    let range = match options.shard {
        None => 0..plan.n_points(),
        Some((k, n)) => {
            if n == 0 || k >= n {
                return Err(StudyRunError::Shard {
                    k,
                    n,
                    message: "K must be in 0..N".into(),
                });
            }
            shard_range(&point_costs(plan), k, n)
        }
    };
    let points: Vec<usize> = range.clone().collect();
    let (_, hash) = resolved_config(plan);
    let chunk_points = options.run.chunk_points.max(1);
    let header = journal_header(&hash, &range, chunk_points, &engine.describe());
    let mut done = std::collections::BTreeSet::new();
    if options.resume && !journal_path.exists() && dir.join("results.csv").exists() {
        // A finished run: nothing is missing; redraw what is derived from its rows.
        let manifest = std::fs::read_to_string(dir.join("manifest.json")).unwrap_or_default();
        let same = serde_json::from_str::<serde_json::Value>(&manifest)
            .ok()
            .is_some_and(|m| m["config_hash"] == serde_json::Value::String(hash.clone()));
        if !same {
            return Err(StudyRunError::Resume {
                dir: dir.clone(),
                reason: "its results belong to another config; use --force to replace them".into(),
            });
        }
        // Written by another version of flexsweep (e.g. before domains.csv had
        // `beyond_validity`): its rows are not this binary's and nothing here rewrites them.
        for (name, want) in [
            ("results.csv", run::results_header(plan)),
            ("domains.csv", run::domains_header(plan)),
        ] {
            let path = dir.join(name);
            if !path.exists() {
                return Err(StudyRunError::Resume {
                    dir: dir.clone(),
                    reason: format!("{name} is missing; rerun with --force to replace the folder"),
                });
            }
            if let Some(how) = study::columns_differ(&study::read_header(&path)?, &want) {
                return Err(other_columns(dir, name, &how));
            }
        }
        let counts = count_rows(&dir.join("results.csv"))?;
        let mut report = StudyReport {
            points: points.len(),
            simulations_per_s: 0.0,
            counts,
            wall_s: start.elapsed().as_secs_f64(),
            threads: rayon::current_num_threads(),
            files: vec![dir.join("results.csv"), dir.join("domains.csv")],
            resumed_chunks: points.len().div_ceil(chunk_points),
            comparison: vec![],
            ran: Counts::default(),
            rk4_steps_per_s: 0.0,
        };
        if options.shard.is_none() {
            finish_pictures(plan, dir, &mut report)?;
        }
        return Ok(report);
    }
    if options.resume && journal_path.exists() {
        let text = std::fs::read_to_string(&journal_path)?;
        let mut lines = text.lines();
        if lines.next() != Some(header.as_str()) {
            return Err(StudyRunError::Resume {
                dir: dir.clone(),
                reason: "the journal belongs to another config, shard or chunk size".into(),
            });
        }
        let mut recorded = vec![];
        for line in lines {
            // a torn last line (a crash while appending) is simply not done
            if let Some(c) = line
                .strip_prefix("done ")
                .and_then(|c| c.parse::<usize>().ok())
            {
                let (rp, dp) = study::chunk_paths(&partial, c);
                if rp.exists() && dp.exists() {
                    done.insert(c);
                }
            } else if let Some(rest) = line.strip_prefix("columns ") {
                if let Some((name, cols)) = rest.split_once(' ') {
                    recorded.push((name.to_string(), cols.to_string()));
                }
            }
        }
        check_chunk_columns(plan, dir, &partial, &recorded, &done)?;
    } else {
        if options.force || options.resume {
            let _ = std::fs::remove_dir_all(&partial);
            for f in [
                "results.csv",
                "domains.csv",
                "boundaries.csv",
                "manifest.json",
            ] {
                let _ = std::fs::remove_file(dir.join(f));
            }
        }
        std::fs::create_dir_all(&partial).map_err(|source| StudyRunError::CreateDir {
            path: partial.clone(),
            source,
        })?;
        let mut j =
            std::fs::File::create(&journal_path).map_err(|source| StudyRunError::CreateDir {
                path: journal_path.clone(),
                source,
            })?;
        writeln!(j, "{header}")?;
        // The row layout, so that a resume by another version of flexsweep finds out.
        for (name, cols) in chunk_columns(plan) {
            writeln!(j, "columns {name} {cols}")?;
        }
        j.sync_all()?;
    }
    let resumed_chunks = done.len();
    let mut journal = std::fs::OpenOptions::new()
        .append(true)
        .open(&journal_path)?;
    let counts = run::execute(
        plan,
        &points,
        &options.run,
        engine,
        &|c| done.contains(&c),
        &mut |chunk| {
            study::write_chunk(plan, &partial, chunk).map_err(std::io::Error::other)?;
            writeln!(journal, "done {}", chunk.index)?;
            journal.sync_all()
        },
    )?;
    // Counts of the chunks done before the crash come from their rows.
    let n_chunks = points.len().div_ceil(chunk_points);
    let (mut results_parts, mut domain_parts) = (vec![], vec![]);
    for c in 0..n_chunks {
        let (rp, dp) = study::chunk_paths(&partial, c);
        results_parts.push(rp);
        domain_parts.push(dp);
    }
    study::concatenate(
        &dir.join("results.csv"),
        &run::results_header(plan),
        &results_parts,
        false,
    )?;
    study::concatenate(
        &dir.join("domains.csv"),
        &run::domains_header(plan),
        &domain_parts,
        false,
    )?;
    let total = if resumed_chunks > 0 {
        Counts {
            sim_s: counts.sim_s,
            gpu_items: counts.gpu_items,
            gpu_steps: counts.gpu_steps,
            gpu_sim_s: counts.gpu_sim_s,
            ..count_rows(&dir.join("results.csv"))?
        }
    } else {
        counts.clone()
    };
    let wall_s = start.elapsed().as_secs_f64();
    let mut report = StudyReport {
        points: points.len(),
        simulations_per_s: total.items as f64 / wall_s.max(1e-9),
        counts: total,
        wall_s,
        threads: rayon::current_num_threads(),
        files: vec![dir.join("results.csv"), dir.join("domains.csv")],
        resumed_chunks,
        comparison: vec![],
        rk4_steps_per_s: counts.steps as f64 / wall_s.max(1e-9),
        ran: counts,
    };
    let shard = options.shard.map(|(k, n)| (k, n, range.clone()));
    if shard.is_none() {
        finish_pictures(plan, dir, &mut report)?;
    }
    write_manifest(plan, &report, &engine.describe(), shard, dir)?;
    let _ = std::fs::remove_dir_all(&partial);
    Ok(report)
}

/// The refusal to continue a folder whose file `name` has other columns than this binary's.
fn other_columns(dir: &Path, name: &str, how: &str) -> StudyRunError {
    StudyRunError::Resume {
        dir: dir.to_path_buf(),
        reason: format!(
            "{name} was written by another version of flexsweep with other columns ({how}); \
             its rows cannot be continued or mixed with this binary's: rerun with --force to \
             replace the folder"
        ),
    }
}

/// The columns of each chunk row file, as the journal records them (`columns NAME a,b,c`).
fn chunk_columns(plan: &Plan) -> [(&'static str, String); 2] {
    [
        ("results.csv", run::results_header(plan).join(",")),
        ("domains.csv", run::domains_header(plan).join(",")),
    ]
}

/// Before a resume appends to the chunks of an interrupted run: their columns must be this
/// binary's. A journal that records them (`recorded`) is compared name by name; one that does
/// not (an older binary's) by the number of fields of every row of the chunks done.
fn check_chunk_columns(
    plan: &Plan,
    dir: &Path,
    partial: &Path,
    recorded: &[(String, String)],
    done: &std::collections::BTreeSet<usize>,
) -> Result<(), StudyRunError> {
    let split = |s: &str| s.split(',').map(str::to_string).collect::<Vec<_>>();
    for (i, (name, cols)) in chunk_columns(plan).iter().enumerate() {
        let want = split(cols);
        if let Some((_, found)) = recorded.iter().find(|(n, _)| n == name) {
            if let Some(how) = study::columns_differ(&split(found), &want) {
                return Err(other_columns(dir, name, &how));
            }
            continue;
        }
        for &c in done {
            let (rp, dp) = study::chunk_paths(partial, c);
            let path = if i == 0 { rp } else { dp };
            if let Some(n) = study::row_length_differs(&path, want.len())? {
                let how = format!(
                    "its rows in {} have {n} fields, this binary writes {}: {}",
                    path.display(),
                    want.len(),
                    want.iter()
                        .map(|c| format!("`{c}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
                return Err(other_columns(dir, name, &how));
            }
        }
    }
    Ok(())
}

/// Counts read back from a results.csv (after a resume, part of the work ran earlier).
fn count_rows(path: &Path) -> Result<Counts, StudyError> {
    let bad = |message: String| StudyError::Parse {
        path: path.to_path_buf(),
        message,
    };
    let mut r = csv::Reader::from_path(path).map_err(|e| bad(e.to_string()))?;
    let h = r.headers().map_err(|e| bad(e.to_string()))?.clone();
    let col = |n: &str| {
        h.iter()
            .position(|x| x == n)
            .ok_or_else(|| bad(format!("no column `{n}`")))
    };
    let (cv, cd, cs) = (col("valid")?, col("diverged")?, col("steps")?);
    let mut c = Counts::default();
    for rec in r.records() {
        let rec = rec.map_err(|e| bad(e.to_string()))?;
        c.items += 1;
        c.steps += rec[cs].parse::<u64>().unwrap_or(0);
        if &rec[cv] == "false" {
            c.invalid += 1;
        } else if &rec[cd] == "true" {
            c.diverged += 1;
        } else {
            c.completed += 1;
        }
    }
    Ok(c)
}

/// Boundaries, heatmaps and the domain map, from the final CSVs of `dir`.
fn finish_pictures(plan: &Plan, dir: &Path, report: &mut StudyReport) -> Result<(), StudyError> {
    let finished = study::read_back(plan, dir)?;
    let crossings = study::boundaries(plan, &finished.summaries);
    if plan.is_product() && !plan.grid.axes.is_empty() {
        let path = dir.join("boundaries.csv");
        study::write_boundaries(plan, &crossings, &path)?;
        report.files.push(path);
    }
    report
        .files
        .extend(study::write_pictures(plan, &finished, &crossings, dir)?);
    report.comparison = finished.comparison;
    Ok(())
}

/// `manifest.json`: what was run, by what, how fast, and what failed. Shards also record the
/// study text so that `merge` can rebuild the plan.
fn write_manifest(
    plan: &Plan,
    report: &StudyReport,
    backend: &str,
    shard: Option<(usize, usize, std::ops::Range<usize>)>,
    dir: &Path,
) -> Result<(), StudyError> {
    let (config, hash) = resolved_config(plan);
    let mut manifest = serde_json::json!({
        "flexsweep_version": env!("CARGO_PKG_VERSION"),
        "config_file": plan.origin,
        "config_hash": hash,
        "config": config,
        "backend": backend,
        "threads": report.threads,
        "points": report.points,
        "models": plan.models,
        "axes": plan.axis_names(),
        "simulations": report.counts.items,
        "completed": report.counts.completed,
        "invalid": report.counts.invalid,
        "diverged": report.counts.diverged,
        "rk4_steps": report.counts.steps,
        "wall_time_s": report.wall_s,
        "simulations_per_s": report.simulations_per_s,
        "simulation_s": report.counts.sim_s,
        // share of thread time not spent inside simulations: planning, scheduling, output
        "engine_overhead": 1.0 - report.counts.sim_s / (report.wall_s * report.threads as f64).max(1e-9),
        "resumed_chunks": report.resumed_chunks,
        // the measured throughput, the unit of `sweep validate`'s estimate and `sweep bench`
        "rk4_steps_per_s": report.rk4_steps_per_s,
        "rate_by_backend": rate_by_backend(&report.ran, report.threads),
        "peak_rss_mb": peak_rss_mb(),
    });
    if let Some((k, n, range)) = shard {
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
    let text = serde_json::to_string_pretty(&manifest).unwrap_or_default();
    study::write_atomic(&dir.join("manifest.json"), text.as_bytes())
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

/// Peak resident memory of this process so far, MB (VmHWM of /proc/self/status; None where
/// there is none, outside Linux).
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// `sweep merge`: combine shard folders into what one unsharded run writes (the CSVs byte for
/// byte). Refuses shards of different configs, and missing or repeated shards, by name.
pub fn merge(
    shards: &[PathBuf],
    out_dir: &Path,
    force: bool,
) -> Result<StudyReport, StudyRunError> {
    let start = std::time::Instant::now();
    let fail = |m: String| StudyRunError::Merge(m);
    if shards.is_empty() {
        return Err(fail("give the shard folders to merge".into()));
    }
    let mut found: Vec<(usize, usize, usize, usize, PathBuf, serde_json::Value)> = vec![];
    for d in shards {
        let path = d.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            fail(format!(
                "{}: {e} (is it a shard folder of `sweep run --shard`?)",
                path.display()
            ))
        })?;
        let m: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| fail(format!("{}: {e}", path.display())))?;
        let s = &m["shard"];
        let get = |k: &str| s[k].as_u64().map(|v| v as usize);
        let (Some(k), Some(n), Some(a), Some(b)) = (
            get("index"),
            get("count"),
            get("first_point"),
            get("end_point"),
        ) else {
            return Err(fail(format!(
                "{} is not a shard's manifest (no `shard`)",
                path.display()
            )));
        };
        found.push((k, n, a, b, d.clone(), m));
    }
    let hash0 = found[0].5["config_hash"].clone();
    for f in &found[1..] {
        if f.5["config_hash"] != hash0 {
            return Err(fail(format!(
                "{} was run with another config (hash {}) than {} (hash {})",
                f.4.display(),
                f.5["config_hash"],
                found[0].4.display(),
                hash0
            )));
        }
    }
    let n = found[0].1;
    if let Some(f) = found.iter().find(|f| f.1 != n) {
        return Err(fail(format!(
            "{} is shard {} of {}, the others of {n}",
            f.4.display(),
            f.0,
            f.1
        )));
    }
    found.sort_by_key(|f| f.0);
    for w in found.windows(2) {
        if w[0].0 == w[1].0 {
            return Err(fail(format!(
                "shard {} appears twice: {} and {}",
                w[0].0,
                w[0].4.display(),
                w[1].4.display()
            )));
        }
    }
    let missing: Vec<String> = (0..n)
        .filter(|k| !found.iter().any(|f| f.0 == *k))
        .map(|k| k.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(fail(format!(
            "shards {} of {n} are missing",
            missing.join(", ")
        )));
    }
    let m0 = &found[0].5;
    let text = m0["study_text"].as_str().unwrap_or_default().to_string();
    let sets: Vec<(String, String)> =
        serde_json::from_value(m0["study_sets"].clone()).unwrap_or_default();
    let base_dir = PathBuf::from(m0["study_base_dir"].as_str().unwrap_or("."));
    let origin = m0["config_file"].as_str().unwrap_or("study").to_string();
    let plan = Plan::from_toml_str(&text, &origin, &base_dir, &sets).map_err(|e| {
        fail(format!(
            "rebuilding the study from {}: {e}",
            found[0].4.display()
        ))
    })?;
    let mut expect = 0;
    for f in &found {
        if f.2 != expect {
            return Err(fail(format!(
                "{} starts at point {} but the previous shard ended at {expect}",
                f.4.display(),
                f.2
            )));
        }
        expect = f.3;
    }
    if expect != plan.n_points() {
        return Err(fail(format!(
            "the shards end at point {expect} of {}",
            plan.n_points()
        )));
    }
    if out_dir.join("results.csv").exists() && !force {
        return Err(StudyRunError::Exists(out_dir.to_path_buf()));
    }
    std::fs::create_dir_all(out_dir).map_err(|source| StudyRunError::CreateDir {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let parts = |name: &str| found.iter().map(|f| f.4.join(name)).collect::<Vec<_>>();
    study::concatenate(
        &out_dir.join("results.csv"),
        &run::results_header(&plan),
        &parts("results.csv"),
        true,
    )?;
    study::concatenate(
        &out_dir.join("domains.csv"),
        &run::domains_header(&plan),
        &parts("domains.csv"),
        true,
    )?;
    let counts = count_rows(&out_dir.join("results.csv"))?;
    let shard_wall: f64 = found
        .iter()
        .filter_map(|f| f.5["wall_time_s"].as_f64())
        .sum();
    let mut report = StudyReport {
        points: plan.n_points(),
        simulations_per_s: counts.items as f64 / shard_wall.max(1e-9),
        wall_s: start.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
        files: vec![out_dir.join("results.csv"), out_dir.join("domains.csv")],
        resumed_chunks: 0,
        comparison: vec![],
        rk4_steps_per_s: counts.steps as f64 / shard_wall.max(1e-9),
        ran: Counts::default(),
        counts,
    };
    finish_pictures(&plan, out_dir, &mut report)?;
    write_manifest(&plan, &report, "cpu (merged shards)", None, out_dir)?;
    Ok(report)
}

/// What `sweep validate` prints: the size and the estimated cost of a sweep.
#[derive(Debug, Clone, Default)]
pub struct Validation {
    pub points: usize,
    pub simulations: usize,
    pub invalid_points: usize,
    /// RK4 steps of all valid simulations
    pub steps: u64,
    /// the first few invalid points and why
    pub examples: Vec<(usize, String)>,
    /// the valid simulations by model structure, in the order first met
    pub structures: Vec<cost::Tally>,
    /// wall seconds this resolution of every point took (on the current rayon pool)
    pub resolve_s: f64,
}

/// Expand the grid and resolve every point without simulating, a block of points at a time
/// (memory stays flat however large the grid).
pub fn validate(plan: &Plan) -> Validation {
    use rayon::prelude::*;
    let start = std::time::Instant::now();
    let mut v = Validation {
        points: plan.n_points(),
        simulations: plan.n_items(),
        ..Default::default()
    };
    let block = 1 << 16;
    let mut first = 0;
    type PerPoint = (Option<String>, Vec<(cost::Structure, u64)>);
    while first < plan.n_points() {
        let end = (first + block).min(plan.n_points());
        let per_point: Vec<PerPoint> = (first..end)
            .into_par_iter()
            .map(|p| match plan.setup(p).scenario {
                Err(reason) => (Some(reason), vec![]),
                Ok(s) => {
                    let items = plan
                        .models
                        .iter()
                        .filter_map(|m| {
                            let steps = plan.estimate_steps(&s, m).ok()?;
                            Some((cost::Structure::of(&s, m)?, steps))
                        })
                        .collect();
                    (None, items)
                }
            })
            .collect();
        for (k, (reason, items)) in per_point.into_iter().enumerate() {
            v.steps += items.iter().map(|(_, steps)| steps).sum::<u64>();
            cost::tally(&mut v.structures, first + k, items);
            if let Some(r) = reason {
                v.invalid_points += 1;
                if v.examples.len() < 5 {
                    v.examples.push((first + k, r));
                }
            }
        }
        first = end;
    }
    v.resolve_s = start.elapsed().as_secs_f64();
    v
}
