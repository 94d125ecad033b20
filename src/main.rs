//! The `sweep` command line: arguments in, a library call, a report out.

use clap::{Parser, Subcommand};
use flexsweep::arm::{modes, Chain};
use flexsweep::config::{parse_set, Config};
use flexsweep::metrics::DomainMetric;
use flexsweep::output;
use flexsweep::simulate::{domain_of, parse_model, Scenario};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "sweep", version, about = "At which speeds does a light arm stop behaving like a rigid one?")]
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
    },
    /// Natural frequencies: each flexible link clamped-free, and the arm at q_start (joints locked and free).
    Modes {
        file: PathBuf,
        #[arg(long = "set", value_name = "PATH=VALUE")]
        sets: Vec<String>,
    },
}

/// An error for the user: the message, and whether it was their input (exit 2) or a failure (1).
struct Failure {
    message: String,
    bad_input: bool,
}

impl Failure {
    fn input(message: impl std::fmt::Display) -> Self {
        Failure { message: message.to_string(), bad_input: true }
    }
    fn runtime(message: impl std::fmt::Display) -> Self {
        Failure { message: message.to_string(), bad_input: false }
    }
}

fn load(file: &std::path::Path, sets: &[String]) -> Result<Config, Failure> {
    let sets = sets
        .iter()
        .map(|s| parse_set(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(Failure::input)?;
    Config::load(file, &sets).map_err(Failure::input)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate { file, models, sets, series } => run_simulate(&file, &models, &sets, series),
        Command::Modes { file, sets } => run_modes(&file, &sets),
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
) -> Result<(), Failure> {
    let cfg = load(file, sets)?;
    if cfg.grid.is_some() {
        eprintln!("note: the [grid] table is ignored by `simulate` (use `sweep run`)");
    }
    let scenario = Scenario::from_config(&cfg).map_err(Failure::input)?;
    let n = cfg.arm.links.len();
    let models = if models.is_empty() { cfg.simulation.models.clone() } else { models.to_vec() };
    for m in &models {
        parse_model(m, n).map_err(Failure::input)?;
    }
    let mut runs = Vec::with_capacity(models.len());
    for m in &models {
        let run = scenario.simulate(m, series.is_some()).map_err(Failure::runtime)?;
        runs.push(run);
    }
    print!("{}", output::metrics_table(&runs));
    let metric = DomainMetric::parse(&cfg.metrics.domain_metric)
        .ok_or_else(|| Failure::input(format!("metrics.domain_metric `{}` is unknown", cfg.metrics.domain_metric)))?;
    if let Some(d) = domain_of(&runs, n, metric, cfg.metrics.eps) {
        println!("{}", output::domain_line(&d, &cfg.metrics.domain_metric, cfg.metrics.eps));
    }
    if let Some(path) = series {
        let f = std::fs::File::create(&path)
            .map_err(|e| Failure::runtime(format!("cannot write series {}: {e}", path.display())))?;
        output::write_series(std::io::BufWriter::new(f), n, &runs)
            .map_err(|e| Failure::runtime(format!("writing series {}: {e}", path.display())))?;
        eprintln!("series written to {}", path.display());
    }
    Ok(())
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
        let shown: Vec<String> = w.iter().take(4).map(|w| format!("{w:.3} rad/s ({:.3} Hz)", hz(*w))).collect();
        println!("  link {} (tip mass {m} kg, tip inertia {j} kg m^2): {}", i + 1, shown.join(", "));
    }
    let ff = Chain::new(arm, &vec![true; n]);
    let x0 = scenario.initial_coordinates(&ff).map_err(Failure::runtime)?;
    for (label, locked) in [("joints locked", true), ("joints free", false)] {
        let w = modes::linearised_frequencies(&ff, &x0, locked);
        let shown: Vec<String> = w.iter().take(6).map(|w| format!("{w:.3} ({:.3} Hz)", hz(*w))).collect();
        println!(
            "arm at q_start, all links flexible, {label}: {} ... highest {:.1} rad/s",
            shown.join(", "),
            w.last().copied().unwrap_or(0.0)
        );
    }
    Ok(())
}
