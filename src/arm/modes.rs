//! Linearised views of a chain: natural frequencies (clamped-free links, the whole arm with
//! joints locked or free) and the static equilibrium under gravity with the joints held.
//! It knows nothing of time integration.

use super::beam::generalized_eigen;
use super::chain::{beam_of, Chain};
use super::ArmParams;
use nalgebra::DMatrix;

/// Clamped-free natural frequencies (rad/s) of link `i` of `arm` with what it carries at its
/// tip, full FE (all `2 N_e` of them, ascending).
pub fn link_frequencies(arm: &ArmParams, i: usize) -> Vec<f64> {
    let (m, j) = arm.tip_load(i);
    beam_of(&arm.links[i], m, j).modes().0
}

/// Natural frequencies (rad/s, ascending) of the chain linearised at `x0` at rest: mass
/// `M(x0)`, stiffness of joint springs and beams (gravity's geometric stiffness is left out).
/// With `joints_locked` only the elastic coordinates move. Rigid-body modes give 0.
pub fn linearised_frequencies(chain: &Chain, x0: &[f64], joints_locked: bool) -> Vec<f64> {
    let n = chain.ndof;
    let mut m = DMatrix::zeros(n, n);
    let mut bias = vec![0.0; n];
    let mut ws = chain.workspace();
    let zero = vec![0.0; n];
    chain.mass_and_bias(x0, &zero, &mut m, &mut bias, &mut ws);
    let k = chain.linear_stiffness();
    let first = if joints_locked { chain.n_joints } else { 0 };
    if first == n {
        return vec![];
    }
    let size = n - first;
    let m_sub = m.view((first, first), (size, size)).into_owned();
    let k_sub = k.view((first, first), (size, size)).into_owned();
    generalized_eigen(&k_sub, &m_sub).0
}

/// Highest natural frequency of the free chain at `x0` (rad/s): what limits an explicit step.
pub fn omega_max(chain: &Chain, x0: &[f64]) -> f64 {
    linearised_frequencies(chain, x0, false)
        .last()
        .copied()
        .unwrap_or(0.0)
}

pub use super::statics::StaticError;

/// Elastic coordinates in equilibrium under gravity with the joints held at `q`, for either
/// link kinematics: Newton's method with load stepping (`src/arm/statics.rs`).
/// Returns the full coordinate vector `[q, e]`.
pub fn static_equilibrium(chain: &Chain, q: &[f64]) -> Result<Vec<f64>, StaticError> {
    super::statics::equilibrium(chain, q)
}
