//! The geometrically exact link: an inextensible, shear-free Euler-Bernoulli centreline, exact
//! in its rotation. It knows nothing of the chain: it turns the link's elastic coordinates into
//! the positions, Jacobians and velocity-product accelerations of its mass points in the link's
//! base frame, which `chain.rs` composes exactly as it composes a floating-frame link's.
//!
//! # Discretisation
//! The elastic coordinates are those of the floating-frame link (Hermite nodal `(w, w')`, or
//! the same clamped-free modes), but they now describe the rotation of the centreline,
//! `theta(s) = w_h'(s) = sum_i N_i'(s) e_i`: on each element `theta` is a quadratic, continuous
//! across nodes, with `theta(0) = 0` at the clamped root. That is the full space of continuous
//! piecewise-quadratic rotations (two coordinates per element), so
//! - `theta'` is piecewise linear (square-integrable) and the bending energy
//!   `1/2 int EI theta'^2 ds = 1/2 e^T K e` is today's stiffness matrix, exactly;
//! - the tip slope passed to the next link, `theta(L)`, is today's tip-slope row;
//! - the stress `E c |theta'|` uses today's curvature rows (exact curvature: `s` is arc length);
//! - for small `theta`, `x = int cos(theta) = s - 1/2 int w'^2 + O(e^4)` and
//!   `y = int sin(theta) = w + O(e^3)`: today's model with foreshortening, to second order.
//!
//! # Quadrature
//! Positions are `r(s) = int_0^s (cos theta, sin theta) ds'`. The mass points are the 6 Gauss
//! points of each element (as for the floating link); the integral from an element's start to
//! each of its Gauss points uses the Gauss-collocation integration matrix
//! `A_pq = int_0^{xi_p} l_q(xi) d xi` (`l_q` the Lagrange basis on the same 6 nodes), so one
//! `sin_cos` per mass point serves the position of every point of the element. `A` integrates
//! polynomials of degree 5 exactly; `cos(theta) ~ 1 - theta^2/2` is of degree 4 on an element,
//! so the second-order terms are integrated exactly, as in the floating link. The element end
//! uses the Gauss weights (degree 11).
//! The Jacobian column of `e_i` is `int_0^s (-sin theta, cos theta) N_i'` and the
//! velocity-product acceleration is `-int_0^s (cos theta, sin theta) theta_dot^2`, with the
//! same quadrature.

use super::beam::{gauss_legendre_unit, BeamFe};
use nalgebra::{DMatrix, DVector};

/// Gauss points (mass points) per element.
pub const GAUSS: usize = 6;

/// The pre-computed tables of one exact link.
#[derive(Debug, Clone)]
pub struct ExactLink {
    elements: usize,
    /// elastic coordinates of the link (nodal or modal)
    dim: usize,
    /// element length, m
    h: f64,
    /// mass per length, kg/m
    rho_a: f64,
    w: [f64; GAUSS],
    /// `a[p][q] = int_0^{xi_p} l_q`
    a: [[f64; GAUSS]; GAUSS],
    /// rows mapping the elastic coordinates to `theta` at each Gauss point, element-major
    rows: Vec<f64>,
    /// per element, the columns its rows can be non-zero on (`lo..hi`)
    cols: Vec<(usize, usize)>,
}

/// What [`ExactLink::tables`] lends.
#[derive(Debug, Clone, Copy)]
pub struct ExactTables<'a> {
    pub h: f64,
    pub rho_a: f64,
    pub elements: usize,
    pub w: &'a [f64; GAUSS],
    pub a: &'a [[f64; GAUSS]; GAUSS],
    pub rows: &'a [f64],
}

/// Scratch space of [`ExactLink::visit`], sized for the chain's coordinates.
#[derive(Debug, Clone, Default)]
pub struct ExactScratch {
    jbx: Vec<f64>,
    jby: Vec<f64>,
    jx: Vec<f64>,
    jy: Vec<f64>,
}

impl ExactScratch {
    pub fn new(ndof: usize) -> Self {
        let z = vec![0.0; ndof];
        ExactScratch {
            jbx: z.clone(),
            jby: z.clone(),
            jx: z.clone(),
            jy: z,
        }
    }
}

/// One mass point of an exact link, in the link's base frame.
#[derive(Debug)]
pub struct LocalPoint<'a> {
    /// kg (0 for the tip)
    pub dm: f64,
    /// the tip `s = L`, visited last
    pub tip: bool,
    /// position `r(s)`
    pub p: (f64, f64),
    /// velocity `dr/de . ed`
    pub v: (f64, f64),
    /// velocity-product acceleration (`edd = 0`)
    pub a: (f64, f64),
    /// `dr_x/de`, `dr_y/de` (`dim` each)
    pub jx: &'a [f64],
    pub jy: &'a [f64],
}

impl ExactLink {
    /// The tables of an exact link on `beam`'s mesh, in the coordinates `basis` maps to nodal
    /// ones (`modal`: the columns are modes, dense over the link).
    pub fn new(beam: &BeamFe, basis: &DMatrix<f64>, modal: bool) -> Self {
        let elements = beam.props.elements;
        let dim = basis.ncols();
        let rule = gauss_legendre_unit(GAUSS);
        let mut xi = [0.0; GAUSS];
        let mut w = [0.0; GAUSS];
        for (q, &(x, wq)) in rule.iter().enumerate() {
            xi[q] = x;
            w[q] = wq;
        }
        // A_pq = int_0^{xi_p} l_q: l_q is of degree 5, the 6-point rule on [0, xi_p] is exact.
        let mut a = [[0.0; GAUSS]; GAUSS];
        for p in 0..GAUSS {
            for &(t, wt) in &rule {
                let s = t * xi[p];
                for q in 0..GAUSS {
                    let mut l = 1.0;
                    for m in 0..GAUSS {
                        if m != q {
                            l *= (s - xi[m]) / (xi[q] - xi[m]);
                        }
                    }
                    a[p][q] += wt * xi[p] * l;
                }
            }
        }
        let mut rows = Vec::with_capacity(elements * GAUSS * dim);
        let mut cols = Vec::with_capacity(elements);
        for el in 0..elements {
            for &x in &xi {
                let (_, rd, _) = beam.rows_in_element(el, x);
                let r: DVector<f64> = basis.transpose() * rd;
                rows.extend(r.iter().copied());
            }
            cols.push(if modal {
                (0, dim)
            } else if el == 0 {
                (0, 2)
            } else {
                (2 * el - 2, 2 * el + 2)
            });
        }
        ExactLink {
            elements,
            dim,
            h: beam.l_el,
            rho_a: beam.props.rho_a,
            w,
            a,
            rows,
            cols,
        }
    }

    /// The tables the GPU kernel reads (`backend/packed.rs`, `push_exact`), the very numbers
    /// `visit` uses: element length (m), mass per length (kg/m), elements, the Gauss weights,
    /// `A_pq = int_0^{xi_p} l_q`, and the `theta` rows at every Gauss point (element-major,
    /// `dim` each, dense over the link's coordinates).
    pub fn tables(&self) -> ExactTables<'_> {
        ExactTables {
            h: self.h,
            rho_a: self.rho_a,
            elements: self.elements,
            w: &self.w,
            a: &self.a,
            rows: &self.rows,
        }
    }

    /// Mass points [`ExactLink::visit`] visits before the tip.
    pub fn mass_points(&self) -> usize {
        self.elements * GAUSS
    }

    fn row(&self, el: usize, q: usize) -> &[f64] {
        let o = (el * GAUSS + q) * self.dim;
        &self.rows[o..o + self.dim]
    }

    /// Call `f` on every mass point, element by element, then on the tip (`tip = true`, last),
    /// at coordinates `e` and rates `ed`.
    pub fn visit<F: FnMut(&LocalPoint)>(
        &self,
        e: &[f64],
        ed: &[f64],
        s: &mut ExactScratch,
        mut f: F,
    ) {
        let d = self.dim;
        let h = self.h;
        s.jbx[..d].fill(0.0);
        s.jby[..d].fill(0.0);
        let (mut b, mut bv, mut ba) = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0));
        for el in 0..self.elements {
            let (lo, hi) = self.cols[el];
            // Per Gauss point: (cos, sin), velocity and acceleration integrands.
            let mut fc = [0.0; GAUSS];
            let mut fs = [0.0; GAUSS];
            let mut td = [0.0; GAUSS];
            for q in 0..GAUSS {
                let row = &self.row(el, q)[lo..hi];
                let (mut th, mut thd) = (0.0, 0.0);
                for (k, r) in row.iter().enumerate() {
                    th += r * e[lo + k];
                    thd += r * ed[lo + k];
                }
                let (sn, cs) = th.sin_cos();
                fc[q] = cs;
                fs[q] = sn;
                td[q] = thd;
            }
            for p in 0..GAUSS {
                let (mut p_, mut v_, mut a_) = (b, bv, ba);
                s.jx[..d].copy_from_slice(&s.jbx[..d]);
                s.jy[..d].copy_from_slice(&s.jby[..d]);
                for q in 0..GAUSS {
                    let k = h * self.a[p][q];
                    add_integrand(k, fc[q], fs[q], td[q], &mut p_, &mut v_, &mut a_);
                    let (kx, ky) = (-k * fs[q], k * fc[q]);
                    let row = &self.row(el, q)[lo..hi];
                    for (c, r) in row.iter().enumerate() {
                        s.jx[lo + c] += kx * r;
                        s.jy[lo + c] += ky * r;
                    }
                }
                f(&LocalPoint {
                    dm: self.rho_a * h * self.w[p],
                    tip: false,
                    p: p_,
                    v: v_,
                    a: a_,
                    jx: &s.jx[..d],
                    jy: &s.jy[..d],
                });
            }
            for q in 0..GAUSS {
                let k = h * self.w[q];
                add_integrand(k, fc[q], fs[q], td[q], &mut b, &mut bv, &mut ba);
                let (kx, ky) = (-k * fs[q], k * fc[q]);
                let row = &self.row(el, q)[lo..hi];
                for (c, r) in row.iter().enumerate() {
                    s.jbx[lo + c] += kx * r;
                    s.jby[lo + c] += ky * r;
                }
            }
        }
        f(&LocalPoint {
            dm: 0.0,
            tip: true,
            p: b,
            v: bv,
            a: ba,
            jx: &s.jbx[..d],
            jy: &s.jby[..d],
        });
    }

    /// Tip position `r(L)` in the link's base frame.
    pub fn tip_position(&self, e: &[f64]) -> (f64, f64) {
        let (mut x, mut y) = (0.0, 0.0);
        for el in 0..self.elements {
            let (lo, hi) = self.cols[el];
            for q in 0..GAUSS {
                let row = &self.row(el, q)[lo..hi];
                let th: f64 = row.iter().zip(&e[lo..hi]).map(|(r, v)| r * v).sum();
                let (sn, cs) = th.sin_cos();
                x += self.h * self.w[q] * cs;
                y += self.h * self.w[q] * sn;
            }
        }
        (x, y)
    }
}

/// Add `k` times the integrands of position `(cos, sin)`, velocity `(-sin, cos) theta_dot` and
/// velocity-product acceleration `-(cos, sin) theta_dot^2`.
#[inline(always)]
fn add_integrand(
    k: f64,
    c: f64,
    s: f64,
    td: f64,
    p: &mut (f64, f64),
    v: &mut (f64, f64),
    a: &mut (f64, f64),
) {
    p.0 += k * c;
    p.1 += k * s;
    v.0 -= k * s * td;
    v.1 += k * c * td;
    let t2 = k * td * td;
    a.0 -= c * t2;
    a.1 -= s * t2;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integration_matrix_integrates_quintics_from_zero() {
        let beam = BeamFe::new(super::super::beam::BeamProps {
            length: 1.0,
            ei: 1.0,
            rho_a: 1.0,
            elements: 1,
            tip_mass: 0.0,
            tip_inertia: 0.0,
        });
        let ex = ExactLink::new(&beam, &DMatrix::identity(2, 2), false);
        let rule = gauss_legendre_unit(GAUSS);
        for k in 0..GAUSS {
            for (p, &(xp, _)) in rule.iter().enumerate() {
                let q: f64 = (0..GAUSS)
                    .map(|q| ex.a[p][q] * rule[q].0.powi(k as i32))
                    .sum();
                let want = xp.powi(k as i32 + 1) / (k as f64 + 1.0);
                assert!((q - want).abs() < 1e-14, "k={k} p={p}: {q} vs {want}");
            }
        }
    }
}
