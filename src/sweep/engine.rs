//! Running (point, model) items: on the CPU over rayon's work-stealing pool (in SIMD lanes where
//! points share a structure) or on the GPU, a chunk of points at a time, into typed records.
//! It knows nothing of files, text or the command line.
//!
//! Determinism: every item is an independent simulation, the lane groups depend on the items
//! only and a chunk's results come back in item order, so they do not depend on the thread
//! count. Memory: one chunk of results at a time.

use super::plan::{Plan, PointSetup};
use super::record::{point_domain, Chunk, ItemResult, PointDomain, Status};
use rayon::prelude::*;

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

/// Options of one execution.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// points per chunk: the unit of parallel work, of durable writes and of resume
    pub chunk_points: usize,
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

/// What one item counts for in the progress: its estimated RK4 steps, and the index of its
/// model structure ([`super::cost::Structure`]) in this run.
#[derive(Debug, Clone, Copy, Default)]
pub struct Weight {
    pub steps: u64,
    pub structure: u32,
}

/// Something the engine tells while it runs, for whoever shows it.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// GPU runs that diverged or went beyond validity are redone on the CPU (once per process)
    RerunOnCpu,
    /// the GPU failed; the rest of the sweep runs on the CPU
    GpuLost(String),
}

/// Who watches a run: told of every finished item (from any worker thread) and of notes.
pub trait Observer: Sync {
    /// One item is done, after `sim_s` seconds inside it.
    fn advance(&self, _weight: Weight, _sim_s: f64) {}
    fn note(&self, _note: Note) {}
}

/// An observer that sees nothing.
pub struct Unobserved;
impl Observer for Unobserved {}

/// A run: the points (in that order, every model of each) cut into chunks, on an engine.
pub struct Job<'a> {
    pub plan: &'a Plan,
    pub points: &'a [usize],
    pub options: &'a RunOptions,
    pub engine: &'a Engine<'a>,
    /// per item of `points` (point-major), what `observer` counts; may be empty
    pub weights: &'a [Weight],
    pub observer: &'a dyn Observer,
}

impl Job<'_> {
    fn size(&self) -> usize {
        self.options.chunk_points.max(1)
    }

    /// How many chunks the points make.
    pub fn chunk_count(&self) -> usize {
        self.points.len().div_ceil(self.size())
    }

    /// The points of chunk `index`.
    pub fn chunk_points(&self, index: usize) -> &[usize] {
        let size = self.size();
        let start = (index * size).min(self.points.len());
        &self.points[start..(start + size).min(self.points.len())]
    }

    /// Run every model of the points of chunk `index`; results point-major, in item order.
    pub fn run_chunk(&self, index: usize) -> Chunk {
        let plan = self.plan;
        let n_models = plan.models.len();
        let batch = self.chunk_points(index);
        let setups: Vec<PointSetup> = batch.par_iter().map(|p| plan.setup(*p)).collect();
        let first = index * self.size() * n_models;
        let weights = self
            .weights
            .get(first..first + batch.len() * n_models)
            .unwrap_or(&[]);
        let results = run_items(self, &setups, batch, weights);
        let domains: Vec<PointDomain> = results
            .chunks(n_models)
            .map(|rs| point_domain(plan, rs))
            .collect();
        Chunk::new(index, batch.to_vec(), setups, results, domains)
    }
}

/// Run one item on the CPU: simulate its point's model.
pub fn run_item(plan: &Plan, setup: &PointSetup, point: usize, model: usize) -> ItemResult {
    let scenario = match &setup.scenario {
        Ok(s) => s,
        Err(reason) => return ItemResult::invalid(point, model, reason.clone()),
    };
    let start = std::time::Instant::now();
    let run = scenario.simulate(&plan.models[model], false);
    ItemResult::from_run(point, model, run, start.elapsed().as_secs_f64())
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

/// Run every model of the chunk's points on the job's engine; results point-major, in item
/// order. `weights[b * models + m]`: what item (b, m) counts for in the observer.
fn run_items(
    job: &Job,
    setups: &[PointSetup],
    batch: &[usize],
    weights: &[Weight],
) -> Vec<ItemResult> {
    use std::sync::atomic::Ordering;
    let plan = job.plan;
    let n_models = plan.models.len();
    let items: Vec<(usize, usize)> = (0..batch.len())
        .flat_map(|b| (0..n_models).map(move |m| (b, m)))
        .collect();
    let weight =
        |(b, m): (usize, usize)| weights.get(b * n_models + m).copied().unwrap_or_default();
    let cpu = |(b, m): (usize, usize)| {
        let r = run_item(plan, &setups[b], batch[b], m);
        job.observer.advance(weight((b, m)), r.sim_s);
        r
    };
    let (ctx, lost) = match job.engine {
        Engine::Cpu if job.options.batch => {
            return cpu_lanes(plan, setups, batch, &items, &|i, sim_s| {
                job.observer.advance(weight(i), sim_s);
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
                let mut item =
                    ItemResult::from_run(batch[b], m, Ok(r.to_model_run(&jobs[k])), each);
                item.on_gpu = true;
                if needs_f64(&item) {
                    // left for the CPU below, which also counts its progress
                    RERUN_ON_CPU.call_once(|| job.observer.note(Note::RerunOnCpu));
                    continue;
                }
                out[index[k]] = Some(item);
                job.observer.advance(weight(items[index[k]]), each);
            }
            if let Some(e) = error {
                job.observer.note(Note::GpuLost(e.to_string()));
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
                    ItemResult::from_run(batch[items[i].0], m, r.run, each)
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
