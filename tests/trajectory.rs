//! Reference trajectories against closed forms: paper eq. 1 for the trapezoid, the quintic's
//! textbook values, and known smooth functions sampled into tables.

use std::f64::consts::PI;
use std::path::PathBuf;

use flexsweep::trajectory::{JointTrapezoid, Side, Trajectory, TrapezoidSpec};

/// The paper's case study: two joints from (0, 0) to (pi/2, pi/2) in 0.6 s.
const Q_START: [f64; 2] = [0.0, 0.0];
const Q_END: [f64; 2] = [PI / 2.0, PI / 2.0];
const T_F: f64 = 0.6;

fn vm_tf(vm: f64, t_f: f64) -> TrapezoidSpec {
    TrapezoidSpec {
        vm: Some(vec![vm]),
        t_acc: None,
        t_f: Some(vec![t_f]),
    }
}

fn tacc_tf(t_acc: Vec<f64>, t_f: Vec<f64>) -> TrapezoidSpec {
    TrapezoidSpec {
        vm: None,
        t_acc: Some(t_acc),
        t_f: Some(t_f),
    }
}

struct Sample {
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
}

fn at_side(trajectory: &Trajectory, t: f64, side: Side) -> Sample {
    let n = trajectory.n_joints();
    let mut sample = Sample {
        q: vec![f64::NAN; n],
        qd: vec![f64::NAN; n],
        qdd: vec![f64::NAN; n],
    };
    trajectory.eval_side(t, side, &mut sample.q, &mut sample.qd, &mut sample.qdd);
    sample
}

fn at(trajectory: &Trajectory, t: f64) -> Sample {
    let n = trajectory.n_joints();
    let mut sample = Sample {
        q: vec![f64::NAN; n],
        qd: vec![f64::NAN; n],
        qdd: vec![f64::NAN; n],
    };
    trajectory.eval(t, &mut sample.q, &mut sample.qd, &mut sample.qdd);
    sample
}

fn assert_close(actual: f64, expected: f64, tol: f64, what: &str) {
    assert!(
        (actual - expected).abs() <= tol,
        "{what}: got {actual:e}, expected {expected:e} (|diff| = {:e} > tol {tol:e})",
        (actual - expected).abs()
    );
}

fn error_text(result: Result<Trajectory, flexsweep::trajectory::TrajectoryError>) -> String {
    match result {
        Ok(_) => panic!("expected an error, got a trajectory"),
        Err(err) => err.to_string(),
    }
}

fn assert_contains(text: &str, parts: &[&str]) {
    for part in parts {
        assert!(text.contains(part), "`{text}` should contain `{part}`");
    }
}

/// Central differences of q and qd at `t` against qd and qdd, for every joint.
/// Truncation error is `delta^2 / 6 * |third derivative|`, round-off `eps |q| / delta`.
fn assert_derivatives_consistent(trajectory: &Trajectory, t: f64, delta: f64, tol: f64) {
    let before = at(trajectory, t - delta);
    let here = at(trajectory, t);
    let after = at(trajectory, t + delta);
    for j in 0..trajectory.n_joints() {
        let qd_numeric = (after.q[j] - before.q[j]) / (2.0 * delta);
        let qdd_numeric = (after.qd[j] - before.qd[j]) / (2.0 * delta);
        assert_close(
            qd_numeric,
            here.qd[j],
            tol,
            &format!("dq/dt, joint {}, t = {t}", j + 1),
        );
        assert_close(
            qdd_numeric,
            here.qdd[j],
            tol,
            &format!("dqd/dt, joint {}, t = {t}", j + 1),
        );
    }
}

fn temp_csv(name: &str, contents: &str) -> PathBuf {
    let path = std::env::temp_dir().join(format!(
        "flexsweep-trajectory-test-{}-{name}.csv",
        std::process::id()
    ));
    std::fs::write(&path, contents).expect("temp dir is writable");
    path
}

// ---------------------------------------------------------------------------------------------
// Trapezoid: derived quantities (paper eq. 1)

#[test]
fn vm_and_t_f_give_t_acc_of_the_paper() {
    // Paper: V_m = 1.5 pi and 1.1 pi rad/s, t_f = 0.6 s.
    for (vm, t_acc_exact_vm) in [(4.7124, 0.6 - 1.0 / 3.0), (3.4558, 0.6 - 0.5 / 1.1)] {
        let trajectory = Trajectory::trapezoidal(&Q_START, &Q_END, &vm_tf(vm, T_F)).unwrap();
        let joints = trajectory.trapezoid().unwrap();
        assert_eq!(joints.len(), 2);
        for joint in joints {
            // Against the formula with the rounded V_m, to rounding.
            assert_close(joint.t_acc, T_F - (PI / 2.0) / vm, 1e-14, "t_acc formula");
            // Against the unrounded paper V_m (1.5 pi, 1.1 pi): V_m is rounded to 5 digits,
            // which moves t_acc by |dq|/vm^2 * 5e-5 < 1e-5 s.
            assert_close(joint.t_acc, t_acc_exact_vm, 1e-5, "t_acc paper");
            assert_eq!(joint.vm, vm);
            assert_eq!(joint.t_f, T_F);
        }
        assert_eq!(trajectory.t_f(), T_F);
    }
    let trajectory = Trajectory::trapezoidal(&Q_START, &Q_END, &vm_tf(4.7124, T_F)).unwrap();
    assert_close(
        trajectory.trapezoid().unwrap()[0].t_acc,
        0.26667,
        5e-6,
        "paper t_acc 0.26667",
    );
}

#[test]
fn t_acc_and_t_f_give_vm() {
    let t_acc = 0.26667;
    let trajectory =
        Trajectory::trapezoidal(&Q_START, &Q_END, &tacc_tf(vec![t_acc], vec![T_F])).unwrap();
    for joint in trajectory.trapezoid().unwrap() {
        assert_close(joint.vm, (PI / 2.0) / (T_F - t_acc), 1e-13, "vm formula");
        // t_acc = 0.26667 is the paper's 4/15 s rounded; vm moves by |dq|/(t_f-t_a)^2 * 3.3e-6 < 1e-4.
        assert_close(joint.vm, 1.5 * PI, 1e-4, "vm paper 1.5 pi");
        assert_eq!(joint.t_acc, t_acc);
        assert_eq!(joint.t_f, T_F);
    }
}

#[test]
fn vm_and_t_acc_give_t_f() {
    let spec = TrapezoidSpec {
        vm: Some(vec![1.5 * PI]),
        t_acc: Some(vec![4.0 / 15.0]),
        t_f: None,
    };
    let trajectory = Trajectory::trapezoidal(&Q_START, &Q_END, &spec).unwrap();
    for joint in trajectory.trapezoid().unwrap() {
        // (pi/2) / (1.5 pi) + 4/15 = 1/3 + 4/15 = 0.6 s, to rounding.
        assert_close(joint.t_f, 0.6, 1e-14, "t_f");
        assert_eq!(joint.vm, 1.5 * PI);
    }
    assert_close(trajectory.t_f(), 0.6, 1e-14, "trajectory t_f");
}

// ---------------------------------------------------------------------------------------------
// Trapezoid: validity

#[test]
fn vm_below_range_names_joint_values_and_bounds() {
    // Joint 1 valid (4 rad/s is inside (2.618, 5.236]), joint 2 below the range.
    let spec = TrapezoidSpec {
        vm: Some(vec![4.0, 2.0]),
        t_acc: None,
        t_f: Some(vec![0.6]),
    };
    let text = error_text(Trajectory::trapezoidal(&Q_START, &Q_END, &spec));
    assert_eq!(
        text,
        "joint 2: vm = 2 rad/s is outside the valid range |dq|/t_f < vm <= 2|dq|/t_f \
         = (2.618, 5.236] rad/s (dq = 1.5708 rad, t_f = 0.6 s)"
    );
}

#[test]
fn vm_at_lower_bound_is_rejected_and_at_upper_bound_is_a_triangle() {
    let lower = (PI / 2.0) / T_F;
    let text = error_text(Trajectory::trapezoidal(
        &Q_START,
        &Q_END,
        &vm_tf(lower, T_F),
    ));
    assert_contains(&text, &["joint 1", "vm = 2.618 rad/s", "(2.618, 5.236]"]);

    let upper = 2.0 * (PI / 2.0) / T_F;
    let triangle = Trajectory::trapezoidal(&Q_START, &Q_END, &vm_tf(upper, T_F)).unwrap();
    let joint = triangle.trapezoid().unwrap()[0];
    assert_close(joint.t_acc, T_F / 2.0, 1e-15, "triangle t_acc");
    // Triangle: the peak velocity vm is reached at t_f / 2 and the end is still q_end.
    assert_close(
        at(&triangle, T_F / 2.0).qd[0],
        upper,
        1e-12,
        "peak velocity",
    );
    assert_close(at(&triangle, T_F).q[0], PI / 2.0, 1e-15, "q(t_f)");
    assert_eq!(triangle.kinks(), vec![0.0, 0.3, 0.6]);

    // The same triangle from t_acc = t_f / 2.
    let from_t_acc =
        Trajectory::trapezoidal(&Q_START, &Q_END, &tacc_tf(vec![0.3], vec![0.6])).unwrap();
    assert_close(
        from_t_acc.trapezoid().unwrap()[0].vm,
        upper,
        1e-14,
        "triangle vm",
    );

    let text = error_text(Trajectory::trapezoidal(&Q_START, &Q_END, &vm_tf(5.3, T_F)));
    assert_contains(
        &text,
        &[
            "joint 1",
            "vm = 5.3 rad/s",
            "(2.618, 5.236]",
            "dq = 1.5708 rad",
        ],
    );
}

#[test]
fn exactly_two_of_vm_t_acc_t_f() {
    let three = TrapezoidSpec {
        vm: Some(vec![4.7124]),
        t_acc: Some(vec![0.2]),
        t_f: Some(vec![0.6]),
    };
    let text = error_text(Trajectory::trapezoidal(&Q_START, &Q_END, &three));
    assert_contains(&text, &["exactly two", "3 given", "vm, t_acc, t_f"]);

    let one = TrapezoidSpec {
        t_f: Some(vec![0.6]),
        ..Default::default()
    };
    let text = error_text(Trajectory::trapezoidal(&Q_START, &Q_END, &one));
    assert_contains(&text, &["exactly two", "1 given: t_f"]);

    let text = error_text(Trajectory::trapezoidal(
        &Q_START,
        &Q_END,
        &TrapezoidSpec::default(),
    ));
    assert_contains(&text, &["0 given: none"]);
}

#[test]
fn mismatched_lengths_are_rejected() {
    let text = error_text(Trajectory::trapezoidal(
        &[0.0, 0.0],
        &[1.0, 1.0, 1.0],
        &vm_tf(4.0, 0.6),
    ));
    assert_contains(&text, &["q_start has 2 values", "q_end has 3"]);

    let spec = tacc_tf(vec![0.1, 0.2, 0.2], vec![0.6]);
    let text = error_text(Trajectory::trapezoidal(&Q_START, &Q_END, &spec));
    assert_contains(
        &text,
        &["t_acc has 3 values", "1 (shared by all joints) or 2"],
    );

    let text = error_text(Trajectory::quintic(&[0.0], &[1.0, 2.0], 1.0));
    assert_contains(&text, &["q_start has 1 values", "q_end has 2"]);

    let text = error_text(Trajectory::trapezoidal(&[], &[], &vm_tf(4.0, 0.6)));
    assert_contains(&text, &["at least one joint"]);
}

#[test]
fn signs_and_ramp_lengths_are_checked() {
    let cases: Vec<(TrapezoidSpec, Vec<&str>)> = vec![
        (vm_tf(4.0, 0.0), vec!["joint 1", "t_f = 0 s must be > 0"]),
        (
            vm_tf(4.0, -0.6),
            vec!["joint 1", "t_f = -0.6 s must be > 0"],
        ),
        (
            vm_tf(-4.0, 0.6),
            vec!["joint 1", "vm = -4 rad/s must be > 0"],
        ),
        (
            vm_tf(f64::NAN, 0.6),
            vec!["joint 1", "vm = NaN", "not a finite number"],
        ),
        (
            tacc_tf(vec![-0.1], vec![0.6]),
            vec!["t_acc = -0.1 s must be >= 0"],
        ),
        (
            tacc_tf(vec![0.4], vec![0.6]),
            vec!["t_acc = 0.4 s exceeds t_f/2 = 0.3 s (t_f = 0.6 s)"],
        ),
        (
            tacc_tf(vec![0.0], vec![0.6]),
            vec!["t_acc = 0 s", "infinite acceleration", "dq = 1.5708"],
        ),
        (
            TrapezoidSpec {
                vm: Some(vec![4.7124]),
                t_acc: Some(vec![0.4]),
                t_f: None,
            },
            // |dq| / vm = 1.5708 / 4.7124 = 0.33333 s.
            vec!["t_acc = 0.4 s", "|dq|/vm = 0.33333 s", "vm = 4.7124 rad/s"],
        ),
    ];
    for (spec, parts) in cases {
        let text = error_text(Trajectory::trapezoidal(&Q_START, &Q_END, &spec));
        assert_contains(&text, &parts);
    }
    let text = error_text(Trajectory::quintic(&Q_START, &Q_END, 0.0));
    assert_contains(&text, &["t_f = 0 s must be a finite number > 0"]);
}

// ---------------------------------------------------------------------------------------------
// Trapezoid: the profile

#[test]
fn trapezoid_ends_kinks_and_continuity() {
    let vm = 4.7124;
    let trajectory = Trajectory::trapezoidal(&Q_START, &Q_END, &vm_tf(vm, T_F)).unwrap();
    let t_acc = T_F - (PI / 2.0) / vm;
    let accel = vm / t_acc;

    assert_eq!(trajectory.n_joints(), 2);
    assert_eq!(trajectory.q_start(), &Q_START);
    assert_eq!(trajectory.q_end(), &Q_END);
    // Written from the end, q(t_f) is q_end exactly.
    assert_eq!(at(&trajectory, T_F).q, Q_END.to_vec());
    assert_eq!(at(&trajectory, 0.0).q, Q_START.to_vec());

    let kinks = trajectory.kinks();
    assert_eq!(kinks.len(), 4);
    for (kink, expected) in kinks.iter().zip([0.0, t_acc, T_F - t_acc, T_F]) {
        assert_close(*kink, expected, 1e-15, "kink");
    }

    // Expected qdd jumps (left limit - right limit) at 0, t_a, t_f - t_a, t_f.
    let jumps = [-accel, accel, accel, -accel];
    for (&kink, jump) in kinks.iter().zip(jumps) {
        let left = at_side(&trajectory, kink, Side::Before);
        let right = at_side(&trajectory, kink, Side::After);
        for j in 0..2 {
            assert_close(left.q[j], right.q[j], 1e-14, "q continuous at kink");
            assert_close(left.qd[j], right.qd[j], 1e-13, "qd continuous at kink");
            assert_close(left.qdd[j] - right.qdd[j], jump, 1e-11, "qdd jump vm/t_a");
        }
        // The one-sided values are the limits: 1e-9 s away, q moves by < vm * 1e-9 and
        // qd by accel * 1e-9 < 2e-8.
        let just_before = at(&trajectory, kink - 1e-9);
        let just_after = at(&trajectory, kink + 1e-9);
        assert_close(just_before.q[0], left.q[0], 1e-8, "left limit q");
        assert_close(just_before.qd[0], left.qd[0], 2e-8, "left limit qd");
        assert_eq!(just_before.qdd[0], left.qdd[0]);
        assert_close(just_after.qd[0], right.qd[0], 2e-8, "right limit qd");
        assert_eq!(just_after.qdd[0], right.qdd[0]);
    }
    // eval is the limit from later times.
    assert_eq!(at(&trajectory, t_acc).qdd[0], 0.0);
    assert_eq!(at_side(&trajectory, t_acc, Side::Before).qdd[0], accel);

    // Piecewise closed forms: ramp, cruise, ramp.
    let t = 0.1;
    assert_close(
        at(&trajectory, t).q[0],
        accel * t * t / 2.0,
        1e-14,
        "ramp q",
    );
    let t = 0.3;
    assert_close(
        at(&trajectory, t).q[0],
        vm * (t - t_acc / 2.0),
        1e-14,
        "cruise q",
    );
    assert_eq!(at(&trajectory, t).qd[0], vm);
    let t = 0.5;
    assert_close(
        at(&trajectory, t).q[0],
        PI / 2.0 - accel * (T_F - t).powi(2) / 2.0,
        1e-14,
        "deceleration q",
    );

    // Outside [0, t_f]: at rest at the end points.
    let early = at(&trajectory, -0.5);
    assert_eq!((early.q[0], early.qd[0], early.qdd[0]), (0.0, 0.0, 0.0));
    let late = at(&trajectory, 2.0);
    assert_eq!((late.q[1], late.qd[1], late.qdd[1]), (PI / 2.0, 0.0, 0.0));
}

#[test]
fn trapezoid_derivatives_match_central_differences() {
    let trajectory = Trajectory::trapezoidal(&Q_START, &[PI / 2.0, -1.0], &vm_tf(3.4558, T_F));
    // vm = 3.4558 is valid for |dq| = pi/2 but for |dq| = 1 the range is (1.667, 3.333]: use
    // per-joint t_acc instead, with the same shared t_f.
    assert!(trajectory.is_err());
    let trajectory = Trajectory::trapezoidal(
        &Q_START,
        &[PI / 2.0, -1.0],
        &tacc_tf(vec![0.15, 0.2], vec![T_F]),
    )
    .unwrap();
    let kinks = trajectory.kinks();
    let delta = 1e-5;
    let mut t = -0.05;
    while t < 0.7 {
        if kinks.iter().all(|kink| (t - kink).abs() > 2.0 * delta) {
            // Each piece is a quadratic: no truncation error, round-off ~ 1e-16 * 1.6 / 1e-5.
            assert_derivatives_consistent(&trajectory, t, delta, 1e-9);
        }
        t += 0.0037;
    }
}

#[test]
fn negative_motion_runs_backwards() {
    let trajectory = Trajectory::trapezoidal(&[1.0], &[-0.5], &vm_tf(3.0, 0.6)).unwrap();
    // |dq| = 1.5: t_acc = 0.6 - 1.5 / 3 = 0.1, accel = 30 rad/s^2.
    let joint = trajectory.trapezoid().unwrap()[0];
    assert_close(joint.t_acc, 0.1, 1e-15, "t_acc");
    let ramp = at(&trajectory, 0.05);
    assert_close(ramp.q[0], 1.0 - 30.0 * 0.05 * 0.05 / 2.0, 1e-14, "ramp q");
    assert_close(ramp.qd[0], -30.0 * 0.05, 1e-13, "ramp qd");
    assert_close(ramp.qdd[0], -30.0, 1e-12, "ramp qdd");
    assert_eq!(at(&trajectory, 0.3).qd[0], -3.0);
    assert_close(
        at(&trajectory, 0.55).qdd[0],
        30.0,
        1e-12,
        "deceleration qdd",
    );
    assert_eq!(at(&trajectory, 0.6).q[0], -0.5);
}

#[test]
fn per_joint_t_acc_with_shared_t_f() {
    let q_end = [PI / 2.0, PI / 4.0];
    let trajectory =
        Trajectory::trapezoidal(&Q_START, &q_end, &tacc_tf(vec![0.2, 0.1], vec![T_F])).unwrap();
    let joints = trajectory.trapezoid().unwrap();
    // vm_j = |dq_j| / (t_f - t_acc_j), to the rounding of t_f - t_acc.
    let expected_joints = [(PI / 2.0 / 0.4, 0.2), (PI / 4.0 / 0.5, 0.1)];
    for (joint, (vm, t_acc)) in joints.iter().zip(expected_joints) {
        assert_close(joint.vm, vm, 1e-14, "per-joint vm");
        assert_eq!((joint.t_acc, joint.t_f), (t_acc, T_F));
    }
    let expected = [0.0, 0.1, 0.2, 0.4, 0.5, 0.6];
    let kinks = trajectory.kinks();
    assert_eq!(kinks.len(), expected.len(), "{kinks:?}");
    for (kink, expected) in kinks.iter().zip(expected) {
        assert_close(*kink, expected, 1e-15, "kink");
    }
    assert_eq!(at(&trajectory, T_F).q, q_end.to_vec());
    // Cruise of joint 2 at t = 0.3: q = vm (t - t_a / 2).
    assert_close(
        at(&trajectory, 0.3).q[1],
        (PI / 4.0) / 0.5 * 0.25,
        1e-14,
        "joint 2 cruise",
    );
}

#[test]
fn per_joint_t_f_takes_the_longest_and_holds_the_shorter() {
    // vm = 3 rad/s lies in (2.618, 5.236] for joint 1 and in (1.963, 3.927] for joint 2.
    let spec = TrapezoidSpec {
        vm: Some(vec![3.0]),
        t_acc: None,
        t_f: Some(vec![0.6, 0.4]),
    };
    let q_end = [PI / 2.0, PI / 4.0];
    let trajectory = Trajectory::trapezoidal(&Q_START, &q_end, &spec).unwrap();
    assert_eq!(trajectory.t_f(), 0.6);
    let joint_2 = trajectory.trapezoid().unwrap()[1];
    assert_close(
        joint_2.t_acc,
        0.4 - (PI / 4.0) / 3.0,
        1e-15,
        "joint 2 t_acc",
    );
    let held = at(&trajectory, 0.5);
    assert_eq!((held.q[1], held.qd[1], held.qdd[1]), (PI / 4.0, 0.0, 0.0));
    assert!(held.qd[0] > 0.0, "joint 1 still moves at 0.5 s");
    assert!(trajectory.kinks().contains(&0.4));
}

#[test]
fn a_joint_that_does_not_move_stays_at_rest() {
    let trajectory =
        Trajectory::trapezoidal(&[0.0, 0.3], &[PI / 2.0, 0.3], &vm_tf(4.7124, T_F)).unwrap();
    let joints = trajectory.trapezoid().unwrap();
    // At rest: vm = 0, the rest borrowed from the moving joint.
    assert_eq!(
        joints[1],
        JointTrapezoid {
            vm: 0.0,
            t_acc: joints[0].t_acc,
            t_f: T_F
        }
    );
    for k in 0..=70 {
        let sample = at(&trajectory, k as f64 * 0.01 - 0.05);
        assert_eq!((sample.q[1], sample.qd[1], sample.qdd[1]), (0.3, 0.0, 0.0));
    }
    // Only joint 1 contributes kinks.
    assert_eq!(trajectory.kinks().len(), 4);
}

// ---------------------------------------------------------------------------------------------
// Quintic

#[test]
fn quintic_textbook_values() {
    let q_end = [PI / 2.0, -1.0];
    let trajectory = Trajectory::quintic(&Q_START, &q_end, T_F).unwrap();
    assert!(trajectory.trapezoid().is_none());
    assert_eq!(trajectory.t_f(), T_F);
    assert_eq!(trajectory.kinks(), vec![0.0, T_F]);

    let middle = at(&trajectory, T_F / 2.0);
    for j in 0..2 {
        let dq = q_end[j] - Q_START[j];
        // Symmetric profile: midpoint at half time, peak velocity 15/8 |dq| / t_f there.
        assert_close(
            middle.q[j],
            (Q_START[j] + q_end[j]) / 2.0,
            1e-15,
            "midpoint",
        );
        assert_close(middle.qd[j], 15.0 / 8.0 * dq / T_F, 1e-13, "peak velocity");
        assert_close(middle.qdd[j], 0.0, 1e-12, "zero acceleration at the peak");
        for t in [0.0, T_F] {
            let end = at(&trajectory, t);
            assert_eq!(end.qd[j], 0.0);
            assert_eq!(end.qdd[j], 0.0);
        }
    }
    assert_eq!(at(&trajectory, T_F).q, q_end.to_vec());
    assert_eq!(at(&trajectory, -1.0).q, Q_START.to_vec());
    assert_eq!(at(&trajectory, 5.0).q, q_end.to_vec());
    // Closed form at t = 0.15 s: s = 1/4, 10/64 - 15/256 + 6/1024 = 0.103515625.
    assert_close(
        at(&trajectory, 0.15).q[0],
        PI / 2.0 * 0.103515625,
        1e-15,
        "q(t_f/4)",
    );
}

#[test]
fn quintic_derivatives_match_central_differences() {
    let trajectory = Trajectory::quintic(&Q_START, &[PI / 2.0, -1.0], T_F).unwrap();
    // |q'''| <= 60 |dq| / t_f^3 = 436 rad/s^3; with delta = 1e-6 truncation < 1e-9,
    // round-off < 1e-16 * 1.6 / 1e-6 ~ 2e-10 for q, 2e-9 for qd.
    let mut t = 0.001;
    while t < T_F {
        assert_derivatives_consistent(&trajectory, t, 1e-6, 1e-7);
        t += 0.013;
    }
}

// ---------------------------------------------------------------------------------------------
// Tables

/// Joint 1: sin(t); joint 2: 0.5 cos(2 t) + 1. Derivatives known in closed form.
fn exact(t: f64) -> [[f64; 3]; 2] {
    [
        [t.sin(), t.cos(), -t.sin()],
        [
            0.5 * (2.0 * t).cos() + 1.0,
            -(2.0 * t).sin(),
            -2.0 * (2.0 * t).cos(),
        ],
    ]
}

#[derive(Clone, Copy)]
enum Columns {
    Q,
    QQd,
    QQdQdd,
}

fn sampled_times(t_end: f64, h: f64) -> Vec<f64> {
    let n = (t_end / h).round() as usize;
    (0..=n).map(|k| k as f64 * h).collect()
}

/// A CSV of `exact` at `times`, with columns in a shuffled order, padding and a comment line.
fn table_csv(times: &[f64], columns: Columns) -> String {
    let (header, kinds) = match columns {
        Columns::Q => (" q_2 , t, q_1", 1),
        Columns::QQd => ("t,q_1,q_2,qd_2 , qd_1", 2),
        Columns::QQdQdd => ("t,q_1,q_2,qd_1,qd_2,qdd_1,qdd_2", 3),
    };
    let mut csv = format!("# sampled from sin(t) and 0.5 cos(2t) + 1\n{header}\n");
    for &t in times {
        let e = exact(t);
        let row = match kinds {
            1 => format!(" {:?} , {t:?},{:?}", e[1][0], e[0][0]),
            2 => format!(
                "{t:?},{:?},{:?},{:?}, {:?}",
                e[0][0], e[1][0], e[1][1], e[0][1]
            ),
            _ => format!(
                "{t:?},{:?},{:?},{:?},{:?},{:?},{:?}",
                e[0][0], e[1][0], e[0][1], e[1][1], e[0][2], e[1][2]
            ),
        };
        csv.push_str(&row);
        csv.push('\n');
    }
    csv
}

fn table_vectors(times: &[f64], columns: Columns) -> Trajectory {
    let column = |j: usize, d: usize| times.iter().map(|&t| exact(t)[j][d]).collect::<Vec<_>>();
    let q = vec![column(0, 0), column(1, 0)];
    let qd = Some(vec![column(0, 1), column(1, 1)]);
    let qdd = Some(vec![column(0, 2), column(1, 2)]);
    match columns {
        Columns::Q => Trajectory::from_table(times.to_vec(), q, None, None),
        Columns::QQd => Trajectory::from_table(times.to_vec(), q, qd, None),
        Columns::QQdQdd => Trajectory::from_table(times.to_vec(), q, qd, qdd),
    }
    .unwrap()
}

/// Largest |interpolant - exact| of q, qd, qdd over a fine grid of [t_lo, t_hi].
fn max_errors(trajectory: &Trajectory, t_lo: f64, t_hi: f64) -> [f64; 3] {
    let mut worst = [0.0_f64; 3];
    let n = 4000;
    for k in 0..=n {
        let t = t_lo + (t_hi - t_lo) * k as f64 / n as f64;
        // At the last sample the limit from inside the table, not the hold after it.
        let side = if k == n { Side::Before } else { Side::After };
        let sample = at_side(trajectory, t, side);
        for (j, e) in exact(t).iter().enumerate() {
            worst[0] = worst[0].max((sample.q[j] - e[0]).abs());
            worst[1] = worst[1].max((sample.qd[j] - e[1]).abs());
            worst[2] = worst[2].max((sample.qdd[j] - e[2]).abs());
        }
    }
    worst
}

fn assert_table_basics(trajectory: &Trajectory, times: &[f64]) {
    let t_last = *times.last().unwrap();
    assert_eq!(trajectory.n_joints(), 2);
    assert_eq!(trajectory.t_f(), t_last);
    assert_eq!(trajectory.kinks(), times.to_vec());
    assert_eq!(trajectory.q_start(), &[exact(0.0)[0][0], exact(0.0)[1][0]]);
    assert_eq!(
        trajectory.q_end(),
        &[exact(t_last)[0][0], exact(t_last)[1][0]]
    );
    assert!(trajectory.trapezoid().is_none());
    // The interpolant passes through every sample (to the rounding of a polynomial evaluation).
    for &t in times {
        let sample = at_side(trajectory, t, Side::Before);
        for j in 0..2 {
            assert_close(sample.q[j], exact(t)[j][0], 1e-14, "q at sample");
        }
    }
    let early = at(trajectory, -0.3);
    assert_eq!(early.q, trajectory.q_start().to_vec());
    assert_eq!((early.qd, early.qdd), (vec![0.0; 2], vec![0.0; 2]));
    let late = at(trajectory, t_last + 0.3);
    assert_eq!(late.q, trajectory.q_end().to_vec());
    assert_eq!((late.qd, late.qdd), (vec![0.0; 2], vec![0.0; 2]));
}

/// Interpolant derivatives are exact derivatives of one another inside each interval.
fn assert_table_derivatives_consistent(trajectory: &Trajectory, times: &[f64]) {
    for w in times.windows(2).step_by(3) {
        let h = w[1] - w[0];
        for fraction in [0.25, 0.5, 0.8] {
            // Third derivative of the interpolant is O(|f'''|) = O(8): truncation
            // 1e-10 / 6 * 8, round-off 1e-16 * 1.5 / 1e-5.
            assert_derivatives_consistent(trajectory, w[0] + fraction * h, 1e-5, 1e-8);
        }
    }
}

#[test]
fn table_natural_spline_through_q() {
    let times = sampled_times(2.0, 0.01);
    let path = temp_csv("spline", &table_csv(&times, Columns::Q));
    let trajectory = Trajectory::from_table_csv(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_table_basics(&trajectory, &times);
    assert_table_derivatives_consistent(&trajectory, &times);

    // Interior, away from the natural end conditions (which differ from the true qdd ends and
    // whose effect decays by 2 - sqrt(3) per sample): spline error 5/384 h^4 max|f''''| = 2.1e-9
    // in q (|f''''| <= 16 for cos 2t), h^3 / 24 * 16 = 6.7e-7 in qd, 3/8 h^2 * 16 = 6e-4 in qdd
    // (Hall and Meyer's constants).
    let [q_err, qd_err, qdd_err] = max_errors(&trajectory, 0.2, 1.8);
    assert!(q_err < 2.1e-9, "q error {q_err:e}");
    assert!(qd_err < 6.7e-7, "qd error {qd_err:e}");
    assert!(qdd_err < 6e-4, "qdd error {qdd_err:e}");
    // Whole range, end effects included: next to an end the error vanishes at both samples and
    // its second derivative is at most the end mismatch |qdd| = 2 rad/s^2 of cos 2t at t = 0,
    // so it is below 2 h^2 / 8 = 2.5e-5.
    let [q_err, _, _] = max_errors(&trajectory, 0.0, 2.0);
    assert!(q_err < 2.5e-5, "q error with ends {q_err:e}");

    // Natural ends: zero second derivative at the first and last sample.
    assert_close(
        at_side(&trajectory, 0.0, Side::After).qdd[1],
        0.0,
        1e-10,
        "natural start",
    );
    assert_close(
        at_side(&trajectory, 2.0, Side::Before).qdd[1],
        0.0,
        1e-10,
        "natural end",
    );
    // qdd is continuous at the samples.
    for &t in &times[1..times.len() - 1] {
        let left = at_side(&trajectory, t, Side::Before);
        let right = at_side(&trajectory, t, Side::After);
        for j in 0..2 {
            assert_close(left.qd[j], right.qd[j], 1e-12, "spline qd continuous");
            assert_close(left.qdd[j], right.qdd[j], 1e-9, "spline qdd continuous");
        }
    }

    // Same samples as vectors: the same interpolant, bit for bit ({:?} round-trips f64).
    let from_vectors = table_vectors(&times, Columns::Q);
    for t in [0.0, 0.123, 1.0, 1.999, 2.0] {
        let a = at(&trajectory, t);
        let b = at(&from_vectors, t);
        assert_eq!((a.q, a.qd, a.qdd), (b.q, b.qd, b.qdd));
    }
}

#[test]
fn natural_spline_of_two_samples_is_the_straight_line() {
    let trajectory =
        Trajectory::from_table(vec![0.0, 2.0], vec![vec![1.0, 2.0]], None, None).unwrap();
    let sample = at(&trajectory, 0.5);
    assert_close(sample.q[0], 1.25, 1e-15, "line q");
    assert_close(sample.qd[0], 0.5, 1e-15, "line qd");
    assert_close(sample.qdd[0], 0.0, 1e-15, "line qdd");
}

#[test]
fn table_cubic_hermite_through_q_and_qd() {
    let times = sampled_times(2.0, 0.05);
    let path = temp_csv("hermite3", &table_csv(&times, Columns::QQd));
    let trajectory = Trajectory::from_table_csv(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_table_basics(&trajectory, &times);
    assert_table_derivatives_consistent(&trajectory, &times);

    // Cubic Hermite error bounds with max|f''''| = 16: h^4/384 * 16 = 2.6e-7 (q),
    // sqrt(3)/216 h^3 * 16 = 1.6e-5 (qd), h^2/12 * 16 = 3.3e-3 (qdd).
    let [q_err, qd_err, qdd_err] = max_errors(&trajectory, 0.0, 2.0);
    assert!(q_err < 2.6e-7, "q error {q_err:e}");
    assert!(qd_err < 1.6e-5, "qd error {qd_err:e}");
    assert!(qdd_err < 3.3e-3, "qdd error {qdd_err:e}");

    // qd matches the samples from both sides; qdd jumps there, and the sides see each piece.
    for &t in &times[1..times.len() - 1] {
        let left = at_side(&trajectory, t, Side::Before);
        let right = at_side(&trajectory, t, Side::After);
        assert_close(left.qd[0], t.cos(), 1e-12, "qd sample, left");
        assert_close(right.qd[0], t.cos(), 1e-12, "qd sample, right");
        let just_before = at(&trajectory, t - 1e-10);
        assert_close(just_before.qdd[0], left.qdd[0], 1e-6, "left limit qdd");
    }
}

#[test]
fn table_quintic_hermite_through_q_qd_qdd() {
    let times = sampled_times(2.0, 0.1);
    let path = temp_csv("hermite5", &table_csv(&times, Columns::QQdQdd));
    let trajectory = Trajectory::from_table_csv(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_table_basics(&trajectory, &times);
    assert_table_derivatives_consistent(&trajectory, &times);

    // Quintic Hermite error f^(6) / 6! * s^3 (h - s)^3 with max|f^(6)| = 64 (cos 2t):
    // q <= 64/720 * h^6 / 64 = 1.4e-9; its leading-term derivatives, with
    // max|d/ds s^3 (h-s)^3| = 0.0537 h^5 and max|d2/ds2| = 0.375 h^4, give
    // qd <= 4.8e-8 and qdd <= 3.4e-6.
    let [q_err, qd_err, qdd_err] = max_errors(&trajectory, 0.0, 2.0);
    assert!(q_err < 1.4e-9, "q error {q_err:e}");
    assert!(qd_err < 4.8e-8, "qd error {qd_err:e}");
    assert!(qdd_err < 3.4e-6, "qdd error {qdd_err:e}");

    // qdd matches the samples from both sides: the quintic Hermite has a continuous qdd.
    for &t in &times[1..times.len() - 1] {
        for side in [Side::Before, Side::After] {
            let sample = at_side(&trajectory, t, side);
            assert_close(sample.qd[1], -(2.0 * t).sin(), 1e-12, "qd sample");
            assert_close(sample.qdd[1], -2.0 * (2.0 * t).cos(), 1e-10, "qdd sample");
        }
    }

    let from_vectors = table_vectors(&times, Columns::QQdQdd);
    let (a, b) = (at(&trajectory, 0.77), at(&from_vectors, 0.77));
    assert_eq!((a.q, a.qd, a.qdd), (b.q, b.qd, b.qdd));
}

#[test]
fn table_starting_after_zero_holds_until_its_first_time() {
    let trajectory = Trajectory::from_table(
        vec![0.5, 1.0, 1.5],
        vec![vec![0.0, 0.5, 2.0]],
        Some(vec![vec![0.0, 2.0, 0.0]]),
        None,
    )
    .unwrap();
    assert_eq!(trajectory.t_f(), 1.5);
    assert_eq!(trajectory.kinks(), vec![0.5, 1.0, 1.5]);
    let held = at(&trajectory, 0.2);
    assert_eq!((held.q[0], held.qd[0], held.qdd[0]), (0.0, 0.0, 0.0));
    // Hermite cubic on [0.5, 1]: q = 0.5 s^2 ... with s = (t - 0.5) / 0.5:
    // q(0) = 0, q'(0) = 0, q(h) = 0.5, q'(h) = 2 gives c2 = (3*0.5 - 2*0.5)/0.25 = 2, c3 = 0.
    assert_close(
        at(&trajectory, 0.75).q[0],
        2.0 * 0.25 * 0.25,
        1e-15,
        "hermite q",
    );
}

#[test]
fn table_errors_name_the_problem() {
    let missing = std::env::temp_dir().join("flexsweep-trajectory-test-does-not-exist.csv");
    let text = error_text(Trajectory::from_table_csv(&missing));
    assert_contains(&text, &["cannot open", &missing.display().to_string()]);

    let header_cases = [
        ("header-no-t", "q_1\n0\n1\n", "no column `t`"),
        (
            "header-time",
            "time,q_1\n0,0\n1,1\n",
            "unknown column `time` (did you mean `t`?)",
        ),
        ("header-gap", "t,q_1,q_3\n0,0,0\n1,1,1\n", "q_2 is missing"),
        (
            "header-partial-qd",
            "t,q_1,q_2,qd_1\n0,0,0,0\n1,1,1,1\n",
            "qd_2 is missing",
        ),
        (
            "header-typo",
            "t,q1\n0,0\n1,1\n",
            "unknown column `q1` (did you mean `q_1`?)",
        ),
        (
            "header-typo-qd",
            "t,q_1,qd1\n0,0,0\n1,1,1\n",
            "did you mean `qd_1`?",
        ),
        (
            "header-qdd-only",
            "t,q_1,qdd_1\n0,0,0\n1,1,1\n",
            "qdd columns need qd columns too",
        ),
        (
            "header-extra-qd",
            "t,q_1,qd_1,qd_2\n0,0,0,0\n1,1,1,1\n",
            "qd_2 has no matching q_2",
        ),
        (
            "header-duplicate",
            "t,q_1,q_1\n0,0,0\n1,1,1\n",
            "column `q_1` appears twice",
        ),
        ("header-no-q", "t\n0\n1\n", "no joint columns"),
    ];
    for (name, contents, expected) in header_cases {
        let path = temp_csv(name, contents);
        let text = error_text(Trajectory::from_table_csv(&path));
        std::fs::remove_file(&path).ok();
        assert_contains(
            &text,
            &[&path.display().to_string(), "bad header", expected],
        );
    }

    let row_cases = [
        (
            "not-a-number",
            "t,q_1\n0,0\n0.1, abc\n",
            vec!["line 3 (data row 2)", "column q_1", "`abc` is not a number"],
        ),
        (
            "not-increasing",
            "t,q_1\n0,0\n0.1,1\n0.1,2\n",
            vec![
                "line 4 (data row 3)",
                "t = 0.1 s does not exceed the previous time 0.1 s",
            ],
        ),
        (
            "non-finite",
            "t,q_1\n0,0\n1,nan\n",
            vec!["line 3", "column q_1", "not a finite number"],
        ),
        (
            "negative-start",
            "t,q_1\n-1,0\n1,1\n",
            vec!["line 2", "t = -1 s is negative"],
        ),
        (
            "too-short",
            "t,q_1\n0,0\n",
            vec!["at least 2 samples, got 1"],
        ),
        ("ragged", "t,q_1\n0,0\n1\n", vec!["line 3"]),
    ];
    for (name, contents, expected) in row_cases {
        let path = temp_csv(name, contents);
        let text = error_text(Trajectory::from_table_csv(&path));
        std::fs::remove_file(&path).ok();
        assert_contains(&text, &[&path.display().to_string()]);
        assert_contains(&text, &expected);
    }

    let text = error_text(Trajectory::from_table(
        vec![0.0, 1.0, 2.0],
        vec![vec![0.0, 1.0]],
        None,
        None,
    ));
    assert_contains(&text, &["q[0] (joint 1) has 2 samples but t has 3"]);
    let text = error_text(Trajectory::from_table(
        vec![0.0, 2.0, 1.0],
        vec![vec![0.0, 1.0, 2.0]],
        None,
        None,
    ));
    assert_contains(
        &text,
        &[
            "table sample 2",
            "t = 1 s does not exceed the previous time 2 s",
        ],
    );
    let text = error_text(Trajectory::from_table(
        vec![0.0, 1.0],
        vec![vec![0.0, 1.0]],
        None,
        Some(vec![vec![0.0, 0.0]]),
    ));
    assert_contains(&text, &["qdd is given without qd"]);
}

#[test]
fn a_table_says_how_it_starts() {
    use flexsweep::trajectory::{sig, TableStart};
    // The natural spline through q = (0, 1, 4) at t = (0.5, 1.5, 2.5), by hand: slopes 1 and 3,
    // second derivatives m = (0, 6 (3 - 1) / (2 (1 + 1)), 0) = (0, 3, 0), so it starts with the
    // slope 1 - h (2 m_0 + m_1) / 6 = 0.5.
    let t =
        Trajectory::from_table(vec![0.5, 1.5, 2.5], vec![vec![0.0, 1.0, 4.0]], None, None).unwrap();
    let start = t.table_start().unwrap();
    assert_eq!(start.t_0, 0.5);
    assert!(!start.qd_given);
    assert_close(start.qd[0], 0.5, 1e-15, "spline slope at t_0");
    // Just after t_0 the reference moves at that slope, just before it holds still.
    assert_close(
        at_side(&t, 0.5, Side::After).qd[0],
        0.5,
        1e-15,
        "qd after t_0",
    );
    assert_eq!(at_side(&t, 0.5, Side::Before).qd[0], 0.0);
    // Largest distance from the first sample (4 rad) over the duration (2 s).
    assert_eq!(start.mean_speed, vec![2.0]);

    // With qd given, its first row is the start.
    let t = Trajectory::from_table(
        vec![0.0, 1.0],
        vec![vec![0.0, 1.0], vec![0.0, -1.0]],
        Some(vec![vec![0.0, 0.0], vec![-0.25, 0.0]]),
        None,
    )
    .unwrap();
    assert_eq!(
        t.table_start(),
        Some(TableStart {
            t_0: 0.0,
            qd: vec![0.0, -0.25],
            qd_given: true,
            mean_speed: vec![1.0, 1.0],
        })
    );
    // The closed-form profiles start at rest: nothing to say.
    let quintic = Trajectory::quintic(&Q_START, &Q_END, T_F).unwrap();
    assert_eq!(quintic.table_start(), None);

    // Masses and speeds in messages: five significant digits, no rounding noise.
    assert_eq!(sig(0.4999968000000001).to_string(), "0.5");
    assert_eq!(sig(15.432 * 0.0324).to_string(), "0.5");
    assert_eq!(sig(7.2222222).to_string(), "7.2222");
    assert_eq!(sig(1.25e-7).to_string(), "1.25e-7");
}
