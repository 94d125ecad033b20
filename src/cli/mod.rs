//! The bodies of the `sweep` commands: each reads its arguments' files, calls the library and
//! prints what came back. Nothing here computes what the library could.

pub mod bench;
pub mod point;
pub mod process;
pub mod study;

use flexsweep::backend::gpu::GpuContext;
use flexsweep::config::{parse_set, Config};
use std::path::PathBuf;

/// Where simulations run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// a hardware GPU when there is one, else the CPU
    Auto,
    /// any GPU adapter, software ones (lavapipe) included; an error when there is none
    Gpu,
    /// the f64 CPU path on all cores
    Cpu,
}

/// An error for the user: the message, and whether it was their input (exit 2) or a failure (1).
pub struct Failure {
    pub message: String,
    pub bad_input: bool,
}

impl Failure {
    pub fn input(message: impl std::fmt::Display) -> Self {
        Failure {
            message: message.to_string(),
            bad_input: true,
        }
    }
    /// The user's input or a failure, as the error itself says.
    pub fn of(message: impl std::fmt::Display, bad_input: bool) -> Self {
        Failure {
            message: message.to_string(),
            bad_input,
        }
    }
    pub fn runtime(message: impl std::fmt::Display) -> Self {
        Failure {
            message: message.to_string(),
            bad_input: false,
        }
    }
}

pub fn load(file: &std::path::Path, sets: &[String]) -> Result<Config, Failure> {
    Config::load(file, &parse_sets(sets)?).map_err(Failure::input)
}

/// A `warning:` line for each thing the config allows but likely does not mean.
pub fn warn_about(cfg: &Config) {
    for warning in cfg.warnings() {
        eprintln!("warning: {warning}");
    }
}

pub fn parse_sets(sets: &[String]) -> Result<Vec<(String, String)>, Failure> {
    sets.iter()
        .map(|s| parse_set(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(Failure::input)
}

/// `results/<file stem>`: where a study's files go unless `--out` says otherwise.
pub fn default_out(file: &std::path::Path) -> PathBuf {
    let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned());
    PathBuf::from("results").join(stem.unwrap_or_else(|| "sweep".into()))
}

/// The GPU context the backend choice asks for: None for the CPU path.
pub fn gpu_context(backend: Backend) -> Result<Option<GpuContext>, Failure> {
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

pub fn set_threads(threads: Option<usize>) -> Result<(), Failure> {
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
