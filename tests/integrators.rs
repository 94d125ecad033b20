//! Integrators against analytic solutions. Every assertion compares with a closed form, and its tolerance is written
//! at the assertion together with where it comes from.

use flexsweep::integrate::{
    dopri5_tableau, integrate, rk4_step_count, Control, IntegrateError, Method, OdeSystem,
    RhsError, Stats,
};

const TAU: f64 = std::f64::consts::TAU;

fn rk4(dt: f64) -> Method {
    Method::Rk4 { dt }
}

fn dp(rtol: f64) -> Method {
    Method::DormandPrince {
        rtol,
        atol: rtol,
        h_max: None,
    }
}

/// Run to t_end without an observer; returns the final state.
fn run<S: OdeSystem>(
    method: &Method,
    sys: &mut S,
    t0: f64,
    t_end: f64,
    y0: &[f64],
    stops: &[f64],
) -> (Vec<f64>, Stats) {
    let mut y = y0.to_vec();
    let stats = integrate(
        method,
        sys,
        t0,
        t_end,
        &mut y,
        stops,
        10_000_000,
        |_, _, _| Control::Continue,
    )
    .expect("integration should succeed");
    (y, stats)
}

/// Every observer call: (t, at_stop).
fn observed<S: OdeSystem>(
    method: &Method,
    sys: &mut S,
    t0: f64,
    t_end: f64,
    y0: &[f64],
    stops: &[f64],
) -> (Vec<(f64, bool)>, Stats) {
    let mut y = y0.to_vec();
    let mut calls = Vec::new();
    let stats = integrate(
        method,
        sys,
        t0,
        t_end,
        &mut y,
        stops,
        10_000_000,
        |t, _, s| {
            calls.push((t, s));
            Control::Continue
        },
    )
    .expect("integration should succeed");
    (calls, stats)
}

/// x'' = -w^2 x as (x, v).
struct Oscillator {
    w: f64,
}

impl OdeSystem for Oscillator {
    fn dim(&self) -> usize {
        2
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError> {
        dydt[0] = y[1];
        dydt[1] = -self.w * self.w * y[0];
        Ok(())
    }
}

/// Max-norm error against x = cos(wt), v = -w sin(wt) from (1, 0).
fn osc_error(w: f64, t: f64, y: &[f64]) -> f64 {
    let (x, v) = ((w * t).cos(), -w * (w * t).sin());
    (y[0] - x).abs().max((y[1] - v).abs())
}

/// y' = lambda y.
struct Linear {
    lambda: f64,
}

impl OdeSystem for Linear {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError> {
        dydt[0] = self.lambda * y[0];
        Ok(())
    }
}

/// y' = H(t - 0.3), written right-continuously as a piecewise profile would be.
struct Step;

impl OdeSystem for Step {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&mut self, t: f64, _y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError> {
        dydt[0] = if t < 0.3 { 0.0 } else { 1.0 };
        Ok(())
    }
}

/// y' = y^2, y(0) = 1: y = 1/(1 - t), blows up at t = 1.
struct BlowUp;

impl OdeSystem for BlowUp {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError> {
        dydt[0] = y[0] * y[0];
        Ok(())
    }
}

/// y' = cos t, but the rhs refuses to evaluate past t = 0.5.
struct FailsAfter {
    t_fail: f64,
}

impl OdeSystem for FailsAfter {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&mut self, t: f64, _y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError> {
        if t > self.t_fail {
            return Err(RhsError("singular mass matrix".into()));
        }
        dydt[0] = t.cos();
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------------------------------
// Tableau

#[test]
fn dopri5_tableau_is_consistent() {
    use dopri5_tableau::{A, B4, B5, C, E};
    // Row sums of A are the nodes (to rounding of ~7 fractions, < 1e-14).
    for (i, row) in A.iter().enumerate() {
        let s: f64 = row.iter().sum();
        assert!((s - C[i]).abs() < 1e-14, "row {i}: sum {s} != c {}", C[i]);
        // Explicit: strictly lower triangular.
        assert!(row[i..].iter().all(|&a| a == 0.0), "row {i} not explicit");
    }
    // FSAL: the last row is the 5th-order weights, and the last node is 1.
    assert_eq!(A[6], B5);
    assert_eq!(C[6], 1.0);
    // E = B5 - B4 (E is written as exact fractions; agreement to rounding).
    for i in 0..7 {
        assert!((E[i] - (B5[i] - B4[i])).abs() < 1e-15, "E[{i}]");
    }
    // Quadrature order conditions sum b_i c_i^k = 1/(k+1): k < 5 for B5, k < 4 for B4.
    for (b, order) in [(B5, 5), (B4, 4)] {
        for k in 0..order {
            let s: f64 = (0..7).map(|i| b[i] * C[i].powi(k)).sum();
            assert!(
                (s - 1.0 / (k + 1) as f64).abs() < 1e-14,
                "order {order}, k = {k}: {s}"
            );
        }
    }
    // Two of the tree conditions of order 3 and 4, for both weight sets: sum b_i a_ij c_j = 1/6,
    // sum b_i c_i a_ij c_j = 1/8.
    for b in [B5, B4] {
        let mut s3 = 0.0;
        let mut s4 = 0.0;
        for i in 0..7 {
            for j in 0..7 {
                s3 += b[i] * A[i][j] * C[j];
                s4 += b[i] * C[i] * A[i][j] * C[j];
            }
        }
        assert!((s3 - 1.0 / 6.0).abs() < 1e-14, "{s3}");
        assert!((s4 - 1.0 / 8.0).abs() < 1e-14, "{s4}");
    }
}

// ---------------------------------------------------------------------------------------------------------------------
// Harmonic oscillator

#[test]
fn rk4_oscillator_error_is_fourth_order() {
    let w = 1.0;
    let t_end = 10.0;
    let errors: Vec<f64> = [0.1, 0.05, 0.025]
        .iter()
        .map(|&dt| {
            let (y, stats) = run(
                &rk4(dt),
                &mut Oscillator { w },
                0.0,
                t_end,
                &[1.0, 0.0],
                &[],
            );
            assert_eq!(stats.steps, (t_end / dt).round() as usize);
            osc_error(w, t_end, &y)
        })
        .collect();
    eprintln!("RK4 oscillator errors at T=10: {errors:?}");
    // Leading phase error of RK4 on the oscillator: T w^5 dt^4 / 120 (8.3e-6 at dt = 0.1). Within a factor 2 of it.
    let predicted = t_end * 0.1f64.powi(4) / 120.0;
    assert!(errors[0] > 0.5 * predicted && errors[0] < 2.0 * predicted);
    // Halving dt divides the error by 2^4 = 16; [12, 20] allows for the higher-order terms.
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        eprintln!("RK4 error ratio for halved dt: {ratio:.3}");
        assert!((12.0..=20.0).contains(&ratio), "ratio {ratio}");
    }
}

#[test]
fn rk4_oscillator_energy_drift_matches_stability_polynomial() {
    // For u' = i w u (u = w x - i v, energy 2E = |u|^2), an RK4 step multiplies u by R(i w h),
    // |R(iz)|^2 = 1 - z^6/72 + z^8/576: energy decays, and by exactly this factor per step.
    let w = TAU; // period 1
    let dt = 0.01;
    let periods = 1000.0;
    let (y, stats) = run(
        &rk4(dt),
        &mut Oscillator { w },
        0.0,
        periods,
        &[1.0, 0.0],
        &[],
    );
    assert_eq!(stats.steps, 100_000);
    let energy = |y: &[f64]| 0.5 * (w * w * y[0] * y[0] + y[1] * y[1]);
    let e0 = energy(&[1.0, 0.0]);
    let drift = energy(&y) / e0 - 1.0;
    let z = w * dt;
    let per_step = 1.0 - z.powi(6) / 72.0 + z.powi(8) / 576.0;
    let predicted = per_step.powi(stats.steps as i32) - 1.0;
    eprintln!(
        "RK4 energy drift over 1000 periods (dt = T/100): {drift:e}, predicted {predicted:e}"
    );
    // Stated bound: relative energy loss below 1e-4 over 1000 periods at 100 steps per period (the polynomial
    // predicts 8.5e-5: 8.5e-10 per step).
    assert!(drift < 0.0 && drift.abs() < 1e-4, "drift {drift}");
    // And it is the predicted loss, to 1e-3 of itself (rounding over 1e5 steps is ~1e-11 absolute).
    assert!(
        ((drift - predicted) / predicted).abs() < 1e-3,
        "drift {drift} vs {predicted}"
    );
}

#[test]
fn dp5_oscillator_error_follows_tolerance() {
    let w = 1.0;
    let t_end = TAU; // one period
    for rtol in [1e-8, 1e-10] {
        let (y, stats) = run(
            &dp(rtol),
            &mut Oscillator { w },
            0.0,
            t_end,
            &[1.0, 0.0],
            &[],
        );
        let err = osc_error(w, t_end, &y);
        eprintln!("DP5 oscillator, rtol = atol = {rtol:e}: error {err:e}, {stats:?}");
        // Global error over one period stays within 10 * rtol (per-step local error is held at ~rtol).
        assert!(err < 10.0 * rtol, "rtol {rtol}: error {err}");
        // Every step hits the FSAL path: 6 new evaluations per step, plus k1 and the initial-step probe.
        assert_eq!(stats.rhs_evals, 6 * (stats.steps + stats.rejected) + 2);
    }
}

#[test]
fn dp5_needs_fewer_rhs_evals_than_rk4_for_same_accuracy() {
    let w = 1.0;
    let t_end = 10.0;
    let (y, dp_stats) = run(
        &dp(1e-10),
        &mut Oscillator { w },
        0.0,
        t_end,
        &[1.0, 0.0],
        &[],
    );
    let dp_err = osc_error(w, t_end, &y);
    // Smallest power-of-two refinement of RK4 that is at least as accurate.
    let mut dt = 0.1;
    let (rk_err, rk_stats) = loop {
        let (y, stats) = run(
            &rk4(dt),
            &mut Oscillator { w },
            0.0,
            t_end,
            &[1.0, 0.0],
            &[],
        );
        let err = osc_error(w, t_end, &y);
        if err <= dp_err {
            break (err, stats);
        }
        dt /= 2.0;
    };
    eprintln!(
        "same accuracy: DP5 error {dp_err:e} with {} rhs evals; RK4 dt {dt} error {rk_err:e} with {} rhs evals",
        dp_stats.rhs_evals, rk_stats.rhs_evals
    );
    assert!(dp_stats.rhs_evals < rk_stats.rhs_evals);
}

// ---------------------------------------------------------------------------------------------------------------------
// Exponentials

#[test]
fn exponential_decay_and_growth() {
    for (lambda, t_end) in [(-2.0f64, 3.0f64), (1.0, 2.0)] {
        let exact = (lambda * t_end).exp();
        // RK4 applies exactly R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 per step: agreement to rounding (1e-13 relative
        // over 1000 steps).
        let dt = t_end / 1000.0;
        let z: f64 = lambda * dt;
        let r = 1.0 + z + z * z / 2.0 + z.powi(3) / 6.0 + z.powi(4) / 24.0;
        let (y, _) = run(&rk4(dt), &mut Linear { lambda }, 0.0, t_end, &[1.0], &[]);
        let stability = r.powi(1000);
        assert!(
            ((y[0] - stability) / stability).abs() < 1e-13,
            "{lambda}: {} vs {stability}",
            y[0]
        );
        // ...which is within the RK4 truncation error |lambda|^5 dt^4 T / 120 (relative) of the exact solution.
        let bound = lambda.abs().powi(5) * dt.powi(4) * t_end / 120.0;
        assert!(((y[0] - exact) / exact).abs() < 1.5 * bound);
        // DP5 at rtol = 1e-10 with a negligible atol (so the control is relative even for e^-6): relative error
        // below 10 * rtol.
        let method = Method::DormandPrince {
            rtol: 1e-10,
            atol: 1e-16,
            h_max: None,
        };
        let (y, _) = run(&method, &mut Linear { lambda }, 0.0, t_end, &[1.0], &[]);
        let rel = ((y[0] - exact) / exact).abs();
        eprintln!("DP5 exp({lambda} t) at t = {t_end}: relative error {rel:e}");
        assert!(rel < 1e-9, "{lambda}: relative error {rel}");
    }
}

// ---------------------------------------------------------------------------------------------------------------------
// Discontinuous forcing and stops

#[test]
fn jump_in_forcing_is_exact_with_a_stop_and_first_order_without() {
    let exact = 0.7; // y(1) for y' = H(t - 0.3), y(0) = 0
    let dt = 0.07; // 0.3 / 0.07 is not an integer
    let (y, _) = run(&rk4(dt), &mut Step, 0.0, 1.0, &[0.0], &[0.3]);
    let with_stop = (y[0] - exact).abs();
    let (y, _) = run(&rk4(dt), &mut Step, 0.0, 1.0, &[0.0], &[]);
    let without = (y[0] - exact).abs();
    eprintln!("RK4 jump at 0.3: error with stop {with_stop:e}, without {without:e}");
    // With the stop each piece has constant forcing, which RK4 integrates exactly: rounding only.
    assert!(with_stop < 1e-12, "{with_stop}");
    // Without it, the one step across the jump sees the forcing at the wrong side at up to three stages: an O(dt)
    // error, at most dt and here at least dt/10.
    assert!(without > 0.1 * dt && without <= dt, "{without}");
    // DP5 with the stop: exact too (constant forcing on each piece, so the error estimate is zero).
    let (y, _) = run(&dp(1e-8), &mut Step, 0.0, 1.0, &[0.0], &[0.3]);
    assert!((y[0] - exact).abs() < 1e-12, "DP5: {}", y[0]);
}

#[test]
fn rk4_hits_stops_exactly_and_reports_them() {
    // Unsorted, duplicated, one within the merge tolerance of 0.3, two outside [0, 1], one at t0.
    let stops = [0.75, 0.3, 2.0, 0.3, -1.0, 0.3 + 1e-14, 0.0];
    let (calls, stats) = observed(
        &rk4(0.1),
        &mut Oscillator { w: 1.0 },
        0.0,
        1.0,
        &[1.0, 0.0],
        &stops,
    );
    let at_stop: Vec<f64> = calls.iter().filter(|c| c.1).map(|c| c.0).collect();
    // Exact equality: stops are landed on, not approached.
    assert_eq!(at_stop, vec![0.0, 0.3, 0.75, 1.0]);
    // Grid: [0, 0.3] in ceil(2.99..) = 3, [0.3, 0.75] in ceil(4.5) = 5, [0.75, 1] in ceil(2.5) = 3 steps.
    assert_eq!(rk4_step_count(0.1, 0.0, 1.0, &stops), 11);
    assert_eq!(stats.steps, 11);
    assert_eq!(stats.rhs_evals, 44);
    // One observer call at t0 and one per step, strictly increasing times, no step longer than dt.
    assert_eq!(calls.len(), stats.steps + 1);
    for pair in calls.windows(2) {
        let h = pair[1].0 - pair[0].0;
        assert!(h > 0.0 && h <= 0.1 + 1e-15, "step {h}");
    }
}

#[test]
fn rk4_step_count_of_whole_multiples() {
    // len = k*dt gives k steps even when len/dt rounds to just above k: (0.1 + 0.2) / 0.1 = 3.0000000000000004.
    // (black_box: keep the premise a run-time check of this platform's rounding.)
    assert!(std::hint::black_box(0.1 + 0.2) / 0.1 > 3.0);
    assert_eq!(rk4_step_count(0.1, 0.0, 0.1 + 0.2, &[]), 3);
    assert_eq!(rk4_step_count(0.1, 0.0, 1.0, &[]), 10);
    assert_eq!(rk4_step_count(1.0 / 3.0, 0.0, 1.0, &[]), 3);
    assert_eq!(rk4_step_count(0.001, 0.0, 2.0, &[]), 2000);
    // A little more than k*dt (beyond the 1e-9 tolerance) takes one more step.
    assert_eq!(rk4_step_count(0.1, 0.0, 1.0 + 1e-6, &[]), 11);
    // Degenerate and invalid arguments: no steps.
    assert_eq!(rk4_step_count(0.1, 1.0, 1.0, &[]), 0);
    assert_eq!(rk4_step_count(0.0, 0.0, 1.0, &[]), 0);
    assert_eq!(rk4_step_count(0.1, 1.0, 0.0, &[]), 0);
    // And integrate takes that many.
    let (calls, stats) = observed(
        &rk4(0.1),
        &mut Linear { lambda: -1.0 },
        0.0,
        0.1 + 0.2,
        &[1.0],
        &[],
    );
    assert_eq!(stats.steps, 3);
    assert_eq!(calls.last().unwrap().0, 0.1 + 0.2);
}

#[test]
fn dp5_hits_stops_exactly_and_reports_them() {
    let stops = [0.75, 0.3, 2.0, 0.3, 1.0 / 3.0];
    let (calls, stats) = observed(
        &dp(1e-8),
        &mut Oscillator { w: TAU },
        0.0,
        1.0,
        &[1.0, 0.0],
        &stops,
    );
    let at_stop: Vec<f64> = calls.iter().filter(|c| c.1).map(|c| c.0).collect();
    assert_eq!(at_stop, vec![0.0, 0.3, 1.0 / 3.0, 0.75, 1.0]);
    assert_eq!(calls.len(), stats.steps + 1);
    assert!(calls.windows(2).all(|p| p[1].0 > p[0].0));
    // Still accurate across the stops (FSAL restarts there): rtol 1e-8 held to 10 * rtol.
    let (y, _) = run(
        &dp(1e-8),
        &mut Oscillator { w: TAU },
        0.0,
        1.0,
        &[1.0, 0.0],
        &stops,
    );
    assert!(osc_error(TAU, 1.0, &y) < 1e-7 * TAU);
}

#[test]
fn dp5_respects_h_max() {
    let method = Method::DormandPrince {
        rtol: 1e-6,
        atol: 1e-6,
        h_max: Some(0.01),
    };
    let (calls, stats) = observed(&method, &mut Linear { lambda: -1.0 }, 0.0, 1.0, &[1.0], &[]);
    assert!(stats.steps >= 100);
    assert!(calls
        .windows(2)
        .all(|p| p[1].0 - p[0].0 <= 0.01 * (1.0 + 1e-12)));
}

#[test]
fn zero_length_interval_calls_observer_once() {
    let (calls, stats) = observed(
        &rk4(0.1),
        &mut Linear { lambda: 1.0 },
        2.0,
        2.0,
        &[1.0],
        &[2.0],
    );
    assert_eq!(calls, vec![(2.0, true)]);
    assert_eq!(stats, Stats::default());
}

// ---------------------------------------------------------------------------------------------------------------------
// Failures

#[test]
fn blow_up_is_an_error_near_t1_not_garbage() {
    for method in [rk4(0.01), dp(1e-8)] {
        let mut y = vec![1.0];
        let mut saw_garbage = false;
        let res = integrate(
            &method,
            &mut BlowUp,
            0.0,
            2.0,
            &mut y,
            &[],
            1_000_000,
            |_, y, _| {
                saw_garbage |= !y[0].is_finite();
                Control::Continue
            },
        );
        eprintln!("{method:?}: {res:?}, last state {y:?}");
        let err = res.expect_err("y' = y^2 must not integrate past t = 1");
        let t = err.t().unwrap();
        match (&method, &err) {
            // Fixed steps overshoot the pole by a few steps before overflowing to Inf.
            (Method::Rk4 { .. }, IntegrateError::NonFinite { .. }) => {
                assert!((t - 1.0).abs() < 0.1, "t {t}")
            }
            // The adaptive method shrinks its steps into the pole until they underflow.
            (
                Method::DormandPrince { .. },
                IntegrateError::StepSizeUnderflow { .. } | IntegrateError::NonFinite { .. },
            ) => assert!((t - 1.0).abs() < 1e-6, "t {t}"),
            _ => panic!("unexpected error {err}"),
        }
        assert!(!saw_garbage);
        assert!(y[0].is_finite(), "y0 must hold the last finite state");
        assert!(err.to_string().contains("t = "));
    }
}

#[test]
fn rhs_error_propagates_with_its_message() {
    for method in [rk4(0.01), dp(1e-8)] {
        let mut y = vec![0.0];
        let err = integrate(
            &method,
            &mut FailsAfter { t_fail: 0.5 },
            0.0,
            1.0,
            &mut y,
            &[],
            100_000,
            |_, _, _| Control::Continue,
        )
        .unwrap_err();
        match &err {
            IntegrateError::Rhs { t, error } => {
                assert_eq!(error.0, "singular mass matrix");
                // The first stage past 0.5: within one step of it (RK4 dt = 0.01; DP steps are < 0.5 here).
                assert!(*t > 0.5 && *t < 1.0, "t {t}");
                if matches!(method, Method::Rk4 { .. }) {
                    assert!(*t <= 0.51 + 1e-12, "t {t}");
                }
            }
            other => panic!("expected Rhs error, got {other}"),
        }
        assert!(err.to_string().contains("singular mass matrix"));
        // The state is the last accepted one: sin(t) at some t <= 0.5.
        assert!(y[0] <= 0.5f64.sin() + 1e-9);
    }
}

#[test]
fn observer_stop_propagates_with_reason() {
    for method in [rk4(0.1), dp(1e-6)] {
        let mut y = vec![1.0];
        let mut last_t = f64::NAN;
        let err = integrate(
            &method,
            &mut Linear { lambda: 1.0 },
            0.0,
            10.0,
            &mut y,
            &[],
            100_000,
            |t, y, _| {
                last_t = t;
                if y[0] > 2.0 {
                    Control::Stop(format!("runaway: y = {}", y[0]))
                } else {
                    Control::Continue
                }
            },
        )
        .unwrap_err();
        match &err {
            IntegrateError::Stopped { t, reason } => {
                assert_eq!(*t, last_t);
                assert!(reason.starts_with("runaway"));
                // y = e^t crosses 2 at ln 2; stopped at the first step after it.
                assert!(*t > 2f64.ln() && y[0] > 2.0);
            }
            other => panic!("expected Stopped, got {other}"),
        }
    }
    // Stop at t0: no rhs evaluated, error at t0.
    let mut y = vec![1.0];
    let err = integrate(
        &rk4(0.1),
        &mut Linear { lambda: 1.0 },
        0.5,
        1.0,
        &mut y,
        &[],
        100,
        |_, _, _| Control::Stop("no".into()),
    )
    .unwrap_err();
    assert!(matches!(err, IntegrateError::Stopped { t, .. } if t == 0.5));
}

#[test]
fn too_many_steps() {
    let mut y = vec![1.0];
    let err = integrate(
        &rk4(0.1),
        &mut Linear { lambda: -1.0 },
        0.0,
        1.0,
        &mut y,
        &[],
        5,
        |_, _, _| Control::Continue,
    )
    .unwrap_err();
    match err {
        IntegrateError::TooManySteps { limit, t } => {
            assert_eq!(limit, 5);
            assert!((t - 0.5).abs() < 1e-12, "t {t}");
            // y0 holds the state at t: e^-0.5 to RK4 accuracy.
            assert!((y[0] - (-0.5f64).exp()).abs() < 1e-6);
        }
        other => panic!("{other}"),
    }
    let mut y = vec![1.0, 0.0];
    let err = integrate(
        &dp(1e-10),
        &mut Oscillator { w: 1.0 },
        0.0,
        100.0,
        &mut y,
        &[],
        20,
        |_, _, _| Control::Continue,
    )
    .unwrap_err();
    assert!(
        matches!(err, IntegrateError::TooManySteps { limit: 20, .. }),
        "{err}"
    );
}

#[test]
fn invalid_arguments_are_rejected() {
    let cases: Vec<(Method, f64, f64, Vec<f64>, usize)> = vec![
        (rk4(0.0), 0.0, 1.0, vec![], 1),
        (rk4(-0.1), 0.0, 1.0, vec![], 1),
        (rk4(f64::NAN), 0.0, 1.0, vec![], 1),
        (rk4(f64::INFINITY), 0.0, 1.0, vec![], 1),
        (rk4(0.1), 1.0, 0.0, vec![], 1),
        (rk4(0.1), f64::NAN, 1.0, vec![], 1),
        (rk4(0.1), 0.0, f64::INFINITY, vec![], 1),
        (rk4(0.1), 0.0, 1.0, vec![f64::NAN], 1),
        (rk4(0.1), 0.0, 1.0, vec![], 2), // state length != dim
        (dp(0.0), 0.0, 1.0, vec![], 1),
        (
            Method::DormandPrince {
                rtol: 1e-6,
                atol: -1.0,
                h_max: None,
            },
            0.0,
            1.0,
            vec![],
            1,
        ),
        (
            Method::DormandPrince {
                rtol: 1e-6,
                atol: 1e-6,
                h_max: Some(0.0),
            },
            0.0,
            1.0,
            vec![],
            1,
        ),
    ];
    for (method, t0, t_end, stops, len) in cases {
        let mut y = vec![1.0; len];
        let mut called = false;
        let err = integrate(
            &method,
            &mut Linear { lambda: 1.0 },
            t0,
            t_end,
            &mut y,
            &stops,
            100,
            |_, _, _| {
                called = true;
                Control::Continue
            },
        )
        .unwrap_err();
        assert!(
            matches!(err, IntegrateError::InvalidArgument(_)),
            "{method:?} {t0} {t_end} {stops:?}: {err}"
        );
        assert!(err.t().is_none());
        assert!(!called, "observer must not run on invalid input");
    }
    // A non-finite initial state is reported as such, at t0, naming the component.
    let mut y = vec![1.0, f64::NAN];
    let err = integrate(
        &rk4(0.1),
        &mut Oscillator { w: 1.0 },
        0.0,
        1.0,
        &mut y,
        &[],
        100,
        |_, _, _| Control::Continue,
    )
    .unwrap_err();
    assert!(
        matches!(err, IntegrateError::NonFinite { t, index: 1, .. } if t == 0.0),
        "{err}"
    );
}
