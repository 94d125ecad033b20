//! The static solve of an exact link at high loads against an independent method: the
//! elastica of a clamped cantilever under a vertical dead tip load, solved here by shooting on
//! the root curvature with a fixed-step RK4, with no finite elements and no Newton on a mesh.
//! Then the equilibria the shooting finds besides the natural one (the curled ones) against
//! the one the static solver picks: the solver's is the natural branch, of the lowest energy;
//! one curled equilibrium (a loop) is stable, so the solver's positive-definite check does not
//! tell it from the natural one, and it is the load steps that keep the solver off it.

use flexsweep::arm::Chain;
use flexsweep::config::Config;
use flexsweep::simulate::{static_state, Scenario};
use nalgebra::{DMatrix, DVector};
use std::f64::consts::FRAC_PI_2;
use std::path::Path;

mod common;
use common::elastica_config;

/// RK4 steps over the unit length.
const STEPS: usize = 4000;

/// One shot of `phi'' = -k cos(phi)` on `s in [0, 1]` from `phi(0) = 0`, `phi'(0) = a`
/// (`phi` the rotation, positive down; `k = P L^2 / EI`), with `x' = cos phi`, `y' = sin phi`
/// (`y` down) and the bending energy `u' = phi'^2 / 2` (in units of `EI / L`).
#[derive(Debug, Clone, Copy)]
struct Shot {
    /// `phi'(0)`
    a: f64,
    /// `phi'(1)`: zero at an equilibrium (free end)
    end_curvature: f64,
    /// tip rotation `phi(1)`
    tip_rotation: f64,
    /// tip deflection down and shortening `1 - x(1)`, over `L`
    down: f64,
    shortening: f64,
    /// total potential `U - k y(1)`, in units of `EI / L`
    energy: f64,
    /// `min phi'` and `max phi` along the link: the natural branch turns one way, below pi/2
    min_curvature: f64,
    max_rotation: f64,
}

fn shoot(k: f64, a: f64) -> Shot {
    let f = |y: [f64; 5]| -> [f64; 5] {
        let (sn, cs) = y[0].sin_cos();
        [y[1], -k * cs, cs, sn, 0.5 * y[1] * y[1]]
    };
    let h = 1.0 / STEPS as f64;
    let mut y = [0.0, a, 0.0, 0.0, 0.0];
    let (mut min_curvature, mut max_rotation) = (a, 0.0_f64);
    for _ in 0..STEPS {
        let add = |y: [f64; 5], d: [f64; 5], c: f64| std::array::from_fn(|i| y[i] + c * d[i]);
        let k1 = f(y);
        let k2 = f(add(y, k1, 0.5 * h));
        let k3 = f(add(y, k2, 0.5 * h));
        let k4 = f(add(y, k3, h));
        y = std::array::from_fn(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        min_curvature = min_curvature.min(y[1]);
        max_rotation = max_rotation.max(y[0]);
    }
    Shot {
        a,
        end_curvature: y[1],
        tip_rotation: y[0],
        down: y[3],
        shortening: 1.0 - y[2],
        energy: y[4] - k * y[3],
        min_curvature,
        max_rotation,
    }
}

/// The root of `phi'(1)` between `lo` and `hi` (opposite signs), by bisection.
fn bisect(k: f64, mut lo: f64, mut hi: f64) -> Shot {
    let mut flo = shoot(k, lo).end_curvature;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo.min(hi) || mid >= lo.max(hi) {
            break;
        }
        let fm = shoot(k, mid).end_curvature;
        if (fm > 0.0) == (flo > 0.0) {
            (lo, flo) = (mid, fm);
        } else {
            hi = mid;
        }
    }
    shoot(k, 0.5 * (lo + hi))
}

/// The natural branch at `k`: continuation from `k = 0.05`, each step a secant solve from a
/// predictor, then a bisection on a bracket beside the secant's root. The unknown is
/// `z = -ln(1 - a / sqrt(2k))`: `a / sqrt(2k) = sqrt(sin phi(1))` (the first integral) tends
/// to 1 as the tip turns down (to within 6e-9 at `k = 100`), and `z` keeps the steps even.
fn natural(k_end: f64) -> Shot {
    let a_of = |k: f64, z: f64| (2.0 * k).sqrt() * (1.0 - (-z).exp());
    let z_of = |k: f64, a: f64| -(1.0 - a / (2.0 * k).sqrt()).ln();
    let mut k: f64 = 0.05;
    // Linear cantilever: phi(1) = k / 2.
    let mut z = z_of(k, (2.0 * k * (0.5 * k).sin()).sqrt());
    let mut last = (k.ln(), z);
    let residual = |k: f64, z: f64| shoot(k, a_of(k, z)).end_curvature;
    while k < k_end {
        let k_next = (k * 1.05).min(k_end);
        // Predictor: z linear in ln k through the last two solutions; secant from there.
        let slope = if last.0 < k.ln() {
            (z - last.1) / (k.ln() - last.0)
        } else {
            0.0
        };
        let z1 = z + slope * (k_next.ln() - k.ln());
        let (mut z0, mut z1) = (z1 + 1e-4, z1);
        let (mut f0, mut f1) = (residual(k_next, z0), residual(k_next, z1));
        for _ in 0..60 {
            if f1 == f0 || f1.abs() < 1e-13 {
                break;
            }
            let z2 = z1 - f1 * (z1 - z0) / (f1 - f0);
            (z0, f0) = (z1, f1);
            z1 = z2;
            f1 = residual(k_next, z1);
        }
        last = (k.ln(), z);
        (k, z) = (k_next, z1);
    }
    // Polish: a bracket 1e-7 either side in z, bisected in a.
    let (lo, hi) = (a_of(k, z - 1e-7), a_of(k, z + 1e-7));
    assert!(
        (shoot(k, lo).end_curvature > 0.0) != (shoot(k, hi).end_curvature > 0.0),
        "k={k}: no bracket around the secant root z = {z}"
    );
    bisect(k, lo, hi)
}

/// Every equilibrium the shooting finds at `k`: sign changes of `phi'(1)` over a fine scan
/// of `a in [-sqrt(2k), sqrt(2k)]` (the first integral `phi'^2/2 + k sin phi = k sin phi(1)`
/// bounds `|phi'(0)|` by `sqrt(2k)`), each bisected.
fn all_equilibria(k: f64, scan: usize) -> Vec<Shot> {
    let bound = (2.0 * k).sqrt();
    let grid: Vec<f64> = (0..=scan)
        .map(|i| -bound + 2.0 * bound * i as f64 / scan as f64)
        .collect();
    let f: Vec<f64> = grid.iter().map(|&a| shoot(k, a).end_curvature).collect();
    (0..scan)
        .filter(|&i| (f[i] > 0.0) != (f[i + 1] > 0.0))
        .map(|i| bisect(k, grid[i], grid[i + 1]))
        .collect()
}

/// The loop: the link rises first (`phi'(0) < 0`), turns over and hangs its tip down.
fn is_loop(s: &Shot) -> bool {
    s.a < 0.0 && s.tip_rotation < -FRAC_PI_2
}

fn is_natural(s: &Shot) -> bool {
    s.min_curvature >= -1e-9 && s.max_rotation < FRAC_PI_2
}

/// `phi` and `int_0^s phi` at the nodes `s = i / n` (`i = 1..n`) of a shot: the nodal slope
/// and displacement of the exact link whose rotation follows it (positive down here).
fn nodal_shape(k: f64, a: f64, n: usize) -> Vec<(f64, f64)> {
    assert_eq!(STEPS % n, 0);
    let f = |y: [f64; 3]| -> [f64; 3] { [y[1], -k * y[0].cos(), y[0]] };
    let h = 1.0 / STEPS as f64;
    let mut y = [0.0, a, 0.0];
    let mut out = vec![];
    for step in 1..=STEPS {
        let add = |y: [f64; 3], d: [f64; 3], c: f64| std::array::from_fn(|i| y[i] + c * d[i]);
        let k1 = f(y);
        let k2 = f(add(y, k1, 0.5 * h));
        let k3 = f(add(y, k2, 0.5 * h));
        let k4 = f(add(y, k3, h));
        y = std::array::from_fn(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        if step % (STEPS / n) == 0 {
            out.push((y[0], y[2]));
        }
    }
    out
}

fn config(text: &str) -> Config {
    Config::from_toml_str(text, "test.toml", Path::new("sweeps"), &[]).unwrap()
}

/// A horizontal cantilever of `EI = 1 N m^2`, `L = 1 m`, near-massless (`rho A = 1e-8 kg/m`:
/// its weight is 5e-9 of the payload's at `k = 20`, less above), with a payload of weight
/// `P = k EI / L^2` at its tip (as tests/exact.rs builds it).
fn elastica_chain(k: f64, elements: usize) -> Chain {
    let s = Scenario::from_config(&config(&elastica_config(k, elements, "exact"))).unwrap();
    Chain::new(&s.arm, &[true])
}

/// The discrete problem of the test's own: residual, energy and tangent of
/// `Pi(e) = 1/2 e^T K e + V_g(e)` through the chain's public gravity forces.
struct Discrete {
    chain: Chain,
    k: DMatrix<f64>,
    /// the payload's weight, N
    p: f64,
}

impl Discrete {
    fn new(k: f64, elements: usize) -> Self {
        let chain = elastica_chain(k, elements);
        let stiff = chain.linear_stiffness();
        let p = chain.links[0].tip_mass * chain.g;
        Discrete { chain, k: stiff, p }
    }
    fn x(&self, e: &DVector<f64>) -> Vec<f64> {
        std::iter::once(0.0).chain(e.iter().copied()).collect()
    }
    fn residual(&self, e: &DVector<f64>) -> DVector<f64> {
        let x = self.x(e);
        let mut g = vec![0.0; x.len()];
        let mut ws = self.chain.workspace();
        self.chain.gravity_forces(&x, &mut g, &mut ws);
        let ke = &self.k * DVector::from_column_slice(&x);
        DVector::from_iterator(e.len(), (1..x.len()).map(|i| ke[i] + g[i]))
    }
    /// Bending energy and the payload's potential (the link's own weight left out), J.
    fn energy(&self, e: &DVector<f64>) -> f64 {
        let x = self.x(e);
        let tip = self.chain.tip_and_deflections(&x, &mut [0.0]);
        let xv = DVector::from_column_slice(&x);
        0.5 * xv.dot(&(&self.k * &xv)) + self.p * tip.y
    }
    fn tangent(&self, e: &DVector<f64>) -> DMatrix<f64> {
        let n = e.len();
        let mut t = DMatrix::zeros(n, n);
        for b in 0..n {
            let h = 1e-6 * (1.0 + e[b].abs());
            let (mut ep, mut em) = (e.clone(), e.clone());
            ep[b] += h;
            em[b] -= h;
            let d = (self.residual(&ep) - self.residual(&em)) / (2.0 * h);
            t.set_column(b, &d);
        }
        (&t + t.transpose()) * 0.5
    }
    /// Plain Newton on the full load from `e`: `None` unless the residual falls below 1e-9 of
    /// the forces at play (`max(P, |K e|)`, the solver's test).
    fn newton(&self, mut e: DVector<f64>) -> Option<DVector<f64>> {
        for _ in 0..100 {
            let r = self.residual(&e);
            let ke = self.k.view((1, 1), (e.len(), e.len())) * &e;
            if r.amax() <= 1e-9 * self.p.max(ke.amax()) {
                return Some(e);
            }
            let de = self.tangent(&e).lu().solve(&(-r))?;
            e += de;
        }
        None
    }
    /// Coordinates following a shot's shape: slope `-phi` and displacement `-int phi` at each
    /// node (`y` up in the chain), in the chain's order `(w_1, w'_1, w_2, ...)`.
    fn coords_of(&self, k: f64, a: f64) -> DVector<f64> {
        let n = self.chain.links[0].dim / 2;
        let shape = nodal_shape(k, a, n);
        DVector::from_iterator(2 * n, shape.iter().flat_map(|&(phi, w)| [-w, -phi]))
    }
    fn smallest_eigenvalue(&self, e: &DVector<f64>) -> f64 {
        self.tangent(e).symmetric_eigenvalues().min()
    }
}

#[test]
fn shooting_reproduces_the_known_elastica() {
    // (k, tip deflection / L, shortening / L): the values tests/exact.rs checks the link by.
    let table = [
        (1.0, 0.30172, 0.05643),
        (2.0, 0.49346, 0.16064),
        (5.0, 0.71379, 0.38763),
        (10.0, 0.81061, 0.55500),
    ];
    for (k, d, u) in table {
        let n = natural(k);
        println!(
            "k = {k:3}: phi'(0) = {:.8}, tip down {:.6}, shortening {:.6}, tip rotation {:.6}",
            n.a, n.down, n.shortening, n.tip_rotation
        );
        assert!(is_natural(&n), "{n:?}");
        assert!((n.down - d).abs() < 1e-5, "k={k}: {} vs {d}", n.down);
        assert!(
            (n.shortening - u).abs() < 1e-5,
            "k={k}: {} vs {u}",
            n.shortening
        );
        // The first integral phi'^2/2 + k sin phi = k sin phi(1), at the root.
        assert!((n.a * n.a / (2.0 * k) - n.tip_rotation.sin()).abs() < 1e-10);
    }
    // At high loads the tip hangs nearly straight down and the root's boundary layer gives
    // x(1) -> sqrt(2/k) and 1 - y(1) -> (2 - sqrt 2)/sqrt(k) (the separatrix phi(1) = pi/2,
    // exponentially close).
    let n = natural(100.0);
    assert!((n.shortening - (1.0 - 0.2_f64.sqrt() / 10.0_f64.sqrt())).abs() < 1e-6);
    assert!((1.0 - n.down - (2.0 - 2.0_f64.sqrt()) / 10.0).abs() < 1e-6);
}

#[test]
fn exact_link_matches_the_shooting_elastica_at_high_loads() {
    println!("k | shooting down, shortening | exact link (16 el.) down, shortening | rel. errors");
    for k in [20.0, 50.0, 100.0] {
        let n = natural(k);
        let chain = elastica_chain(k, 16);
        let x = static_state(&chain, &[0.0]).unwrap();
        let tip = chain.tip_and_deflections(&x, &mut [0.0]);
        let (down, short) = (-tip.y, 1.0 - tip.x);
        let (ed, es) = (
            (down - n.down) / n.down,
            (short - n.shortening) / n.shortening,
        );
        println!(
            "{k:3} | {:.6} {:.6} | {down:.6} {short:.6} | {ed:.2e} {es:.2e}",
            n.down, n.shortening
        );
        assert!(ed.abs() < 2e-3 && es.abs() < 2e-3, "k={k}: {ed:e} {es:e}");
    }
}

#[test]
fn the_static_solve_picks_the_natural_branch_of_lowest_energy() {
    for k in [20.0, 50.0, 100.0] {
        let nat = natural(k);
        let all = all_equilibria(k, 2000);
        // One natural equilibrium among those the scan finds, the continuation's; the others
        // curl (the link turns up, or past the vertical) at a higher energy.
        let naturals: Vec<&Shot> = all.iter().filter(|s| is_natural(s)).collect();
        assert_eq!(naturals.len(), 1, "k={k}: {all:?}");
        assert!((naturals[0].a - nat.a).abs() < 1e-9 * nat.a, "k={k}");
        assert!(all.len() >= 3, "k={k}: {all:?}");
        let curled: Vec<&Shot> = all.iter().filter(|s| !is_natural(s)).collect();
        assert!(curled.iter().all(|c| c.energy > nat.energy + 1.0), "k={k}");

        // The solver's answer on 16 elements is the natural one.
        let d = Discrete::new(k, 16);
        let x = static_state(&d.chain, &[0.0]).unwrap();
        let e = DVector::from_column_slice(&x[1..]);
        let tip = d.chain.tip_and_deflections(&x, &mut [0.0]);
        assert!(
            (-tip.y - nat.down).abs() < 1e-3 * nat.down,
            "k={k}: {tip:?}"
        );
        let energy = d.energy(&e);
        assert!(
            (energy - nat.energy).abs() < 1e-4 * nat.energy.abs(),
            "k={k}"
        );
        assert!(d.smallest_eigenvalue(&e) > 0.0);
        // Each curled equilibrium of the elastica has its discrete twin (Newton from its
        // shape, on the full load): same tip, higher energy than the solver's answer.
        let mut stable_curls = 0;
        for c in &curled {
            let ec = d
                .newton(d.coords_of(k, c.a))
                .expect("a curled discrete equilibrium");
            let xc = d.x(&ec);
            let tc = d.chain.tip_and_deflections(&xc, &mut [0.0]);
            let (ecurl, eig) = (d.energy(&ec), d.smallest_eigenvalue(&ec));
            println!(
                "k = {k}: curled a = {:.4}: shooting tip down {:.5}, energy {:.4}; discrete \
                 tip down {:.5}, energy {ecurl:.4}, smallest tangent eigenvalue {eig:.3e} \
                 (the solver's energy {energy:.4})",
                c.a, c.down, c.energy, -tc.y
            );
            assert!((-tc.y - c.down).abs() < 1e-2, "k={k}: {tc:?} vs {c:?}");
            assert!(ecurl > energy + 1.0, "k={k}: {ecurl} vs {energy}");
            if eig > 0.0 {
                assert!(
                    is_loop(c),
                    "k={k}: a stable curl that is not the loop: {c:?}"
                );
                stable_curls += 1;
            }
        }
        // One of them, the loop (the link rises, turns over and hangs its tip down), has a
        // positive definite tangent: a stable equilibrium that the solver's positive-definite
        // check would accept. The load steps keep the solver off it, not that check.
        assert_eq!(stable_curls, 1, "k={k}");
    }
    // Newton on the full load from the undeformed state, without load steps, lands on a
    // curled equilibrium at k = 20 on 16 elements and at k = 50 on 8 (which one depends on the
    // last bits of the arithmetic: it was the stable loop before the point form's mass matrix
    // became one matrix product, an unstable curl at k = 20 after). Either way it is not the
    // natural branch: what the load steps are for.
    for (k, elements) in [(20.0, 16), (50.0, 8)] {
        let d = Discrete::new(k, elements);
        let e = d
            .newton(DVector::zeros(2 * elements))
            .expect("plain Newton converges here");
        let tip = d.chain.tip_and_deflections(&d.x(&e), &mut [0.0]);
        let all = all_equilibria(k, 2000);
        let landed = all
            .iter()
            .filter(|c| !is_natural(c))
            .min_by(|a, b| {
                let da = (-tip.y - a.down).abs();
                let db = (-tip.y - b.down).abs();
                da.total_cmp(&db)
            })
            .unwrap();
        println!(
            "k = {k}, {elements} elements, plain Newton from e = 0: tip ({:.5}, {:.5}), \
             energy {:.4}, the curl nearest it: tip down {:.5}, energy {:.4}{}",
            tip.x,
            tip.y,
            d.energy(&e),
            landed.down,
            landed.energy,
            if is_loop(landed) { " (the loop)" } else { "" }
        );
        assert!((-tip.y - landed.down).abs() < 1e-2, "{tip:?} vs {landed:?}");
        assert!((d.energy(&e) - landed.energy).abs() < 1e-2 * (1.0 + landed.energy.abs()));
        assert!(d.energy(&e) > natural(k).energy + 1.0);
        // The solver's own answer on that mesh is still the natural one.
        let x = static_state(&d.chain, &[0.0]).unwrap();
        let t = d.chain.tip_and_deflections(&x, &mut [0.0]);
        assert!(t.x > 0.0 && (-t.y - natural(k).down).abs() < 1e-3, "{t:?}");
    }
}
