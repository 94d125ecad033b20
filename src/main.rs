//! The `sweep` command line: arguments in, a library call, a report out. The commands'
//! bodies are in [`cli`]; this file holds the arguments and the dispatch.

mod cli;

use clap::{Parser, Subcommand};
use cli::{Backend, Failure};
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
    Run(cli::study::RunArgs),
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

fn main() -> ExitCode {
    cli::process::end_quietly_on_broken_pipe();
    let cli = Cli::parse();
    let may_open_gpu = match &cli.command {
        Command::Simulate { backend, .. } | Command::Bench { backend, .. } => {
            *backend != Backend::Cpu
        }
        Command::Run(args) => args.backend != Backend::Cpu,
        Command::Validate { backend, .. } => *backend != Backend::Cpu,
        _ => false,
    };
    let _runtime_dir = may_open_gpu.then(cli::process::PrivateRuntimeDir::install);
    let result = match cli.command {
        Command::Simulate {
            file,
            models,
            sets,
            series,
            plot,
            backend,
        } => cli::point::run_simulate(&file, &models, &sets, series, plot, backend),
        Command::Modes {
            file,
            sets,
            spin: None,
            ..
        } => cli::point::run_modes(&file, &sets),
        Command::Modes {
            file,
            sets,
            spin: Some(spin),
            free,
            out,
            plot,
        } => cli::point::run_spin_modes(&file, &sets, &spin, free, out, plot),
        Command::Run(args) => cli::study::run_sweep(args),
        Command::Merge { shards, out, force } => cli::study::run_merge(&shards, &out, force),
        Command::Bench {
            backend,
            points,
            t_end,
            case,
            file,
        } => cli::bench::run_bench(backend, &points, t_end, case.as_deref(), &file),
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
        } => cli::study::run_slurm(
            flexsweep::study::slurm::SlurmOptions {
                out_dir: out.unwrap_or_else(|| cli::default_out(&file)),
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
        } => cli::study::run_validate(&file, &sets, yes, max_points, threads, backend),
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
