//! Running a study: the one place that takes a plan to a finished folder, as a short sequence
//! of named phases, and `sweep merge` of shard folders ([`merge`]), Slurm job arrays of them
//! ([`slurm`]) and the batch evaluation of any points ([`evaluate`]). It sequences the rooms
//! below it ([`crate::sweep`] chooses and runs points, [`crate::output`] formats, files and
//! draws); it simulates, formats and files nothing itself.
//!
//! The phases of [`run_study`]: choose the points (all of the plan's, or a shard's), open or
//! resume the store, run the points of a round through the engine into the store, finish the
//! tables, draw, write the manifest. A new way of choosing points (rounds of an adaptive
//! refinement) is another phase that calls [`Store::round`] again, not another long function.

pub mod merge;
pub mod slurm;

pub use merge::merge;

use crate::output::progress::{Mode, Reporter};
use crate::output::readback::{Comparison, FinishedStudy};
use crate::output::store::{Finished, Layout, Opened, Round, Store, StoreError, TableSpec};
use crate::output::{boundaries, manifest, pictures, readback, table, text, FileError};
use crate::sweep::engine::{Engine, Job, RunOptions, Unobserved};
use crate::sweep::plan::Plan;
use crate::sweep::record::{Chunk, Counts};
use crate::sweep::{cost, point_costs, shard_range};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How a study is run.
#[derive(Debug, Clone)]
pub struct StudyOptions {
    pub out_dir: PathBuf,
    /// replace an existing result folder
    pub force: bool,
    /// continue an interrupted run in `out_dir`, doing only the missing chunks
    pub resume: bool,
    /// run only shard `k` of `n` (0-based)
    pub shard: Option<(usize, usize)>,
    pub run: RunOptions,
    pub progress: Mode,
}

/// What a finished study reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StudyReport {
    pub points: usize,
    pub counts: Counts,
    pub wall_s: f64,
    pub simulations_per_s: f64,
    pub threads: usize,
    pub files: Vec<PathBuf>,
    /// chunks found done in the journal and skipped
    pub resumed_chunks: usize,
    /// the paper's comparison, small grids only
    #[serde(skip)]
    pub comparison: Vec<Comparison>,
    /// what this process simulated (`counts` also holds chunks done before a resume)
    pub ran: Counts,
    /// RK4 steps x simulations per second: `ran`'s steps over the wall time (for a merge, all
    /// steps over the shards' wall times summed)
    pub rk4_steps_per_s: f64,
}

/// Why a study failed after it was planned.
#[derive(Debug, thiserror::Error)]
pub enum StudyRunError {
    #[error("--shard {k}/{n}: {message}")]
    Shard { k: usize, n: usize, message: String },
    #[error("merge: {0}")]
    Merge(String),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Write(#[from] FileError),
}

impl StudyRunError {
    /// The user's input (exit 2) rather than a failure while running (exit 1).
    pub fn is_bad_input(&self) -> bool {
        match self {
            StudyRunError::Shard { .. } | StudyRunError::Merge(_) => true,
            StudyRunError::Store(e) => e.is_bad_input(),
            StudyRunError::Write(_) => false,
        }
    }
}

/// Run the plan's points (or one shard of them) into `options.out_dir`: results.csv,
/// domains.csv, boundaries.csv, heatmaps, domain map and manifest.json. Rows are written
/// durably chunk by chunk with a journal, so `resume` after a crash does only what is missing.
pub fn run_study(
    plan: &Plan,
    options: &StudyOptions,
    engine: &Engine,
) -> Result<StudyReport, StudyRunError> {
    let clock = Instant::now();
    let range = choose_points(plan, options.shard)?;
    let points: Vec<usize> = range.clone().collect();
    let backend = text::engine(engine);
    let mut store = match open_store(plan, options, &range, &backend)? {
        Opened::Writing(store) => store,
        Opened::Finished(done) => return redraw_finished(plan, options, points.len(), done, clock),
    };
    let round = store.round(&points, options.run.chunk_points)?;
    let ran = run_round(plan, options, engine, &mut store, &round, &points)?;
    let tables = store.finish_tables()?;
    let mut report = report(
        points.len(),
        store.counts(),
        ran,
        store.resumed_chunks(),
        clock,
    );
    report.files = tables.into_iter().map(|t| t.path).collect();
    if options.shard.is_none() {
        draw(plan, &options.out_dir, &mut report)?;
    }
    let shard = options.shard.map(|(k, n)| (k, n, range));
    store.close(manifest_text(plan, &report, &backend, shard).as_bytes())?;
    Ok(report)
}

/// Phase, for `--resume` of a finished folder: nothing is missing; draw again what is drawn
/// from its tables (its manifest stays as it is).
fn redraw_finished(
    plan: &Plan,
    options: &StudyOptions,
    points: usize,
    done: Finished,
    clock: Instant,
) -> Result<StudyReport, StudyRunError> {
    let chunks = points.div_ceil(options.run.chunk_points.max(1));
    let mut report = report(points, done.counts, Counts::default(), chunks, clock);
    report.simulations_per_s = 0.0;
    report.files = done.tables.into_iter().map(|t| t.path).collect();
    if options.shard.is_none() {
        draw(plan, &options.out_dir, &mut report)?;
    }
    Ok(report)
}

/// Phase: the points to run: every point of the plan, or shard `k` of `n`'s range (an empty
/// shard's range sits where the next one starts, so that merge can check they follow on).
fn choose_points(
    plan: &Plan,
    shard: Option<(usize, usize)>,
) -> Result<std::ops::Range<usize>, StudyRunError> {
    let range = match shard {
        None => 0..plan.n_points(),
        Some((k, n)) if n == 0 || k >= n => {
            return Err(StudyRunError::Shard {
                k,
                n,
                message: "K must be in 0..N".into(),
            })
        }
        Some((k, n)) => shard_range(&point_costs(plan), k, n),
    };
    Ok(range)
}

/// The tables a study's store keeps, and the file made from them.
fn layout(plan: &Plan, identity: String) -> Layout {
    Layout {
        identity,
        config_hash: manifest::resolved_config(plan).1,
        tables: vec![
            TableSpec {
                name: "results.csv".into(),
                header: table::results_header(plan),
            },
            TableSpec {
                name: "domains.csv".into(),
                header: table::domains_header(plan),
            },
        ],
        derived: vec!["boundaries.csv".into()],
    }
}

/// Phase: open the folder (refusing one that holds results unless forced or resumed), or
/// resume its journal, under this run's identity: config, points, chunk size and backend.
fn open_store(
    plan: &Plan,
    options: &StudyOptions,
    points: &std::ops::Range<usize>,
    backend: &str,
) -> Result<Opened, StudyRunError> {
    let identity = format!(
        "config {} points {}..{} chunk_points {} backend {backend}",
        manifest::resolved_config(plan).1,
        points.start,
        points.end,
        options.run.chunk_points.max(1),
    );
    let mode = match (options.force, options.resume) {
        (true, _) => crate::output::store::Mode::Force,
        (_, true) => crate::output::store::Mode::Resume,
        _ => crate::output::store::Mode::New,
    };
    Ok(Store::open(&options.out_dir, layout(plan, identity), mode)?)
}

/// Phase: run the chunks of `round` the store does not hold yet through the engine, each into
/// the store as it finishes; the counts of what this process ran.
fn run_round(
    plan: &Plan,
    options: &StudyOptions,
    engine: &Engine,
    store: &mut Store,
    round: &Round,
    points: &[usize],
) -> Result<Counts, StudyRunError> {
    let size = options.run.chunk_points.max(1);
    let (weights, structures) = match options.progress {
        Mode::Off => (vec![], 0),
        _ => cost::progress_weights(plan, points, size, &|c| round.is_done(c)),
    };
    let todo: Vec<usize> = (0..round.chunks).filter(|c| !round.is_done(*c)).collect();
    let items = todo
        .iter()
        .map(|c| points[c * size..].len().min(size) * plan.models.len())
        .sum();
    let reporter = Reporter::new(options.progress, &weights, structures, items);
    let job = Job {
        plan,
        points,
        options: &options.run,
        engine,
        weights: &weights,
        observer: &reporter,
    };
    let mut ran = Counts::default();
    for c in todo {
        let chunk = job.run_chunk(c);
        store.put(round, c, &table::chunk_rows(plan, &chunk), &chunk.counts)?;
        ran.absorb(&chunk.counts);
    }
    reporter.finish();
    Ok(ran)
}

/// The report of a run: `total` the folder's counts, `ran` this process's (its times kept).
pub(crate) fn report(
    points: usize,
    total: Counts,
    ran: Counts,
    resumed_chunks: usize,
    clock: Instant,
) -> StudyReport {
    let wall_s = clock.elapsed().as_secs_f64();
    let counts = Counts {
        sim_s: ran.sim_s,
        gpu_items: ran.gpu_items,
        gpu_steps: ran.gpu_steps,
        gpu_sim_s: ran.gpu_sim_s,
        ..total
    };
    StudyReport {
        points,
        simulations_per_s: counts.items as f64 / wall_s.max(1e-9),
        counts,
        wall_s,
        threads: rayon::current_num_threads(),
        files: vec![],
        resumed_chunks,
        comparison: vec![],
        rk4_steps_per_s: ran.steps as f64 / wall_s.max(1e-9),
        ran,
    }
}

/// Phases: finish the tables derived from the final rows (boundaries.csv, the paper's
/// comparison), then draw the heatmaps, the domain map or the profile.
pub(crate) fn draw(plan: &Plan, dir: &Path, report: &mut StudyReport) -> Result<(), StudyRunError> {
    let finished: FinishedStudy = readback::read_back(plan, dir)?;
    let crossings = boundaries::boundaries(plan, &finished.summaries);
    if plan.is_product() && !plan.grid.axes.is_empty() {
        let path = dir.join("boundaries.csv");
        boundaries::write_boundaries(plan, &crossings, &path)?;
        report.files.push(path);
    }
    let drawn = pictures::write_pictures(plan, &finished, &crossings, dir)?;
    report.files.extend(drawn);
    report.comparison = finished.comparison;
    Ok(())
}

/// Phase: the manifest's text (the store writes it atomically, last).
pub(crate) fn manifest_text(
    plan: &Plan,
    report: &StudyReport,
    backend: &str,
    shard: Option<(usize, usize, std::ops::Range<usize>)>,
) -> String {
    manifest::manifest(
        plan,
        &manifest::RunFacts {
            backend,
            threads: report.threads,
            points: report.points,
            counts: &report.counts,
            ran: &report.ran,
            wall_s: report.wall_s,
            simulations_per_s: report.simulations_per_s,
            rk4_steps_per_s: report.rk4_steps_per_s,
            resumed_chunks: report.resumed_chunks,
            peak_rss_mb: peak_rss_mb(),
            shard,
        },
    )
}

/// Peak resident memory of this process so far, MB (VmHWM of /proc/self/status; None where
/// there is none, outside Linux).
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Run `points` of `plan` (any indices, in that order, repeats allowed) on `engine`, with
/// every model of each, and hand back their typed results without a folder: the batch
/// evaluation a library caller (a sampler, an optimiser) wants. Deterministic as a study is.
pub fn evaluate(plan: &Plan, points: &[usize], options: &RunOptions, engine: &Engine) -> Chunk {
    let job = Job {
        plan,
        points,
        options,
        engine,
        weights: &[],
        observer: &Unobserved,
    };
    let mut all = Chunk {
        index: 0,
        points: vec![],
        setups: vec![],
        results: vec![],
        domains: vec![],
        counts: Counts::default(),
    };
    for c in 0..job.chunk_count() {
        let chunk = job.run_chunk(c);
        all.points.extend(chunk.points);
        all.setups.extend(chunk.setups);
        all.results.extend(chunk.results);
        all.domains.extend(chunk.domains);
        all.counts.absorb(&chunk.counts);
    }
    all
}
