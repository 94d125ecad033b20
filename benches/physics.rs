//! Baselines for the performance work: one right-hand-side evaluation (mass matrix, bias,
//! Cholesky solve) and one whole 0.6 s FF simulation of the paper arm, with full FE (4
//! elements per link) and with 2 modes per link. `cargo bench --bench physics`.

use criterion::{criterion_group, criterion_main, Criterion};
use flexsweep::arm::Chain;
use flexsweep::config::Config;
use flexsweep::simulate::{cholesky_solve, Scenario};
use nalgebra::DMatrix;
use std::hint::black_box;
use std::path::Path;

fn paper(modes: Option<&str>) -> Scenario {
    let text = std::fs::read_to_string("sweeps/paper.toml").expect("run from the crate root");
    let sets: Vec<(String, String)> = modes
        .map(|m| {
            vec![
                ("arm.links.0.modes".to_string(), m.to_string()),
                ("arm.links.1.modes".to_string(), m.to_string()),
            ]
        })
        .unwrap_or_default();
    let cfg = Config::from_toml_str(&text, "paper.toml", Path::new("sweeps"), &sets)
        .expect("paper.toml is valid");
    Scenario::from_config(&cfg).expect("paper scenario")
}

fn rhs(c: &mut Criterion) {
    for (label, modes) in [("full FE (4 elements)", None), ("2 modes", Some("2"))] {
        let s = paper(modes);
        let chain = Chain::new(&s.arm, &[true, true]);
        let n = chain.ndof;
        let x0 = s.initial_coordinates(&chain).expect("static state");
        let xd: Vec<f64> = (0..n).map(|i| 0.1 * (i as f64 + 1.0)).collect();
        let mut ws = chain.workspace();
        let mut m = DMatrix::zeros(n, n);
        let (mut bias, mut f) = (vec![0.0; n], vec![0.0; n]);
        let tau = [1.0, 0.5];
        c.bench_function(&format!("FF rhs, {label}, ndof {n}"), |b| {
            b.iter(|| {
                chain.mass_and_bias(black_box(&x0), black_box(&xd), &mut m, &mut bias, &mut ws);
                chain.applied_forces(&x0, &xd, &tau, &mut f);
                for (fa, ba) in f.iter_mut().zip(&bias) {
                    *fa -= ba;
                }
                cholesky_solve(m.as_mut_slice(), n, &mut f).expect("positive definite");
                black_box(&f);
            })
        });
    }
}

fn simulation(c: &mut Criterion) {
    let mut group = c.benchmark_group("FF 0.6 s simulation");
    group.sample_size(10);
    for (label, modes) in [("full FE (4 elements)", None), ("2 modes", Some("2"))] {
        let s = paper(modes);
        group.bench_function(label, |b| {
            b.iter(|| black_box(s.simulate("FF", false).expect("simulates")))
        });
    }
    group.finish();
}

criterion_group!(benches, rhs, simulation);
criterion_main!(benches);
