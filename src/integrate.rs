//! ODE integrators for y' = f(t, y): fixed-step RK4 and adaptive Dormand-Prince 5(4), both landing exactly on stop times.
//! They know nothing about arms (and the arm knows nothing about integrators): [`OdeSystem`] is the whole contract.
//!
//! # Stop times and discontinuous forcing
//!
//! Stops are where the forcing may have a kink or a jump. Landing a step exactly on one restores the method's full order
//! for a kink, but for a *jump* the stage evaluated at the stop itself would see the value from the wrong side. So the
//! end-of-step stages (c = 1) of a step that ends on a stop are evaluated at the largest `f64` below the stop, and the
//! first stage of the next step at the stop itself. A forcing written right-continuously
//! (`if t < t_k { left } else { right }`, the natural way to write a piecewise profile) is therefore seen with its left
//! limit on `[.., t_k]` and its right limit on `[t_k, ..]`, and piecewise-smooth problems are integrated as if each
//! piece were separate. For a smooth forcing the one-ulp shift in time is far below any truncation error.
//!
//! That is not enough where two jumps lie a rounding error apart: they are merged into one stop, and the stage at the
//! stop is then on the wrong side of one of them. [`OdeSystem::enter_interval`] tells the system which interval between
//! stops the coming stages belong to, so that it can choose its pieces from the interval rather than from the stage
//! time; a system with one-sided pieces should do so.

/// Why a right-hand side could not be evaluated (e.g. a singular mass matrix). Carries a message.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{0}")]
pub struct RhsError(pub String);

/// A first-order system y' = f(t, y) of fixed dimension.
pub trait OdeSystem {
    /// Length of the state vector.
    fn dim(&self) -> usize;
    /// dydt = f(t, y). Called at every stage; must not allocate in the hot path (the caller's job, not yours).
    ///
    /// The integrators never pass a non-finite `y`: they check stage states first, so an implementation does not have
    /// to defend against NaN input.
    fn rhs(&mut self, t: f64, y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError>;

    /// Called before the steps between two consecutive stops `t_start < t_stop`; every stage until
    /// the next call lies in `[t_start, t_stop]`. A piecewise forcing picks its pieces here (from a
    /// time inside the interval) instead of comparing each stage time with its own kinks: stops
    /// closer than `1e-12 (1 + |t|)` are merged into one, so a stage on that stop may sit a
    /// rounding error on the wrong side of a kink it stands for. The default does nothing.
    fn enter_interval(&mut self, _t_start: f64, _t_stop: f64) {}
}

/// What the observer tells the integrator after each accepted step.
#[derive(Debug, Clone, PartialEq)]
pub enum Control {
    Continue,
    /// Stop with a reason, e.g. a runaway state detected by the caller; `integrate` returns
    /// [`IntegrateError::Stopped`].
    Stop(String),
}

#[derive(Debug, Clone, PartialEq)]
pub enum Method {
    /// Classic fixed-step RK4. `dt` is the largest allowed step: each interval between consecutive stop times is split
    /// into ceil(len/dt) equal steps (with a relative tolerance of 1e-9 so len = k*dt gives exactly k steps).
    Rk4 { dt: f64 },
    /// Dormand-Prince 5(4) with FSAL and the standard Hairer error norm (sc_i = atol + rtol*max(|y_i|,|ynew_i|), RMS
    /// norm). Step-size control is Hairer's PI ("Lund-stabilised") controller from DOPRI5, beta = 0.04, safety 0.9,
    /// step ratio bounded to [0.2, 5], no growth right after a rejection. The first step comes from Hairer's automatic
    /// initial-step algorithm; `h_max` (optional) caps every step. Steps are clipped so every stop time is hit exactly.
    /// A trial step that overflows to NaN/Inf is rejected and retried smaller rather than reported straight away, since
    /// an explicit method on a stiff mode can overflow on a too-large trial and be fine on a smaller one.
    DormandPrince {
        rtol: f64,
        atol: f64,
        h_max: Option<f64>,
    },
}

/// Why `integrate` did not reach `t_end`. Every variant but `InvalidArgument` says at which time it happened.
#[derive(Debug, Clone, thiserror::Error)]
pub enum IntegrateError {
    /// The state (or, for a stage, the stage state) became NaN/Inf. `index` is the first non-finite component.
    /// Dormand-Prince reports this only once no trial step down to the smallest representable one stays finite.
    #[error("state became non-finite at t = {t}: component {index} is {value}")]
    NonFinite { t: f64, index: usize, value: f64 },
    /// The right-hand side returned an error at stage time `t`.
    #[error("right-hand side failed at t = {t}: {error}")]
    Rhs { t: f64, error: RhsError },
    /// Dormand-Prince needed a step smaller than 10 ulp of `t` to meet the tolerance.
    #[error("step size underflow at t = {t} (h = {h:e})")]
    StepSizeUnderflow { t: f64, h: f64 },
    /// Accepted + rejected steps reached `limit` at time `t`.
    #[error("too many steps: limit of {limit} (accepted + rejected) reached at t = {t}")]
    TooManySteps { limit: usize, t: f64 },
    /// The observer returned [`Control::Stop`] at `t`.
    #[error("stopped by observer at t = {t}: {reason}")]
    Stopped { t: f64, reason: String },
    /// dt <= 0, non-finite times or stops, t_end < t0, tolerances <= 0, h_max <= 0, wrong state length.
    #[error("invalid arguments: {0}")]
    InvalidArgument(String),
}

impl IntegrateError {
    /// The time at which integration failed, if it got started.
    pub fn t(&self) -> Option<f64> {
        match self {
            Self::NonFinite { t, .. }
            | Self::Rhs { t, .. }
            | Self::StepSizeUnderflow { t, .. }
            | Self::TooManySteps { t, .. }
            | Self::Stopped { t, .. } => Some(*t),
            Self::InvalidArgument(_) => None,
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    pub steps: usize,
    pub rejected: usize,
    pub rhs_evals: usize,
}

/// Dormand & Prince (1980), RK5(4)7M: the Butcher tableau used by [`Method::DormandPrince`].
///
/// Published so tests can check its consistency (row sums, order conditions) against the code that uses it.
pub mod dopri5_tableau {
    /// Nodes.
    pub const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
    /// Stage coefficients, strictly lower triangular. Row 6 equals [`B5`]: that is what makes the method FSAL.
    pub const A: [[f64; 7]; 7] = [
        [0.0; 7],
        [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
            0.0,
        ],
        [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
            0.0,
        ],
    ];
    /// 5th-order weights (the solution that is propagated: local extrapolation).
    pub const B5: [f64; 7] = [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
        0.0,
    ];
    /// Embedded 4th-order weights.
    pub const B4: [f64; 7] = [
        5179.0 / 57600.0,
        0.0,
        7571.0 / 16695.0,
        393.0 / 640.0,
        -92097.0 / 339200.0,
        187.0 / 2100.0,
        1.0 / 40.0,
    ];
    /// Error weights E = B5 - B4, written as exact fractions rather than subtracted in floating point.
    pub const E: [f64; 7] = [
        71.0 / 57600.0,
        0.0,
        -71.0 / 16695.0,
        71.0 / 1920.0,
        -17253.0 / 339200.0,
        22.0 / 525.0,
        -1.0 / 40.0,
    ];
}

/// Stops closer than this (relative, `1e-12 * (1 + |t|)`) are one stop: a step that short would only add rounding.
const STOP_MERGE_REL: f64 = 1e-12;
/// Relative slack in ceil(len/dt) so that len = k*dt, computed with rounding, still gives k steps.
const RK4_COUNT_REL_TOL: f64 = 1e-9;

// Step-size controller (Hairer, DOPRI5 defaults except the growth bound, 5 instead of 10).
const SAFETY: f64 = 0.9;
const FAC_MIN: f64 = 0.2;
const FAC_MAX: f64 = 5.0;
/// Lund stabilisation: the small integral part damps the step-size oscillation explicit methods show when a stiff
/// mode (a flexible arm's high-frequency bending) sits at the edge of the stability region.
const BETA: f64 = 0.04;
const EXPO1: f64 = 0.2 - 0.75 * BETA;
/// A step this much longer than the proposal is still stretched to land on the next stop, so no sliver step remains.
const STRETCH: f64 = 1.01;

/// Integrate from (t0, y0) to t_end. `stops`: times in [t0, t_end] that must be step boundaries (kinks of the
/// forcing, sample times); t0 and t_end are implicit stops. They may be unsorted/duplicated/outside the range: sort,
/// dedupe (treat times closer than 1e-12*(1+|t|) as equal), clip. After every accepted step the observer is called with
/// (t, y, at_stop) where at_stop is true when t is one of the stop times (or t_end); it is also called once at t0 with
/// y0 and at_stop = true before the first step. `y0` is overwritten with the final state. `max_steps` caps
/// accepted+rejected steps.
///
/// On error `y0` holds the last accepted state (never a non-finite one), i.e. the state at the error's `t` for
/// [`IntegrateError::Stopped`] and [`IntegrateError::TooManySteps`]. Stop times are seen at exactly their `f64`
/// value; see the module docs for how a jump in the forcing at a stop is handled.
#[allow(clippy::too_many_arguments)] // the signature is the shared contract with the simulation layer
pub fn integrate<S: OdeSystem + ?Sized, F: FnMut(f64, &[f64], bool) -> Control>(
    method: &Method,
    sys: &mut S,
    t0: f64,
    t_end: f64,
    y0: &mut [f64],
    stops: &[f64],
    max_steps: usize,
    mut observer: F,
) -> Result<Stats, IntegrateError> {
    validate(method, t0, t_end, stops)?;
    if y0.len() != sys.dim() {
        return Err(IntegrateError::InvalidArgument(format!(
            "state has length {} but the system has dimension {}",
            y0.len(),
            sys.dim()
        )));
    }
    if let Some(index) = first_non_finite(y0) {
        return Err(IntegrateError::NonFinite {
            t: t0,
            index,
            value: y0[index],
        });
    }
    let grid = stop_grid(t0, t_end, stops);
    if let Control::Stop(reason) = observer(t0, y0, true) {
        return Err(IntegrateError::Stopped { t: t0, reason });
    }
    if grid.len() < 2 {
        return Ok(Stats::default());
    }
    match *method {
        Method::Rk4 { dt } => rk4_run(sys, dt, &grid, y0, max_steps, &mut observer),
        Method::DormandPrince { rtol, atol, h_max } => {
            let opts = DpOptions {
                rtol,
                atol,
                h_max: h_max.unwrap_or(f64::INFINITY),
            };
            dp_run(sys, &opts, &grid, y0, max_steps, &mut observer)
        }
    }
}

/// The exact RK4 step grid `integrate` will use (for cost estimates and tests): number of steps.
///
/// Returns 0 for arguments `integrate` would refuse (dt <= 0, non-finite values, t_end < t0) and for t0 == t_end.
/// Saturates at `usize::MAX` for absurdly small `dt`.
pub fn rk4_step_count(dt: f64, t0: f64, t_end: f64, stops: &[f64]) -> usize {
    if validate(&Method::Rk4 { dt }, t0, t_end, stops).is_err() {
        return 0;
    }
    stop_grid(t0, t_end, stops).windows(2).fold(0usize, |n, w| {
        n.saturating_add(rk4_substeps(w[1] - w[0], dt))
    })
}

fn validate(method: &Method, t0: f64, t_end: f64, stops: &[f64]) -> Result<(), IntegrateError> {
    let bad = |msg: String| Err(IntegrateError::InvalidArgument(msg));
    if !t0.is_finite() || !t_end.is_finite() {
        return bad(format!("t0 = {t0} and t_end = {t_end} must be finite"));
    }
    if t_end < t0 {
        return bad(format!("t_end = {t_end} is before t0 = {t0}"));
    }
    if let Some(s) = stops.iter().find(|s| !s.is_finite()) {
        return bad(format!("stop time {s} is not finite"));
    }
    match *method {
        Method::Rk4 { dt } => {
            if !positive_finite(dt) {
                return bad(format!("RK4 dt = {dt} must be finite and > 0"));
            }
        }
        Method::DormandPrince { rtol, atol, h_max } => {
            if !positive_finite(rtol) || !positive_finite(atol) {
                return bad(format!(
                    "tolerances rtol = {rtol}, atol = {atol} must be finite and > 0"
                ));
            }
            if let Some(h) = h_max {
                // Infinity is allowed and means no cap.
                if h.is_nan() || h <= 0.0 {
                    return bad(format!("h_max = {h} must be > 0"));
                }
            }
        }
    }
    Ok(())
}

/// Also false for NaN.
fn positive_finite(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn merge_tol(t: f64) -> f64 {
    STOP_MERGE_REL * (1.0 + t.abs())
}

/// [t0, interior stops.., t_end], strictly increasing, with t0 and t_end exact; just [t0] when t0 == t_end.
/// Assumes `validate` passed. Public so that the GPU packer lays out the very same step grid.
pub fn stop_grid(t0: f64, t_end: f64, stops: &[f64]) -> Vec<f64> {
    let mut grid = Vec::with_capacity(stops.len() + 2);
    grid.push(t0);
    if t_end == t0 {
        return grid;
    }
    // Stops near an end merge into it, so the ends keep their exact values.
    grid.extend(
        stops
            .iter()
            .copied()
            .filter(|&s| s - t0 > merge_tol(t0) && t_end - s > merge_tol(t_end)),
    );
    grid[1..].sort_by(f64::total_cmp);
    let mut kept = 1;
    for i in 1..grid.len() {
        if grid[i] - grid[kept - 1] > merge_tol(grid[kept - 1]) {
            grid[kept] = grid[i];
            kept += 1;
        }
    }
    grid.truncate(kept);
    grid.push(t_end);
    grid
}

/// Equal RK4 steps for one interval between stops: ceil(len/dt), at least 1, with relative slack for rounding.
/// Public: the GPU packer builds the very same step grid.
pub fn rk4_substeps(len: f64, dt: f64) -> usize {
    let r = len / dt;
    // Float-to-int `as` saturates, which is what a cost estimate wants for absurd ratios.
    ((r * (1.0 - RK4_COUNT_REL_TOL)).ceil() as usize).max(1)
}

fn first_non_finite(v: &[f64]) -> Option<usize> {
    v.iter().position(|x| !x.is_finite())
}

/// Largest f64 below `x` (finite x). Hand-written because `f64::next_down` is newer than the crate's MSRV.
fn prev_float(x: f64) -> f64 {
    if x == 0.0 {
        -f64::from_bits(1)
    } else if x > 0.0 {
        f64::from_bits(x.to_bits() - 1)
    } else {
        f64::from_bits(x.to_bits() + 1)
    }
}

/// Time for the c = 1 stages of a step ending at `t_next`: just below it when it is a stop (left limit; module docs).
/// Public: the batched lanes of `simulate` step the very same grid.
pub fn end_stage_time(t_next: f64, ends_on_stop: bool) -> f64 {
    if ends_on_stop {
        prev_float(t_next)
    } else {
        t_next
    }
}

/// Evaluate f at a stage, refusing to hand the system a non-finite state.
fn eval_stage<S: OdeSystem + ?Sized>(
    sys: &mut S,
    t: f64,
    y: &[f64],
    dydt: &mut [f64],
    evals: &mut usize,
) -> Result<(), IntegrateError> {
    if let Some(index) = first_non_finite(y) {
        return Err(IntegrateError::NonFinite {
            t,
            index,
            value: y[index],
        });
    }
    *evals += 1;
    sys.rhs(t, y, dydt)
        .map_err(|error| IntegrateError::Rhs { t, error })
}

// ---------------------------------------------------------------------------------------------------------------------
// RK4

struct Rk4Work {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    ytmp: Vec<f64>,
    ynew: Vec<f64>,
}

impl Rk4Work {
    fn new(n: usize) -> Self {
        Self {
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            k3: vec![0.0; n],
            k4: vec![0.0; n],
            ytmp: vec![0.0; n],
            ynew: vec![0.0; n],
        }
    }
}

/// One classic RK4 step from (t, y) of length h into `w.ynew`. `t_c1` is the time of the last stage (t + h, or just
/// below it at a stop).
// Index loops on purpose: the step must read like its WGSL twin, line for line.
#[allow(clippy::needless_range_loop)]
fn rk4_step<S: OdeSystem + ?Sized>(
    sys: &mut S,
    w: &mut Rk4Work,
    t: f64,
    h: f64,
    t_c1: f64,
    y: &[f64],
    evals: &mut usize,
) -> Result<(), IntegrateError> {
    let Rk4Work {
        k1,
        k2,
        k3,
        k4,
        ytmp,
        ynew,
    } = w;
    let n = y.len();
    let t_half = t + 0.5 * h;
    // GPU twin: shaders/rk4.wgsl must change together (stage times incl. the left-limit t_c1, and the update).
    eval_stage(sys, t, y, k1, evals)?;
    for i in 0..n {
        ytmp[i] = y[i] + 0.5 * h * k1[i];
    }
    eval_stage(sys, t_half, ytmp, k2, evals)?;
    for i in 0..n {
        ytmp[i] = y[i] + 0.5 * h * k2[i];
    }
    eval_stage(sys, t_half, ytmp, k3, evals)?;
    for i in 0..n {
        ytmp[i] = y[i] + h * k3[i];
    }
    eval_stage(sys, t_c1, ytmp, k4, evals)?;
    for i in 0..n {
        ynew[i] = y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    Ok(())
}

fn rk4_run<S: OdeSystem + ?Sized, F: FnMut(f64, &[f64], bool) -> Control>(
    sys: &mut S,
    dt: f64,
    grid: &[f64],
    y: &mut [f64],
    max_steps: usize,
    observer: &mut F,
) -> Result<Stats, IntegrateError> {
    let mut w = Rk4Work::new(y.len());
    let mut stats = Stats::default();
    for seg in grid.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let n = rk4_substeps(b - a, dt);
        let h_seg = (b - a) / n as f64;
        sys.enter_interval(a, b);
        for i in 0..n {
            // Grid points from the segment start, not accumulated, so rounding does not drift; the last is `b` itself.
            let t = a + i as f64 * h_seg;
            if stats.steps >= max_steps {
                return Err(IntegrateError::TooManySteps {
                    limit: max_steps,
                    t,
                });
            }
            let last = i + 1 == n;
            let t_next = if last { b } else { a + (i + 1) as f64 * h_seg };
            let h = t_next - t;
            rk4_step(
                sys,
                &mut w,
                t,
                h,
                end_stage_time(t_next, last),
                y,
                &mut stats.rhs_evals,
            )?;
            if let Some(index) = first_non_finite(&w.ynew) {
                return Err(IntegrateError::NonFinite {
                    t: t_next,
                    index,
                    value: w.ynew[index],
                });
            }
            y.copy_from_slice(&w.ynew);
            stats.steps += 1;
            if let Control::Stop(reason) = observer(t_next, y, last) {
                return Err(IntegrateError::Stopped { t: t_next, reason });
            }
        }
    }
    Ok(stats)
}

// ---------------------------------------------------------------------------------------------------------------------
// Dormand-Prince 5(4)

struct DpOptions {
    rtol: f64,
    atol: f64,
    /// f64::INFINITY when unset.
    h_max: f64,
}

struct DpWork {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    k5: Vec<f64>,
    k6: Vec<f64>,
    k7: Vec<f64>,
    ytmp: Vec<f64>,
    ynew: Vec<f64>,
}

impl DpWork {
    fn new(n: usize) -> Self {
        Self {
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            k3: vec![0.0; n],
            k4: vec![0.0; n],
            k5: vec![0.0; n],
            k6: vec![0.0; n],
            k7: vec![0.0; n],
            ytmp: vec![0.0; n],
            ynew: vec![0.0; n],
        }
    }
}

/// Outcome of a trial step whose right-hand sides all evaluated.
enum Trial {
    /// Scaled RMS error estimate (accept when <= 1); may be non-finite if k7 overflowed.
    Err(f64),
    /// A stage state or the new state was non-finite: reject, and remember where for the final error message.
    NonFinite { t: f64, index: usize, value: f64 },
}

/// Scaled RMS norm of v (Hairer): sqrt(mean((v_i / sc_i)^2)); 0 for an empty state.
fn rms_scaled(n: usize, mut term: impl FnMut(usize) -> f64) -> f64 {
    if n == 0 {
        return 0.0;
    }
    let sum: f64 = (0..n).map(|i| term(i).powi(2)).sum();
    (sum / n as f64).sqrt()
}

/// One Dormand-Prince trial step of length h from (t, y), with k1 = f(t, y) already in `w.k1`. On `Trial::Err` the
/// new state is in `w.ynew` and f at it (at `t_c1`) in `w.k7`.
#[allow(clippy::needless_range_loop)] // seven stage vectors combined per component; index loops read best
#[allow(clippy::too_many_arguments)]
fn dp_trial<S: OdeSystem + ?Sized>(
    sys: &mut S,
    w: &mut DpWork,
    opts: &DpOptions,
    t: f64,
    h: f64,
    t_c1: f64,
    y: &[f64],
    evals: &mut usize,
) -> Result<Trial, IntegrateError> {
    use dopri5_tableau::{A, B5, C, E};
    let DpWork {
        k1,
        k2,
        k3,
        k4,
        k5,
        k6,
        k7,
        ytmp,
        ynew,
    } = w;
    let n = y.len();
    // A non-finite stage state rejects the trial (the system is never called with it); rhs errors propagate.
    macro_rules! stage {
        ($ts:expr, $input:expr, $out:expr) => {
            let ts = $ts;
            if let Some(index) = first_non_finite($input) {
                return Ok(Trial::NonFinite {
                    t: ts,
                    index,
                    value: $input[index],
                });
            }
            eval_stage(sys, ts, $input, $out, evals)?;
        };
    }
    for i in 0..n {
        ytmp[i] = y[i] + h * (A[1][0] * k1[i]);
    }
    stage!(t + C[1] * h, ytmp, k2);
    for i in 0..n {
        ytmp[i] = y[i] + h * (A[2][0] * k1[i] + A[2][1] * k2[i]);
    }
    stage!(t + C[2] * h, ytmp, k3);
    for i in 0..n {
        ytmp[i] = y[i] + h * (A[3][0] * k1[i] + A[3][1] * k2[i] + A[3][2] * k3[i]);
    }
    stage!(t + C[3] * h, ytmp, k4);
    for i in 0..n {
        ytmp[i] =
            y[i] + h * (A[4][0] * k1[i] + A[4][1] * k2[i] + A[4][2] * k3[i] + A[4][3] * k4[i]);
    }
    stage!(t + C[4] * h, ytmp, k5);
    for i in 0..n {
        ytmp[i] = y[i]
            + h * (A[5][0] * k1[i]
                + A[5][1] * k2[i]
                + A[5][2] * k3[i]
                + A[5][3] * k4[i]
                + A[5][4] * k5[i]);
    }
    stage!(t_c1, ytmp, k6); // c6 = 1
                            // B5[1] = B5[6] = 0; the 7th stage is evaluated at the new state itself (FSAL).
    for i in 0..n {
        ynew[i] = y[i]
            + h * (B5[0] * k1[i] + B5[2] * k3[i] + B5[3] * k4[i] + B5[4] * k5[i] + B5[5] * k6[i]);
    }
    stage!(t_c1, ynew, k7); // c7 = 1
    let err = rms_scaled(n, |i| {
        let e = h
            * (E[0] * k1[i]
                + E[2] * k3[i]
                + E[3] * k4[i]
                + E[4] * k5[i]
                + E[5] * k6[i]
                + E[6] * k7[i]);
        e / (opts.atol + opts.rtol * y[i].abs().max(ynew[i].abs()))
    });
    if !err.is_finite() {
        // The new state is finite but its derivative is not; treat it like an overflowing state.
        let index = first_non_finite(k7).unwrap_or(0);
        return Ok(Trial::NonFinite {
            t: t_c1,
            index,
            value: k7.get(index).copied().unwrap_or(err),
        });
    }
    Ok(Trial::Err(err))
}

/// Hairer's automatic initial step (Hairer, Norsett & Wanner, Solving ODEs I, II.4), with f0 = f(t0, y0) given.
/// A failed probe (non-finite, or the rhs refusing the Euler probe state) falls back to the first guess instead of
/// failing: the probe is not a state of the solution, and the controller corrects a poor first step anyway.
#[allow(clippy::too_many_arguments)]
fn initial_step<S: OdeSystem + ?Sized>(
    sys: &mut S,
    opts: &DpOptions,
    t0: f64,
    span: f64,
    y0: &[f64],
    f0: &[f64],
    y1: &mut [f64],
    f1: &mut [f64],
    evals: &mut usize,
) -> f64 {
    let n = y0.len();
    let sc = |i: usize| opts.atol + opts.rtol * y0[i].abs();
    let d0 = rms_scaled(n, |i| y0[i] / sc(i));
    let d1 = rms_scaled(n, |i| f0[i] / sc(i));
    let h0 = if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    };
    let h0 = h0.min(opts.h_max).min(span);
    for i in 0..n {
        y1[i] = y0[i] + h0 * f0[i];
    }
    if first_non_finite(y1).is_some() {
        return h0;
    }
    *evals += 1;
    if sys.rhs(t0 + h0, y1, f1).is_err() {
        return h0;
    }
    let d2 = rms_scaled(n, |i| (f1[i] - f0[i]) / sc(i)) / h0;
    if !d2.is_finite() {
        return h0;
    }
    let dmax = d1.max(d2);
    // Exponent 1/(p+1) with p = 4, the order of the error estimator.
    let h1 = if dmax <= 1e-15 {
        (h0 * 1e-3).max(1e-6)
    } else {
        (0.01 / dmax).powf(0.2)
    };
    (100.0 * h0).min(h1).min(opts.h_max).min(span)
}

fn dp_run<S: OdeSystem + ?Sized, F: FnMut(f64, &[f64], bool) -> Control>(
    sys: &mut S,
    opts: &DpOptions,
    grid: &[f64],
    y: &mut [f64],
    max_steps: usize,
    observer: &mut F,
) -> Result<Stats, IntegrateError> {
    let n = y.len();
    let mut w = DpWork::new(n);
    let mut stats = Stats::default();
    let t0 = grid[0];
    let mut t = t0;

    sys.enter_interval(grid[0], grid[1]);
    eval_stage(sys, t, y, &mut w.k1, &mut stats.rhs_evals)?;
    // ytmp and k2 are free before the first step; use them as the probe buffers.
    let mut h_prop = initial_step(
        sys,
        opts,
        t,
        grid[grid.len() - 1] - t0,
        y,
        &w.k1,
        &mut w.ytmp,
        &mut w.k2,
        &mut stats.rhs_evals,
    );
    let mut facold: f64 = 1e-4;
    let mut last_rejected = false;
    // Why the latest trial failed, if it was by overflow: turns a final step-size underflow into a NaN report.
    let mut last_non_finite: Option<(f64, usize, f64)> = None;

    for (si, seg) in grid.windows(2).enumerate() {
        let b = seg[1];
        if si > 0 {
            // The previous step's k7 was evaluated just below this stop (left limit); the new step needs f(b, y) itself.
            sys.enter_interval(seg[0], b);
            eval_stage(sys, t, y, &mut w.k1, &mut stats.rhs_evals)?;
        }
        while t < b {
            if stats.steps + stats.rejected >= max_steps {
                return Err(IntegrateError::TooManySteps {
                    limit: max_steps,
                    t,
                });
            }
            let remaining = b - t;
            let lands = remaining <= STRETCH * h_prop;
            let h = if lands { remaining } else { h_prop };
            // Hairer's test: a step below ~10 ulp of t no longer moves t meaningfully.
            if h <= 10.0 * f64::EPSILON * t.abs() || h < f64::MIN_POSITIVE {
                return Err(match last_non_finite {
                    Some((t_bad, index, value)) => IntegrateError::NonFinite {
                        t: t_bad,
                        index,
                        value,
                    },
                    None => IntegrateError::StepSizeUnderflow { t, h },
                });
            }
            let t_next = if lands { b } else { t + h };
            let trial = dp_trial(
                sys,
                &mut w,
                opts,
                t,
                h,
                end_stage_time(t_next, lands),
                y,
                &mut stats.rhs_evals,
            )?;
            match trial {
                Trial::Err(err) if err <= 1.0 => {
                    last_non_finite = None;
                    stats.steps += 1;
                    t = t_next;
                    y.copy_from_slice(&w.ynew);
                    std::mem::swap(&mut w.k1, &mut w.k7); // FSAL
                                                          // PI controller: growth = safety * err^-expo1 * errold^beta, bounded.
                    let growth =
                        (SAFETY * facold.powf(BETA) / err.powf(EXPO1)).clamp(FAC_MIN, FAC_MAX);
                    facold = err.max(1e-4);
                    let mut h_new = h * growth;
                    if last_rejected {
                        h_new = h_new.min(h);
                    }
                    // A step shortened to hit a stop says little about the step size the solution allows; keep the
                    // proposal it was cut from. If the forcing jumps at the stop, the next trial is rejected once.
                    if lands && h < h_prop {
                        h_new = h_new.max(h_prop);
                    }
                    h_prop = h_new.min(opts.h_max);
                    last_rejected = false;
                    if let Control::Stop(reason) = observer(t, y, lands) {
                        return Err(IntegrateError::Stopped { t, reason });
                    }
                }
                Trial::Err(err) => {
                    last_non_finite = None;
                    stats.rejected += 1;
                    h_prop = h * (SAFETY / err.powf(EXPO1)).max(FAC_MIN);
                    last_rejected = true;
                }
                Trial::NonFinite {
                    t: t_bad,
                    index,
                    value,
                } => {
                    last_non_finite = Some((t_bad, index, value));
                    stats.rejected += 1;
                    h_prop = h * FAC_MIN;
                    last_rejected = true;
                }
            }
        }
    }
    Ok(stats)
}
