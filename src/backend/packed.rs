//! One simulation packed for the GPU kernel and its CPU twin: a `#[repr(C)]` header of counts
//! and offsets, and flat real tables built on the CPU in f64 (stored as f32 for the device).
//! It knows the chain and the scenario; it knows nothing of wgpu, dispatches or buffers.
//!
//! # Layout
//!
//! * [`JobHeader`] (u32 only, one per simulation): sizes, actuation mode, trajectory profile,
//!   the step schedule (steps and trajectory pieces per segment) and, per link of the model
//!   chain (slots `0..4`) and of the rigid reference chain (slots `4..8`), where its table starts.
//! * `params` (reals, one block of [`P_LEN`] per simulation, offsets `P_*`): gravity, times,
//!   joint springs, friction, gains, trapezoid/quintic constants, yield strengths, initial
//!   coordinates, segment start times, steps and end times.
//! * `tables` (reals, shared by every simulation of the same arm and model): per link a head of
//!   [`L_HEAD`] scalars (`L_*`), then `n_points` mass-point records `[x, dm, w_row(dim),
//!   S(dim*dim) if foreshortening]`, the tip record in the same format, the tip-slope row (dim),
//!   the stiffness matrix (dim*dim, row-major) and the curvature rows (n_curv * dim); then,
//!   for a link whose form is [`FORM_COMPILED`] (the CPU's `compiled.rs` choice: every link
//!   but full FE with foreshortening), its invariant block at `link_inv` (fn `push_invariants`);
//!   for a geometrically exact link ([`FORM_EXACT`]: no mass-point records, `n_points = 0`),
//!   its block of quadrature tables and `theta` rows at `link_inv` (fn `push_exact`).
//!
//! The WGSL side reads the same offsets: [`wgsl_prelude`] writes them as WGSL `const`s that
//! are prepended to `shaders/arm_rk4.wgsl`, so there is one source of truth. The kernel is
//! compiled once per model [`Structure`] (the header without its per-job fields):
//! [`wgsl_structure`] writes that structure's sizes as constants, the per-link call sequences
//! with literal arguments and an unrolled Cholesky solve, so that every loop bound in the
//! kernel is a compile-time constant. On the device every buffer is struct-of-arrays
//! (`[field][job]`, see `gpu.rs`); the twin keeps one record per job.
//!
//! # Step schedule
//!
//! The CPU path steps RK4 between the stops of [`Scenario::stops`] (kinks, samples, `t_f`,
//! `t_end`), `ceil(len / dt)` equal steps per interval. We reproduce that grid and merge runs
//! of equal intervals into segments `(t0, h, n, t1)`; a segment never spans a kink of the
//! reference, so each joint's trajectory piece (rest, accelerate, cruise, decelerate, hold) is
//! constant in it and is packed as a code: the kernel never compares times against kinks, which
//! f32 could not do reliably. A sentinel segment (no steps) after the last gives the piece for
//! the final observation at `t_end`.

use crate::arm::chain::{LinkModel, MassPointView};
use crate::arm::{Chain, CompiledChain, Nonlinear};
use crate::simulate::{parse_model, Actuation, Integrator, Scenario, SimError};
use std::sync::Arc;

/// Joints (and links) a packed chain may have.
pub const MAX_JOINTS: usize = 4;
/// Coordinates a packed chain may have: the paper arm FF with 4 elements per link is 18.
pub const MAX_DOF: usize = 18;
/// Step-schedule segments, including the sentinel.
pub const MAX_SEGMENTS: usize = 40;
/// Length of the RK4 state: `[x, xd]`.
pub const MAX_STATE: usize = 2 * MAX_DOF;
/// Invocations per workgroup of the kernel (the default of its `override`).
pub const WORKGROUP_SIZE: u32 = 64;
/// Invocations per workgroup on lavapipe: its SIMD width, so that a CPU thread takes 8 jobs.
pub const WORKGROUP_SIZE_CPU: u32 = 8;

pub const MODE_OPEN_LOOP: u32 = 0;
pub const MODE_PD: u32 = 1;
pub const MODE_PRESCRIBED: u32 = 2;

pub const PROFILE_TRAPEZOID: u32 = 0;
pub const PROFILE_QUINTIC: u32 = 1;

/// Trajectory pieces, 3 bits per joint in [`JobHeader::seg_piece`].
pub const PIECE_REST: u32 = 0;
pub const PIECE_ACCEL: u32 = 1;
pub const PIECE_CRUISE: u32 = 2;
pub const PIECE_DECEL: u32 = 3;
pub const PIECE_HOLD: u32 = 4;
/// The quintic polynomial (quintic profile only).
pub const PIECE_POLY: u32 = 5;
pub const PIECE_BITS: u32 = 3;

/// Outcome codes of [`crate::backend::twin::SimState::status`] (and the kernel's).
pub const OUT_RUNNING: u32 = 0;
pub const OUT_COMPLETED: u32 = 1;
/// a non-finite stage or step state: `fail_index` is the component
pub const OUT_NON_FINITE: u32 = 2;
/// a non-positive Cholesky pivot in a stage: `fail_index` is the pivot
pub const OUT_PIVOT: u32 = 3;
/// a non-positive pivot while observing the state after a step (the CPU's observer)
pub const OUT_PIVOT_OBSERVER: u32 = 4;
/// runaway joint `fail_index`: `fail_value` rad off its reference
pub const OUT_RUNAWAY_JOINT: u32 = 5;
/// runaway link `fail_index`: deflects `fail_value` m, more than its length
pub const OUT_RUNAWAY_DEFL: u32 = 6;
pub const OUT_TOO_MANY_STEPS: u32 = 7;

/// Runaway bound on a joint error, rad (mirrors `simulate.rs`).
pub const RUNAWAY_JOINT_ERROR: f64 = 50.0;

// Per-simulation reals (`params`).
pub const P_G: usize = 0;
/// end of the move window for the metrics, `min(t_f, t_end)`
pub const P_T_F: usize = 1;
pub const P_T_END: usize = 2;
pub const P_SETTLE_BAND: usize = 3;
/// the trajectory's own `t_f` (the quintic's time scale)
pub const P_TRAJ_T_F: usize = 4;
/// tip of the static equilibrium at `q_end` (where the tip comes to rest), m: the reference of
/// the residual vibration and the settling time
pub const P_REST_TIP: usize = 5;
pub const P_KF: usize = 8;
pub const P_FRICTION: usize = P_KF + MAX_JOINTS;
pub const P_KP: usize = P_FRICTION + MAX_JOINTS;
pub const P_KD: usize = P_KP + MAX_JOINTS;
pub const P_Q_START: usize = P_KD + MAX_JOINTS;
pub const P_Q_END: usize = P_Q_START + MAX_JOINTS;
/// signed cruise velocity `direction * vm`
pub const P_VM: usize = P_Q_END + MAX_JOINTS;
/// signed acceleration `direction * vm / t_acc`
pub const P_ACCEL: usize = P_VM + MAX_JOINTS;
pub const P_T_ACC: usize = P_ACCEL + MAX_JOINTS;
/// per-joint end of motion
pub const P_TF_J: usize = P_T_ACC + MAX_JOINTS;
/// the paper error's denominator per joint: `|q_end|`, or `|dq|` where `q_end = 0`
pub const P_PAPER_REF: usize = P_TF_J + MAX_JOINTS;
/// link lengths (runaway bound on the tip deflection)
pub const P_LENGTH: usize = P_PAPER_REF + MAX_JOINTS;
pub const P_X0: usize = P_LENGTH + MAX_JOINTS;
pub const P_SEG_T0: usize = P_X0 + MAX_DOF;
pub const P_SEG_H: usize = P_SEG_T0 + MAX_SEGMENTS;
pub const P_SEG_T1: usize = P_SEG_H + MAX_SEGMENTS;
pub const P_LEN: usize = P_SEG_T1 + MAX_SEGMENTS;

// Per-link table head.
pub const L_LENGTH: usize = 0;
pub const L_TIP_MASS: usize = 1;
pub const L_TIP_INERTIA: usize = 2;
pub const L_HUB_INERTIA: usize = 3;
/// Rayleigh factor `beta` (`C = beta K`)
pub const L_DAMPING_BETA: usize = 4;
/// `E c`: bending stress per unit curvature, Pa m
pub const L_STRESS_SCALE: usize = 5;
pub const L_HEAD: usize = 8;

// Persisted per-simulation state (reals), kept on the device between time chunks.
/// RK4 state `y`
pub const S_Y: usize = 0;
/// Kahan compensation of `y`
pub const S_YC: usize = S_Y + MAX_STATE;
/// `f(t, y)` at the current state (the next step's first stage)
pub const S_K1: usize = S_YC + MAX_STATE;
pub const S_ERR_MAX: usize = S_K1 + MAX_STATE;
pub const S_PAPER_ERR: usize = S_ERR_MAX + MAX_JOINTS;
pub const S_DEFL_MAX: usize = S_PAPER_ERR + MAX_JOINTS;
pub const S_TAU_PEAK: usize = S_DEFL_MAX + MAX_JOINTS;
pub const S_TAU_SQ: usize = S_TAU_PEAK + MAX_JOINTS;
pub const S_TAU_SQ_C: usize = S_TAU_SQ + MAX_JOINTS;
pub const S_STRESS_MAX: usize = S_TAU_SQ_C + MAX_JOINTS;
pub const S_PREV_TAU: usize = S_STRESS_MAX + MAX_JOINTS;
pub const S_PREV_QD: usize = S_PREV_TAU + MAX_JOINTS;
/// the torque's limit from inside the step an observation closes (it differs from the torque
/// only where the next segment has other trajectory pieces)
pub const S_TAU_LEFT: usize = S_PREV_QD + MAX_JOINTS;
pub const S_TIP_ERR_MAX: usize = S_TAU_LEFT + MAX_JOINTS;
pub const S_TIP_ERR_TF: usize = S_TIP_ERR_MAX + 1;
pub const S_RESIDUAL: usize = S_TIP_ERR_TF + 1;
pub const S_RESIDUAL_RIGID: usize = S_RESIDUAL + 1;
pub const S_LAST_OUT: usize = S_RESIDUAL_RIGID + 1;
pub const S_WORK_NET: usize = S_LAST_OUT + 1;
pub const S_WORK_NET_C: usize = S_WORK_NET + 1;
pub const S_WORK_POS: usize = S_WORK_NET_C + 1;
pub const S_WORK_POS_C: usize = S_WORK_POS + 1;
pub const S_PREV_T: usize = S_WORK_POS_C + 1;
pub const S_FAIL_T: usize = S_PREV_T + 1;
pub const S_FAIL_VALUE: usize = S_FAIL_T + 1;
/// the RK4 stage sum `k1 + 2 k2 + 2 k3 + k4` so far
pub const S_ACC: usize = S_FAIL_VALUE + 1;
/// the next stage's state
pub const S_YTMP: usize = S_ACC + MAX_STATE;
pub const S_LEN: usize = S_YTMP + MAX_STATE;
/// The per-joint accumulators `S_ERR_MAX..S_TIP_ERR_MAX`, [`MAX_JOINTS`] apart.
pub const S_PER_JOINT_FIELDS: usize = (S_TIP_ERR_MAX - S_ERR_MAX) / MAX_JOINTS;

// Persisted per-simulation state (u32).
pub const I_STATUS: usize = 0;
pub const I_SEG: usize = 1;
pub const I_STEP_IN_SEG: usize = 2;
pub const I_STEPS: usize = 3;
pub const I_FAIL_INDEX: usize = 4;
pub const I_OBSERVED: usize = 5;
pub const I_HAS_LAST_OUT: usize = 6;
pub const I_HAS_TF: usize = 7;
pub const I_STARTED: usize = 8;
/// the RK4 stage to do next (0..4)
pub const I_SUB: usize = 9;
/// set by the kernel when lavapipe's loop limiter cut a loop short (see `gpu.rs`)
pub const I_CANARY: usize = 10;
pub const I_LEN: usize = 11;

/// Slot of link `i` of the rigid reference chain in the per-link header arrays.
pub const RIGID_SLOT: usize = MAX_JOINTS;

/// A link that enters `M` and the bias point by point (its mass-point records): full FE with
/// foreshortening, where `compiled.rs` visits the points for the quartic terms too.
pub const FORM_POINTS: u32 = 0;
/// A link that enters `M` and the bias from its pre-integrated invariants (`compiled.rs`,
/// the tensor form with foreshortening): the invariant block at its `link_inv`.
pub const FORM_COMPILED: u32 = 1;
/// Reals of a link's invariant block before the vectors: `m`, `int x dm`, `int x^2 dm`, pad.
pub const INV_HEAD: usize = 4;
/// A geometrically exact link (`src/arm/exact.rs`): it enters `M` and the bias through its
/// Gauss points, whose positions are quadratures of `(cos theta, sin theta)`; its block of
/// quadrature tables is at its `link_inv` (fn `push_exact`), it has no floating-frame point
/// records (`link_points` is 0) and `link_curv / 2` elements. A chain with an exact link runs
/// every other link, and its rigid reference chain, in the point form, as the CPU does.
pub const FORM_EXACT: u32 = 2;
/// Gauss points (mass points) per element of an exact link (`exact::GAUSS`).
pub const EX_GAUSS: usize = crate::arm::exact::GAUSS;
/// The exact block: `[h, rho_a h, elements, 0]`, the Gauss weights `w_q` (EX_GAUSS), the
/// integration matrix `A_pq = int_0^{xi_p} l_q` (EX_GAUSS^2, row-major), then per element and
/// Gauss point the row mapping the link's coordinates to `theta = w_h'` there (`dim` each).
pub const EX_H: usize = 0;
pub const EX_RHO_H: usize = 1;
pub const EX_W: usize = 4;
pub const EX_A: usize = EX_W + EX_GAUSS;
pub const EX_ROWS: usize = EX_A + EX_GAUSS * EX_GAUSS;

/// Counts and offsets of one simulation. All `u32`, so the WGSL struct of the same name has
/// the same layout (checked by `tests/shaders.rs`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct JobHeader {
    pub ndof: u32,
    pub n_joints: u32,
    pub mode: u32,
    pub profile: u32,
    pub foreshortening: u32,
    /// segments including the sentinel
    pub n_segments: u32,
    /// the segment whose end is `min(t_f, t_end)`: the observation of its last step is at `t_f`
    pub tf_segment: u32,
    pub max_steps: u32,
    /// all RK4 steps of the schedule
    pub total_steps: u32,
    /// offset of this job's `params` block in the params buffer (0 for a lone job)
    pub params_base: u32,
    /// offset of this job's tables in the table buffer (added to every `link_base`)
    pub table_base: u32,
    pub pad: u32,
    /// slots `0..4`: the model chain's links; `4..8`: the rigid chain's links
    pub link_base: [u32; 2 * MAX_JOINTS],
    pub link_dim: [u32; 2 * MAX_JOINTS],
    pub link_e_off: [u32; 2 * MAX_JOINTS],
    pub link_points: [u32; 2 * MAX_JOINTS],
    pub link_curv: [u32; 2 * MAX_JOINTS],
    /// how the link enters `M` and the bias: [`FORM_POINTS`], [`FORM_COMPILED`]
    pub link_form: [u32; 2 * MAX_JOINTS],
    /// offset of the link's invariant block (compiled form) in the arm's tables
    pub link_inv: [u32; 2 * MAX_JOINTS],
    pub seg_steps: [u32; MAX_SEGMENTS],
    pub seg_piece: [u32; MAX_SEGMENTS],
}

// Word offsets of the header's fields, for the kernel's struct-of-arrays copy of it.
pub const H_N_SEGMENTS: usize = std::mem::offset_of!(JobHeader, n_segments) / 4;
pub const H_TF_SEGMENT: usize = std::mem::offset_of!(JobHeader, tf_segment) / 4;
pub const H_MAX_STEPS: usize = std::mem::offset_of!(JobHeader, max_steps) / 4;
pub const H_TABLE_BASE: usize = std::mem::offset_of!(JobHeader, table_base) / 4;
pub const H_SEG_STEPS: usize = std::mem::offset_of!(JobHeader, seg_steps) / 4;
pub const H_SEG_PIECE: usize = std::mem::offset_of!(JobHeader, seg_piece) / 4;
/// u32 words of a [`JobHeader`]
pub const H_WORDS: usize = std::mem::size_of::<JobHeader>() / 4;

impl JobHeader {
    /// The header as the u32 words the kernel indexes with the `H_*` offsets.
    pub fn words(&self) -> &[u32] {
        bytemuck::cast_slice(std::slice::from_ref(self))
    }

    /// What a specialised kernel is compiled for.
    pub fn structure(&self) -> Structure {
        Structure {
            ndof: self.ndof,
            n_joints: self.n_joints,
            mode: self.mode,
            foreshortening: self.foreshortening,
            link_base: self.link_base,
            link_dim: self.link_dim,
            link_e_off: self.link_e_off,
            link_points: self.link_points,
            link_curv: self.link_curv,
            link_form: self.link_form,
            link_inv: self.link_inv,
        }
    }
}

/// A model structure: link count, coordinates, actuation mode, foreshortening and the
/// chains' table layout (which links are flexible, their elastic dimension and mass points).
/// Jobs of one structure share one compiled kernel and are dispatched together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Structure {
    pub ndof: u32,
    pub n_joints: u32,
    pub mode: u32,
    pub foreshortening: u32,
    pub link_base: [u32; 2 * MAX_JOINTS],
    pub link_dim: [u32; 2 * MAX_JOINTS],
    pub link_e_off: [u32; 2 * MAX_JOINTS],
    pub link_points: [u32; 2 * MAX_JOINTS],
    pub link_curv: [u32; 2 * MAX_JOINTS],
    pub link_form: [u32; 2 * MAX_JOINTS],
    pub link_inv: [u32; 2 * MAX_JOINTS],
}

impl Structure {
    /// Length of the RK4 state: `[x, xd]`, or `[e, ed]` in prescribed mode.
    pub fn state_len(&self) -> usize {
        if self.mode == MODE_PRESCRIBED {
            2 * (self.ndof - self.n_joints) as usize
        } else {
            2 * self.ndof as usize
        }
    }

    /// `(offset, size)` of the system the Cholesky solve factors (the elastic block in
    /// prescribed mode).
    pub fn solve_block(&self) -> (usize, usize) {
        let off = if self.mode == MODE_PRESCRIBED {
            self.n_joints as usize
        } else {
            0
        };
        (off, self.ndof as usize - off)
    }

    /// A short name for logs: `6 dof, 2 links (dims 2 2), open loop`.
    pub fn describe(&self) -> String {
        let nq = self.n_joints as usize;
        let dims: Vec<String> = self.link_dim[..nq].iter().map(|d| d.to_string()).collect();
        let mode = match self.mode {
            MODE_OPEN_LOOP => "open loop",
            MODE_PD => "pd",
            _ => "prescribed",
        };
        format!(
            "{} dof, {nq} links (dims {}), {mode}{}",
            self.ndof,
            dims.join(" "),
            if self.foreshortening != 0 {
                ""
            } else {
                ", no foreshortening"
            }
        )
    }
}

/// How the kernel reads the chain tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TableBinding {
    /// a read-only storage buffer of any size
    Storage,
    /// a uniform buffer of `vec4s` 16-byte rows (Mesa's lavapipe loads from a storage buffer
    /// lane by lane in a loop, from a uniform buffer with one gather, or one scalar load when
    /// the address is uniform)
    Uniform { vec4s: u32 },
}

impl TableBinding {
    /// The most f32 values one batch's tables may hold (`None`: the storage limits).
    pub fn capacity(&self) -> Option<usize> {
        match self {
            TableBinding::Storage => None,
            TableBinding::Uniform { vec4s } => Some(4 * *vec4s as usize),
        }
    }
}

/// Binding 2 (`tables`) and `fn tab` of the kernel.
pub fn wgsl_tables(binding: TableBinding) -> String {
    match binding {
        TableBinding::Storage => "@group(0) @binding(2) var<storage, read> tables: array<f32>;\n\
             fn tab(i: u32) -> f32 {\n    return tables[i];\n}\n"
            .to_string(),
        TableBinding::Uniform { vec4s } => format!(
            "@group(0) @binding(2) var<uniform> tables: array<vec4<f32>, {vec4s}>;\n\
             fn tab(i: u32) -> f32 {{\n    return tables[i >> 2u][i & 3u];\n}}\n"
        ),
    }
}

/// Systems up to this size get the Cholesky solve unrolled in the kernel (larger ones use
/// the loop form: the unrolled code would grow as n^3).
pub const CHOLESKY_UNROLL_MAX: usize = 10;
/// Reals per mass-point record of a link (the module docs' layout).
pub fn link_record(dim: usize, foreshortening: bool) -> usize {
    2 + dim
        + if foreshortening && dim > 0 {
            dim * dim
        } else {
            0
        }
}

/// The structure's part of the kernel: its sizes as `K_*` constants, the per-link call
/// sequences `links_*` with literal arguments (the twin loops over the same links in the
/// same order) and `cholesky_model`, the solve of this structure's system.
pub fn wgsl_structure(s: &Structure, shared_tables: bool) -> String {
    use std::fmt::Write;
    let nq = s.n_joints as usize;
    let ndof = s.ndof as usize;
    let len = s.state_len();
    let mut w =
        String::from("// Generated by src/backend/packed.rs (wgsl_structure): do not edit.\n");
    let mut c = |name: &str, v: usize| {
        let _ = writeln!(w, "const {name}: u32 = {v}u;");
    };
    c("K_NDOF", ndof);
    c("K_NQ", nq);
    c("K_MODE", s.mode as usize);
    c("K_FS", s.foreshortening as usize);
    c("K_LEN", len);
    c("K_DOF_SZ", ndof.max(1));
    c("K_DOF2_SZ", (ndof * ndof).max(1));
    c("K_STATE_SZ", len.max(1));
    c("K_SHARED_TABLES", shared_tables as usize);
    // The compiled links' scratch (`cl_*` arrays), sized for the largest of them.
    let compiled = (0..2 * MAX_JOINTS)
        .filter(|&k| (k % RIGID_SLOT) < nq && s.link_form[k] == FORM_COMPILED)
        .map(|k| s.link_dim[k] as usize);
    let d_max = compiled.max().unwrap_or(0).max(1);
    c("K_DIM_SZ", d_max);
    c("K_DIM2_SZ", d_max * d_max);
    c("K_DIM3_SZ", d_max * d_max * d_max);
    let link = |slot: usize| {
        (
            s.link_base[slot],
            s.link_dim[slot],
            s.link_e_off[slot],
            s.link_points[slot],
        )
    };
    let mut body = |name: &str, calls: Vec<String>| {
        let _ = writeln!(w, "fn {name}() {{");
        for call in calls {
            let _ = writeln!(w, "    {call};");
        }
        let _ = writeln!(w, "}}");
    };
    let mb = |rigid: bool| -> Vec<String> {
        let mut calls = Vec::new();
        for i in 0..nq {
            let slot = if rigid { RIGID_SLOT + i } else { i };
            let (b, d, e, p) = link(slot);
            let n = if rigid { "K_NQ" } else { "K_NDOF" };
            if s.link_form[slot] == FORM_COMPILED {
                let inv = s.link_inv[slot];
                calls.push(format!(
                    "cl_link({rigid}, {n}, {i}u, {b}u, {inv}u, {d}u, {e}u, {p}u)"
                ));
                continue;
            }
            calls.push(format!(
                "mb_link_begin({rigid}, {n}, {i}u, {b}u, {d}u, {e}u)"
            ));
            if s.link_form[slot] == FORM_EXACT {
                let (inv, n_el) = (s.link_inv[slot], s.link_curv[slot] / 2);
                calls.push(format!(
                    "ex_link({rigid}, {n}, {i}u, {b}u, {inv}u, {d}u, {e}u, {n_el}u)"
                ));
                continue;
            }
            // One mb_point call per point (literal, uniform addresses, no loop) compiled
            // for 4.5 minutes on lavapipe for the 2-mode FF arm and ran slower: a loop.
            calls.push(format!(
                "mb_points({rigid}, {n}, {i}u, {b}u, {d}u, {e}u, {p}u)"
            ));
            calls.push(format!(
                "mb_link_end({rigid}, {n}, {i}u, {b}u, {d}u, {e}u, {p}u)"
            ));
        }
        calls
    };
    body("links_mb_model", mb(false));
    body("links_mb_rigid", mb(true));
    body(
        "links_forces",
        (0..nq)
            .filter(|&i| s.link_dim[i] > 0)
            .map(|i| {
                let (b, d, e, p) = link(i);
                format!("force_link({b}u, {d}u, {e}u, {p}u)")
            })
            .collect(),
    );
    let td = |rigid: bool| -> Vec<String> {
        (0..nq)
            .map(|i| {
                let slot = if rigid { RIGID_SLOT + i } else { i };
                let (b, d, e, p) = link(slot);
                if s.link_form[slot] == FORM_EXACT {
                    let (inv, n_el) = (s.link_inv[slot], s.link_curv[slot] / 2);
                    return format!("ex_td_link({rigid}, {i}u, {b}u, {inv}u, {d}u, {e}u, {n_el}u)");
                }
                format!("td_link({rigid}, {i}u, {b}u, {d}u, {e}u, {p}u)")
            })
            .collect()
    };
    body("links_td_model", td(false));
    body("links_td_rigid", td(true));
    body(
        "links_stress",
        (0..nq)
            .map(|i| {
                let (b, d, e, p) = link(i);
                let nc = s.link_curv[i];
                format!("stress_link({i}u, {b}u, {d}u, {e}u, {p}u, {nc}u)")
            })
            .collect(),
    );
    w.push_str(&cholesky_wgsl(ndof, s.solve_block()));
    w
}

/// `fn cholesky_model() -> i32`: the kernel's `cholesky_solve(ndof, off, n)`, unrolled for
/// `n <= CHOLESKY_UNROLL_MAX` with the very same operations in the same order.
fn cholesky_wgsl(ndof: usize, (off, n): (usize, usize)) -> String {
    use std::fmt::Write;
    let mut w = String::from("fn cholesky_model() -> i32 {\n");
    if n > CHOLESKY_UNROLL_MAX {
        let _ = writeln!(w, "    return cholesky_solve({ndof}u, {off}u, {n}u);\n}}");
        return w;
    }
    let at = |i: usize, j: usize| (off + i) + (off + j) * ndof;
    w.push_str("    var d = 0.0;\n    var v = 0.0;\n");
    for j in 0..n {
        let _ = writeln!(w, "    d = m[{}];", at(j, j));
        for k in 0..j {
            let _ = writeln!(w, "    d -= m[{0}] * m[{0}];", at(j, k));
        }
        let _ = writeln!(w, "    if (d <= 0.0 || !is_finite(d)) {{ return {j}; }}");
        let _ = writeln!(w, "    d = sqrt(d);\n    m[{}] = d;", at(j, j));
        for i in (j + 1)..n {
            let _ = writeln!(w, "    v = m[{}];", at(i, j));
            for k in 0..j {
                let _ = writeln!(w, "    v -= m[{}] * m[{}];", at(i, k), at(j, k));
            }
            let _ = writeln!(w, "    m[{}] = v / d;", at(i, j));
        }
    }
    for i in 0..n {
        let _ = writeln!(w, "    v = xdd[{}];", off + i);
        for k in 0..i {
            let _ = writeln!(w, "    v -= m[{}] * xdd[{}];", at(i, k), off + k);
        }
        let _ = writeln!(w, "    xdd[{}] = v / m[{}];", off + i, at(i, i));
    }
    for i in (0..n).rev() {
        let _ = writeln!(w, "    v = xdd[{}];", off + i);
        for k in (i + 1)..n {
            let _ = writeln!(w, "    v -= m[{}] * xdd[{}];", at(k, i), off + k);
        }
        let _ = writeln!(w, "    xdd[{}] = v / m[{}];", off + i, at(i, i));
    }
    w.push_str("    return -1;\n}\n");
    w
}

/// What the CPU keeps of a packed job to turn the kernel's raw output into the CPU path's
/// `ModelRun` (f64 values the metrics need, and the run's stats).
#[derive(Debug, Clone)]
pub struct JobInfo {
    pub model: String,
    pub flexible: Vec<bool>,
    pub q_start: Vec<f64>,
    pub q_end: Vec<f64>,
    /// `min(t_f, t_end)`
    pub t_f: f64,
    pub t_end: f64,
    pub yield_strength: Vec<Option<f64>>,
    /// m, per link, and the `beyond_validity` threshold on tip deflection over length
    pub lengths: Vec<f64>,
    pub validity_ratio: f64,
    pub omega_max: f64,
    pub dt: f64,
    pub max_steps: usize,
    pub prescribed: bool,
}

/// One simulation ready for the kernel or the twin.
#[derive(Debug, Clone)]
pub struct Packed {
    pub header: JobHeader,
    /// [`P_LEN`] reals
    pub params: Vec<f64>,
    /// model chain and rigid chain tables; shared between jobs of the same arm and model
    pub tables: Arc<Vec<f64>>,
    pub info: JobInfo,
}

impl Packed {
    pub fn params_f32(&self) -> Vec<f32> {
        self.params.iter().map(|&v| v as f32).collect()
    }
}

/// Why a job cannot go to the GPU; it runs on the CPU path instead.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Unsupported {
    #[error("{ndof} coordinates exceed the GPU kernel's {MAX_DOF}")]
    TooManyDof { ndof: usize },
    #[error("{n} joints exceed the GPU kernel's {MAX_JOINTS}")]
    TooManyJoints { n: usize },
    #[error("a table trajectory is not packed for the GPU")]
    TableTrajectory,
    #[error("the dopri5 integrator runs on the CPU only")]
    Dopri5,
    #[error("the step schedule needs {n} segments, more than the GPU kernel's {MAX_SEGMENTS}")]
    TooManySegments { n: usize },
    #[error("a zero horizon (t_end = 0) runs on the CPU")]
    ZeroHorizon,
    #[error("{steps} RK4 steps do not fit the GPU step counter")]
    TooManySteps { steps: usize },
    /// the CPU path reports the same error (a bad model string, no static equilibrium, ...)
    #[error("setup: {0}")]
    Setup(String),
}

impl From<SimError> for Unsupported {
    fn from(e: SimError) -> Self {
        Unsupported::Setup(e.to_string())
    }
}

/// What [`pack`] computes once per arm, model and start: the chains' tables, the initial
/// coordinates and the step. A sweep that varies only the motion reuses it.
#[derive(Debug, Clone)]
struct Setup {
    tables: Arc<Vec<f64>>,
    link_layout: [[u32; 2 * MAX_JOINTS]; 7],
    ndof: usize,
    lengths: Vec<f64>,
    kf: Vec<f64>,
    friction: Vec<f64>,
    yield_strength: Vec<Option<f64>>,
    x0: Vec<f64>,
    /// tip of the static equilibrium at `q_end`, m
    rest_tip: [f64; 2],
    dt: f64,
    omega_max: f64,
}

/// A small cache of [`Setup`]s keyed by everything they depend on, most recent first.
#[derive(Debug, Default)]
pub struct PackCache {
    entries: Vec<(SetupKey, Setup)>,
}

#[derive(Debug, Clone, PartialEq)]
struct SetupKey {
    arm: crate::arm::ArmParams,
    flexible: Vec<bool>,
    q_start: Vec<f64>,
    q_end: Vec<f64>,
    initial: crate::simulate::Initial,
    prescribed: bool,
    integrator: Integrator,
    sample_dt: f64,
}

const CACHE_ENTRIES: usize = 8;

/// Pack one (scenario, model) simulation, or say why it stays on the CPU.
pub fn pack(scenario: &Scenario, model: &str) -> Result<Packed, Unsupported> {
    pack_cached(scenario, model, &mut PackCache::default())
}

/// [`pack`] with a cache of the per-arm set-up (chains, static equilibrium, step choice).
pub fn pack_cached(
    scenario: &Scenario,
    model: &str,
    cache: &mut PackCache,
) -> Result<Packed, Unsupported> {
    let n = scenario.arm.links.len();
    if n > MAX_JOINTS {
        return Err(Unsupported::TooManyJoints { n });
    }
    if matches!(scenario.integrator, Integrator::Dopri5 { .. }) {
        return Err(Unsupported::Dopri5);
    }
    let traj = &scenario.trajectory;
    let profile = if traj.trapezoid().is_some() {
        PROFILE_TRAPEZOID
    } else if traj.kinks() == [0.0, traj.t_f()] && is_quintic(scenario) {
        PROFILE_QUINTIC
    } else {
        return Err(Unsupported::TableTrajectory);
    };
    if scenario.t_end <= 0.0 {
        return Err(Unsupported::ZeroHorizon);
    }
    let flexible = parse_model(model, n)?;
    let key = SetupKey {
        arm: scenario.arm.clone(),
        flexible: flexible.clone(),
        q_start: traj.q_start().to_vec(),
        q_end: traj.q_end().to_vec(),
        initial: scenario.initial,
        prescribed: matches!(scenario.actuation, Actuation::Prescribed),
        integrator: scenario.integrator,
        sample_dt: scenario.sample_dt,
    };
    let setup = match cache.entries.iter().position(|(k, _)| *k == key) {
        Some(i) => {
            let entry = cache.entries.remove(i);
            let setup = entry.1.clone();
            cache.entries.insert(0, entry);
            setup
        }
        None => {
            let setup = build_setup(scenario, &flexible)?;
            cache.entries.insert(0, (key, setup.clone()));
            cache.entries.truncate(CACHE_ENTRIES);
            setup
        }
    };
    pack_with_setup(scenario, model, flexible, profile, &setup)
}

/// A trajectory that is not a trapezoid and not a table: the quintic (its kinks are `0, t_f`
/// and its `eval` matches the quintic formula at an interior time).
fn is_quintic(scenario: &Scenario) -> bool {
    let traj = &scenario.trajectory;
    let n = traj.n_joints();
    let t_f = traj.t_f();
    let (mut q, mut qd, mut qdd) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    [0.17, 0.37, 0.61, 0.83].iter().all(|&frac| {
        let t = frac * t_f;
        traj.eval(t, &mut q, &mut qd, &mut qdd);
        let s = t / t_f;
        let shape = s * s * s * (10.0 + s * (-15.0 + 6.0 * s));
        let shape_d = s * s * (30.0 + s * (-60.0 + 30.0 * s)) / t_f;
        (0..n).all(|j| {
            let dq = traj.q_end()[j] - traj.q_start()[j];
            let want = traj.q_start()[j] + dq * shape;
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
            close(q[j], want) && close(qd[j], dq * shape_d)
        })
    })
}

fn build_setup(scenario: &Scenario, flexible: &[bool]) -> Result<Setup, Unsupported> {
    let chain = Chain::new(&scenario.arm, flexible);
    if chain.ndof > MAX_DOF {
        return Err(Unsupported::TooManyDof { ndof: chain.ndof });
    }
    let rigid = Chain::new(&scenario.arm, &vec![false; flexible.len()]);
    let x0 = scenario.initial_coordinates(&chain)?;
    let (dt, omega_max) = scenario.step_for(&chain, &x0);
    let x_rest = crate::simulate::static_state(&chain, scenario.trajectory.q_end())?;
    let rest = chain.tip_and_deflections(&x_rest, &mut vec![0.0; chain.n_joints]);
    let mut tables = Vec::new();
    let mut layout = [[0u32; 2 * MAX_JOINTS]; 7];
    // A chain with an exact link runs in the point form on the CPU (both chains, every
    // link): so does the kernel, exact links with their own form.
    let exact = chain.has_exact();
    for (slot0, c) in [(0, &chain), (RIGID_SLOT, &rigid)] {
        // The CPU's choice per link: the invariants, except where its quartic terms visit
        // the points (full FE with foreshortening), where the kernel keeps the point form.
        let compiled = (!exact).then(|| CompiledChain::new(c));
        let forms = compiled.as_ref().map(CompiledChain::forms);
        for (i, link) in c.links.iter().enumerate() {
            let slot = slot0 + i;
            // None: the exact form
            let form = match &forms {
                _ if link.is_exact() => None,
                Some(f) => Some(f[i]),
                None => Some(Nonlinear::Points),
            };
            layout[0][slot] = tables.len() as u32;
            layout[1][slot] = link.dim as u32;
            layout[2][slot] = link.e_off as u32;
            layout[3][slot] = if form.is_some() {
                link.mass_points().count() as u32
            } else {
                0
            };
            layout[4][slot] = link.curvature_rows().len() as u32;
            push_link(&mut tables, link, chain.foreshortening, form.is_some());
            match (form, &compiled) {
                (None, _) => {
                    layout[5][slot] = FORM_EXACT;
                    layout[6][slot] = tables.len() as u32;
                    push_exact(&mut tables, link);
                }
                (Some(Nonlinear::Points), _) | (Some(_), None) => layout[5][slot] = FORM_POINTS,
                (Some(f), Some(cc)) => {
                    layout[5][slot] = FORM_COMPILED;
                    layout[6][slot] = tables.len() as u32;
                    push_invariants(&mut tables, cc, i, f == Nonlinear::Tensor);
                }
            }
        }
    }
    Ok(Setup {
        tables: Arc::new(tables),
        link_layout: layout,
        ndof: chain.ndof,
        lengths: chain.links.iter().map(|l| l.length).collect(),
        kf: chain.kf.clone(),
        friction: chain.friction.clone(),
        yield_strength: chain.links.iter().map(|l| l.yield_strength).collect(),
        x0,
        rest_tip: [rest.x, rest.y],
        dt,
        omega_max,
    })
}

/// Append one link's table (layout in the module docs; an exact link, `points = false`, has
/// no mass-point records before its tip record).
fn push_link(t: &mut Vec<f64>, link: &LinkModel, foreshortening: bool, points: bool) {
    let mut head = [0.0; L_HEAD];
    head[L_LENGTH] = link.length;
    head[L_TIP_MASS] = link.tip_mass;
    head[L_TIP_INERTIA] = link.tip_inertia;
    head[L_HUB_INERTIA] = link.hub_inertia;
    head[L_DAMPING_BETA] = link.damping_beta;
    head[L_STRESS_SCALE] = link.e_modulus * link.outer_fibre;
    t.extend_from_slice(&head);
    let d = link.dim;
    let with_s = foreshortening && d > 0;
    let push_point = |t: &mut Vec<f64>, p: MassPointView<'_>| {
        t.push(p.x);
        t.push(p.dm);
        t.extend_from_slice(p.w_row);
        if with_s {
            t.extend_from_slice(p.s);
        }
    };
    if points {
        for p in link.mass_points() {
            push_point(t, p);
        }
    }
    push_point(t, link.tip_point());
    t.extend_from_slice(link.tip_slope_row());
    for a in 0..d {
        for b in 0..d {
            t.push(link.stiffness[(a, b)]);
        }
    }
    for row in link.curvature_rows() {
        t.extend_from_slice(row);
    }
}

/// Append an exact link's block (`EX_*` layout): the tables `src/arm/exact.rs` itself uses
/// (the `theta` rows are dense over the link's coordinates: the kernel's inner loops then have
/// constant bounds and indices).
fn push_exact(t: &mut Vec<f64>, link: &LinkModel) {
    let x = link.exact_tables().expect("an exact link");
    t.extend_from_slice(&[x.h, x.rho_a * x.h, x.elements as f64, 0.0]);
    t.extend_from_slice(x.w);
    for row in x.a {
        t.extend_from_slice(row);
    }
    t.extend_from_slice(x.rows);
}

/// Append link `i`'s invariant block: `[m, int x, int x^2, 0]`, then `int N`, `int x N` (d
/// each), `int N'N`, `int S`, `int x S` (d x d, row-major; `S` zero without foreshortening)
/// and, for the tensor form, `T` (d^3) and `Q` (d^4) (`compiled.rs`).
fn push_invariants(t: &mut Vec<f64>, c: &CompiledChain, i: usize, tensor: bool) {
    let ([m, x1, x2], [n1, nx, nn, s1, sx, t3, q4]) = c.link_invariants(i);
    let d = n1.len();
    t.extend_from_slice(&[m, x1, x2, 0.0]);
    for v in [n1, nx] {
        t.extend_from_slice(v);
    }
    for v in [nn, s1, sx] {
        if v.is_empty() {
            t.extend(std::iter::repeat_n(0.0, d * d));
        } else {
            t.extend_from_slice(v);
        }
    }
    if tensor {
        t.extend_from_slice(t3);
        t.extend_from_slice(q4);
    }
}

fn pack_with_setup(
    scenario: &Scenario,
    model: &str,
    flexible: Vec<bool>,
    profile: u32,
    setup: &Setup,
) -> Result<Packed, Unsupported> {
    let traj = &scenario.trajectory;
    let n = traj.n_joints();
    let mut p = vec![0.0; P_LEN];
    let t_f = traj.t_f().min(scenario.t_end);
    p[P_G] = scenario.arm.g;
    p[P_T_F] = t_f;
    p[P_T_END] = scenario.t_end;
    p[P_SETTLE_BAND] = scenario.settle_band;
    p[P_REST_TIP] = setup.rest_tip[0];
    p[P_REST_TIP + 1] = setup.rest_tip[1];
    p[P_TRAJ_T_F] = traj.t_f();
    let (q0, q1) = (traj.q_start(), traj.q_end());
    let paper_ref = crate::metrics::paper_reference(q0, q1);
    for (offset, values) in [
        (P_KF, &setup.kf[..n]),
        (P_FRICTION, &setup.friction[..n]),
        (P_Q_START, q0),
        (P_Q_END, q1),
        (P_PAPER_REF, &paper_ref),
        (P_LENGTH, &setup.lengths[..n]),
    ] {
        p[offset..offset + n].copy_from_slice(values);
    }
    if let Actuation::Pd { kp, kd } = &scenario.actuation {
        p[P_KP..P_KP + n].copy_from_slice(&kp[..n]);
        p[P_KD..P_KD + n].copy_from_slice(&kd[..n]);
    }
    if let Some(resolved) = traj.trapezoid() {
        for (j, r) in resolved.iter().enumerate() {
            let dq = q1[j] - q0[j];
            let direction = if dq == 0.0 { 0.0 } else { dq.signum() };
            // Written as in `JointRamp::eval`, so that the f64 twin is bit-for-bit the same.
            let accel = if dq == 0.0 { 0.0 } else { r.vm / r.t_acc };
            p[P_VM + j] = direction * r.vm;
            p[P_ACCEL + j] = direction * accel;
            p[P_T_ACC + j] = r.t_acc;
            p[P_TF_J + j] = r.t_f;
        }
    }
    for (k, &x) in setup.x0.iter().enumerate() {
        p[P_X0 + k] = x;
    }
    let segments = schedule(scenario, setup.dt, profile);
    if segments.len() > MAX_SEGMENTS {
        return Err(Unsupported::TooManySegments { n: segments.len() });
    }
    let total: usize = segments.iter().map(|s| s.n).sum();
    if total > (u32::MAX / 2) as usize {
        return Err(Unsupported::TooManySteps { steps: total });
    }
    let mut h = JobHeader {
        ndof: setup.ndof as u32,
        n_joints: n as u32,
        mode: match scenario.actuation {
            Actuation::OpenLoop => MODE_OPEN_LOOP,
            Actuation::Pd { .. } => MODE_PD,
            Actuation::Prescribed => MODE_PRESCRIBED,
        },
        profile,
        foreshortening: scenario.arm.foreshortening as u32,
        n_segments: segments.len() as u32,
        tf_segment: u32::MAX,
        max_steps: scenario.max_steps.min(u32::MAX as usize) as u32,
        total_steps: total as u32,
        params_base: 0,
        table_base: 0,
        pad: 0,
        link_base: setup.link_layout[0],
        link_dim: setup.link_layout[1],
        link_e_off: setup.link_layout[2],
        link_points: setup.link_layout[3],
        link_curv: setup.link_layout[4],
        link_form: setup.link_layout[5],
        link_inv: setup.link_layout[6],
        seg_steps: [0; MAX_SEGMENTS],
        seg_piece: [0; MAX_SEGMENTS],
    };
    let tol = 1e-9 * (1.0 + t_f);
    for (k, s) in segments.iter().enumerate() {
        p[P_SEG_T0 + k] = s.t0;
        p[P_SEG_H + k] = s.h;
        p[P_SEG_T1 + k] = s.t1;
        h.seg_steps[k] = s.n as u32;
        h.seg_piece[k] = s.piece;
        if s.n > 0 && (s.t1 - t_f).abs() <= tol && h.tf_segment == u32::MAX {
            h.tf_segment = k as u32;
        }
    }
    Ok(Packed {
        header: h,
        params: p,
        tables: setup.tables.clone(),
        info: JobInfo {
            model: model.to_string(),
            flexible,
            q_start: q0.to_vec(),
            q_end: q1.to_vec(),
            t_f,
            t_end: scenario.t_end,
            yield_strength: setup.yield_strength.clone(),
            lengths: setup.lengths.clone(),
            validity_ratio: scenario.validity_ratio,
            omega_max: setup.omega_max,
            dt: setup.dt,
            max_steps: scenario.max_steps,
            prescribed: matches!(scenario.actuation, Actuation::Prescribed),
        },
    })
}

/// One run of equal RK4 steps: `t = t0 + i h` for `i < n`, the last step ending on `t1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub t0: f64,
    pub h: f64,
    pub n: usize,
    pub t1: f64,
    pub piece: u32,
}

/// The CPU path's RK4 grid for this scenario and step, as merged segments plus the sentinel.
pub fn schedule(scenario: &Scenario, dt: f64, profile: u32) -> Vec<Segment> {
    let t_end = scenario.t_end;
    let t_f = scenario.trajectory.t_f().min(t_end);
    let grid = crate::integrate::stop_grid(0.0, t_end, &scenario.stops());
    let mut out: Vec<Segment> = Vec::new();
    for w in grid.windows(2) {
        let (a, b) = (w[0], w[1]);
        let n = crate::integrate::rk4_substeps(b - a, dt);
        let h = (b - a) / n as f64;
        let piece = piece_word(scenario, profile, 0.5 * (a + b));
        if let Some(last) = out.last_mut() {
            let h_last = (last.t1 - last.t0) / last.n as f64;
            // Merge equal intervals of one piece; never across the t_f observation.
            let tf_between = (last.t1 - t_f).abs() <= 1e-9 * (1.0 + t_f);
            if last.piece == piece && (h_last - h).abs() <= 1e-12 * h && !tf_between {
                last.n += n;
                last.t1 = b;
                last.h = (last.t1 - last.t0) / last.n as f64;
                continue;
            }
        }
        out.push(Segment {
            t0: a,
            h,
            n,
            t1: b,
            piece,
        });
    }
    // The sentinel: the piece the final observation at t_end sees (the limit from later times).
    out.push(Segment {
        t0: t_end,
        h: 0.0,
        n: 0,
        t1: t_end,
        piece: piece_word(scenario, profile, scenario.trajectory.piece_after(t_end)),
    });
    out
}

/// The trajectory piece of every joint at time `t` seen from later times (the CPU's
/// `Side::After`), 3 bits per joint.
fn piece_word(scenario: &Scenario, profile: u32, t: f64) -> u32 {
    let traj = &scenario.trajectory;
    let mut word = 0;
    for j in 0..traj.n_joints() {
        let piece = if profile == PROFILE_QUINTIC {
            if t < 0.0 {
                PIECE_REST
            } else if t < traj.t_f() {
                PIECE_POLY
            } else {
                PIECE_HOLD
            }
        } else {
            let r = traj.trapezoid().map(|r| r[j]);
            let moving = traj.q_end()[j] != traj.q_start()[j];
            match r {
                Some(r) if moving => {
                    if t < 0.0 {
                        PIECE_REST
                    } else if t < r.t_acc {
                        PIECE_ACCEL
                    } else if t < r.t_f - r.t_acc {
                        PIECE_CRUISE
                    } else if t < r.t_f {
                        PIECE_DECEL
                    } else {
                        PIECE_HOLD
                    }
                }
                _ => PIECE_REST,
            }
        };
        word |= piece << (PIECE_BITS * j as u32);
    }
    word
}

/// The layout constants as WGSL `const` declarations, prepended to the kernel source.
pub fn wgsl_prelude() -> String {
    let u: &[(&str, u32)] = &[
        ("MAX_JOINTS", MAX_JOINTS as u32),
        ("MAX_DOF", MAX_DOF as u32),
        ("MAX_SEGMENTS", MAX_SEGMENTS as u32),
        ("MAX_STATE", MAX_STATE as u32),
        ("MAX_DOF2", (MAX_DOF * MAX_DOF) as u32),
        ("LINK_SLOTS", (2 * MAX_JOINTS) as u32),
        ("MODE_OPEN_LOOP", MODE_OPEN_LOOP),
        ("MODE_PD", MODE_PD),
        ("MODE_PRESCRIBED", MODE_PRESCRIBED),
        ("PROFILE_TRAPEZOID", PROFILE_TRAPEZOID),
        ("PROFILE_QUINTIC", PROFILE_QUINTIC),
        ("PIECE_REST", PIECE_REST),
        ("PIECE_ACCEL", PIECE_ACCEL),
        ("PIECE_CRUISE", PIECE_CRUISE),
        ("PIECE_DECEL", PIECE_DECEL),
        ("PIECE_HOLD", PIECE_HOLD),
        ("PIECE_POLY", PIECE_POLY),
        ("PIECE_BITS", PIECE_BITS),
        ("OUT_RUNNING", OUT_RUNNING),
        ("OUT_COMPLETED", OUT_COMPLETED),
        ("OUT_NON_FINITE", OUT_NON_FINITE),
        ("OUT_PIVOT", OUT_PIVOT),
        ("OUT_PIVOT_OBSERVER", OUT_PIVOT_OBSERVER),
        ("OUT_RUNAWAY_JOINT", OUT_RUNAWAY_JOINT),
        ("OUT_RUNAWAY_DEFL", OUT_RUNAWAY_DEFL),
        ("OUT_TOO_MANY_STEPS", OUT_TOO_MANY_STEPS),
        ("RIGID_SLOT", RIGID_SLOT as u32),
        ("P_G", P_G as u32),
        ("P_T_F", P_T_F as u32),
        ("P_T_END", P_T_END as u32),
        ("P_SETTLE_BAND", P_SETTLE_BAND as u32),
        ("P_TRAJ_T_F", P_TRAJ_T_F as u32),
        ("P_REST_TIP", P_REST_TIP as u32),
        ("P_KF", P_KF as u32),
        ("P_FRICTION", P_FRICTION as u32),
        ("P_KP", P_KP as u32),
        ("P_KD", P_KD as u32),
        ("P_Q_START", P_Q_START as u32),
        ("P_Q_END", P_Q_END as u32),
        ("P_VM", P_VM as u32),
        ("P_ACCEL", P_ACCEL as u32),
        ("P_T_ACC", P_T_ACC as u32),
        ("P_TF_J", P_TF_J as u32),
        ("P_PAPER_REF", P_PAPER_REF as u32),
        ("P_LENGTH", P_LENGTH as u32),
        ("P_X0", P_X0 as u32),
        ("P_SEG_T0", P_SEG_T0 as u32),
        ("P_SEG_H", P_SEG_H as u32),
        ("P_SEG_T1", P_SEG_T1 as u32),
        ("P_LEN", P_LEN as u32),
        ("S_Y", S_Y as u32),
        ("S_YC", S_YC as u32),
        ("S_K1", S_K1 as u32),
        ("S_ERR_MAX", S_ERR_MAX as u32),
        ("S_PAPER_ERR", S_PAPER_ERR as u32),
        ("S_DEFL_MAX", S_DEFL_MAX as u32),
        ("S_TAU_PEAK", S_TAU_PEAK as u32),
        ("S_TAU_SQ", S_TAU_SQ as u32),
        ("S_TAU_SQ_C", S_TAU_SQ_C as u32),
        ("S_STRESS_MAX", S_STRESS_MAX as u32),
        ("S_PREV_TAU", S_PREV_TAU as u32),
        ("S_PREV_QD", S_PREV_QD as u32),
        ("S_TAU_LEFT", S_TAU_LEFT as u32),
        ("S_TIP_ERR_MAX", S_TIP_ERR_MAX as u32),
        ("S_TIP_ERR_TF", S_TIP_ERR_TF as u32),
        ("S_RESIDUAL", S_RESIDUAL as u32),
        ("S_RESIDUAL_RIGID", S_RESIDUAL_RIGID as u32),
        ("S_LAST_OUT", S_LAST_OUT as u32),
        ("S_WORK_NET", S_WORK_NET as u32),
        ("S_WORK_NET_C", S_WORK_NET_C as u32),
        ("S_WORK_POS", S_WORK_POS as u32),
        ("S_WORK_POS_C", S_WORK_POS_C as u32),
        ("S_PREV_T", S_PREV_T as u32),
        ("S_FAIL_T", S_FAIL_T as u32),
        ("S_FAIL_VALUE", S_FAIL_VALUE as u32),
        ("S_ACC", S_ACC as u32),
        ("S_YTMP", S_YTMP as u32),
        ("S_LEN", S_LEN as u32),
        ("I_STATUS", I_STATUS as u32),
        ("I_SEG", I_SEG as u32),
        ("I_STEP_IN_SEG", I_STEP_IN_SEG as u32),
        ("I_STEPS", I_STEPS as u32),
        ("I_FAIL_INDEX", I_FAIL_INDEX as u32),
        ("I_OBSERVED", I_OBSERVED as u32),
        ("I_HAS_LAST_OUT", I_HAS_LAST_OUT as u32),
        ("I_HAS_TF", I_HAS_TF as u32),
        ("I_STARTED", I_STARTED as u32),
        ("I_SUB", I_SUB as u32),
        ("I_CANARY", I_CANARY as u32),
        ("I_LEN", I_LEN as u32),
        ("S_PER_JOINT_FIELDS", S_PER_JOINT_FIELDS as u32),
        ("H_N_SEGMENTS", H_N_SEGMENTS as u32),
        ("H_TF_SEGMENT", H_TF_SEGMENT as u32),
        ("H_MAX_STEPS", H_MAX_STEPS as u32),
        ("H_TABLE_BASE", H_TABLE_BASE as u32),
        ("H_SEG_STEPS", H_SEG_STEPS as u32),
        ("H_SEG_PIECE", H_SEG_PIECE as u32),
        ("CHOLESKY_UNROLL_MAX", CHOLESKY_UNROLL_MAX as u32),
        ("L_LENGTH", L_LENGTH as u32),
        ("L_TIP_MASS", L_TIP_MASS as u32),
        ("L_TIP_INERTIA", L_TIP_INERTIA as u32),
        ("L_HUB_INERTIA", L_HUB_INERTIA as u32),
        ("L_DAMPING_BETA", L_DAMPING_BETA as u32),
        ("L_STRESS_SCALE", L_STRESS_SCALE as u32),
        ("L_HEAD", L_HEAD as u32),
        ("INV_HEAD", INV_HEAD as u32),
        ("EX_GAUSS", EX_GAUSS as u32),
        ("EX_H", EX_H as u32),
        ("EX_RHO_H", EX_RHO_H as u32),
        ("EX_W", EX_W as u32),
        ("EX_A", EX_A as u32),
        ("EX_ROWS", EX_ROWS as u32),
    ];
    let mut s =
        String::from("// Generated by src/backend/packed.rs (wgsl_prelude): do not edit.\n");
    for (name, v) in u {
        s.push_str(&format!("const {name}: u32 = {v}u;\n"));
    }
    s.push_str(&format!(
        "const RUNAWAY_JOINT_ERROR: f32 = {RUNAWAY_JOINT_ERROR:?};\n"
    ));
    // Pipeline-overridable: lavapipe runs a workgroup on one CPU thread, so small batches
    // there want small workgroups.
    s.push_str(&format!(
        "override WORKGROUP_SIZE: u32 = {WORKGROUP_SIZE}u;\n"
    ));
    s
}
