//! The compiled chain (pre-integrated link invariants) against the point form it replaces:
//! the same mass matrix, bias and whole runs, to 1e-10 relative, on every kind of structure.

use flexsweep::arm::{ArmParams, Chain, CompiledChain, JointParams, LinkParams, Nonlinear};
use nalgebra::DMatrix;

fn link(elements: usize, modes: Option<usize>, length: f64) -> LinkParams {
    LinkParams {
        length,
        e_modulus: 2e11,
        i_area: 9e-11,
        rho: 7800.0,
        area: 1.2e-4,
        elements,
        modes,
        zeta: 0.01,
        outer_fibre: None,
        yield_strength: None,
        kinematics: Default::default(),
    }
}

/// An arm of `n` links with every load the chain knows: motor masses and inertias, hub
/// inertias, a payload with rotary inertia.
fn arm(n: usize, elements: usize, modes: Option<usize>, foreshortening: bool) -> ArmParams {
    ArmParams {
        g: 9.81,
        foreshortening,
        payload_mass: 0.2,
        payload_inertia: 3e-4,
        links: (0..n)
            .map(|i| link(elements, modes, 0.5 - 0.07 * i as f64))
            .collect(),
        joints: (0..n)
            .map(|i| JointParams {
                kf: 0.1,
                friction: 0.01,
                motor_mass: if i > 0 { 0.12 } else { 0.0 },
                motor_inertia: if i > 0 { 2e-4 } else { 0.0 },
                hub_inertia: 1e-3 * i as f64,
            })
            .collect(),
    }
}

/// A state with joint angles of order 1, deflections of the order a fast move gives (a few cm
/// at the tip, so that the foreshortening terms matter) and brisk velocities.
fn state(chain: &Chain, k: usize) -> (Vec<f64>, Vec<f64>) {
    let n = chain.ndof;
    let r = |i: usize, s: f64| ((i * 7 + k * 13) as f64 * 0.731 + s).sin();
    let mut x = vec![0.0; n];
    let mut xd = vec![0.0; n];
    for j in 0..chain.n_joints {
        x[j] = 1.3 * r(j, 0.1);
        xd[j] = 4.0 * r(j, 0.7);
    }
    for l in &chain.links {
        for a in 0..l.dim {
            // nodal coordinates alternate w (m) and w' (rad); modal ones are of order 0.05
            let scale = if l.dim > 2 && a % 2 == 0 { 0.02 } else { 0.05 };
            x[l.e_off + a] = scale * r(l.e_off + a, 0.3);
            xd[l.e_off + a] = 20.0 * scale * r(l.e_off + a, 1.9);
        }
    }
    (x, xd)
}

fn rel_max(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0_f64, |m, v| m.max(v.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

fn compare(chain: &Chain, compiled: &CompiledChain, label: &str) {
    let n = chain.ndof;
    let mut ws = chain.workspace();
    let mut cws = compiled.workspace();
    for k in 0..5 {
        let (x, xd) = state(chain, k);
        let mut m = DMatrix::zeros(n, n);
        let mut b = vec![0.0; n];
        chain.mass_and_bias(&x, &xd, &mut m, &mut b, &mut ws);
        let mut mc = vec![f64::NAN; n * n];
        let mut bc = vec![f64::NAN; n];
        compiled.mass_and_bias(&x, &xd, &mut mc, &mut bc, &mut cws);
        let em = rel_max(&mc, m.as_slice());
        let eb = rel_max(&bc, &b);
        assert!(
            em < 1e-12 && eb < 1e-12,
            "{label}, state {k}: M differs by {em:e}, bias by {eb:e} (relative to the largest entry)"
        );
        // Each entry, not only the largest: relative to its own row and column scale.
        for i in 0..n {
            for j in 0..n {
                let s = (m[(i, i)] * m[(j, j)]).sqrt();
                let d = (mc[i + j * n] - m[(i, j)]).abs();
                assert!(
                    d <= 1e-10 * s,
                    "{label}, state {k}: M[{i},{j}] {} vs {}",
                    mc[i + j * n],
                    m[(i, j)]
                );
            }
        }
    }
}

fn structures() -> Vec<(String, ArmParams, Vec<bool>)> {
    let mut out = vec![];
    for fs in [true, false] {
        for (name, elements, modes) in [
            ("2 modes", 4, Some(2)),
            ("3 modes", 5, Some(3)),
            ("full FE 1 el", 1, None),
            ("full FE 3 el", 3, None),
            ("full FE 4 el", 4, None),
        ] {
            for model in ["F", "RF", "FR", "FF", "RRF", "FFF", "FRFF"] {
                let n = model.len();
                let flexible: Vec<bool> = model.chars().map(|c| c == 'F').collect();
                out.push((
                    format!("{model} {name} foreshortening {fs}"),
                    arm(n, elements, modes, fs),
                    flexible,
                ));
            }
        }
    }
    out
}

#[test]
fn mass_matrix_and_bias_equal_the_point_form() {
    for (label, arm, flexible) in structures() {
        let chain = Chain::new(&arm, &flexible);
        compare(&chain, &CompiledChain::new(&chain), &label);
    }
}

#[test]
fn tensor_and_point_forms_of_the_foreshortening_terms_agree() {
    for (label, arm, flexible) in structures() {
        if !arm.foreshortening {
            continue;
        }
        let chain = Chain::new(&arm, &flexible);
        for form in [Nonlinear::Tensor, Nonlinear::Points] {
            let c = CompiledChain::with_forms(&chain, |_, _| form);
            assert!(
                c.forms()
                    .iter()
                    .zip(&chain.links)
                    .all(|(f, l)| (*f == form) == (l.dim > 0)),
                "{label}: {:?}",
                c.forms()
            );
            compare(&chain, &c, &format!("{label} {form:?}"));
        }
    }
}

#[test]
fn rigid_inverse_dynamics_equal_the_point_form() {
    for n in 1..=4 {
        let arm = arm(n, 4, None, true);
        let chain = Chain::new(&arm, &vec![false; n]);
        let c = CompiledChain::new(&chain);
        let (mut ws, mut cws) = (chain.workspace(), c.workspace());
        let q: Vec<f64> = (0..n).map(|i| 0.4 + 0.3 * i as f64).collect();
        let qd: Vec<f64> = (0..n).map(|i| 2.0 - 0.9 * i as f64).collect();
        let qdd: Vec<f64> = (0..n).map(|i| -5.0 + 3.0 * i as f64).collect();
        let (mut t0, mut t1) = (vec![0.0; n], vec![0.0; n]);
        chain.inverse_dynamics(&q, &qd, &qdd, &mut t0, &mut ws);
        c.inverse_dynamics(&q, &qd, &qdd, &mut t1, &mut cws);
        assert!(rel_max(&t1, &t0) < 1e-13, "{n} links: {t1:?} vs {t0:?}");
    }
}

use flexsweep::config::Config;
use flexsweep::simulate::{Actuation, ModelRun, Outcome, RhsForm, Scenario};
use flexsweep::trajectory::{Trajectory, TrapezoidSpec};
use std::path::Path;

/// The paper's scenario (2 links) or its 3-link extension, at `vm` 1.3 pi rad/s.
fn scenario(
    n_links: usize,
    modes: Option<usize>,
    elements: usize,
    fs: bool,
    act: &Actuation,
) -> Scenario {
    let text = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let mut sets = vec![
        ("arm.foreshortening".to_string(), fs.to_string()),
        ("trajectory.vm".to_string(), "4.0841".to_string()),
        ("simulation.sample_dt".to_string(), "0.01".to_string()),
        ("simulation.t_end".to_string(), "0.25".to_string()),
        // twice the default step keeps the test short (RK4 is stable to 2.83 / omega_max)
        ("simulation.dt_safety".to_string(), "0.4".to_string()),
    ];
    for i in 0..2 {
        sets.push((format!("arm.links.{i}.elements"), elements.to_string()));
        if let Some(m) = modes {
            sets.push((format!("arm.links.{i}.modes"), m.to_string()));
        }
    }
    let cfg = Config::from_toml_str(&text, "paper.toml", Path::new("sweeps"), &sets).unwrap();
    let mut s = Scenario::from_config(&cfg).unwrap();
    if n_links == 3 {
        let mut l3 = s.arm.links[1].clone();
        l3.length = 0.3;
        s.arm.links.push(l3);
        let mut j3 = s.arm.joints[1].clone();
        j3.motor_mass = 0.05;
        s.arm.joints.push(j3);
        let q1 = [1.0, 0.8, -0.6];
        s.trajectory = Trajectory::trapezoidal(
            &[0.0; 3],
            &q1,
            &TrapezoidSpec {
                vm: Some(q1.iter().map(|q: &f64| 1.5 * q.abs() / 0.6).collect()),
                t_acc: None,
                t_f: Some(vec![0.6]),
            },
        )
        .unwrap();
    }
    s.actuation = match act {
        Actuation::Pd { kp, kd } => Actuation::Pd {
            kp: vec![kp[0]; n_links],
            kd: vec![kd[0]; n_links],
        },
        a => a.clone(),
    };
    s
}

/// Largest difference between two runs' series and metrics, relative to each quantity's scale.
fn run_difference(a: &ModelRun, b: &ModelRun) -> f64 {
    let (sa, sb) = (a.series.as_ref().unwrap(), b.series.as_ref().unwrap());
    assert_eq!(sa.rows.len(), sb.rows.len());
    let mut worst: f64 = 0.0;
    let mut cmp = |xs: Vec<f64>, ys: Vec<f64>| {
        let scale = xs.iter().fold(0.0_f64, |m, v| m.max(v.abs())).max(1e-300);
        for (x, y) in xs.iter().zip(&ys) {
            worst = worst.max((x - y).abs() / scale);
        }
    };
    let col = |s: &flexsweep::simulate::Series,
               f: &dyn Fn(&flexsweep::metrics::Sample) -> Vec<f64>| {
        s.rows.iter().flat_map(f).collect::<Vec<f64>>()
    };
    cmp(col(sa, &|r| r.q.clone()), col(sb, &|r| r.q.clone()));
    cmp(col(sa, &|r| r.qd.clone()), col(sb, &|r| r.qd.clone()));
    cmp(col(sa, &|r| r.tau.clone()), col(sb, &|r| r.tau.clone()));
    cmp(col(sa, &|r| r.defl.clone()), col(sb, &|r| r.defl.clone()));
    cmp(col(sa, &|r| r.tip.to_vec()), col(sb, &|r| r.tip.to_vec()));
    let (ma, mb) = (a.metrics.as_ref().unwrap(), b.metrics.as_ref().unwrap());
    for (x, y) in [
        (ma.tip_err_max, mb.tip_err_max),
        (ma.work_net, mb.work_net),
        (ma.work_pos, mb.work_pos),
    ]
    .into_iter()
    .chain(ma.err_max.iter().copied().zip(mb.err_max.iter().copied()))
    .chain(ma.defl_max.iter().copied().zip(mb.defl_max.iter().copied()))
    .chain(ma.tau_rms.iter().copied().zip(mb.tau_rms.iter().copied()))
    {
        worst = worst.max((x - y).abs() / x.abs().max(y.abs()).max(1e-300));
    }
    worst
}

#[test]
fn whole_runs_equal_the_point_form() {
    let acts = [
        Actuation::OpenLoop,
        Actuation::Pd {
            kp: vec![30.0],
            kd: vec![1.0],
        },
        Actuation::Prescribed,
    ];
    for act in &acts {
        for (modes, elements) in [(Some(2), 4), (None, 3)] {
            for fs in [true, false] {
                for model in ["FF", "RF", "RRF", "FFF"] {
                    let s = scenario(model.len(), modes, elements, fs, act);
                    let label =
                        format!("{model} {act:?} modes {modes:?} elements {elements} fs {fs}");
                    let old = s.simulate_form(model, true, RhsForm::Points).unwrap();
                    let new = s.simulate_form(model, true, RhsForm::Compiled).unwrap();
                    assert_eq!(old.outcome, Outcome::Completed, "{label}");
                    assert_eq!(new.outcome, Outcome::Completed, "{label}");
                    assert_eq!(old.stats, new.stats, "{label}");
                    let d = run_difference(&new, &old);
                    if d < 1e-10 {
                        continue;
                    }
                    // An open-loop arm is unstable: rounding grows along the run. Then the two
                    // forms may differ by as much as the point form differs from itself when
                    // g moves by two ulps, and no more.
                    let mut s2 = s.clone();
                    s2.arm.g *= 1.0 + 2.0 * f64::EPSILON;
                    let pert = s2.simulate_form(model, true, RhsForm::Points).unwrap();
                    let sens = run_difference(&pert, &old);
                    assert!(
                        sens > 1e-11 && d < 20.0 * sens,
                        "{label}: runs differ by {d:e} relative, the point form by {sens:e} under a 2-ulp change of g"
                    );
                }
            }
        }
    }
}

#[test]
fn results_are_bit_identical_across_thread_counts() {
    use rayon::prelude::*;
    let base = scenario(2, Some(2), 4, true, &Actuation::OpenLoop);
    let grid = flexsweep::backend::bench_grid(&base, 6).unwrap();
    let run = |threads: usize| -> Vec<Vec<f64>> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            grid.par_iter()
                .map(|s| {
                    let r = s.simulate_form("FF", true, RhsForm::Compiled).unwrap();
                    let rows = &r.series.unwrap().rows;
                    rows.iter()
                        .flat_map(|row| row.q.iter().chain(&row.tau).chain(&row.defl).copied())
                        .collect()
                })
                .collect()
        })
    };
    let (one, two) = (run(1), run(2));
    for (a, b) in one.iter().zip(&two) {
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
    assert_eq!(one.len(), 6);
}
