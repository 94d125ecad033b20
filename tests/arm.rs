//! Equations of motion of the chain against closed forms: the two-link rigid arm (the paper's
//! eqs. 14-15, re-derived), the consistent beam mass matrix, and Euler-Bernoulli frequencies.

use flexsweep::arm::beam::{BeamFe, BeamProps};
use flexsweep::arm::{ArmParams, Chain, JointParams, LinkParams};
use nalgebra::DMatrix;

fn paper_link() -> LinkParams {
    LinkParams {
        length: 0.5,
        e_modulus: 2e11,
        i_area: 9e-11,
        rho: 7800.0,
        area: 1.2e-4,
        elements: 4,
        modes: None,
        zeta: 0.0,
        outer_fibre: None,
        yield_strength: None,
        kinematics: Default::default(),
    }
}

fn paper_arm() -> ArmParams {
    ArmParams {
        g: 9.81,
        foreshortening: true,
        payload_mass: 0.0,
        payload_inertia: 0.0,
        links: vec![paper_link(), paper_link()],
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
    }
}

/// Closed-form two-link rigid arm with uniform rods and a point motor mass at the elbow.
fn two_link_closed_form(q: [f64; 2], qd: [f64; 2], qdd: [f64; 2], g: f64) -> [f64; 2] {
    let (m1, m2, l1, l2, mm2, kf) = (0.468, 0.468, 0.5, 0.5, 0.12, 0.1);
    let (c2, s2) = (q[1].cos(), q[1].sin());
    let c1 = q[0].cos();
    let c12 = (q[0] + q[1]).cos();
    let m11 = m1 * l1 * l1 / 3.0 + mm2 * l1 * l1 + m2 * (l1 * l1 + l2 * l2 / 3.0 + l1 * l2 * c2);
    let m12 = m2 * (l2 * l2 / 3.0 + 0.5 * l1 * l2 * c2);
    let m22 = m2 * l2 * l2 / 3.0;
    let h = -0.5 * m2 * l1 * l2 * s2;
    let g1 = g * l1 * c1 * (m1 / 2.0 + m2 + mm2) + 0.5 * m2 * g * l2 * c12;
    let g2 = 0.5 * m2 * g * l2 * c12;
    [
        m11 * qdd[0] + m12 * qdd[1] + h * (2.0 * qd[0] * qd[1] + qd[1] * qd[1]) + g1 + kf * q[0],
        m12 * qdd[0] + m22 * qdd[1] - h * qd[0] * qd[0] + g2 + kf * q[1],
    ]
}

#[test]
fn rigid_inverse_dynamics_matches_closed_form_two_link() {
    let arm = paper_arm();
    let rr = Chain::new(&arm, &[false, false]);
    let mut ws = rr.workspace();
    let mut tau = vec![0.0; 2];
    for &(q, qd, qdd) in &[
        ([0.3, -0.7], [1.2, 2.5], [3.0, -4.0]),
        ([1.1, 0.4], [-2.0, 0.5], [0.0, 7.0]),
        ([0.0, 0.0], [0.0, 0.0], [0.0, 0.0]),
    ] {
        rr.inverse_dynamics(&q, &qd, &qdd, &mut tau, &mut ws);
        let want = two_link_closed_form(q, qd, qdd, 9.81);
        for j in 0..2 {
            assert!(
                (tau[j] - want[j]).abs() < 1e-12 * (1.0 + want[j].abs()),
                "joint {j}: quadrature {} vs closed form {}",
                tau[j],
                want[j]
            );
        }
    }
}

#[test]
fn flexible_mass_matrix_at_rest_is_the_consistent_fe_mass() {
    // At e = 0 a single flexible link has M_qq = m L^2/3 + m_tip L^2, M_ee = FE consistent mass.
    let mut arm = paper_arm();
    arm.links.truncate(1);
    arm.joints.truncate(1);
    arm.payload_mass = 0.2;
    let f = Chain::new(&arm, &[true]);
    let mut ws = f.workspace();
    let n = f.ndof;
    let mut m = DMatrix::zeros(n, n);
    let mut bias = vec![0.0; n];
    let x = vec![0.0; n];
    f.mass_and_bias(&x, &x, &mut m, &mut bias, &mut ws);
    let beam = BeamFe::new(BeamProps {
        length: 0.5,
        ei: 18.0,
        rho_a: 0.936,
        elements: 4,
        tip_mass: 0.2,
        tip_inertia: 0.0,
    });
    let mqq = 0.468 * 0.25 / 3.0 + 0.2 * 0.25;
    assert!(
        (m[(0, 0)] - mqq).abs() < 1e-13,
        "M_qq {} vs {mqq}",
        m[(0, 0)]
    );
    for a in 0..8 {
        for b in 0..8 {
            assert!(
                (m[(1 + a, 1 + b)] - beam.mass[(a, b)]).abs() < 1e-13,
                "M_ee[{a},{b}]"
            );
        }
    }
    // M_qe = int x N(x) rho A dx + m_tip L N(L), by composite Simpson (independent of the
    // chain's Gauss rule; error ~ h^4 with h = L/4000).
    let steps = 4000;
    let h = 0.5 / steps as f64;
    let mut mqe_fe = nalgebra::DVector::<f64>::zeros(8);
    for k in 0..=steps {
        let x = k as f64 * h;
        let wgt = if k == 0 || k == steps {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let (rw, _, _) = beam.rows_at(x);
        mqe_fe += rw * (wgt * h / 3.0 * x * 0.936);
    }
    let (rw_tip, _, _) = beam.rows_at(0.5);
    mqe_fe += rw_tip * (0.2 * 0.5);
    for a in 0..8 {
        assert!(
            (m[(0, 1 + a)] - mqe_fe[a]).abs() < 1e-11,
            "M_qe[{a}] {} vs {}",
            m[(0, 1 + a)],
            mqe_fe[a]
        );
    }
}

const BETA_L: [f64; 3] = [
    1.875_104_068_711_961,
    4.694_091_132_974_175,
    7.854_757_438_237_613,
];

fn single_link_arm(tip_mass: f64) -> ArmParams {
    let mut arm = paper_arm();
    arm.links.truncate(1);
    arm.joints.truncate(1);
    arm.payload_mass = tip_mass;
    arm
}

#[test]
fn clamped_free_frequencies_converge_to_euler_bernoulli() {
    // omega_n = (beta_n L)^2 sqrt(EI / (rho A L^4))
    let base = (18.0_f64 / (0.936 * 0.5_f64.powi(4))).sqrt();
    let mut prev_err = f64::INFINITY;
    for ne in [1usize, 2, 4, 8] {
        let mut arm = single_link_arm(0.0);
        arm.links[0].elements = ne;
        let w = flexsweep::arm::modes::link_frequencies(&arm, 0);
        let err1 = (w[0] / (BETA_L[0].powi(2) * base) - 1.0).abs();
        if ne == 4 {
            assert!(
                err1 < 1e-3,
                "first mode at 4 elements off by {err1:e} (limit 0.1 %)"
            );
            let err2 = (w[1] / (BETA_L[1].powi(2) * base) - 1.0).abs();
            let err3 = (w[2] / (BETA_L[2].powi(2) * base) - 1.0).abs();
            assert!(
                err2 < 5e-3 && err3 < 3e-2,
                "modes 2, 3 at 4 elements: {err2:e} {err3:e}"
            );
        }
        assert!(err1 < prev_err, "first-mode error must fall as N_e grows");
        // FE with consistent mass is an upper bound (Rayleigh-Ritz).
        assert!(w[0] >= BETA_L[0].powi(2) * base * (1.0 - 1e-12));
        prev_err = err1;
    }
}

/// Root of `1 + cos b cosh b + r b (cos b sinh b - sin b cosh b)` in `[lo, hi]` by bisection.
fn tip_mass_root(r: f64, lo: f64, hi: f64) -> f64 {
    let f = |b: f64| 1.0 + b.cos() * b.cosh() + r * b * (b.cos() * b.sinh() - b.sin() * b.cosh());
    let (mut a, mut c) = (lo, hi);
    assert!(f(a) * f(c) < 0.0, "bracket");
    for _ in 0..200 {
        let mid = 0.5 * (a + c);
        if f(a) * f(mid) <= 0.0 {
            c = mid
        } else {
            a = mid
        }
    }
    0.5 * (a + c)
}

#[test]
fn tip_mass_frequencies_match_the_frequency_equation() {
    let base = (18.0_f64 / (0.936 * 0.5_f64.powi(4))).sqrt();
    for ratio in [0.1, 0.5, 1.0, 2.0] {
        let mut arm = single_link_arm(ratio * 0.468);
        arm.links[0].elements = 8;
        let w = flexsweep::arm::modes::link_frequencies(&arm, 0);
        let b1 = tip_mass_root(ratio, 0.5, BETA_L[0]);
        let b2 = tip_mass_root(ratio, BETA_L[0] + 0.3, BETA_L[1]);
        let (e1, e2) = (w[0] / (b1 * b1 * base) - 1.0, w[1] / (b2 * b2 * base) - 1.0);
        assert!(
            e1.abs() < 1e-4,
            "ratio {ratio}: mode 1 off by {e1:e} (limit 1e-4 at 8 elements)"
        );
        assert!(
            e2.abs() < 1e-3,
            "ratio {ratio}: mode 2 off by {e2:e} (limit 1e-3)"
        );
    }
}

#[test]
fn static_cantilever_sag_matches_beam_theory() {
    // Horizontal link, joint held: tip deflection rho A g L^4 / (8 EI), downwards.
    let arm = single_link_arm(0.0);
    let f = Chain::new(&arm, &[true]);
    let x = flexsweep::arm::modes::static_equilibrium(&f, &[0.0]).unwrap();
    let mut defl = [0.0];
    f.tip_and_deflections(&x, &mut defl);
    let want = -0.936 * 9.81 * 0.5_f64.powi(4) / (8.0 * 18.0);
    assert!(
        (defl[0] / want - 1.0).abs() < 1e-9,
        "sag {} vs {want}",
        defl[0]
    );
    // A tip load P adds P L^3 / (3 EI).
    let arm = single_link_arm(0.3);
    let f = Chain::new(&arm, &[true]);
    let x = flexsweep::arm::modes::static_equilibrium(&f, &[0.0]).unwrap();
    f.tip_and_deflections(&x, &mut defl);
    let want = want - 0.3 * 9.81 * 0.125 / (3.0 * 18.0);
    assert!(
        (defl[0] / want - 1.0).abs() < 1e-9,
        "sag with tip mass {} vs {want}",
        defl[0]
    );
}

#[test]
fn modal_basis_reproduces_full_fe_frequencies() {
    // Keeping all 2 N_e modes is a change of basis: same linearised arm frequencies.
    let arm = paper_arm();
    let full = Chain::new(&arm, &[true, true]);
    let mut arm_m = paper_arm();
    for l in &mut arm_m.links {
        l.modes = Some(8);
    }
    let modal = Chain::new(&arm_m, &[true, true]);
    let x0 = vec![0.0; full.ndof];
    for locked in [true, false] {
        let a = flexsweep::arm::modes::linearised_frequencies(&full, &x0, locked);
        let b = flexsweep::arm::modes::linearised_frequencies(&modal, &x0, locked);
        for (wa, wb) in a.iter().zip(&b) {
            assert!(
                (wa - wb).abs() < 1e-7 * (1.0 + wa),
                "locked={locked}: {wa} vs {wb}"
            );
        }
    }
}
