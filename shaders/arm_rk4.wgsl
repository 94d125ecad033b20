// One invocation = one (point, model) simulation of a planar arm: fixed-step RK4 in f32 over
// a chunk of its step schedule, compiled for one model structure.
// Generated preludes come first (src/backend/packed.rs): fn wgsl_prelude writes the
// layout constants (MAX_*, P_*, L_*, S_*, I_*, H_*, OUT_*, ...), fn wgsl_structure the
// structure's constants (K_*: link count, coordinates, actuation mode, foreshortening), the
// per-link call sequences (links_*, with literal arguments) and the Cholesky solve (unrolled
// for small systems), fn wgsl_tables the table binding. So every loop bound and every index into a private array is a
// compile-time constant once the calls are inlined, and the compiler unrolls the loops and
// keeps the arrays in registers; only the time loop, the mass-point loops of point-form
// links (full FE with foreshortening, or any link of a chain with an exact link) and the
// element loops of exact links (ex_link, ex_td_link) stay loops: a compiled link (cl_link)
// has none.
//
// Buffers are struct-of-arrays, `[field][job]`: consecutive invocations read consecutive
// words. The persisted state is read into registers (`y`, ..., `sr`, `si`) once per dispatch
// and written back once.
//
// Every function has a Rust twin of the same name in src/backend/twin.rs: they must change
// together.

struct Chunk {
    n_jobs: u32,
    // right-hand-side evaluations per simulation in this dispatch
    budget: u32,
    groups_x: u32,
    // 2: the trip count of the canary loop (not a constant, so it is not unrolled)
    canary: u32,
    // 0, unknown to the compiler: keeps it from simplifying Kahan's `(t - sum) - y` to 0
    zero: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

// [H_* word][job]: the u32 words of the Rust JobHeader
@group(0) @binding(0) var<storage, read> headers: array<u32>;
// [P_*][job]
@group(0) @binding(1) var<storage, read> params: array<f32>;
// binding 2, the shared chain tables (one copy per distinct arm in the batch), and fn tab
// come from the generated prelude (packed.rs fn wgsl_tables): a storage buffer, or on
// lavapipe a uniform buffer, which it reads with one gather instead of a loop over lanes.
// [S_*][job] and [I_*][job]
@group(0) @binding(3) var<storage, read_write> state_r: array<f32>;
@group(0) @binding(4) var<storage, read_write> state_i: array<u32>;
@group(0) @binding(5) var<uniform> chunk: Chunk;

// This invocation's job and the start of its tables.
var<private> jid: u32;
var<private> tb: u32;

// The persisted state, in registers for the whole dispatch (the twin's `SimState`).
var<private> sr: array<f32, S_LEN>;
var<private> si: array<u32, I_LEN>;

// Scratch (the twin's `Scratch`), sized for this structure.
var<private> m: array<f32, K_DOF2_SZ>;
var<private> bias: array<f32, K_DOF_SZ>;
var<private> forces: array<f32, K_DOF_SZ>;
var<private> x: array<f32, K_DOF_SZ>;
var<private> xd: array<f32, K_DOF_SZ>;
var<private> xdd: array<f32, K_DOF_SZ>;
var<private> jx: array<f32, K_DOF_SZ>;
var<private> jy: array<f32, K_DOF_SZ>;
var<private> jox: array<f32, K_DOF_SZ>;
var<private> joy: array<f32, K_DOF_SZ>;
var<private> a_phi: array<f32, K_DOF_SZ>;
var<private> se: array<f32, K_DOF_SZ>;
var<private> q_ref: array<f32, K_NQ>;
var<private> qd_ref: array<f32, K_NQ>;
var<private> qdd_ref: array<f32, K_NQ>;
var<private> tau: array<f32, K_NQ>;
var<private> defl: array<f32, K_NQ>;
var<private> stress: array<f32, K_NQ>;
var<private> y: array<f32, K_STATE_SZ>;
var<private> yc: array<f32, K_STATE_SZ>;
var<private> k1: array<f32, K_STATE_SZ>;
var<private> k: array<f32, K_STATE_SZ>;
var<private> acc: array<f32, K_STATE_SZ>;
var<private> ytmp: array<f32, K_STATE_SZ>;
// Scratch of a compiled link (cl_link, cl_tensor), sized for the largest: the frame's
// origin Jacobian in the link frame, and the products of the invariants with e and ed
// (compiled.rs CompiledWorkspace, same names).
var<private> gx: array<f32, K_DOF_SZ>;
var<private> gy: array<f32, K_DOF_SZ>;
var<private> cl_se: array<f32, K_DIM_SZ>;
var<private> cl_sed: array<f32, K_DIM_SZ>;
var<private> cl_sxe: array<f32, K_DIM_SZ>;
var<private> cl_sxed: array<f32, K_DIM_SZ>;
var<private> cl_nne: array<f32, K_DIM_SZ>;
var<private> cl_nned: array<f32, K_DIM_SZ>;
var<private> cl_vt: array<f32, K_DIM_SZ>;
var<private> cl_uv: array<f32, K_DIM_SZ>;
var<private> cl_wv: array<f32, K_DIM_SZ>;
var<private> cl_un: array<f32, K_DIM_SZ>;
var<private> cl_vjedved: array<f32, K_DIM_SZ>;
var<private> cl_wdv: array<f32, K_DIM_SZ>;
var<private> cl_njved: array<f32, K_DIM_SZ>;
var<private> cl_vv: array<f32, K_DIM2_SZ>;
var<private> cl_qee: array<f32, K_DIM2_SZ>;
var<private> cl_qe: array<f32, K_DIM3_SZ>;
var<private> cl_u2: f32;
var<private> cl_uved: f32;
var<private> cl_wedved: f32;
// Scratch of an exact link (ex_link): per Gauss point of the element (cos, sin) theta and
// theta_dot; the local Jacobian of the element's start and of the current point.
var<private> ex_c: array<f32, EX_GAUSS>;
var<private> ex_s: array<f32, EX_GAUSS>;
var<private> ex_td: array<f32, EX_GAUSS>;
var<private> ex_jbx: array<f32, K_DOF_SZ>;
var<private> ex_jby: array<f32, K_DOF_SZ>;
var<private> ex_jx: array<f32, K_DOF_SZ>;
var<private> ex_jy: array<f32, K_DOF_SZ>;
// Per-job reals of the stage loop, read from `params` once per dispatch (load_params).
var<private> pj_g: f32;
var<private> pj_traj_t_f: f32;
var<private> pj_settle_band: f32;
var<private> pj_rest_tip: array<f32, 2>;
var<private> pj_q0: array<f32, K_NQ>;
var<private> pj_q1: array<f32, K_NQ>;
var<private> pj_accel: array<f32, K_NQ>;
var<private> pj_vm: array<f32, K_NQ>;
var<private> pj_t_acc: array<f32, K_NQ>;
var<private> pj_tf_j: array<f32, K_NQ>;
var<private> pj_kf: array<f32, K_NQ>;
var<private> pj_friction: array<f32, K_NQ>;
var<private> pj_kp: array<f32, K_NQ>;
var<private> pj_kd: array<f32, K_NQ>;
var<private> pj_length: array<f32, K_NQ>;
// Carried from one link to the next by mb_link, cl_link and td_link.
var<private> mb_acox: f32;
var<private> mb_acoy: f32;
var<private> mb_phi: f32;
var<private> mb_phid: f32;
var<private> mb_c: f32;
var<private> mb_sn: f32;
var<private> td_ox: f32;
var<private> td_oy: f32;
var<private> td_phi: f32;

fn par(i: u32) -> f32 {
    return params[i * chunk.n_jobs + jid];
}

fn hdr(w: u32) -> u32 {
    return headers[w * chunk.n_jobs + jid];
}

fn is_finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}

// GPU twin: src/backend/twin.rs fn sin_cos_f32 must change together
// sin and cos to a few ulp on any device (Vulkan allows native sin/cos an absolute error of
// 2^-11): Cody-Waite reduction by pi/2, Cephes polynomials on [-pi/4, pi/4].
fn sin_cos(v: f32) -> vec2<f32> {
    let kq = round(v * 0.6366197723675814);
    var r = v - kq * 1.5703125;
    r = r - kq * 4.837512969970703e-4;
    r = r - kq * 7.549789954891882e-8;
    let z = r * r;
    let sr = r + r * z * (-1.6666654611e-1 + z * (8.3321608736e-3 + z * (-1.9515295891e-4)));
    let cr = 1.0 - 0.5 * z + z * z * (4.166664568298827e-2 + z * (-1.388731625493765e-3 + z * 2.443315711809948e-5));
    let q = u32(i32(kq) & 3);
    if (q == 0u) {
        return vec2<f32>(sr, cr);
    } else if (q == 1u) {
        return vec2<f32>(cr, -sr);
    } else if (q == 2u) {
        return vec2<f32>(-sr, -cr);
    }
    return vec2<f32>(-cr, sr);
}

// GPU twin: src/backend/twin.rs fn traj_eval must change together
fn traj_eval(t: f32, piece: u32) {
    for (var j = 0u; j < K_NQ; j++) {
        let code = (piece >> (PIECE_BITS * j)) & 7u;
        let q0 = pj_q0[j];
        let q1 = pj_q1[j];
        let a = pj_accel[j];
        let vm = pj_vm[j];
        var q = q0;
        var qd = 0.0;
        var qdd = 0.0;
        if (code == PIECE_ACCEL) {
            q = q0 + 0.5 * a * t * t;
            qd = a * t;
            qdd = a;
        } else if (code == PIECE_CRUISE) {
            q = q0 + vm * (t - 0.5 * pj_t_acc[j]);
            qd = vm;
        } else if (code == PIECE_DECEL) {
            let remaining = pj_tf_j[j] - t;
            q = q1 - 0.5 * a * remaining * remaining;
            qd = a * remaining;
            qdd = -a;
        } else if (code == PIECE_HOLD) {
            q = q1;
        } else if (code == PIECE_POLY) {
            let tf = pj_traj_t_f;
            let u = clamp(t / tf, 0.0, 1.0);
            let shape = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
            let shape_d = u * u * (30.0 + u * (-60.0 + 30.0 * u)) / tf;
            let shape_dd = u * (60.0 + u * (-180.0 + 120.0 * u)) / (tf * tf);
            let dq = q1 - q0;
            if (u >= 1.0) {
                q = q1;
            } else {
                q = q0 + dq * shape;
            }
            qd = dq * shape_d;
            qdd = dq * shape_dd;
        }
        q_ref[j] = q;
        qd_ref[j] = qd;
        qdd_ref[j] = qdd;
    }
}

fn coord(rigid: bool, i: u32) -> f32 {
    if (rigid) {
        return q_ref[i];
    }
    return x[i];
}

fn vel(rigid: bool, i: u32) -> f32 {
    if (rigid) {
        return qd_ref[i];
    }
    return xd[i];
}

// GPU twin: src/backend/twin.rs fn point_kinematics must change together
fn point_kinematics(rigid: bool, ndof: u32, pt: u32, dim: u32, e_off: u32, fs: bool, c: f32, sn: f32, phid: f32, acox: f32, acoy: f32) -> vec2<f32> {
    let w_row = pt + 2u;
    let s_mat = w_row + dim;
    var w = 0.0;
    for (var a = 0u; a < dim; a++) {
        w += tab(w_row + a) * coord(rigid, e_off + a);
    }
    var u = 0.0;
    if (fs) {
        for (var a = 0u; a < dim; a++) {
            var r = 0.0;
            for (var b = 0u; b < dim; b++) {
                r += tab(s_mat + a * dim + b) * coord(rigid, e_off + b);
            }
            se[a] = r;
            u -= 0.5 * coord(rigid, e_off + a) * r;
        }
    }
    let px = tab(pt) + u;
    let py = w;
    var pdx = 0.0;
    var pddx = 0.0;
    var pdy = 0.0;
    for (var a = 0u; a < dim; a++) {
        pdy += tab(w_row + a) * vel(rigid, e_off + a);
    }
    if (fs) {
        for (var a = 0u; a < dim; a++) {
            pdx -= se[a] * vel(rigid, e_off + a);
            var r = 0.0;
            for (var b = 0u; b < dim; b++) {
                r += tab(s_mat + a * dim + b) * vel(rigid, e_off + b);
            }
            pddx -= vel(rigid, e_off + a) * r;
        }
    }
    let rpx = c * px - sn * py;
    let rpy = sn * px + c * py;
    let rpdx = c * pdx - sn * pdy;
    let rpdy = sn * pdx + c * pdy;
    for (var kk = 0u; kk < ndof; kk++) {
        jx[kk] = jox[kk] - rpy * a_phi[kk];
        jy[kk] = joy[kk] + rpx * a_phi[kk];
    }
    for (var a = 0u; a < dim; a++) {
        var dpx = 0.0;
        if (fs) {
            dpx = -se[a];
        }
        let dpy = tab(w_row + a);
        jx[e_off + a] += c * dpx - sn * dpy;
        jy[e_off + a] += sn * dpx + c * dpy;
    }
    let ax = acox - phid * phid * rpx - 2.0 * phid * rpdy + c * pddx;
    let ay = acoy - phid * phid * rpy + 2.0 * phid * rpdx + sn * pddx;
    return vec2<f32>(ax, ay);
}

// GPU twin: src/backend/twin.rs fn active_column must change together
fn active_column(ia: u32, i: u32, nq: u32) -> u32 {
    if (ia <= i) {
        return ia;
    }
    return nq + (ia - i - 1u);
}

// GPU twin: src/backend/twin.rs fn accumulate must change together
// The upper triangle as a square loop with a guard: constant trip counts unroll.
fn accumulate(ndof: u32, i: u32, nq: u32, e_end: u32, dm: f32, fx: f32, fy: f32) {
    let n_active = i + 1u + e_end - nq;
    for (var ia = 0u; ia < n_active; ia++) {
        let a = active_column(ia, i, nq);
        let xa = dm * jx[a];
        let ya = dm * jy[a];
        bias[a] += xa * fx + ya * fy;
        if (xa != 0.0 || ya != 0.0) {
            for (var ibb = 0u; ibb < n_active; ibb++) {
                if (ibb >= ia) {
                    let b = active_column(ibb, i, nq);
                    m[a + b * ndof] += xa * jx[b] + ya * jy[b];
                }
            }
        }
    }
}

// GPU twin: src/backend/twin.rs fn add_rotary must change together
fn add_rotary(ndof: u32, i: u32, nq: u32, e_end: u32, inertia: f32) {
    let n_active = i + 1u + e_end - nq;
    for (var ia = 0u; ia < n_active; ia++) {
        let a = active_column(ia, i, nq);
        let va = inertia * a_phi[a];
        if (va != 0.0) {
            for (var ibb = 0u; ibb < n_active; ibb++) {
                if (ibb >= ia) {
                    let b = active_column(ibb, i, nq);
                    m[a + b * ndof] += va * a_phi[b];
                }
            }
        }
    }
}

// GPU twin: src/backend/twin.rs fn mb_link_begin must change together
// Link `i` of the chain into M and the bias, in three parts: the joint and hub here, each
// mass point (mb_point), the tip (mb_link_end). `base_off` is the link's offset in the arm's
// tables. The generated links_mb_model / links_mb_rigid call them with literal arguments.
fn mb_link_begin(rigid: bool, ndof: u32, i: u32, base_off: u32, dim: u32, e_off: u32) {
    let base = tb + base_off;
    mb_phi += coord(rigid, i);
    mb_phid += vel(rigid, i);
    a_phi[i] = 1.0;
    let cs = sin_cos(mb_phi);
    mb_sn = cs.x;
    mb_c = cs.y;
    let hub = tab(base + L_HUB_INERTIA);
    if (hub > 0.0) {
        add_rotary(ndof, i, K_NQ, e_off + dim, hub);
    }
}

// GPU twin: src/backend/twin.rs fn mb_point must change together
// The mass point at table offset `pt_off` (relative to the arm's tables).
fn mb_point(rigid: bool, ndof: u32, i: u32, pt_off: u32, dim: u32, e_off: u32) {
    let pt = tb + pt_off;
    let fs = K_FS != 0u && dim > 0u;
    let av = point_kinematics(rigid, ndof, pt, dim, e_off, fs, mb_c, mb_sn, mb_phid, mb_acox, mb_acoy);
    accumulate(ndof, i, K_NQ, e_off + dim, tab(pt + 1u), av.x, av.y + pj_g);
}

// GPU twin: src/backend/twin.rs fn link_record must change together
// Reals per mass-point record of a link.
fn link_record(dim: u32) -> u32 {
    var rec = 2u + dim;
    if (K_FS != 0u && dim > 0u) {
        rec += dim * dim;
    }
    return rec;
}

// GPU twin: src/backend/twin.rs fn mb_points must change together
fn mb_points(rigid: bool, ndof: u32, i: u32, base_off: u32, dim: u32, e_off: u32, n_points: u32) {
    let rec = link_record(dim);
    for (var p = 0u; p < n_points; p++) {
        mb_point(rigid, ndof, i, base_off + L_HEAD + p * rec, dim, e_off);
    }
}

// GPU twin: src/backend/twin.rs fn mb_link_end must change together
fn mb_link_end(rigid: bool, ndof: u32, i: u32, base_off: u32, dim: u32, e_off: u32, n_points: u32) {
    let base = tb + base_off;
    let fs = K_FS != 0u && dim > 0u;
    let rec = link_record(dim);
    let tip = base + L_HEAD + n_points * rec;
    let av = point_kinematics(rigid, ndof, tip, dim, e_off, fs, mb_c, mb_sn, mb_phid, mb_acox, mb_acoy);
    mb_link_tip(rigid, ndof, i, base, dim, e_off, tip + rec, av);
}

// GPU twin: src/backend/twin.rs fn mb_link_tip must change together
// The end of link i once its tip's acceleration `av` is known (mb_link_end, ex_link): the tip
// mass, the origin of the next link (a_c and the Jacobian), its frame (the tip slope, from the
// row at `row`) and the tip inertia.
fn mb_link_tip(rigid: bool, ndof: u32, i: u32, base: u32, dim: u32, e_off: u32, row: u32, av: vec2<f32>) {
    let nq = K_NQ;
    let e_end = e_off + dim;
    let tip_mass = tab(base + L_TIP_MASS);
    if (tip_mass > 0.0) {
        accumulate(ndof, i, nq, e_end, tip_mass, av.x, av.y + pj_g);
    }
    mb_acox = av.x;
    mb_acoy = av.y;
    let n_active = i + 1u + e_end - nq;
    for (var ia = 0u; ia < n_active; ia++) {
        let kk = active_column(ia, i, nq);
        jox[kk] = jx[kk];
        joy[kk] = jy[kk];
    }
    if (dim > 0u) {
        var slope = 0.0;
        var sloped = 0.0;
        for (var kk = 0u; kk < dim; kk++) {
            let r = tab(row + kk);
            slope += r * coord(rigid, e_off + kk);
            sloped += r * vel(rigid, e_off + kk);
            a_phi[e_off + kk] = r;
        }
        mb_phi += slope;
        mb_phid += sloped;
    }
    let tip_inertia = tab(base + L_TIP_INERTIA);
    if (tip_inertia > 0.0) {
        add_rotary(ndof, i, nq, e_end, tip_inertia);
    }
}

// GPU twin: src/backend/twin.rs fn ex_integrand must change together
// Add k times the integrands of position (cos, sin), velocity (-sin, cos) theta_dot and
// velocity-product acceleration -(cos, sin) theta_dot^2 to pva = [p, v, a].
fn ex_integrand(k: f32, c: f32, sn: f32, td: f32, pva: ptr<function, array<f32, 6>>) {
    (*pva)[0] += k * c;
    (*pva)[1] += k * sn;
    (*pva)[2] -= k * sn * td;
    (*pva)[3] += k * c * td;
    let t2 = k * td * td;
    (*pva)[4] -= c * t2;
    (*pva)[5] -= sn * t2;
}

// GPU twin: src/backend/twin.rs fn ex_compose must change together
// Jacobian rows (into jx, jy) and a_c of a point of an exact link given in the link's base
// frame by pva and the local Jacobian ex_jx, ex_jy (chain.rs Frame::compose).
fn ex_compose(ndof: u32, dim: u32, e_off: u32, pva: array<f32, 6>) -> vec2<f32> {
    let c = mb_c;
    let sn = mb_sn;
    let rpx = c * pva[0] - sn * pva[1];
    let rpy = sn * pva[0] + c * pva[1];
    let rvx = c * pva[2] - sn * pva[3];
    let rvy = sn * pva[2] + c * pva[3];
    for (var kk = 0u; kk < ndof; kk++) {
        jx[kk] = jox[kk] - rpy * a_phi[kk];
        jy[kk] = joy[kk] + rpx * a_phi[kk];
    }
    for (var a = 0u; a < dim; a++) {
        let dx = ex_jx[a];
        let dy = ex_jy[a];
        jx[e_off + a] += c * dx - sn * dy;
        jy[e_off + a] += sn * dx + c * dy;
    }
    let phid = mb_phid;
    let ax = mb_acox - phid * phid * rpx - 2.0 * phid * rvy + c * pva[4] - sn * pva[5];
    let ay = mb_acoy - phid * phid * rpy + 2.0 * phid * rvx + sn * pva[4] + c * pva[5];
    return vec2<f32>(ax, ay);
}

// GPU twin: src/backend/twin.rs fn ex_link must change together
// An exact link's Gauss points and tip into M and the bias, after mb_link_begin (exact.rs
// fn visit composed by chain.rs), then what mb_link_end does after the tip. `ex_off` is the
// link's exact block (EX_*), `n_el` its elements: the element loop is the only loop whose
// trip count is not a structure constant of the inner code.
fn ex_link(rigid: bool, ndof: u32, i: u32, base_off: u32, ex_off: u32, dim: u32, e_off: u32, n_el: u32) {
    let nq = K_NQ;
    let base = tb + base_off;
    let ex = tb + ex_off;
    let g = pj_g;
    let e_end = e_off + dim;
    let hh = tab(ex + EX_H);
    let rho_h = tab(ex + EX_RHO_H);
    for (var a = 0u; a < dim; a++) {
        ex_jbx[a] = 0.0;
        ex_jby[a] = 0.0;
    }
    // [p, v, a] of the element's start
    var b = array<f32, 6>(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (var el = 0u; el < n_el; el++) {
        let rows = ex + EX_ROWS + el * EX_GAUSS * dim;
        for (var q = 0u; q < EX_GAUSS; q++) {
            var th = 0.0;
            var thd = 0.0;
            for (var a = 0u; a < dim; a++) {
                let r = tab(rows + q * dim + a);
                th += r * coord(rigid, e_off + a);
                thd += r * vel(rigid, e_off + a);
            }
            let cs = sin_cos(th);
            ex_c[q] = cs.y;
            ex_s[q] = cs.x;
            ex_td[q] = thd;
        }
        for (var p = 0u; p < EX_GAUSS; p++) {
            var pva = b;
            for (var a = 0u; a < dim; a++) {
                ex_jx[a] = ex_jbx[a];
                ex_jy[a] = ex_jby[a];
            }
            for (var q = 0u; q < EX_GAUSS; q++) {
                let k = hh * tab(ex + EX_A + p * EX_GAUSS + q);
                ex_integrand(k, ex_c[q], ex_s[q], ex_td[q], &pva);
                let kx = -k * ex_s[q];
                let ky = k * ex_c[q];
                for (var a = 0u; a < dim; a++) {
                    let r = tab(rows + q * dim + a);
                    ex_jx[a] += kx * r;
                    ex_jy[a] += ky * r;
                }
            }
            let av = ex_compose(ndof, dim, e_off, pva);
            let dm = rho_h * tab(ex + EX_W + p);
            accumulate(ndof, i, nq, e_end, dm, av.x, av.y + g);
        }
        for (var q = 0u; q < EX_GAUSS; q++) {
            let k = hh * tab(ex + EX_W + q);
            ex_integrand(k, ex_c[q], ex_s[q], ex_td[q], &b);
            let kx = -k * ex_s[q];
            let ky = k * ex_c[q];
            for (var a = 0u; a < dim; a++) {
                let r = tab(rows + q * dim + a);
                ex_jbx[a] += kx * r;
                ex_jby[a] += ky * r;
            }
        }
    }
    // The tip: its point mass, and the origin of the next link (carry J and a_c).
    for (var a = 0u; a < dim; a++) {
        ex_jx[a] = ex_jbx[a];
        ex_jy[a] = ex_jby[a];
    }
    let av = ex_compose(ndof, dim, e_off, b);
    // The tip slope theta(L) is the tip-slope row after the (only) tip record.
    mb_link_tip(rigid, ndof, i, base, dim, e_off, base + L_HEAD + link_record(dim), av);
}

// GPU twin: src/backend/twin.rs fn cl_tensor must change together
// The cubic and quartic terms of a link with foreshortening, contracting T (at `t3`) and Q
// (at `q4`) with its coordinates (compiled.rs fn tensor_terms). Model chain only.
fn cl_tensor(t3: u32, q4: u32, dim: u32, e_off: u32) {
    let d = dim;
    // qe[a,b,c] = sum_k Q_abck e_k
    for (var abc = 0u; abc < d * d * d; abc++) {
        var r = 0.0;
        for (var kk = 0u; kk < d; kk++) {
            r += tab(q4 + abc * d + kk) * x[e_off + kk];
        }
        cl_qe[abc] = r;
    }
    // qee[a,b] = sum_c qe[a,b,c] e_c
    for (var ab = 0u; ab < d * d; ab++) {
        var r = 0.0;
        for (var c = 0u; c < d; c++) {
            r += cl_qe[ab * d + c] * x[e_off + c];
        }
        cl_qee[ab] = r;
    }
    cl_u2 = 0.0;
    cl_uved = 0.0;
    for (var a = 0u; a < d; a++) {
        var r = 0.0;
        var rd = 0.0;
        for (var b = 0u; b < d; b++) {
            r += cl_qee[a * d + b] * x[e_off + b];
            rd += cl_qee[a * d + b] * xd[e_off + b];
        }
        cl_uv[a] = -0.5 * r;
        cl_u2 += 0.25 * x[e_off + a] * r;
        cl_uved -= 0.5 * x[e_off + a] * rd;
    }
    // vv_ij = sum_b qe[i,b,j] e_b
    for (var i = 0u; i < d; i++) {
        for (var j = 0u; j < d; j++) {
            var r = 0.0;
            for (var b = 0u; b < d; b++) {
                r += cl_qe[(i * d + b) * d + j] * x[e_off + b];
            }
            cl_vv[i * d + j] = r;
        }
    }
    // vjedved_j = sum_cd qe[c,d,j] ed_c ed_d
    for (var j = 0u; j < d; j++) {
        var r = 0.0;
        for (var c = 0u; c < d; c++) {
            var rc = 0.0;
            for (var dd = 0u; dd < d; dd++) {
                rc += cl_qe[(c * d + dd) * d + j] * xd[e_off + dd];
            }
            r += xd[e_off + c] * rc;
        }
        cl_vjedved[j] = r;
    }
    // wv_j = T(e, j, e), wdv_j = T(ed, j, e), wedved = T(e, ed, ed)
    cl_wedved = 0.0;
    for (var j = 0u; j < d; j++) {
        cl_wv[j] = 0.0;
        cl_wdv[j] = 0.0;
    }
    for (var a = 0u; a < d; a++) {
        for (var b = 0u; b < d; b++) {
            var te = 0.0;
            var ted = 0.0;
            for (var c = 0u; c < d; c++) {
                let tv = tab(t3 + (a * d + b) * d + c);
                te += tv * x[e_off + c];
                ted += tv * xd[e_off + c];
            }
            cl_wv[b] += x[e_off + a] * te;
            cl_wdv[b] += xd[e_off + a] * te;
            cl_wedved += x[e_off + a] * xd[e_off + b] * ted;
        }
    }
    // un_j = -1/2 T(j, e, e), njved_j = T(j, e, ed)
    for (var j = 0u; j < d; j++) {
        var un = 0.0;
        var nj = 0.0;
        for (var b = 0u; b < d; b++) {
            var te = 0.0;
            var ted = 0.0;
            for (var c = 0u; c < d; c++) {
                let tv = tab(t3 + (j * d + b) * d + c);
                te += tv * x[e_off + c];
                ted += tv * xd[e_off + c];
            }
            un += x[e_off + b] * te;
            nj += x[e_off + b] * ted;
        }
        cl_un[j] = -0.5 * un;
        cl_njved[j] = nj;
    }
}

// GPU twin: src/backend/twin.rs fn cl_link must change together
// Link `i` into M and the bias from its pre-integrated invariants at table offset `inv_off`
// (compiled.rs fn link_stage; the tensor form with foreshortening), and the frame of the
// next link. Called by the generated links_mb_* in place of mb_link_begin .. mb_link_end.
fn cl_link(rigid: bool, ndof: u32, i: u32, base_off: u32, inv_off: u32, dim: u32, e_off: u32, n_points: u32) {
    let nq = K_NQ;
    let d = dim;
    let base = tb + base_off;
    let inv = tb + inv_off;
    let fs = K_FS != 0u && dim > 0u;
    let rec = link_record(dim);
    let tip = base + L_HEAD + n_points * rec;
    let n1 = inv + INV_HEAD;
    let nx = n1 + d;
    let nn = nx + d;
    let s1 = nn + d * d;
    let sx = s1 + d * d;
    let t3 = sx + d * d;
    let q4 = t3 + d * d * d;
    let lm = tab(inv);
    let n_prev = i + 1u + e_off - nq;
    mb_phi += coord(rigid, i);
    mb_phid += vel(rigid, i);
    let phid = mb_phid;
    a_phi[i] = 1.0;
    let cs = sin_cos(mb_phi);
    let sn = cs.x;
    let c = cs.y;
    // Origin Jacobian and acceleration in the link frame.
    for (var ia = 0u; ia < n_prev; ia++) {
        let kk = active_column(ia, i, nq);
        gx[kk] = c * jox[kk] + sn * joy[kk];
        gy[kk] = -sn * jox[kk] + c * joy[kk];
    }
    let g = pj_g;
    let a0x = c * mb_acox + sn * (mb_acoy + g);
    let a0y = -sn * mb_acox + c * (mb_acoy + g);
    // Quadratic terms from the invariants.
    var w1 = 0.0;
    var wd1 = 0.0;
    for (var a = 0u; a < d; a++) {
        w1 += tab(n1 + a) * coord(rigid, e_off + a);
        wd1 += tab(n1 + a) * vel(rigid, e_off + a);
    }
    for (var a = 0u; a < d; a++) {
        var r = 0.0;
        var rd = 0.0;
        for (var b = 0u; b < d; b++) {
            r += tab(nn + a * d + b) * coord(rigid, e_off + b);
            rd += tab(nn + a * d + b) * vel(rigid, e_off + b);
        }
        cl_nne[a] = r;
        cl_nned[a] = rd;
    }
    for (var a = 0u; a < d; a++) {
        var se = 0.0;
        var sed = 0.0;
        var sxe = 0.0;
        var sxed = 0.0;
        if (fs) {
            for (var b = 0u; b < d; b++) {
                se += tab(s1 + a * d + b) * coord(rigid, e_off + b);
                sed += tab(s1 + a * d + b) * vel(rigid, e_off + b);
                sxe += tab(sx + a * d + b) * coord(rigid, e_off + b);
                sxed += tab(sx + a * d + b) * vel(rigid, e_off + b);
            }
        }
        cl_se[a] = se;
        cl_sed[a] = sed;
        cl_sxe[a] = sxe;
        cl_sxed[a] = sxed;
    }
    if (fs) {
        cl_tensor(t3, q4, d, e_off);
    } else {
        for (var a = 0u; a < d; a++) {
            cl_uv[a] = 0.0;
            cl_wv[a] = 0.0;
            cl_un[a] = 0.0;
            cl_vjedved[a] = 0.0;
            cl_wdv[a] = 0.0;
            cl_njved[a] = 0.0;
            for (var b = 0u; b < d; b++) {
                cl_vv[a * d + b] = 0.0;
            }
        }
        cl_u2 = 0.0;
        cl_uved = 0.0;
        cl_wedved = 0.0;
    }
    var e_se = 0.0;
    var e_sxe = 0.0;
    var e_nne = 0.0;
    var e_sed = 0.0;
    var ed_sed = 0.0;
    var e_sxed = 0.0;
    var e_nned = 0.0;
    for (var a = 0u; a < d; a++) {
        let e = coord(rigid, e_off + a);
        let ed = vel(rigid, e_off + a);
        e_se += e * cl_se[a];
        e_sxe += e * cl_sxe[a];
        e_nne += e * cl_nne[a];
        e_sed += e * cl_sed[a];
        ed_sed += ed * cl_sed[a];
        e_sxed += e * cl_sxed[a];
        e_nned += e * cl_nned[a];
    }
    let ubar = -0.5 * e_se;
    let pbx = tab(inv + 1u) + ubar;
    let pby = w1;
    let ipp = tab(inv + 2u) - e_sxe + cl_u2 + e_nne + tab(base + L_HUB_INERTIA);
    let pdbx = -e_sed;
    let pdby = wd1;
    let pddbx = -ed_sed;
    let p_pd = -e_sxed - cl_uved + e_nned;
    let ep_pdd = cl_wedved;
    // F = int a_c dm in the link frame, H = int (E p).a_c dm.
    let fx = lm * a0x - phid * phid * pbx - 2.0 * phid * pdby + pddbx;
    let fy = lm * a0y - phid * phid * pby + 2.0 * phid * pdbx;
    let epx = -pby;
    let epy = pbx;
    let h = epx * a0x + epy * a0y + 2.0 * phid * p_pd + ep_pdd;
    // Rows and columns that move the frame.
    for (var ia = 0u; ia < n_prev; ia++) {
        let kk = active_column(ia, i, nq);
        let gxk = gx[kk];
        let gyk = gy[kk];
        let ak = a_phi[kk];
        bias[kk] += gxk * fx + gyk * fy + ak * h;
        let gpk = gxk * epx + gyk * epy;
        for (var ib = 0u; ib < n_prev; ib++) {
            if (ib >= ia) {
                let q = active_column(ib, i, nq);
                let gxq = gx[q];
                let gyq = gy[q];
                let aq = a_phi[q];
                let gpq = gxq * epx + gyq * epy;
                m[kk + q * ndof] += lm * (gxk * gxq + gyk * gyq) + aq * gpk + ak * gpq + ak * aq * ipp;
            }
        }
        for (var j = 0u; j < d; j++) {
            // int P_j dm = (-(S1 e)_j, N1_j); int (E p).P_j = wv + nx + un
            let epp = cl_wv[j] + tab(nx + j) + cl_un[j];
            m[kk + (e_off + j) * ndof] += -gxk * cl_se[j] + gyk * tab(n1 + j) + ak * epp;
        }
    }
    // The link's own elastic rows.
    for (var a = 0u; a < d; a++) {
        let row = e_off + a;
        let pp = -cl_sxe[a] - cl_uv[a] + cl_nne[a];
        let pepd = cl_wdv[a] - cl_njved[a];
        let ppdd = cl_vjedved[a];
        bias[row] += -cl_se[a] * a0x + tab(n1 + a) * a0y - phid * phid * pp + 2.0 * phid * pepd + ppdd;
        for (var b = 0u; b < d; b++) {
            if (b >= a) {
                m[row + (e_off + b) * ndof] += tab(nn + a * d + b) + cl_vv[a * d + b];
            }
        }
    }
    // The tip: origin of the next link.
    var ut = 0.0;
    var wt = 0.0;
    var wdt = 0.0;
    var udt = 0.0;
    var uddt = 0.0;
    for (var a = 0u; a < d; a++) {
        wt += tab(tip + 2u + a) * coord(rigid, e_off + a);
        wdt += tab(tip + 2u + a) * vel(rigid, e_off + a);
    }
    if (fs) {
        for (var a = 0u; a < d; a++) {
            var r = 0.0;
            var rd = 0.0;
            for (var b = 0u; b < d; b++) {
                r += tab(tip + 2u + d + a * d + b) * coord(rigid, e_off + b);
                rd += tab(tip + 2u + d + a * d + b) * vel(rigid, e_off + b);
            }
            cl_vt[a] = r;
            ut -= 0.5 * coord(rigid, e_off + a) * r;
            udt -= r * vel(rigid, e_off + a);
            uddt -= vel(rigid, e_off + a) * rd;
        }
    }
    let px = tab(base + L_LENGTH) + ut;
    let py = wt;
    let rpx = c * px - sn * py;
    let rpy = sn * px + c * py;
    let rpdx = c * udt - sn * wdt;
    let rpdy = sn * udt + c * wdt;
    for (var ia = 0u; ia < n_prev; ia++) {
        let kk = active_column(ia, i, nq);
        jox[kk] -= rpy * a_phi[kk];
        joy[kk] += rpx * a_phi[kk];
    }
    for (var a = 0u; a < d; a++) {
        var dpx = 0.0;
        if (fs) {
            dpx = -cl_vt[a];
        }
        let dpy = tab(tip + 2u + a);
        jox[e_off + a] = c * dpx - sn * dpy;
        joy[e_off + a] = sn * dpx + c * dpy;
    }
    mb_acox += -phid * phid * rpx - 2.0 * phid * rpdy + c * uddt;
    mb_acoy += -phid * phid * rpy + 2.0 * phid * rpdx + sn * uddt;
    if (d > 0u) {
        var slope = 0.0;
        var sloped = 0.0;
        for (var a = 0u; a < d; a++) {
            let r = tab(tip + rec + a);
            slope += r * coord(rigid, e_off + a);
            sloped += r * vel(rigid, e_off + a);
            a_phi[e_off + a] = r;
        }
        mb_phi += slope;
        mb_phid += sloped;
    }
    let tip_inertia = tab(base + L_TIP_INERTIA);
    if (tip_inertia > 0.0) {
        add_rotary(ndof, i, nq, e_off + d, tip_inertia);
    }
}

// GPU twin: src/backend/twin.rs fn mass_and_bias must change together
fn mass_and_bias(rigid: bool) {
    var ndof = K_NDOF;
    if (rigid) {
        ndof = K_NQ;
    }
    for (var b = 0u; b < ndof; b++) {
        for (var a = 0u; a < ndof; a++) {
            m[a + b * ndof] = 0.0;
        }
    }
    for (var kk = 0u; kk < ndof; kk++) {
        bias[kk] = 0.0;
        jox[kk] = 0.0;
        joy[kk] = 0.0;
        a_phi[kk] = 0.0;
    }
    mb_acox = 0.0;
    mb_acoy = 0.0;
    mb_phi = 0.0;
    mb_phid = 0.0;
    if (rigid) {
        links_mb_rigid();
    } else {
        links_mb_model();
    }
    for (var b = 0u; b < ndof; b++) {
        for (var a = 0u; a < ndof; a++) {
            if (a > b) {
                m[a + b * ndof] = m[b + a * ndof];
            }
        }
    }
}

// GPU twin: src/backend/twin.rs fn force_link must change together
// Called by the generated links_forces for the flexible links only.
fn force_link(base_off: u32, dim: u32, o: u32, n_points: u32) {
    let base = tb + base_off;
    var rec = 2u + dim;
    if (K_FS != 0u) {
        rec += dim * dim;
    }
    let stiff = base + L_HEAD + (n_points + 1u) * rec + dim;
    let beta = tab(base + L_DAMPING_BETA);
    for (var a = 0u; a < dim; a++) {
        var f = 0.0;
        for (var b = 0u; b < dim; b++) {
            let kab = tab(stiff + a * dim + b);
            f += kab * (x[o + b] + beta * xd[o + b]);
        }
        forces[o + a] = -f;
    }
}

// GPU twin: src/backend/twin.rs fn applied_forces must change together
fn applied_forces(zero_tau: bool) {
    for (var j = 0u; j < K_NQ; j++) {
        var tq = tau[j];
        if (zero_tau) {
            tq = 0.0;
        }
        forces[j] = tq - pj_kf[j] * x[j] - pj_friction[j] * xd[j];
    }
    links_forces();
}

// GPU twin: src/backend/twin.rs fn inverse_dynamics must change together
fn inverse_dynamics() {
    mass_and_bias(true);
    let n = K_NQ;
    for (var a = 0u; a < n; a++) {
        var t = bias[a] + pj_kf[a] * q_ref[a] + pj_friction[a] * qd_ref[a];
        for (var b = 0u; b < n; b++) {
            t += m[a + b * n] * qdd_ref[b];
        }
        tau[a] = t;
    }
}

// GPU twin: src/backend/twin.rs fn cholesky_solve must change together
// In-place Cholesky of the block `off..off + n` of m (stride ndof) and solve of xdd there.
// Returns -1, or the index of the first non-positive pivot. Systems larger than
// CHOLESKY_UNROLL_MAX use this loop form; smaller ones the generated fn cholesky_model,
// which performs the very same operations in the same order, unrolled.
fn cholesky_solve(ndof: u32, off: u32, n: u32) -> i32 {
    for (var j = 0u; j < n; j++) {
        let jj = (off + j) + (off + j) * ndof;
        var d = m[jj];
        for (var kk = 0u; kk < j; kk++) {
            let jk = (off + j) + (off + kk) * ndof;
            d -= m[jk] * m[jk];
        }
        if (d <= 0.0 || !is_finite(d)) {
            return i32(j);
        }
        d = sqrt(d);
        m[jj] = d;
        for (var i = j + 1u; i < n; i++) {
            var v = m[(off + i) + (off + j) * ndof];
            for (var kk = 0u; kk < j; kk++) {
                v -= m[(off + i) + (off + kk) * ndof] * m[(off + j) + (off + kk) * ndof];
            }
            m[(off + i) + (off + j) * ndof] = v / d;
        }
    }
    for (var i = 0u; i < n; i++) {
        var v = xdd[off + i];
        for (var kk = 0u; kk < i; kk++) {
            v -= m[(off + i) + (off + kk) * ndof] * xdd[off + kk];
        }
        xdd[off + i] = v / m[(off + i) + (off + i) * ndof];
    }
    for (var ii = n; ii > 0u; ii--) {
        let i = ii - 1u;
        var v = xdd[off + i];
        for (var kk = i + 1u; kk < n; kk++) {
            v -= m[(off + kk) + (off + i) * ndof] * xdd[off + kk];
        }
        xdd[off + i] = v / m[(off + i) + (off + i) * ndof];
    }
    return -1;
}

// GPU twin: src/backend/twin.rs fn evaluate must change together
fn evaluate(t: f32, piece: u32) -> i32 {
    let n = K_NDOF;
    let nq = K_NQ;
    traj_eval(t, piece);
    inverse_dynamics();
    let prescribed = K_MODE == MODE_PRESCRIBED;
    if (prescribed) {
        let ne = n - nq;
        for (var j = 0u; j < nq; j++) {
            x[j] = q_ref[j];
            xd[j] = qd_ref[j];
        }
        for (var a = 0u; a < ne; a++) {
            x[nq + a] = ytmp[a];
            xd[nq + a] = ytmp[ne + a];
        }
    } else {
        for (var a = 0u; a < n; a++) {
            x[a] = ytmp[a];
            xd[a] = ytmp[n + a];
        }
        if (K_MODE == MODE_PD) {
            for (var j = 0u; j < nq; j++) {
                tau[j] += pj_kp[j] * (q_ref[j] - x[j]) + pj_kd[j] * (qd_ref[j] - xd[j]);
            }
        }
    }
    mass_and_bias(false);
    applied_forces(prescribed);
    for (var a = 0u; a < n; a++) {
        forces[a] -= bias[a];
    }
    if (prescribed) {
        let ne = n - nq;
        for (var a = 0u; a < ne; a++) {
            var r = forces[nq + a];
            for (var j = 0u; j < nq; j++) {
                r -= m[(nq + a) + j * n] * qdd_ref[j];
            }
            xdd[nq + a] = r;
        }
        let p = cholesky_model();
        if (p >= 0) {
            return p;
        }
        for (var j = 0u; j < nq; j++) {
            xdd[j] = qdd_ref[j];
        }
        for (var j = 0u; j < nq; j++) {
            var tq = -forces[j];
            for (var b = 0u; b < n; b++) {
                tq += m[j + b * n] * xdd[b];
            }
            tau[j] = tq;
        }
    } else {
        for (var a = 0u; a < n; a++) {
            xdd[a] = forces[a];
        }
        let p = cholesky_model();
        if (p >= 0) {
            return p;
        }
    }
    return -1;
}

// GPU twin: src/backend/twin.rs fn rhs must change together
fn rhs(t: f32, piece: u32) -> i32 {
    let p = evaluate(t, piece);
    if (p >= 0) {
        return p;
    }
    let n = K_NDOF;
    let nq = K_NQ;
    var half = n;
    var first = 0u;
    if (K_MODE == MODE_PRESCRIBED) {
        half = n - nq;
        first = nq;
    }
    for (var a = 0u; a < half; a++) {
        k[a] = ytmp[half + a];
        k[half + a] = xdd[first + a];
    }
    return -1;
}

// GPU twin: src/backend/twin.rs fn td_link must change together
// Called by the generated links_td_model / links_td_rigid with literal arguments.
fn td_link(rigid: bool, i: u32, base_off: u32, dim: u32, e_off: u32, n_points: u32) {
    let base = tb + base_off;
    td_phi += coord(rigid, i);
    let fs = K_FS != 0u && dim > 0u;
    var rec = 2u + dim;
    if (fs) {
        rec += dim * dim;
    }
    let tip = base + L_HEAD + n_points * rec;
    var w = 0.0;
    for (var a = 0u; a < dim; a++) {
        w += tab(tip + 2u + a) * coord(rigid, e_off + a);
    }
    var u = 0.0;
    if (fs) {
        var accu = 0.0;
        for (var a = 0u; a < dim; a++) {
            var r = 0.0;
            for (var b = 0u; b < dim; b++) {
                r += tab(tip + 2u + dim + a * dim + b) * coord(rigid, e_off + b);
            }
            accu += coord(rigid, e_off + a) * r;
        }
        u = -0.5 * accu;
    }
    td_link_tip(rigid, i, tip + rec, dim, e_off, tab(base + L_LENGTH) + u, w);
}

// GPU twin: src/backend/twin.rs fn td_link_tip must change together
// The end of td_link and ex_td_link: the tip at (px, py) in the link's base frame into the
// arm's, the next frame turned by the tip slope (the row at `row`), and the deflection py.
fn td_link_tip(rigid: bool, i: u32, row: u32, dim: u32, e_off: u32, px: f32, py: f32) {
    let cs = sin_cos(td_phi);
    td_ox += cs.y * px - cs.x * py;
    td_oy += cs.x * px + cs.y * py;
    var slope = 0.0;
    for (var a = 0u; a < dim; a++) {
        slope += tab(row + a) * coord(rigid, e_off + a);
    }
    td_phi += slope;
    if (!rigid) {
        defl[i] = py;
    }
}

// GPU twin: src/backend/twin.rs fn ex_td_link must change together
// td_link of an exact link: its tip r(L) = int_0^L (cos theta, sin theta) by the Gauss rule
// of each element (exact.rs fn tip_position); the deflection is its y.
fn ex_td_link(rigid: bool, i: u32, base_off: u32, ex_off: u32, dim: u32, e_off: u32, n_el: u32) {
    let base = tb + base_off;
    let ex = tb + ex_off;
    td_phi += coord(rigid, i);
    let tip = base + L_HEAD;
    let rec = link_record(dim);
    let hh = tab(ex + EX_H);
    var px = 0.0;
    var py = 0.0;
    for (var el = 0u; el < n_el; el++) {
        let rows = ex + EX_ROWS + el * EX_GAUSS * dim;
        for (var q = 0u; q < EX_GAUSS; q++) {
            var th = 0.0;
            for (var a = 0u; a < dim; a++) {
                th += tab(rows + q * dim + a) * coord(rigid, e_off + a);
            }
            let cs = sin_cos(th);
            let kq = hh * tab(ex + EX_W + q);
            px += kq * cs.y;
            py += kq * cs.x;
        }
    }
    td_link_tip(rigid, i, tip + rec, dim, e_off, px, py);
}

// GPU twin: src/backend/twin.rs fn tip_and_deflections must change together
fn tip_and_deflections(rigid: bool) -> vec2<f32> {
    td_ox = 0.0;
    td_oy = 0.0;
    td_phi = 0.0;
    if (rigid) {
        links_td_rigid();
    } else {
        links_td_model();
    }
    return vec2<f32>(td_ox, td_oy);
}

// GPU twin: src/backend/twin.rs fn stress_link must change together
// Called by the generated links_stress with literal arguments.
fn stress_link(i: u32, base_off: u32, dim: u32, e_off: u32, n_points: u32, n_curv: u32) {
    let base = tb + base_off;
    let fs = K_FS != 0u && dim > 0u;
    var rec = 2u + dim;
    if (fs) {
        rec += dim * dim;
    }
    let curv = base + L_HEAD + (n_points + 1u) * rec + dim + dim * dim;
    var kmax = 0.0;
    for (var r = 0u; r < n_curv; r++) {
        var v = 0.0;
        for (var a = 0u; a < dim; a++) {
            v += tab(curv + r * dim + a) * x[e_off + a];
        }
        kmax = max(kmax, abs(v));
    }
    stress[i] = tab(base + L_STRESS_SCALE) * kmax;
}

// GPU twin: src/backend/twin.rs fn kahan_add must change together
// Compensated sum + v: returns (new sum, new compensation).
// The sum goes through an opaque identity (xor with a uniform zero), so that a compiler that
// reassociates floating point (lavapipe does) cannot prove `(t - sum) - yv == 0`.
fn kahan_add(sum: f32, c: f32, v: f32) -> vec2<f32> {
    let yv = v - c;
    let t = bitcast<f32>(bitcast<u32>(sum + yv) ^ chunk.zero);
    return vec2<f32>(t, (t - sum) - yv);
}

fn fail(code: u32, t: f32, index: u32, value: f32) {
    si[I_STATUS] = code;
    si[I_FAIL_INDEX] = index;
    sr[S_FAIL_T] = t;
    sr[S_FAIL_VALUE] = value;
}

// GPU twin: src/backend/twin.rs fn observe must change together
fn observe(t: f32, h_step: f32, in_move: bool, at_tf: bool) -> bool {
    let nq = K_NQ;
    let tip = tip_and_deflections(false);
    let tip_r = tip_and_deflections(true);
    links_stress();
    for (var j = 0u; j < nq; j++) {
        let err = x[j] - q_ref[j];
        if (abs(err) > RUNAWAY_JOINT_ERROR) {
            fail(OUT_RUNAWAY_JOINT, t, j, err);
            return false;
        }
        if (abs(defl[j]) > pj_length[j]) {
            fail(OUT_RUNAWAY_DEFL, t, j, defl[j]);
            return false;
        }
    }
    let dx = tip.x - tip_r.x;
    let dy = tip.y - tip_r.y;
    let tip_err = sqrt(dx * dx + dy * dy);
    if (in_move) {
        for (var j = 0u; j < nq; j++) {
            sr[S_ERR_MAX + j] = max(sr[S_ERR_MAX + j], abs(x[j] - q_ref[j]));
        }
        sr[S_TIP_ERR_MAX] = max(sr[S_TIP_ERR_MAX], tip_err);
    }
    if (at_tf) {
        for (var j = 0u; j < nq; j++) {
            sr[S_PAPER_ERR + j] = 100.0 * abs(x[j] - q_ref[j]) / par(P_PAPER_REF + j);
        }
        sr[S_TIP_ERR_TF] = tip_err;
        si[I_HAS_TF] = 1u;
    } else if (!in_move) {
        let rx = tip.x - pj_rest_tip[0];
        let ry = tip.y - pj_rest_tip[1];
        let rest_err = sqrt(rx * rx + ry * ry);
        sr[S_RESIDUAL] = max(sr[S_RESIDUAL], rest_err);
        sr[S_RESIDUAL_RIGID] = max(sr[S_RESIDUAL_RIGID], tip_err);
        if (rest_err > pj_settle_band) {
            sr[S_LAST_OUT] = t;
            si[I_HAS_LAST_OUT] = 1u;
        }
    }
    for (var j = 0u; j < nq; j++) {
        sr[S_DEFL_MAX + j] = max(sr[S_DEFL_MAX + j], abs(defl[j]));
        sr[S_STRESS_MAX + j] = max(sr[S_STRESS_MAX + j], stress[j]);
        sr[S_TAU_PEAK + j] = max(sr[S_TAU_PEAK + j], abs(tau[j]));
    }
    if (si[I_OBSERVED] > 0u) {
        for (var j = 0u; j < nq; j++) {
            let tau0 = sr[S_PREV_TAU + j];
            let qd0 = sr[S_PREV_QD + j];
            // Each step closed with the torque's limit from inside it (S_TAU_LEFT).
            let tau1 = sr[S_TAU_LEFT + j];
            let sq = kahan_add(sr[S_TAU_SQ + j], sr[S_TAU_SQ_C + j], 0.5 * h_step * (tau0 * tau0 + tau1 * tau1));
            sr[S_TAU_SQ + j] = sq.x;
            sr[S_TAU_SQ_C + j] = sq.y;
            let p0 = tau0 * qd0;
            let p1 = tau1 * xd[j];
            let wn = kahan_add(sr[S_WORK_NET], sr[S_WORK_NET_C], 0.5 * h_step * (p0 + p1));
            sr[S_WORK_NET] = wn.x;
            sr[S_WORK_NET_C] = wn.y;
            let wp = kahan_add(sr[S_WORK_POS], sr[S_WORK_POS_C], 0.5 * h_step * (max(p0, 0.0) + max(p1, 0.0)));
            sr[S_WORK_POS] = wp.x;
            sr[S_WORK_POS_C] = wp.y;
        }
    }
    sr[S_PREV_T] = t;
    for (var j = 0u; j < nq; j++) {
        sr[S_PREV_TAU + j] = tau[j];
        sr[S_PREV_QD + j] = xd[j];
    }
    si[I_OBSERVED] += 1u;
    return true;
}

fn ytmp_non_finite() -> i32 {
    for (var a = 0u; a < K_LEN; a++) {
        if (!is_finite(ytmp[a])) {
            return i32(a);
        }
    }
    return -1;
}

fn y_non_finite() -> i32 {
    for (var a = 0u; a < K_LEN; a++) {
        if (!is_finite(y[a])) {
            return i32(a);
        }
    }
    return -1;
}

// GPU twin: src/backend/twin.rs fn load_params must change together
// The per-job reals the stage loop reads, into registers.
fn load_params() {
    pj_g = par(P_G);
    pj_traj_t_f = par(P_TRAJ_T_F);
    pj_settle_band = par(P_SETTLE_BAND);
    pj_rest_tip[0] = par(P_REST_TIP);
    pj_rest_tip[1] = par(P_REST_TIP + 1u);
    for (var j = 0u; j < K_NQ; j++) {
        pj_q0[j] = par(P_Q_START + j);
        pj_q1[j] = par(P_Q_END + j);
        pj_accel[j] = par(P_ACCEL + j);
        pj_vm[j] = par(P_VM + j);
        pj_t_acc[j] = par(P_T_ACC + j);
        pj_tf_j[j] = par(P_TF_J + j);
        pj_kf[j] = par(P_KF + j);
        pj_friction[j] = par(P_FRICTION + j);
        pj_kp[j] = par(P_KP + j);
        pj_kd[j] = par(P_KD + j);
        pj_length[j] = par(P_LENGTH + j);
    }
}

// GPU twin: src/backend/twin.rs fn load_state must change together
// The persisted state into registers: the RK4 vectors, the metric accumulators, the counters.
fn load_state() {
    let n = chunk.n_jobs;
    for (var a = 0u; a < K_LEN; a++) {
        y[a] = state_r[(S_Y + a) * n + jid];
        yc[a] = state_r[(S_YC + a) * n + jid];
        k1[a] = state_r[(S_K1 + a) * n + jid];
        acc[a] = state_r[(S_ACC + a) * n + jid];
        ytmp[a] = state_r[(S_YTMP + a) * n + jid];
    }
    for (var f = 0u; f < S_PER_JOINT_FIELDS; f++) {
        for (var j = 0u; j < K_NQ; j++) {
            let o = S_ERR_MAX + f * MAX_JOINTS + j;
            sr[o] = state_r[o * n + jid];
        }
    }
    for (var o = S_TIP_ERR_MAX; o < S_ACC; o++) {
        sr[o] = state_r[o * n + jid];
    }
    for (var o = 0u; o < I_LEN; o++) {
        si[o] = state_i[o * n + jid];
    }
}

// GPU twin: src/backend/twin.rs fn store_state must change together
fn store_state() {
    let n = chunk.n_jobs;
    for (var a = 0u; a < K_LEN; a++) {
        state_r[(S_Y + a) * n + jid] = y[a];
        state_r[(S_YC + a) * n + jid] = yc[a];
        state_r[(S_K1 + a) * n + jid] = k1[a];
        state_r[(S_ACC + a) * n + jid] = acc[a];
        state_r[(S_YTMP + a) * n + jid] = ytmp[a];
    }
    for (var f = 0u; f < S_PER_JOINT_FIELDS; f++) {
        for (var j = 0u; j < K_NQ; j++) {
            let o = S_ERR_MAX + f * MAX_JOINTS + j;
            state_r[o * n + jid] = sr[o];
        }
    }
    for (var o = S_TIP_ERR_MAX; o < S_ACC; o++) {
        state_r[o * n + jid] = sr[o];
    }
    for (var o = 0u; o < I_LEN; o++) {
        state_i[o * n + jid] = si[o];
    }
}

// GPU twin: src/backend/twin.rs fn run_chunk must change together
fn run_chunk(budget: u32) {
    load_params();
    load_state();
    let n_segments = hdr(H_N_SEGMENTS);
    var done = 0u;
    loop {
        if (si[I_STATUS] != OUT_RUNNING || done >= budget) {
            break;
        }
        let seg = si[I_SEG];
        if (si[I_STARTED] != 0u && seg + 1u >= n_segments) {
            si[I_STATUS] = OUT_COMPLETED;
            break;
        }
        if (!rk4_stage(seg)) {
            break;
        }
        done += 1u;
    }
    store_state();
}

// GPU twin: src/backend/twin.rs fn rk4_stage must change together
// One evaluation of the right-hand side and what follows it. Before the first step: the
// initial state and its observation at t = 0. Then per step, I_SUB = 0, 1, 2 evaluate k2,
// k3, k4 (the last one followed by the compensated update of y), I_SUB = 3 evaluates and
// observes the new state, which is also the next step's first stage. One call site of rhs,
// so the compiled kernel holds one copy of it.
fn rk4_stage(seg: u32) -> bool {
    let started = si[I_STARTED] != 0u;
    let sub = si[I_SUB];
    var ts = 0.0;
    var piece = hdr(H_SEG_PIECE);
    var hh = 0.0;
    var half_h = 0.0;
    var observing = true;
    var in_move = true;
    var at_tf = false;
    // Sub 3 at the end of a segment whose next one has other pieces: the torque of the closing
    // step at the new state (the reference jumps here), kept for the integrals; sub 4 observes.
    var closing = false;
    if (!started) {
        for (var a = 0u; a < K_LEN; a++) {
            y[a] = 0.0;
            yc[a] = 0.0;
        }
        var first = 0u;
        if (K_MODE == MODE_PRESCRIBED) {
            first = K_NQ;
        }
        for (var a = 0u; a < K_LEN / 2u; a++) {
            y[a] = par(P_X0 + first + a);
        }
        si[I_STARTED] = 1u;
        for (var a = 0u; a < K_LEN; a++) {
            ytmp[a] = y[a];
        }
    } else {
        let n_steps = hdr(H_SEG_STEPS + seg);
        let i = si[I_STEP_IN_SEG];
        let t0 = par(P_SEG_T0 + seg);
        let hs = par(P_SEG_H + seg);
        let last = i + 1u == n_steps;
        let t = t0 + f32(i) * hs;
        var t_next = t0 + f32(i + 1u) * hs;
        if (last) {
            t_next = par(P_SEG_T1 + seg);
        }
        hh = t_next - t;
        half_h = 0.5 * hh;
        piece = hdr(H_SEG_PIECE + seg);
        if (sub == 0u) {
            let max_steps = hdr(H_MAX_STEPS);
            if (si[I_STEPS] >= max_steps) {
                fail(OUT_TOO_MANY_STEPS, t, max_steps, 0.0);
                return false;
            }
            for (var a = 0u; a < K_LEN; a++) {
                acc[a] = k1[a];
                ytmp[a] = y[a] + half_h * k1[a];
            }
        }
        if (sub < 3u) {
            observing = false;
            ts = t + half_h;
            if (sub == 2u) {
                ts = t_next;
            }
            let bad = ytmp_non_finite();
            if (bad >= 0) {
                fail(OUT_NON_FINITE, ts, u32(bad), ytmp[u32(bad)]);
                return false;
            }
        } else if (sub == 3u && last && hdr(H_SEG_PIECE + seg + 1u) != piece) {
            ts = t_next;
            closing = true;
            observing = false;
        } else {
            // The observation after the step is also the next step's first stage.
            ts = t_next;
            si[I_STEPS] += 1u;
            if (last) {
                si[I_SEG] = seg + 1u;
                si[I_STEP_IN_SEG] = 0u;
                piece = hdr(H_SEG_PIECE + seg + 1u);
            } else {
                si[I_STEP_IN_SEG] = i + 1u;
            }
            si[I_SUB] = 0u;
            let tf_seg = hdr(H_TF_SEGMENT);
            in_move = seg <= tf_seg;
            at_tf = last && seg == tf_seg;
        }
    }
    let p = rhs(ts, piece);
    if (p >= 0) {
        if (observing || closing) {
            fail(OUT_PIVOT_OBSERVER, ts, u32(p), 0.0);
        } else {
            fail(OUT_PIVOT, ts, u32(p), 0.0);
        }
        return false;
    }
    if (closing) {
        for (var j = 0u; j < K_NQ; j++) {
            sr[S_TAU_LEFT + j] = tau[j];
        }
        si[I_SUB] = 4u;
        return true;
    }
    if (observing) {
        for (var a = 0u; a < K_LEN; a++) {
            k1[a] = k[a];
        }
        if (sub != 4u) {
            for (var j = 0u; j < K_NQ; j++) {
                sr[S_TAU_LEFT + j] = tau[j];
            }
        }
        return observe(ts, hh, in_move, at_tf);
    }
    for (var a = 0u; a < K_LEN; a++) {
        if (sub == 2u) {
            acc[a] += k[a];
        } else {
            acc[a] += 2.0 * k[a];
            var w = hh;
            if (sub == 0u) {
                w = half_h;
            }
            ytmp[a] = y[a] + w * k[a];
        }
    }
    if (sub == 2u) {
        let sixth = hh / 6.0;
        for (var a = 0u; a < K_LEN; a++) {
            let r = kahan_add(y[a], yc[a], sixth * acc[a]);
            y[a] = r.x;
            yc[a] = r.y;
        }
        let bad_y = y_non_finite();
        if (bad_y >= 0) {
            fail(OUT_NON_FINITE, ts, u32(bad_y), y[u32(bad_y)]);
            return false;
        }
        for (var a = 0u; a < K_LEN; a++) {
            ytmp[a] = y[a];
        }
    }
    si[I_SUB] = sub + 1u;
    return true;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let job = (wg.y * chunk.groups_x + wg.x) * WORKGROUP_SIZE + li;
    if (job >= chunk.n_jobs) {
        return;
    }
    jid = job;
    if (state_i[I_STATUS * chunk.n_jobs + job] != OUT_RUNNING) {
        return;
    }
    // One arm for the whole batch: every table address is then uniform (a scalar load).
    if (K_SHARED_TABLES != 0u) {
        tb = 0u;
    } else {
        tb = hdr(H_TABLE_BASE);
    }
    run_chunk(chunk.budget);
    // Mesa's lavapipe (gallivm) ends every loop once a shader has run 65535 loop iterations
    // in all; a loop that then stops short means this dispatch computed garbage. The host
    // sizes dispatches to stay far below that and reruns with smaller ones if this fires.
    var trips = 0u;
    for (var c = 0u; c < chunk.canary; c++) {
        trips += 1u;
    }
    if (trips != chunk.canary) {
        state_i[I_CANARY * chunk.n_jobs + job] = 1u;
    }
}
