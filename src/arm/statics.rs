//! The static equilibrium of a chain under gravity with its joints held: a nonlinear solve of
//! `K e + G_e(q, e) = 0` for the elastic coordinates (`G` the generalized gravity forces), the
//! same for both link kinematics. It knows nothing of time integration.
//!
//! Newton's method on the full load; when a Newton solve fails (no convergence in its
//! iterations, a growing residual), the load is applied in steps `lambda G` from the last
//! converged state, halving the step down to 1/1024 of the load; a chain with an exact link
//! steps from the start, each step adding at most 0.5 rad to the linear tip rotation. Converged means a residual
//! below `1e-9` of the forces at play, `max(|lambda G|, |K e|)` (infinity norms): the test does
//! not depend on units or on how soft the link is.

use super::chain::Chain;
use nalgebra::DVector;

/// Why a static equilibrium could not be found.
#[derive(Debug, Clone, thiserror::Error)]
#[error(
    "static equilibrium under gravity did not converge (or found only unstable ones): reached {:.1} % of the load, the next \
     load step left a residual of {residual:.3e} against forces of {scale:.3e} (tolerance \
     {RELATIVE_TOL:e} of them) after {iterations} Newton steps in all; the arm may be too soft \
     for its own weight: try initial = \"undeformed\"",
    100.0 * .load_reached
)]
pub struct StaticError {
    pub iterations: usize,
    /// residual of the last failed Newton solve (infinity norm), N or N m
    pub residual: f64,
    /// the forces it is measured against, `max(|lambda G|, |K e|)`
    pub scale: f64,
    /// fraction of the gravity load in equilibrium when the solve gave up
    pub load_reached: f64,
}

/// Convergence: residual below this fraction of the forces at play.
pub const RELATIVE_TOL: f64 = 1e-9;
const NEWTON_ITER: usize = 30;
const SMALLEST_STEP: f64 = 1.0 / 1024.0;
/// rad: the largest linear tip rotation one load step of an exact link may add
const MAX_TURN: f64 = 0.5;

fn inf_norm(v: &DVector<f64>) -> f64 {
    v.iter().fold(0.0_f64, |a, b| a.max(b.abs()))
}

/// Elastic coordinates in equilibrium under gravity with the joints held at `q`; returns the
/// full coordinate vector `[q, e]`.
pub fn equilibrium(chain: &Chain, q: &[f64]) -> Result<Vec<f64>, StaticError> {
    let n = chain.ndof;
    let nq = chain.n_joints;
    let mut x = vec![0.0; n];
    x[..nq].copy_from_slice(q);
    if n == nq || chain.g == 0.0 {
        return Ok(x);
    }
    let ne = n - nq;
    let k = chain.linear_stiffness();
    let k_ee = k.view((nq, nq), (ne, ne)).into_owned();
    let mut ws = chain.workspace();
    let mut buf = vec![0.0; n];
    let mut gravity = |x: &[f64]| -> DVector<f64> {
        chain.gravity_forces(x, &mut buf, &mut ws);
        DVector::from_column_slice(&buf[nq..])
    };
    let g0 = gravity(&x);
    let load = inf_norm(&g0);
    if load == 0.0 {
        return Ok(x);
    }
    // A length scale of the coordinates for the finite-difference steps: the linear answer.
    let e_lin = k_ee
        .clone()
        .cholesky()
        .map(|c| c.solve(&(-&g0)))
        .unwrap_or_else(|| DVector::from_element(ne, 1.0));
    let e_scale = inf_norm(&e_lin).max(1e-12);
    // Tangent: K + lambda dG/de, dG/de by central differences (symmetric: gravity is
    // conservative; symmetrised against the differences' noise).
    let tangent = |x: &mut [f64], lambda: f64, gravity: &mut dyn FnMut(&[f64]) -> DVector<f64>| {
        let mut jac = k_ee.clone();
        for b in 0..ne {
            let keep = x[nq + b];
            let h = 1e-6 * (keep.abs() + e_scale);
            x[nq + b] = keep + h;
            let gp = gravity(x);
            x[nq + b] = keep - h;
            let gm = gravity(x);
            x[nq + b] = keep;
            for a in 0..ne {
                jac[(a, b)] += lambda * (gp[a] - gm[a]) / (2.0 * h);
            }
        }
        (&jac + jac.transpose()) * 0.5
    };
    // An exact link's equilibria branch at large rotations (a cantilever can curl past its
    // load): steps of at most MAX_TURN rad of the linear tip rotation keep Newton on the branch
    // that starts at the undeformed state. The floating link takes the whole load at once.
    let turn_lin = chain
        .links
        .iter()
        .filter(|l| l.is_exact())
        .map(|l| {
            let row = l.tip_slope_row();
            let o = l.e_off - nq;
            row.iter()
                .zip(&e_lin.as_slice()[o..o + l.dim])
                .map(|(r, v)| r * v)
                .sum::<f64>()
                .abs()
        })
        .fold(0.0_f64, f64::max);
    let max_step = if turn_lin > MAX_TURN {
        MAX_TURN / turn_lin
    } else {
        1.0
    };
    let mut e_done = DVector::<f64>::zeros(ne);
    let (mut lambda_done, mut step) = (0.0_f64, max_step);
    let mut iterations = 0;
    let set = |x: &mut [f64], e: &DVector<f64>| x[nq..].copy_from_slice(e.as_slice());
    loop {
        let lambda = (lambda_done + step).min(1.0);
        let mut e = e_done.clone();
        let mut last = (f64::INFINITY, load);
        let mut converged = false;
        let mut first_res = f64::INFINITY;
        for it in 0..NEWTON_ITER {
            iterations += 1;
            set(&mut x, &e);
            let ge = gravity(&x) * lambda;
            let ke = &k_ee * &e;
            let r = &ke + &ge;
            let scale = inf_norm(&ge).max(inf_norm(&ke)).max(lambda * load);
            let res = inf_norm(&r);
            last = (res, scale);
            if !res.is_finite() {
                break;
            }
            if res <= RELATIVE_TOL * scale {
                converged = true;
                break;
            }
            if it == 0 {
                first_res = res;
            } else if res > 1e3 * first_res {
                break;
            }
            let jac = tangent(&mut x, lambda, &mut gravity);
            let Some(de) = jac.lu().solve(&(-&r)) else {
                break;
            };
            e += de;
        }
        // Only a stable equilibrium (positive definite tangent) is accepted, and then a
        // smaller load step from the last equilibrium is tried. This check alone does not pick
        // the natural branch: a cantilever curled into a loop that hangs its tip down is
        // stable too (tests/statics.rs finds one at P L^2/EI = 20, 50, 100), and plain Newton
        // from e = 0 on the full load can land on it. The load steps (MAX_TURN) keep Newton
        // on the branch that starts at the undeformed state.
        if converged {
            set(&mut x, &e);
            converged = tangent(&mut x, lambda, &mut gravity).cholesky().is_some();
        }
        if converged {
            e_done = e;
            lambda_done = lambda;
            if lambda_done >= 1.0 {
                set(&mut x, &e_done);
                return Ok(x);
            }
            step = (2.0 * step).min(max_step);
        } else {
            step *= 0.5;
            if step < SMALLEST_STEP * max_step {
                return Err(StaticError {
                    iterations,
                    residual: last.0,
                    scale: last.1,
                    load_reached: lambda_done,
                });
            }
        }
    }
}
