//! The `sweep` command line: arguments in, a library call, a report out.

use clap::{Parser, Subcommand};
use flexsweep::arm::{modes, Chain};
use flexsweep::backend::gpu::GpuContext;
use flexsweep::config::{parse_set, Config, Kinematics};
use flexsweep::metrics::DomainMetric;
use flexsweep::output;
use flexsweep::simulate::{domain_of, parse_model, Scenario};
use flexsweep::sweep::plan::Plan;
use flexsweep::sweep::run::{sig3, Engine, RunOptions};
use flexsweep::sweep::{run_study, StudyOptions};
use flexsweep::trajectory::sig;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "sweep",
    version,
    about = "At which speeds does a light arm stop behaving like a rigid one?"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate one scenario for each model and print metrics and the speed-domain label.
    Simulate {
        /// scenario TOML (see sweeps/paper.toml for every key)
        file: PathBuf,
        /// model to run (R rigid / F flexible per link, e.g. RF); repeatable; default: the file's list
        #[arg(long = "model")]
        models: Vec<String>,
        /// override a scalar of the file by its dotted path, e.g. trajectory.vm=3.4558 or arm.links.1.E=1e12
        #[arg(long = "set", value_name = "PATH=VALUE")]
        sets: Vec<String>,
        /// write the sampled time series of every model to this CSV
        #[arg(long)]
        series: Option<PathBuf>,
        /// draw the paper's figures for this point (angles, errors, torques, deflections): .png or .svg
        #[arg(long)]
        plot: Option<PathBuf>,
        /// where to simulate; time series (--series, --plot) always come from the CPU
        #[arg(long, value_enum, default_value = "auto")]
        backend: Backend,
    },
    /// Natural frequencies: each flexible link clamped-free, and the arm at q_start (joints locked and free);
    /// with --spin, the arm spinning about joint 1 (the Campbell diagram).
    Modes {
        file: PathBuf,
        #[arg(long = "set", value_name = "PATH=VALUE")]
        sets: Vec<String>,
        /// spin rates of joint 1, rad/s: `2.5`, `0,2,4,6` or `from:to:steps`; the other joints locked
        #[arg(long)]
        spin: Option<String>,
        /// with --spin: joints 2..n free (with their springs) instead of locked
        #[arg(long, requires = "spin")]
        free: bool,
        /// with --spin: tidy table spin,mode,omega,hz,damping_ratio,status
        #[arg(long, requires = "spin")]
        out: Option<PathBuf>,
        /// with --spin: the Campbell diagram, .png or .svg
        #[arg(long, requires = "spin")]
        plot: Option<PathBuf>,
    },
    /// Run every point of the file's [grid] for every model; write results, domains, pictures.
    Run(RunArgs),
    /// Merge the folders of `sweep run --shard K/N` into the files of one unsharded run.
    Merge {
        /// shard folders, all N of them
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// output folder
        #[arg(long)]
        out: PathBuf,
        /// replace results already in the output folder
        #[arg(long)]
        force: bool,
    },
    /// Write (and with --submit, submit) a Slurm job array of N shards and a merge job after it.
    Slurm {
        /// study TOML with a [grid] table
        file: PathBuf,
        /// array tasks, one shard each
        #[arg(long)]
        tasks: usize,
        #[arg(long)]
        partition: Option<String>,
        /// time limit per task, e.g. 02:00:00
        #[arg(long)]
        time: Option<String>,
        /// CPUs per task (the shard's rayon threads)
        #[arg(long)]
        cpus_per_task: Option<usize>,
        /// final merged output folder (shards go to OUT/shards/K, scripts and logs to OUT)
        #[arg(long)]
        out: Option<PathBuf>,
        /// job name
        #[arg(long, default_value = "flexsweep")]
        job_name: String,
        /// submit with sbatch (array, then merge with --dependency=afterok)
        #[arg(long)]
        submit: bool,
        /// write the jobs even when the output folder already holds results; they replace them
        #[arg(long)]
        force: bool,
    },
    /// Simulations per second and RK4 steps x simulations per second, CPU (1 and all threads)
    /// and GPU, for the paper arm (FF, 4 elements per link and 2 modes per link).
    Bench {
        /// where to run: auto (CPU, and the hardware GPU if any), gpu (CPU and any adapter), cpu
        #[arg(long, value_enum, default_value = "auto")]
        backend: Backend,
        /// grid sizes, comma-separated (default: 1024 for the modal case, 64 for full FE,
        /// about a minute in all on 2 cores)
        #[arg(long, value_delimiter = ',')]
        points: Vec<usize>,
        /// horizon of each simulation, s (default: the file's, 0.6 s for the paper)
        #[arg(long)]
        t_end: Option<f64>,
        /// only the cases whose name contains this, e.g. "modes"
        #[arg(long)]
        case: Option<String>,
        /// the scenario to vary (its vm is spread by +-1 %)
        #[arg(long, default_value = "sweeps/paper.toml")]
        file: PathBuf,
    },
    /// Expand the grid and report its size and estimated cost (RK4 steps, and wall time on
    /// this machine from a calibration of a few seconds); runs no sweep.
    Validate {
        file: PathBuf,
        #[arg(long = "set", value_name = "PATH=VALUE")]
        sets: Vec<String>,
        /// resolve every point of grids larger than --max-points too
        #[arg(long)]
        yes: bool,
        /// above this many points, report the size only unless --yes is given
        #[arg(long, default_value_t = 100_000)]
        max_points: usize,
        /// worker threads the estimate is for, as `sweep run --threads` (default: all cores)
        #[arg(long)]
        threads: Option<usize>,
        /// the backend `sweep run --backend` would use (the estimate is for the CPU path)
        #[arg(long, value_enum, default_value = "auto")]
        backend: Backend,
    },
    /// Redraw a picture from a finished run: a heatmap (--y, --metric, --model), the domain map
    /// (--y, --domains), or a profile along one axis (no --y: --metric, or --domains).
    Plot {
        /// a results.csv written by `sweep run`, or its folder
        results: PathBuf,
        /// column along x, e.g. vm
        #[arg(long)]
        x: String,
        /// column along y, e.g. t_acc (a per-joint column shared by all joints may drop its `_j`)
        #[arg(long)]
        y: Option<String>,
        /// metric column, e.g. err_pct_2
        #[arg(long)]
        metric: Option<String>,
        /// model whose rows are drawn, e.g. FF (a profile draws every model without it)
        #[arg(long)]
        model: Option<String>,
        /// the speed domains: the domain map with --y, the domain rule's profile without
        #[arg(long)]
        domains: bool,
        /// several rows in one cell (more axes): max | min | mean
        #[arg(long, default_value = "max")]
        reduce: String,
        /// output picture (.png or .svg)
        #[arg(short = 'o', long = "out")]
        out: PathBuf,
    },
}

/// Where simulations run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Backend {
    /// a hardware GPU when there is one, else the CPU
    Auto,
    /// any GPU adapter, software ones (lavapipe) included; an error when there is none
    Gpu,
    /// the f64 CPU path on all cores
    Cpu,
}

/// An error for the user: the message, and whether it was their input (exit 2) or a failure (1).
struct Failure {
    message: String,
    bad_input: bool,
}

impl Failure {
    fn input(message: impl std::fmt::Display) -> Self {
        Failure {
            message: message.to_string(),
            bad_input: true,
        }
    }
    /// The user's input or a failure, as the error itself says.
    fn of(message: impl std::fmt::Display, bad_input: bool) -> Self {
        Failure {
            message: message.to_string(),
            bad_input,
        }
    }
    fn runtime(message: impl std::fmt::Display) -> Self {
        Failure {
            message: message.to_string(),
            bad_input: false,
        }
    }
}

fn load(file: &std::path::Path, sets: &[String]) -> Result<Config, Failure> {
    Config::load(file, &parse_sets(sets)?).map_err(Failure::input)
}

/// A `warning:` line for each thing the config allows but likely does not mean.
fn warn_about(cfg: &Config) {
    for warning in cfg.warnings() {
        eprintln!("warning: {warning}");
    }
}

/// Mesa's Vulkan drivers ask libwayland for a display while wgpu probes the adapters, and
/// libwayland prints `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` when
/// the variable is unset or not an absolute path (ssh sessions, Slurm jobs, containers). That
/// "error" is none, the probe goes on and the run succeeds, but a user reads it as one. Such a
/// process gets, for its lifetime, a private empty runtime folder (mode 0700, removed on drop):
/// libwayland finds no display there and says nothing. A valid variable is left alone.
struct PrivateRuntimeDir(Option<PathBuf>);

impl PrivateRuntimeDir {
    /// The folder this process would make.
    fn path() -> PathBuf {
        std::env::temp_dir().join(format!("flexsweep-runtime-{}", std::process::id()))
    }

    fn install() -> Self {
        let valid = std::env::var_os("XDG_RUNTIME_DIR")
            .map(PathBuf::from)
            .is_some_and(|p| p.is_absolute() && p.is_dir());
        let dir = Self::path();
        if valid || !dir.is_absolute() {
            return PrivateRuntimeDir(None);
        }
        let mut builder = std::fs::DirBuilder::new();
        #[cfg(unix)]
        std::os::unix::fs::DirBuilderExt::mode(&mut builder, 0o700);
        // A folder of that name already there is not ours: then Mesa may still print its line.
        match builder.create(&dir) {
            Ok(()) => {
                // Before any thread of ours reads the environment (main has not started one).
                std::env::set_var("XDG_RUNTIME_DIR", &dir);
                PrivateRuntimeDir(Some(dir))
            }
            Err(_) => PrivateRuntimeDir(None),
        }
    }
}

impl Drop for PrivateRuntimeDir {
    fn drop(&mut self) {
        if let Some(dir) = &self.0 {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// `sweep ... | head`: once the reader has gone, `println!` panics with "failed printing to
/// stdout: Broken pipe". The reader has what it wanted, so, like ripgrep, end quietly with exit 0
/// (removing the private runtime folder, whose drop will not run). Other panics, and other write
/// errors (a full disk), keep the default report.
fn end_quietly_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.starts_with("failed printing to std") && message.contains("Broken pipe") {
            let ours = PrivateRuntimeDir::path();
            if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| d == ours) {
                let _ = std::fs::remove_dir_all(ours);
            }
            std::process::exit(0);
        }
        default(info)
    }));
}

fn main() -> ExitCode {
    end_quietly_on_broken_pipe();
    let cli = Cli::parse();
    let may_open_gpu = match &cli.command {
        Command::Simulate { backend, .. } | Command::Bench { backend, .. } => {
            *backend != Backend::Cpu
        }
        Command::Run(args) => args.backend != Backend::Cpu,
        Command::Validate { backend, .. } => *backend != Backend::Cpu,
        _ => false,
    };
    let _runtime_dir = may_open_gpu.then(PrivateRuntimeDir::install);
    let result = match cli.command {
        Command::Simulate {
            file,
            models,
            sets,
            series,
            plot,
            backend,
        } => run_simulate(&file, &models, &sets, series, plot, backend),
        Command::Modes {
            file,
            sets,
            spin: None,
            ..
        } => run_modes(&file, &sets),
        Command::Modes {
            file,
            sets,
            spin: Some(spin),
            free,
            out,
            plot,
        } => run_spin_modes(&file, &sets, &spin, free, out, plot),
        Command::Run(args) => run_sweep(args),
        Command::Merge { shards, out, force } => run_merge(&shards, &out, force),
        Command::Bench {
            backend,
            points,
            t_end,
            case,
            file,
        } => run_bench(backend, &points, t_end, case.as_deref(), &file),
        Command::Slurm {
            file,
            tasks,
            partition,
            time,
            cpus_per_task,
            out,
            job_name,
            submit,
            force,
        } => run_slurm(
            flexsweep::sweep::slurm::SlurmOptions {
                out_dir: out.unwrap_or_else(|| default_out(&file)),
                study: file,
                tasks,
                partition,
                time,
                sweep_bin: std::env::current_exe().unwrap_or_else(|_| PathBuf::from("sweep")),
                cpus_per_task,
                job_name,
                force,
            },
            submit,
        ),
        Command::Validate {
            file,
            sets,
            yes,
            max_points,
            threads,
            backend,
        } => run_validate(&file, &sets, yes, max_points, threads, backend),
        Command::Plot {
            results,
            x,
            y,
            metric,
            model,
            domains,
            reduce,
            out,
        } => flexsweep::output::redraw::redraw(&flexsweep::output::redraw::Request {
            results,
            x,
            y,
            metric,
            model,
            domains,
            reduce,
            out,
        })
        .map_err(|e| {
            let bad = e.is_bad_input();
            Failure::of(e, bad)
        })
        .map(|done| eprintln!("{done}")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(if f.bad_input { 2 } else { 1 })
        }
    }
}

fn run_simulate(
    file: &std::path::Path,
    models: &[String],
    sets: &[String],
    series: Option<PathBuf>,
    plot: Option<PathBuf>,
    backend: Backend,
) -> Result<(), Failure> {
    let cfg = load(file, sets)?;
    warn_about(&cfg);
    if cfg.grid.is_some() {
        eprintln!("note: the [grid] table is ignored by `simulate` (use `sweep run`)");
    }
    let scenario = Scenario::from_config(&cfg).map_err(Failure::input)?;
    let n = cfg.arm.links.len();
    let models = if models.is_empty() {
        cfg.simulation.models.clone()
    } else {
        models.to_vec()
    };
    for m in &models {
        parse_model(m, n).map_err(Failure::input)?;
    }
    let record = series.is_some() || plot.is_some();
    let gpu = if record {
        if backend == Backend::Gpu {
            eprintln!("note: time series come from the CPU path; simulating on the CPU");
        }
        None
    } else {
        gpu_context(backend)?
    };
    let mut runs = Vec::with_capacity(models.len());
    for m in &models {
        let packed = gpu.as_ref().and_then(|ctx| {
            flexsweep::backend::packed::pack(&scenario, m)
                .ok()
                .map(|p| (ctx, p))
        });
        let run = match packed {
            Some((ctx, job)) => {
                let mut results = ctx
                    .run(std::slice::from_ref(&job))
                    .map_err(Failure::runtime)?;
                let run = match results.pop() {
                    Some(r) => r.to_model_run(&job),
                    None => return Err(Failure::runtime("the GPU returned no result")),
                };
                if let Some(what) = f32_untrusted(&run) {
                    eprintln!("{}", f32_note(m, what));
                }
                run
            }
            None => scenario.simulate(m, record).map_err(Failure::runtime)?,
        };
        runs.push(run);
    }
    print!("{}", output::metrics_table(&runs));
    let metric = DomainMetric::parse(&cfg.metrics.domain_metric).ok_or_else(|| {
        Failure::input(format!(
            "metrics.domain_metric `{}` is unknown",
            cfg.metrics.domain_metric
        ))
    })?;
    if let Some(d) = domain_of(&runs, n, metric, cfg.metrics.eps) {
        println!(
            "{}",
            output::domain_line(&d, &cfg.metrics.domain_metric, cfg.metrics.eps)
        );
    }
    // A point with exact links is shown beside the same point with floating ones, for the
    // models that bend an exact link (the floating runs are the fast compiled form, on the CPU).
    let exact_models: Vec<usize> = (0..models.len())
        .filter(|&i| {
            let flexible = parse_model(&models[i], n).unwrap_or_default();
            (0..n).any(|l| flexible[l] && cfg.arm.links[l].kinematics == Kinematics::Exact)
        })
        .collect();
    if !exact_models.is_empty() {
        let mut floating_cfg = cfg.clone();
        for l in &mut floating_cfg.arm.links {
            l.kinematics = Kinematics::Floating;
        }
        let floating = Scenario::from_config(&floating_cfg).map_err(Failure::input)?;
        let mut pairs_exact = vec![];
        let mut pairs_floating = vec![];
        for &i in &exact_models {
            pairs_floating.push(
                floating
                    .simulate(&models[i], false)
                    .map_err(Failure::runtime)?,
            );
            pairs_exact.push(runs[i].clone());
        }
        print!(
            "{}",
            output::kinematics_table(&pairs_exact, &pairs_floating)
        );
    }
    if let Some(path) = series {
        let f = std::fs::File::create(&path).map_err(|e| {
            Failure::runtime(format!("cannot write series {}: {e}", path.display()))
        })?;
        output::write_series(std::io::BufWriter::new(f), n, &runs)
            .map_err(|e| Failure::runtime(format!("writing series {}: {e}", path.display())))?;
        eprintln!("series written to {}", path.display());
    }
    if let Some(path) = plot {
        output::study::draw_point_figures(&runs, n, &path).map_err(Failure::runtime)?;
        eprintln!("figures written to {}", path.display());
    }
    Ok(())
}

/// Why a GPU (f32) run is not to be taken as the f64 result: it diverged or went beyond the
/// model's validity, where the arm is chaotic and f32 and f64 differ (the rule by which
/// `sweep run` redoes such runs on the CPU).
fn f32_untrusted(run: &flexsweep::simulate::ModelRun) -> Option<&'static str> {
    match (&run.outcome, &run.metrics) {
        (flexsweep::simulate::Outcome::Diverged { .. }, _) => Some("diverged"),
        (_, Some(m)) if m.beyond_validity => Some("went beyond validity"),
        _ => None,
    }
}

/// The one-line note `simulate` prints for such a run.
fn f32_note(model: &str, what: &str) -> String {
    format!(
        "note: model {model} ran on the GPU in f32 and {what}: there f32 and f64 differ \
         (`sweep run` redoes such runs on the CPU); for the f64 result use --backend cpu"
    )
}

fn parse_sets(sets: &[String]) -> Result<Vec<(String, String)>, Failure> {
    sets.iter()
        .map(|s| parse_set(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(Failure::input)
}

/// The arguments of `sweep run`.
#[derive(clap::Args)]
struct RunArgs {
    /// study TOML with a [grid] table (see sweeps/)
    file: PathBuf,
    /// output folder (default: results/<file stem>)
    #[arg(long)]
    out: Option<PathBuf>,
    /// override a scalar of the file by its dotted path (applied before the grid)
    #[arg(long = "set", value_name = "PATH=VALUE")]
    sets: Vec<String>,
    /// worker threads (default: all cores)
    #[arg(long)]
    threads: Option<usize>,
    /// replace results already in the output folder
    #[arg(long)]
    force: bool,
    /// continue an interrupted run in the output folder: only the missing work is done
    #[arg(long, conflicts_with = "force")]
    resume: bool,
    /// run shard K of N (0-based), e.g. 2/8; `sweep merge` combines the shard folders
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// points per durable chunk (the unit of resume); default ~256 simulations (CPU), ~4096 (software GPU), ~131072 (hardware GPU)
    #[arg(long, hide = true)]
    chunk_points: Option<usize>,
    /// CPU: run every simulation on its own, not 4 points of one structure in SIMD lanes (the
    /// results are the same bit for bit; this is for timing and checking)
    #[arg(long)]
    no_batch: bool,
    /// where to simulate: auto (a hardware GPU if any, else CPU), gpu (any adapter), cpu
    #[arg(long, value_enum, default_value = "auto")]
    backend: Backend,
    /// run grids larger than --max-points
    #[arg(long)]
    yes: bool,
    /// refuse larger grids unless --yes is given
    #[arg(long, default_value_t = 100_000)]
    max_points: usize,
}

/// `results/<file stem>`: where a study's files go unless `--out` says otherwise.
fn default_out(file: &std::path::Path) -> PathBuf {
    let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned());
    PathBuf::from("results").join(stem.unwrap_or_else(|| "sweep".into()))
}

/// The GPU context the backend choice asks for: None for the CPU path.
fn gpu_context(backend: Backend) -> Result<Option<GpuContext>, Failure> {
    match backend {
        Backend::Cpu => Ok(None),
        Backend::Gpu => GpuContext::new(true)
            .map(Some)
            .map_err(|e| Failure::runtime(format!("--backend gpu: {e}"))),
        Backend::Auto => match GpuContext::new(false) {
            Ok(ctx) => Ok(Some(ctx)),
            Err(e) => {
                eprintln!("note: no hardware GPU ({e}); using the CPU path");
                Ok(None)
            }
        },
    }
}

fn parse_shard(s: &str) -> Result<(usize, usize), Failure> {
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

fn study_failure(e: flexsweep::sweep::StudyRunError) -> Failure {
    let bad = e.is_bad_input();
    Failure::of(e, bad)
}

fn set_threads(threads: Option<usize>) -> Result<(), Failure> {
    if let Some(t) = threads {
        if t == 0 {
            return Err(Failure::input("--threads must be at least 1"));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .map_err(Failure::runtime)?;
    }
    Ok(())
}

fn run_sweep(a: RunArgs) -> Result<(), Failure> {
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
            progress: if std::io::stderr().is_terminal() {
                flexsweep::sweep::run::Progress::Bar
            } else {
                flexsweep::sweep::run::Progress::Lines
            },
        },
    };
    eprintln!(
        "{} points x {} models = {} simulations on {} ({} CPU threads){}",
        plan.n_points(),
        plan.models.len(),
        plan.n_items(),
        engine.describe(),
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
            output::study::comparison_table(&plan, &report.comparison)
        );
    }
    print_summary(&report, &out_dir);
    Ok(())
}

fn print_summary(report: &flexsweep::sweep::StudyReport, out_dir: &std::path::Path) {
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

fn run_slurm(opts: flexsweep::sweep::slurm::SlurmOptions, submit: bool) -> Result<(), Failure> {
    // The study must plan before any job is written.
    let plan = Plan::load(&opts.study, &[]).map_err(Failure::input)?;
    let s = flexsweep::sweep::slurm::write_and_submit(&opts, submit).map_err(|e| {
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

fn run_bench(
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
struct BenchProgress {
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

fn run_merge(shards: &[PathBuf], out: &std::path::Path, force: bool) -> Result<(), Failure> {
    let report = flexsweep::sweep::merge(shards, out, force).map_err(study_failure)?;
    print_summary(&report, out);
    Ok(())
}

fn run_validate(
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
    let e = flexsweep::sweep::cost::estimate(&plan, &v, VALIDATE_CALIBRATION_S);
    print!("{}", estimate_lines(&e, gpu.as_ref()));
    Ok(())
}

/// Seconds of simulation the calibration of `sweep validate` may spend (it takes a little
/// more: every structure runs at least one pair of batches).
const VALIDATE_CALIBRATION_S: f64 = 1.5;

/// The wall-time estimate as `sweep validate` prints it: the rates measured per structure and
/// the sum, with what it rests on.
fn estimate_lines(e: &flexsweep::sweep::cost::Estimate, gpu: Option<&GpuContext>) -> String {
    use flexsweep::sweep::cost::duration;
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
            s.tally.structure.describe(),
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

fn run_modes(file: &std::path::Path, sets: &[String]) -> Result<(), Failure> {
    let cfg = load(file, sets)?;
    let scenario = Scenario::from_config(&cfg).map_err(Failure::input)?;
    let arm = &scenario.arm;
    let n = arm.links.len();
    let hz = |w: f64| w / (2.0 * std::f64::consts::PI);
    println!("clamped-free links with their tip loads (full FE):");
    for i in 0..n {
        let (m, j) = arm.tip_load(i);
        let w = modes::link_frequencies(arm, i);
        let shown: Vec<String> = w
            .iter()
            .take(4)
            .map(|w| format!("{w:.3} rad/s ({:.3} Hz)", hz(*w)))
            .collect();
        println!(
            "  link {} (tip mass {} kg, tip inertia {} kg m^2): {}",
            i + 1,
            sig(m),
            sig(j),
            shown.join(", ")
        );
    }
    let ff = Chain::new(arm, &vec![true; n]);
    let x0 = scenario
        .initial_coordinates(&ff)
        .map_err(Failure::runtime)?;
    for (label, locked) in [("joints locked", true), ("joints free", false)] {
        let w = modes::linearised_frequencies(&ff, &x0, locked);
        let shown: Vec<String> = w
            .iter()
            .take(6)
            .map(|w| format!("{w:.3} ({:.3} Hz)", hz(*w)))
            .collect();
        println!(
            "arm at q_start, all links flexible, {label}: {} ... highest {:.1} rad/s",
            shown.join(", "),
            w.last().copied().unwrap_or(0.0)
        );
    }
    if ff.g != 0.0 {
        // The lines above leave gravity's geometric stiffness out (the elastic K about the sag).
        if let Some((w, _)) = flexsweep::arm::spin::at_rest_with_gravity(&ff, &x0) {
            let shown: Vec<String> = w
                .iter()
                .take(6)
                .map(|m| match m.oscillatory {
                    true => format!("{:.3} ({:.3} Hz)", m.omega, hz(m.omega)),
                    false => "non-oscillatory".to_string(),
                })
                .collect();
            println!(
                "arm at q_start, all links flexible, joints locked, with gravity's geometric \
                 stiffness: {}",
                shown.join(", ")
            );
        }
    }
    Ok(())
}

fn run_spin_modes(
    file: &std::path::Path,
    sets: &[String],
    spin: &str,
    free: bool,
    out: Option<PathBuf>,
    plot: Option<PathBuf>,
) -> Result<(), Failure> {
    use flexsweep::arm::spin;
    use flexsweep::output::campbell::{self, CampbellRow, Excitation};
    let spins = spin::parse_spin_list(spin).map_err(Failure::input)?;
    if let Some(p) = &plot {
        output::plot::Format::from_path(p).map_err(Failure::input)?;
    }
    let cfg = load(file, sets)?;
    let scenario = Scenario::from_config(&cfg).map_err(Failure::input)?;
    let n = scenario.arm.links.len();
    let (chain, dropped) = spin::spin_chain(&scenario.arm, &vec![true; n]);
    if dropped {
        println!(
            "note: g = {} m/s^2 taken as 0: steady rotation under gravity has no relative equilibrium",
            scenario.arm.g
        );
    }
    let mut x_start = vec![0.0; chain.ndof];
    x_start[..n].copy_from_slice(scenario.trajectory.q_start());
    let joints = if free {
        "joints 2.. free"
    } else {
        "joints 2.. locked"
    };
    println!(
        "arm spinning about joint 1, all links flexible, {joints} at q_start (rad/s, Hz in brackets):"
    );
    let hz = |w: f64| w / std::f64::consts::TAU;
    let mut rows = Vec::with_capacity(spins.len());
    for (w, point) in spins
        .iter()
        .zip(spin::campbell(&chain, &x_start, &spins, free))
    {
        match &point {
            Ok(p) => {
                let shown: Vec<String> = p
                    .modes
                    .iter()
                    .take(6)
                    .map(|m| {
                        if m.oscillatory {
                            format!("{:.3} ({:.3})", m.omega, hz(m.omega))
                        } else {
                            "non-oscillatory".to_string()
                        }
                    })
                    .collect();
                let defl: Vec<String> = p
                    .tip_deflection
                    .iter()
                    .map(|d| format!("{:.2}", d * 1e3))
                    .collect();
                let unstable = if p.max_growth > 1e-6 * p.modes.last().map_or(1.0, |m| m.omega) {
                    format!("; unstable, growth {:.3} 1/s", p.max_growth)
                } else {
                    String::new()
                };
                let beyond = p
                    .tip_deflection
                    .iter()
                    .zip(&chain.links)
                    .any(|(d, l)| d.abs() > scenario.validity_ratio * l.length);
                let beyond = if beyond {
                    "; beyond the model's validity"
                } else {
                    ""
                };
                println!(
                    "  W = {w:.3}: {}  [tip deflections {} mm{unstable}{beyond}]",
                    shown.join(", "),
                    defl.join(", ")
                );
            }
            Err(e) => println!("  W = {w:.3}: {e}"),
        }
        rows.push(CampbellRow {
            spin: *w,
            modes: point.map(|p| p.modes).map_err(|e| e.to_string()),
        });
    }
    if let Some(path) = &out {
        campbell::write_campbell_csv(&rows, path).map_err(Failure::runtime)?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &plot {
        // The trapezoid's acceleration phase excites near 2 pi / t_acc.
        let mut t_accs: Vec<f64> = scenario
            .trajectory
            .trapezoid()
            .map(|t| t.iter().filter(|j| j.vm > 0.0).map(|j| j.t_acc).collect())
            .unwrap_or_default();
        t_accs.sort_by(f64::total_cmp);
        t_accs.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs());
        let excitations: Vec<Excitation> = t_accs
            .iter()
            .map(|t| Excitation {
                label: format!(
                    "2\u{3c0}/t_acc = {:.1} rad/s (t_acc {t:.3} s)",
                    std::f64::consts::TAU / t
                ),
                omega: std::f64::consts::TAU / t,
            })
            .collect();
        let name = file
            .file_name()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned());
        let title = format!("Campbell diagram: {name}, all links flexible, {joints}, g = 0");
        campbell::draw_campbell(&rows, &excitations, &title, path).map_err(Failure::runtime)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
