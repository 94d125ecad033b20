//! The physics' cost: one right-hand-side evaluation (mass matrix, bias, Cholesky solve) in the
//! point form and the compiled form, its growth with the elements per link, the two forms of
//! the foreshortening terms, floating against exact link kinematics, and one whole 0.6 s FF
//! simulation of the paper arm, and the static solve of its initial state.
//! `cargo bench --bench physics` (it ends with a table of one FF RHS against N_e).

use criterion::Criterion;
use flexsweep::arm::{Chain, CompiledChain, Nonlinear};
use flexsweep::config::Config;
use flexsweep::simulate::{cholesky_solve, static_state, RhsForm, Scenario};
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

fn paper(sets: &[(String, String)]) -> Scenario {
    let text = std::fs::read_to_string("sweeps/paper.toml").expect("run from the crate root");
    let cfg = Config::from_toml_str(&text, "paper.toml", Path::new("sweeps"), sets)
        .expect("paper.toml is valid");
    Scenario::from_config(&cfg).expect("paper scenario")
}

fn both_links(key: &str, v: usize) -> Vec<(String, String)> {
    (0..2)
        .map(|i| (format!("arm.links.{i}.{key}"), v.to_string()))
        .collect()
}

/// One RHS evaluator of the FF chain at its static state with brisk velocities.
struct Rhs {
    chain: Chain,
    x: Vec<f64>,
    xd: Vec<f64>,
}

impl Rhs {
    fn new(s: &Scenario) -> Rhs {
        let chain = Chain::new(&s.arm, &[true, true]);
        let n = chain.ndof;
        let x = s.initial_coordinates(&chain).expect("static state");
        let xd: Vec<f64> = (0..n).map(|i| 0.1 * (i as f64 + 1.0)).collect();
        Rhs { chain, x, xd }
    }

    /// A closure that evaluates one RHS in the point form or with `compiled`.
    fn eval(&self, compiled: Option<CompiledChain>) -> impl FnMut() + '_ {
        let n = self.chain.ndof;
        let mut ws = self.chain.workspace();
        let mut cws = compiled.as_ref().map(|c| c.workspace());
        let mut m = nalgebra::DMatrix::zeros(n, n);
        let (mut bias, mut f) = (vec![0.0; n], vec![0.0; n]);
        let tau = [1.0, 0.5];
        move || {
            let (x, xd) = (black_box(&self.x[..]), black_box(&self.xd[..]));
            match (&compiled, cws.as_mut()) {
                (Some(c), Some(w)) => c.mass_and_bias(x, xd, m.as_mut_slice(), &mut bias, w),
                _ => self.chain.mass_and_bias(x, xd, &mut m, &mut bias, &mut ws),
            }
            self.chain.applied_forces(x, xd, &tau, &mut f);
            for (fa, ba) in f.iter_mut().zip(&bias) {
                *fa -= ba;
            }
            cholesky_solve(m.as_mut_slice(), n, &mut f).expect("positive definite");
            black_box(&f);
        }
    }
}

fn rhs(c: &mut Criterion) {
    let mut group = c.benchmark_group("FF rhs");
    for (label, sets) in [
        ("full FE (4 elements)", vec![]),
        ("2 modes", both_links("modes", 2)),
    ] {
        let r = Rhs::new(&paper(&sets));
        let n = r.chain.ndof;
        group.bench_function(format!("{label}, ndof {n}, point form"), |b| {
            b.iter(r.eval(None))
        });
        group.bench_function(format!("{label}, ndof {n}, compiled"), |b| {
            b.iter(r.eval(Some(CompiledChain::new(&r.chain))))
        });
    }
    group.finish();
}

/// One FF RHS in the point form with floating-frame and with geometrically exact links
/// (docs/physics.md, "Link kinematics: floating or exact"; target: exact within 3x).
fn kinematics(c: &mut Criterion) {
    let mut group = c.benchmark_group("FF rhs, link kinematics (point form)");
    for (label, sets) in [
        ("full FE (4 elements)", vec![]),
        ("2 modes", both_links("modes", 2)),
    ] {
        for kin in ["floating", "exact"] {
            let mut sets = sets.clone();
            sets.extend((0..2).map(|i| (format!("arm.links.{i}.kinematics"), kin.to_string())));
            let r = Rhs::new(&paper(&sets));
            let n = r.chain.ndof;
            group.bench_function(format!("{label}, ndof {n}, {kin}"), |b| {
                b.iter(r.eval(None))
            });
        }
    }
    group.finish();
}

/// The crossover behind `Nonlinear::TENSOR_MAX_DIM`: both forms of the foreshortening terms
/// on FF with `d` modes per link (8 elements behind them).
fn forms(c: &mut Criterion) {
    let mut group = c.benchmark_group("compiled rhs, foreshortening form");
    let mut cases: Vec<(String, Vec<(String, String)>)> = [2, 4, 8]
        .into_iter()
        .map(|d| {
            let mut sets = both_links("modes", d);
            sets.extend(both_links("elements", 8));
            (format!("{d} modes per link (8 elements)"), sets)
        })
        .collect();
    for ne in [2, 4] {
        cases.push((
            format!("full FE, {ne} elements"),
            both_links("elements", ne),
        ));
    }
    for (label, sets) in cases {
        let r = Rhs::new(&paper(&sets));
        let auto = CompiledChain::new(&r.chain).forms()[0];
        for form in [Nonlinear::Tensor, Nonlinear::Points] {
            let mark = if form == auto { " (chosen)" } else { "" };
            group.bench_function(format!("{label}, {form:?}{mark}"), |b| {
                b.iter(r.eval(Some(CompiledChain::with_forms(&r.chain, |_, _| form))))
            });
        }
    }
    group.finish();
}

/// The initial state's static solve (`static_state`, src/arm/statics.rs) of the paper arm's FF
/// chain at `q_start`, with floating-frame and with exact links: one Newton solve on the full
/// load for the first, load steps of at most 0.5 rad of tip rotation for the second.
/// `cargo bench --bench physics -- static`
fn statics(c: &mut Criterion) {
    let mut group = c.benchmark_group("static_state FF, full FE (4 elements)");
    for kin in ["floating", "exact"] {
        let sets: Vec<(String, String)> = (0..2)
            .map(|i| (format!("arm.links.{i}.kinematics"), kin.to_string()))
            .collect();
        let s = paper(&sets);
        let chain = Chain::new(&s.arm, &[true, true]);
        let q0 = s.trajectory.q_start().to_vec();
        group.bench_function(format!("ndof {}, {kin}", chain.ndof), |b| {
            b.iter(|| black_box(static_state(black_box(&chain), &q0).expect("static state")))
        });
    }
    group.finish();
}

fn simulation(c: &mut Criterion) {
    let mut group = c.benchmark_group("FF 0.6 s simulation");
    group.sample_size(10);
    for (label, sets) in [
        ("full FE (4 elements)", vec![]),
        ("2 modes", both_links("modes", 2)),
    ] {
        let s = paper(&sets);
        for form in [RhsForm::Points, RhsForm::Compiled] {
            group.bench_function(format!("{label}, {form:?}"), |b| {
                b.iter(|| black_box(s.simulate_form("FF", false, form).expect("simulates")))
            });
        }
    }
    group.finish();
}

/// Mean time of one call of `f`, s: repeated for about 0.3 s after a warm-up.
fn time_per_call(mut f: impl FnMut()) -> f64 {
    for _ in 0..10 {
        f();
    }
    let mut n = 1usize;
    loop {
        let t0 = Instant::now();
        for _ in 0..n {
            f();
        }
        let dt = t0.elapsed().as_secs_f64();
        if dt > 0.3 {
            return dt / n as f64;
        }
        n *= 2;
    }
}

/// One FF RHS (full FE, foreshortening on) against the elements per link, both forms, and the
/// growth exponent between consecutive sizes (`log(t2/t1) / log(Ne2/Ne1)`).
fn elements_table() {
    println!("\none FF RHS, full FE, foreshortening on (paper arm, static state)");
    println!(
        "{:>4} {:>5} {:>14} {:>14} {:>8} {:>10} {:>10}",
        "N_e", "ndof", "point form us", "compiled us", "speedup", "exp point", "exp comp"
    );
    let mut prev: Option<(f64, f64, f64)> = None;
    for ne in [4usize, 8, 16] {
        let r = Rhs::new(&paper(&both_links("elements", ne)));
        let tp = time_per_call(r.eval(None));
        let tc = time_per_call(r.eval(Some(CompiledChain::new(&r.chain))));
        let (ep, ec) = match prev {
            Some((n0, p0, c0)) => {
                let k = (ne as f64 / n0).ln();
                (
                    format!("{:.2}", (tp / p0).ln() / k),
                    format!("{:.2}", (tc / c0).ln() / k),
                )
            }
            None => ("-".into(), "-".into()),
        };
        println!(
            "{:>4} {:>5} {:>14.3} {:>14.3} {:>8.2} {:>10} {:>10}",
            ne,
            r.chain.ndof,
            tp * 1e6,
            tc * 1e6,
            tp / tc,
            ep,
            ec
        );
        prev = Some((ne as f64, tp, tc));
    }
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    rhs(&mut c);
    kinematics(&mut c);
    forms(&mut c);
    statics(&mut c);
    simulation(&mut c);
    c.final_summary();
    elements_table();
}
