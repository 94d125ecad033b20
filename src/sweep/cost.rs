//! What a sweep will cost on this machine: the wall-time estimate of `sweep validate`, from a
//! short calibration rather than a guess, and the estimated steps that progress counts.
//!
//! One simulation costs `a + b * steps` seconds of the pool's time: `a` for what every run does
//! once (the chains, the static state, the highest frequency, the metrics) and `b` per RK4 step.
//! Both depend on the model's *structure* (which links are flexible, their elastic dimension,
//! foreshortening, actuation, integrator: a flexible step costs a hundred rigid ones) and on the
//! machine, its load and the thread count. So they are measured: for each structure of the
//! grid, batches of a short slice of a real point's schedule (a few hundred steps) and of its
//! first step alone run on the same rayon pool as `sweep run` would use, and the difference
//! gives `b`. The sweep's own costs are measured too: resolving every point (what
//! [`validate`] has just done, timed; `run` does it twice, once for the progress weights and
//! once per chunk), and writing and reading back its rows (timed by whoever writes them: the
//! caller hands [`estimate`] that measurement, so that this module needs a run of an item,
//! never its row).
//!
//! The estimate is for the CPU path; the GPU path is not calibrated (its first kernel compile
//! alone takes longer than the whole calibration on lavapipe).

use super::engine::{run_item, Weight};
use super::plan::{Plan, PointSetup};
use super::record::ItemResult;
use crate::simulate::{Actuation, Integrator, Scenario};
use rayon::prelude::*;
use std::time::Instant;

/// What decides the cost of one step of a simulation, apart from the machine.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Structure {
    pub model: String,
    /// per link: None rigid, else (elements, modes kept; None for full FE)
    pub links: Vec<Option<(usize, Option<usize>)>>,
    /// geometric stiffening terms (only when a link is flexible)
    pub foreshortening: bool,
    pub actuation: &'static str,
    pub integrator: &'static str,
}

impl Structure {
    /// The structure of `model` at a point; None when the model does not fit the arm.
    pub fn of(scenario: &Scenario, model: &str) -> Option<Structure> {
        let flexible = crate::simulate::parse_model(model, scenario.arm.links.len()).ok()?;
        let links: Vec<Option<(usize, Option<usize>)>> = flexible
            .iter()
            .zip(&scenario.arm.links)
            .map(|(f, l)| f.then_some((l.elements, l.modes)))
            .collect();
        let any_flexible = links.iter().any(Option::is_some);
        Some(Structure {
            model: model.to_string(),
            links,
            foreshortening: any_flexible && scenario.arm.foreshortening,
            actuation: match scenario.actuation {
                Actuation::OpenLoop => "open loop",
                Actuation::Pd { .. } => "pd",
                Actuation::Prescribed => "prescribed",
            },
            integrator: match scenario.integrator {
                Integrator::Rk4(_) => "rk4",
                Integrator::Dopri5 { .. } => "dopri5",
            },
        })
    }
}

/// The valid simulations of one structure in a grid.
#[derive(Debug, Clone)]
pub struct Tally {
    pub structure: Structure,
    pub items: usize,
    /// estimated RK4 steps of those items
    pub steps: u64,
    /// the first and the last point of this structure (the calibration runs both)
    pub points: Vec<usize>,
}

/// Add `items` (one structure, its estimated steps, its point) to `tallies` in first-seen order.
pub(crate) fn tally(tallies: &mut Vec<Tally>, point: usize, items: Vec<(Structure, u64)>) {
    for (s, steps) in items {
        match tallies.iter_mut().find(|t| t.structure == s) {
            Some(t) => {
                t.items += 1;
                t.steps += steps;
                if t.points.len() < 2 {
                    t.points.push(point);
                } else {
                    t.points[1] = point;
                }
            }
            None => tallies.push(Tally {
                structure: s,
                items: 1,
                steps,
                points: vec![point],
            }),
        }
    }
}

/// The measured cost of one structure and what it adds to the sweep.
#[derive(Debug, Clone)]
pub struct StructureCost {
    pub tally: Tally,
    /// RK4 steps x simulations per second on the pool (all its threads together)
    pub rate: f64,
    /// pool seconds per simulation besides its steps
    pub per_sim_s: f64,
    /// calibration simulations run
    pub runs: usize,
    /// estimated wall seconds of this structure's simulations
    pub seconds: f64,
}

/// The estimated wall time of `sweep run` on the CPU path, and what it rests on.
#[derive(Debug, Clone)]
pub struct Estimate {
    pub structures: Vec<StructureCost>,
    /// wall seconds to resolve every point once, measured by `validate`
    pub resolve_s: f64,
    /// wall seconds of resolving points in the run (twice: progress weights, then per chunk)
    pub setup_s: f64,
    /// wall seconds per row written and read back (one thread: the writer is serial)
    pub row_s: f64,
    /// wall seconds of writing and reading back every row of results.csv and domains.csv
    pub output_s: f64,
    /// the whole estimate
    pub seconds: f64,
    pub threads: usize,
    /// calibration simulations, all structures
    pub runs: usize,
    /// wall seconds the calibration took
    pub calibration_s: f64,
}

/// Steps of the calibration's long slice.
const SLICE_STEPS: u64 = 300;
/// The most seconds one structure is calibrated for.
const MAX_STRUCTURE_S: f64 = 0.5;
/// Calibration stops early once it has taken this share of what it estimates (and 0.1 s).
const CHEAP_SHARE: f64 = 0.05;

/// Rows of a calibration: a finished item and its point, what the writer times.
pub type SampleRows = [(PointSetup, ItemResult)];

/// Calibrate each structure of `v` on the current rayon pool and estimate the run's wall time.
/// `budget_s` bounds the calibration: every structure gets at least one pair of batches, more
/// while its share of the budget lasts. `row_s` times writing and reading back rows like the
/// calibration's (wall seconds per row, one thread), as the run's tables will.
pub fn estimate(
    plan: &Plan,
    v: &Validation,
    budget_s: f64,
    row_s: &dyn Fn(&Plan, &SampleRows) -> f64,
) -> Estimate {
    let start = Instant::now();
    let threads = rayon::current_num_threads();
    let share = (budget_s / v.structures.len().max(1) as f64).min(MAX_STRUCTURE_S);
    let mut rows: Vec<(PointSetup, ItemResult)> = vec![];
    let mut structures = vec![];
    for t in &v.structures {
        let (cost, sample) = calibrate(plan, t, threads, share);
        rows.extend(sample);
        structures.push(cost);
    }
    let row_s = if rows.is_empty() {
        0.0
    } else {
        row_s(plan, &rows)
    };
    let rows_total = (v.simulations + v.points) as f64;
    let output_s = row_s * rows_total;
    let setup_s = 2.0 * v.resolve_s;
    let seconds = structures.iter().map(|s| s.seconds).sum::<f64>() + setup_s + output_s;
    Estimate {
        runs: structures.iter().map(|s| s.runs).sum(),
        structures,
        resolve_s: v.resolve_s,
        setup_s,
        row_s,
        output_s,
        seconds,
        threads,
        calibration_s: start.elapsed().as_secs_f64(),
    }
}

/// Time batches of `2 * threads` simulations of one structure: its first step alone, and a
/// slice of [`SLICE_STEPS`] steps (or the whole schedule when shorter), alternately, until
/// `budget_s` is spent. Returns the cost and one finished row per sample point (to time rows).
fn calibrate(
    plan: &Plan,
    t: &Tally,
    threads: usize,
    budget_s: f64,
) -> (StructureCost, Vec<(PointSetup, ItemResult)>) {
    let model = plan
        .models
        .iter()
        .position(|m| *m == t.structure.model)
        .unwrap_or(0);
    // The slices of each sample point: (setup of one step, setup of the long slice).
    let mut slices = vec![];
    for &p in &t.points {
        let setup = plan.setup(p);
        let Ok(s) = &setup.scenario else { continue };
        let full = plan
            .estimate_steps(s, &t.structure.model)
            .unwrap_or(1)
            .max(1);
        let at = |steps: u64| {
            let mut short = setup.clone();
            if let Ok(sc) = &mut short.scenario {
                sc.t_end = s.t_end * (steps.min(full) as f64 / full as f64);
            }
            short
        };
        let units = (1, SLICE_STEPS.min(full));
        slices.push(((at(1), at(SLICE_STEPS)), units));
    }
    let batch = 2 * threads.max(1);
    // Steps in the estimate's unit: RK4 counts its steps; for Dormand-Prince, whose steps the
    // estimate does not know, the slice's share of the estimated ones.
    let rk4 = t.structure.integrator == "rk4";
    let time_batch = |long: bool| -> (f64, u64, Vec<ItemResult>) {
        let t0 = Instant::now();
        let results: Vec<ItemResult> = (0..batch)
            .into_par_iter()
            .map(|k| {
                let (one, slice) = &slices[k % slices.len()].0;
                let setup = if long { slice } else { one };
                run_item(plan, setup, t.points[0], model)
            })
            .collect();
        let steps = if rk4 {
            results.iter().map(|r| r.stats.steps as u64).sum()
        } else {
            (0..batch)
                .map(|k| {
                    let (one, slice) = &slices[k % slices.len()].1;
                    if long {
                        *slice
                    } else {
                        *one
                    }
                })
                .sum()
        };
        (t0.elapsed().as_secs_f64(), steps, results)
    };
    let (mut w_one, mut w_long, mut s_one, mut s_long, mut n) = (0.0, 0.0, 0u64, 0u64, 0usize);
    let mut sample = vec![];
    if !slices.is_empty() {
        let start = Instant::now();
        loop {
            let (w, s, _) = time_batch(false);
            w_one += w;
            s_one += s;
            let (w, s, results) = time_batch(true);
            w_long += w;
            s_long += s;
            n += batch;
            if sample.is_empty() {
                sample = slices
                    .iter()
                    .map(|((_, slice), _)| slice.clone())
                    .zip(results)
                    .collect();
            }
            let spent = start.elapsed().as_secs_f64();
            // what this structure's run takes by the figures so far (pool seconds per step)
            let so_far = (t.steps as f64 + t.items as f64) * w_long / s_long.max(1) as f64;
            if spent >= budget_s || (spent >= 0.1 && spent >= CHEAP_SHARE * so_far) {
                break;
            }
        }
    }
    // Pool seconds per simulation of each kind and their steps, then the line through them.
    let per_sim = |w: f64| w / n.max(1) as f64;
    let (c_one, c_long) = (per_sim(w_one), per_sim(w_long));
    let (k_one, k_long) = (
        s_one as f64 / n.max(1) as f64,
        s_long as f64 / n.max(1) as f64,
    );
    let (per_step, per_sim_s) = if k_long > k_one && c_long > c_one {
        let b = (c_long - c_one) / (k_long - k_one);
        (b, (c_one - b * k_one).max(0.0))
    } else {
        // noise (a busy machine) or runs that diverged at once: all of it per step
        (c_long / k_long.max(1.0), 0.0)
    };
    let seconds = t.items as f64 * per_sim_s + t.steps as f64 * per_step;
    (
        StructureCost {
            tally: t.clone(),
            rate: if per_step > 0.0 { 1.0 / per_step } else { 0.0 },
            per_sim_s,
            runs: 2 * n,
            seconds,
        },
        sample,
    )
}

/// What each item of `points` (point-major, every model) counts for in the progress of a run:
/// its estimated RK4 steps ([`Plan::estimate_steps`], what `sweep validate` sums) and its model
/// structure, numbered in first-seen order. Items of chunks (of `chunk_points` points) that
/// `done` says are durable count nothing. Returns the weights and the number of structures.
pub fn progress_weights(
    plan: &Plan,
    points: &[usize],
    chunk_points: usize,
    done: &dyn Fn(usize) -> bool,
) -> (Vec<Weight>, usize) {
    let n_models = plan.models.len();
    let size = chunk_points.max(1);
    let chunk_done: Vec<bool> = (0..points.len().div_ceil(size)).map(done).collect();
    // A block of points at a time: a structure per item lives only as long as its block.
    let mut seen: std::collections::HashMap<Structure, u32> = Default::default();
    let mut weights: Vec<Weight> = Vec::with_capacity(points.len() * n_models);
    for (b, block) in points.chunks(1 << 16).enumerate() {
        let estimated: Vec<(u64, Option<Structure>)> = block
            .par_iter()
            .enumerate()
            .flat_map_iter(|(i, p)| {
                let todo = !chunk_done[((b << 16) + i) / size];
                let scenario = todo.then(|| plan.setup(*p).scenario.ok()).flatten();
                (0..n_models)
                    .map(|m| match &scenario {
                        Some(s) => (
                            plan.estimate_steps(s, &plan.models[m]).unwrap_or(0),
                            Structure::of(s, &plan.models[m]),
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
}

/// What `sweep validate` reports: the size and the estimated cost of a sweep.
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
    pub structures: Vec<Tally>,
    /// wall seconds this resolution of every point took (on the current rayon pool)
    pub resolve_s: f64,
}

/// Expand the grid and resolve every point without simulating, a block of points at a time
/// (memory stays flat however large the grid).
pub fn validate(plan: &Plan) -> Validation {
    let start = Instant::now();
    let mut v = Validation {
        points: plan.n_points(),
        simulations: plan.n_items(),
        ..Default::default()
    };
    let block = 1 << 16;
    let mut first = 0;
    type PerPoint = (Option<String>, Vec<(Structure, u64)>);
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
                            Some((Structure::of(&s, m)?, steps))
                        })
                        .collect();
                    (None, items)
                }
            })
            .collect();
        for (k, (reason, items)) in per_point.into_iter().enumerate() {
            v.steps += items.iter().map(|(_, steps)| steps).sum::<u64>();
            tally(&mut v.structures, first + k, items);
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
