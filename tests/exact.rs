//! The geometrically exact link (`kinematics = "exact"`) against independent results: the
//! elastica, today's floating link where both must agree (small deflections, the spin-up
//! beam), energy conservation, and convergence with elements.

use flexsweep::arm::{modes, ArmParams, Chain, Kinematics, Workspace};
use flexsweep::config::Config;
use flexsweep::integrate::{integrate, Control, Method, OdeSystem, RhsError};
use flexsweep::metrics::{Metrics, Sample};
use flexsweep::simulate::{
    cholesky_solve, static_state, Actuation, Initial, Integrator, Outcome, Scenario, StepSize,
};
use flexsweep::trajectory::Trajectory;
use nalgebra::DMatrix;
use std::path::Path;

mod common;
use common::elastica_config;

fn config(text: &str, sets: &[(&str, &str)]) -> Result<Config, String> {
    let sets: Vec<(String, String)> = sets
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
    Config::from_toml_str(text, "test.toml", Path::new("sweeps"), &sets).map_err(|e| e.to_string())
}

fn paper_with(sets: &[(&str, &str)]) -> Scenario {
    let text = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    Scenario::from_config(&config(&text, sets).unwrap()).unwrap()
}

const EXACT: [(&str, &str); 2] = [
    ("arm.links.0.kinematics", "exact"),
    ("arm.links.1.kinematics", "exact"),
];

fn metrics(s: &Scenario, model: &str) -> Metrics {
    let run = s.simulate(model, false).unwrap();
    assert_eq!(run.outcome, Outcome::Completed, "{model}");
    run.metrics.unwrap()
}

/// Tip deflection (down, positive) and shortening of the static state, over `L`.
fn elastica_tip(k: f64, elements: usize, kinematics: &str) -> (f64, f64) {
    let cfg = config(&elastica_config(k, elements, kinematics), &[]).unwrap();
    let s = Scenario::from_config(&cfg).unwrap();
    let chain = Chain::new(&s.arm, &[true]);
    // The floating link's sag passes its length at k = 5: read its algebra, not the scenario.
    let x = match kinematics {
        "exact" => s.initial_coordinates(&chain).unwrap(),
        _ => modes::static_equilibrium(&chain, &[0.0]).unwrap(),
    };
    let tip = chain.tip_and_deflections(&x, &mut [0.0]);
    (-tip.y, 1.0 - tip.x)
}

#[test]
fn exact_link_reaches_the_elastica_the_floating_link_does_not() {
    // (P L^2 / EI, tip deflection / L, shortening / L): the elastica solved to 1e-10.
    let table = [
        (1.0, 0.30172, 0.05643),
        (2.0, 0.49346, 0.16064),
        (5.0, 0.71379, 0.38763),
        (10.0, 0.81061, 0.55500),
    ];
    println!("P L^2/EI | elastica defl, short | exact (16 el.) defl, short | floating defl, short");
    let mut floating_err = vec![];
    for &(k, d, u) in &table {
        let (de, ue) = elastica_tip(k, 16, "exact");
        let (df, uf) = elastica_tip(k, 16, "floating");
        println!("{k:8} | {d:.5} {u:.5} | {de:.5} {ue:.5} | {df:.5} {uf:.5}");
        assert!(((de - d) / d).abs() < 2e-3, "k={k}: deflection {de} vs {d}");
        assert!(((ue - u) / u).abs() < 2e-3, "k={k}: shortening {ue} vs {u}");
        floating_err.push(((df - d) / d).abs());
    }
    // The floating link is linear in P here (the load stays transverse at q = 0): its
    // deflection is P L^3 / (3 EI), 10 % high at k = 1 and growing with the load.
    assert!((elastica_tip(1.0, 16, "floating").0 - 1.0 / 3.0).abs() < 1e-6);
    assert!(
        floating_err.windows(2).all(|w| w[1] > w[0]),
        "{floating_err:?}"
    );
    assert!(floating_err[0] > 0.1);
}

#[test]
fn elastica_converges_with_elements() {
    // Quadratic rotation elements: the error at k = 5 falls fast with the mesh.
    let d = 0.71379;
    let errs: Vec<f64> = [1, 2, 4, 8]
        .iter()
        .map(|&n| (elastica_tip(5.0, n, "exact").0 - d).abs() / d)
        .collect();
    println!("elastica k = 5, elements 1 2 4 8: relative errors {errs:?}");
    assert!(errs.windows(2).all(|w| w[1] < w[0]), "{errs:?}");
    assert!(errs[3] < 1e-3, "{errs:?}");
}

#[test]
fn the_static_solve_does_not_depend_on_units() {
    // The same cantilever (P L^2 / EI = 5) with EI, P and the link's weight all scaled by
    // 1e-6 and 1e6: the convergence test is scaled to the forces, so every scale converges to
    // the same shape. At q = 0 the floating link's gravity load does not depend on e: its tip
    // sags P L^3 / (3 EI) = 5/3 L exactly (the link's own weight, 2e-8 of the payload's, aside).
    for scale in [1e-6, 1.0, 1e6] {
        let text = elastica_config(5.0, 8, "floating")
            .replace("E = 1.0e3", &format!("E = {:e}", 1e3 * scale));
        let text = text.replace("rho = 1.0e-6", &format!("rho = {:e}", 1e-6 * scale));
        let cfg = config(&text, &[]).unwrap();
        let s = Scenario::from_config(&cfg).unwrap();
        let chain = Chain::new(&s.arm, &[true]);
        let x = modes::static_equilibrium(&chain, &[0.0]).unwrap();
        let tip = chain.tip_and_deflections(&x, &mut [0.0]);
        assert!((tip.y + 5.0 / 3.0).abs() < 1e-7, "scale {scale}: {}", tip.y);
        let cfg = config(&text.replace("\"floating\"", "\"exact\""), &[]).unwrap();
        let s = Scenario::from_config(&cfg).unwrap();
        let chain = Chain::new(&s.arm, &[true]);
        let x = modes::static_equilibrium(&chain, &[0.0]).unwrap();
        let tip = chain.tip_and_deflections(&x, &mut [0.0]);
        assert!(
            (tip.y + 0.71379).abs() < 2e-3 * 0.71379,
            "scale {scale}: {}",
            tip.y
        );
    }
}

#[test]
fn the_kinematics_key_is_checked_and_set_from_the_command_line() {
    let text = elastica_config(1.0, 2, "floating");
    let bad = config(&text.replace("\"floating\"", "\"exakt\""), &[]).unwrap_err();
    assert!(bad.contains("kinematics"), "{bad}");
    let bad = config(&text, &[("arm.links.0.kinematics", "rigid")]).unwrap_err();
    assert!(bad.contains("kinematics"), "{bad}");
    let cfg = config(&text, &[("arm.links.0.kinematics", "exact")]).unwrap();
    assert_eq!(cfg.arm.links[0].kinematics, Kinematics::Exact);
    let arm = ArmParams::from_config(&cfg.arm);
    assert!(Chain::new(&arm, &[true]).has_exact());
    assert!(!Chain::new(&arm, &[false]).has_exact());
}

#[test]
fn small_deflections_agree_with_the_floating_link() {
    // The paper case with every E x 100: deflections of a few mm, where the two kinematics
    // differ at third order.
    let stiff = [("arm.links.0.E", "2e13"), ("arm.links.1.E", "2e13")];
    let floating = metrics(&paper_with(&stiff), "FF");
    let mut sets = stiff.to_vec();
    sets.extend_from_slice(&EXACT);
    let exact = metrics(&paper_with(&sets), "FF");
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    for j in 0..2 {
        println!(
            "joint {}: err_max exact {:.6e} floating {:.6e}; defl_max {:.6e} {:.6e}",
            j + 1,
            exact.err_max[j],
            floating.err_max[j],
            exact.defl_max[j],
            floating.defl_max[j]
        );
        assert!(rel(exact.err_max[j], floating.err_max[j]) < 1e-3);
        assert!(rel(exact.defl_max[j], floating.defl_max[j]) < 1e-3);
        assert!(rel(exact.stress_max[j], floating.stress_max[j]) < 1e-3);
    }
    assert!(rel(exact.tip_err_max, floating.tip_err_max) < 1e-3);
}

/// Free motion of a chain with no torques: `M xdd = -K e - bias`.
struct FreeArm {
    chain: Chain,
    ws: Workspace,
    m: DMatrix<f64>,
    bias: Vec<f64>,
    f: Vec<f64>,
}

impl FreeArm {
    fn new(arm: &ArmParams) -> Self {
        let chain = Chain::new(arm, &[true, true]);
        let n = chain.ndof;
        FreeArm {
            ws: chain.workspace(),
            m: DMatrix::zeros(n, n),
            bias: vec![0.0; n],
            f: vec![0.0; n],
            chain,
        }
    }

    fn energy(&mut self, y: &[f64]) -> f64 {
        let n = self.chain.ndof;
        let (x, xd) = y.split_at(n);
        self.chain
            .mass_and_bias(x, xd, &mut self.m, &mut self.bias, &mut self.ws);
        let k = self.chain.linear_stiffness();
        let mut energy = 0.0;
        for a in 0..n {
            for b in 0..n {
                energy += 0.5 * (xd[a] * self.m[(a, b)] * xd[b] + x[a] * k[(a, b)] * x[b]);
            }
        }
        energy
    }
}

impl OdeSystem for FreeArm {
    fn dim(&self) -> usize {
        2 * self.chain.ndof
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), RhsError> {
        let n = self.chain.ndof;
        let (x, xd) = y.split_at(n);
        self.chain
            .mass_and_bias(x, xd, &mut self.m, &mut self.bias, &mut self.ws);
        self.chain
            .applied_forces(x, xd, &vec![0.0; self.chain.n_joints], &mut self.f);
        for a in 0..n {
            dy[a] = xd[a];
            dy[n + a] = self.f[a] - self.bias[a];
        }
        cholesky_solve(self.m.as_mut_slice(), n, &mut dy[n..])
            .map_err(|p| RhsError(format!("pivot {p}")))
    }
}

#[test]
fn energy_is_conserved_by_exact_links() {
    let mut arm = paper_with(&EXACT).arm;
    arm.g = 0.0;
    for j in &mut arm.joints {
        j.kf = 0.0;
    }
    let mut sys = FreeArm::new(&arm);
    assert!(sys.chain.has_exact());
    let n = sys.chain.ndof;
    // A spinning arm with a large initial bend (link 1 at 0.1 rad per node) and a velocity on
    // link 2: centrifugal, Coriolis and the exact kinematics' nonlinearity all act.
    let mut y = vec![0.0; 2 * n];
    y[n] = 6.0;
    y[n + 1] = -4.0;
    for k in 0..4 {
        y[2 + 2 * k] = 0.02 * (k + 1) as f64;
        y[3 + 2 * k] = 0.1;
    }
    y[n + 2 + 8] = 0.5;
    let e0 = sys.energy(&y);
    let mut probe = FreeArm::new(&arm);
    let mut drift = 0.0f64;
    integrate(
        &Method::DormandPrince {
            rtol: 1e-10,
            atol: 1e-12,
            h_max: None,
        },
        &mut sys,
        0.0,
        0.1,
        &mut y,
        &[],
        10_000_000,
        |_, y, _| {
            drift = drift.max(((probe.energy(y) - e0) / e0).abs());
            Control::Continue
        },
    )
    .unwrap();
    println!("exact links: max relative energy drift {drift:.3e} over 0.1 s (E0 = {e0:.4} J)");
    assert!(drift < 1e-7, "drift {drift:e}");
}

/// The Simo / Vu-Quoc spin-up beam: `L = 10 m`, `EI = 1.4e4 N m^2`, `rho A = 1.2 kg/m`, hub
/// angle `Omega_s / T_s (t^2 / 2 + (T_s / 2 pi)^2 (cos(2 pi t / T_s) - 1))` over `T_s = 15 s`,
/// prescribed through a table. Returns the minimum tip deflection over the spin-up, m.
fn spin_up_min_tip(omega_s: f64, kinematics: Kinematics) -> f64 {
    let ts = 15.0;
    let two_pi = 2.0 * std::f64::consts::PI;
    let samples = 301;
    let (mut t, mut q, mut qd, mut qdd) = (vec![], vec![], vec![], vec![]);
    for k in 0..samples {
        let tk = ts * k as f64 / (samples - 1) as f64;
        let c = ts / two_pi;
        t.push(tk);
        q.push(omega_s / ts * (tk * tk / 2.0 + c * c * ((two_pi * tk / ts).cos() - 1.0)));
        qd.push(omega_s / ts * (tk - c * (two_pi * tk / ts).sin()));
        qdd.push(omega_s / ts * (1.0 - (two_pi * tk / ts).cos()));
    }
    let trajectory = Trajectory::from_table(t, vec![q], Some(vec![qd]), Some(vec![qdd])).unwrap();
    let mut arm = paper_with(&[]).arm;
    arm.g = 0.0;
    arm.links.truncate(1);
    arm.joints.truncate(1);
    arm.payload_mass = 0.0;
    let l = &mut arm.links[0];
    (l.length, l.e_modulus, l.i_area, l.rho, l.area) = (10.0, 7.0e10, 2.0e-7, 3000.0, 4.0e-4);
    (l.elements, l.modes, l.kinematics) = (8, Some(4), kinematics);
    let s = Scenario {
        arm,
        trajectory,
        actuation: Actuation::Prescribed,
        integrator: Integrator::Rk4(StepSize::Auto { safety: 0.2 }),
        initial: Initial::Undeformed,
        t_end: ts,
        sample_dt: 0.01,
        max_steps: 10_000_000,
        settle_band: 0.001,
        validity_ratio: 0.1,
    };
    let run = s.simulate("F", true).unwrap();
    assert_eq!(run.outcome, Outcome::Completed);
    let rows = run.series.unwrap().rows;
    rows.iter().map(|r| r.defl[0]).fold(f64::INFINITY, f64::min)
}

#[test]
fn spin_up_beam_agrees_with_the_floating_link() {
    for omega_s in [4.0, 6.0] {
        let exact = spin_up_min_tip(omega_s, Kinematics::Exact);
        let floating = spin_up_min_tip(omega_s, Kinematics::Floating);
        println!("spin-up Omega_s = {omega_s}: min tip deflection exact {exact:.5} m, floating {floating:.5} m");
        assert!(exact < -0.01, "the beam lags the hub: {exact}");
        assert!(((exact - floating) / floating).abs() < 0.01);
    }
}

/// The paper's FF case (vm = 1.5 pi) with exact links on `elements` per link, and `sets` on
/// top: its metrics and its 1 ms series. RK4 at dt_safety 1 (stable to 2.83) keeps the fine
/// meshes short; every run of a comparison uses it.
fn paper_ff_exact(elements: usize, sets: &[(&str, &str)]) -> (Metrics, Vec<Sample>) {
    let ne = elements.to_string();
    let mut all = EXACT.to_vec();
    all.extend_from_slice(&[
        ("arm.links.0.elements", &ne),
        ("arm.links.1.elements", &ne),
        ("simulation.dt_safety", "1.0"),
    ]);
    all.extend_from_slice(sets);
    let run = paper_with(&all).simulate("FF", true).unwrap();
    assert_eq!(run.outcome, Outcome::Completed, "{elements} elements");
    (run.metrics.unwrap(), run.series.unwrap().rows)
}

/// Largest difference over the move between two runs' series: joint 1 error, joint 2 error
/// (rad, each `q - q_ref`) and tip position (m). `err_max` of either run differs from the
/// other's by no more than this (a maximum moves by at most the largest change of its signal).
fn series_gap(a: &[Sample], b: &[Sample]) -> [f64; 3] {
    assert_eq!(a.len(), b.len());
    let mut gap = [0.0f64; 3];
    for (x, y) in a.iter().zip(b) {
        assert!((x.t - y.t).abs() < 1e-12);
        for (j, g) in gap.iter_mut().take(2).enumerate() {
            let d = (x.q[j] - x.q_ref[j]) - (y.q[j] - y.q_ref[j]);
            *g = g.max(d.abs());
        }
        gap[2] = gap[2].max((x.tip[0] - y.tip[0]).hypot(x.tip[1] - y.tip[1]));
    }
    gap
}

const NAMES: [&str; 3] = ["joint 1", "joint 2", "tip"];

/// The paper's FF exact case on three meshes: per quantity (joint 1, joint 2, tip) `err_max`
/// on each mesh, and the series gaps between the first two and the last two meshes; printed.
fn mesh_study(elements: [usize; 3], sets: &[(&str, &str)]) -> ([Vec<f64>; 3], [f64; 3], [f64; 3]) {
    let runs: Vec<_> = elements.iter().map(|&n| paper_ff_exact(n, sets)).collect();
    let (g1, g2) = (
        series_gap(&runs[0].1, &runs[1].1),
        series_gap(&runs[1].1, &runs[2].1),
    );
    let table = [
        runs.iter().map(|r| r.0.err_max[0]).collect(),
        runs.iter().map(|r| r.0.err_max[1]).collect(),
        runs.iter().map(|r| r.0.tip_err_max).collect::<Vec<f64>>(),
    ];
    let [a, b, c] = elements;
    for k in 0..3 {
        println!(
            "{}: err_max at {a}, {b}, {c} elements {:?}; series gap {a}-{b} {:.4e}, {b}-{c} {:.4e}",
            NAMES[k], table[k], g1[k], g2[k]
        );
    }
    (table, g1, g2)
}

#[test]
fn the_paper_ff_case_converges_at_first_order_with_massless_hubs() {
    // The paper's joints carry no rotary inertia: a torque step at a joint then acts on a
    // beam end with no inertia in rotation, which the Euler-Bernoulli continuum answers with
    // every mode (the end's slope grows like sqrt(t)). Mode n takes ~1/n^2 of the step, so a
    // mesh that resolves N modes misses ~1/N of it: the joint angles converge at first order
    // in the element size. The series must converge (each gap shrinks when the mesh is
    // halved), and with them err_max (by at most the gap).
    let (table, g1, g2) = mesh_study([2, 4, 8], &[]);
    for k in 0..3 {
        assert!(g2[k] < 0.75 * g1[k], "{}: {g1:?} {g2:?}", NAMES[k]);
        assert!((table[k][2] - table[k][1]).abs() <= g2[k] + 1e-12);
    }
    // The tip, a smooth integral of the link, converges faster than the joints.
    assert!(g2[2] < 0.35 * g1[2] && g2[2] < 2e-3, "{g1:?} {g2:?}");
    let tip = &table[2];
    assert!(
        (tip[2] - tip[1]).abs() < 0.35 * (tip[1] - tip[0]).abs(),
        "{tip:?}"
    );
    assert!((tip[2] - tip[1]).abs() < 2e-3 * tip[2], "{tip:?}");
}

#[test]
fn with_rotary_inertia_at_the_driven_ends_err_max_converges_at_second_order() {
    // The same arm with gear-motor inertias at the driven beam ends (shoulder rotor, elbow
    // rotor, elbow housing on link 1's tip; 0.01 and 0.003 kg m^2 against link 1's 0.039 about
    // its joint): a torque step now meets an inertia, the high modes take little of it, and
    // err_max converges as fast as the mesh's low modes do, at second order or better.
    let inertia = [
        ("arm.joints.0.hub_inertia", "0.01"),
        ("arm.joints.1.hub_inertia", "0.003"),
        ("arm.joints.1.motor_inertia", "0.003"),
    ];
    let (table, g1, g2) = mesh_study([2, 4, 8], &inertia);
    for k in 0..3 {
        let e = &table[k];
        assert!(g2[k] < 0.35 * g1[k], "{}: {g1:?} {g2:?}", NAMES[k]);
        let (d1, d2) = ((e[1] - e[0]).abs(), (e[2] - e[1]).abs());
        assert!(d2 < 0.35 * d1, "{}: {e:?}", NAMES[k]);
        assert!(d2 < 1e-3 * e[2], "{}: {e:?}", NAMES[k]);
    }
}

#[test]
#[ignore = "16 elements per link: about 2 min alone; .ci/run runs it"]
fn err_max_of_joint_1_extrapolates_to_one_limit_from_4_8_and_16_elements() {
    // The paper's FF case itself, where joint 1 converges at first order: err_max(N) ~
    // e_inf + C/N, so the Richardson limits 2 e(2N) - e(N) from 4-8 and from 8-16 elements
    // must agree, and the series gaps keep shrinking.
    let (table, g1, g2) = mesh_study([4, 8, 16], &[]);
    for k in 0..3 {
        assert!(g2[k] < 0.75 * g1[k], "{}: {g1:?} {g2:?}", NAMES[k]);
    }
    let e = &table[0];
    let (lim_a, lim_b) = (2.0 * e[1] - e[0], 2.0 * e[2] - e[1]);
    println!("joint 1 err_max limit: {lim_a:.5} from 4-8, {lim_b:.5} from 8-16 elements");
    assert!(((lim_a - lim_b) / lim_b).abs() < 5e-3, "{e:?}");
}

#[test]
fn exact_static_state_is_refused_by_nothing_and_inextensible() {
    // A sag the floating model refuses (deflection past the length) is a plain equilibrium of
    // the exact link, and its tip stays within reach: |r(L)| <= L.
    let cfg = config(&elastica_config(50.0, 8, "exact"), &[]).unwrap();
    let s = Scenario::from_config(&cfg).unwrap();
    let chain = Chain::new(&s.arm, &[true]);
    let x = static_state(&chain, &[0.0]).unwrap();
    let tip = chain.tip_and_deflections(&x, &mut [0.0]);
    let reach = (tip.x * tip.x + tip.y * tip.y).sqrt();
    println!("k = 50: tip at ({:.5}, {:.5})", tip.x, tip.y);
    assert!(reach < 1.0 && tip.y < -0.85, "{tip:?}");
    let cfg = config(&elastica_config(50.0, 8, "floating"), &[]).unwrap();
    let floating = Chain::new(&ArmParams::from_config(&cfg.arm), &[true]);
    assert!(static_state(&floating, &[0.0]).is_err());
}
