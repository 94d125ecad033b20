//! Frequencies at speed (`sweep modes --spin`) against Southwell's rotating-beam law, the linear
//! model's exact `-W^2` softening, the at-rest linearisation, and a simulation at steady spin.

use flexsweep::arm::spin::{self, spin_chain, spin_point};
use flexsweep::arm::{modes, ArmParams, Chain, JointParams, LinkParams};
use flexsweep::simulate::{Actuation, Initial, Integrator, Scenario, StepSize};
use flexsweep::trajectory::Trajectory;

/// The paper's steel strip: 0.5 m, first clamped-free frequency about 61.7 rad/s.
fn strip(elements: usize) -> LinkParams {
    LinkParams {
        length: 0.5,
        e_modulus: 2e11,
        i_area: 9e-11,
        rho: 7800.0,
        area: 1.2e-4,
        elements,
        modes: None,
        zeta: 0.0,
        outer_fibre: None,
        yield_strength: None,
        kinematics: Default::default(),
    }
}

/// One uniform link on a prescribed hub, no tip mass, no gravity.
fn cantilever(elements: usize, foreshortening: bool) -> ArmParams {
    ArmParams {
        g: 0.0,
        foreshortening,
        payload_mass: 0.0,
        payload_inertia: 0.0,
        links: vec![strip(elements)],
        joints: vec![JointParams::default()],
    }
}

fn first_frequency(arm: &ArmParams, w: f64) -> f64 {
    let (chain, _) = spin_chain(arm, &[true]);
    let x_start = vec![0.0; chain.ndof];
    let p = spin_point(&chain, &x_start, w, false).expect("equilibrium");
    assert!(p.modes[0].oscillatory);
    p.modes[0].omega
}

/// Euler-Bernoulli clamped-free first frequency of the strip.
fn omega0_exact() -> f64 {
    let l = strip(4);
    1.875_104_068_7_f64.powi(2)
        * (l.e_modulus * l.i_area / (l.rho * l.area * l.length.powi(4))).sqrt()
}

/// Southwell: at low spin `omega^2 = omega_0^2 + (K_1 - 1) W^2`, `K_1 = 1.193` for the first
/// mode of a cantilever rotating about its root (zero hub radius); in the plane of rotation the
/// `-1` is the rotating frame's softening.
#[test]
fn rotating_cantilever_follows_southwell_at_low_spin() {
    let arm = cantilever(8, true);
    let w0 = first_frequency(&arm, 0.0);
    assert!((w0 / omega0_exact() - 1.0).abs() < 1e-4, "omega_0 {w0}");
    for r in [0.1, 0.25, 0.5] {
        let spin = r * w0;
        let w = first_frequency(&arm, spin);
        let southwell = (w0 * w0 + (1.193 - 1.0) * spin * spin).sqrt();
        assert!(
            (w / southwell - 1.0).abs() < 0.005,
            "W/omega_0 {r}: {w} vs Southwell {southwell}"
        );
        // The coefficient itself, which the frequency hides (it moves omega by 2 % at most here).
        let k1 = (w * w - w0 * w0) / (spin * spin) + 1.0;
        assert!((k1 / 1.193 - 1.0).abs() < 0.005, "W/omega_0 {r}: K_1 {k1}");
    }
}

/// Far beyond Southwell's range: the tabulated first flapwise frequency of a rotating uniform
/// cantilever with zero hub radius, in units of `sqrt(EI / (rho A L^4))` against
/// `gamma = W sqrt(rho A L^4 / EI)` (Wright, Smith, Thresher and Wang, J. Appl. Mech. 1982; the
/// same values in Yoo and Shin, J. Sound Vib. 1998). The stiffening from the axial load is the same
/// for bending in and out of the plane of rotation; in the plane the rotating frame takes
/// `gamma^2` off the square, so the in-plane frequency is `sqrt(flap^2 - gamma^2)`.
#[test]
fn rotating_cantilever_matches_the_tabulated_frequencies_up_to_high_spin() {
    let arm = cantilever(16, true);
    let l = strip(16);
    let unit = (l.e_modulus * l.i_area / (l.rho * l.area * l.length.powi(4))).sqrt();
    for (gamma, flap) in [
        (1.0_f64, 3.6816),
        (2.0, 4.1373),
        (3.0, 4.7973),
        (5.0, 6.4495),
        (10.0, 11.202),
    ] {
        let in_plane = (flap * flap - gamma * gamma).sqrt();
        let got = first_frequency(&arm, gamma * unit) / unit;
        assert!(
            (got / in_plane - 1.0).abs() < 2e-4,
            "gamma {gamma}: {got} vs tabulated {in_plane}"
        );
    }
}

/// Without foreshortening the only effect of the spin on in-plane bending is the centrifugal
/// `-W^2 M`: every mode obeys `omega^2 = omega_0^2 - W^2` exactly, and past `W = omega_0` the
/// first mode diverges (the linear model's well-known spurious buckling).
#[test]
fn linear_beam_softens_by_exactly_the_spin_squared() {
    let arm = cantilever(8, false);
    let (chain, _) = spin_chain(&arm, &[true]);
    let x = vec![0.0; chain.ndof];
    let rest = spin_point(&chain, &x, 0.0, false).unwrap();
    let w0 = rest.modes[0].omega;
    for r in [0.3, 0.9] {
        let spin = r * w0;
        let p = spin_point(&chain, &x, spin, false).unwrap();
        for k in 0..3 {
            let want = (rest.modes[k].omega.powi(2) - spin * spin).sqrt();
            let got = p.modes[k].omega;
            assert!(
                (got / want - 1.0).abs() < 1e-8,
                "mode {k} at {r}: {got} vs {want}"
            );
        }
        assert!(
            p.max_growth.abs() < 1e-6 * w0,
            "undamped: growth {}",
            p.max_growth
        );
    }
    let p = spin_point(&chain, &x, 1.2 * w0, false).unwrap();
    assert!(!p.modes[0].oscillatory, "mode 1 diverges past omega_0");
    let want = w0 * (1.2f64.powi(2) - 1.0).sqrt();
    assert!(
        (p.max_growth / want - 1.0).abs() < 1e-6,
        "growth {} vs {want}",
        p.max_growth
    );
}

/// The first two frequencies at `W = omega_0` and `W = 3 omega_0` converge with the elements:
/// each doubling at least halves the gap to 16 elements, and 8 elements are within 5e-4.
#[test]
fn spin_frequencies_converge_with_elements() {
    let w0 = omega0_exact();
    for r in [1.0, 3.0] {
        let at = |ne: usize| {
            let (chain, _) = spin_chain(&cantilever(ne, true), &[true]);
            let x = vec![0.0; chain.ndof];
            let p = spin_point(&chain, &x, r * w0, false).unwrap();
            [p.modes[0].omega, p.modes[1].omega]
        };
        let (c4, c8, c16) = (at(4), at(8), at(16));
        for k in 0..2 {
            let (e4, e8) = ((c4[k] - c16[k]).abs(), (c8[k] - c16[k]).abs());
            assert!(e8 < 0.5 * e4, "mode {k} at {r}: gaps {e4} {e8}");
            assert!(
                e8 < 5e-4 * c16[k],
                "mode {k} at {r}: 8 elements off by {e8}"
            );
        }
    }
}

/// At spin 0 the linearisation is the at-rest one of `sweep modes` (joints locked, g = 0).
#[test]
fn spin_zero_equals_the_at_rest_modes() {
    let arm = ArmParams {
        g: 0.0,
        foreshortening: true,
        payload_mass: 0.05,
        payload_inertia: 1e-4,
        links: vec![strip(4), strip(3)],
        joints: vec![
            JointParams {
                kf: 0.1,
                hub_inertia: 0.01,
                ..Default::default()
            },
            JointParams {
                kf: 0.1,
                motor_mass: 0.12,
                motor_inertia: 2e-4,
                ..Default::default()
            },
        ],
    };
    let chain = Chain::new(&arm, &[true, true]);
    let mut x = vec![0.0; chain.ndof];
    x[1] = 0.7;
    let rest = modes::linearised_frequencies(&chain, &x, true);
    let (spun, dropped) = spin_chain(&arm, &[true, true]);
    assert!(!dropped);
    let p = spin_point(&spun, &x, 0.0, false).unwrap();
    assert_eq!(p.modes.len(), rest.len());
    for (m, w) in p.modes.iter().zip(&rest) {
        assert!((m.omega / w - 1.0).abs() < 1e-9, "{} vs {w}", m.omega);
    }
}

/// A conservative arm (no damping) has a skew-symmetric velocity matrix (gyroscopic) and a
/// symmetric stiffness about any relative equilibrium: a second look at the chain's
/// velocity terms, here with a bent elbow whose equilibrium is not the straight shape.
#[test]
fn bent_arm_at_spin_is_gyroscopic_and_conservative() {
    let arm = ArmParams {
        g: 9.81,
        foreshortening: true,
        payload_mass: 0.0,
        payload_inertia: 0.0,
        links: vec![strip(3), strip(3)],
        joints: vec![
            JointParams {
                kf: 0.1,
                ..Default::default()
            },
            JointParams {
                kf: 0.1,
                motor_mass: 0.12,
                ..Default::default()
            },
        ],
    };
    let (chain, dropped) = spin_chain(&arm, &[true, true]);
    assert!(dropped, "gravity is dropped and said so");
    let mut x = vec![0.0; chain.ndof];
    x[1] = std::f64::consts::FRAC_PI_2;
    for free in [false, true] {
        let x0 = spin::relative_equilibrium(&chain, &x, 12.0, free).unwrap();
        let mut defl = vec![0.0; 2];
        chain.tip_and_deflections(&x0, &mut defl);
        if free {
            // The free elbow swings out straight, where its spring and the spin both vanish.
            assert!(x0[1].abs() < 1e-9, "free elbow at {}", x0[1]);
        } else {
            // Locked at a right angle, link 2 carries the centrifugal load across its length:
            // about a uniform load W^2 rho A L_1 on a cantilever, q L^4 / (8 EI) = 29 mm.
            assert!(
                defl[1] < -0.02 && defl[1] > -0.04,
                "link 2 bends: {}",
                defl[1]
            );
        }
        let lin = spin::linearise(&chain, &x0, 12.0, free);
        let c_sym = (&lin.c + lin.c.transpose()).amax();
        let k_asym = (&lin.k - lin.k.transpose()).amax();
        assert!(c_sym < 1e-7 * lin.c.amax(), "C symmetric part {c_sym}");
        if !free {
            assert!(lin.c.amax() > 1e-3, "there are gyroscopic terms");
        }
        assert!(
            k_asym < 1e-6 * lin.k.amax(),
            "K antisymmetric part {k_asym}"
        );
        let (modes, growth) = spin::modes_of(&lin).unwrap();
        assert!(modes.iter().all(|m| m.oscillatory));
        assert!(growth.abs() < 1e-6 * modes.last().unwrap().omega);
    }
}

/// Period of the zero crossings (upwards) of `v(t)` after `t_from`, linear interpolation.
fn crossing_period(t: &[f64], v: &[f64], t_from: f64) -> (f64, usize) {
    let mut ups = Vec::new();
    for k in 1..t.len() {
        if t[k - 1] >= t_from && v[k - 1] < 0.0 && v[k] >= 0.0 {
            ups.push(t[k - 1] + (t[k] - t[k - 1]) * (-v[k - 1]) / (v[k] - v[k - 1]));
        }
    }
    let n = ups.len();
    ((ups[n - 1] - ups[0]) / (n - 1) as f64, n)
}

/// The frequency at a spin equals the vibration measured in a simulation at that steady spin:
/// joint 1 prescribed on a smooth (quintic Hermite) ramp to `W`, then constant; the period of
/// the elastic tip deflection is read from the series.
#[test]
fn spin_frequency_matches_a_simulation_at_steady_spin() {
    let arm = cantilever(4, true);
    let w0 = omega0_exact();
    for (r, t_ramp) in [(1.0, 0.6), (2.0, 0.9)] {
        let spin = r * w0;
        let predicted = first_frequency(&arm, spin);
        let t_end = t_ramp + 1.2;
        let q_ramp = 0.5 * spin * t_ramp;
        let trajectory = Trajectory::from_table(
            vec![0.0, t_ramp, t_end],
            vec![vec![0.0, q_ramp, q_ramp + spin * (t_end - t_ramp)]],
            Some(vec![vec![0.0, spin, spin]]),
            Some(vec![vec![0.0, 0.0, 0.0]]),
        )
        .unwrap();
        let scenario = Scenario {
            arm: arm.clone(),
            trajectory,
            actuation: Actuation::Prescribed,
            integrator: Integrator::Rk4(StepSize::Auto { safety: 0.2 }),
            initial: Initial::Undeformed,
            t_end,
            sample_dt: 2e-4,
            max_steps: 10_000_000,
            settle_band: 1e-3,
            validity_ratio: 0.1,
        };
        let run = scenario.simulate("F", true).unwrap();
        let rows = &run.series.unwrap().rows;
        let t: Vec<f64> = rows.iter().map(|s| s.t).collect();
        let d: Vec<f64> = rows.iter().map(|s| s.defl[0]).collect();
        let amp = d
            .iter()
            .zip(&t)
            .filter(|(_, t)| **t > t_ramp)
            .fold(0.0_f64, |a, (d, _)| a.max(d.abs()));
        let (period, n) = crossing_period(&t, &d, t_ramp + 0.05);
        let measured = 2.0 * std::f64::consts::PI / period;
        println!("W/omega_0 {r}: predicted {predicted} measured {measured} ({n} crossings, amplitude {amp:.2e} m)");
        assert!(n >= 10, "{n} crossings");
        assert!(
            amp > 1e-6 && amp < 0.01,
            "small but visible vibration: {amp}"
        );
        assert!(
            (measured / predicted - 1.0).abs() < 0.005,
            "W/omega_0 {r}: simulated {measured} vs linearised {predicted}"
        );
    }
}

#[test]
fn spin_lists_parse_and_refuse() {
    assert_eq!(spin::parse_spin_list("2.5").unwrap(), vec![2.5]);
    assert_eq!(
        spin::parse_spin_list("0,2, 4").unwrap(),
        vec![0.0, 2.0, 4.0]
    );
    let l = spin::parse_spin_list("0:20:11").unwrap();
    assert_eq!(l.len(), 11);
    assert!((l[3] - 6.0).abs() < 1e-12 && l[10] == 20.0);
    for bad in ["", "a", "1:2", "0:1:0", "0:1:x", "1,,2", "inf"] {
        let e = spin::parse_spin_list(bad).unwrap_err();
        assert!(e.contains("--spin"), "{bad}: {e}");
    }
}

fn sweep(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the sweep binary runs")
}

/// The frequencies (rad/s) printed on the first line of `stdout` that contains `marker`.
fn printed_frequencies(stdout: &str, marker: &str) -> Vec<String> {
    let line = stdout.lines().find(|l| l.contains(marker)).expect(marker);
    let list = &line[line.find(": ").unwrap() + 2..];
    list.split("), ")
        .map(|item| item.split(" (").next().unwrap().trim().to_string())
        .take(6)
        .collect()
}

/// `sweep modes --spin 0` prints the at-rest `sweep modes` frequencies (joints locked); the
/// table has every mode of every spin, and the diagram is written.
#[test]
fn cli_spin_zero_prints_the_modes_and_writes_table_and_diagram() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("spin_cli");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (csv, png) = (dir.join("campbell.csv"), dir.join("campbell.png"));
    let rest = sweep(&["modes", "sweeps/paper.toml", "--set", "arm.g=0"]);
    assert!(rest.status.success());
    let rest = String::from_utf8_lossy(&rest.stdout).into_owned();
    let spun = sweep(&[
        "modes",
        "sweeps/paper.toml",
        "--spin",
        "0,30",
        "--out",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    let out = String::from_utf8_lossy(&spun.stdout).into_owned();
    assert!(spun.status.success(), "{out}");
    assert!(out.contains("g = 9.81 m/s^2 taken as 0"), "{out}");
    let a = printed_frequencies(&rest, "joints locked");
    let b = printed_frequencies(&out, "W = 0.000");
    assert_eq!(a.len(), 6);
    assert_eq!(a, b);
    let table = std::fs::read_to_string(&csv).unwrap();
    let mut lines = table.lines();
    assert_eq!(
        lines.next(),
        Some("spin,mode,omega,hz,damping_ratio,status")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2 * 16, "16 elastic modes at each of 2 spins");
    let omega: f64 = rows[0][2].parse().unwrap();
    let hz: f64 = rows[0][3].parse().unwrap();
    assert!((omega / a[0].parse::<f64>().unwrap() - 1.0).abs() < 1e-4);
    assert!((hz * std::f64::consts::TAU / omega - 1.0).abs() < 1e-12);
    let at_30: f64 = rows[16][2].parse().unwrap();
    assert!(
        rows[16][0] == "30" && at_30 > omega,
        "centrifugal stiffening: {at_30}"
    );
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
}

#[test]
fn cli_bad_spin_lists_are_input_errors() {
    for bad in [&["--spin", "1:2"][..], &["--spin", "x"], &["--free"]] {
        let mut args = vec!["modes", "sweeps/paper.toml"];
        args.extend_from_slice(bad);
        let o = sweep(&args);
        assert_eq!(o.status.code(), Some(2), "{bad:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("--spin"), "{bad:?}: {err}");
    }
}

/// Gravity's geometric stiffness at rest (joints locked, about the static equilibrium): a link
/// standing up is softened by its weight, a hanging one stiffened, which the elastic `K` alone
/// misses (0.4 % here). Second method: the period of a small free vibration about the same state
/// in a simulation (a small prescribed move to the angle, then held). With g = 0 both
/// linearisations are the same.
#[test]
fn gravity_stiffness_at_rest_matches_a_free_vibration() {
    let mut arm = cantilever(4, true);
    for q in [0.3, 2.0] {
        arm.g = 0.0;
        let chain = Chain::new(&arm, &[true]);
        let x0 = vec![q; 1]
            .into_iter()
            .chain(vec![0.0; 8])
            .collect::<Vec<f64>>();
        let old = modes::linearised_frequencies(&chain, &x0, true);
        let new = spin::at_rest_with_gravity(&chain, &x0).unwrap().0;
        for (o, n) in old.iter().zip(&new).take(4) {
            assert!(
                (n.omega / o - 1.0).abs() < 1e-9,
                "g = 0: {} vs {o}",
                n.omega
            );
        }
    }
    arm.g = 9.81;
    let half_pi = std::f64::consts::FRAC_PI_2;
    for (q_from, vertical) in [(half_pi, true), (0.0, false), (-half_pi, true)] {
        let chain = Chain::new(&arm, &[true]);
        let q_end = q_from + 0.02;
        let x0 = modes::static_equilibrium(&chain, &[q_end]).unwrap();
        let old = modes::linearised_frequencies(&chain, &x0, true)[0];
        let new = spin::at_rest_with_gravity(&chain, &x0).unwrap().0[0].omega;
        let (t_move, t_end) = (0.1, 1.5);
        let trajectory = Trajectory::from_table(
            vec![0.0, t_move, t_end],
            vec![vec![q_from, q_end, q_end]],
            Some(vec![vec![0.0, 0.0, 0.0]]),
            Some(vec![vec![0.0, 0.0, 0.0]]),
        )
        .unwrap();
        let scenario = Scenario {
            arm: arm.clone(),
            trajectory,
            actuation: Actuation::Prescribed,
            integrator: Integrator::Rk4(StepSize::Auto { safety: 0.2 }),
            initial: Initial::Static,
            t_end,
            sample_dt: 2e-4,
            max_steps: 10_000_000,
            settle_band: 1e-3,
            validity_ratio: 0.1,
        };
        let run = scenario.simulate("F", true).unwrap();
        let rows = &run.series.unwrap().rows;
        let t: Vec<f64> = rows.iter().map(|s| s.t).collect();
        let mut sag = vec![0.0];
        chain.tip_and_deflections(&x0, &mut sag);
        let d: Vec<f64> = rows.iter().map(|s| s.defl[0] - sag[0]).collect();
        let (period, n) = crossing_period(&t, &d, t_move + 0.05);
        let measured = 2.0 * std::f64::consts::PI / period;
        assert!(n >= 10, "{n} crossings");
        assert!(
            (new / measured - 1.0).abs() < 1e-4,
            "q {q_end}: linearised {new} vs simulated {measured}"
        );
        if vertical {
            assert!(
                (old / measured - 1.0).abs() > 3e-3,
                "q {q_end}: without gravity's stiffness {old} vs {measured}"
            );
        }
    }
}

/// The relative equilibrium of a bent arm (elbow locked at a right angle, link 2 loaded across
/// its length by the spin) is where a simulation at that steady spin vibrates about: the time
/// mean of both links' tip deflections after a smooth ramp to the spin.
#[test]
fn bent_arm_equilibrium_is_the_mean_of_a_simulation_at_steady_spin() {
    let mut link = strip(4);
    link.modes = Some(3);
    let arm = ArmParams {
        g: 0.0,
        foreshortening: true,
        payload_mass: 0.0,
        payload_inertia: 0.0,
        links: vec![link.clone(), link],
        joints: vec![
            JointParams {
                kf: 0.1,
                ..Default::default()
            },
            JointParams {
                kf: 0.1,
                motor_mass: 0.12,
                ..Default::default()
            },
        ],
    };
    let spin_rate = 10.0;
    let elbow = std::f64::consts::FRAC_PI_2;
    let (chain, _) = spin_chain(&arm, &[true, true]);
    let mut x = vec![0.0; chain.ndof];
    x[1] = elbow;
    let p = spin_point(&chain, &x, spin_rate, false).unwrap();
    let (t_ramp, t_end) = (1.5, 6.0);
    let q_ramp = 0.5 * spin_rate * t_ramp;
    let trajectory = Trajectory::from_table(
        vec![0.0, t_ramp, t_end],
        vec![
            vec![0.0, q_ramp, q_ramp + spin_rate * (t_end - t_ramp)],
            vec![elbow; 3],
        ],
        Some(vec![vec![0.0, spin_rate, spin_rate], vec![0.0; 3]]),
        Some(vec![vec![0.0; 3], vec![0.0; 3]]),
    )
    .unwrap();
    let scenario = Scenario {
        arm,
        trajectory,
        actuation: Actuation::Prescribed,
        integrator: Integrator::Rk4(StepSize::Auto { safety: 0.2 }),
        initial: Initial::Undeformed,
        t_end,
        sample_dt: 1e-3,
        max_steps: 10_000_000,
        settle_band: 1e-3,
        validity_ratio: 0.1,
    };
    let run = scenario.simulate("FF", true).unwrap();
    let rows: Vec<_> = run
        .series
        .unwrap()
        .rows
        .into_iter()
        .filter(|s| s.t > t_ramp)
        .collect();
    for j in 0..2 {
        let mean = rows.iter().map(|s| s.defl[j]).sum::<f64>() / rows.len() as f64;
        let want = p.tip_deflection[j];
        assert!(want.abs() > 0.01, "link {} bends: {want}", j + 1);
        assert!(
            (mean / want - 1.0).abs() < 0.01,
            "link {}: simulated mean {mean} vs equilibrium {want}",
            j + 1
        );
    }
}
