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
use super::lanes::Lane;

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
struct Pt<L = f64> {
    dm: L,
    w_row: Vec<L>,
    s: Vec<L>,
    /// `w_row` is zero outside `w_lo..w_hi`
    w_lo: usize,
    w_hi: usize,
    /// `s` is zero outside its leading `nz x nz` block
    nz: usize,
}

/// One link's invariants and what the recursion to the next link needs.
#[derive(Debug, Clone)]
struct CLink<L = f64> {
    d: usize,
    e_off: usize,
    /// columns that move this link's frame: joints `0..=i` and the elastic coordinates before
    prev: Vec<usize>,
    nonlinear: Nonlinear,
    /// `int dm`, `int x dm`, `int x^2 dm` (tip mass included)
    m: L,
    x1: L,
    x2: L,
    /// `int N dm`, `int x N dm` (d)
    n1: Vec<L>,
    nx: Vec<L>,
    /// `int N'N dm`, `int S dm`, `int x S dm` (d x d, row-major)
    nn: Vec<L>,
    s1: Vec<L>,
    sx: Vec<L>,
    /// `T_abc = int N_a S_bc dm` (d^3) and `Q_abcd = int S_ab S_cd dm` (d^4), Tensor only
    t3: Vec<L>,
    q4: Vec<L>,
    /// Points only
    pts: Vec<Pt<L>>,
    length: L,
    tip_w: Vec<L>,
    tip_s: Vec<L>,
    tip_slope: Vec<L>,
    hub_inertia: L,
    /// with a tip inertia in every lane or in none (a batch's structure)
    tip_inertia: L,
}

/// The frame carried from one link to the next: origin acceleration, angle, angular rate.
#[derive(Debug, Clone, Copy)]
struct Frame<L> {
    aox: L,
    aoy: L,
    phi: L,
    phid: L,
}

/// A [`Chain`] compiled for fast evaluation of `M(x)` and the bias; at `L = F64x4`, four
/// chains of one structure in lockstep ([`from_lanes`](CompiledChain::from_lanes)).
#[derive(Debug, Clone)]
pub struct CompiledChain<L = f64> {
    links: Vec<CLink<L>>,
    pub ndof: usize,
    pub n_joints: usize,
    g: L,
    kf: Vec<L>,
    friction: Vec<L>,
    max_d: usize,
}

/// Scratch space of [`CompiledChain`], sized once so that a stage does not allocate.
#[derive(Debug, Clone)]
pub struct CompiledWorkspace<L = f64> {
    jox: Vec<L>,
    joy: Vec<L>,
    a_phi: Vec<L>,
    gx: Vec<L>,
    gy: Vec<L>,
    // per link, `d` long (or d^2, d^3)
    se: Vec<L>,
    sed: Vec<L>,
    sxe: Vec<L>,
    sxed: Vec<L>,
    nne: Vec<L>,
    nned: Vec<L>,
    vt: Vec<L>,
    uv: Vec<L>,
    wv: Vec<L>,
    un: Vec<L>,
    vv: Vec<L>,
    vjedved: Vec<L>,
    wdv: Vec<L>,
    njved: Vec<L>,
    qe: Vec<L>,
    qee: Vec<L>,
    v: Vec<L>,
    vd: Vec<L>,
    /// inverse dynamics
    m: Vec<L>,
    bias: Vec<L>,
}

/// The quantities of one link and one stage that are cubic or quartic in `e` (zero without
/// foreshortening); names say the integrand, e.g. `uv_j = int u v_j dm` with `v = S e`.
struct NonlinearTerms<L> {
    u2: L,
    uved: L,
    wedved: L,
}

impl CompiledChain {
    /// Compile `chain`, choosing per link the faster form of the foreshortening terms.
    pub fn new(chain: &Chain) -> Self {
        Self::with_forms(chain, Nonlinear::choose)
    }

    /// Compile `chain` with the form `pick(foreshortening, link)` for every link (tests and
    /// benches compare the forms; [`new`](Self::new) picks the faster).
    pub fn with_forms(chain: &Chain, pick: impl Fn(bool, &LinkModel) -> Nonlinear) -> Self {
        // An exact link's mass-point tables are the floating link's: compiled, it would
        // silently be the floating model. Every caller routes such chains to the point form.
        assert!(
            !chain.has_exact(),
            "the compiled form has floating-frame links only (callers take exact links to chain.rs)"
        );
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

    /// Whether `self` and `c0` may be lanes of one batch: the same links, dimensions, forms,
    /// zeros that the point form skips, and tip inertias (present in both or in neither).
    pub fn same_structure(&self, c0: &CompiledChain) -> bool {
        let c = self;
        c.ndof == c0.ndof
            && c.n_joints == c0.n_joints
            && c.max_d == c0.max_d
            && c.kf.len() == c0.kf.len()
            && c.links.len() == c0.links.len()
            && c.links.iter().zip(&c0.links).all(|(l, l0)| {
                l.d == l0.d
                    && l.e_off == l0.e_off
                    && l.prev == l0.prev
                    && l.nonlinear == l0.nonlinear
                    && (l.tip_inertia > 0.0) == (l0.tip_inertia > 0.0)
                    && l.tip_s.len() == l0.tip_s.len()
                    && l.t3.len() == l0.t3.len()
                    && l.pts.len() == l0.pts.len()
                    && l.pts.iter().zip(&l0.pts).all(|(p, p0)| {
                        (p.w_lo, p.w_hi, p.nz, p.w_row.len(), p.s.len())
                            == (p0.w_lo, p0.w_hi, p0.nz, p0.w_row.len(), p0.s.len())
                    })
            })
    }

    /// Zip `lanes` (one chain per lane, `L::N` of them) into one chain of lanes; `None` when
    /// they differ in structure (links, dimensions, forms, the zeros the point form skips,
    /// which links carry a tip inertia), which lanes in lockstep must share.
    pub fn from_lanes<L: Lane>(lanes: &[&CompiledChain]) -> Option<CompiledChain<L>> {
        let c0 = *lanes.first()?;
        if lanes.len() != L::N {
            return None;
        }
        if !lanes.iter().all(|c| c.same_structure(c0)) {
            return None;
        }
        let s = |f: &dyn Fn(&CompiledChain) -> f64| L::from_fn(|i| f(lanes[i]));
        let v = |f: &dyn Fn(&CompiledChain) -> &Vec<f64>| -> Vec<L> {
            (0..f(c0).len())
                .map(|k| L::from_fn(|i| f(lanes[i])[k]))
                .collect()
        };
        let links = (0..c0.links.len())
            .map(|j| {
                let l0 = &c0.links[j];
                let ls = |f: &dyn Fn(&CLink) -> f64| s(&|c| f(&c.links[j]));
                let lv = |f: &dyn Fn(&CLink) -> &Vec<f64>| v(&|c| f(&c.links[j]));
                CLink {
                    d: l0.d,
                    e_off: l0.e_off,
                    prev: l0.prev.clone(),
                    nonlinear: l0.nonlinear,
                    m: ls(&|l| l.m),
                    x1: ls(&|l| l.x1),
                    x2: ls(&|l| l.x2),
                    n1: lv(&|l| &l.n1),
                    nx: lv(&|l| &l.nx),
                    nn: lv(&|l| &l.nn),
                    s1: lv(&|l| &l.s1),
                    sx: lv(&|l| &l.sx),
                    t3: lv(&|l| &l.t3),
                    q4: lv(&|l| &l.q4),
                    pts: (0..l0.pts.len())
                        .map(|k| {
                            let p0 = &l0.pts[k];
                            Pt {
                                dm: ls(&|l| l.pts[k].dm),
                                w_row: lv(&|l| &l.pts[k].w_row),
                                s: lv(&|l| &l.pts[k].s),
                                w_lo: p0.w_lo,
                                w_hi: p0.w_hi,
                                nz: p0.nz,
                            }
                        })
                        .collect(),
                    length: ls(&|l| l.length),
                    tip_w: lv(&|l| &l.tip_w),
                    tip_s: lv(&|l| &l.tip_s),
                    tip_slope: lv(&|l| &l.tip_slope),
                    hub_inertia: ls(&|l| l.hub_inertia),
                    tip_inertia: ls(&|l| l.tip_inertia),
                }
            })
            .collect();
        Some(CompiledChain {
            links,
            ndof: c0.ndof,
            n_joints: c0.n_joints,
            g: s(&|c| c.g),
            kf: v(&|c| &c.kf),
            friction: v(&|c| &c.friction),
            max_d: c0.max_d,
        })
    }
}

impl<L: Lane> CompiledChain<L> {
    pub fn workspace(&self) -> CompiledWorkspace<L> {
        let n = self.ndof;
        let d = self.max_d.max(1);
        let z = |k: usize| vec![L::zero(); k];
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
    #[inline]
    pub fn mass_and_bias(
        &self,
        x: &[L],
        xd: &[L],
        m: &mut [L],
        bias: &mut [L],
        ws: &mut CompiledWorkspace<L>,
    ) {
        let ndof = self.ndof;
        m[..ndof * ndof].fill(L::zero());
        bias[..ndof].fill(L::zero());
        ws.jox.fill(L::zero());
        ws.joy.fill(L::zero());
        ws.a_phi.fill(L::zero());
        let mut f = Frame {
            aox: L::zero(),
            aoy: L::zero(),
            phi: L::zero(),
            phid: L::zero(),
        };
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
        l: &CLink<L>,
        d: usize,
        x: &[L],
        xd: &[L],
        m: &mut [L],
        bias: &mut [L],
        ws: &mut CompiledWorkspace<L>,
        f: &mut Frame<L>,
    ) {
        let ndof = self.ndof;
        let k = L::splat;
        let zero = L::zero();
        let Frame {
            mut aox,
            mut aoy,
            mut phi,
            mut phid,
        } = *f;
        phi += x[i];
        phid += xd[i];
        ws.a_phi[i] = k(1.0);
        let (c, s) = (phi.cos(), phi.sin());
        let e = &x[l.e_off..l.e_off + d];
        let ed = &xd[l.e_off..l.e_off + d];
        // Origin Jacobian and acceleration in the link frame.
        for &q in &l.prev {
            ws.gx[q] = c * ws.jox[q] + s * ws.joy[q];
            ws.gy[q] = -s * ws.jox[q] + c * ws.joy[q];
        }
        let (a0x, a0y) = (c * aox + s * (aoy + self.g), -s * aox + c * (aoy + self.g));

        // Quadratic terms from the invariants.
        let fs = l.nonlinear != Nonlinear::Off;
        let mut w1 = zero;
        let mut wd1 = zero;
        for a in 0..d {
            w1 += l.n1[a] * e[a];
            wd1 += l.n1[a] * ed[a];
        }
        for a in 0..d {
            let (mut nne, mut nned) = (zero, zero);
            for b in 0..d {
                nne += l.nn[a * d + b] * e[b];
                nned += l.nn[a * d + b] * ed[b];
            }
            ws.nne[a] = nne;
            ws.nned[a] = nned;
        }
        if fs {
            for a in 0..d {
                let (mut se, mut sed, mut sxe, mut sxed) = (zero, zero, zero, zero);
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
                ws.se[a] = zero;
                ws.sed[a] = zero;
                ws.sxe[a] = zero;
                ws.sxed[a] = zero;
            }
        }
        let nl = match l.nonlinear {
            Nonlinear::Off => {
                for a in 0..d {
                    ws.uv[a] = zero;
                    ws.wv[a] = zero;
                    ws.un[a] = zero;
                    ws.vjedved[a] = zero;
                    ws.wdv[a] = zero;
                    ws.njved[a] = zero;
                }
                ws.vv[..d * d].fill(zero);
                NonlinearTerms {
                    u2: zero,
                    uved: zero,
                    wedved: zero,
                }
            }
            Nonlinear::Tensor => tensor_terms(l, d, e, ed, ws),
            Nonlinear::Points => point_terms(l, d, e, ed, ws),
        };
        let dot = |a: &[L], b: &[L]| -> L {
            let mut s = zero;
            for k in 0..d {
                s += a[k] * b[k];
            }
            s
        };
        let ubar = k(-0.5) * dot(e, &ws.se);
        let (pbx, pby) = (l.x1 + ubar, w1);
        let ipp = l.x2 - dot(e, &ws.sxe) + nl.u2 + dot(e, &ws.nne) + l.hub_inertia;
        let (pdbx, pdby) = (-dot(e, &ws.sed), wd1);
        let pddbx = -dot(ed, &ws.sed);
        let p_pd = -dot(e, &ws.sxed) - nl.uved + dot(e, &ws.nned);
        let ep_pdd = nl.wedved;
        // F = int a_c dm in the link frame, H = int (E p).a_c dm.
        let fx = l.m * a0x - phid * phid * pbx - k(2.0) * phid * pdby + pddbx;
        let fy = l.m * a0y - phid * phid * pby + k(2.0) * phid * pdbx;
        let (epx, epy) = (-pby, pbx);
        let h = epx * a0x + epy * a0y + k(2.0) * phid * p_pd + ep_pdd;

        // Rows and columns that move the frame.
        for (ia, &kk) in l.prev.iter().enumerate() {
            let (gxk, gyk, ak) = (ws.gx[kk], ws.gy[kk], ws.a_phi[kk]);
            bias[kk] += gxk * fx + gyk * fy + ak * h;
            let gpk = gxk * epx + gyk * epy;
            for &q in &l.prev[ia..] {
                let (gxq, gyq, aq) = (ws.gx[q], ws.gy[q], ws.a_phi[q]);
                let gpq = gxq * epx + gyq * epy;
                let v = l.m * (gxk * gxq + gyk * gyq) + aq * gpk + ak * gpq + ak * aq * ipp;
                // `prev` is ascending: (kk, q) is in the upper triangle.
                m[kk + q * ndof] += v;
            }
            for j in 0..d {
                // int P_j dm = (-(S1 e)_j, N1_j); int (E p).P_j = wv + nx + un
                let epp = nl_epp(l, ws, j);
                let v = -gxk * ws.se[j] + gyk * l.n1[j] + ak * epp;
                m[kk + (l.e_off + j) * ndof] += v;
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
                -ws.se[a] * a0x + l.n1[a] * a0y - phid * phid * pp + k(2.0) * phid * pepd + ppdd;
            for b in a..d {
                m[row + (l.e_off + b) * ndof] += l.nn[a * d + b] + ws.vv[a * d + b];
            }
        }

        // The tip: origin of the next link.
        let (mut ut, mut wt, mut wdt, mut udt, mut uddt) = (zero, zero, zero, zero, zero);
        for a in 0..d {
            wt += l.tip_w[a] * e[a];
            wdt += l.tip_w[a] * ed[a];
        }
        if fs {
            for a in 0..d {
                let (mut r, mut rd) = (zero, zero);
                for b in 0..d {
                    r += l.tip_s[a * d + b] * e[b];
                    rd += l.tip_s[a * d + b] * ed[b];
                }
                ws.vt[a] = r;
                ut -= k(0.5) * e[a] * r;
                udt -= r * ed[a];
                uddt -= ed[a] * rd;
            }
        }
        let (px, py) = (l.length + ut, wt);
        let (rpx, rpy) = (c * px - s * py, s * px + c * py);
        let (rpdx, rpdy) = (c * udt - s * wdt, s * udt + c * wdt);
        for &q in &l.prev {
            ws.jox[q] -= rpy * ws.a_phi[q];
            ws.joy[q] += rpx * ws.a_phi[q];
        }
        for a in 0..d {
            let dpx = if fs { -ws.vt[a] } else { zero };
            let dpy = l.tip_w[a];
            ws.jox[l.e_off + a] = c * dpx - s * dpy;
            ws.joy[l.e_off + a] = s * dpx + c * dpy;
        }
        aox += -phid * phid * rpx - k(2.0) * phid * rpdy + c * uddt;
        aoy += -phid * phid * rpy + k(2.0) * phid * rpdx + s * uddt;
        if d > 0 {
            let (mut slope, mut sloped) = (zero, zero);
            for a in 0..d {
                slope += l.tip_slope[a] * e[a];
                sloped += l.tip_slope[a] * ed[a];
                ws.a_phi[l.e_off + a] = l.tip_slope[a];
            }
            phi += slope;
            phid += sloped;
        }
        // Every lane has a tip inertia or none ([`CompiledChain::from_lanes`]).
        if l.tip_inertia.lane(0) > 0.0 {
            let ji = l.tip_inertia;
            let own = l.e_off..l.e_off + d;
            for (ia, &kk) in l.prev.iter().enumerate() {
                let va = ji * ws.a_phi[kk];
                for &q in &l.prev[ia..] {
                    m[kk + q * ndof] += va * ws.a_phi[q];
                }
                for q in own.clone() {
                    m[kk + q * ndof] += va * ws.a_phi[q];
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
    #[inline]
    pub fn inverse_dynamics(
        &self,
        q: &[L],
        qd: &[L],
        qdd: &[L],
        tau: &mut [L],
        ws: &mut CompiledWorkspace<L>,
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
#[inline(always)]
fn nl_epp<L: Lane>(l: &CLink<L>, ws: &CompiledWorkspace<L>, j: usize) -> L {
    ws.wv[j] + l.nx[j] + ws.un[j]
}

/// Cubic and quartic terms by contracting `T` and `Q` (d^4 + a few d^3 per stage).
#[inline(always)]
fn tensor_terms<L: Lane>(
    l: &CLink<L>,
    d: usize,
    e: &[L],
    ed: &[L],
    ws: &mut CompiledWorkspace<L>,
) -> NonlinearTerms<L> {
    let (d2, d3) = (d * d, d * d * d);
    let zero = L::zero();
    let k = L::splat;
    let q = &l.q4;
    let t = &l.t3;
    // qe[a,b,c] = sum_k Q_abck e_k
    for abc in 0..d3 {
        let mut r = zero;
        for kk in 0..d {
            r += q[abc * d + kk] * e[kk];
        }
        ws.qe[abc] = r;
    }
    // qee[a,b] = sum_c qe[a,b,c] e_c = sum_cd Q_abcd e_c e_d
    for ab in 0..d2 {
        let mut r = zero;
        for c in 0..d {
            r += ws.qe[ab * d + c] * e[c];
        }
        ws.qee[ab] = r;
    }
    let (mut u2, mut uved) = (zero, zero);
    for a in 0..d {
        let mut r = zero;
        let mut rd = zero;
        for b in 0..d {
            r += ws.qee[a * d + b] * e[b];
            rd += ws.qee[a * d + b] * ed[b];
        }
        // Q_abcd = Q_cdab: sum_ab Q_jdab e_a e_b = qee[j, d]
        ws.uv[a] = k(-0.5) * r;
        u2 += k(0.25) * e[a] * r;
        uved -= k(0.5) * e[a] * rd;
    }
    for i in 0..d {
        for j in 0..d {
            // vv_ij = sum_bd Q_ibjd e_b e_d = sum_b qe[i,b,j] e_b
            let mut r = zero;
            for b in 0..d {
                r += ws.qe[(i * d + b) * d + j] * e[b];
            }
            ws.vv[i * d + j] = r;
        }
    }
    for j in 0..d {
        // vjedved_j = sum_bcd Q_jbcd e_b ed_c ed_d = sum_cd qe[c,d,j] ed_c ed_d
        let mut r = zero;
        for c in 0..d {
            let mut rc = zero;
            for dd in 0..d {
                rc += ws.qe[(c * d + dd) * d + j] * ed[dd];
            }
            r += ed[c] * rc;
        }
        ws.vjedved[j] = r;
    }
    // T_abc = int N_a S_bc: wv_j = T(e, j, e), un_j = -1/2 T(j, e, e), wedved = T(e, ed, ed),
    // wdv_j = T(ed, j, e), njved_j = T(j, e, ed).
    let mut wedved = zero;
    for j in 0..d {
        ws.wv[j] = zero;
        ws.wdv[j] = zero;
    }
    for a in 0..d {
        for b in 0..d {
            let (mut te, mut ted) = (zero, zero);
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
        let (mut un, mut nj) = (zero, zero);
        for b in 0..d {
            let (mut te, mut ted) = (zero, zero);
            for c in 0..d {
                let tv = t[(j * d + b) * d + c];
                te += tv * e[c];
                ted += tv * ed[c];
            }
            un += e[b] * te;
            nj += e[b] * ted;
        }
        ws.un[j] = k(-0.5) * un;
        ws.njved[j] = nj;
    }
    NonlinearTerms { u2, uved, wedved }
}

/// Cubic and quartic terms point by point, in the link's own coordinates.
#[inline(always)]
fn point_terms<L: Lane>(
    l: &CLink<L>,
    d: usize,
    e: &[L],
    ed: &[L],
    ws: &mut CompiledWorkspace<L>,
) -> NonlinearTerms<L> {
    let zero = L::zero();
    let k = L::splat;
    for a in 0..d {
        ws.uv[a] = zero;
        ws.wv[a] = zero;
        ws.un[a] = zero;
        ws.vjedved[a] = zero;
        ws.wdv[a] = zero;
        ws.njved[a] = zero;
    }
    ws.vv[..d * d].fill(zero);
    let (mut u2, mut uved, mut wedved) = (zero, zero, zero);
    for p in &l.pts {
        // In nodal coordinates S(x) is zero outside its leading `nz` block and N(x) outside
        // one element's dofs: skipping exact zeros changes no sum.
        let nz = p.nz;
        let (mut w, mut wd, mut u, mut ved, mut edvd) = (zero, zero, zero, zero, zero);
        for a in p.w_lo..p.w_hi {
            w += p.w_row[a] * e[a];
            wd += p.w_row[a] * ed[a];
        }
        for a in 0..nz {
            let (mut r, mut rd) = (zero, zero);
            for b in 0..nz {
                r += p.s[a * d + b] * e[b];
                rd += p.s[a * d + b] * ed[b];
            }
            ws.v[a] = r;
            ws.vd[a] = rd;
            u -= k(0.5) * e[a] * r;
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
