//! Backends that run simulations: the CPU path (`Scenario::simulate` on rayon) and the GPU
//! kernel (`gpu`), with the packed structs (`packed`) and the kernel's CPU twin (`twin`).
//! It knows scenarios and results; only `gpu` knows wgpu.

pub mod gpu;
pub mod packed;
pub mod twin;

use crate::simulate::{ModelRun, RhsForm, Scenario};
use gpu::{AdapterSummary, GpuContext, GpuError};
use packed::{pack_cached, PackCache, Packed};
use rayon::prelude::*;
use std::time::Instant;

/// `--backend auto | gpu | cpu`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendChoice {
    /// a hardware adapter when there is one, else the CPU
    #[default]
    Auto,
    /// any adapter, lavapipe included; no adapter is an error
    Gpu,
    Cpu,
}

impl std::str::FromStr for BackendChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "gpu" => Ok(Self::Gpu),
            "cpu" => Ok(Self::Cpu),
            other => Err(format!("unknown backend `{other}`: use auto, gpu or cpu")),
        }
    }
}

impl std::fmt::Display for BackendChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Auto => "auto",
            Self::Gpu => "gpu",
            Self::Cpu => "cpu",
        })
    }
}

/// What ran where (for the console and `manifest.json`).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct BackendReport {
    /// "gpu" or "cpu": where the bulk ran
    pub backend: String,
    pub adapter: Option<AdapterSummary>,
    pub gpu_jobs: usize,
    pub cpu_jobs: usize,
    /// why jobs went to the CPU, with how many: (reason, count)
    pub cpu_reasons: Vec<(String, usize)>,
    pub warnings: Vec<String>,
}

impl BackendReport {
    fn cpu_because(&mut self, reason: String) {
        match self.cpu_reasons.iter_mut().find(|(r, _)| *r == reason) {
            Some(e) => e.1 += 1,
            None => self.cpu_reasons.push((reason, 1)),
        }
    }
}

/// A chosen backend, opened once: the GPU context when there is one.
pub struct Backend {
    pub choice: BackendChoice,
    pub gpu: Option<GpuContext>,
    /// why `auto` stayed on the CPU (no adapter, only software adapters)
    pub note: Option<String>,
}

impl Backend {
    /// Open the backend: `gpu` with no adapter is an error; `auto` falls back to the CPU with
    /// a note.
    pub fn open(choice: BackendChoice) -> Result<Backend, GpuError> {
        let (gpu, note) = match choice {
            BackendChoice::Cpu => (None, None),
            BackendChoice::Gpu => (Some(GpuContext::new(true)?), None),
            BackendChoice::Auto => match GpuContext::new(false) {
                Ok(ctx) => (Some(ctx), None),
                Err(e) => (None, Some(e.to_string())),
            },
        };
        Ok(Backend { choice, gpu, note })
    }

    pub fn adapter(&self) -> Option<AdapterSummary> {
        self.gpu.as_ref().map(GpuContext::adapter_summary)
    }

    /// Run `(scenario, model)` jobs: packed ones on the GPU, the rest (and everything after a
    /// lost device) on the CPU with rayon. Results are in job order; an `Err` is the CPU
    /// path's setup error for that job, as text.
    pub fn run(
        &self,
        jobs: &[(&Scenario, &str)],
    ) -> (Vec<Result<ModelRun, String>>, BackendReport) {
        run_jobs_on(self.gpu.as_ref(), jobs)
    }
}

/// [`Backend::open`] then [`Backend::run`].
pub fn run_jobs(
    choice: BackendChoice,
    jobs: &[(&Scenario, &str)],
) -> Result<(Vec<Result<ModelRun, String>>, BackendReport), GpuError> {
    let backend = Backend::open(choice)?;
    let (runs, mut report) = backend.run(jobs);
    if let Some(note) = backend.note {
        report
            .warnings
            .push(format!("auto: running on the CPU ({note})"));
    }
    Ok((runs, report))
}

fn cpu_run(s: &Scenario, model: &str) -> Result<ModelRun, String> {
    s.simulate(model, false).map_err(|e| e.to_string())
}

/// The router behind [`Backend::run`].
pub fn run_jobs_on(
    gpu: Option<&GpuContext>,
    jobs: &[(&Scenario, &str)],
) -> (Vec<Result<ModelRun, String>>, BackendReport) {
    let mut report = BackendReport {
        backend: if gpu.is_some() { "gpu" } else { "cpu" }.into(),
        adapter: gpu.map(GpuContext::adapter_summary),
        ..Default::default()
    };
    let mut out: Vec<Option<Result<ModelRun, String>>> = vec![None; jobs.len()];
    let mut to_cpu: Vec<usize> = Vec::new();
    if let Some(ctx) = gpu {
        let mut cache = PackCache::default();
        let mut packed: Vec<Packed> = Vec::new();
        let mut packed_index: Vec<usize> = Vec::new();
        for (k, (s, model)) in jobs.iter().enumerate() {
            match pack_cached(s, model, &mut cache) {
                Ok(p) => {
                    packed.push(p);
                    packed_index.push(k);
                }
                Err(e) => {
                    report.cpu_because(e.to_string());
                    to_cpu.push(k);
                }
            }
        }
        let (done, error) = ctx.run_partial(&packed);
        for (r, (p, &k)) in done.iter().zip(packed.iter().zip(&packed_index)) {
            out[k] = Some(Ok(r.to_model_run(p)));
        }
        report.gpu_jobs = done.len();
        if let Some(e) = error {
            let left = &packed_index[done.len()..];
            report.warnings.push(format!(
                "{e}; finishing the remaining {} simulations on the CPU",
                left.len()
            ));
            for &k in left {
                report.cpu_because(format!("after the GPU failed: {e}"));
                to_cpu.push(k);
            }
        }
    } else {
        to_cpu = (0..jobs.len()).collect();
    }
    let cpu: Vec<(usize, Result<ModelRun, String>)> = to_cpu
        .par_iter()
        .map(|&k| (k, cpu_run(jobs[k].0, jobs[k].1)))
        .collect();
    report.cpu_jobs = cpu.len();
    for (k, r) in cpu {
        out[k] = Some(r);
    }
    let runs = out
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err("job was not run".into())))
        .collect();
    (runs, report)
}

/// One row of `sweep bench`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    /// "cpu 1 thread", "cpu 2 threads", or the adapter's name
    pub backend: String,
    /// "FF 4 elements", "FF 2 modes"
    pub model: String,
    pub points: usize,
    pub seconds: f64,
    pub sims_per_s: f64,
    /// RK4 steps x simulations per second
    pub steps_per_s: f64,
    /// simulations that did not complete (diverged or failed)
    pub failed: usize,
}

/// The paper arm's bench cases: (label, `--set` overrides), FF with 4 elements per link and
/// FF with 2 modes per link, at the fixed steps of sweeps/bench_fe.toml and
/// sweeps/bench_modal.toml (3977 and 371 steps over 0.6 s) and metrics only, so that the
/// bench and `sweep run` of those files time the same work. (`dt = "auto"` on full FE
/// without a hub inertia takes some 50 000 steps.)
pub fn bench_cases() -> Vec<(&'static str, Vec<(String, String)>)> {
    let set = |k: &str, v: &str| (k.to_string(), v.to_string());
    vec![
        (
            "FF 4 elements",
            vec![
                set("simulation.dt", "1.50882e-4"),
                set("simulation.sample_dt", "0.6"),
            ],
        ),
        (
            "FF 2 modes",
            vec![
                set("arm.links.0.modes", "2"),
                set("arm.links.1.modes", "2"),
                set("simulation.dt", "1.6177e-3"),
                set("simulation.sample_dt", "0.6"),
            ],
        ),
    ]
}

/// `points` scenarios of a grid that varies `vm` slightly (within the trapezoid's valid range)
/// around the base scenario, in groups of [`LANES`](crate::simulate::LANES) points that share
/// `vm` and differ in the links' Young's modulus (1 % apart), so that the batched CPU path
/// finds lanes of one step grid, as on a sweep's vm x payload grid.
pub fn bench_grid(base: &Scenario, points: usize) -> Result<Vec<Scenario>, String> {
    let traj = &base.trajectory;
    let Some(resolved) = traj.trapezoid() else {
        return Err("bench needs a trapezoidal trajectory".into());
    };
    let (q0, q1) = (traj.q_start().to_vec(), traj.q_end().to_vec());
    let t_f: Vec<f64> = resolved.iter().map(|r| r.t_f).collect();
    let vm0: Vec<f64> = resolved.iter().map(|r| r.vm).collect();
    let lanes = crate::simulate::LANES;
    (0..points)
        .map(|k| {
            let g = (k / lanes * lanes) as f64;
            let f = 1.0 + 0.02 * (g / points.max(1) as f64 - 0.5);
            let vm: Vec<f64> = vm0.iter().map(|v| v * f).collect();
            let spec = crate::trajectory::TrapezoidSpec {
                vm: Some(vm),
                t_acc: None,
                t_f: Some(t_f.clone()),
            };
            let trajectory = crate::trajectory::Trajectory::trapezoidal(&q0, &q1, &spec)
                .map_err(|e| e.to_string())?;
            let mut arm = base.arm.clone();
            for l in &mut arm.links {
                l.e_modulus *= 1.0 + 0.01 * (k % lanes) as f64;
            }
            Ok(Scenario {
                trajectory,
                arm,
                ..base.clone()
            })
        })
        .collect()
}

/// Default grid size of a bench case: each finishes in seconds on 2 cores (the full FE case
/// takes 4000 steps per simulation, the modal one 370).
pub fn bench_default_points(case: &str) -> usize {
    if case.contains("modes") {
        1024
    } else {
        64
    }
}

/// Time `scenarios` x `model` on the CPU with `threads` rayon threads (the compiled form).
pub fn bench_cpu(scenarios: &[Scenario], model: &str, threads: usize) -> Result<BenchRow, String> {
    bench_cpu_form(scenarios, model, threads, RhsForm::Compiled)
}

/// [`bench_cpu`] with a chosen evaluation of the mass matrix and bias: the point form is the
/// scalar path the compiled one replaced, timed beside it.
pub fn bench_cpu_form(
    scenarios: &[Scenario],
    model: &str,
    threads: usize,
    form: RhsForm,
) -> Result<BenchRow, String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    let runs: Vec<Result<ModelRun, String>> = pool.install(|| {
        scenarios
            .par_iter()
            .map(|s| {
                s.simulate_form(model, false, form)
                    .map_err(|e| e.to_string())
            })
            .collect()
    });
    let what = match form {
        RhsForm::Compiled => "compiled",
        RhsForm::Points => "point form",
    };
    Ok(row(
        format!(
            "cpu {threads} thread{}, {what}",
            if threads == 1 { "" } else { "s" }
        ),
        model,
        &runs,
        t0.elapsed().as_secs_f64(),
    ))
}

/// Time `scenarios` x `model` on the CPU with `threads` rayon threads, [`LANES`] consecutive
/// scenarios at a time in SIMD lanes where they share a structure and step grid
/// ([`simulate_lanes`](crate::simulate::simulate_lanes); the others alone).
///
/// [`LANES`]: crate::simulate::LANES
pub fn bench_cpu_lanes(
    scenarios: &[Scenario],
    model: &str,
    threads: usize,
) -> Result<BenchRow, String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    let refs: Vec<&Scenario> = scenarios.iter().collect();
    let runs: Vec<Result<ModelRun, String>> = pool.install(|| {
        refs.par_chunks(crate::simulate::LANES)
            .flat_map_iter(|c| crate::simulate::simulate_lanes(c, model))
            .map(|r| r.run.map_err(|e| e.to_string()))
            .collect()
    });
    Ok(row(
        format!(
            "cpu {threads} thread{}, compiled, batched",
            if threads == 1 { "" } else { "s" }
        ),
        model,
        &runs,
        t0.elapsed().as_secs_f64(),
    ))
}

/// Time `scenarios` x `model` on a GPU context (packing included).
pub fn bench_gpu(
    ctx: &GpuContext,
    scenarios: &[Scenario],
    model: &str,
) -> Result<BenchRow, String> {
    let t0 = Instant::now();
    let jobs: Vec<(&Scenario, &str)> = scenarios.iter().map(|s| (s, model)).collect();
    let (runs, report) = run_jobs_on(Some(ctx), &jobs);
    if report.cpu_jobs > 0 {
        return Err(format!(
            "{} of the bench's simulations could not run on the GPU: {:?}",
            report.cpu_jobs, report.cpu_reasons
        ));
    }
    Ok(row(
        ctx.adapter_summary().name,
        model,
        &runs,
        t0.elapsed().as_secs_f64(),
    ))
}

fn row(backend: String, model: &str, runs: &[Result<ModelRun, String>], seconds: f64) -> BenchRow {
    let steps: usize = runs
        .iter()
        .filter_map(|r| r.as_ref().ok())
        .map(|r| r.stats.steps)
        .sum();
    let failed = runs
        .iter()
        .filter(|r| !matches!(r, Ok(m) if m.metrics.is_some()))
        .count();
    let s = seconds.max(1e-9);
    BenchRow {
        backend,
        model: model.to_string(),
        points: runs.len(),
        seconds,
        sims_per_s: runs.len() as f64 / s,
        steps_per_s: steps as f64 / s,
        failed,
    }
}
