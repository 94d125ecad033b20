//! `sweep run`, `merge`, `slurm` and `validate`: a study's arguments turned into options, the
//! library's study run, and its summary printed.

use super::{default_out, gpu_context, parse_sets, set_threads, warn_about, Backend, Failure};
use flexsweep::backend::gpu::GpuContext;
use flexsweep::output::text::sig3;
use flexsweep::output::{self, progress};
use flexsweep::study::{run_study, StudyOptions};
use flexsweep::sweep::engine::{Engine, RunOptions};
use flexsweep::sweep::plan::Plan;
use std::io::IsTerminal;
use std::path::PathBuf;

/// The arguments of `sweep run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// study TOML with a [grid] table (see sweeps/)
    pub file: PathBuf,
    /// output folder (default: results/<file stem>)
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// override a scalar of the file by its dotted path (applied before the grid)
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
    /// worker threads (default: all cores)
    #[arg(long)]
    pub threads: Option<usize>,
    /// replace results already in the output folder
    #[arg(long)]
    pub force: bool,
    /// continue an interrupted run in the output folder: only the missing work is done
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// run shard K of N (0-based), e.g. 2/8; `sweep merge` combines the shard folders
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// points per durable chunk (the unit of resume); default ~256 simulations (CPU), ~4096 (software GPU), ~131072 (hardware GPU)
    #[arg(long, hide = true)]
    pub chunk_points: Option<usize>,
    /// CPU: run every simulation on its own, not 4 points of one structure in SIMD lanes (the
    /// results are the same bit for bit; this is for timing and checking)
    #[arg(long)]
    pub no_batch: bool,
    /// where to simulate: auto (a hardware GPU if any, else CPU), gpu (any adapter), cpu
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: Backend,
    /// run grids larger than --max-points
    #[arg(long)]
    pub yes: bool,
    /// refuse larger grids unless --yes is given
    #[arg(long, default_value_t = 100_000)]
    pub max_points: usize,
}

pub fn parse_shard(s: &str) -> Result<(usize, usize), Failure> {
    let bad = || {
        Failure::input(format!(
            "--shard `{s}`: expected K/N with 0 <= K < N, e.g. 0/4"
        ))
    };
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || k >= n {
        return Err(bad());
    }
    Ok((k, n))
}

pub fn study_failure(e: flexsweep::study::StudyRunError) -> Failure {
    let bad = e.is_bad_input();
    Failure::of(e, bad)
}

pub fn run_sweep(a: RunArgs) -> Result<(), Failure> {
    let file = &a.file;
    let plan = Plan::load(file, &parse_sets(&a.sets)?).map_err(Failure::input)?;
    warn_about(&plan.base);
    if plan.n_points() > a.max_points && !a.yes {
        return Err(Failure::input(format!(
            "{}: the grid has {} points, more than --max-points {}; pass --yes to run it \
             (`sweep validate` estimates the cost)",
            file.display(),
            plan.n_points(),
            a.max_points
        )));
    }
    let shard = a.shard.as_deref().map(parse_shard).transpose()?;
    set_threads(a.threads)?;
    let gpu = gpu_context(a.backend)?;
    let engine = match &gpu {
        Some(ctx) => Engine::Gpu {
            ctx,
            lost: std::sync::atomic::AtomicBool::new(false),
        },
        None => Engine::Cpu,
    };
    let out_dir = a.out.unwrap_or_else(|| default_out(file));
    if let Some(0) = a.chunk_points {
        return Err(Failure::input("--chunk-points must be at least 1"));
    }
    let options = StudyOptions {
        out_dir: out_dir.clone(),
        force: a.force,
        resume: a.resume,
        shard,
        run: RunOptions {
            chunk_points: a.chunk_points.unwrap_or_else(|| match engine {
                // a GPU wants thousands of simulations per dispatch (100 k+ if discrete)
                Engine::Gpu { ctx, .. } => {
                    (ctx.chunk_simulations() / plan.models.len().max(1)).max(1)
                }
                Engine::Cpu => RunOptions::default_chunk_points(plan.models.len()),
            }),
            batch: !a.no_batch,
        },
        progress: if std::io::stderr().is_terminal() {
            progress::Mode::Bar
        } else {
            progress::Mode::Lines
        },
    };
    eprintln!(
        "{} points x {} models = {} simulations on {} ({} CPU threads){}",
        plan.n_points(),
        plan.models.len(),
        plan.n_items(),
        output::text::engine(&engine),
        rayon::current_num_threads(),
        shard
            .map(|(k, n)| format!(", shard {k}/{n}"))
            .unwrap_or_default()
    );
    let report = run_study(&plan, &options, &engine).map_err(study_failure)?;
    if report.resumed_chunks > 0 {
        eprintln!(
            "resumed: {} chunks were already done",
            report.resumed_chunks
        );
    }
    if !report.comparison.is_empty() {
        print!(
            "{}",
            output::text::comparison_table(&plan, &report.comparison)
        );
    }
    print_summary(&report, &out_dir);
    Ok(())
}

pub fn print_summary(report: &flexsweep::study::StudyReport, out_dir: &std::path::Path) {
    println!(
        "{} simulations ({} completed, {} invalid, {} diverged) of {} points in {:.1} s, {} simulations/s on {} threads -> {}",
        report.counts.items,
        report.counts.completed,
        report.counts.invalid,
        report.counts.diverged,
        report.points,
        report.wall_s,
        sig3(report.simulations_per_s),
        report.threads,
        out_dir.display()
    );
}

pub fn run_slurm(opts: flexsweep::study::slurm::SlurmOptions, submit: bool) -> Result<(), Failure> {
    // The study must plan before any job is written.
    let plan = Plan::load(&opts.study, &[]).map_err(Failure::input)?;
    let s = flexsweep::study::slurm::write_and_submit(&opts, submit).map_err(|e| {
        let bad = e.is_bad_input();
        Failure::of(e, bad)
    })?;
    if opts.tasks > plan.n_points() {
        let empty = opts.tasks - plan.n_points();
        eprintln!(
            "note: {} tasks for {} points: {empty} {} no point to run (finishing at once; the \
             merge takes {} as empty shards)",
            opts.tasks,
            plan.n_points(),
            if empty == 1 { "task has" } else { "tasks have" },
            if empty == 1 { "it" } else { "them" },
        );
    }
    println!("array script: {}", s.array_script.display());
    println!("merge script: {}", s.merge_script.display());
    if let (Some(a), Some(m)) = (&s.array_job, &s.merge_job) {
        println!("submitted: array job {a}, merge job {m} (afterok:{a})");
    }
    Ok(())
}

pub fn run_merge(shards: &[PathBuf], out: &std::path::Path, force: bool) -> Result<(), Failure> {
    let report = flexsweep::study::merge(shards, out, force).map_err(study_failure)?;
    print_summary(&report, out);
    Ok(())
}

pub fn run_validate(
    file: &std::path::Path,
    sets: &[String],
    yes: bool,
    max_points: usize,
    threads: Option<usize>,
    backend: Backend,
) -> Result<(), Failure> {
    let plan = Plan::load(file, &parse_sets(sets)?).map_err(Failure::input)?;
    warn_about(&plan.base);
    if plan.n_points() > max_points && !yes {
        println!(
            "{} points x {} models = {} simulations; more than --max-points {max_points}: \
             points not resolved (pass --yes to check every point and estimate the cost)",
            plan.n_points(),
            plan.models.len(),
            plan.n_items()
        );
        println!("axes: {}", plan.axis_names().join(", "));
        return Ok(());
    }
    set_threads(threads)?;
    let v = flexsweep::sweep::validate(&plan);
    println!(
        "{} points x {} models = {} simulations; {} invalid points; estimated {} RK4 steps in total",
        v.points,
        plan.models.len(),
        v.simulations,
        v.invalid_points,
        v.steps
    );
    for (p, reason) in &v.examples {
        println!("  point {p} invalid: {reason}");
    }
    println!("axes: {}", plan.axis_names().join(", "));
    // Which backend `run` would take; only the CPU path is calibrated.
    let gpu = gpu_context(backend)?;
    if v.structures.is_empty() {
        println!("estimated wall time: none (no valid simulation to run)");
        return Ok(());
    }
    let e = flexsweep::sweep::cost::estimate(
        &plan,
        &v,
        VALIDATE_CALIBRATION_S,
        &output::table::row_seconds,
    );
    print!("{}", estimate_lines(&e, gpu.as_ref()));
    Ok(())
}

/// Seconds of simulation the calibration of `sweep validate` may spend (it takes a little
/// more: every structure runs at least one pair of batches).
const VALIDATE_CALIBRATION_S: f64 = 1.5;

/// The wall-time estimate as `sweep validate` prints it: the rates measured per structure and
/// the sum, with what it rests on.
pub fn estimate_lines(e: &flexsweep::sweep::cost::Estimate, gpu: Option<&GpuContext>) -> String {
    use flexsweep::output::text::duration;
    use std::fmt::Write;
    let mut out = String::new();
    let threads = format!(
        "{} thread{}",
        e.threads,
        if e.threads == 1 { "" } else { "s" }
    );
    let _ = writeln!(
        out,
        "calibrated on {} runs, cpu, {threads} ({} of short slices of each structure's schedule):",
        e.runs,
        duration(e.calibration_s)
    );
    for s in &e.structures {
        let _ = writeln!(
            out,
            "  {}: {} simulations, {} RK4 steps; measured {} RK4 steps x sims/s + {} per \
             simulation -> {}",
            output::text::structure(&s.tally.structure),
            s.tally.items,
            s.tally.steps,
            sig3(s.rate),
            duration(s.per_sim_s),
            duration(s.seconds)
        );
    }
    let _ = writeln!(
        out,
        "  resolving every point twice (progress weights, chunks; measured once here): {}; \
         writing and reading back the rows ({} per row, one thread): {}",
        duration(e.setup_s),
        duration(e.row_s),
        duration(e.output_s)
    );
    let _ = writeln!(
        out,
        "estimated wall time: {} (cpu, {threads}; pictures not included)",
        duration(e.seconds)
    );
    if let Some(ctx) = gpu {
        let _ = writeln!(
            out,
            "note: `sweep run` would simulate on the GPU ({}); the estimate above is for the \
             CPU path: the GPU is not calibrated",
            ctx.adapter_summary().name
        );
    }
    out
}
