//! All wgpu state of the crate: adapter choice, device, the kernel's pipeline, batched
//! dispatches in time chunks, readback. It knows the packed layout, never arms or sweeps.
//!
//! # Kernels and batching
//!
//! The kernel is compiled once per model [`Structure`] (and per table sharing, see below) on
//! first use and cached: its loop bounds and private-array sizes are constants of that
//! structure (`packed.rs` fn `wgsl_structure`). Jobs are grouped by structure and, within
//! one, by step count, so a workgroup never mixes models. A group is split into batches so
//! that no buffer exceeds the device's `max_storage_buffer_binding_size` (and
//! `max_buffer_size`), at most 2^20 jobs; identical chain tables are stored
//! once per batch. Every buffer is struct-of-arrays, `[field][job]`. A batch goes to the device
//! as one submission: all its dispatches of `(groups_x, groups_y)` workgroups of
//! [`WORKGROUP_SIZE`] (`groups_x <= max_compute_workgroups_per_dimension`), each advancing
//! every simulation by a bounded number of evaluations (state stays on the device), then the
//! copy to the staging buffers. The next batch is submitted before the previous one is read
//! back ([`MAX_IN_FLIGHT`]). Each submission runs inside a validation error scope; uncaptured
//! errors and device loss are recorded by callbacks and returned as [`GpuError`], never a
//! panic.
//!
//! # Tolerances against the f64 CPU path
//!
//! The kernel runs in f32 (with a compensated state update and its own `sin`/`cos`). On the
//! agreement grid of `tests/gpu.rs` (RR, RF, FF; open loop, pd, prescribed; modal and full FE;
//! trapezoid and quintic; 16 points) every metric `v` meets
//! `|v_gpu - v_cpu| <= abs + rel * |v_cpu|` with [`TOLERANCES`]; "worst measured" is the
//! largest difference seen on lavapipe (Mesa 22.3, llvmpipe), with its relative size where
//! the CPU value is not itself at rounding level (an RR joint error of 1e-11 rad):
//!
//! | metric | abs | rel | worst measured: abs (rel) |
//! |---|---|---|---|
//! | err_max (rad) | 1e-6 | 2e-3 | 9.1e-5 (2.5e-4, FF with 4 elements) |
//! | err_pct (%) | 1e-4 | 2e-3 | 7.6e-3 (2.5e-4) |
//! | paper_err (%) | 1e-4 | 1e-2 | 5.3e-3 (1e-3; a pointwise value at t_f) |
//! | tip_err_max, tip_err_tf (m) | 1e-6 | 2e-3 | 1.3e-5 (3e-4) |
//! | defl_max (m) | 1e-6 | 2e-3 | 6.3e-6 (2.2e-4) |
//! | residual_amp (m) | 1e-6 | 2e-3 | 2.5e-7 (5e-6) |
//! | settle_time (s) | 2e-3 | 0 | 4.3e-8; `settled` must be equal |
//! | tau_peak (N m) | 1e-4 | 1e-4 | 3.2e-5 (5.3e-7) |
//! | tau_rms (N m) | 1e-5 | 1e-4 | 1.8e-6 (1.2e-7) |
//! | work_net, work_pos (J) | 1e-4 | 2e-2 | see `tests/gpu.rs` output |
//! | stress_max (Pa) | 1e3 | 5e-3 | 1.6e5 (1.5e-3) |
//!
//! (Measured with the specialised kernel on the grid of 20 cases, 3-link ones included:
//! their `tau_peak` differs by at most 4.6e-6 N m.) The kernel against its f32 twin, which
//! runs the same operations in the same order, is held much tighter (`tests/gpu.rs`,
//! `GPU_TWIN_TOLERANCES`).
//!
//! `yielded` and the outcome (completed, or diverged at the same time for the same kind of
//! reason) must be equal. Pointwise values of undamped flexible links are ill-conditioned
//! (docs/physics.md, "Metrics"), which is why `paper_err` and the work integrals carry the widest relative bounds.
//!
//! # lavapipe
//!
//! Mesa's lavapipe (at least 22.x) ends every loop of a shader once the invocation has run
//! 65535 loop iterations in all, silently (loops unrolled at compile time do not count). The
//! kernel therefore stops between RK4 stages, dispatches on lavapipe are sized to an
//! estimated 30000 iterations (for small systems, where the inner loops unroll, what counts
//! is the time loop and the mass-point loops of point-form links; a compiled link has none),
//! and a canary loop at the end of the kernel
//! detects a cut; the batch is then rerun with dispatches a quarter as long
//! ([`GpuContext::canary_reruns`] counts them). Real GPUs have no such limit and get
//! dispatches of up to 2000 steps. lavapipe also loads from storage buffers lane by lane in
//! a loop, so there the chain tables, the most read data, live in a uniform buffer (one
//! gather per load; [`TableBinding`]), which limits a batch to the tables of a few arms.

use super::packed::{
    wgsl_prelude, wgsl_structure, wgsl_tables, JobHeader, Packed, Structure, TableBinding,
    CHOLESKY_UNROLL_MAX, FORM_COMPILED, FORM_EXACT, H_TABLE_BASE, H_WORDS, I_CANARY, I_LEN,
    I_STATUS, MAX_SEGMENTS, MODE_PRESCRIBED, OUT_RUNNING, P_LEN, RIGID_SLOT, S_LEN, WORKGROUP_SIZE,
    WORKGROUP_SIZE_CPU,
};
use super::twin::SimState;
use crate::simulate::ModelRun;
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// `(metric, abs, rel)`: the GPU-vs-CPU tolerances in the module docs.
pub const TOLERANCES: &[(&str, f64, f64)] = &[
    ("err_max", 1e-6, 2e-3),
    ("err_pct", 1e-4, 2e-3),
    ("paper_err", 1e-4, 1e-2),
    ("tip_err_max", 1e-6, 2e-3),
    ("tip_err_tf", 1e-6, 2e-3),
    ("defl_max", 1e-6, 2e-3),
    ("residual_amp", 1e-6, 2e-3),
    ("settle_time", 2e-3, 0.0),
    ("settled", 0.0, 0.0),
    ("tau_peak", 1e-4, 1e-4),
    ("tau_rms", 1e-5, 1e-4),
    ("work_net", 1e-4, 2e-2),
    ("work_pos", 1e-4, 2e-2),
    ("residual_rigid_amp", 1e-6, 2e-3),
    ("defl_ratio_max", 1e-6, 2e-3),
    ("stress_max", 1e3, 5e-3),
];

/// The kernel for one model structure: layout constants from [`wgsl_prelude`], the
/// structure's constants and call sequences from [`wgsl_structure`], then
/// `shaders/arm_rk4.wgsl`.
/// `shared_tables`: every job of the batch reads the same tables (at offset 0).
pub fn kernel_source(structure: &Structure, shared_tables: bool, tables: TableBinding) -> String {
    format!(
        "{}\n{}\n{}\n{}",
        wgsl_prelude(),
        wgsl_structure(structure, shared_tables),
        wgsl_tables(tables),
        include_str!("../../shaders/arm_rk4.wgsl")
    )
}

/// What a run on the GPU could not do.
#[derive(Debug, Clone, thiserror::Error)]
pub enum GpuError {
    #[error("no GPU adapter found (wgpu backends: {0}); on Linux install Mesa's lavapipe (mesa-vulkan-drivers) and set WGPU_BACKEND=vulkan, or use --backend cpu")]
    NoAdapter(String),
    #[error("only software adapters found ({0}); --backend gpu accepts them, auto does not")]
    SoftwareOnly(String),
    #[error("could not open the GPU device: {0}")]
    RequestDevice(String),
    #[error("GPU validation error: {0}")]
    Validation(String),
    #[error("GPU out of memory: {0}")]
    OutOfMemory(String),
    #[error("GPU device lost: {0}")]
    DeviceLost(String),
    #[error("GPU readback failed: {0}")]
    Readback(String),
    #[error("a single job needs {need} bytes in one buffer, more than the device's {limit}")]
    TooLarge { need: u64, limit: u64 },
}

/// The adapter in plain strings (for the manifest).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub driver: String,
    pub device_type: String,
}

/// What the kernel left for one job: its persisted state, finished.
#[derive(Debug, Clone)]
pub struct GpuResult {
    pub state: SimState<f32>,
}

impl GpuResult {
    /// The CPU path's result type (same metrics, outcome wording and stats).
    pub fn to_model_run(&self, job: &Packed) -> ModelRun {
        super::twin::to_model_run(&job.info, &self.state)
    }
}

/// Tuning knobs of the batching, exposed so tests can force several batches, the second
/// dispatch dimension and many time chunks on a small grid.
#[derive(Debug, Clone, Copy)]
pub struct GpuOptions {
    /// right-hand-side evaluations (4 per RK4 step) per simulation per dispatch (None: sized
    /// from the batch, and on lavapipe from its loop limiter)
    pub evals_per_dispatch: Option<u32>,
    /// cap on workgroups along x (None: the device's limit)
    pub max_groups_x: Option<u32>,
    /// cap on jobs per batch (None: the buffer limits)
    pub max_batch_jobs: Option<usize>,
}

/// Work of one dispatch, in simulation-evaluations: about 0.5 s of an H100 on the
/// 18-coordinate paper arm, far below any watchdog, and enough to keep a GPU busy between
/// submissions.
const SIM_EVALS_PER_DISPATCH: u64 = 800_000_000;
/// 2000 RK4 steps
const MAX_EVALS_PER_DISPATCH: u32 = 8000;
const MIN_EVALS_PER_DISPATCH: u32 = 64;
const MAX_JOBS_PER_BATCH: usize = 1 << 20;
/// Mesa's lavapipe (gallivm, at least up to Mesa 22) counts the loop iterations of a whole
/// shader invocation and ends every loop after 65535 of them. We keep an estimated half of
/// that per dispatch, and the kernel's canary loop catches an estimate that was too low.
const LAVAPIPE_LOOP_BUDGET: u64 = 30_000;

/// Owns every wgpu object, created once and reused for every run.
pub struct GpuContext {
    _instance: wgpu::Instance,
    _adapter: wgpu::Adapter,
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline_layout: wgpu::PipelineLayout,
    /// one compiled kernel per model structure, built on first use
    pipelines: Mutex<HashMap<(Structure, bool), Arc<wgpu::ComputePipeline>>>,
    layout: wgpu::BindGroupLayout,
    /// batches rerun because lavapipe's loop limiter cut a dispatch short
    canary_reruns: AtomicU64,
    limits: wgpu::Limits,
    summary: AdapterSummary,
    workgroup_size: u32,
    tables_binding: TableBinding,
    lost: Arc<AtomicBool>,
    lost_reason: Arc<Mutex<String>>,
    uncaptured: Arc<Mutex<Option<String>>>,
    pub options: GpuOptions,
}

fn device_type_name(t: wgpu::DeviceType) -> &'static str {
    match t {
        wgpu::DeviceType::DiscreteGpu => "discrete",
        wgpu::DeviceType::IntegratedGpu => "integrated",
        wgpu::DeviceType::VirtualGpu => "virtual",
        wgpu::DeviceType::Cpu => "cpu",
        wgpu::DeviceType::Other => "other",
    }
}

fn preference(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

impl GpuContext {
    /// Open the best adapter: a hardware one, or with `accept_cpu_adapter` also a software
    /// one such as lavapipe. Honors `WGPU_BACKEND`.
    pub fn new(accept_cpu_adapter: bool) -> Result<GpuContext, GpuError> {
        let desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        let backends = format!("{:?}", desc.backends);
        let instance = wgpu::Instance::new(desc);
        let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        if adapters.is_empty() {
            return Err(GpuError::NoAdapter(backends));
        }
        adapters.sort_by_key(|a| preference(a.get_info().device_type));
        let software: Vec<String> = adapters
            .iter()
            .map(|a| a.get_info())
            .filter(|i| i.device_type == wgpu::DeviceType::Cpu)
            .map(|i| i.name)
            .collect();
        let chosen = adapters
            .into_iter()
            .find(|a| accept_cpu_adapter || a.get_info().device_type != wgpu::DeviceType::Cpu);
        let Some(adapter) = chosen else {
            return Err(GpuError::SoftwareOnly(software.join(", ")));
        };
        let info = adapter.get_info();
        let summary = AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend).to_lowercase(),
            driver: format!("{} {}", info.driver, info.driver_info)
                .trim()
                .to_string(),
            device_type: device_type_name(info.device_type).to_string(),
        };
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("flexsweep"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::RequestDevice(e.to_string()))?;
        let uncaptured = Arc::new(Mutex::new(None::<String>));
        {
            let sink = uncaptured.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                if let Ok(mut slot) = sink.lock() {
                    slot.get_or_insert_with(|| e.to_string());
                }
            }));
        }
        let lost = Arc::new(AtomicBool::new(false));
        let lost_reason = Arc::new(Mutex::new(String::new()));
        {
            let (flag, why) = (lost.clone(), lost_reason.clone());
            device.set_device_lost_callback(move |reason, message| {
                flag.store(true, Ordering::SeqCst);
                if let Ok(mut w) = why.lock() {
                    *w = format!("{reason:?}: {message}");
                }
            });
        }
        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        // lavapipe reads storage buffers lane by lane: the tables go in a uniform buffer.
        let tables_binding = if info.device_type == wgpu::DeviceType::Cpu {
            TableBinding::Uniform {
                vec4s: limits.max_uniform_buffer_binding_size.min(1 << 16) as u32 / 16,
            }
        } else {
            TableBinding::Storage
        };
        let tables_entry = match tables_binding {
            TableBinding::Storage => storage(2, true),
            TableBinding::Uniform { .. } => wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            },
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("arm_rk4"),
            entries: &[
                storage(0, true),
                storage(1, true),
                tables_entry,
                storage(3, false),
                storage(4, false),
                wgpu::BindGroupLayoutEntry {
                    binding: 5,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("arm_rk4"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let workgroup_size = if info.device_type == wgpu::DeviceType::Cpu {
            WORKGROUP_SIZE_CPU
        } else {
            WORKGROUP_SIZE
        };
        Ok(GpuContext {
            _instance: instance,
            _adapter: adapter,
            device,
            queue,
            pipeline_layout,
            pipelines: Mutex::new(HashMap::new()),
            layout,
            canary_reruns: AtomicU64::new(0),
            limits,
            summary,
            workgroup_size,
            tables_binding,
            lost,
            lost_reason,
            uncaptured,
            options: GpuOptions {
                evals_per_dispatch: None,
                max_groups_x: None,
                max_batch_jobs: None,
            },
        })
    }

    pub fn adapter_summary(&self) -> AdapterSummary {
        self.summary.clone()
    }

    /// Simulations per durable chunk of a GPU sweep: enough to fill the device. A hardware
    /// GPU wants 100 k+ in flight; a software adapter (lavapipe) runs 8 lanes per core and
    /// is full with a few thousand, which keeps each chunk (the unit of resume) short.
    pub fn chunk_simulations(&self) -> usize {
        if self.summary.device_type == device_type_name(wgpu::DeviceType::Cpu) {
            CHUNK_SIMULATIONS_CPU
        } else {
            CHUNK_SIMULATIONS
        }
    }

    /// Run every job; on an error the results of the batches already done are lost: use
    /// [`GpuContext::run_partial`] to keep them.
    pub fn run(&self, jobs: &[Packed]) -> Result<Vec<GpuResult>, GpuError> {
        match self.run_partial(jobs) {
            (done, None) => Ok(done),
            (_, Some(e)) => Err(e),
        }
    }

    /// How many batches were rerun with shorter dispatches because lavapipe's loop limiter
    /// cut one short (the kernel's canary), since this context was opened.
    pub fn canary_reruns(&self) -> u64 {
        self.canary_reruns.load(Ordering::SeqCst)
    }

    /// Run the jobs grouped by model structure (and, within one, by step count), so that a
    /// workgroup never mixes models; each group in batches that fill the device. Batches are
    /// submitted ahead of the readback of the one before (at most [`MAX_IN_FLIGHT`] in
    /// flight), so there is no blocking round trip per batch. Returns the results of a
    /// prefix of `jobs` (all of them unless an error stopped the run) and that error.
    pub fn run_partial(&self, jobs: &[Packed]) -> (Vec<GpuResult>, Option<GpuError>) {
        let keys: Vec<Structure> = jobs.iter().map(|j| j.header.structure()).collect();
        let mut order: Vec<usize> = (0..jobs.len()).collect();
        order.sort_by(|&a, &b| {
            keys[a]
                .cmp(&keys[b])
                .then(jobs[a].header.total_steps.cmp(&jobs[b].header.total_steps))
        });
        let mut out: Vec<Option<GpuResult>> = vec![None; jobs.len()];
        let mut in_flight: VecDeque<(Vec<usize>, InFlight)> = VecDeque::new();
        let mut error = None;
        let mut start = 0;
        'groups: while start < order.len() {
            let key = keys[order[start]];
            let end = start
                + order[start..]
                    .iter()
                    .take_while(|&&k| keys[k] == key)
                    .count();
            let group: Vec<&Packed> = order[start..end].iter().map(|&k| &jobs[k]).collect();
            let mut from = 0;
            while from < group.len() {
                let submitted = self
                    .plan_batch(&group[from..])
                    .and_then(|batch| self.submit_batch(&group[from..from + batch.n_jobs], batch));
                let flight = match submitted {
                    Ok(f) => f,
                    Err(e) => {
                        error = Some(e);
                        break 'groups;
                    }
                };
                let n = flight.n;
                in_flight.push_back((order[start + from..start + from + n].to_vec(), flight));
                from += n;
                if in_flight.len() >= MAX_IN_FLIGHT {
                    if let Err(e) = self.collect(in_flight.pop_front(), &mut out) {
                        error = Some(e);
                        break 'groups;
                    }
                }
            }
            start = end;
        }
        while error.is_none() && !in_flight.is_empty() {
            if let Err(e) = self.collect(in_flight.pop_front(), &mut out) {
                error = Some(e);
            }
        }
        let done = out.into_iter().map_while(|r| r).collect();
        (done, error)
    }

    /// Finish one in-flight batch and put its results in job order.
    fn collect(
        &self,
        flight: Option<(Vec<usize>, InFlight)>,
        out: &mut [Option<GpuResult>],
    ) -> Result<(), GpuError> {
        let Some((index, flight)) = flight else {
            return Ok(());
        };
        for (k, r) in index.into_iter().zip(self.finish(flight)?) {
            out[k] = Some(r);
        }
        Ok(())
    }

    /// The compiled kernel of a structure (compiled on first use, then cached).
    fn pipeline(
        &self,
        structure: &Structure,
        shared_tables: bool,
    ) -> Result<Arc<wgpu::ComputePipeline>, GpuError> {
        let key = (*structure, shared_tables);
        if let Some(p) = self
            .pipelines
            .lock()
            .ok()
            .and_then(|m| m.get(&key).cloned())
        {
            return Ok(p);
        }
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("arm_rk4"),
                source: wgpu::ShaderSource::Wgsl(
                    kernel_source(structure, shared_tables, self.tables_binding).into(),
                ),
            });
        let constants = [("WORKGROUP_SIZE", self.workgroup_size as f64)];
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("arm_rk4"),
                layout: Some(&self.pipeline_layout),
                module: &module,
                entry_point: Some("main"),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &constants,
                    ..Default::default()
                },
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Validation(format!(
                "kernel for {}: {e}",
                structure.describe()
            )));
        }
        let pipeline = Arc::new(pipeline);
        if let Ok(mut m) = self.pipelines.lock() {
            m.insert(key, pipeline.clone());
        }
        Ok(pipeline)
    }

    fn check_health(&self) -> Result<(), GpuError> {
        if self.lost.load(Ordering::SeqCst) {
            let why = self
                .lost_reason
                .lock()
                .map(|w| w.clone())
                .unwrap_or_default();
            return Err(GpuError::DeviceLost(why));
        }
        if let Ok(mut slot) = self.uncaptured.lock() {
            if let Some(e) = slot.take() {
                return Err(GpuError::Validation(e));
            }
        }
        Ok(())
    }

    /// How many of `jobs` (from the first, all of one structure) fit one batch, and their
    /// deduplicated tables.
    fn plan_batch(&self, jobs: &[&Packed]) -> Result<Batch, GpuError> {
        let limit = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        let per_job = [
            (H_WORDS * 4) as u64,
            (P_LEN * 4) as u64,
            (S_LEN * 4) as u64,
            (I_LEN * 4) as u64,
        ];
        let cap = self
            .options
            .max_batch_jobs
            .unwrap_or(MAX_JOBS_PER_BATCH)
            .clamp(1, MAX_JOBS_PER_BATCH);
        let mut tables: Vec<f32> = Vec::new();
        let mut offsets: Vec<u32> = Vec::new();
        let mut seen: HashMap<usize, u32> = HashMap::new();
        let mut by_content: HashMap<u64, Vec<(u32, usize)>> = HashMap::new();
        let mut n = 0;
        for job in jobs.iter().take(cap) {
            let n_next = (n + 1) as u64;
            if per_job.iter().any(|s| s * n_next > limit) {
                break;
            }
            let key = Arc::as_ptr(&job.tables) as usize;
            let offset = if let Some(&o) = seen.get(&key) {
                o
            } else {
                let hash = content_hash(&job.tables);
                let found = by_content.get(&hash).and_then(|v| {
                    v.iter()
                        .find(|(o, len)| {
                            *len == job.tables.len()
                                && tables[*o as usize..*o as usize + len]
                                    .iter()
                                    .zip(job.tables.iter())
                                    .all(|(a, b)| a.to_bits() == (*b as f32).to_bits())
                        })
                        .map(|(o, _)| *o)
                });
                match found {
                    Some(o) => o,
                    None => {
                        let need = ((tables.len() + job.tables.len()) * 4) as u64;
                        let table_limit = self
                            .tables_binding
                            .capacity()
                            .map_or(limit, |c| (c * 4) as u64);
                        if need > table_limit {
                            if n == 0 {
                                return Err(GpuError::TooLarge {
                                    need,
                                    limit: table_limit,
                                });
                            }
                            break;
                        }
                        let o = tables.len() as u32;
                        tables.extend(job.tables.iter().map(|&v| v as f32));
                        by_content
                            .entry(hash)
                            .or_default()
                            .push((o, job.tables.len()));
                        o
                    }
                }
            };
            seen.insert(key, offset);
            offsets.push(offset);
            n += 1;
        }
        if n == 0 {
            return Err(GpuError::TooLarge {
                need: per_job.iter().copied().max().unwrap_or(0),
                limit,
            });
        }
        Ok(Batch {
            n_jobs: n,
            tables,
            table_offsets: offsets,
        })
    }

    /// Lay one batch out struct-of-arrays, size its dispatches and submit them all.
    fn submit_batch(&self, jobs: &[&Packed], batch: Batch) -> Result<InFlight, GpuError> {
        self.check_health()?;
        let n = jobs.len();
        let structure = jobs[0].header.structure();
        let mut headers = vec![0u32; n * H_WORDS];
        let mut params = vec![0f32; n * P_LEN];
        let mut max_steps = 0u32;
        for (k, job) in jobs.iter().enumerate() {
            let mut h = job.header;
            h.params_base = 0;
            h.table_base = batch.table_offsets[k];
            debug_assert_eq!(h.words()[H_TABLE_BASE], h.table_base);
            max_steps = max_steps.max(h.total_steps.min(h.max_steps));
            for (w, v) in h.words().iter().enumerate() {
                headers[w * n + k] = *v;
            }
            for (i, v) in job.params.iter().enumerate() {
                params[i * n + k] = *v as f32;
            }
        }
        let lavapipe = self.summary.name.contains("llvmpipe");
        let budget = self.options.evals_per_dispatch.unwrap_or_else(|| {
            if lavapipe {
                let per_eval = jobs
                    .iter()
                    .map(|j| loop_iterations_per_eval(&j.header))
                    .max()
                    .unwrap_or(1);
                (LAVAPIPE_LOOP_BUDGET / per_eval.max(1)).clamp(1, MAX_EVALS_PER_DISPATCH as u64)
                    as u32
            } else {
                ((SIM_EVALS_PER_DISPATCH / n as u64) as u32)
                    .clamp(MIN_EVALS_PER_DISPATCH, MAX_EVALS_PER_DISPATCH)
            }
        });
        let shared_tables = batch.table_offsets.iter().all(|&o| o == 0);
        let data = BatchData {
            structure,
            shared_tables,
            headers,
            params,
            tables: batch.tables,
            max_steps,
        };
        self.submit(data, n, budget.max(1))
    }

    /// Read back a submitted batch; when the canary says a dispatch was cut short, rerun the
    /// whole batch with dispatches a quarter as long.
    fn finish(&self, mut flight: InFlight) -> Result<Vec<GpuResult>, GpuError> {
        loop {
            let out = self.read(&flight)?;
            if !out.iter().any(|r| r.state.i[I_CANARY] != 0) {
                if let Some(k) = out.iter().position(|r| r.state.i[I_STATUS] == OUT_RUNNING) {
                    return Err(GpuError::Readback(format!(
                        "job {k} still running after its last dispatch"
                    )));
                }
                return Ok(out);
            }
            if flight.budget <= 1 {
                return Err(GpuError::Validation(
                    "the device cut the kernel's loops short even at one evaluation per dispatch (lavapipe's loop limiter)".into(),
                ));
            }
            self.canary_reruns.fetch_add(1, Ordering::SeqCst);
            let budget = (flight.budget / 4).max(1);
            flight = self.submit(flight.data, flight.n, budget)?;
        }
    }

    /// Create the batch's buffers and submit every dispatch of it and the copy to the
    /// staging buffers in one command buffer.
    fn submit(&self, data: BatchData, n: usize, budget: u32) -> Result<InFlight, GpuError> {
        use wgpu::util::DeviceExt;
        let pipeline = self.pipeline(&data.structure, data.shared_tables)?;
        let mut tables = data.tables.clone();
        if tables.is_empty() {
            tables.push(0.0);
        }
        let tables_usage = match self.tables_binding.capacity() {
            // A uniform binding is exactly the kernel's fixed-size array.
            Some(c) => {
                tables.resize(c, 0.0);
                wgpu::BufferUsages::UNIFORM
            }
            None => wgpu::BufferUsages::STORAGE,
        };
        let groups = (n as u32).div_ceil(self.workgroup_size);
        let max_x = self
            .options
            .max_groups_x
            .unwrap_or(self.limits.max_compute_workgroups_per_dimension)
            .clamp(1, self.limits.max_compute_workgroups_per_dimension);
        let groups_x = groups.min(max_x);
        let groups_y = groups.div_ceil(groups_x);
        if groups_y > self.limits.max_compute_workgroups_per_dimension {
            return Err(GpuError::TooLarge {
                need: groups as u64,
                limit: self.limits.max_compute_workgroups_per_dimension as u64,
            });
        }
        let chunk = [n as u32, budget, groups_x, 2u32, 0, 0, 0, 0];

        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let storage = wgpu::BufferUsages::STORAGE;
        let init = |label: &str, contents: &[u8], usage: wgpu::BufferUsages| {
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents,
                    usage,
                })
        };
        let headers_buf = init("headers", bytemuck::cast_slice(&data.headers), storage);
        let params_buf = init("params", bytemuck::cast_slice(&data.params), storage);
        let tables_buf = init("tables", bytemuck::cast_slice(&tables), tables_usage);
        let chunk_buf = init(
            "chunk",
            bytemuck::cast_slice(&chunk),
            wgpu::BufferUsages::UNIFORM,
        );
        let size_r = (n * S_LEN * 4) as u64;
        let size_i = (n * I_LEN * 4) as u64;
        let state_usage = storage | wgpu::BufferUsages::COPY_SRC;
        // Buffers are zero-initialised by wgpu: status OUT_RUNNING, not started.
        let make = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let state_r = make("state_r", size_r, state_usage);
        let state_i = make("state_i", size_i, state_usage);
        let read_usage = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        let staging_r = make("staging_r", size_r, read_usage);
        let staging_i = make("staging_i", size_i, read_usage);
        let bind = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("arm_rk4"),
            layout: &self.layout,
            entries: &[
                entry(0, &headers_buf),
                entry(1, &params_buf),
                entry(2, &tables_buf),
                entry(3, &state_r),
                entry(4, &state_i),
                entry(5, &chunk_buf),
            ],
        });
        // A job of T steps needs 1 + 4 T evaluations, plus one at each segment end where the
        // trajectory pieces change (the closing torque, at most one per segment), and is
        // marked complete in dispatch floor(evaluations / budget) (0-based).
        let evals = 1 + 4 * data.max_steps as u64 + MAX_SEGMENTS as u64;
        let n_dispatch = evals / budget as u64 + 1;
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("arm_rk4 chunks"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bind, &[]);
            for _ in 0..n_dispatch {
                pass.dispatch_workgroups(groups_x, groups_y, 1);
            }
        }
        encoder.copy_buffer_to_buffer(&state_r, 0, &staging_r, 0, size_r);
        encoder.copy_buffer_to_buffer(&state_i, 0, &staging_i, 0, size_i);
        let index = self.queue.submit(Some(encoder.finish()));
        let oom_err = pollster::block_on(oom.pop());
        let val_err = pollster::block_on(scope.pop());
        if let Some(e) = oom_err {
            return Err(GpuError::OutOfMemory(e.to_string()));
        }
        if let Some(e) = val_err {
            return Err(GpuError::Validation(e.to_string()));
        }
        self.check_health()?;
        Ok(InFlight {
            data,
            n,
            budget,
            index,
            staging_r,
            staging_i,
        })
    }

    /// Wait for a submitted batch and turn its struct-of-arrays state into one record per job.
    fn read(&self, flight: &InFlight) -> Result<Vec<GpuResult>, GpuError> {
        let r: Vec<f32> = read_back(&self.device, &flight.staging_r, &flight.index)?;
        let i: Vec<u32> = read_back(&self.device, &flight.staging_i, &flight.index)?;
        self.check_health()?;
        let n = flight.n;
        Ok((0..n)
            .map(|k| GpuResult {
                state: SimState {
                    r: (0..S_LEN).map(|o| r[o * n + k]).collect(),
                    i: (0..I_LEN).map(|o| i[o * n + k]).collect(),
                },
            })
            .collect())
    }
}

/// [`GpuContext::chunk_simulations`] on a hardware adapter and on a software one.
pub const CHUNK_SIMULATIONS: usize = 131_072;
pub const CHUNK_SIMULATIONS_CPU: usize = 4096;

/// Batches submitted ahead of the readback of the oldest.
pub const MAX_IN_FLIGHT: usize = 2;

/// One batch laid out for the device (kept for a rerun).
struct BatchData {
    structure: Structure,
    /// one arm's tables for every job
    shared_tables: bool,
    /// `[H_* word][job]`
    headers: Vec<u32>,
    /// `[P_*][job]`
    params: Vec<f32>,
    tables: Vec<f32>,
    max_steps: u32,
}

/// A submitted batch awaiting readback.
struct InFlight {
    data: BatchData,
    n: usize,
    budget: u32,
    index: wgpu::SubmissionIndex,
    staging_r: wgpu::Buffer,
    staging_i: wgpu::Buffer,
}

/// An over-estimate of the loop iterations the kernel runs per right-hand-side evaluation of
/// this job (for lavapipe's loop limiter). For small systems, where the specialised kernel's
/// inner loops have constant trip counts and unroll, what stays a loop is the time loop, the
/// mass-point loops and the curvature rows; we count those twice over. Larger systems get the
/// count of every loop of `shaders/arm_rk4.wgsl`.
fn loop_iterations_per_eval(h: &JobHeader) -> u64 {
    if h.ndof as usize > CHOLESKY_UNROLL_MAX {
        return loop_iterations_per_eval_generic(h);
    }
    let nq = h.n_joints as usize;
    let mut it = 20u64;
    for slot in (0..nq).chain(RIGID_SLOT..RIGID_SLOT + nq) {
        // A compiled link has no mass-point loop: all its loops have constant trip counts.
        // An exact link has its element loop, and (counted too) the Gauss points in it.
        if h.link_form[slot] == FORM_EXACT {
            it += 8 * (h.link_curv[slot] / 2) as u64;
        } else if h.link_form[slot] != FORM_COMPILED {
            it += h.link_points[slot] as u64;
        }
        it += 2;
    }
    for i in 0..nq {
        it += h.link_curv[i] as u64 + 1;
    }
    2 * it
}

/// Every loop of the kernel counted, as if none unrolled.
fn loop_iterations_per_eval_generic(h: &JobHeader) -> u64 {
    let nq = h.n_joints as u64;
    let n = h.ndof as u64;
    let mass_and_bias = |slot0: usize, ndof: u64| -> u64 {
        let mut it = ndof * ndof + ndof + 2;
        for i in 0..h.n_joints as usize {
            let dim = h.link_dim[slot0 + i] as u64;
            let fs = (h.foreshortening != 0 && dim > 0) as u64;
            let np = h.link_points[slot0 + i] as u64;
            let e_end = h.link_e_off[slot0 + i] as u64 + dim;
            let na = i as u64 + 1 + e_end - nq;
            let accumulate = (na + 1) * (na + 2);
            if h.link_form[slot0 + i] == FORM_COMPILED {
                let d1 = dim + 1;
                it += 2 * fs * d1 * d1 * d1 * d1 + 12 * d1 * d1 + 4 * accumulate;
                continue;
            }
            if h.link_form[slot0 + i] == FORM_EXACT {
                // ex_link: per element the Gauss points' theta, each point's quadratures,
                // composition and accumulation, the element's end; then the tip.
                let n_el = (h.link_curv[slot0 + i] / 2) as u64;
                let d1 = dim + 1;
                let compose = ndof + 1 + d1;
                let point = 7 * d1 + 6 + compose + accumulate;
                it += n_el * (1 + 12 * d1 + 6 * point) + compose + 2 * accumulate + 3 * d1 + na;
                continue;
            }
            let point = 4 * (dim + 1) + 2 * fs * (dim + 1) * (dim + 1) + 2 * (ndof + 1);
            it += (np + 1) * (point + accumulate) + 2 * accumulate + 2 * (na + dim + 2);
        }
        it + ndof * (ndof + 1)
    };
    let ne = if h.mode == MODE_PRESCRIBED { n - nq } else { n };
    let cholesky = ne * ne * ne / 2 + 3 * (ne + 1) * (ne + 1);
    let mut observe = 12 * (nq + 1);
    for i in 0..h.n_joints as usize {
        let dim = h.link_dim[i] as u64;
        observe += 4 * (dim + 1) * (dim + 2) + (h.link_curv[i] as u64 + 1) * (dim + 1);
        if h.link_form[i] == FORM_EXACT {
            // ex_td_link: theta at every Gauss point
            observe += (h.link_curv[i] as u64 / 2) * 6 * (dim + 2);
        }
    }
    let eval = 8 * (n + 1)
        + (nq + 1) * (nq + 2)
        + mass_and_bias(RIGID_SLOT, nq)
        + mass_and_bias(0, n)
        + (n + 1) * (n + 1)
        + cholesky
        + nq * (n + 1)
        + observe / 4
        + 20;
    eval + eval / 4
}

struct Batch {
    n_jobs: usize,
    tables: Vec<f32>,
    table_offsets: Vec<u32>,
}

fn entry(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buffer.as_entire_binding(),
    }
}

fn content_hash(v: &[f64]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    v.len().hash(&mut h);
    for x in v {
        (*x as f32).to_bits().hash(&mut h);
    }
    h.finish()
}

/// Map a staging buffer and copy its contents out.
fn read_back<T: bytemuck::Pod>(
    device: &wgpu::Device,
    buf: &wgpu::Buffer,
    index: &wgpu::SubmissionIndex,
) -> Result<Vec<T>, GpuError> {
    let slice = buf.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    // Waits for this batch's submission only: a batch submitted after it keeps running.
    device
        .poll(wgpu::PollType::Wait {
            submission_index: Some(index.clone()),
            timeout: None,
        })
        .map_err(|e| GpuError::DeviceLost(e.to_string()))?;
    match rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(GpuError::Readback(e.to_string())),
        Err(e) => return Err(GpuError::Readback(e.to_string())),
    }
    let data = {
        let view = slice
            .get_mapped_range()
            .map_err(|e| GpuError::Readback(e.to_string()))?;
        bytemuck::pod_collect_to_vec::<u8, T>(&view)
    };
    buf.unmap();
    Ok(data)
}
