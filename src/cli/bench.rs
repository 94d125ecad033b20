//! `sweep bench`: which measurements to make, and their rows printed as each finishes.

use super::{gpu_context, Backend, Failure};
use flexsweep::config::{Config, Kinematics};
use flexsweep::output::text::sig3;
use flexsweep::simulate::Scenario;
use std::io::IsTerminal;

pub fn run_bench(
    backend: Backend,
    points: &[usize],
    t_end: Option<f64>,
    case: Option<&str>,
    file: &std::path::Path,
) -> Result<(), Failure> {
    use flexsweep::backend::{
        bench_cases, bench_cpu_form, bench_cpu_lanes, bench_default_points, bench_gpu, bench_grid,
    };
    use flexsweep::simulate::RhsForm;
    let gpu = if backend == Backend::Cpu {
        None
    } else {
        gpu_context(backend)?
    };
    let threads = rayon::current_num_threads();
    println!(
        "{:<44} {:<14} {:>7} {:>9} {:>9} {:>15} {:>9} {:>7}",
        "backend", "case", "points", "seconds", "sims/s", "steps x sims/s", "vs cpu", "failed"
    );
    let cases: Vec<_> = bench_cases()
        .into_iter()
        .filter(|(name, _)| case.is_none_or(|c| name.contains(c)))
        .collect();
    // One measurement per row: on the smallest grid 1 thread (point form, compiled, batched) and
    // all threads with the point form; on every grid all threads compiled, batched and the GPU.
    // A chain with an exact link runs in the point form whatever form is asked: only that row
    // is measured, and the GPU is compared with it.
    let exact = Config::load(file, &[])
        .map_err(Failure::input)?
        .arm
        .links
        .iter()
        .any(|l| l.kinematics == Kinematics::Exact);
    let cpu_form = if exact {
        RhsForm::Points
    } else {
        RhsForm::Compiled
    };
    let per_case = if exact {
        points.len().max(1) * (1 + usize::from(gpu.is_some())) + usize::from(threads > 1)
    } else {
        points.len().max(1) * (2 + usize::from(gpu.is_some())) + 1 + 3 * usize::from(threads > 1)
    };
    let progress = BenchProgress::new(cases.len() * per_case);
    for (name, sets) in cases {
        let mut sets = sets;
        if let Some(t) = t_end {
            sets.push(("simulation.t_end".into(), t.to_string()));
            sets.push(("trajectory.t_f".into(), t.max(0.6).to_string()));
        }
        let cfg = Config::load(file, &sets).map_err(Failure::input)?;
        let base = Scenario::from_config(&cfg).map_err(Failure::input)?;
        let sizes = if points.is_empty() {
            vec![bench_default_points(name)]
        } else {
            points.to_vec()
        };
        for (k, n) in sizes.iter().enumerate() {
            let grid = bench_grid(&base, *n).map_err(Failure::input)?;
            // One thread and the point form only on the smallest grid: they are the per-core
            // baseline and today's scalar path beside the compiled one.
            // (threads, form, batched in SIMD lanes)
            let mut plan: Vec<(usize, Option<RhsForm>, bool)> = vec![];
            if exact {
                if k == 0 && threads > 1 {
                    plan.push((1, Some(RhsForm::Points), false));
                }
                plan.push((threads, Some(RhsForm::Points), false));
            } else {
                if k == 0 {
                    if threads > 1 {
                        plan.push((1, Some(RhsForm::Points), false));
                        plan.push((1, Some(RhsForm::Compiled), false));
                        plan.push((1, Some(RhsForm::Compiled), true));
                    }
                    plan.push((threads, Some(RhsForm::Points), false));
                }
                plan.push((threads, Some(RhsForm::Compiled), false));
                plan.push((threads, Some(RhsForm::Compiled), true));
            }
            if gpu.is_some() {
                plan.push((0, None, false));
            }
            let mut cpu_all: Option<f64> = None;
            for (t, form, lanes) in plan {
                let what = match form {
                    Some(f) if lanes => format!("cpu {t} thread(s), {f:?}, batched"),
                    Some(f) => format!("cpu {t} thread(s), {f:?}"),
                    None => "gpu".to_string(),
                };
                progress.start(&format!("{what}, {name}, {n} points"));
                let r = match (form, &gpu) {
                    (Some(_), _) if lanes => {
                        bench_cpu_lanes(&grid, "FF", t).map_err(Failure::runtime)?
                    }
                    (Some(f), _) => bench_cpu_form(&grid, "FF", t, f).map_err(Failure::runtime)?,
                    (None, Some(ctx)) => bench_gpu(ctx, &grid, "FF").map_err(Failure::runtime)?,
                    (None, None) => continue,
                };
                // the GPU against the fastest CPU path on all threads (batched where it pays)
                if form == Some(cpu_form) && t == threads {
                    cpu_all = Some(cpu_all.unwrap_or(0.0).max(r.steps_per_s));
                }
                let ratio = match (form, cpu_all) {
                    (None, Some(c)) if c > 0.0 => format!("{:.3}x", r.steps_per_s / c),
                    _ => "".to_string(),
                };
                println!(
                    "{:<44} {:<14} {:>7} {:>9.2} {:>9} {:>15} {:>9} {:>7}",
                    r.backend,
                    name,
                    r.points,
                    r.seconds,
                    sig3(r.sims_per_s),
                    sig3(r.steps_per_s),
                    ratio,
                    r.failed
                );
            }
        }
    }
    progress.finish();
    println!(
        "vs cpu: GPU steps x sims/s over the fastest compiled CPU row (scalar or batched) on {threads} threads, same grid (the point form where a link is exact)"
    );
    Ok(())
}

/// Which bench measurement is running, on stderr: a spinner with the elapsed time on a
/// terminal, one line per measurement in a log. A measurement is timed as a whole, so this
/// counts measurements; the rows appear on stdout as each finishes.
pub struct BenchProgress {
    total: usize,
    done: std::cell::Cell<usize>,
    spinner: Option<indicatif::ProgressBar>,
}

impl BenchProgress {
    fn new(total: usize) -> Self {
        let spinner = std::io::stderr().is_terminal().then(|| {
            let s = indicatif::ProgressBar::new_spinner();
            s.set_style(
                indicatif::ProgressStyle::with_template("{spinner} {msg}  {elapsed}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
            );
            // a redraw every half second costs nothing next to a measurement
            s.enable_steady_tick(std::time::Duration::from_millis(500));
            s
        });
        BenchProgress {
            total,
            done: std::cell::Cell::new(0),
            spinner,
        }
    }

    fn start(&self, what: &str) {
        let k = self.done.get() + 1;
        self.done.set(k);
        let message = format!("bench {k}/{}: {what}", self.total);
        match &self.spinner {
            Some(s) => s.set_message(message),
            None => eprintln!("{message}"),
        }
    }

    fn finish(&self) {
        if let Some(s) = &self.spinner {
            s.finish_and_clear();
        }
    }
}
