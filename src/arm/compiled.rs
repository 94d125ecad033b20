//! The chain's mass matrix and bias from pre-integrated link invariants: the integrals of
//! state-independent shape functions over each link, computed once per chain, so that a stage
//! does small dense products over the coordinates instead of visiting every Gauss point.
//! It knows nothing of time integration; the point form of `chain.rs` is its reference.
//!
//! Same model as [`Chain::mass_and_bias`](super::Chain::mass_and_bias). In the frame of link
//! `i` (rotation `R`, origin Jacobian `J_o`, angle Jacobian `a`, local position
//! `p(x) = [x + u, w]`, `u = -1/2 e'S(x)e`, `w = N(x) e`, `dp/de = P = [-(S e)'; N]`) a
//! material point has `J = R (G + E p a' + P Sel)` with `G = R' J_o` and `E = [0 -1; 1 0]`.
//! Then `M = int J'J dm` and `bias = int J' (a_c + [0, g]) dm` expand into
//!
//! ```text
//! M_kl  += m G_k.G_l + a_l G_k.E pbar + a_k G_l.E pbar + a_k a_l int|p|^2       (k, l before)
//! M_kj  += G_k.int P_j + a_k int (E p).P_j                                       (j own)
//! M_ij  += int P_i.P_j
//! bias_k += G_k.F + a_k int (E p).a_c,   bias_j += int P_j.a_c
//! ```
//!
//! where every integral is a polynomial in `e` whose coefficients are link invariants:
//! `m, int x, int x^2, int N, int x N, int N'N, int S, int x S` (quadratic terms) and, with
//! foreshortening, `T_abc = int N_a S_bc` and `Q_abcd = int S_ab S_cd` (cubic and quartic
//! terms). Point masses at the tip are mass points of the link and fold into the invariants;
//! hub and tip rotary inertias add `J a a'`.
//!
//! The quartic terms cost `d^4` per stage through `Q`. Where that is more than visiting the
//! points (full FE: `d = 2 N_e`), [`Nonlinear::Points`] evaluates only those terms point by
//! point, in the link's own `d` coordinates, and still uses the invariants for the rest; see
//! [`Nonlinear::choose`] for the measured crossover.

use super::chain::{Chain, LinkModel};

/// How a flexible link with foreshortening evaluates its cubic and quartic terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Nonlinear {
    /// no foreshortening (or a rigid link): every term is at most quadratic in `e`
    Off,
    /// contract the tensors `T` (d^3) and `Q` (d^4)
    Tensor,
    /// visit the Gauss points for the cubic and quartic terms only
    Points,
}

impl Nonlinear {
    /// The faster form for `link`, from an operation count of each (multiply-adds per stage)
    /// that `cargo bench --bench physics` (group "compiled rhs, foreshortening form") bears
    /// out: the tensors cost `d^4 + 6 d^3` whatever the discretisation; the points cost
    /// `3 nz^2 + 10 nz + 4 nw` each, where `nz` is the size of the block of `S(x)` that is not
    /// zero and `nw` that of `N(x)`. Modal coordinates are dense (`nz = d`), so the tensors
    /// win; nodal ones are sparse (`nz` grows along the beam, `nw = 4`), so full FE visits
    /// the points.
    pub fn choose(foreshortening: bool, link: &LinkModel) -> Nonlinear {
        let d = link.dim;
        if !foreshortening || d == 0 {
            return Nonlinear::Off;
        }
        let tensor = d.pow(4) + 6 * d.pow(3);
        let mut points = 0;
        let tip = (link.tip_mass > 0.0).then(|| link.tip_point());
        for p in link.mass_points().chain(tip) {
            let (nz, (lo, hi)) = (s_block(p.s, d), w_range(p.w_row));
            points += 3 * nz * nz + 10 * nz + 4 * (hi - lo);
        }
        if tensor <= points {
            Nonlinear::Tensor
        } else {
            Nonlinear::Points
        }
    }
}

/// Size of the leading block outside which the row-major `d x d` matrix `s` is zero.
fn s_block(s: &[f64], d: usize) -> usize {
    (0..s.len())
        .filter(|&k| s[k] != 0.0)
        .map(|k| (k / d).max(k % d) + 1)
        .max()
        .unwrap_or(0)
}

/// The range outside which `row` is zero.
fn w_range(row: &[f64]) -> (usize, usize) {
    let lo = row.iter().position(|v| *v != 0.0);
    let hi = row.iter().rposition(|v| *v != 0.0);
    match (lo, hi) {
        (Some(lo), Some(hi)) => (lo, hi + 1),
        _ => (0, 0),
    }
}

/// One mass point for [`Nonlinear::Points`] (the beam's Gauss points and the tip mass).
#[derive(Debug, Clone)]
struct Pt {
    dm: f64,
    w_row: Vec<f64>,
    s: Vec<f64>,
    /// `w_row` is zero outside `w_lo..w_hi`
    w_lo: usize,
    w_hi: usize,
    /// `s` is zero outside its leading `nz x nz` block
    nz: usize,
}

/// One link's invariants and what the recursion to the next link needs.
#[derive(Debug, Clone)]
struct CLink {
    d: usize,
    e_off: usize,
    /// columns that move this link's frame: joints `0..=i` and the elastic coordinates before
    prev: Vec<usize>,
    nonlinear: Nonlinear,
    /// `int dm`, `int x dm`, `int x^2 dm` (tip mass included)
    m: f64,
    x1: f64,
    x2: f64,
    /// `int N dm`, `int x N dm` (d)
    n1: Vec<f64>,
    nx: Vec<f64>,
    /// `int N'N dm`, `int S dm`, `int x S dm` (d x d, row-major)
    nn: Vec<f64>,
    s1: Vec<f64>,
    sx: Vec<f64>,
    /// `T_abc = int N_a S_bc dm` (d^3) and `Q_abcd = int S_ab S_cd dm` (d^4), Tensor only
    t3: Vec<f64>,
    q4: Vec<f64>,
    /// Points only
    pts: Vec<Pt>,
    length: f64,
    tip_w: Vec<f64>,
    tip_s: Vec<f64>,
    tip_slope: Vec<f64>,
    hub_inertia: f64,
    tip_inertia: f64,
}

/// The frame carried from one link to the next: origin acceleration, angle, angular rate.
#[derive(Debug, Clone, Copy, Default)]
struct Frame {
    aox: f64,
    aoy: f64,
    phi: f64,
    phid: f64,
}

/// A [`Chain`] compiled for fast evaluation of `M(x)` and the bias.
#[derive(Debug, Clone)]
pub struct CompiledChain {
    links: Vec<CLink>,
    pub ndof: usize,
    pub n_joints: usize,
    g: f64,
    kf: Vec<f64>,
    friction: Vec<f64>,
    max_d: usize,
}

/// Scratch space of [`CompiledChain`], sized once so that a stage does not allocate.
#[derive(Debug, Clone)]
pub struct CompiledWorkspace {
    jox: Vec<f64>,
    joy: Vec<f64>,
    a_phi: Vec<f64>,
    gx: Vec<f64>,
    gy: Vec<f64>,
    // per link, `d` long (or d^2, d^3)
    se: Vec<f64>,
    sed: Vec<f64>,
    sxe: Vec<f64>,
    sxed: Vec<f64>,
    nne: Vec<f64>,
    nned: Vec<f64>,
    vt: Vec<f64>,
    uv: Vec<f64>,
    wv: Vec<f64>,
    un: Vec<f64>,
    vv: Vec<f64>,
    vjedved: Vec<f64>,
    wdv: Vec<f64>,
    njved: Vec<f64>,
    qe: Vec<f64>,
    qee: Vec<f64>,
    v: Vec<f64>,
    vd: Vec<f64>,
    /// inverse dynamics
    m: Vec<f64>,
    bias: Vec<f64>,
}

/// The quantities of one link and one stage that are cubic or quartic in `e` (zero without
/// foreshortening); names say the integrand, e.g. `uv_j = int u v_j dm` with `v = S e`.
struct NonlinearTerms {
    u2: f64,
    uved: f64,
    wedved: f64,
}

impl CompiledChain {
    /// Compile `chain`, choosing per link the faster form of the foreshortening terms.
    pub fn new(chain: &Chain) -> Self {
        Self::with_forms(chain, Nonlinear::choose)
    }

    /// Compile `chain` with the form `pick(foreshortening, link)` for every link (tests and
    /// benches compare the forms; [`new`](Self::new) picks the faster).
    pub fn with_forms(chain: &Chain, pick: impl Fn(bool, &LinkModel) -> Nonlinear) -> Self {
        let n = chain.n_joints;
        let mut links = Vec::with_capacity(n);
        let mut prev_e: Vec<usize> = Vec::new();
        for (i, l) in chain.links.iter().enumerate() {
            let mut prev: Vec<usize> = (0..=i).collect();
            prev.extend(prev_e.iter().copied());
            // `Off` is the only form without foreshortening, and never one with it.
            let nonlinear = match pick(chain.foreshortening, l) {
                _ if l.dim == 0 || !chain.foreshortening => Nonlinear::Off,
                Nonlinear::Off => Nonlinear::Tensor,
                f => f,
            };
            debug_assert!(prev.windows(2).all(|w| w[0] < w[1]), "prev is ascending");
            links.push(compile_link(l, prev, nonlinear, chain.foreshortening));
            prev_e.extend(l.e_off..l.e_off + l.dim);
        }
        let max_d = links.iter().map(|l| l.d).max().unwrap_or(0);
        CompiledChain {
            links,
            ndof: chain.ndof,
            n_joints: n,
            g: chain.g,
            kf: chain.kf.clone(),
            friction: chain.friction.clone(),
            max_d,
        }
    }

    /// The form each link uses.
    pub fn forms(&self) -> Vec<Nonlinear> {
        self.links.iter().map(|l| l.nonlinear).collect()
    }

    pub fn workspace(&self) -> CompiledWorkspace {
        let n = self.ndof;
        let d = self.max_d.max(1);
        let z = |k: usize| vec![0.0; k];
        CompiledWorkspace {
            jox: z(n),
            joy: z(n),
            a_phi: z(n),
            gx: z(n),
            gy: z(n),
            se: z(d),
            sed: z(d),
            sxe: z(d),
            sxed: z(d),
            nne: z(d),
            nned: z(d),
            vt: z(d),
            uv: z(d),
            wv: z(d),
            un: z(d),
            vv: z(d * d),
            vjedved: z(d),
            wdv: z(d),
            njved: z(d),
            qe: z(d * d * d),
            qee: z(d * d),
            v: z(d),
            vd: z(d),
            m: z(n * n),
            bias: z(n),
        }
    }

    /// Mass matrix `M(x)` (column-major `ndof` square slice, both triangles overwritten) and
    /// bias at `(x, xd)`: the same quantities as the point form.
    pub fn mass_and_bias(
        &self,
        x: &[f64],
        xd: &[f64],
        m: &mut [f64],
        bias: &mut [f64],
        ws: &mut CompiledWorkspace,
    ) {
        let ndof = self.ndof;
        m[..ndof * ndof].fill(0.0);
        bias[..ndof].fill(0.0);
        ws.jox.fill(0.0);
        ws.joy.fill(0.0);
        ws.a_phi.fill(0.0);
        let mut f = Frame::default();
        for (i, l) in self.links.iter().enumerate() {
            // A constant `d` per arm of the match lets the compiler unroll every link loop.
            match l.d {
                0 => self.link_stage(i, l, 0, x, xd, m, bias, ws, &mut f),
                1 => self.link_stage(i, l, 1, x, xd, m, bias, ws, &mut f),
                2 => self.link_stage(i, l, 2, x, xd, m, bias, ws, &mut f),
                3 => self.link_stage(i, l, 3, x, xd, m, bias, ws, &mut f),
                4 => self.link_stage(i, l, 4, x, xd, m, bias, ws, &mut f),
                6 => self.link_stage(i, l, 6, x, xd, m, bias, ws, &mut f),
                8 => self.link_stage(i, l, 8, x, xd, m, bias, ws, &mut f),
                d => self.link_stage(i, l, d, x, xd, m, bias, ws, &mut f),
            }
        }
        for b in 0..ndof {
            for a in (b + 1)..ndof {
                m[a + b * ndof] = m[b + a * ndof];
            }
        }
    }

    /// One link of [`mass_and_bias`](Self::mass_and_bias): its terms of `M` and the bias, and the
    /// frame of the next link. `d` is `l.d`, passed so that each call site sees a constant.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn link_stage(
        &self,
        i: usize,
        l: &CLink,
        d: usize,
        x: &[f64],
        xd: &[f64],
        m: &mut [f64],
        bias: &mut [f64],
        ws: &mut CompiledWorkspace,
        f: &mut Frame,
    ) {
        let ndof = self.ndof;
        let Frame {
            mut aox,
            mut aoy,
            mut phi,
            mut phid,
        } = *f;
        phi += x[i];
        phid += xd[i];
        ws.a_phi[i] = 1.0;
        let (c, s) = (phi.cos(), phi.sin());
        let e = &x[l.e_off..l.e_off + d];
        let ed = &xd[l.e_off..l.e_off + d];
        // Origin Jacobian and acceleration in the link frame.
        for &k in &l.prev {
            ws.gx[k] = c * ws.jox[k] + s * ws.joy[k];
            ws.gy[k] = -s * ws.jox[k] + c * ws.joy[k];
        }
        let (a0x, a0y) = (c * aox + s * (aoy + self.g), -s * aox + c * (aoy + self.g));

        // Quadratic terms from the invariants.
        let fs = l.nonlinear != Nonlinear::Off;
        let mut w1 = 0.0;
        let mut wd1 = 0.0;
        for a in 0..d {
            w1 += l.n1[a] * e[a];
            wd1 += l.n1[a] * ed[a];
        }
        for a in 0..d {
            let (mut nne, mut nned) = (0.0, 0.0);
            for b in 0..d {
                nne += l.nn[a * d + b] * e[b];
                nned += l.nn[a * d + b] * ed[b];
            }
            ws.nne[a] = nne;
            ws.nned[a] = nned;
        }
        if fs {
            for a in 0..d {
                let (mut se, mut sed, mut sxe, mut sxed) = (0.0, 0.0, 0.0, 0.0);
                for b in 0..d {
                    se += l.s1[a * d + b] * e[b];
                    sed += l.s1[a * d + b] * ed[b];
                    sxe += l.sx[a * d + b] * e[b];
                    sxed += l.sx[a * d + b] * ed[b];
                }
                ws.se[a] = se;
                ws.sed[a] = sed;
                ws.sxe[a] = sxe;
                ws.sxed[a] = sxed;
            }
        } else {
            for a in 0..d {
                ws.se[a] = 0.0;
                ws.sed[a] = 0.0;
                ws.sxe[a] = 0.0;
                ws.sxed[a] = 0.0;
            }
        }
        let nl = match l.nonlinear {
            Nonlinear::Off => {
                for a in 0..d {
                    ws.uv[a] = 0.0;
                    ws.wv[a] = 0.0;
                    ws.un[a] = 0.0;
                    ws.vjedved[a] = 0.0;
                    ws.wdv[a] = 0.0;
                    ws.njved[a] = 0.0;
                }
                ws.vv[..d * d].fill(0.0);
                NonlinearTerms {
                    u2: 0.0,
                    uved: 0.0,
                    wedved: 0.0,
                }
            }
            Nonlinear::Tensor => tensor_terms(l, d, e, ed, ws),
            Nonlinear::Points => point_terms(l, d, e, ed, ws),
        };
        let dot = |a: &[f64], b: &[f64]| -> f64 {
            let mut s = 0.0;
            for k in 0..d {
                s += a[k] * b[k];
            }
            s
        };
        let ubar = -0.5 * dot(e, &ws.se);
        let (pbx, pby) = (l.x1 + ubar, w1);
        let ipp = l.x2 - dot(e, &ws.sxe) + nl.u2 + dot(e, &ws.nne) + l.hub_inertia;
        let (pdbx, pdby) = (-dot(e, &ws.sed), wd1);
        let pddbx = -dot(ed, &ws.sed);
        let p_pd = -dot(e, &ws.sxed) - nl.uved + dot(e, &ws.nned);
        let ep_pdd = nl.wedved;
        // F = int a_c dm in the link frame, H = int (E p).a_c dm.
        let fx = l.m * a0x - phid * phid * pbx - 2.0 * phid * pdby + pddbx;
        let fy = l.m * a0y - phid * phid * pby + 2.0 * phid * pdbx;
        let (epx, epy) = (-pby, pbx);
        let h = epx * a0x + epy * a0y + 2.0 * phid * p_pd + ep_pdd;

        // Rows and columns that move the frame.
        for (ia, &k) in l.prev.iter().enumerate() {
            let (gxk, gyk, ak) = (ws.gx[k], ws.gy[k], ws.a_phi[k]);
            bias[k] += gxk * fx + gyk * fy + ak * h;
            let gpk = gxk * epx + gyk * epy;
            for &q in &l.prev[ia..] {
                let (gxq, gyq, aq) = (ws.gx[q], ws.gy[q], ws.a_phi[q]);
                let gpq = gxq * epx + gyq * epy;
                let v = l.m * (gxk * gxq + gyk * gyq) + aq * gpk + ak * gpq + ak * aq * ipp;
                // `prev` is ascending: (k, q) is in the upper triangle.
                m[k + q * ndof] += v;
            }
            for j in 0..d {
                // int P_j dm = (-(S1 e)_j, N1_j); int (E p).P_j = wv + nx + un
                let epp = nl_epp(l, ws, j);
                let v = -gxk * ws.se[j] + gyk * l.n1[j] + ak * epp;
                m[k + (l.e_off + j) * ndof] += v;
            }
        }
        // The link's own elastic rows.
        for a in 0..d {
            let row = l.e_off + a;
            // int P_a.a_c = Pbar_a.A0 - phid^2 int P_a.p + 2 phid int P_a.E pd + int P_a.pdd
            let pp = -ws.sxe[a] - ws.uv[a] + ws.nne[a];
            let pepd = ws.wdv[a] - ws.njved[a];
            let ppdd = ws.vjedved[a];
            bias[row] +=
                -ws.se[a] * a0x + l.n1[a] * a0y - phid * phid * pp + 2.0 * phid * pepd + ppdd;
            for b in a..d {
                m[row + (l.e_off + b) * ndof] += l.nn[a * d + b] + ws.vv[a * d + b];
            }
        }

        // The tip: origin of the next link.
        let (mut ut, mut wt, mut wdt, mut udt, mut uddt) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for a in 0..d {
            wt += l.tip_w[a] * e[a];
            wdt += l.tip_w[a] * ed[a];
        }
        if fs {
            for a in 0..d {
                let (mut r, mut rd) = (0.0, 0.0);
                for b in 0..d {
                    r += l.tip_s[a * d + b] * e[b];
                    rd += l.tip_s[a * d + b] * ed[b];
                }
                ws.vt[a] = r;
                ut -= 0.5 * e[a] * r;
                udt -= r * ed[a];
                uddt -= ed[a] * rd;
            }
        }
        let (px, py) = (l.length + ut, wt);
        let (rpx, rpy) = (c * px - s * py, s * px + c * py);
        let (rpdx, rpdy) = (c * udt - s * wdt, s * udt + c * wdt);
        for &k in &l.prev {
            ws.jox[k] -= rpy * ws.a_phi[k];
            ws.joy[k] += rpx * ws.a_phi[k];
        }
        for a in 0..d {
            let dpx = if fs { -ws.vt[a] } else { 0.0 };
            let dpy = l.tip_w[a];
            ws.jox[l.e_off + a] = c * dpx - s * dpy;
            ws.joy[l.e_off + a] = s * dpx + c * dpy;
        }
        aox += -phid * phid * rpx - 2.0 * phid * rpdy + c * uddt;
        aoy += -phid * phid * rpy + 2.0 * phid * rpdx + s * uddt;
        if d > 0 {
            let (mut slope, mut sloped) = (0.0, 0.0);
            for a in 0..d {
                slope += l.tip_slope[a] * e[a];
                sloped += l.tip_slope[a] * ed[a];
                ws.a_phi[l.e_off + a] = l.tip_slope[a];
            }
            phi += slope;
            phid += sloped;
        }
        if l.tip_inertia > 0.0 {
            let ji = l.tip_inertia;
            let own = l.e_off..l.e_off + d;
            for (ia, &k) in l.prev.iter().enumerate() {
                let va = ji * ws.a_phi[k];
                for &q in &l.prev[ia..] {
                    m[k + q * ndof] += va * ws.a_phi[q];
                }
                for q in own.clone() {
                    m[k + q * ndof] += va * ws.a_phi[q];
                }
            }
            for a in own.clone() {
                let va = ji * ws.a_phi[a];
                for b in a..own.end {
                    m[a + b * ndof] += va * ws.a_phi[b];
                }
            }
        }
        *f = Frame {
            aox,
            aoy,
            phi,
            phid,
        };
    }

    /// Rigid inverse dynamics `tau = M(q) qdd + bias + k_f q + b qd` (all-rigid chains).
    pub fn inverse_dynamics(
        &self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        tau: &mut [f64],
        ws: &mut CompiledWorkspace,
    ) {
        debug_assert_eq!(self.ndof, self.n_joints);
        let mut m = std::mem::take(&mut ws.m);
        let mut bias = std::mem::take(&mut ws.bias);
        self.mass_and_bias(q, qd, &mut m, &mut bias, ws);
        let n = self.n_joints;
        for a in 0..n {
            let mut t = bias[a] + self.kf[a] * q[a] + self.friction[a] * qd[a];
            for b in 0..n {
                t += m[a + b * n] * qdd[b];
            }
            tau[a] = t;
        }
        ws.m = m;
        ws.bias = bias;
    }
}

/// `int (E p).P_j dm = int w v_j + x N_j + u N_j dm`.
fn nl_epp(l: &CLink, ws: &CompiledWorkspace, j: usize) -> f64 {
    ws.wv[j] + l.nx[j] + ws.un[j]
}

/// Cubic and quartic terms by contracting `T` and `Q` (d^4 + a few d^3 per stage).
#[inline(always)]
fn tensor_terms(
    l: &CLink,
    d: usize,
    e: &[f64],
    ed: &[f64],
    ws: &mut CompiledWorkspace,
) -> NonlinearTerms {
    let (d2, d3) = (d * d, d * d * d);
    let q = &l.q4;
    let t = &l.t3;
    // qe[a,b,c] = sum_k Q_abck e_k
    for abc in 0..d3 {
        let mut r = 0.0;
        for k in 0..d {
            r += q[abc * d + k] * e[k];
        }
        ws.qe[abc] = r;
    }
    // qee[a,b] = sum_c qe[a,b,c] e_c = sum_cd Q_abcd e_c e_d
    for ab in 0..d2 {
        let mut r = 0.0;
        for c in 0..d {
            r += ws.qe[ab * d + c] * e[c];
        }
        ws.qee[ab] = r;
    }
    let (mut u2, mut uved) = (0.0, 0.0);
    for a in 0..d {
        let mut r = 0.0;
        let mut rd = 0.0;
        for b in 0..d {
            r += ws.qee[a * d + b] * e[b];
            rd += ws.qee[a * d + b] * ed[b];
        }
        // Q_abcd = Q_cdab: sum_ab Q_jdab e_a e_b = qee[j, d]
        ws.uv[a] = -0.5 * r;
        u2 += 0.25 * e[a] * r;
        uved -= 0.5 * e[a] * rd;
    }
    for i in 0..d {
        for j in 0..d {
            // vv_ij = sum_bd Q_ibjd e_b e_d = sum_b qe[i,b,j] e_b
            let mut r = 0.0;
            for b in 0..d {
                r += ws.qe[(i * d + b) * d + j] * e[b];
            }
            ws.vv[i * d + j] = r;
        }
    }
    for j in 0..d {
        // vjedved_j = sum_bcd Q_jbcd e_b ed_c ed_d = sum_cd qe[c,d,j] ed_c ed_d
        let mut r = 0.0;
        for c in 0..d {
            let mut rc = 0.0;
            for dd in 0..d {
                rc += ws.qe[(c * d + dd) * d + j] * ed[dd];
            }
            r += ed[c] * rc;
        }
        ws.vjedved[j] = r;
    }
    // T_abc = int N_a S_bc: wv_j = T(e, j, e), un_j = -1/2 T(j, e, e), wedved = T(e, ed, ed),
    // wdv_j = T(ed, j, e), njved_j = T(j, e, ed).
    let mut wedved = 0.0;
    for j in 0..d {
        ws.wv[j] = 0.0;
        ws.wdv[j] = 0.0;
    }
    for a in 0..d {
        for b in 0..d {
            let (mut te, mut ted) = (0.0, 0.0);
            for c in 0..d {
                let tv = t[(a * d + b) * d + c];
                te += tv * e[c];
                ted += tv * ed[c];
            }
            // te = T(a, b, e), ted = T(a, b, ed)
            ws.wv[b] += e[a] * te;
            ws.wdv[b] += ed[a] * te;
            wedved += e[a] * ed[b] * ted;
        }
    }
    for j in 0..d {
        let (mut un, mut nj) = (0.0, 0.0);
        for b in 0..d {
            let (mut te, mut ted) = (0.0, 0.0);
            for c in 0..d {
                let tv = t[(j * d + b) * d + c];
                te += tv * e[c];
                ted += tv * ed[c];
            }
            un += e[b] * te;
            nj += e[b] * ted;
        }
        ws.un[j] = -0.5 * un;
        ws.njved[j] = nj;
    }
    NonlinearTerms { u2, uved, wedved }
}

/// Cubic and quartic terms point by point, in the link's own coordinates.
#[inline(always)]
fn point_terms(
    l: &CLink,
    d: usize,
    e: &[f64],
    ed: &[f64],
    ws: &mut CompiledWorkspace,
) -> NonlinearTerms {
    for a in 0..d {
        ws.uv[a] = 0.0;
        ws.wv[a] = 0.0;
        ws.un[a] = 0.0;
        ws.vjedved[a] = 0.0;
        ws.wdv[a] = 0.0;
        ws.njved[a] = 0.0;
    }
    ws.vv[..d * d].fill(0.0);
    let (mut u2, mut uved, mut wedved) = (0.0, 0.0, 0.0);
    for p in &l.pts {
        // In nodal coordinates S(x) is zero outside its leading `nz` block and N(x) outside
        // one element's dofs: skipping exact zeros changes no sum.
        let nz = p.nz;
        let (mut w, mut wd, mut u, mut ved, mut edvd) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for a in p.w_lo..p.w_hi {
            w += p.w_row[a] * e[a];
            wd += p.w_row[a] * ed[a];
        }
        for a in 0..nz {
            let (mut r, mut rd) = (0.0, 0.0);
            for b in 0..nz {
                r += p.s[a * d + b] * e[b];
                rd += p.s[a * d + b] * ed[b];
            }
            ws.v[a] = r;
            ws.vd[a] = rd;
            u -= 0.5 * e[a] * r;
            ved += r * ed[a];
            edvd += ed[a] * rd;
        }
        let dm = p.dm;
        u2 += dm * u * u;
        uved += dm * u * ved;
        wedved += dm * w * edvd;
        for a in 0..nz {
            let va = dm * ws.v[a];
            ws.uv[a] += u * va;
            ws.wv[a] += w * va;
            ws.wdv[a] += wd * va;
            ws.vjedved[a] += edvd * va;
            for b in a..nz {
                ws.vv[a * d + b] += va * ws.v[b];
            }
        }
        for a in p.w_lo..p.w_hi {
            let na = dm * p.w_row[a];
            ws.un[a] += u * na;
            ws.njved[a] += ved * na;
        }
    }
    for a in 0..d {
        for b in (a + 1)..d {
            ws.vv[b * d + a] = ws.vv[a * d + b];
        }
    }
    NonlinearTerms { u2, uved, wedved }
}

/// The invariants of one link from its mass points (tip mass included as one more point).
fn compile_link(l: &LinkModel, prev: Vec<usize>, nonlinear: Nonlinear, fs: bool) -> CLink {
    let d = l.dim;
    let fs = fs && d > 0;
    let mut pts: Vec<(f64, f64, Vec<f64>, Vec<f64>)> = l
        .mass_points()
        .map(|p| (p.x, p.dm, p.w_row.to_vec(), p.s.to_vec()))
        .collect();
    let tip = l.tip_point();
    if l.tip_mass > 0.0 {
        pts.push((tip.x, l.tip_mass, tip.w_row.to_vec(), tip.s.to_vec()));
    }
    let (mut m, mut x1, mut x2) = (0.0, 0.0, 0.0);
    let mut n1 = vec![0.0; d];
    let mut nx = vec![0.0; d];
    let mut nn = vec![0.0; d * d];
    let mut s1 = vec![0.0; d * d];
    let mut sx = vec![0.0; d * d];
    let tensor = nonlinear == Nonlinear::Tensor;
    let mut t3 = vec![0.0; if tensor { d * d * d } else { 0 }];
    let mut q4 = vec![0.0; if tensor { d * d * d * d } else { 0 }];
    for (x, dm, w, s) in &pts {
        m += dm;
        x1 += dm * x;
        x2 += dm * x * x;
        for a in 0..d {
            n1[a] += dm * w[a];
            nx[a] += dm * x * w[a];
            for b in 0..d {
                nn[a * d + b] += dm * w[a] * w[b];
                if fs {
                    s1[a * d + b] += dm * s[a * d + b];
                    sx[a * d + b] += dm * x * s[a * d + b];
                }
            }
        }
        if tensor {
            for a in 0..d {
                for bc in 0..d * d {
                    t3[a * d * d + bc] += dm * w[a] * s[bc];
                }
            }
            for ab in 0..d * d {
                for cd in 0..d * d {
                    q4[ab * d * d + cd] += dm * s[ab] * s[cd];
                }
            }
        }
    }
    let pts = if nonlinear == Nonlinear::Points {
        pts.into_iter()
            .map(|(_, dm, w_row, s)| {
                let (w_lo, w_hi) = w_range(&w_row);
                let nz = s_block(&s, d);
                Pt {
                    dm,
                    w_row,
                    s,
                    w_lo,
                    w_hi,
                    nz,
                }
            })
            .collect()
    } else {
        vec![]
    };
    CLink {
        d,
        e_off: l.e_off,
        prev,
        nonlinear,
        m,
        x1,
        x2,
        n1,
        nx,
        nn,
        s1,
        sx,
        t3,
        q4,
        pts,
        length: l.length,
        tip_w: tip.w_row.to_vec(),
        tip_s: tip.s.to_vec(),
        tip_slope: l.tip_slope_row().to_vec(),
        hub_inertia: l.hub_inertia,
        tip_inertia: l.tip_inertia,
    }
}

impl CompiledChain {
    /// Link `i`'s invariants for the GPU tables (`backend/packed.rs`): `[m, int x, int x^2]`
    /// and `[int N, int x N, int N'N, int S, int x S, T, Q]` (empty where its form has none).
    pub(crate) fn link_invariants(&self, i: usize) -> ([f64; 3], [&[f64]; 7]) {
        let l = &self.links[i];
        (
            [l.m, l.x1, l.x2],
            [&l.n1, &l.nx, &l.nn, &l.s1, &l.sx, &l.t3, &l.q4],
        )
    }
}
