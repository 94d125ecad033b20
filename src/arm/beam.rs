//! One flexible link as a clamped-free Euler-Bernoulli beam: Hermite-cubic elements, Gauss
//! tables, clamped-free modes. It knows nothing of the chain the beam belongs to.
//!
//! Nodal DOFs are `(w, w')` at nodes `1..=N_e`; node 0 (the joint) is clamped, so a link with
//! `N_e` elements has `2 N_e` nodal coordinates. Everything a chain needs from a beam is a
//! linear map from the link's elastic coordinates (nodal, or modal when `e = Phi eta`) to
//! `w(x)`, `w'(x)`, `w''(x)` and the foreshortening matrix `S(x) = int_0^x N'^T N' ds`.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// Gauss-Legendre nodes and weights on `[0, 1]` for `n` points, by Newton iteration on the
/// Legendre polynomial (exact to rounding for the small `n` used here). An `n`-point rule is
/// exact for polynomials of degree `2n - 1`.
pub fn gauss_legendre_unit(n: usize) -> Vec<(f64, f64)> {
    assert!(n >= 1, "a Gauss rule needs at least one point");
    if n == 1 {
        return vec![(0.5, 1.0)];
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        // Initial guess for the i-th root of P_n on [-1, 1], then Newton on P_n.
        let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p_prev, mut p) = (1.0, z);
            for k in 2..=n {
                let kf = k as f64;
                let p_next = ((2.0 * kf - 1.0) * z * p - (kf - 1.0) * p_prev) / kf;
                p_prev = p;
                p = p_next;
            }
            dp = n as f64 * (z * p - p_prev) / (z * z - 1.0);
            let dz = p / dp;
            z -= dz;
            if dz.abs() < 1e-16 {
                break;
            }
        }
        let w = 2.0 / ((1.0 - z * z) * dp * dp);
        out.push(((1.0 - z) / 2.0, w / 2.0));
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Hermite-cubic shape functions of one element of length `l` at `xi` in `[0, 1]`:
/// values, first and second derivatives with respect to `x`, ordered `[w_a, w'_a, w_b, w'_b]`.
pub fn hermite(xi: f64, l: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let (x2, x3) = (xi * xi, xi * xi * xi);
    let n = [
        1.0 - 3.0 * x2 + 2.0 * x3,
        l * (xi - 2.0 * x2 + x3),
        3.0 * x2 - 2.0 * x3,
        l * (x3 - x2),
    ];
    let d = [
        (-6.0 * xi + 6.0 * x2) / l,
        1.0 - 4.0 * xi + 3.0 * x2,
        (6.0 * xi - 6.0 * x2) / l,
        3.0 * x2 - 2.0 * xi,
    ];
    let dd = [
        (-6.0 + 12.0 * xi) / (l * l),
        (-4.0 + 6.0 * xi) / l,
        (6.0 - 12.0 * xi) / (l * l),
        (6.0 * xi - 2.0) / l,
    ];
    (n, d, dd)
}

/// Physical description of one beam and what it carries at its free end.
#[derive(Debug, Clone, PartialEq)]
pub struct BeamProps {
    /// m
    pub length: f64,
    /// bending stiffness E I, N m^2
    pub ei: f64,
    /// mass per length rho A, kg/m
    pub rho_a: f64,
    pub elements: usize,
    /// point mass at the free end, kg
    pub tip_mass: f64,
    /// rotary inertia at the free end, kg m^2
    pub tip_inertia: f64,
}

/// Finite-element model of a clamped-free beam (nodal coordinates).
#[derive(Debug, Clone)]
pub struct BeamFe {
    pub props: BeamProps,
    /// element length, m
    pub l_el: f64,
    /// consistent mass including the tip mass and tip inertia (2 N_e square)
    pub mass: DMatrix<f64>,
    /// bending stiffness (2 N_e square)
    pub stiffness: DMatrix<f64>,
}

impl BeamFe {
    pub fn new(props: BeamProps) -> Self {
        let ne = props.elements;
        let l = props.length / ne as f64;
        let dim = 2 * ne;
        let mut mass = DMatrix::zeros(dim, dim);
        let mut stiffness = DMatrix::zeros(dim, dim);
        let ke = element_stiffness(props.ei, l);
        let me = element_mass(props.rho_a, l);
        for el in 0..ne {
            let dofs = element_dofs(el);
            for (a, ga) in dofs.iter().enumerate() {
                let Some(ga) = ga else { continue };
                for (b, gb) in dofs.iter().enumerate() {
                    let Some(gb) = gb else { continue };
                    mass[(*ga, *gb)] += me[a][b];
                    stiffness[(*ga, *gb)] += ke[a][b];
                }
            }
        }
        mass[(dim - 2, dim - 2)] += props.tip_mass;
        mass[(dim - 1, dim - 1)] += props.tip_inertia;
        BeamFe {
            props,
            l_el: l,
            mass,
            stiffness,
        }
    }

    pub fn dim(&self) -> usize {
        2 * self.props.elements
    }

    /// Clamped-free natural frequencies (rad/s, ascending) and mass-normalised mode shapes
    /// (columns, `Phi^T M Phi = I`) of the beam with its tip mass and inertia.
    pub fn modes(&self) -> (Vec<f64>, DMatrix<f64>) {
        generalized_eigen(&self.stiffness, &self.mass)
    }

    /// Index of the element containing `x` and the local coordinate `xi` in `[0, 1]`.
    pub fn locate(&self, x: f64) -> (usize, f64) {
        let ne = self.props.elements;
        let el = ((x / self.l_el).floor() as usize).min(ne - 1);
        let xi = ((x - el as f64 * self.l_el) / self.l_el).clamp(0.0, 1.0);
        (el, xi)
    }

    /// Rows mapping nodal coordinates to `w(x)`, `w'(x)`, `w''(x)`.
    pub fn rows_at(&self, x: f64) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
        let (el, xi) = self.locate(x);
        self.rows_in_element(el, xi)
    }

    /// As [`rows_at`](Self::rows_at) but on a chosen element (curvature jumps at nodes, so the
    /// stress check asks for both sides of each node).
    pub fn rows_in_element(
        &self,
        el: usize,
        xi: f64,
    ) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
        let dim = self.dim();
        let (n, d, dd) = hermite(xi, self.l_el);
        let mut rw = DVector::zeros(dim);
        let mut rd = DVector::zeros(dim);
        let mut rdd = DVector::zeros(dim);
        for (a, g) in element_dofs(el).iter().enumerate() {
            if let Some(g) = g {
                rw[*g] = n[a];
                rd[*g] = d[a];
                rdd[*g] = dd[a];
            }
        }
        (rw, rd, rdd)
    }

    /// Foreshortening matrix `S(x) = int_0^x N'(s)^T N'(s) ds`, so that
    /// `u(x) = -1/2 e^T S(x) e`. The integrand is of degree 4 per element: 3 Gauss points are exact.
    pub fn foreshortening_at(&self, x: f64) -> DMatrix<f64> {
        let dim = self.dim();
        let (el_x, xi_x) = self.locate(x);
        let mut s = DMatrix::zeros(dim, dim);
        let g3 = gauss_legendre_unit(3);
        for el in 0..=el_x {
            let span = if el < el_x { 1.0 } else { xi_x };
            if span <= 0.0 {
                continue;
            }
            for &(xi_g, w_g) in &g3 {
                let (_, d, _) = hermite(xi_g * span, self.l_el);
                let dofs = element_dofs(el);
                let weight = w_g * span * self.l_el;
                for (a, ga) in dofs.iter().enumerate() {
                    let Some(ga) = ga else { continue };
                    for (b, gb) in dofs.iter().enumerate() {
                        let Some(gb) = gb else { continue };
                        s[(*ga, *gb)] += weight * d[a] * d[b];
                    }
                }
            }
        }
        s
    }
}

/// Global indices of an element's `[w_a, w'_a, w_b, w'_b]`; `None` for the clamped root node.
fn element_dofs(el: usize) -> [Option<usize>; 4] {
    let b = 2 * el;
    if el == 0 {
        [None, None, Some(0), Some(1)]
    } else {
        [Some(b - 2), Some(b - 1), Some(b), Some(b + 1)]
    }
}

/// Standard Euler-Bernoulli element stiffness `EI/l^3 [12 6l -12 6l; ...]`.
pub fn element_stiffness(ei: f64, l: f64) -> [[f64; 4]; 4] {
    let k = ei / (l * l * l);
    let (l2, l1) = (l * l, l);
    [
        [12.0 * k, 6.0 * l1 * k, -12.0 * k, 6.0 * l1 * k],
        [6.0 * l1 * k, 4.0 * l2 * k, -6.0 * l1 * k, 2.0 * l2 * k],
        [-12.0 * k, -6.0 * l1 * k, 12.0 * k, -6.0 * l1 * k],
        [6.0 * l1 * k, 2.0 * l2 * k, -6.0 * l1 * k, 4.0 * l2 * k],
    ]
}

/// Consistent element mass `rho A l / 420 [156 22l 54 -13l; ...]`.
pub fn element_mass(rho_a: f64, l: f64) -> [[f64; 4]; 4] {
    let m = rho_a * l / 420.0;
    let l2 = l * l;
    [
        [156.0 * m, 22.0 * l * m, 54.0 * m, -13.0 * l * m],
        [22.0 * l * m, 4.0 * l2 * m, 13.0 * l * m, -3.0 * l2 * m],
        [54.0 * m, 13.0 * l * m, 156.0 * m, -22.0 * l * m],
        [-13.0 * l * m, -3.0 * l2 * m, -22.0 * l * m, 4.0 * l2 * m],
    ]
}

/// Solve `K v = w^2 M v` for symmetric `K` and symmetric positive definite `M`. Returns the
/// angular frequencies in ascending order (negative eigenvalues from round-off clamp to 0)
/// and the mass-normalised eigenvectors as columns.
pub fn generalized_eigen(k: &DMatrix<f64>, m: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
    let n = k.nrows();
    let chol = m
        .clone()
        .cholesky()
        .expect("mass matrix of a beam or arm is positive definite");
    let l = chol.l();
    let l_inv = l
        .clone()
        .try_inverse()
        .expect("Cholesky factor is invertible");
    let a = &l_inv * k * l_inv.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let eig = SymmetricEigen::new(a);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let mut omegas = Vec::with_capacity(n);
    let mut phi = DMatrix::zeros(n, n);
    let l_inv_t = l_inv.transpose();
    for (col, &i) in order.iter().enumerate() {
        omegas.push(eig.eigenvalues[i].max(0.0).sqrt());
        let v = &l_inv_t * eig.eigenvectors.column(i);
        phi.set_column(col, &v);
    }
    (omegas, phi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_rules_integrate_polynomials_exactly() {
        for n in 1..=8 {
            let rule = gauss_legendre_unit(n);
            let wsum: f64 = rule.iter().map(|p| p.1).sum();
            assert!((wsum - 1.0).abs() < 1e-14, "n={n} weights sum {wsum}");
            // int_0^1 x^k dx = 1/(k+1), exact for k <= 2n-1
            for k in 0..(2 * n) {
                let q: f64 = rule.iter().map(|&(x, w)| w * x.powi(k as i32)).sum();
                assert!((q - 1.0 / (k as f64 + 1.0)).abs() < 1e-14, "n={n} k={k}");
            }
        }
    }

    #[test]
    fn shape_functions_interpolate_nodal_values() {
        let l = 0.3;
        let (n0, d0, _) = hermite(0.0, l);
        let (n1, d1, _) = hermite(1.0, l);
        assert_eq!(n0, [1.0, 0.0, 0.0, 0.0]);
        assert!((d0[1] - 1.0).abs() < 1e-15 && d0[0].abs() < 1e-15);
        assert!((n1[2] - 1.0).abs() < 1e-15 && n1[0].abs() < 1e-15);
        assert!((d1[3] - 1.0).abs() < 1e-15);
    }
}
