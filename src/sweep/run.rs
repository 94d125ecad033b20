//! Running a planned sweep on the CPU: (point, model) items in ordered batches over rayon's
//! work-stealing pool, rows streamed to disk in item order. It knows nothing of the CLI.
//!
//! Determinism: every item is an independent f64 simulation and batches are written in item
//! order, so the output does not depend on the thread count. Memory: one batch of results
//! and per-point summaries of a few numbers (domain, distances, heatmap cells).

use super::plan::{metric_columns, Plan, PointSetup};
use crate::metrics::{classify, Domain, DomainDecision, DomainMetric, Metrics};
use crate::simulate::{domain_models, Outcome, RunStats};
use rayon::prelude::*;
use std::io::Write;

/// What became of one (point, model) item.
#[derive(Debug, Clone)]
pub enum Status {
    /// the point cannot exist (a trapezoid out of range, a non-positive value): nothing ran
    Invalid(String),
    /// the simulation ran away or produced non-finite numbers
    Diverged {
        t: f64,
        reason: String,
    },
    Completed,
}

/// One row of `results.csv`.
#[derive(Debug, Clone)]
pub struct ItemResult {
    pub point: usize,
    pub model: usize,
    pub status: Status,
    pub metrics: Option<Metrics>,
    pub stats: RunStats,
    /// wall seconds spent inside the simulation (for the engine's overhead figure)
    pub sim_s: f64,
    /// simulated on the GPU (its share of the batch's time in `sim_s`), else on the CPU
    pub on_gpu: bool,
}

/// The speed-domain verdict of one point (or why there is none).
#[derive(Debug, Clone)]
pub struct PointDomain {
    pub decision: Option<DomainDecision>,
    pub reason: String,
    /// with a decision: whether a model the rule consulted for it ran beyond the beam model's
    /// validity (`beyond_validity` of its row): the all-flexible truth and the all-rigid model
    /// always, the intermediate model when the point is not rigid
    pub beyond_validity: bool,
}

/// Counts for the summary line and the manifest.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Counts {
    pub items: usize,
    pub completed: usize,
    pub invalid: usize,
    pub diverged: usize,
    pub steps: u64,
    /// wall seconds spent inside simulations, summed over threads
    pub sim_s: f64,
    /// the part of `items`, `steps` and `sim_s` that ran on the GPU
    pub gpu_items: usize,
    pub gpu_steps: u64,
    pub gpu_sim_s: f64,
}

/// Run one item on the CPU: simulate its point's model.
pub fn run_item(plan: &Plan, setup: &PointSetup, point: usize, model: usize) -> ItemResult {
    let scenario = match &setup.scenario {
        Ok(s) => s,
        Err(reason) => return invalid_item(point, model, reason.clone()),
    };
    let start = std::time::Instant::now();
    let run = scenario.simulate(&plan.models[model], false);
    item_from_run(point, model, run, start.elapsed().as_secs_f64())
}

fn invalid_item(point: usize, model: usize, reason: String) -> ItemResult {
    ItemResult {
        point,
        model,
        status: Status::Invalid(reason),
        metrics: None,
        stats: RunStats::default(),
        sim_s: 0.0,
        on_gpu: false,
    }
}

/// The row of a finished simulation, from whichever backend ran it.
pub fn item_from_run(
    point: usize,
    model: usize,
    run: Result<crate::simulate::ModelRun, crate::simulate::SimError>,
    sim_s: f64,
) -> ItemResult {
    let mut r = invalid_item(point, model, String::new());
    r.status = Status::Completed;
    r.sim_s = sim_s;
    match run {
        Ok(run) => {
            r.stats = run.stats;
            match run.outcome {
                Outcome::Completed => r.metrics = run.metrics,
                Outcome::Diverged { t, reason } => r.status = Status::Diverged { t, reason },
            }
        }
        Err(e) => r.status = Status::Invalid(e.to_string()),
    }
    r
}

/// The once-per-run notice that sensitive GPU runs are redone on the CPU.
static RERUN_ON_CPU: std::sync::Once = std::sync::Once::new();

/// Whether a GPU (f32) result must be redone on the CPU in f64 before it may decide a label.
/// An open-loop arm that runs away or bends past the validity threshold is chaotic: there the
/// f32 and f64 paths differ by up to 200 % on the same metric and one may cross the runaway
/// bound while the other completes, whereas within validity they agree to 1e-3 points of
/// err_pct (docs/performance.md). So the f32 kernel decides only runs that completed within
/// validity, and the label of every point is the one the CPU reference would give it there.
fn needs_f64(item: &ItemResult) -> bool {
    match (&item.status, &item.metrics) {
        (Status::Diverged { .. }, _) => true,
        (Status::Completed, Some(m)) => m.beyond_validity,
        _ => false,
    }
}

/// Where the simulations of a sweep run.
pub enum Engine<'a> {
    /// every item on the CPU path (f64, rayon)
    Cpu,
    /// items the kernel supports on the GPU (f32), the others on the CPU; after a device loss
    /// everything left runs on the CPU
    Gpu {
        ctx: &'a crate::backend::gpu::GpuContext,
        lost: std::sync::atomic::AtomicBool,
    },
}

impl Engine<'_> {
    /// For the manifest and the journal: `cpu`, or `gpu: <adapter> (<api>, <driver>)`.
    pub fn describe(&self) -> String {
        match self {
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
}

/// Run every model of the chunk's points on `engine`; results point-major, in item order.
/// `weights[b * models + m]`: the estimated RK4 steps of item (b, m), what `progress` counts.
/// `lanes`: on the CPU, items of one model whose points share a structure and step grid run
/// [`LANES`](crate::simulate::LANES) at a time in lockstep (same results, item by item).
fn run_items(
    plan: &Plan,
    setups: &[PointSetup],
    batch: &[usize],
    engine: &Engine,
    lanes: bool,
    progress: &Reporter,
    weights: &[Weight],
) -> Vec<ItemResult> {
    use std::sync::atomic::Ordering;
    let n_models = plan.models.len();
    let items: Vec<(usize, usize)> = (0..batch.len())
        .flat_map(|b| (0..n_models).map(move |m| (b, m)))
        .collect();
    let weight =
        |(b, m): (usize, usize)| weights.get(b * n_models + m).copied().unwrap_or_default();
    let cpu = |(b, m): (usize, usize)| {
        let r = run_item(plan, &setups[b], batch[b], m);
        progress.advance(weight((b, m)), r.sim_s);
        r
    };
    let (ctx, lost) = match engine {
        Engine::Cpu if lanes => {
            return cpu_lanes(plan, setups, batch, &items, &|i, sim_s| {
                progress.advance(weight(i), sim_s);
            })
        }
        Engine::Cpu => return items.par_iter().map(|i| cpu(*i)).collect(),
        Engine::Gpu { ctx, lost } => (ctx, lost),
    };
    let mut out: Vec<Option<ItemResult>> = (0..items.len()).map(|_| None).collect();
    if !lost.load(Ordering::Relaxed) {
        let packed: Vec<Option<crate::backend::packed::Packed>> = items
            .par_iter()
            .map(|(b, m)| {
                let s = setups[*b].scenario.as_ref().ok()?;
                crate::backend::packed::pack(s, &plan.models[*m]).ok()
            })
            .collect();
        let mut index = vec![];
        let mut jobs = vec![];
        for (i, p) in packed.into_iter().enumerate() {
            if let Some(p) = p {
                index.push(i);
                jobs.push(p);
            }
        }
        if !jobs.is_empty() {
            let start = std::time::Instant::now();
            let (results, error) = ctx.run_partial(&jobs);
            let each = start.elapsed().as_secs_f64() / jobs.len() as f64;
            for (k, r) in results.iter().enumerate() {
                let (b, m) = items[index[k]];
                let mut item = item_from_run(batch[b], m, Ok(r.to_model_run(&jobs[k])), each);
                item.on_gpu = true;
                if needs_f64(&item) {
                    // left for the CPU below, which also counts its progress
                    RERUN_ON_CPU.call_once(|| {
                        eprintln!("note: GPU runs that diverged or bent beyond the model's validity are rerun on the CPU in f64 (f32 rounding would decide them)")
                    });
                    continue;
                }
                out[index[k]] = Some(item);
                progress.advance(weight(items[index[k]]), each);
            }
            if let Some(e) = error {
                eprintln!("warning: the GPU failed ({e}); the rest of the sweep runs on the CPU");
                lost.store(true, Ordering::Relaxed);
            }
        }
    }
    let rest: Vec<usize> = (0..items.len()).filter(|i| out[*i].is_none()).collect();
    let done: Vec<ItemResult> = rest.par_iter().map(|i| cpu(items[*i])).collect();
    for (i, r) in rest.into_iter().zip(done) {
        out[i] = Some(r);
    }
    out.into_iter()
        .map(|r| r.expect("every item ran on one backend"))
        .collect()
}

/// The CPU items in lane groups: up to [`LANES`](crate::simulate::LANES) items in item order
/// with the same [`lane_key`](crate::simulate::lane_key) (same model, structure and step
/// grid) form one group, run by [`simulate_lanes`](crate::simulate::simulate_lanes); the
/// groups depend on the items only, never on the thread count.
fn cpu_lanes(
    plan: &Plan,
    setups: &[PointSetup],
    batch: &[usize],
    items: &[(usize, usize)],
    advance: &(dyn Fn((usize, usize), f64) + Sync),
) -> Vec<ItemResult> {
    use crate::simulate::{lane_key, simulate_lanes, LANES};
    let keys: Vec<Option<String>> = items
        .par_iter()
        .map(|(b, m)| {
            let s = setups[*b].scenario.as_ref().ok()?;
            lane_key(s, &plan.models[*m])
        })
        .collect();
    let mut groups: Vec<Vec<usize>> = vec![];
    let mut open: std::collections::HashMap<&str, usize> = Default::default();
    for (i, key) in keys.iter().enumerate() {
        let Some(key) = key else {
            groups.push(vec![i]);
            continue;
        };
        match open.get(key.as_str()) {
            Some(&g) if groups[g].len() < LANES => groups[g].push(i),
            _ => {
                open.insert(key, groups.len());
                groups.push(vec![i]);
            }
        }
    }
    let done: Vec<Vec<ItemResult>> = groups
        .par_iter()
        .map(|g| {
            let (b0, m) = items[g[0]];
            if g.len() == 1 {
                let r = run_item(plan, &setups[b0], batch[b0], m);
                advance(items[g[0]], r.sim_s);
                return vec![r];
            }
            let scenarios: Vec<&crate::simulate::Scenario> = g
                .iter()
                .map(|&i| {
                    let b = items[i].0;
                    setups[b]
                        .scenario
                        .as_ref()
                        .expect("keyed items have a scenario")
                })
                .collect();
            let start = std::time::Instant::now();
            let runs = simulate_lanes(&scenarios, &plan.models[m]);
            let each = start.elapsed().as_secs_f64() / g.len() as f64;
            g.iter()
                .zip(runs)
                .map(|(&i, r)| {
                    advance(items[i], each);
                    item_from_run(batch[items[i].0], m, r.run, each)
                })
                .collect()
        })
        .collect();
    let mut out: Vec<Option<ItemResult>> = (0..items.len()).map(|_| None).collect();
    for (g, rs) in groups.iter().zip(done) {
        for (&i, r) in g.iter().zip(rs) {
            out[i] = Some(r);
        }
    }
    out.into_iter()
        .map(|r| r.expect("every item is in one group"))
        .collect()
}

/// The domain decision of a point from its items (`results` holds every model of the point).
/// The verdict rests on a run beyond validity when a model whose distance decided it is beyond:
/// rigid is decided by RR against FF; semi-elastic and flexible by RR, then RF, against FF.
pub fn point_domain(plan: &Plan, results: &[ItemResult]) -> PointDomain {
    let wanted = domain_models(plan.n_links());
    let none = |reason: String| PointDomain {
        decision: None,
        reason,
        beyond_validity: false,
    };
    let mut found: Vec<&ItemResult> = vec![];
    for w in &wanted {
        match results.iter().find(|r| plan.models[r.model] == *w) {
            Some(r) => found.push(r),
            None => return none(format!("needs models {}", wanted.join(", "))),
        }
    }
    let mut metrics = vec![];
    for (k, f) in found.iter().enumerate() {
        match (&f.status, &f.metrics) {
            (Status::Completed, Some(m)) => metrics.push(m),
            (Status::Invalid(reason), _) => return none(format!("invalid: {reason}")),
            _ => return none(format!("{} diverged", wanted[k])),
        }
    }
    let metric =
        DomainMetric::parse(&plan.base.metrics.domain_metric).unwrap_or(DomainMetric::ErrPct);
    let one_link = plan.n_links() == 1;
    let decision = classify(
        metrics[0],
        (!one_link).then_some(metrics[1]),
        metrics[2],
        metric,
        plan.base.metrics.eps,
    );
    let consulted: &[usize] = if decision.domain == Domain::Rigid || one_link {
        &[0, 2]
    } else {
        &[0, 1, 2]
    };
    PointDomain {
        beyond_validity: consulted.iter().any(|k| metrics[*k].beyond_validity),
        decision: Some(decision),
        reason: String::new(),
    }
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

/// A number as CSV text: Rust's shortest round-trip form; empty when not finite.
pub fn num(v: f64) -> String {
    crate::output::fmt_num(v)
}

fn opt(v: Option<f64>) -> String {
    v.map(num).unwrap_or_default()
}

/// The metric cells of a row, in [`metric_columns`] order (empty when there are no metrics).
pub fn metric_cells(n: usize, m: Option<&Metrics>, stats: &RunStats) -> Vec<String> {
    let cols = metric_columns(n).len();
    let Some(m) = m else {
        return vec![String::new(); cols];
    };
    let mut c = Vec::with_capacity(cols);
    let v = |xs: &[f64]| xs.iter().map(|x| num(*x)).collect::<Vec<_>>();
    c.extend(v(&m.err_max));
    c.extend(v(&m.err_pct));
    c.extend(v(&m.paper_err));
    c.push(num(m.tip_err_max));
    c.push(num(m.tip_err_tf));
    c.extend(v(&m.defl_max));
    c.push(opt(m.residual_amp));
    c.push(opt(m.residual_rigid_amp));
    c.push(opt(m.settle_time));
    c.push(m.settled.map(|b| b.to_string()).unwrap_or_default());
    c.extend(v(&m.tau_peak));
    c.extend(v(&m.tau_rms));
    c.push(num(m.work_net));
    c.push(num(m.work_pos));
    c.extend(v(&m.stress_max));
    c.extend(m.yielded.iter().map(|b| b.to_string()));
    c.push(num(m.defl_ratio_max));
    c.push(m.beyond_validity.to_string());
    c.push(stats.steps.to_string());
    c.push(opt(stats.dt));
    c
}

/// A row of `results.csv`.
pub fn results_row(plan: &Plan, setup: &PointSetup, r: &ItemResult) -> Vec<String> {
    let (valid, reason, diverged) = match &r.status {
        Status::Invalid(reason) => ("false", reason.clone(), "false"),
        Status::Diverged { t, reason } => {
            ("true", format!("at t = {} s: {reason}", num(*t)), "true")
        }
        Status::Completed => ("true", String::new(), "false"),
    };
    let mut row = vec![
        r.point.to_string(),
        plan.models[r.model].clone(),
        valid.into(),
        reason,
        diverged.into(),
    ];
    row.extend(setup.labels.iter().cloned());
    row.extend(setup.derived.iter().map(|v| num(*v)));
    row.extend(metric_cells(plan.n_links(), r.metrics.as_ref(), &r.stats));
    row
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

/// A row of `domains.csv`; `beyond_validity` is empty where the point has no verdict.
pub fn domains_row(point: usize, setup: &PointSetup, d: &PointDomain) -> Vec<String> {
    let mut row = vec![point.to_string()];
    row.extend(setup.labels.iter().cloned());
    row.extend(setup.derived.iter().map(|v| num(*v)));
    match &d.decision {
        Some(dd) => {
            row.push(dd.domain.as_str().into());
            row.extend([dd.d_rr, dd.d_rf, dd.e_rr, dd.e_rf, dd.e_ff].map(num));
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

/// One finished chunk: consecutive entries of the point list, every model of each.
pub struct Chunk<'a> {
    /// index of the chunk in the run (chunk `c` holds `points[c * size ..]`)
    pub index: usize,
    pub points: &'a [usize],
    pub setups: &'a [PointSetup],
    /// `points.len() * models` results, point-major
    pub results: &'a [ItemResult],
    pub domains: &'a [PointDomain],
}

/// How a run reports its progress on stderr. Progress is counted in estimated RK4 steps
/// ([`Plan::estimate_steps`], what `sweep validate` sums), not in simulations: a flexible model
/// costs a hundred rigid ones, and an ETA by simulations starts low and climbs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Progress {
    /// nothing (the library's default; tests)
    #[default]
    Off,
    /// a bar redrawn in place, for a terminal
    Bar,
    /// a line every 10 s or every 5 % of the steps, whichever comes first, for a log file
    /// (Slurm, nohup)
    Lines,
}

/// Options of one execution.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// points per chunk: the unit of parallel work, of durable writes and of resume
    pub chunk_points: usize,
    pub progress: Progress,
    /// CPU: run points of one structure and step grid in SIMD lanes
    /// ([`simulate_lanes`](crate::simulate::simulate_lanes)); the results are the same
    pub batch: bool,
}

impl RunOptions {
    /// About 256 simulations per chunk: enough to keep every core busy between writes.
    pub fn default_chunk_points(n_models: usize) -> usize {
        (256 / n_models.max(1)).max(1)
    }
}

/// Run `points` (in that order), all models of each, on the current rayon pool, chunk by chunk;
/// chunks for which `done(index)` is true are skipped (resume). Each finished chunk goes to
/// `on_chunk` in order.
pub fn execute(
    plan: &Plan,
    points: &[usize],
    options: &RunOptions,
    engine: &Engine,
    done: &dyn Fn(usize) -> bool,
    on_chunk: &mut dyn FnMut(&Chunk) -> std::io::Result<()>,
) -> std::io::Result<Counts> {
    let n_models = plan.models.len();
    let size = options.chunk_points.max(1);
    // Estimated steps of every item still to do (0 where done or invalid) and its model
    // structure; only when shown.
    let (weights, structures) = if options.progress == Progress::Off {
        (vec![], 0)
    } else {
        let chunk_done: Vec<bool> = (0..points.len().div_ceil(size)).map(done).collect();
        // A block of points at a time: a structure per item lives only as long as its block.
        let mut seen: std::collections::HashMap<super::cost::Structure, u32> = Default::default();
        let mut weights: Vec<Weight> = Vec::with_capacity(points.len() * n_models);
        for (b, block) in points.chunks(1 << 16).enumerate() {
            let estimated: Vec<(u64, Option<super::cost::Structure>)> = block
                .par_iter()
                .enumerate()
                .flat_map_iter(|(i, p)| {
                    let todo = !chunk_done[((b << 16) + i) / size];
                    let scenario = todo.then(|| plan.setup(*p).scenario.ok()).flatten();
                    (0..n_models)
                        .map(|m| match &scenario {
                            Some(s) => (
                                plan.estimate_steps(s, &plan.models[m]).unwrap_or(0),
                                super::cost::Structure::of(s, &plan.models[m]),
                            ),
                            None => (0, None),
                        })
                        .collect::<Vec<_>>()
                })
                .collect();
            weights.extend(estimated.into_iter().map(|(steps, s)| {
                let next = seen.len() as u32;
                Weight {
                    steps,
                    structure: s.map_or(0, |s| *seen.entry(s).or_insert(next)),
                }
            }));
        }
        (weights, seen.len().max(1))
    };
    let todo_items: usize = points
        .chunks(size)
        .enumerate()
        .filter(|(c, _)| !done(*c))
        .map(|(_, b)| b.len() * n_models)
        .sum();
    let progress = Reporter::new(options.progress, &weights, structures, todo_items);
    // In a log, a line at least every 10 s even while one long simulation runs.
    let stop = std::sync::atomic::AtomicBool::new(false);
    let result = std::thread::scope(|scope| {
        let beat = (options.progress == Progress::Lines).then(|| {
            scope.spawn(|| {
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    std::thread::park_timeout(std::time::Duration::from_secs(1));
                    progress.heartbeat();
                }
            })
        });
        let mut run = || -> std::io::Result<Counts> {
            let mut counts = Counts::default();
            for (index, batch) in points.chunks(size).enumerate() {
                if done(index) {
                    continue;
                }
                let setups: Vec<PointSetup> = batch.par_iter().map(|p| plan.setup(*p)).collect();
                let first = index * size * n_models;
                let chunk_weights = weights
                    .get(first..first + batch.len() * n_models)
                    .unwrap_or(&[]);
                let results = run_items(
                    plan,
                    &setups,
                    batch,
                    engine,
                    options.batch,
                    &progress,
                    chunk_weights,
                );
                let domains: Vec<PointDomain> = results
                    .chunks(n_models)
                    .map(|rs| point_domain(plan, rs))
                    .collect();
                for r in &results {
                    counts.add(r);
                }
                on_chunk(&Chunk {
                    index,
                    points: batch,
                    setups: &setups,
                    results: &results,
                    domains: &domains,
                })?;
            }
            Ok(counts)
        };
        let result = run();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(b) = &beat {
            b.thread().unpark();
        }
        result
    });
    progress.finish();
    result
}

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

/// Seconds as `42 s`, `3 min 20 s`, `2 h 05 min`.
fn duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}

/// What one item counts for in the progress: its estimated RK4 steps, and the index of its
/// model structure ([`super::cost::Structure`]) in this run.
#[derive(Debug, Clone, Copy, Default)]
pub struct Weight {
    pub steps: u64,
    pub structure: u32,
}

/// Counts done work (estimated steps and simulations) from any worker thread and shows it as
/// [`Progress`] says. The percentage counts steps; the ETA weighs them by what a step of each
/// structure has cost so far (a flexible step costs many rigid ones), measured as the run goes.
struct Reporter {
    mode: Progress,
    bar: indicatif::ProgressBar,
    total_steps: u64,
    total_items: usize,
    start: std::time::Instant,
    /// steps and items done, the time of the last line and the 5 % mark it was at
    state: std::sync::Mutex<ReporterState>,
}

struct ReporterState {
    steps: u64,
    items: usize,
    last_line: std::time::Instant,
    last_mark: u64,
    /// per structure: estimated steps still to do, steps done, seconds inside them
    left: Vec<u64>,
    done_steps: Vec<u64>,
    done_s: Vec<f64>,
}

impl Reporter {
    const EVERY_S: f64 = 10.0;
    const MARKS: u64 = 20;

    fn new(mode: Progress, weights: &[Weight], structures: usize, total_items: usize) -> Reporter {
        let total_steps: u64 = weights.iter().map(|w| w.steps).sum();
        let mut left = vec![0u64; structures];
        for w in weights {
            if let Some(l) = left.get_mut(w.structure as usize) {
                *l += w.steps;
            }
        }
        let bar = if mode == Progress::Bar {
            indicatif::ProgressBar::new(total_steps.max(1))
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {percent:>3}%  {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let now = std::time::Instant::now();
        Reporter {
            mode,
            bar,
            total_steps,
            total_items,
            start: now,
            state: std::sync::Mutex::new(ReporterState {
                steps: 0,
                items: 0,
                last_line: now,
                last_mark: 0,
                done_steps: vec![0; left.len()],
                done_s: vec![0.0; left.len()],
                left,
            }),
        }
    }

    /// One simulation is done, after `sim_s` seconds inside it.
    fn advance(&self, w: Weight, sim_s: f64) {
        if self.mode == Progress::Off {
            return;
        }
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        let steps = w.steps;
        st.steps += steps;
        st.items += 1;
        let k = w.structure as usize;
        if k < st.left.len() {
            st.left[k] = st.left[k].saturating_sub(steps);
            st.done_steps[k] += steps;
            st.done_s[k] += sim_s;
        }
        let elapsed = self.start.elapsed().as_secs_f64();
        match self.mode {
            Progress::Bar => {
                self.bar.set_position(st.steps);
                self.bar.set_message(format!(
                    "{}/{} simulations, {}/s  eta {}",
                    st.items,
                    self.total_items,
                    sig3(st.items as f64 / elapsed.max(1e-9)),
                    self.eta(&st, elapsed)
                ));
            }
            Progress::Lines => {
                let mark = st.steps * Self::MARKS / self.total_steps.max(1);
                let due = st.last_line.elapsed().as_secs_f64() >= Self::EVERY_S;
                if mark > st.last_mark || due || st.items == self.total_items {
                    st.last_mark = mark;
                    st.last_line = std::time::Instant::now();
                    eprintln!("{}", self.line(&st, elapsed));
                }
            }
            Progress::Off => {}
        }
    }

    /// A line when none was printed for 10 s (called every second by a timer thread).
    fn heartbeat(&self) {
        if self.mode != Progress::Lines {
            return;
        }
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        if st.items < self.total_items && st.last_line.elapsed().as_secs_f64() >= Self::EVERY_S {
            st.last_line = std::time::Instant::now();
            eprintln!("{}", self.line(&st, self.start.elapsed().as_secs_f64()));
        }
    }

    /// `progress: 45% (123/270 simulations, 1.23e8 of 2.73e8 estimated RK4 steps), 12 s, eta
    /// 15 s, 10.2 simulations/s`
    fn line(&self, st: &ReporterState, elapsed: f64) -> String {
        let eta = self.eta(st, elapsed);
        format!(
            "progress: {}% ({}/{} simulations, {} of {} estimated RK4 steps), {}, eta {eta}, {} simulations/s",
            st.steps * 100 / self.total_steps.max(1),
            st.items,
            self.total_items,
            st.steps,
            self.total_steps,
            duration(elapsed),
            sig3(st.items as f64 / elapsed.max(1e-9))
        )
    }

    /// The time left: the elapsed time scaled by the work left over the work done, where work
    /// is the seconds inside simulations, those left costing per step what the steps of their
    /// structure have cost so far (a structure not met yet: the mean of all steps so far).
    fn eta(&self, st: &ReporterState, elapsed: f64) -> String {
        let done_s: f64 = st.done_s.iter().sum();
        let done_steps: u64 = st.done_steps.iter().sum();
        if done_steps == 0 || done_s <= 0.0 {
            return if st.steps > 0 && st.steps >= self.total_steps {
                duration(0.0)
            } else {
                "?".into()
            };
        }
        let mean = done_s / done_steps as f64;
        let left_s: f64 = (0..st.left.len())
            .map(|k| {
                let per_step = if st.done_steps[k] > 0 && st.done_s[k] > 0.0 {
                    st.done_s[k] / st.done_steps[k] as f64
                } else {
                    mean
                };
                st.left[k] as f64 * per_step
            })
            .sum();
        duration(elapsed * left_s / done_s)
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Counts {
    pub fn add(&mut self, r: &ItemResult) {
        self.items += 1;
        self.steps += r.stats.steps as u64;
        self.sim_s += r.sim_s;
        if r.on_gpu {
            self.gpu_items += 1;
            self.gpu_steps += r.stats.steps as u64;
            self.gpu_sim_s += r.sim_s;
        }
        match r.status {
            Status::Invalid(_) => self.invalid += 1,
            Status::Diverged { .. } => self.diverged += 1,
            Status::Completed => self.completed += 1,
        }
    }
}

/// Write CSV rows through `csv` with the project's settings (header written by the caller).
pub fn csv_writer<W: Write>(w: W) -> csv::Writer<W> {
    csv::WriterBuilder::new().has_headers(false).from_writer(w)
}
