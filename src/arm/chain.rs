//! Equations of motion of a planar chain of rigid and flexible links, from the
//! Jacobian-quadrature (d'Alembert) form of docs/physics.md. It knows nothing of time integration.
//!
//! Generalized coordinates `x = [q_1..q_n, e_1, .., e_k]`. For every body (beam material at
//! Gauss points, tip point masses, hub and tip rotary inertias) we build the Jacobian `J` of
//! its position and the velocity-product acceleration `a_c = Jdot xd`, then accumulate
//! `M = sum dm J^T J` and `bias = sum dm J^T (a_c + [0, g])`, so that
//! `M xdd = B tau - k_f q - b qd - K e - C ed - bias`.
//!
//! Quadrature: on a flexible element `w` is cubic and the foreshortening `u` is of degree 5, so
//! the integrands of `M` and `bias` are polynomials of degree at most 10: 6 Gauss points per
//! element are exact (4 without foreshortening, degree 6). A rigid link has positions linear in
//! `x`: 2 points over the link are exact.

use super::beam::{gauss_legendre_unit, BeamFe, BeamProps};
use super::exact::{ExactLink, ExactScratch, ExactTables, LocalPoint};
use super::{ArmParams, Kinematics, LinkParams};
use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};

/// One material sample of a link: where it is, how much mass it stands for, and the linear maps
/// from the link's elastic coordinates to `w(x)` and to `S(x)` (foreshortening).
#[derive(Debug, Clone)]
struct MassPoint {
    x: f64,
    dm: f64,
    w_row: Vec<f64>,
    /// `S(x)` row-major, `dim * dim`; empty when foreshortening is off or the link is rigid.
    s: Vec<f64>,
}

/// A link as the chain sees it.
#[derive(Debug, Clone)]
pub struct LinkModel {
    pub length: f64,
    pub flexible: bool,
    /// index of the first elastic coordinate of this link in `x`
    pub e_off: usize,
    /// number of elastic coordinates (0 for a rigid link)
    pub dim: usize,
    points: Vec<MassPoint>,
    tip: MassPoint,
    /// maps elastic coordinates to the tip slope `w'(L)`
    tip_slope: Vec<f64>,
    pub tip_mass: f64,
    pub tip_inertia: f64,
    /// hub inertia of the joint at the base of this link, turning with the link's base frame
    pub hub_inertia: f64,
    /// elastic stiffness, `dim` square (modal: `Phi^T K Phi`)
    pub stiffness: DMatrix<f64>,
    /// Rayleigh factor: `C = beta K`
    pub damping_beta: f64,
    /// rows mapping elastic coordinates to `w''` at both ends of every element
    curvature_rows: Vec<Vec<f64>>,
    pub e_modulus: f64,
    pub outer_fibre: f64,
    pub yield_strength: Option<f64>,
    /// first clamped-free frequency with what the link carries at its tip, rad/s (flexible only)
    pub omega1: f64,
    pub mass: f64,
    /// The geometrically exact kinematics (`src/arm/exact.rs`), when the link has them: then
    /// `points` and `tip` are not used by this file (they keep the floating link's tables, which
    /// only the compiled form and the GPU packer read, and neither takes an exact link).
    exact: Option<ExactLink>,
}

/// A read-only view of one mass point, for packing the GPU tables (`crate::backend::packed`).
#[derive(Debug, Clone, Copy)]
pub struct MassPointView<'a> {
    pub x: f64,
    pub dm: f64,
    pub w_row: &'a [f64],
    /// `S(x)` row-major, `dim * dim`; empty when foreshortening is off or the link is rigid
    pub s: &'a [f64],
}

impl MassPoint {
    fn view(&self) -> MassPointView<'_> {
        MassPointView {
            x: self.x,
            dm: self.dm,
            w_row: &self.w_row,
            s: &self.s,
        }
    }
}

impl LinkModel {
    /// The link's Gauss mass points, in the order [`Chain::mass_and_bias`] visits them.
    pub fn mass_points(&self) -> impl Iterator<Item = MassPointView<'_>> {
        self.points.iter().map(MassPoint::view)
    }

    /// The tip point (`dm = 0`): origin of the next link and carrier of the tip mass.
    pub fn tip_point(&self) -> MassPointView<'_> {
        self.tip.view()
    }

    /// The row mapping elastic coordinates to the tip slope `w'(L)` (empty for a rigid link).
    pub fn tip_slope_row(&self) -> &[f64] {
        &self.tip_slope
    }

    /// Rows mapping elastic coordinates to `w''` at both ends of every element.
    pub fn curvature_rows(&self) -> &[Vec<f64>] {
        &self.curvature_rows
    }

    /// Whether the link has the geometrically exact kinematics.
    pub fn is_exact(&self) -> bool {
        self.exact.is_some()
    }

    /// The exact kinematics' tables, when the link has them (for the GPU packer).
    pub fn exact_tables(&self) -> Option<ExactTables<'_>> {
        self.exact.as_ref().map(ExactLink::tables)
    }
}

/// The compiled chain of one model (e.g. `RF`) of one arm.
#[derive(Debug, Clone)]
pub struct Chain {
    pub links: Vec<LinkModel>,
    pub n_joints: usize,
    pub ndof: usize,
    pub g: f64,
    pub foreshortening: bool,
    pub kf: Vec<f64>,
    pub friction: Vec<f64>,
    /// columns that the Jacobians of bodies on link `i` may touch (q_1..q_i, e_1..e_i)
    active: Vec<Vec<usize>>,
}

/// Scratch space for one evaluation, so the hot path does not allocate.
#[derive(Debug, Clone)]
pub struct Workspace {
    jx: Vec<f64>,
    jy: Vec<f64>,
    jox: Vec<f64>,
    joy: Vec<f64>,
    a_phi: Vec<f64>,
    se: Vec<f64>,
    /// rates of zero, for the gravity forces
    zero: Vec<f64>,
    exact: ExactScratch,
    /// mass matrix and bias of [`Chain::inverse_dynamics`]
    m: DMatrix<f64>,
    bias: Vec<f64>,
    /// one link's weighted Jacobian rows and their Gram matrix (see [`Gram`])
    gram: Gram,
}

impl Workspace {
    pub fn new(ndof: usize) -> Self {
        let z = vec![0.0; ndof];
        Workspace {
            jx: z.clone(),
            jy: z.clone(),
            jox: z.clone(),
            joy: z.clone(),
            a_phi: z.clone(),
            se: vec![0.0; 64.max(ndof)],
            zero: z.clone(),
            exact: ExactScratch::new(ndof),
            m: DMatrix::zeros(ndof, ndof),
            bias: z,
            gram: Gram::default(),
        }
    }
}

/// Kinematic outputs of one configuration.
#[derive(Debug, Clone, Copy, Default)]
pub struct TipState {
    pub x: f64,
    pub y: f64,
}

impl Chain {
    /// Build the chain for `flexible[i]` = link `i` is flexible.
    pub fn new(arm: &ArmParams, flexible: &[bool]) -> Self {
        let n = arm.links.len();
        assert_eq!(flexible.len(), n, "model length must match the arm");
        let mut links = Vec::with_capacity(n);
        let mut e_off = n;
        for (i, lp) in arm.links.iter().enumerate() {
            let (tip_mass, tip_inertia) = arm.tip_load(i);
            let hub = arm.joints[i].hub_inertia;
            let link = if flexible[i] {
                let exact = lp.kinematics == Kinematics::Exact;
                build_flexible(
                    lp,
                    tip_mass,
                    tip_inertia,
                    hub,
                    e_off,
                    arm.foreshortening,
                    exact,
                )
            } else {
                build_rigid(lp, tip_mass, tip_inertia, hub, e_off)
            };
            e_off += link.dim;
            links.push(link);
        }
        let ndof = e_off;
        let mut active = Vec::with_capacity(n);
        for i in 0..n {
            let mut cols: Vec<usize> = (0..=i).collect();
            for l in &links[..=i] {
                cols.extend(l.e_off..l.e_off + l.dim);
            }
            active.push(cols);
        }
        Chain {
            links,
            n_joints: n,
            ndof,
            g: arm.g,
            foreshortening: arm.foreshortening,
            kf: arm.joints.iter().map(|j| j.kf).collect(),
            friction: arm.joints.iter().map(|j| j.friction).collect(),
            active,
        }
    }

    pub fn workspace(&self) -> Workspace {
        Workspace::new(self.ndof)
    }

    pub fn is_rigid(&self) -> bool {
        self.ndof == self.n_joints
    }

    /// Whether any link has the geometrically exact kinematics (the point form only).
    pub fn has_exact(&self) -> bool {
        self.links.iter().any(LinkModel::is_exact)
    }

    /// Mass matrix `M(x)` and bias `sum dm J^T (Jdot xd + [0, g])` at state `(x, xd)`.
    /// `m` must be `ndof` square; it is overwritten (both triangles).
    pub fn mass_and_bias(
        &self,
        x: &[f64],
        xd: &[f64],
        m: &mut DMatrix<f64>,
        bias: &mut [f64],
        ws: &mut Workspace,
    ) {
        self.assemble(x, xd, Some(m.as_mut_slice()), bias, ws);
    }

    /// The generalized gravity forces at rest, `sum dm J^T [0, g]` (the bias at `xd = 0`),
    /// without the mass matrix: what the static equilibrium needs.
    pub fn gravity_forces(&self, x: &[f64], out: &mut [f64], ws: &mut Workspace) {
        let zero = std::mem::take(&mut ws.zero);
        self.assemble(x, &zero, None, out, ws);
        ws.zero = zero;
    }

    /// [`mass_and_bias`](Self::mass_and_bias), the mass matrix only when `m` is given.
    fn assemble(
        &self,
        x: &[f64],
        xd: &[f64],
        mut msl: Option<&mut [f64]>,
        bias: &mut [f64],
        ws: &mut Workspace,
    ) {
        let ndof = self.ndof;
        if let Some(m) = msl.as_deref_mut() {
            m.fill(0.0);
        }
        bias[..ndof].fill(0.0);
        ws.jox.fill(0.0);
        ws.joy.fill(0.0);
        ws.a_phi.fill(0.0);
        let (mut acox, mut acoy) = (0.0, 0.0);
        let mut phi = 0.0;
        let mut phid = 0.0;
        let g = self.g;
        let gather = msl.is_some();
        for (i, link) in self.links.iter().enumerate() {
            // Joint i: the link's base frame turns by q_i relative to the previous tip tangent.
            phi += x[i];
            phid += xd[i];
            ws.a_phi[i] = 1.0;
            let active = &self.active[i];
            let (c, s) = (phi.cos(), phi.sin());
            let e = &x[link.e_off..link.e_off + link.dim];
            let ed = &xd[link.e_off..link.e_off + link.dim];

            if link.hub_inertia > 0.0 {
                add_rotary(
                    msl.as_deref_mut(),
                    ndof,
                    active,
                    &ws.a_phi,
                    link.hub_inertia,
                );
            }
            let fs = self.foreshortening;
            let rot = (c, s);
            let (ax, ay) = if let Some(ex) = &link.exact {
                // Positions, Jacobians and a_c in the base frame from exact.rs, composed here.
                let Workspace {
                    jx,
                    jy,
                    jox,
                    joy,
                    a_phi,
                    exact,
                    gram,
                    ..
                } = &mut *ws;
                if gather {
                    gram.start(ex.mass_points() + 1, active.len());
                }
                let mut tip_acc = (0.0, 0.0);
                let frame = Frame {
                    e_off: link.e_off,
                    rot,
                    phid,
                    acc_o: (acox, acoy),
                    jox,
                    joy,
                    a_phi,
                };
                ex.visit(e, ed, exact, |lp| {
                    let (ax, ay) = frame.compose(lp, jx, jy);
                    let dm = if lp.tip { link.tip_mass } else { lp.dm };
                    if lp.tip {
                        tip_acc = (ax, ay);
                    }
                    if dm > 0.0 {
                        accumulate(bias, active, jx, jy, dm, ax, ay + g);
                        if gather {
                            gram.push(active, jx, jy, dm);
                        }
                    }
                });
                tip_acc
            } else {
                if gather {
                    ws.gram.start(link.points.len() + 1, active.len());
                }
                for p in &link.points {
                    let (ax, ay) =
                        point_kinematics(fs, link, p, e, ed, rot, phid, (acox, acoy), ws);
                    accumulate(bias, active, &ws.jx, &ws.jy, p.dm, ax, ay + g);
                    if gather && p.dm > 0.0 {
                        ws.gram.push(active, &ws.jx, &ws.jy, p.dm);
                    }
                }
                // The tip: its point mass, and the origin of the next link (carry J and a_c).
                let (ax, ay) =
                    point_kinematics(fs, link, &link.tip, e, ed, rot, phid, (acox, acoy), ws);
                if link.tip_mass > 0.0 {
                    accumulate(bias, active, &ws.jx, &ws.jy, link.tip_mass, ax, ay + g);
                    if gather {
                        ws.gram.push(active, &ws.jx, &ws.jy, link.tip_mass);
                    }
                }
                (ax, ay)
            };
            if let Some(m) = msl.as_deref_mut() {
                ws.gram.add_to(m, ndof, active);
            }
            acox = ax;
            acoy = ay;
            for &k in active {
                ws.jox[k] = ws.jx[k];
                ws.joy[k] = ws.jy[k];
            }
            // The tip frame turns with the elastic tip slope.
            if link.dim > 0 {
                let mut slope = 0.0;
                let mut sloped = 0.0;
                for (k, r) in link.tip_slope.iter().enumerate() {
                    slope += r * e[k];
                    sloped += r * ed[k];
                    ws.a_phi[link.e_off + k] = *r;
                }
                phi += slope;
                phid += sloped;
            }
            if link.tip_inertia > 0.0 {
                add_rotary(
                    msl.as_deref_mut(),
                    ndof,
                    active,
                    &ws.a_phi,
                    link.tip_inertia,
                );
            }
        }
        // Only the upper triangle was accumulated.
        let Some(msl) = msl else { return };
        for b in 0..ndof {
            for a in (b + 1)..ndof {
                msl[a + b * ndof] = msl[b + a * ndof];
            }
        }
    }

    /// `B tau - k_f q - b qd - K e - C ed` (everything but the inertial/gravity bias).
    pub fn applied_forces(&self, x: &[f64], xd: &[f64], tau: &[f64], out: &mut [f64]) {
        let n = self.n_joints;
        for j in 0..n {
            out[j] = tau[j] - self.kf[j] * x[j] - self.friction[j] * xd[j];
        }
        for link in &self.links {
            let o = link.e_off;
            for a in 0..link.dim {
                let mut f = 0.0;
                for b in 0..link.dim {
                    let k = link.stiffness[(a, b)];
                    f += k * (x[o + b] + link.damping_beta * xd[o + b]);
                }
                out[o + a] = -f;
            }
        }
    }

    /// End-effector position (tip of the last link) and each link's elastic tip deflection
    /// `w_i(L_i)` in its own frame.
    pub fn tip_and_deflections(&self, x: &[f64], defl: &mut [f64]) -> TipState {
        let (mut ox, mut oy, mut phi) = (0.0, 0.0, 0.0);
        for (i, link) in self.links.iter().enumerate() {
            phi += x[i];
            let e = &x[link.e_off..link.e_off + link.dim];
            let (px, py) = match &link.exact {
                Some(ex) => ex.tip_position(e),
                None => {
                    let w = dot(&link.tip.w_row, e);
                    let u = if self.foreshortening && !link.tip.s.is_empty() {
                        -0.5 * quad_form(&link.tip.s, e)
                    } else {
                        0.0
                    };
                    (link.length + u, w)
                }
            };
            let w = py;
            let (c, s) = (phi.cos(), phi.sin());
            ox += c * px - s * py;
            oy += s * px + c * py;
            phi += dot(&link.tip_slope, e);
            defl[i] = w;
        }
        TipState { x: ox, y: oy }
    }

    /// Largest bending stress `E c |w''|` of each link at state `x` (0 for rigid links), Pa.
    pub fn stresses(&self, x: &[f64], out: &mut [f64]) {
        for (i, link) in self.links.iter().enumerate() {
            let e = &x[link.e_off..link.e_off + link.dim];
            let mut kmax: f64 = 0.0;
            for row in &link.curvature_rows {
                kmax = kmax.max(dot(row, e).abs());
            }
            out[i] = link.e_modulus * link.outer_fibre * kmax;
        }
    }

    /// Linear stiffness of the chain about `x = 0`: joint springs and elastic `K` (no gravity).
    pub fn linear_stiffness(&self) -> DMatrix<f64> {
        let mut k = DMatrix::zeros(self.ndof, self.ndof);
        for j in 0..self.n_joints {
            k[(j, j)] = self.kf[j];
        }
        for link in &self.links {
            let o = link.e_off;
            for a in 0..link.dim {
                for b in 0..link.dim {
                    k[(o + a, o + b)] = link.stiffness[(a, b)];
                }
            }
        }
        k
    }

    /// Rigid inverse dynamics: `tau = M(q) qdd + bias(q, qd) + k_f q + b qd`. Only meaningful
    /// for an all-rigid chain (every coordinate a joint).
    pub fn inverse_dynamics(
        &self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        tau: &mut [f64],
        ws: &mut Workspace,
    ) {
        debug_assert!(self.is_rigid());
        let mut m = std::mem::replace(&mut ws.m, DMatrix::zeros(0, 0));
        let mut bias = std::mem::take(&mut ws.bias);
        self.mass_and_bias(q, qd, &mut m, &mut bias, ws);
        let n = self.n_joints;
        for a in 0..n {
            let mut t = bias[a] + self.kf[a] * q[a] + self.friction[a] * qd[a];
            for b in 0..n {
                t += m[(a, b)] * qdd[b];
            }
            tau[a] = t;
        }
        ws.m = m;
        ws.bias = bias;
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn quad_form(s: &[f64], e: &[f64]) -> f64 {
    let d = e.len();
    let mut acc = 0.0;
    for a in 0..d {
        let mut r = 0.0;
        for b in 0..d {
            r += s[a * d + b] * e[b];
        }
        acc += e[a] * r;
    }
    acc
}

/// Local position `[x + u, w]` of a mass point (also leaves `S e` in `ws.se`).
fn local_position(
    foreshortening: bool,
    link: &LinkModel,
    p: &MassPoint,
    e: &[f64],
    ws: &mut Workspace,
) -> (f64, f64) {
    let d = link.dim;
    let w = dot(&p.w_row, e);
    let mut u = 0.0;
    if foreshortening && d > 0 {
        for a in 0..d {
            let mut r = 0.0;
            for b in 0..d {
                r += p.s[a * d + b] * e[b];
            }
            ws.se[a] = r;
            u -= 0.5 * e[a] * r;
        }
    }
    (p.x + u, w)
}

/// Jacobian rows of a mass point into `ws.jx`, `ws.jy` (on the link's active columns) and its
/// velocity-product acceleration `Jdot xd`, returned.
#[allow(clippy::too_many_arguments)]
fn point_kinematics(
    foreshortening: bool,
    link: &LinkModel,
    p: &MassPoint,
    e: &[f64],
    ed: &[f64],
    (c, s): (f64, f64),
    phid: f64,
    (acox, acoy): (f64, f64),
    ws: &mut Workspace,
) -> (f64, f64) {
    let d = link.dim;
    let (px, py) = local_position(foreshortening, link, p, e, ws);
    let fs = foreshortening && d > 0;
    // Local velocity and velocity-product acceleration of p = [x + u, w]:
    // u = -1/2 e'Se, ud = -(Se).ed, udd|_{edd=0} = -ed'S ed; w = N e, wdd|_{edd=0} = 0.
    let (mut pdx, mut pddx) = (0.0, 0.0);
    let pdy = dot(&p.w_row, ed);
    if fs {
        for a in 0..d {
            pdx -= ws.se[a] * ed[a];
            let mut r = 0.0;
            for b in 0..d {
                r += p.s[a * d + b] * ed[b];
            }
            pddx -= ed[a] * r;
        }
    }
    let (rpx, rpy) = (c * px - s * py, s * px + c * py);
    let (rpdx, rpdy) = (c * pdx - s * pdy, s * pdx + c * pdy);
    // J = J_o + perp(R p) a_phi^T + R dp/de
    for k in 0..ws.jx.len() {
        ws.jx[k] = ws.jox[k] - rpy * ws.a_phi[k];
        ws.jy[k] = ws.joy[k] + rpx * ws.a_phi[k];
    }
    for a in 0..d {
        let dpx = if fs { -ws.se[a] } else { 0.0 };
        let dpy = p.w_row[a];
        ws.jx[link.e_off + a] += c * dpx - s * dpy;
        ws.jy[link.e_off + a] += s * dpx + c * dpy;
    }
    // a_c = a_o - phid^2 R p + 2 phid perp(R pd) + R pdd_c
    let ax = acox - phid * phid * rpx - 2.0 * phid * rpdy + c * pddx;
    let ay = acoy - phid * phid * rpy + 2.0 * phid * rpdx + s * pddx;
    (ax, ay)
}

/// The frame a link's points are composed in: the link's base turns by `phi` (`rot` = its
/// cosine and sine) at `phid`, its origin has Jacobian `(jox, joy)` and velocity-product
/// acceleration `acc_o`.
struct Frame<'a> {
    e_off: usize,
    rot: (f64, f64),
    phid: f64,
    acc_o: (f64, f64),
    jox: &'a [f64],
    joy: &'a [f64],
    a_phi: &'a [f64],
}

impl Frame<'_> {
    /// Jacobian rows (into `jx`, `jy`) and `a_c` of a point given in the base frame, as
    /// [`point_kinematics`] does for a floating-frame point.
    #[inline]
    fn compose(&self, lp: &LocalPoint, jx: &mut [f64], jy: &mut [f64]) -> (f64, f64) {
        let (c, s) = self.rot;
        let ((px, py), (vx, vy), (lax, lay)) = (lp.p, lp.v, lp.a);
        let (rpx, rpy) = (c * px - s * py, s * px + c * py);
        let (rvx, rvy) = (c * vx - s * vy, s * vx + c * vy);
        for k in 0..jx.len() {
            jx[k] = self.jox[k] - rpy * self.a_phi[k];
            jy[k] = self.joy[k] + rpx * self.a_phi[k];
        }
        let o = self.e_off;
        for (a, (dx, dy)) in lp.jx.iter().zip(lp.jy).enumerate() {
            jx[o + a] += c * dx - s * dy;
            jy[o + a] += s * dx + c * dy;
        }
        let phid = self.phid;
        let (ax0, ay0) = self.acc_o;
        let ax = ax0 - phid * phid * rpx - 2.0 * phid * rvy + c * lax - s * lay;
        let ay = ay0 - phid * phid * rpy + 2.0 * phid * rvx + s * lax + c * lay;
        (ax, ay)
    }
}

/// A point's share of the bias, `dm J^T (a_c + g)`, on the columns its link touches.
fn accumulate(
    bias: &mut [f64],
    active: &[usize],
    jx: &[f64],
    jy: &[f64],
    dm: f64,
    fx: f64,
    fy: f64,
) {
    for &a in active {
        bias[a] += dm * (jx[a] * fx + jy[a] * fy);
    }
}

/// The mass points' share of the mass matrix, `sum dm J^T J`, one link at a time: each point's
/// Jacobian rows on the link's columns, weighted by `sqrt(dm)`, are gathered as rows of `J_w`,
/// and `J_w^T J_w` is one matrix product (nalgebra's `gemm`, which hands it to matrixmultiply's
/// blocked, vectorised kernel). A rank-2 update per point costs the same arithmetic but runs
/// several times slower at 8 or more elements, where it was most of the RHS.
/// Up to this many columns [`Gram`] forms its product with plain loops.
const SMALL_GRAM: usize = 8;

#[derive(Debug, Clone, Default)]
struct Gram {
    /// `J_w`, column-major: `stride` rows (two per mass point) by the link's active columns
    rows: Vec<f64>,
    /// `J_w^T`, column-major and contiguous (`cols` by `used`)
    rows_t: Vec<f64>,
    stride: usize,
    used: usize,
    cols: usize,
    /// `J_w^T J_w`, `cols x cols`
    prod: Vec<f64>,
}

impl Gram {
    fn start(&mut self, points: usize, cols: usize) {
        self.stride = 2 * points;
        self.cols = cols;
        self.used = 0;
        let len = self.stride * cols;
        if self.rows.len() < len {
            self.rows.resize(len, 0.0);
            self.rows_t.resize(len, 0.0);
        }
        if self.prod.len() < cols * cols {
            self.prod.resize(cols * cols, 0.0);
        }
    }

    fn push(&mut self, active: &[usize], jx: &[f64], jy: &[f64], dm: f64) {
        let (w, r, st, n) = (dm.sqrt(), self.used, self.stride, self.cols);
        debug_assert!(r + 2 <= st && active.len() == n);
        for (c, &a) in active.iter().enumerate() {
            let (x, y) = (w * jx[a], w * jy[a]);
            self.rows[r + c * st] = x;
            self.rows[r + 1 + c * st] = y;
            self.rows_t[c + r * n] = x;
            self.rows_t[c + (r + 1) * n] = y;
        }
        self.used += 2;
    }

    /// Add `J_w^T J_w` to the upper triangle of `m` (`ndof x ndof`, column-major), and empty.
    fn add_to(&mut self, m: &mut [f64], ndof: usize, active: &[usize]) {
        let (n, st, used) = (self.cols, self.stride, self.used);
        if used == 0 || n == 0 {
            return;
        }
        // Both operands have unit row stride: J_w is a view of `used` rows of its buffer.
        if n <= SMALL_GRAM {
            // A few columns (modal links): plain loops over the upper triangle beat gemm's set-up.
            let prod = &mut self.prod[..n * n];
            prod.fill(0.0);
            for row in self.rows_t[..n * used].chunks_exact(n) {
                for (ib, &vb) in row.iter().enumerate() {
                    for (ia, &va) in row[..=ib].iter().enumerate() {
                        prod[ia + ib * n] += va * vb;
                    }
                }
            }
        } else {
            let j = DMatrixView::from_slice_with_strides(
                &self.rows[..(n - 1) * st + used],
                used,
                n,
                1,
                st,
            );
            let jt = DMatrixView::from_slice(&self.rows_t[..n * used], n, used);
            let mut p = DMatrixViewMut::from_slice(&mut self.prod[..n * n], n, n);
            p.gemm(1.0, &jt, &j, 0.0);
        }
        for (ib, &b) in active.iter().enumerate() {
            for (ia, &a) in active[..=ib].iter().enumerate() {
                // upper triangle, stored at (min, max) as add_rotary does
                let (r, col) = if a <= b { (a, b) } else { (b, a) };
                m[r + col * ndof] += self.prod[ia + ib * n];
            }
        }
        self.used = 0;
    }
}

fn add_rotary(m: Option<&mut [f64]>, ndof: usize, active: &[usize], a_phi: &[f64], inertia: f64) {
    let Some(m) = m else { return };
    for (ia, &a) in active.iter().enumerate() {
        let va = inertia * a_phi[a];
        if va == 0.0 {
            continue;
        }
        for &b in &active[ia..] {
            let (r, col) = if a <= b { (a, b) } else { (b, a) };
            m[r + col * ndof] += va * a_phi[b];
        }
    }
}

fn build_rigid(
    lp: &LinkParams,
    tip_mass: f64,
    tip_inertia: f64,
    hub: f64,
    e_off: usize,
) -> LinkModel {
    let mass = lp.rho * lp.area * lp.length;
    let points = gauss_legendre_unit(2)
        .into_iter()
        .map(|(xi, w)| MassPoint {
            x: xi * lp.length,
            dm: w * mass,
            w_row: vec![],
            s: vec![],
        })
        .collect();
    LinkModel {
        length: lp.length,
        flexible: false,
        e_off,
        dim: 0,
        points,
        tip: MassPoint {
            x: lp.length,
            dm: 0.0,
            w_row: vec![],
            s: vec![],
        },
        tip_slope: vec![],
        tip_mass,
        tip_inertia,
        hub_inertia: hub,
        stiffness: DMatrix::zeros(0, 0),
        damping_beta: 0.0,
        curvature_rows: vec![],
        e_modulus: lp.e_modulus,
        outer_fibre: lp.outer_fibre(),
        yield_strength: lp.yield_strength,
        omega1: f64::INFINITY,
        mass,
        exact: None,
    }
}

/// The beam of a flexible link with what it carries at its tip.
pub fn beam_of(lp: &LinkParams, tip_mass: f64, tip_inertia: f64) -> BeamFe {
    BeamFe::new(BeamProps {
        length: lp.length,
        ei: lp.e_modulus * lp.i_area,
        rho_a: lp.rho * lp.area,
        elements: lp.elements,
        tip_mass,
        tip_inertia,
    })
}

fn build_flexible(
    lp: &LinkParams,
    tip_mass: f64,
    tip_inertia: f64,
    hub: f64,
    e_off: usize,
    foreshortening: bool,
    exact: bool,
) -> LinkModel {
    let beam = beam_of(lp, tip_mass, tip_inertia);
    let nodal = beam.dim();
    let (omegas, phi_all) = beam.modes();
    // Basis: identity (full FE) or the first `modes` mass-normalised clamped-free modes.
    let basis: DMatrix<f64> = match lp.modes {
        Some(nm) => phi_all.columns(0, nm.min(nodal)).into_owned(),
        None => DMatrix::identity(nodal, nodal),
    };
    let dim = basis.ncols();
    let project_row =
        |r: &DVector<f64>| -> Vec<f64> { (basis.transpose() * r).iter().copied().collect() };
    let project_mat = |s: &DMatrix<f64>| -> Vec<f64> {
        let ps = basis.transpose() * s * &basis;
        let mut out = Vec::with_capacity(dim * dim);
        for a in 0..dim {
            for b in 0..dim {
                out.push(ps[(a, b)]);
            }
        }
        out
    };
    let n_gauss = if foreshortening { 6 } else { 4 };
    let rule = gauss_legendre_unit(n_gauss);
    let rho_a = lp.rho * lp.area;
    let mut points = Vec::with_capacity(lp.elements * n_gauss);
    for el in 0..lp.elements {
        for &(xi, w) in &rule {
            let x = (el as f64 + xi) * beam.l_el;
            let (rw, _, _) = beam.rows_in_element(el, xi);
            points.push(MassPoint {
                x,
                dm: rho_a * beam.l_el * w,
                w_row: project_row(&rw),
                s: if foreshortening {
                    project_mat(&beam.foreshortening_at(x))
                } else {
                    vec![]
                },
            });
        }
    }
    let (tw, ts, _) = beam.rows_in_element(lp.elements - 1, 1.0);
    let tip = MassPoint {
        x: lp.length,
        dm: 0.0,
        w_row: project_row(&tw),
        s: if foreshortening {
            project_mat(&beam.foreshortening_at(lp.length))
        } else {
            vec![]
        },
    };
    let mut curvature_rows = Vec::with_capacity(2 * lp.elements);
    for el in 0..lp.elements {
        for xi in [0.0, 1.0] {
            let (_, _, rdd) = beam.rows_in_element(el, xi);
            curvature_rows.push(project_row(&rdd));
        }
    }
    let stiffness = basis.transpose() * &beam.stiffness * &basis;
    let omega1 = omegas[0];
    let damping_beta = if lp.zeta > 0.0 {
        2.0 * lp.zeta / omega1
    } else {
        0.0
    };
    LinkModel {
        length: lp.length,
        flexible: true,
        e_off,
        dim,
        points,
        tip,
        tip_slope: project_row(&ts),
        tip_mass,
        tip_inertia,
        hub_inertia: hub,
        stiffness,
        damping_beta,
        curvature_rows,
        e_modulus: lp.e_modulus,
        outer_fibre: lp.outer_fibre(),
        yield_strength: lp.yield_strength,
        omega1,
        mass: rho_a * lp.length,
        exact: exact.then(|| ExactLink::new(&beam, &basis, lp.modes.is_some())),
    }
}
