//! What a sweep will cost on this machine: the wall-time estimate of `sweep validate`, from a
//! short calibration rather than a guess.
//!
//! One simulation costs `a + b * steps` seconds of the pool's time: `a` for what every run does
//! once (the chains, the static state, the highest frequency, the metrics) and `b` per RK4 step.
//! Both depend on the model's *structure* (which links are flexible, their elastic dimension,
//! foreshortening, actuation, integrator: a flexible step costs a hundred rigid ones) and on the
//! machine, its load and the thread count. So they are measured: for each structure of the
//! grid, batches of a short slice of a real point's schedule (a few hundred steps) and of its
//! first step alone run on the same rayon pool as `sweep run` would use, and the difference
//! gives `b`. The sweep's own costs are measured too: resolving every point (what
//! [`validate`](super::validate) has just done, timed; `run` does it twice, once for the
//! progress weights and once per chunk), and writing and reading back its rows.
//!
//! The estimate is for the CPU path; the GPU path is not calibrated (its first kernel compile
//! alone takes longer than the whole calibration on lavapipe).

use super::plan::Plan;
use super::run::{self, ItemResult};
use super::Validation;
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

    /// `FF (2 modes of 4 el. | 2 modes of 4 el., foreshortening, open loop, rk4)`.
    pub fn describe(&self) -> String {
        let links: Vec<String> = self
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
            if self.foreshortening {
                parts.push("foreshortening".into());
            }
        }
        parts.push(self.actuation.into());
        parts.push(self.integrator.into());
        format!("{} ({})", self.model, parts.join(", "))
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

/// Calibrate each structure of `v` on the current rayon pool and estimate the run's wall time.
/// `budget_s` bounds the calibration: every structure gets at least one pair of batches, more
/// while its share of the budget lasts.
pub fn estimate(plan: &Plan, v: &Validation, budget_s: f64) -> Estimate {
    let start = Instant::now();
    let threads = rayon::current_num_threads();
    let share = (budget_s / v.structures.len().max(1) as f64).min(MAX_STRUCTURE_S);
    let mut rows: Vec<(crate::sweep::plan::PointSetup, ItemResult)> = vec![];
    let mut structures = vec![];
    for t in &v.structures {
        let (cost, sample) = calibrate(plan, t, threads, share);
        rows.extend(sample);
        structures.push(cost);
    }
    let row_s = row_cost(plan, &rows);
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
) -> (
    StructureCost,
    Vec<(crate::sweep::plan::PointSetup, ItemResult)>,
) {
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
                run::run_item(plan, setup, t.points[0], model)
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

/// Wall seconds to write one row of results.csv as `sweep run` does and read it back as its
/// pictures do, on one thread: the calibration's rows, formatted into memory and parsed again.
fn row_cost(plan: &Plan, rows: &[(crate::sweep::plan::PointSetup, ItemResult)]) -> f64 {
    if rows.is_empty() {
        return 0.0;
    }
    let repeat = 2000 / rows.len() + 1;
    let t0 = Instant::now();
    let mut w = run::csv_writer(Vec::new());
    for _ in 0..repeat {
        for (setup, r) in rows {
            let _ = w.write_record(run::results_row(plan, setup, r));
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

/// Seconds as `0.42 s`, `42 s`, `3 min 20 s`, `2 h 05 min`.
pub fn duration(s: f64) -> String {
    if s < 10.0 {
        return format!("{} s", run::sig3(s.max(0.0)));
    }
    let s = s.round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}
