//! The CPU twin of `shaders/arm_rk4.wgsl`: the kernel's time loop written in Rust, function for
//! function, reading only the packed job. It knows the packed layout; it knows nothing of wgpu.
//!
//! It is generic over the float type: in f64 it must reproduce the trusted CPU path
//! (`Scenario::simulate`) to rounding, which proves the packing and the algorithm; in f32 it
//! is what the GPU computes, up to the compiler's contraction of `a * b + c` into FMAs.
//! Every function below has a WGSL counterpart of the same name; each says so.
//!
//! Differences from the CPU path, all below the f64 rounding level: the state update is
//! summed with Kahan compensation; step times inside a merged run of equal intervals are
//! `t0 + i h` rather than counted from each sample stop; the trajectory piece of a step is
//! packed (no one-ulp shift of the last stage's time); tip errors use `sqrt(dx^2 + dy^2)`.

// Loops copy element by element on purpose: they read like their WGSL twins.
#![allow(clippy::manual_memcpy)]

use super::packed::*;
use crate::metrics::Metrics;
use crate::simulate::{ModelRun, Outcome, RunStats};

/// The float type the twin runs in: f64 (checked against the CPU path) or f32 (the GPU's).
pub trait Real:
    Copy
    + PartialOrd
    + std::fmt::Debug
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
{
    fn of(v: f64) -> Self;
    fn to_f64(self) -> f64;
    /// The shortest decimal that reads back as `self`, as f64 (0.008_f32 gives 0.008).
    fn to_f64_short(self) -> f64;
    /// `(sin, cos)`: exact to rounding in f64, the kernel's own polynomial in f32.
    fn sin_cos(self) -> (Self, Self);
    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    fn max(self, other: Self) -> Self;
    fn is_finite(self) -> bool;
}

macro_rules! impl_real {
    ($t:ty, $sin_cos:expr) => {
        impl Real for $t {
            #[inline]
            fn of(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            fn to_f64_short(self) -> f64 {
                self.to_string().parse().unwrap_or(self as f64)
            }
            #[inline]
            fn sin_cos(self) -> (Self, Self) {
                $sin_cos(self)
            }
            #[inline]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline]
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
        }
    };
}
impl_real!(f32, sin_cos_f32);
impl_real!(f64, f64::sin_cos);

// GPU twin: shaders/arm_rk4.wgsl fn sin_cos must change together
/// `(sin v, cos v)` in f32 to a few ulp on any device: Vulkan allows a native `sin`/`cos` an
/// absolute error of 2^-11, so the kernel brings its own. Cody-Waite reduction by pi/2 (three
/// parts), Cephes' minimax polynomials on [-pi/4, pi/4].
pub fn sin_cos_f32(v: f32) -> (f32, f32) {
    // The kernel's literals, rounded to f32 as WGSL rounds them (via f64).
    const TWO_OVER_PI: f32 = std::f64::consts::FRAC_2_PI as f32;
    const PIO2_1: f32 = 1.570_312_5_f64 as f32;
    const PIO2_2: f32 = 4.837_512_969_970_703e-4_f64 as f32;
    const PIO2_3: f32 = 7.549_789_954_891_882e-8_f64 as f32;
    const S1: f32 = -1.666_665_461_1e-1_f64 as f32;
    const S2: f32 = 8.332_160_873_6e-3_f64 as f32;
    const S3: f32 = -1.951_529_589_1e-4_f64 as f32;
    const C1: f32 = 4.166_664_568_298_827e-2_f64 as f32;
    const C2: f32 = -1.388_731_625_493_765e-3_f64 as f32;
    const C3: f32 = 2.443_315_711_809_948e-5_f64 as f32;
    let kq = (v * TWO_OVER_PI).round_ties_even();
    let mut r = v - kq * PIO2_1;
    r -= kq * PIO2_2;
    r -= kq * PIO2_3;
    let z = r * r;
    let sr = r + r * z * (S1 + z * (S2 + z * S3));
    let cr = 1.0 - 0.5 * z + z * z * (C1 + z * (C2 + z * C3));
    match (kq as i32) & 3 {
        0 => (sr, cr),
        1 => (cr, -sr),
        2 => (-sr, -cr),
        _ => (-cr, sr),
    }
}

/// The persisted state of one simulation, what the kernel keeps in its state buffers between
/// time chunks (flattened with the `S_*` and `I_*` offsets).
#[derive(Debug, Clone, PartialEq)]
pub struct SimState<F> {
    pub r: Vec<F>,
    pub i: Vec<u32>,
}

impl<F: Real> Default for SimState<F> {
    fn default() -> Self {
        SimState {
            r: vec![F::of(0.0); S_LEN],
            i: vec![0; I_LEN],
        }
    }
}

/// The packed job as the twin reads it: header, params and tables in `F`.
pub struct Job<'a, F> {
    pub h: &'a JobHeader,
    pub p: &'a [F],
    pub t: &'a [F],
}

impl<F: Real> Job<'_, F> {
    #[inline]
    fn par(&self, k: usize) -> F {
        self.p[self.h.params_base as usize + k]
    }
    #[inline]
    fn tab(&self, k: usize) -> F {
        self.t[k]
    }
}

/// Per-invocation scratch: the kernel's `var<private>` arrays.
struct Scratch<F> {
    m: [F; MAX_DOF * MAX_DOF],
    bias: [F; MAX_DOF],
    forces: [F; MAX_DOF],
    x: [F; MAX_DOF],
    xd: [F; MAX_DOF],
    xdd: [F; MAX_DOF],
    jx: [F; MAX_DOF],
    jy: [F; MAX_DOF],
    jox: [F; MAX_DOF],
    joy: [F; MAX_DOF],
    a_phi: [F; MAX_DOF],
    se: [F; MAX_DOF],
    q_ref: [F; MAX_JOINTS],
    qd_ref: [F; MAX_JOINTS],
    qdd_ref: [F; MAX_JOINTS],
    tau: [F; MAX_JOINTS],
    defl: [F; MAX_JOINTS],
    stress: [F; MAX_JOINTS],
    tip: [F; 2],
    tip_ref: [F; 2],
    y: [F; MAX_STATE],
    yc: [F; MAX_STATE],
    k1: [F; MAX_STATE],
    k: [F; MAX_STATE],
    acc: [F; MAX_STATE],
    ytmp: [F; MAX_STATE],
    // per-job reals of the stage loop, read once per dispatch (load_params)
    pj_g: F,
    pj_traj_t_f: F,
    pj_settle_band: F,
    pj_rest_tip: [F; 2],
    pj_q0: [F; MAX_JOINTS],
    pj_q1: [F; MAX_JOINTS],
    pj_accel: [F; MAX_JOINTS],
    pj_vm: [F; MAX_JOINTS],
    pj_t_acc: [F; MAX_JOINTS],
    pj_tf_j: [F; MAX_JOINTS],
    pj_kf: [F; MAX_JOINTS],
    pj_friction: [F; MAX_JOINTS],
    pj_kp: [F; MAX_JOINTS],
    pj_kd: [F; MAX_JOINTS],
    pj_length: [F; MAX_JOINTS],
    // a compiled link's scratch (cl_link, cl_tensor), as in the kernel
    gx: [F; MAX_DOF],
    gy: [F; MAX_DOF],
    cl_se: [F; MAX_DOF],
    cl_sed: [F; MAX_DOF],
    cl_sxe: [F; MAX_DOF],
    cl_sxed: [F; MAX_DOF],
    cl_nne: [F; MAX_DOF],
    cl_nned: [F; MAX_DOF],
    cl_vt: [F; MAX_DOF],
    cl_uv: [F; MAX_DOF],
    cl_wv: [F; MAX_DOF],
    cl_un: [F; MAX_DOF],
    cl_vjedved: [F; MAX_DOF],
    cl_wdv: [F; MAX_DOF],
    cl_njved: [F; MAX_DOF],
    cl_vv: Vec<F>,
    cl_qee: Vec<F>,
    cl_qe: Vec<F>,
    cl_u2: F,
    cl_uved: F,
    cl_wedved: F,
    // an exact link's scratch (ex_link): per Gauss point of the element (cos, sin) theta and
    // theta_dot; the local Jacobian of the element's start and of the current point
    ex_c: [F; EX_GAUSS],
    ex_s: [F; EX_GAUSS],
    ex_td: [F; EX_GAUSS],
    ex_jbx: [F; MAX_DOF],
    ex_jby: [F; MAX_DOF],
    ex_jx: [F; MAX_DOF],
    ex_jy: [F; MAX_DOF],
    // carried from one link to the next by mb_link, cl_link and td_link (the kernel's privates)
    mb_acox: F,
    mb_acoy: F,
    mb_phi: F,
    mb_phid: F,
    mb_c: F,
    mb_sn: F,
    td_ox: F,
    td_oy: F,
    td_phi: F,
}

impl<F: Real> Scratch<F> {
    fn new() -> Self {
        let z = F::of(0.0);
        Scratch {
            m: [z; MAX_DOF * MAX_DOF],
            bias: [z; MAX_DOF],
            forces: [z; MAX_DOF],
            x: [z; MAX_DOF],
            xd: [z; MAX_DOF],
            xdd: [z; MAX_DOF],
            jx: [z; MAX_DOF],
            jy: [z; MAX_DOF],
            jox: [z; MAX_DOF],
            joy: [z; MAX_DOF],
            a_phi: [z; MAX_DOF],
            se: [z; MAX_DOF],
            q_ref: [z; MAX_JOINTS],
            qd_ref: [z; MAX_JOINTS],
            qdd_ref: [z; MAX_JOINTS],
            tau: [z; MAX_JOINTS],
            defl: [z; MAX_JOINTS],
            stress: [z; MAX_JOINTS],
            tip: [z; 2],
            tip_ref: [z; 2],
            y: [z; MAX_STATE],
            yc: [z; MAX_STATE],
            k1: [z; MAX_STATE],
            k: [z; MAX_STATE],
            acc: [z; MAX_STATE],
            ytmp: [z; MAX_STATE],
            pj_g: z,
            pj_traj_t_f: z,
            pj_settle_band: z,
            pj_rest_tip: [z; 2],
            pj_q0: [z; MAX_JOINTS],
            pj_q1: [z; MAX_JOINTS],
            pj_accel: [z; MAX_JOINTS],
            pj_vm: [z; MAX_JOINTS],
            pj_t_acc: [z; MAX_JOINTS],
            pj_tf_j: [z; MAX_JOINTS],
            pj_kf: [z; MAX_JOINTS],
            pj_friction: [z; MAX_JOINTS],
            pj_kp: [z; MAX_JOINTS],
            pj_kd: [z; MAX_JOINTS],
            pj_length: [z; MAX_JOINTS],
            gx: [z; MAX_DOF],
            gy: [z; MAX_DOF],
            cl_se: [z; MAX_DOF],
            cl_sed: [z; MAX_DOF],
            cl_sxe: [z; MAX_DOF],
            cl_sxed: [z; MAX_DOF],
            cl_nne: [z; MAX_DOF],
            cl_nned: [z; MAX_DOF],
            cl_vt: [z; MAX_DOF],
            cl_uv: [z; MAX_DOF],
            cl_wv: [z; MAX_DOF],
            cl_un: [z; MAX_DOF],
            cl_vjedved: [z; MAX_DOF],
            cl_wdv: [z; MAX_DOF],
            cl_njved: [z; MAX_DOF],
            cl_vv: vec![z; MAX_DOF * MAX_DOF],
            cl_qee: vec![z; MAX_DOF * MAX_DOF],
            cl_qe: vec![z; MAX_DOF * MAX_DOF * MAX_DOF],
            cl_u2: z,
            cl_uved: z,
            cl_wedved: z,
            ex_c: [z; EX_GAUSS],
            ex_s: [z; EX_GAUSS],
            ex_td: [z; EX_GAUSS],
            ex_jbx: [z; MAX_DOF],
            ex_jby: [z; MAX_DOF],
            ex_jx: [z; MAX_DOF],
            ex_jy: [z; MAX_DOF],
            mb_acox: z,
            mb_acoy: z,
            mb_phi: z,
            mb_phid: z,
            mb_c: z,
            mb_sn: z,
            td_ox: z,
            td_oy: z,
            td_phi: z,
        }
    }
}

/// Which chain an equation-of-motion function works on.
#[derive(Clone, Copy, PartialEq)]
enum Which {
    Model,
    Rigid,
}

/// Length of the RK4 state: `[x, xd]`, or `[e, ed]` in prescribed mode.
fn state_len(h: &JobHeader) -> usize {
    if h.mode == MODE_PRESCRIBED {
        2 * (h.ndof - h.n_joints) as usize
    } else {
        2 * h.ndof as usize
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn traj_eval must change together
/// Reference `q_ref, qd_ref, qdd_ref` at `t` on the pieces `piece` (3 bits per joint), as
/// `Trajectory::eval` computes them.
fn traj_eval<F: Real>(job: &Job<F>, s: &mut Scratch<F>, t: F, piece: u32) {
    let nq = job.h.n_joints as usize;
    let half = F::of(0.5);
    for j in 0..nq {
        let code = (piece >> (PIECE_BITS * j as u32)) & 7;
        let q0 = s.pj_q0[j];
        let q1 = s.pj_q1[j];
        let a = s.pj_accel[j];
        let vm = s.pj_vm[j];
        let (q, qd, qdd) = if code == PIECE_ACCEL {
            (q0 + half * a * t * t, a * t, a)
        } else if code == PIECE_CRUISE {
            (q0 + vm * (t - half * s.pj_t_acc[j]), vm, F::of(0.0))
        } else if code == PIECE_DECEL {
            let remaining = s.pj_tf_j[j] - t;
            (q1 - half * a * remaining * remaining, a * remaining, -a)
        } else if code == PIECE_HOLD {
            (q1, F::of(0.0), F::of(0.0))
        } else if code == PIECE_POLY {
            let tf = s.pj_traj_t_f;
            let mut u = t / tf;
            if u < F::of(0.0) {
                u = F::of(0.0);
            }
            if u > F::of(1.0) {
                u = F::of(1.0);
            }
            let shape = u * u * u * (F::of(10.0) + u * (F::of(-15.0) + F::of(6.0) * u));
            let shape_d = u * u * (F::of(30.0) + u * (F::of(-60.0) + F::of(30.0) * u)) / tf;
            let shape_dd = u * (F::of(60.0) + u * (F::of(-180.0) + F::of(120.0) * u)) / (tf * tf);
            let dq = q1 - q0;
            let q = if u >= F::of(1.0) { q1 } else { q0 + dq * shape };
            (q, dq * shape_d, dq * shape_dd)
        } else {
            (q0, F::of(0.0), F::of(0.0))
        };
        s.q_ref[j] = q;
        s.qd_ref[j] = qd;
        s.qdd_ref[j] = qdd;
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn point_kinematics must change together
/// Jacobian rows of the mass point at table offset `pt` into `jx`, `jy` and its
/// velocity-product acceleration, returned (`chain.rs` fn `point_kinematics`).
#[allow(clippy::too_many_arguments)]
fn point_kinematics<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    ndof: usize,
    pt: usize,
    dim: usize,
    e_off: usize,
    fs: bool,
    c: F,
    sn: F,
    phid: F,
    acox: F,
    acoy: F,
) -> (F, F) {
    let z = F::of(0.0);
    let w_row = pt + 2;
    let s_mat = w_row + dim;
    // local_position: w = N e, u = -1/2 e'Se (leaves S e in se)
    let mut w = z;
    for a in 0..dim {
        w += job.tab(w_row + a) * coord(s, which, e_off + a);
    }
    let mut u = z;
    if fs {
        for a in 0..dim {
            let mut r = z;
            for b in 0..dim {
                r += job.tab(s_mat + a * dim + b) * coord(s, which, e_off + b);
            }
            s.se[a] = r;
            u -= F::of(0.5) * coord(s, which, e_off + a) * r;
        }
    }
    let (px, py) = (job.tab(pt) + u, w);
    let (mut pdx, mut pddx) = (z, z);
    let mut pdy = z;
    for a in 0..dim {
        pdy += job.tab(w_row + a) * vel(s, which, e_off + a);
    }
    if fs {
        for a in 0..dim {
            pdx -= s.se[a] * vel(s, which, e_off + a);
            let mut r = z;
            for b in 0..dim {
                r += job.tab(s_mat + a * dim + b) * vel(s, which, e_off + b);
            }
            pddx -= vel(s, which, e_off + a) * r;
        }
    }
    let (rpx, rpy) = (c * px - sn * py, sn * px + c * py);
    let (rpdx, rpdy) = (c * pdx - sn * pdy, sn * pdx + c * pdy);
    for k in 0..ndof {
        s.jx[k] = s.jox[k] - rpy * s.a_phi[k];
        s.jy[k] = s.joy[k] + rpx * s.a_phi[k];
    }
    for a in 0..dim {
        let dpx = if fs { -s.se[a] } else { z };
        let dpy = job.tab(w_row + a);
        s.jx[e_off + a] += c * dpx - sn * dpy;
        s.jy[e_off + a] += sn * dpx + c * dpy;
    }
    let two = F::of(2.0);
    let ax = acox - phid * phid * rpx - two * phid * rpdy + c * pddx;
    let ay = acoy - phid * phid * rpy + two * phid * rpdx + sn * pddx;
    (ax, ay)
}

/// Coordinate `k` of the chain being assembled (the model's `x`, or the rigid `q_ref`).
#[inline]
fn coord<F: Real>(s: &Scratch<F>, which: Which, k: usize) -> F {
    match which {
        Which::Model => s.x[k],
        Which::Rigid => s.q_ref[k],
    }
}

#[inline]
fn vel<F: Real>(s: &Scratch<F>, which: Which, k: usize) -> F {
    match which {
        Which::Model => s.xd[k],
        Which::Rigid => s.qd_ref[k],
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn accumulate must change together
/// `M += dm J^T J`, `bias += dm J^T f` on the active columns `0..=i` and `nq..e_end`
/// (ascending, so the upper triangle is `(a, b)` with `a <= b`). The triangle is a square
/// loop with a guard, as in the kernel, where constant trip counts unroll.
#[allow(clippy::too_many_arguments)]
fn accumulate<F: Real>(
    s: &mut Scratch<F>,
    ndof: usize,
    i: usize,
    nq: usize,
    e_end: usize,
    dm: F,
    fx: F,
    fy: F,
) {
    let z = F::of(0.0);
    let n_active = i + 1 + e_end - nq;
    for ia in 0..n_active {
        let a = active_column(ia, i, nq);
        let (xa, ya) = (dm * s.jx[a], dm * s.jy[a]);
        s.bias[a] += xa * fx + ya * fy;
        if xa != z || ya != z {
            for ib in 0..n_active {
                if ib >= ia {
                    let b = active_column(ib, i, nq);
                    s.m[a + b * ndof] += xa * s.jx[b] + ya * s.jy[b];
                }
            }
        }
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn active_column must change together
/// The `ia`-th active column of link `i`: joints `0..=i`, then elastic `nq..`.
#[inline]
fn active_column(ia: usize, i: usize, nq: usize) -> usize {
    if ia <= i {
        ia
    } else {
        nq + (ia - i - 1)
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn add_rotary must change together
fn add_rotary<F: Real>(
    s: &mut Scratch<F>,
    ndof: usize,
    i: usize,
    nq: usize,
    e_end: usize,
    inertia: F,
) {
    let n_active = i + 1 + e_end - nq;
    for ia in 0..n_active {
        let a = active_column(ia, i, nq);
        let va = inertia * s.a_phi[a];
        if va != F::of(0.0) {
            for ib in 0..n_active {
                if ib >= ia {
                    let b = active_column(ib, i, nq);
                    s.m[a + b * ndof] += va * s.a_phi[b];
                }
            }
        }
    }
}

/// The per-link arguments the kernel's generated `links_*` functions pass as literals:
/// `(table offset in the arm's tables, dim, e_off, n_points)` of header slot `slot`.
fn link_args(h: &JobHeader, slot: usize) -> (usize, usize, usize, usize) {
    (
        h.link_base[slot] as usize,
        h.link_dim[slot] as usize,
        h.link_e_off[slot] as usize,
        h.link_points[slot] as usize,
    )
}

// GPU twin: shaders/arm_rk4.wgsl fn mb_link_begin must change together
/// Link `i` of the chain into `M` and the bias (`chain.rs` fn `mass_and_bias`, one link), in
/// three parts: the joint and hub here, each mass point ([`mb_point`]), the tip
/// ([`mb_link_end`]), called per link as the kernel's generated `links_mb_*` do.
#[allow(clippy::too_many_arguments)]
fn mb_link_begin<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    ndof: usize,
    i: usize,
    base_off: usize,
    dim: usize,
    e_off: usize,
) {
    let base = job.h.table_base as usize + base_off;
    s.mb_phi += coord(s, which, i);
    s.mb_phid += vel(s, which, i);
    s.a_phi[i] = F::of(1.0);
    let (sn, c) = s.mb_phi.sin_cos();
    s.mb_sn = sn;
    s.mb_c = c;
    let hub = job.tab(base + L_HUB_INERTIA);
    if hub > F::of(0.0) {
        add_rotary(s, ndof, i, job.h.n_joints as usize, e_off + dim, hub);
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn mb_point must change together
/// The mass point at table offset `pt_off` (relative to the arm's tables).
#[allow(clippy::too_many_arguments)]
fn mb_point<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    ndof: usize,
    i: usize,
    pt_off: usize,
    dim: usize,
    e_off: usize,
) {
    let pt = job.h.table_base as usize + pt_off;
    let fs = job.h.foreshortening != 0 && dim > 0;
    let (c, sn, phid, acox, acoy) = (s.mb_c, s.mb_sn, s.mb_phid, s.mb_acox, s.mb_acoy);
    let (ax, ay) = point_kinematics(
        job, s, which, ndof, pt, dim, e_off, fs, c, sn, phid, acox, acoy,
    );
    let nq = job.h.n_joints as usize;
    accumulate(
        s,
        ndof,
        i,
        nq,
        e_off + dim,
        job.tab(pt + 1),
        ax,
        ay + s.pj_g,
    );
}

// GPU twin: shaders/arm_rk4.wgsl fn link_record must change together
fn link_record<F: Real>(job: &Job<F>, dim: usize) -> usize {
    super::packed::link_record(dim, job.h.foreshortening != 0)
}

// GPU twin: shaders/arm_rk4.wgsl fn mb_points must change together
#[allow(clippy::too_many_arguments)]
fn mb_points<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    ndof: usize,
    i: usize,
    base_off: usize,
    dim: usize,
    e_off: usize,
    n_points: usize,
) {
    let rec = link_record(job, dim);
    for p in 0..n_points {
        mb_point(
            job,
            s,
            which,
            ndof,
            i,
            base_off + L_HEAD + p * rec,
            dim,
            e_off,
        );
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn mb_link_end must change together
#[allow(clippy::too_many_arguments)]
fn mb_link_end<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    ndof: usize,
    i: usize,
    base_off: usize,
    dim: usize,
    e_off: usize,
    n_points: usize,
) {
    let base = job.h.table_base as usize + base_off;
    let fs = job.h.foreshortening != 0 && dim > 0;
    let rec = link_record(job, dim);
    let tip = base + L_HEAD + n_points * rec;
    let (c, sn, phid, acox, acoy) = (s.mb_c, s.mb_sn, s.mb_phid, s.mb_acox, s.mb_acoy);
    let (ax, ay) = point_kinematics(
        job, s, which, ndof, tip, dim, e_off, fs, c, sn, phid, acox, acoy,
    );
    mb_link_tip(job, s, which, ndof, i, base, dim, e_off, tip + rec, ax, ay);
}

// GPU twin: shaders/arm_rk4.wgsl fn mb_link_tip must change together
/// The end of link `i` once its tip's acceleration `(ax, ay)` is known ([`mb_link_end`],
/// [`ex_link`]): the tip mass, the origin of the next link (`a_c` and the Jacobian), its frame
/// (the tip slope, from the row at `row`) and the tip inertia.
#[allow(clippy::too_many_arguments)]
fn mb_link_tip<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    ndof: usize,
    i: usize,
    base: usize,
    dim: usize,
    e_off: usize,
    row: usize,
    ax: F,
    ay: F,
) {
    let z = F::of(0.0);
    let nq = job.h.n_joints as usize;
    // Elastic coordinates are contiguous from nq, and a rigid link's e_off is where the
    // elastic coordinates of the links before it end.
    let e_end = e_off + dim;
    let tip_mass = job.tab(base + L_TIP_MASS);
    if tip_mass > z {
        accumulate(s, ndof, i, nq, e_end, tip_mass, ax, ay + s.pj_g);
    }
    s.mb_acox = ax;
    s.mb_acoy = ay;
    for ia in 0..(i + 1 + e_end - nq) {
        let k = active_column(ia, i, nq);
        s.jox[k] = s.jx[k];
        s.joy[k] = s.jy[k];
    }
    if dim > 0 {
        let (mut slope, mut sloped) = (z, z);
        for k in 0..dim {
            let r = job.tab(row + k);
            slope += r * coord(s, which, e_off + k);
            sloped += r * vel(s, which, e_off + k);
            s.a_phi[e_off + k] = r;
        }
        s.mb_phi += slope;
        s.mb_phid += sloped;
    }
    let tip_inertia = job.tab(base + L_TIP_INERTIA);
    if tip_inertia > z {
        add_rotary(s, ndof, i, nq, e_end, tip_inertia);
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn ex_integrand must change together
/// Add `k` times the integrands of position `(cos, sin)`, velocity `(-sin, cos) theta_dot`
/// and velocity-product acceleration `-(cos, sin) theta_dot^2` to `pva` = `[p, v, a]`
/// (`exact.rs` fn `add_integrand`).
#[inline]
fn ex_integrand<F: Real>(k: F, c: F, sn: F, td: F, pva: &mut [F; 6]) {
    pva[0] += k * c;
    pva[1] += k * sn;
    pva[2] -= k * sn * td;
    pva[3] += k * c * td;
    let t2 = k * td * td;
    pva[4] -= c * t2;
    pva[5] -= sn * t2;
}

// GPU twin: shaders/arm_rk4.wgsl fn ex_compose must change together
/// Jacobian rows (into `jx`, `jy`) and `a_c` of a point of an exact link given in the link's
/// base frame by `pva` and the local Jacobian `ex_jx`, `ex_jy` (`chain.rs` fn
/// `Frame::compose`).
fn ex_compose<F: Real>(
    s: &mut Scratch<F>,
    ndof: usize,
    dim: usize,
    e_off: usize,
    pva: &[F; 6],
) -> (F, F) {
    let (c, sn) = (s.mb_c, s.mb_sn);
    let (rpx, rpy) = (c * pva[0] - sn * pva[1], sn * pva[0] + c * pva[1]);
    let (rvx, rvy) = (c * pva[2] - sn * pva[3], sn * pva[2] + c * pva[3]);
    for k in 0..ndof {
        s.jx[k] = s.jox[k] - rpy * s.a_phi[k];
        s.jy[k] = s.joy[k] + rpx * s.a_phi[k];
    }
    for a in 0..dim {
        let (dx, dy) = (s.ex_jx[a], s.ex_jy[a]);
        s.jx[e_off + a] += c * dx - sn * dy;
        s.jy[e_off + a] += sn * dx + c * dy;
    }
    let phid = s.mb_phid;
    let two = F::of(2.0);
    let ax = s.mb_acox - phid * phid * rpx - two * phid * rvy + c * pva[4] - sn * pva[5];
    let ay = s.mb_acoy - phid * phid * rpy + two * phid * rvx + sn * pva[4] + c * pva[5];
    (ax, ay)
}

// GPU twin: shaders/arm_rk4.wgsl fn ex_link must change together
/// An exact link's Gauss points and tip into `M` and the bias, after [`mb_link_begin`]
/// (`exact.rs` fn `visit` composed by `chain.rs` fn `assemble`), then what
/// [`mb_link_end`] does after the tip: the next link's origin and frame, the tip inertia.
/// `ex_off` is the link's exact block (`EX_*`), `n_el` its elements.
#[allow(clippy::too_many_arguments)]
fn ex_link<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    ndof: usize,
    i: usize,
    base_off: usize,
    ex_off: usize,
    dim: usize,
    e_off: usize,
    n_el: usize,
) {
    let z = F::of(0.0);
    let nq = job.h.n_joints as usize;
    let base = job.h.table_base as usize + base_off;
    let ex = job.h.table_base as usize + ex_off;
    let g = s.pj_g;
    let e_end = e_off + dim;
    let hh = job.tab(ex + EX_H);
    let rho_h = job.tab(ex + EX_RHO_H);
    for a in 0..dim {
        s.ex_jbx[a] = z;
        s.ex_jby[a] = z;
    }
    // [p, v, a] of the element's start
    let mut b = [z; 6];
    for el in 0..n_el {
        let rows = ex + EX_ROWS + el * EX_GAUSS * dim;
        for q in 0..EX_GAUSS {
            let (mut th, mut thd) = (z, z);
            for a in 0..dim {
                let r = job.tab(rows + q * dim + a);
                th += r * coord(s, which, e_off + a);
                thd += r * vel(s, which, e_off + a);
            }
            let (sq, cq) = th.sin_cos();
            s.ex_c[q] = cq;
            s.ex_s[q] = sq;
            s.ex_td[q] = thd;
        }
        for p in 0..EX_GAUSS {
            let mut pva = b;
            for a in 0..dim {
                s.ex_jx[a] = s.ex_jbx[a];
                s.ex_jy[a] = s.ex_jby[a];
            }
            for q in 0..EX_GAUSS {
                let k = hh * job.tab(ex + EX_A + p * EX_GAUSS + q);
                ex_integrand(k, s.ex_c[q], s.ex_s[q], s.ex_td[q], &mut pva);
                let (kx, ky) = (-k * s.ex_s[q], k * s.ex_c[q]);
                for a in 0..dim {
                    let r = job.tab(rows + q * dim + a);
                    s.ex_jx[a] += kx * r;
                    s.ex_jy[a] += ky * r;
                }
            }
            let (ax, ay) = ex_compose(s, ndof, dim, e_off, &pva);
            let dm = rho_h * job.tab(ex + EX_W + p);
            accumulate(s, ndof, i, nq, e_end, dm, ax, ay + g);
        }
        for q in 0..EX_GAUSS {
            let k = hh * job.tab(ex + EX_W + q);
            ex_integrand(k, s.ex_c[q], s.ex_s[q], s.ex_td[q], &mut b);
            let (kx, ky) = (-k * s.ex_s[q], k * s.ex_c[q]);
            for a in 0..dim {
                let r = job.tab(rows + q * dim + a);
                s.ex_jbx[a] += kx * r;
                s.ex_jby[a] += ky * r;
            }
        }
    }
    // The tip: its point mass, and the origin of the next link (carry J and a_c).
    for a in 0..dim {
        s.ex_jx[a] = s.ex_jbx[a];
        s.ex_jy[a] = s.ex_jby[a];
    }
    let (ax, ay) = ex_compose(s, ndof, dim, e_off, &b);
    // The tip slope theta(L) is the tip-slope row after the (only) tip record.
    let row = base + L_HEAD + link_record(job, dim);
    mb_link_tip(job, s, which, ndof, i, base, dim, e_off, row, ax, ay);
}

// GPU twin: shaders/arm_rk4.wgsl fn cl_tensor must change together
/// The cubic and quartic terms of a link with foreshortening, contracting `T` (at `t3`) and
/// `Q` (at `q4`) with its coordinates (`compiled.rs` fn `tensor_terms`). Model chain only.
fn cl_tensor<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    t3: usize,
    q4: usize,
    dim: usize,
    e_off: usize,
) {
    let z = F::of(0.0);
    let d = dim;
    let (x, xd) = (s.x, s.xd);
    // qe[a,b,c] = sum_k Q_abck e_k
    for abc in 0..d * d * d {
        let mut r = z;
        for k in 0..d {
            r += job.tab(q4 + abc * d + k) * x[e_off + k];
        }
        s.cl_qe[abc] = r;
    }
    // qee[a,b] = sum_c qe[a,b,c] e_c
    for ab in 0..d * d {
        let mut r = z;
        for c in 0..d {
            r += s.cl_qe[ab * d + c] * x[e_off + c];
        }
        s.cl_qee[ab] = r;
    }
    s.cl_u2 = z;
    s.cl_uved = z;
    for a in 0..d {
        let (mut r, mut rd) = (z, z);
        for b in 0..d {
            r += s.cl_qee[a * d + b] * x[e_off + b];
            rd += s.cl_qee[a * d + b] * xd[e_off + b];
        }
        s.cl_uv[a] = F::of(-0.5) * r;
        s.cl_u2 += F::of(0.25) * x[e_off + a] * r;
        s.cl_uved -= F::of(0.5) * x[e_off + a] * rd;
    }
    // vv_ij = sum_b qe[i,b,j] e_b
    for i in 0..d {
        for j in 0..d {
            let mut r = z;
            for b in 0..d {
                r += s.cl_qe[(i * d + b) * d + j] * x[e_off + b];
            }
            s.cl_vv[i * d + j] = r;
        }
    }
    // vjedved_j = sum_cd qe[c,d,j] ed_c ed_d
    for j in 0..d {
        let mut r = z;
        for c in 0..d {
            let mut rc = z;
            for dd in 0..d {
                rc += s.cl_qe[(c * d + dd) * d + j] * xd[e_off + dd];
            }
            r += xd[e_off + c] * rc;
        }
        s.cl_vjedved[j] = r;
    }
    // wv_j = T(e, j, e), wdv_j = T(ed, j, e), wedved = T(e, ed, ed)
    s.cl_wedved = z;
    for j in 0..d {
        s.cl_wv[j] = z;
        s.cl_wdv[j] = z;
    }
    for a in 0..d {
        for b in 0..d {
            let (mut te, mut ted) = (z, z);
            for c in 0..d {
                let tv = job.tab(t3 + (a * d + b) * d + c);
                te += tv * x[e_off + c];
                ted += tv * xd[e_off + c];
            }
            s.cl_wv[b] += x[e_off + a] * te;
            s.cl_wdv[b] += xd[e_off + a] * te;
            s.cl_wedved += x[e_off + a] * xd[e_off + b] * ted;
        }
    }
    // un_j = -1/2 T(j, e, e), njved_j = T(j, e, ed)
    for j in 0..d {
        let (mut un, mut nj) = (z, z);
        for b in 0..d {
            let (mut te, mut ted) = (z, z);
            for c in 0..d {
                let tv = job.tab(t3 + (j * d + b) * d + c);
                te += tv * x[e_off + c];
                ted += tv * xd[e_off + c];
            }
            un += x[e_off + b] * te;
            nj += x[e_off + b] * ted;
        }
        s.cl_un[j] = F::of(-0.5) * un;
        s.cl_njved[j] = nj;
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn cl_link must change together
/// Link `i` into `M` and the bias from its pre-integrated invariants at table offset
/// `inv_off` (`compiled.rs` fn `link_stage`; the tensor form with foreshortening), and the
/// frame of the next link: in place of [`mb_link_begin`] .. [`mb_link_end`].
#[allow(clippy::too_many_arguments)]
fn cl_link<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    ndof: usize,
    i: usize,
    base_off: usize,
    inv_off: usize,
    dim: usize,
    e_off: usize,
    n_points: usize,
) {
    let z = F::of(0.0);
    let (half, two) = (F::of(0.5), F::of(2.0));
    let nq = job.h.n_joints as usize;
    let d = dim;
    let base = job.h.table_base as usize + base_off;
    let inv = job.h.table_base as usize + inv_off;
    let fs = job.h.foreshortening != 0 && dim > 0;
    let rec = link_record(job, dim);
    let tip = base + L_HEAD + n_points * rec;
    let n1 = inv + INV_HEAD;
    let nx = n1 + d;
    let nn = nx + d;
    let s1 = nn + d * d;
    let sx = s1 + d * d;
    let t3 = sx + d * d;
    let q4 = t3 + d * d * d;
    let lm = job.tab(inv);
    let n_prev = i + 1 + e_off - nq;
    s.mb_phi += coord(s, which, i);
    s.mb_phid += vel(s, which, i);
    let phid = s.mb_phid;
    s.a_phi[i] = F::of(1.0);
    let (sn, c) = s.mb_phi.sin_cos();
    // Origin Jacobian and acceleration in the link frame.
    for ia in 0..n_prev {
        let k = active_column(ia, i, nq);
        s.gx[k] = c * s.jox[k] + sn * s.joy[k];
        s.gy[k] = -sn * s.jox[k] + c * s.joy[k];
    }
    let g = s.pj_g;
    let a0x = c * s.mb_acox + sn * (s.mb_acoy + g);
    let a0y = -sn * s.mb_acox + c * (s.mb_acoy + g);
    // Quadratic terms from the invariants.
    let (mut w1, mut wd1) = (z, z);
    for a in 0..d {
        w1 += job.tab(n1 + a) * coord(s, which, e_off + a);
        wd1 += job.tab(n1 + a) * vel(s, which, e_off + a);
    }
    for a in 0..d {
        let (mut r, mut rd) = (z, z);
        for b in 0..d {
            r += job.tab(nn + a * d + b) * coord(s, which, e_off + b);
            rd += job.tab(nn + a * d + b) * vel(s, which, e_off + b);
        }
        s.cl_nne[a] = r;
        s.cl_nned[a] = rd;
    }
    for a in 0..d {
        let (mut se, mut sed, mut sxe, mut sxed) = (z, z, z, z);
        if fs {
            for b in 0..d {
                se += job.tab(s1 + a * d + b) * coord(s, which, e_off + b);
                sed += job.tab(s1 + a * d + b) * vel(s, which, e_off + b);
                sxe += job.tab(sx + a * d + b) * coord(s, which, e_off + b);
                sxed += job.tab(sx + a * d + b) * vel(s, which, e_off + b);
            }
        }
        s.cl_se[a] = se;
        s.cl_sed[a] = sed;
        s.cl_sxe[a] = sxe;
        s.cl_sxed[a] = sxed;
    }
    if fs {
        cl_tensor(job, s, t3, q4, d, e_off);
    } else {
        for a in 0..d {
            s.cl_uv[a] = z;
            s.cl_wv[a] = z;
            s.cl_un[a] = z;
            s.cl_vjedved[a] = z;
            s.cl_wdv[a] = z;
            s.cl_njved[a] = z;
            for b in 0..d {
                s.cl_vv[a * d + b] = z;
            }
        }
        s.cl_u2 = z;
        s.cl_uved = z;
        s.cl_wedved = z;
    }
    let (mut e_se, mut e_sxe, mut e_nne, mut e_sed) = (z, z, z, z);
    let (mut ed_sed, mut e_sxed, mut e_nned) = (z, z, z);
    for a in 0..d {
        let e = coord(s, which, e_off + a);
        let ed = vel(s, which, e_off + a);
        e_se += e * s.cl_se[a];
        e_sxe += e * s.cl_sxe[a];
        e_nne += e * s.cl_nne[a];
        e_sed += e * s.cl_sed[a];
        ed_sed += ed * s.cl_sed[a];
        e_sxed += e * s.cl_sxed[a];
        e_nned += e * s.cl_nned[a];
    }
    let ubar = -half * e_se;
    let (pbx, pby) = (job.tab(inv + 1) + ubar, w1);
    let ipp = job.tab(inv + 2) - e_sxe + s.cl_u2 + e_nne + job.tab(base + L_HUB_INERTIA);
    let (pdbx, pdby) = (-e_sed, wd1);
    let pddbx = -ed_sed;
    let p_pd = -e_sxed - s.cl_uved + e_nned;
    let ep_pdd = s.cl_wedved;
    // F = int a_c dm in the link frame, H = int (E p).a_c dm.
    let fx = lm * a0x - phid * phid * pbx - two * phid * pdby + pddbx;
    let fy = lm * a0y - phid * phid * pby + two * phid * pdbx;
    let (epx, epy) = (-pby, pbx);
    let h = epx * a0x + epy * a0y + two * phid * p_pd + ep_pdd;
    // Rows and columns that move the frame.
    for ia in 0..n_prev {
        let k = active_column(ia, i, nq);
        let (gxk, gyk, ak) = (s.gx[k], s.gy[k], s.a_phi[k]);
        s.bias[k] += gxk * fx + gyk * fy + ak * h;
        let gpk = gxk * epx + gyk * epy;
        for ib in 0..n_prev {
            if ib >= ia {
                let q = active_column(ib, i, nq);
                let (gxq, gyq, aq) = (s.gx[q], s.gy[q], s.a_phi[q]);
                let gpq = gxq * epx + gyq * epy;
                s.m[k + q * ndof] +=
                    lm * (gxk * gxq + gyk * gyq) + aq * gpk + ak * gpq + ak * aq * ipp;
            }
        }
        for j in 0..d {
            // int P_j dm = (-(S1 e)_j, N1_j); int (E p).P_j = wv + nx + un
            let epp = s.cl_wv[j] + job.tab(nx + j) + s.cl_un[j];
            s.m[k + (e_off + j) * ndof] += -gxk * s.cl_se[j] + gyk * job.tab(n1 + j) + ak * epp;
        }
    }
    // The link's own elastic rows.
    for a in 0..d {
        let row = e_off + a;
        let pp = -s.cl_sxe[a] - s.cl_uv[a] + s.cl_nne[a];
        let pepd = s.cl_wdv[a] - s.cl_njved[a];
        let ppdd = s.cl_vjedved[a];
        s.bias[row] +=
            -s.cl_se[a] * a0x + job.tab(n1 + a) * a0y - phid * phid * pp + two * phid * pepd + ppdd;
        for b in 0..d {
            if b >= a {
                s.m[row + (e_off + b) * ndof] += job.tab(nn + a * d + b) + s.cl_vv[a * d + b];
            }
        }
    }
    // The tip: origin of the next link.
    let (mut ut, mut wt, mut wdt, mut udt, mut uddt) = (z, z, z, z, z);
    for a in 0..d {
        wt += job.tab(tip + 2 + a) * coord(s, which, e_off + a);
        wdt += job.tab(tip + 2 + a) * vel(s, which, e_off + a);
    }
    if fs {
        for a in 0..d {
            let (mut r, mut rd) = (z, z);
            for b in 0..d {
                r += job.tab(tip + 2 + d + a * d + b) * coord(s, which, e_off + b);
                rd += job.tab(tip + 2 + d + a * d + b) * vel(s, which, e_off + b);
            }
            s.cl_vt[a] = r;
            ut -= half * coord(s, which, e_off + a) * r;
            udt -= r * vel(s, which, e_off + a);
            uddt -= vel(s, which, e_off + a) * rd;
        }
    }
    let (px, py) = (job.tab(base + L_LENGTH) + ut, wt);
    let (rpx, rpy) = (c * px - sn * py, sn * px + c * py);
    let (rpdx, rpdy) = (c * udt - sn * wdt, sn * udt + c * wdt);
    for ia in 0..n_prev {
        let k = active_column(ia, i, nq);
        s.jox[k] -= rpy * s.a_phi[k];
        s.joy[k] += rpx * s.a_phi[k];
    }
    for a in 0..d {
        let dpx = if fs { -s.cl_vt[a] } else { z };
        let dpy = job.tab(tip + 2 + a);
        s.jox[e_off + a] = c * dpx - sn * dpy;
        s.joy[e_off + a] = sn * dpx + c * dpy;
    }
    s.mb_acox += -phid * phid * rpx - two * phid * rpdy + c * uddt;
    s.mb_acoy += -phid * phid * rpy + two * phid * rpdx + sn * uddt;
    if d > 0 {
        let (mut slope, mut sloped) = (z, z);
        for a in 0..d {
            let r = job.tab(tip + rec + a);
            slope += r * coord(s, which, e_off + a);
            sloped += r * vel(s, which, e_off + a);
            s.a_phi[e_off + a] = r;
        }
        s.mb_phi += slope;
        s.mb_phid += sloped;
    }
    let tip_inertia = job.tab(base + L_TIP_INERTIA);
    if tip_inertia > z {
        add_rotary(s, ndof, i, nq, e_off + d, tip_inertia);
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn mass_and_bias must change together
/// `M(x)` (column-major, `ndof` stride, both triangles) and the bias
/// `sum dm J^T (Jdot xd + [0, g])` of the model chain at `(x, xd)` or of the rigid chain at
/// `(q_ref, qd_ref)` (`chain.rs` fn `mass_and_bias`).
fn mass_and_bias<F: Real>(job: &Job<F>, s: &mut Scratch<F>, which: Which) {
    let h = job.h;
    let nq = h.n_joints as usize;
    let (slot0, ndof) = match which {
        Which::Model => (0, h.ndof as usize),
        Which::Rigid => (RIGID_SLOT, nq),
    };
    let z = F::of(0.0);
    for b in 0..ndof {
        for a in 0..ndof {
            s.m[a + b * ndof] = z;
        }
    }
    for k in 0..ndof {
        s.bias[k] = z;
        s.jox[k] = z;
        s.joy[k] = z;
        s.a_phi[k] = z;
    }
    s.mb_acox = z;
    s.mb_acoy = z;
    s.mb_phi = z;
    s.mb_phid = z;
    // The kernel's generated links_mb_model / links_mb_rigid: these calls per link.
    for i in 0..nq {
        let (b, d, e, p) = link_args(h, slot0 + i);
        if h.link_form[slot0 + i] == FORM_COMPILED {
            let inv = h.link_inv[slot0 + i] as usize;
            cl_link(job, s, which, ndof, i, b, inv, d, e, p);
            continue;
        }
        mb_link_begin(job, s, which, ndof, i, b, d, e);
        if h.link_form[slot0 + i] == FORM_EXACT {
            let (inv, n_el) = (
                h.link_inv[slot0 + i] as usize,
                h.link_curv[slot0 + i] as usize / 2,
            );
            ex_link(job, s, which, ndof, i, b, inv, d, e, n_el);
            continue;
        }
        mb_points(job, s, which, ndof, i, b, d, e, p);
        mb_link_end(job, s, which, ndof, i, b, d, e, p);
    }
    for b in 0..ndof {
        for a in 0..ndof {
            if a > b {
                s.m[a + b * ndof] = s.m[b + a * ndof];
            }
        }
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn force_link must change together
/// `-K e - C ed` of one flexible link into `forces`.
fn force_link<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    base_off: usize,
    dim: usize,
    o: usize,
    n_points: usize,
) {
    let base = job.h.table_base as usize + base_off;
    let fs = job.h.foreshortening != 0;
    let rec = 2 + dim + if fs { dim * dim } else { 0 };
    let stiff = base + L_HEAD + (n_points + 1) * rec + dim;
    let beta = job.tab(base + L_DAMPING_BETA);
    for a in 0..dim {
        let mut f = F::of(0.0);
        for b in 0..dim {
            let k = job.tab(stiff + a * dim + b);
            f += k * (s.x[o + b] + beta * s.xd[o + b]);
        }
        s.forces[o + a] = -f;
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn applied_forces must change together
/// `forces = B tau - k_f q - b qd - K e - C ed` with `tau` from `s.tau`, or zero when
/// `zero_tau` (prescribed mode) (`chain.rs` fn `applied_forces`).
fn applied_forces<F: Real>(job: &Job<F>, s: &mut Scratch<F>, zero_tau: bool) {
    let h = job.h;
    let nq = h.n_joints as usize;
    for j in 0..nq {
        let tau = if zero_tau { F::of(0.0) } else { s.tau[j] };
        s.forces[j] = tau - s.pj_kf[j] * s.x[j] - s.pj_friction[j] * s.xd[j];
    }
    // The kernel's generated links_forces: the flexible links only.
    for l in 0..nq {
        let (b, d, e, p) = link_args(h, l);
        if d > 0 {
            force_link(job, s, b, d, e, p);
        }
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn inverse_dynamics must change together
/// `tau = M_r(q_ref) qdd_ref + bias_r + k_f q_ref + b qd_ref` of the rigid chain.
fn inverse_dynamics<F: Real>(job: &Job<F>, s: &mut Scratch<F>) {
    mass_and_bias(job, s, Which::Rigid);
    let n = job.h.n_joints as usize;
    for a in 0..n {
        let mut t = s.bias[a] + s.pj_kf[a] * s.q_ref[a] + s.pj_friction[a] * s.qd_ref[a];
        for b in 0..n {
            t += s.m[a + b * n] * s.qdd_ref[b];
        }
        s.tau[a] = t;
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn cholesky_solve must change together
/// In-place Cholesky of the block `off..off + n` of `M` (stride `ndof`) and solve of
/// `xdd[off..off + n]`; `Err(pivot)` when not positive definite (`simulate.rs` fn
/// `cholesky_solve`).
fn cholesky_solve<F: Real>(
    s: &mut Scratch<F>,
    ndof: usize,
    off: usize,
    n: usize,
) -> Result<(), u32> {
    let at = |i: usize, j: usize| (off + i) + (off + j) * ndof;
    for j in 0..n {
        let mut d = s.m[at(j, j)];
        for k in 0..j {
            d -= s.m[at(j, k)] * s.m[at(j, k)];
        }
        if d <= F::of(0.0) || !d.is_finite() {
            return Err(j as u32);
        }
        let d = d.sqrt();
        s.m[at(j, j)] = d;
        for i in (j + 1)..n {
            let mut v = s.m[at(i, j)];
            for k in 0..j {
                v -= s.m[at(i, k)] * s.m[at(j, k)];
            }
            s.m[at(i, j)] = v / d;
        }
    }
    for i in 0..n {
        let mut v = s.xdd[off + i];
        for k in 0..i {
            v -= s.m[at(i, k)] * s.xdd[off + k];
        }
        s.xdd[off + i] = v / s.m[at(i, i)];
    }
    for i in (0..n).rev() {
        let mut v = s.xdd[off + i];
        for k in (i + 1)..n {
            v -= s.m[at(k, i)] * s.xdd[off + k];
        }
        s.xdd[off + i] = v / s.m[at(i, i)];
    }
    Ok(())
}

// GPU twin: shaders/arm_rk4.wgsl fn evaluate must change together
/// Coordinates, accelerations and joint torques at `(t, y)` on the pieces `piece`, with `y`
/// the stage state in `s.ytmp` (`simulate.rs` fn `ArmOde::evaluate`). Err(pivot).
fn evaluate<F: Real>(job: &Job<F>, s: &mut Scratch<F>, t: F, piece: u32) -> Result<(), u32> {
    let h = job.h;
    let (n, nq) = (h.ndof as usize, h.n_joints as usize);
    traj_eval(job, s, t, piece);
    inverse_dynamics(job, s);
    let prescribed = h.mode == MODE_PRESCRIBED;
    if prescribed {
        let ne = n - nq;
        for j in 0..nq {
            s.x[j] = s.q_ref[j];
            s.xd[j] = s.qd_ref[j];
        }
        for a in 0..ne {
            s.x[nq + a] = s.ytmp[a];
            s.xd[nq + a] = s.ytmp[ne + a];
        }
    } else {
        for a in 0..n {
            s.x[a] = s.ytmp[a];
            s.xd[a] = s.ytmp[n + a];
        }
        if h.mode == MODE_PD {
            for j in 0..nq {
                s.tau[j] +=
                    s.pj_kp[j] * (s.q_ref[j] - s.x[j]) + s.pj_kd[j] * (s.qd_ref[j] - s.xd[j]);
            }
        }
    }
    mass_and_bias(job, s, Which::Model);
    applied_forces(job, s, prescribed);
    for a in 0..n {
        s.forces[a] -= s.bias[a];
    }
    if prescribed {
        let ne = n - nq;
        for a in 0..ne {
            let mut r = s.forces[nq + a];
            for j in 0..nq {
                r -= s.m[(nq + a) + j * n] * s.qdd_ref[j];
            }
            s.xdd[nq + a] = r;
        }
        cholesky_solve(s, n, nq, ne)?;
        for j in 0..nq {
            s.xdd[j] = s.qdd_ref[j];
        }
        for j in 0..nq {
            let mut tq = -s.forces[j];
            for b in 0..n {
                tq += s.m[j + b * n] * s.xdd[b];
            }
            s.tau[j] = tq;
        }
    } else {
        for a in 0..n {
            s.xdd[a] = s.forces[a];
        }
        cholesky_solve(s, n, 0, n)?;
    }
    Ok(())
}

// GPU twin: shaders/arm_rk4.wgsl fn rhs must change together
/// `k = f(t, ytmp)`: velocities, then accelerations (of the elastic coordinates only in
/// prescribed mode).
fn rhs<F: Real>(job: &Job<F>, s: &mut Scratch<F>, t: F, piece: u32) -> Result<(), u32> {
    evaluate(job, s, t, piece)?;
    let h = job.h;
    let (n, nq) = (h.ndof as usize, h.n_joints as usize);
    let (half, first) = if h.mode == MODE_PRESCRIBED {
        (n - nq, nq)
    } else {
        (n, 0)
    };
    for a in 0..half {
        s.k[a] = s.ytmp[half + a];
        s.k[half + a] = s.xdd[first + a];
    }
    Ok(())
}

// GPU twin: shaders/arm_rk4.wgsl fn td_link must change together
/// One link of `tip_and_deflections`: its tip into `td_ox, td_oy`, its slope into `td_phi`.
#[allow(clippy::too_many_arguments)]
fn td_link<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    i: usize,
    base_off: usize,
    dim: usize,
    e_off: usize,
    n_points: usize,
) {
    let z = F::of(0.0);
    let base = job.h.table_base as usize + base_off;
    s.td_phi += coord(s, which, i);
    let fs = job.h.foreshortening != 0 && dim > 0;
    let rec = 2 + dim + if fs { dim * dim } else { 0 };
    let tip = base + L_HEAD + n_points * rec;
    let mut w = z;
    for a in 0..dim {
        w += job.tab(tip + 2 + a) * coord(s, which, e_off + a);
    }
    let mut u = z;
    if fs {
        let mut acc = z;
        for a in 0..dim {
            let mut r = z;
            for b in 0..dim {
                r += job.tab(tip + 2 + dim + a * dim + b) * coord(s, which, e_off + b);
            }
            acc += coord(s, which, e_off + a) * r;
        }
        u = F::of(-0.5) * acc;
    }
    let px = job.tab(base + L_LENGTH) + u;
    td_link_tip(job, s, which, i, tip + rec, dim, e_off, px, w);
}

// GPU twin: shaders/arm_rk4.wgsl fn td_link_tip must change together
/// The end of [`td_link`] and [`ex_td_link`]: the tip at `(px, py)` in the link's base frame
/// into the arm's, the next frame turned by the tip slope (the row at `row`), and the
/// deflection `py`.
#[allow(clippy::too_many_arguments)]
fn td_link_tip<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    i: usize,
    row: usize,
    dim: usize,
    e_off: usize,
    px: F,
    py: F,
) {
    let (sn, c) = s.td_phi.sin_cos();
    s.td_ox += c * px - sn * py;
    s.td_oy += sn * px + c * py;
    let mut slope = F::of(0.0);
    for a in 0..dim {
        slope += job.tab(row + a) * coord(s, which, e_off + a);
    }
    s.td_phi += slope;
    if which == Which::Model {
        s.defl[i] = py;
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn ex_td_link must change together
/// [`td_link`] of an exact link: its tip `r(L) = int_0^L (cos theta, sin theta)` by the Gauss
/// rule of each element (`exact.rs` fn `tip_position`); the deflection is its `y`.
#[allow(clippy::too_many_arguments)]
fn ex_td_link<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    which: Which,
    i: usize,
    base_off: usize,
    ex_off: usize,
    dim: usize,
    e_off: usize,
    n_el: usize,
) {
    let z = F::of(0.0);
    let base = job.h.table_base as usize + base_off;
    let ex = job.h.table_base as usize + ex_off;
    s.td_phi += coord(s, which, i);
    let rec = link_record(job, dim);
    let tip = base + L_HEAD;
    let hh = job.tab(ex + EX_H);
    let (mut px, mut py) = (z, z);
    for el in 0..n_el {
        let rows = ex + EX_ROWS + el * EX_GAUSS * dim;
        for q in 0..EX_GAUSS {
            let mut th = z;
            for a in 0..dim {
                th += job.tab(rows + q * dim + a) * coord(s, which, e_off + a);
            }
            let (sq, cq) = th.sin_cos();
            let kq = hh * job.tab(ex + EX_W + q);
            px += kq * cq;
            py += kq * sq;
        }
    }
    td_link_tip(job, s, which, i, tip + rec, dim, e_off, px, py);
}

// GPU twin: shaders/arm_rk4.wgsl fn tip_and_deflections must change together
/// Tip of the last link (model chain at `x`, or rigid chain at `q_ref`) and, for the model,
/// each link's elastic tip deflection (`chain.rs` fn `tip_and_deflections`).
fn tip_and_deflections<F: Real>(job: &Job<F>, s: &mut Scratch<F>, which: Which) -> [F; 2] {
    let h = job.h;
    let slot0 = if which == Which::Model { 0 } else { RIGID_SLOT };
    s.td_ox = F::of(0.0);
    s.td_oy = F::of(0.0);
    s.td_phi = F::of(0.0);
    // The kernel's generated links_td_model / links_td_rigid.
    for i in 0..h.n_joints as usize {
        let (b, d, e, p) = link_args(h, slot0 + i);
        if h.link_form[slot0 + i] == FORM_EXACT {
            let (inv, n_el) = (
                h.link_inv[slot0 + i] as usize,
                h.link_curv[slot0 + i] as usize / 2,
            );
            ex_td_link(job, s, which, i, b, inv, d, e, n_el);
            continue;
        }
        td_link(job, s, which, i, b, d, e, p);
    }
    [s.td_ox, s.td_oy]
}

// GPU twin: shaders/arm_rk4.wgsl fn stress_link must change together
/// Largest bending stress `E c |w''|` of link `i` at `x` (`chain.rs` fn `stresses`).
#[allow(clippy::too_many_arguments)]
fn stress_link<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    i: usize,
    base_off: usize,
    dim: usize,
    e_off: usize,
    n_points: usize,
    n_curv: usize,
) {
    let base = job.h.table_base as usize + base_off;
    let fs = job.h.foreshortening != 0 && dim > 0;
    let rec = 2 + dim + if fs { dim * dim } else { 0 };
    let curv = base + L_HEAD + (n_points + 1) * rec + dim + dim * dim;
    let mut kmax = F::of(0.0);
    for r in 0..n_curv {
        let mut v = F::of(0.0);
        for a in 0..dim {
            v += job.tab(curv + r * dim + a) * s.x[e_off + a];
        }
        kmax = kmax.max(v.abs());
    }
    s.stress[i] = job.tab(base + L_STRESS_SCALE) * kmax;
}

/// The kernel's generated links_stress: every link's stress.
fn stresses<F: Real>(job: &Job<F>, s: &mut Scratch<F>) {
    let h = job.h;
    for i in 0..h.n_joints as usize {
        let (b, d, e, p) = link_args(h, i);
        stress_link(job, s, i, b, d, e, p, h.link_curv[i] as usize);
    }
}

/// Compensated `sum += v` (Kahan): `c` carries what the last addition lost.
#[inline]
fn kahan_add<F: Real>(sum: &mut F, c: &mut F, v: F) {
    let y = v - *c;
    let t = *sum + y;
    *c = (t - *sum) - y;
    *sum = t;
}

// GPU twin: shaders/arm_rk4.wgsl fn observe must change together
/// One observation of the state after a step (or at `t = 0`): the CPU path's sample, runaway
/// check and `MetricsAccumulator::observe`. Needs `evaluate` at this state done. Returns false
/// when the run stops (status set).
fn observe<F: Real>(
    job: &Job<F>,
    s: &mut Scratch<F>,
    st: &mut SimState<F>,
    t: F,
    h_step: F,
    in_move: bool,
    at_tf: bool,
) -> bool {
    let nq = job.h.n_joints as usize;
    s.tip = tip_and_deflections(job, s, Which::Model);
    s.tip_ref = tip_and_deflections(job, s, Which::Rigid);
    stresses(job, s);
    for j in 0..nq {
        let err = s.x[j] - s.q_ref[j];
        if err.abs() > F::of(RUNAWAY_JOINT_ERROR) {
            fail(st, OUT_RUNAWAY_JOINT, t, j as u32, err);
            return false;
        }
        if s.defl[j].abs() > s.pj_length[j] {
            fail(st, OUT_RUNAWAY_DEFL, t, j as u32, s.defl[j]);
            return false;
        }
    }
    let (dx, dy) = (s.tip[0] - s.tip_ref[0], s.tip[1] - s.tip_ref[1]);
    let tip_err = (dx * dx + dy * dy).sqrt();
    let r = &mut st.r;
    if in_move {
        for j in 0..nq {
            r[S_ERR_MAX + j] = r[S_ERR_MAX + j].max((s.x[j] - s.q_ref[j]).abs());
        }
        r[S_TIP_ERR_MAX] = r[S_TIP_ERR_MAX].max(tip_err);
    }
    if at_tf {
        for j in 0..nq {
            r[S_PAPER_ERR + j] =
                F::of(100.0) * (s.x[j] - s.q_ref[j]).abs() / job.par(P_PAPER_REF + j);
        }
        r[S_TIP_ERR_TF] = tip_err;
        st.i[I_HAS_TF] = 1;
    } else if !in_move {
        let (rx, ry) = (s.tip[0] - s.pj_rest_tip[0], s.tip[1] - s.pj_rest_tip[1]);
        let rest_err = (rx * rx + ry * ry).sqrt();
        r[S_RESIDUAL] = r[S_RESIDUAL].max(rest_err);
        r[S_RESIDUAL_RIGID] = r[S_RESIDUAL_RIGID].max(tip_err);
        if rest_err > s.pj_settle_band {
            r[S_LAST_OUT] = t;
            st.i[I_HAS_LAST_OUT] = 1;
        }
    }
    for j in 0..nq {
        r[S_DEFL_MAX + j] = r[S_DEFL_MAX + j].max(s.defl[j].abs());
        r[S_STRESS_MAX + j] = r[S_STRESS_MAX + j].max(s.stress[j]);
        r[S_TAU_PEAK + j] = r[S_TAU_PEAK + j].max(s.tau[j].abs());
    }
    // Trapezoidal rule for the integrals over the steps taken, each step closed with the
    // torque's limit from inside it (`tau_left`, the torque itself but at a piece change).
    let (half, z) = (F::of(0.5), F::of(0.0));
    if st.i[I_OBSERVED] > 0 {
        for j in 0..nq {
            let (tau0, qd0, tau1) = (r[S_PREV_TAU + j], r[S_PREV_QD + j], r[S_TAU_LEFT + j]);
            let (mut sum, mut c) = (r[S_TAU_SQ + j], r[S_TAU_SQ_C + j]);
            kahan_add(
                &mut sum,
                &mut c,
                half * h_step * (tau0 * tau0 + tau1 * tau1),
            );
            r[S_TAU_SQ + j] = sum;
            r[S_TAU_SQ_C + j] = c;
            let (p0, p1) = (tau0 * qd0, tau1 * s.xd[j]);
            let (mut w, mut wc) = (r[S_WORK_NET], r[S_WORK_NET_C]);
            kahan_add(&mut w, &mut wc, half * h_step * (p0 + p1));
            r[S_WORK_NET] = w;
            r[S_WORK_NET_C] = wc;
            let (mut w, mut wc) = (r[S_WORK_POS], r[S_WORK_POS_C]);
            kahan_add(&mut w, &mut wc, half * h_step * (p0.max(z) + p1.max(z)));
            r[S_WORK_POS] = w;
            r[S_WORK_POS_C] = wc;
        }
    }
    r[S_PREV_T] = t;
    for j in 0..nq {
        r[S_PREV_TAU + j] = s.tau[j];
        r[S_PREV_QD + j] = s.xd[j];
    }
    st.i[I_OBSERVED] += 1;
    true
}

fn fail<F: Real>(st: &mut SimState<F>, code: u32, t: F, index: u32, value: F) {
    st.i[I_STATUS] = code;
    st.i[I_FAIL_INDEX] = index;
    st.r[S_FAIL_T] = t;
    st.r[S_FAIL_VALUE] = value;
}

/// First non-finite component of `v[..n]`.
fn first_non_finite<F: Real>(v: &[F], n: usize) -> Option<usize> {
    (0..n).find(|&a| !v[a].is_finite())
}

// GPU twin: shaders/arm_rk4.wgsl fn load_params must change together
/// The per-job reals the stage loop reads, into the scratch (the kernel's registers).
fn load_params<F: Real>(job: &Job<F>, s: &mut Scratch<F>) {
    s.pj_g = job.par(P_G);
    s.pj_traj_t_f = job.par(P_TRAJ_T_F);
    s.pj_settle_band = job.par(P_SETTLE_BAND);
    s.pj_rest_tip[0] = job.par(P_REST_TIP);
    s.pj_rest_tip[1] = job.par(P_REST_TIP + 1);
    for j in 0..job.h.n_joints as usize {
        s.pj_q0[j] = job.par(P_Q_START + j);
        s.pj_q1[j] = job.par(P_Q_END + j);
        s.pj_accel[j] = job.par(P_ACCEL + j);
        s.pj_vm[j] = job.par(P_VM + j);
        s.pj_t_acc[j] = job.par(P_T_ACC + j);
        s.pj_tf_j[j] = job.par(P_TF_J + j);
        s.pj_kf[j] = job.par(P_KF + j);
        s.pj_friction[j] = job.par(P_FRICTION + j);
        s.pj_kp[j] = job.par(P_KP + j);
        s.pj_kd[j] = job.par(P_KD + j);
        s.pj_length[j] = job.par(P_LENGTH + j);
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn load_state must change together
/// The persisted RK4 vectors into the scratch. (The kernel also copies the accumulators and
/// counters into its registers `sr`, `si`; the twin works on `st` directly.)
fn load_state<F: Real>(job: &Job<F>, s: &mut Scratch<F>, st: &SimState<F>) {
    for a in 0..state_len(job.h) {
        s.y[a] = st.r[S_Y + a];
        s.yc[a] = st.r[S_YC + a];
        s.k1[a] = st.r[S_K1 + a];
        s.acc[a] = st.r[S_ACC + a];
        s.ytmp[a] = st.r[S_YTMP + a];
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn store_state must change together
fn store_state<F: Real>(job: &Job<F>, s: &Scratch<F>, st: &mut SimState<F>) {
    for a in 0..state_len(job.h) {
        st.r[S_Y + a] = s.y[a];
        st.r[S_YC + a] = s.yc[a];
        st.r[S_K1 + a] = s.k1[a];
        st.r[S_ACC + a] = s.acc[a];
        st.r[S_YTMP + a] = s.ytmp[a];
    }
}

// GPU twin: shaders/arm_rk4.wgsl fn run_chunk must change together
/// Up to `budget` right-hand-side evaluations from the persisted state `st` (the kernel's one
/// dispatch). A dispatch may stop between any two evaluations: Mesa's lavapipe ends any loop
/// once a shader has run 65535 loop iterations in all, so a dispatch there must be a bounded
/// number of evaluations long (see `gpu.rs`).
pub fn run_chunk<F: Real>(job: &Job<F>, st: &mut SimState<F>, budget: u32) {
    let mut s = Scratch::new();
    let h = job.h;
    load_params(job, &mut s);
    load_state(job, &mut s, st);
    let n_segments = h.n_segments as usize;
    let mut done = 0;
    while st.i[I_STATUS] == OUT_RUNNING && done < budget {
        let seg = st.i[I_SEG] as usize;
        if st.i[I_STARTED] != 0 && seg + 1 >= n_segments {
            st.i[I_STATUS] = OUT_COMPLETED;
            break;
        }
        if !rk4_stage(job, &mut s, st, seg) {
            break;
        }
        done += 1;
    }
    store_state(job, &s, st);
}

// GPU twin: shaders/arm_rk4.wgsl fn rk4_stage must change together
/// One evaluation of the right-hand side and what follows it. Before the first step: the
/// initial state `y0` and its observation at `t = 0`. Then per step of the classic RK4 from
/// `(t, y)` (`k1` known) to `t_next` in segment `seg`: `I_SUB` = 0, 1, 2 evaluate `k2`,
/// `k3`, `k4` (the last one followed by the compensated update of `y`), `I_SUB` = 3
/// evaluates and observes the new state, which is also the next step's first stage. Returns
/// false when the run stops (status set).
fn rk4_stage<F: Real>(job: &Job<F>, s: &mut Scratch<F>, st: &mut SimState<F>, seg: usize) -> bool {
    let h = job.h;
    let len = state_len(h);
    let z = F::of(0.0);
    let started = st.i[I_STARTED] != 0;
    let sub = st.i[I_SUB];
    let mut ts = z;
    let mut piece = h.seg_piece[0];
    let (mut hh, mut half_h) = (z, z);
    let mut observing = true;
    let (mut in_move, mut at_tf) = (true, false);
    // Sub 3 at the end of a segment whose next one has other pieces: the torque of the closing
    // step at the new state (the reference jumps here), kept for the integrals; sub 4 observes.
    let mut closing = false;
    if !started {
        for a in 0..len {
            s.y[a] = z;
            s.yc[a] = z;
        }
        let first = if h.mode == MODE_PRESCRIBED {
            h.n_joints as usize
        } else {
            0
        };
        for a in 0..len / 2 {
            s.y[a] = job.par(P_X0 + first + a);
        }
        st.i[I_STARTED] = 1;
        for a in 0..len {
            s.ytmp[a] = s.y[a];
        }
    } else {
        let n_steps = h.seg_steps[seg];
        let i = st.i[I_STEP_IN_SEG];
        let t0 = job.par(P_SEG_T0 + seg);
        let hs = job.par(P_SEG_H + seg);
        let last = i + 1 == n_steps;
        let t = t0 + F::of(i as f64) * hs;
        let t_next = if last {
            job.par(P_SEG_T1 + seg)
        } else {
            t0 + F::of((i + 1) as f64) * hs
        };
        hh = t_next - t;
        half_h = F::of(0.5) * hh;
        piece = h.seg_piece[seg];
        if sub == 0 {
            if st.i[I_STEPS] >= h.max_steps {
                fail(st, OUT_TOO_MANY_STEPS, t, h.max_steps, z);
                return false;
            }
            for a in 0..len {
                s.acc[a] = s.k1[a];
                s.ytmp[a] = s.y[a] + half_h * s.k1[a];
            }
        }
        if sub < 3 {
            observing = false;
            ts = if sub == 2 { t_next } else { t + half_h };
            if let Some(a) = first_non_finite(&s.ytmp, len) {
                fail(st, OUT_NON_FINITE, ts, a as u32, s.ytmp[a]);
                return false;
            }
        } else if sub == 3 && last && h.seg_piece[seg + 1] != piece {
            ts = t_next;
            closing = true;
            observing = false;
        } else {
            // The observation after the step is also the next step's first stage.
            ts = t_next;
            st.i[I_STEPS] += 1;
            if last {
                st.i[I_SEG] = seg as u32 + 1;
                st.i[I_STEP_IN_SEG] = 0;
                piece = h.seg_piece[seg + 1];
            } else {
                st.i[I_STEP_IN_SEG] = i + 1;
            }
            st.i[I_SUB] = 0;
            let tf_seg = h.tf_segment as usize;
            in_move = seg <= tf_seg;
            at_tf = last && seg == tf_seg;
        }
    }
    if let Err(p) = rhs(job, s, ts, piece) {
        let code = if observing || closing {
            OUT_PIVOT_OBSERVER
        } else {
            OUT_PIVOT
        };
        fail(st, code, ts, p, z);
        return false;
    }
    let nq = h.n_joints as usize;
    if closing {
        st.r[S_TAU_LEFT..S_TAU_LEFT + nq].copy_from_slice(&s.tau[..nq]);
        st.i[I_SUB] = 4;
        return true;
    }
    if observing {
        for a in 0..len {
            s.k1[a] = s.k[a];
        }
        if sub != 4 {
            st.r[S_TAU_LEFT..S_TAU_LEFT + nq].copy_from_slice(&s.tau[..nq]);
        }
        return observe(job, s, st, ts, hh, in_move, at_tf);
    }
    let two = F::of(2.0);
    for a in 0..len {
        if sub == 2 {
            s.acc[a] += s.k[a];
        } else {
            s.acc[a] += two * s.k[a];
            let w = if sub == 0 { half_h } else { hh };
            s.ytmp[a] = s.y[a] + w * s.k[a];
        }
    }
    if sub == 2 {
        let sixth = hh / F::of(6.0);
        for a in 0..len {
            let (mut y, mut c) = (s.y[a], s.yc[a]);
            kahan_add(&mut y, &mut c, sixth * s.acc[a]);
            s.y[a] = y;
            s.yc[a] = c;
        }
        if let Some(a) = first_non_finite(&s.y, len) {
            fail(st, OUT_NON_FINITE, ts, a as u32, s.y[a]);
            return false;
        }
        for a in 0..len {
            s.ytmp[a] = s.y[a];
        }
    }
    st.i[I_SUB] = sub + 1;
    true
}

/// Convert a packed job's reals into `F`.
pub fn reals<F: Real>(v: &[f64]) -> Vec<F> {
    v.iter().map(|&x| F::of(x)).collect()
}

/// Run a whole job in `F` in chunks of `chunk` evaluations (as the GPU does) and return the
/// CPU path's result type.
pub fn simulate<F: Real>(job: &Packed, chunk: u32) -> ModelRun {
    let (p, t) = (reals::<F>(&job.params), reals::<F>(&job.tables));
    let view = Job {
        h: &job.header,
        p: &p,
        t: &t,
    };
    let mut st = SimState::<F>::default();
    while st.i[I_STATUS] == OUT_RUNNING {
        run_chunk(&view, &mut st, chunk.max(1));
    }
    to_model_run(&job.info, &st)
}

/// The CPU path's `ModelRun` from a finished state (metrics as `MetricsAccumulator::finish`
/// builds them, outcome messages as the CPU path words them).
pub fn to_model_run<F: Real>(info: &JobInfo, st: &SimState<F>) -> ModelRun {
    let steps = st.i[I_STEPS] as usize;
    let (outcome, metrics) = match st.i[I_STATUS] {
        OUT_COMPLETED => (Outcome::Completed, Some(finish(info, st))),
        code => {
            let t = st.r[S_FAIL_T].to_f64_short();
            (
                Outcome::Diverged {
                    t,
                    reason: reason(info, code, t, st.i[I_FAIL_INDEX], st.r[S_FAIL_VALUE]),
                },
                None,
            )
        }
    };
    let completed = outcome == Outcome::Completed;
    ModelRun {
        model: info.model.clone(),
        flexible: info.flexible.clone(),
        outcome,
        metrics,
        stats: RunStats {
            omega_max: info.omega_max,
            dt: Some(info.dt),
            steps: if completed { steps } else { 0 },
            rejected: 0,
            rhs_evals: if completed { 4 * steps } else { 0 },
        },
        series: None,
    }
}

/// The CPU path's wording of a diverged run (`integrate::IntegrateError` and `simulate.rs`).
fn reason<F: Real>(info: &JobInfo, code: u32, t: f64, index: u32, value: F) -> String {
    let prescribed_words = if info.prescribed {
        "elastic mass matrix"
    } else {
        "mass matrix"
    };
    let pivot = format!("{prescribed_words} not positive definite (pivot {index})");
    let v = value.to_f64();
    match code {
        OUT_NON_FINITE => {
            format!("state became non-finite at t = {t}: component {index} is {v}")
        }
        OUT_PIVOT => format!("right-hand side failed at t = {t}: {pivot}"),
        OUT_PIVOT_OBSERVER => format!("stopped by observer at t = {t}: {pivot}"),
        OUT_RUNAWAY_JOINT => format!(
            "stopped by observer at t = {t}: runaway: joint {} is {v:.3} rad off its reference",
            index + 1
        ),
        OUT_RUNAWAY_DEFL => format!(
            "stopped by observer at t = {t}: runaway: link {} deflects {v:.3} m, more than its length",
            index + 1
        ),
        OUT_TOO_MANY_STEPS => format!(
            "too many steps: limit of {} (accepted + rejected) reached at t = {t}",
            info.max_steps
        ),
        other => format!("GPU kernel left the run unfinished (status {other})"),
    }
}

/// `MetricsAccumulator::finish` on the twin's accumulators.
fn finish<F: Real>(info: &JobInfo, st: &SimState<F>) -> Metrics {
    let n = info.q_start.len();
    let r = |k: usize| st.r[k].to_f64();
    let per = |off: usize| (0..n).map(|j| r(off + j)).collect::<Vec<f64>>();
    let err_max = per(S_ERR_MAX);
    let has_tf = st.i[I_HAS_TF] != 0;
    let span = r(S_PREV_T);
    let tau_rms = per(S_TAU_SQ)
        .iter()
        .map(|&i| if span > 0.0 { (i / span).sqrt() } else { 0.0 })
        .collect();
    let err_pct = crate::metrics::err_pct(
        &err_max,
        &crate::metrics::travel_reference(&info.q_start, &info.q_end),
    );
    let window = info.t_end - info.t_f;
    let (residual_amp, residual_rigid_amp, settle_time, settled) = if window > 1e-12 {
        let settled_at = if st.i[I_HAS_LAST_OUT] != 0 {
            r(S_LAST_OUT) - info.t_f
        } else {
            0.0
        };
        let settled = settled_at <= 0.8 * window;
        (
            Some(r(S_RESIDUAL)),
            Some(r(S_RESIDUAL_RIGID)),
            settled.then_some(settled_at),
            Some(settled),
        )
    } else {
        (None, None, None, None)
    };
    let stress_max = per(S_STRESS_MAX);
    let yielded = stress_max
        .iter()
        .zip(&info.yield_strength)
        .map(|(s, y)| y.is_some_and(|y| *s > y))
        .collect();
    let defl_max = per(S_DEFL_MAX);
    let (defl_ratio_max, beyond_validity) =
        crate::metrics::validity(&defl_max, &info.lengths, info.validity_ratio);
    Metrics {
        err_max,
        err_pct,
        paper_err: if has_tf {
            per(S_PAPER_ERR)
        } else {
            vec![f64::NAN; n]
        },
        tip_err_max: r(S_TIP_ERR_MAX),
        tip_err_tf: if has_tf { r(S_TIP_ERR_TF) } else { f64::NAN },
        defl_max,
        residual_amp,
        residual_rigid_amp,
        settle_time,
        settled,
        tau_peak: per(S_TAU_PEAK),
        tau_rms,
        work_net: r(S_WORK_NET),
        work_pos: r(S_WORK_POS),
        stress_max,
        yielded,
        defl_ratio_max,
        beyond_validity,
    }
}
