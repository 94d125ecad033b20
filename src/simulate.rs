//! One simulation of one model of a scenario: actuation mode, initial state, step choice,
//! sampling, metrics. It ties the arm to an integrator and knows nothing of sweeps or backends.

use crate::arm::lanes::{F64x4, Lane};
use crate::arm::{modes, ArmParams, Chain, CompiledChain, CompiledWorkspace, Workspace};
use crate::config::{self, Config};
use crate::integrate::{integrate, Control, Method, OdeSystem, RhsError};
use crate::metrics::{LinkLimits, Metrics, MetricsAccumulator, Sample};
use crate::trajectory::{Trajectory, TrajectoryError, TrapezoidSpec};
use nalgebra::DMatrix;

/// How the joints are driven.
#[derive(Debug, Clone, PartialEq)]
pub enum Actuation {
    /// `tau = tau_ref(t)`, the rigid model's inverse dynamics (the paper)
    OpenLoop,
    /// `tau = tau_ref + K_p (q_ref - q) + K_d (qd_ref - qd)`, gains per joint
    Pd { kp: Vec<f64>, kd: Vec<f64> },
    /// joints follow `q_ref` exactly; the servo torques are an output
    Prescribed,
}

/// Initial elastic state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Initial {
    /// elastic coordinates in equilibrium under gravity with the joints held at `q_start`
    Static,
    /// elastic coordinates zero (the paper's likely choice)
    Undeformed,
}

/// Step choice of the fixed-step method.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepSize {
    Fixed(f64),
    /// `dt = safety / omega_max` of the linearised model at `t = 0`
    Auto {
        safety: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integrator {
    Rk4(StepSize),
    Dopri5 { rtol: f64, atol: f64 },
}

/// Everything but the model string: one point of a sweep.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub arm: ArmParams,
    pub trajectory: Trajectory,
    pub actuation: Actuation,
    pub integrator: Integrator,
    pub initial: Initial,
    /// s; the horizon (>= 0); metrics of the move use `[0, min(t_f, t_end)]`
    pub t_end: f64,
    /// s; series sampling interval, also a step boundary
    pub sample_dt: f64,
    pub max_steps: usize,
    /// m; tip band for the settling time
    pub settle_band: f64,
    /// tip deflection over link length past which a run is flagged `beyond_validity`
    pub validity_ratio: f64,
}

/// Why a run produced no metrics. A diverged run is an outcome, not an error.
#[derive(Debug, Clone, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Static(#[from] modes::StaticError),
    #[error("model `{model}` has {got} links but the arm has {want}")]
    ModelLength {
        model: String,
        got: usize,
        want: usize,
    },
    #[error("model `{0}`: only the letters R (rigid) and F (flexible) are allowed")]
    ModelLetters(String),
    #[error(
        "static state under gravity: link {link} deflects {deflection:.3} m at its tip, more than \
         its length {length} m; the floating-frame beam is a moderate-deflection model (trusted \
         to about 10 % of the length): stiffen the link, lighten its load, make it \
         `kinematics = \"exact\"` or start `undeformed`"
    )]
    AbsurdStatic {
        link: usize,
        deflection: f64,
        length: f64,
    },
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Completed,
    /// NaN/Inf, a singular mass matrix, a runaway state, or too many steps: metrics are void
    Diverged {
        t: f64,
        reason: String,
    },
}

/// What the run chose and spent.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunStats {
    /// rad/s, highest frequency of the linearised model at t = 0 (0 when not computed)
    pub omega_max: f64,
    /// s, the largest RK4 step (None for Dormand-Prince)
    pub dt: Option<f64>,
    pub steps: usize,
    pub rejected: usize,
    pub rhs_evals: usize,
}

/// The time series of one run: one row per sample (`t` every `sample_dt`, and `t_f`, `t_end`).
#[derive(Debug, Clone, Default)]
pub struct Series {
    pub rows: Vec<Sample>,
}

/// Result of one simulated model.
#[derive(Debug, Clone)]
pub struct ModelRun {
    pub model: String,
    pub flexible: Vec<bool>,
    pub outcome: Outcome,
    /// None when diverged
    pub metrics: Option<Metrics>,
    pub stats: RunStats,
    pub series: Option<Series>,
}

/// Parse a model string (`RF`, `FF`, `RRF`, ...) against the arm's number of links.
pub fn parse_model(model: &str, n_links: usize) -> Result<Vec<bool>, SimError> {
    let flags: Option<Vec<bool>> = model
        .chars()
        .map(|c| match c {
            'R' | 'r' => Some(false),
            'F' | 'f' => Some(true),
            _ => None,
        })
        .collect();
    let flags = flags.ok_or_else(|| SimError::ModelLetters(model.to_string()))?;
    if flags.len() != n_links {
        return Err(SimError::ModelLength {
            model: model.to_string(),
            got: flags.len(),
            want: n_links,
        });
    }
    Ok(flags)
}

/// A state far outside anything the model describes: a joint error above this (rad), or an
/// elastic tip deflection larger than the link itself, is a runaway.
const RUNAWAY_JOINT_ERROR: f64 = 50.0;

/// How a run evaluates the mass matrix and bias: the same model either way (tests/compiled.rs
/// holds them equal to 1e-10 relative on whole runs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RhsForm {
    /// pre-integrated link invariants ([`CompiledChain`]): the fast path
    #[default]
    Compiled,
    /// Gauss-point quadrature of `chain.rs`: the reference the compiled form is tested against (docs/physics.md)
    Points,
}

/// The arm as an ODE `y' = f(t, y)`: `y = [x, xd]`, or `[e, ed]` in prescribed mode.
#[derive(Clone)]
struct ArmOde<'a> {
    chain: &'a Chain,
    rigid: &'a Chain,
    /// the compiled model and rigid chains (None: the point form)
    compiled: Option<(&'a CompiledChain, &'a CompiledChain)>,
    cws: Option<(CompiledWorkspace, CompiledWorkspace)>,
    traj: &'a Trajectory,
    actuation: &'a Actuation,
    ws: Workspace,
    ws_rigid: Workspace,
    m: DMatrix<f64>,
    bias: Vec<f64>,
    forces: Vec<f64>,
    x: Vec<f64>,
    xd: Vec<f64>,
    xdd: Vec<f64>,
    q_ref: Vec<f64>,
    qd_ref: Vec<f64>,
    qdd_ref: Vec<f64>,
    tau: Vec<f64>,
    /// A time inside the current interval between stops: every joint's reference piece is chosen
    /// by it (`Trajectory::eval_on_piece`), never by comparing a stage time with a kink.
    piece_at: f64,
}

impl<'a> ArmOde<'a> {
    fn new(
        chain: &'a Chain,
        rigid: &'a Chain,
        compiled: Option<(&'a CompiledChain, &'a CompiledChain)>,
        traj: &'a Trajectory,
        act: &'a Actuation,
    ) -> Self {
        let (n, nq) = (chain.ndof, chain.n_joints);
        ArmOde {
            chain,
            rigid,
            compiled,
            cws: compiled.map(|(c, r)| (c.workspace(), r.workspace())),
            traj,
            actuation: act,
            ws: chain.workspace(),
            ws_rigid: rigid.workspace(),
            m: DMatrix::zeros(n, n),
            bias: vec![0.0; n],
            forces: vec![0.0; n],
            x: vec![0.0; n],
            xd: vec![0.0; n],
            xdd: vec![0.0; n],
            q_ref: vec![0.0; nq],
            qd_ref: vec![0.0; nq],
            qdd_ref: vec![0.0; nq],
            tau: vec![0.0; nq],
            piece_at: traj.piece_after(0.0),
        }
    }

    fn prescribed(&self) -> bool {
        matches!(self.actuation, Actuation::Prescribed)
    }

    /// Reference and feedforward torque at `t` on the pieces of `piece_at` (rigid inverse
    /// dynamics, evaluated, never interpolated).
    fn reference(&mut self, t: f64) {
        self.traj.eval_on_piece(
            t,
            self.piece_at,
            &mut self.q_ref,
            &mut self.qd_ref,
            &mut self.qdd_ref,
        );
        match (self.compiled, self.cws.as_mut()) {
            (Some((_, rigid)), Some((_, ws))) => {
                rigid.inverse_dynamics(&self.q_ref, &self.qd_ref, &self.qdd_ref, &mut self.tau, ws)
            }
            _ => self.rigid.inverse_dynamics(
                &self.q_ref,
                &self.qd_ref,
                &self.qdd_ref,
                &mut self.tau,
                &mut self.ws_rigid,
            ),
        }
    }

    /// Reference, full coordinates and (outside prescribed mode) the applied joint torques at
    /// `(t, y)`.
    fn state_and_torque(&mut self, t: f64, y: &[f64]) {
        self.reference(t);
        let (n, nq) = (self.chain.ndof, self.chain.n_joints);
        if self.prescribed() {
            let ne = n - nq;
            self.x[..nq].copy_from_slice(&self.q_ref);
            self.xd[..nq].copy_from_slice(&self.qd_ref);
            self.x[nq..].copy_from_slice(&y[..ne]);
            self.xd[nq..].copy_from_slice(&y[ne..]);
        } else {
            self.x.copy_from_slice(&y[..n]);
            self.xd.copy_from_slice(&y[n..]);
            if let Actuation::Pd { kp, kd } = self.actuation {
                for j in 0..nq {
                    self.tau[j] +=
                        kp[j] * (self.q_ref[j] - self.x[j]) + kd[j] * (self.qd_ref[j] - self.xd[j]);
                }
            }
        }
    }

    /// Full coordinates and accelerations at `(t, y)`; leaves `tau` holding the joint torques
    /// (applied, or the servo's in prescribed mode).
    fn evaluate(&mut self, t: f64, y: &[f64]) -> Result<(), RhsError> {
        self.state_and_torque(t, y);
        let (n, nq) = (self.chain.ndof, self.chain.n_joints);
        match (self.compiled, self.cws.as_mut()) {
            (Some((chain, _)), Some((ws, _))) => {
                chain.mass_and_bias(&self.x, &self.xd, self.m.as_mut_slice(), &mut self.bias, ws)
            }
            _ => self.chain.mass_and_bias(
                &self.x,
                &self.xd,
                &mut self.m,
                &mut self.bias,
                &mut self.ws,
            ),
        }
        let tau_applied: &[f64] = if self.prescribed() {
            &[0.0; 4][..nq]
        } else {
            &self.tau
        };
        self.chain
            .applied_forces(&self.x, &self.xd, tau_applied, &mut self.forces);
        for a in 0..n {
            self.forces[a] -= self.bias[a];
        }
        if self.prescribed() {
            // M_ee edd = f_e - M_eq qdd_ref; then the servo torque closes the joint rows.
            let ne = n - nq;
            let mut mee = self.m.view((nq, nq), (ne, ne)).into_owned();
            for a in 0..ne {
                let mut r = self.forces[nq + a];
                for j in 0..nq {
                    r -= self.m[(nq + a, j)] * self.qdd_ref[j];
                }
                self.xdd[nq + a] = r;
            }
            cholesky_solve(mee.as_mut_slice(), ne, &mut self.xdd[nq..]).map_err(|p| {
                RhsError(format!(
                    "elastic mass matrix not positive definite (pivot {p})"
                ))
            })?;
            self.xdd[..nq].copy_from_slice(&self.qdd_ref);
            for j in 0..nq {
                let mut t = -self.forces[j];
                for b in 0..n {
                    t += self.m[(j, b)] * self.xdd[b];
                }
                self.tau[j] = t;
            }
        } else {
            self.xdd.copy_from_slice(&self.forces);
            cholesky_solve(self.m.as_mut_slice(), n, &mut self.xdd)
                .map_err(|p| RhsError(format!("mass matrix not positive definite (pivot {p})")))?;
        }
        Ok(())
    }

    /// Fill a sample at `(t, y)` on the pieces of `piece_at`. Only the prescribed servo torque
    /// needs accelerations (a full evaluation); open loop and PD need the reference and the
    /// state, a quarter of an RK4 step.
    fn sample(&mut self, t: f64, piece_at: f64, y: &[f64], s: &mut Sample) -> Result<(), RhsError> {
        self.piece_at = piece_at;
        if self.prescribed() {
            self.evaluate(t, y)?;
        } else {
            self.state_and_torque(t, y);
        }
        let nq = self.chain.n_joints;
        s.t = t;
        s.q_ref.copy_from_slice(&self.q_ref);
        s.q.copy_from_slice(&self.x[..nq]);
        s.qd.copy_from_slice(&self.xd[..nq]);
        s.tau.copy_from_slice(&self.tau);
        let tip = self.chain.tip_and_deflections(&self.x, &mut s.defl);
        s.tip = [tip.x, tip.y];
        let mut scratch = [0.0; 4];
        let r = self
            .rigid
            .tip_and_deflections(&self.q_ref, &mut scratch[..nq]);
        s.tip_ref = [r.x, r.y];
        self.chain.stresses(&self.x, &mut s.stress);
        Ok(())
    }
}

impl OdeSystem for ArmOde<'_> {
    fn dim(&self) -> usize {
        if self.prescribed() {
            2 * (self.chain.ndof - self.chain.n_joints)
        } else {
            2 * self.chain.ndof
        }
    }

    fn rhs(&mut self, t: f64, y: &[f64], dydt: &mut [f64]) -> Result<(), RhsError> {
        self.evaluate(t, y)?;
        let (n, nq) = (self.chain.ndof, self.chain.n_joints);
        if self.prescribed() {
            let ne = n - nq;
            dydt[..ne].copy_from_slice(&y[ne..]);
            dydt[ne..].copy_from_slice(&self.xdd[nq..]);
        } else {
            dydt[..n].copy_from_slice(&y[n..]);
            dydt[n..].copy_from_slice(&self.xdd);
        }
        Ok(())
    }

    fn enter_interval(&mut self, t_start: f64, t_stop: f64) {
        self.piece_at = 0.5 * (t_start + t_stop);
    }
}

/// In-place Cholesky factorisation and solve of a small symmetric positive definite system,
/// column-major `a` (n x n, overwritten), `b` overwritten by the solution. Err(pivot index)
/// when not positive definite.
// GPU twin: the WGSL kernel's Cholesky must change together with this one.
pub fn cholesky_solve(a: &mut [f64], n: usize, b: &mut [f64]) -> Result<(), usize> {
    // The sizes of the common structures get their own copy with a constant `n` (unrolled
    // loops); the operations, and so the results, are the same for every `n`.
    match n {
        2 => cholesky_body(a, 2, b),
        3 => cholesky_body(a, 3, b),
        4 => cholesky_body(a, 4, b),
        6 => cholesky_body(a, 6, b),
        n => cholesky_body(a, n, b),
    }
}

#[inline(always)]
fn cholesky_body(a: &mut [f64], n: usize, b: &mut [f64]) -> Result<(), usize> {
    let mut bad = None;
    cholesky_lanes(a, n, b, |j, _| {
        bad.get_or_insert(j);
    });
    bad.map_or(Ok(()), Err)
}

/// The fastest rate the PD gains add at `x0`: `max_j (kd_j (M^-1)_jj + sqrt(kp_j (M^-1)_jj))`,
/// with `M^-1` of the whole chain (the joint sees the link's elastic coordinates move with it).
fn pd_rate(chain: &Chain, x0: &[f64], kp: &[f64], kd: &[f64]) -> f64 {
    let n = chain.ndof;
    let mut m = DMatrix::zeros(n, n);
    let mut bias = vec![0.0; n];
    let mut ws = chain.workspace();
    chain.mass_and_bias(x0, &vec![0.0; n], &mut m, &mut bias, &mut ws);
    let mut rate: f64 = 0.0;
    for j in 0..chain.n_joints {
        let mut e = vec![0.0; n];
        e[j] = 1.0;
        if cholesky_solve(m.clone().as_mut_slice(), n, &mut e).is_err() {
            continue;
        }
        let minv = e[j];
        rate = rate.max(kd[j] * minv + (kp[j] * minv).max(0.0).sqrt());
    }
    rate
}

/// Why a configuration does not make a scenario (beyond what the config validation catches).
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
    #[error("actuation.{name}: give one value or one per joint ({n_joints}), got {got}")]
    Gains {
        name: &'static str,
        n_joints: usize,
        got: usize,
    },
}

impl Scenario {
    /// Build the scenario a validated config describes.
    pub fn from_config(cfg: &Config) -> Result<Scenario, ScenarioError> {
        let arm = ArmParams::from_config(&cfg.arm);
        let n = arm.links.len();
        let t = &cfg.trajectory;
        let trajectory = match t.profile {
            config::Profile::Trapezoidal => Trajectory::trapezoidal(
                &t.q_start,
                &t.q_end,
                &TrapezoidSpec {
                    vm: t.vm.as_ref().map(|v| v.to_vec()),
                    t_acc: t.t_acc.as_ref().map(|v| v.to_vec()),
                    t_f: t.t_f.as_ref().map(|v| v.to_vec()),
                },
            )?,
            config::Profile::Quintic => {
                let t_f = t.t_f.as_ref().map(|v| v.to_vec()).unwrap_or_default();
                let t_f = t_f.iter().copied().fold(f64::NAN, f64::max);
                Trajectory::quintic(&t.q_start, &t.q_end, t_f)?
            }
            config::Profile::Table => {
                let file = t.file.clone().unwrap_or_default();
                Trajectory::from_table_csv(&cfg.base_dir.join(file))?
            }
        };
        let gains = |name: &'static str, v: &Option<config::OneOrMany>| {
            let v = v.as_ref().map(|v| v.to_vec()).unwrap_or_else(|| vec![0.0]);
            match v.len() {
                1 => Ok(vec![v[0]; n]),
                k if k == n => Ok(v),
                got => Err(ScenarioError::Gains {
                    name,
                    n_joints: n,
                    got,
                }),
            }
        };
        let a = &cfg.actuation;
        let actuation = match a.mode {
            config::ActuationMode::OpenLoop => Actuation::OpenLoop,
            config::ActuationMode::Pd => Actuation::Pd {
                kp: gains("kp", &a.kp)?,
                kd: gains("kd", &a.kd)?,
            },
            config::ActuationMode::Prescribed => Actuation::Prescribed,
        };
        let s = &cfg.simulation;
        let integrator = match s.integrator {
            config::IntegratorKind::Rk4 => Integrator::Rk4(match s.dt {
                config::StepSize::Fixed(dt) => StepSize::Fixed(dt),
                config::StepSize::Auto(_) => StepSize::Auto {
                    safety: s.dt_safety,
                },
            }),
            config::IntegratorKind::Dopri5 => Integrator::Dopri5 {
                rtol: s.rtol,
                atol: s.atol,
            },
        };
        Ok(Scenario {
            t_end: s.t_end.unwrap_or(trajectory.t_f()),
            arm,
            trajectory,
            actuation,
            integrator,
            initial: match s.initial {
                config::InitialState::Static => Initial::Static,
                config::InitialState::Undeformed => Initial::Undeformed,
            },
            sample_dt: s.sample_dt,
            max_steps: s.max_steps,
            settle_band: cfg.metrics.settle_band,
            validity_ratio: cfg.metrics.validity_ratio,
        })
    }

    /// Model strings from the base: `R` rigid, `F` flexible.
    pub fn simulate(&self, model: &str, record_series: bool) -> Result<ModelRun, SimError> {
        let flexible = parse_model(model, self.arm.links.len())?;
        let chain = Chain::new(&self.arm, &flexible);
        let rigid = Chain::new(&self.arm, &vec![false; flexible.len()]);
        self.simulate_chain(model, flexible, &chain, &rigid, record_series)
    }

    /// The initial coordinates `x0` of `chain` at `q_start`.
    pub fn initial_coordinates(&self, chain: &Chain) -> Result<Vec<f64>, SimError> {
        let q0 = self.trajectory.q_start();
        Ok(match self.initial {
            Initial::Static => static_state(chain, q0)?,
            Initial::Undeformed => {
                let mut x = vec![0.0; chain.ndof];
                x[..q0.len()].copy_from_slice(q0);
                x
            }
        })
    }

    /// The fixed step RK4 would use for `chain` starting at `x0`, and the `omega_max` behind it.
    pub fn step_for(&self, chain: &Chain, x0: &[f64]) -> (f64, f64) {
        let omega = if matches!(self.actuation, Actuation::Prescribed) {
            modes::linearised_frequencies(chain, x0, true)
                .last()
                .copied()
                .unwrap_or(0.0)
        } else {
            modes::omega_max(chain, x0)
        };
        // PD feedback adds joint damping kd: a rate kd_j (M^-1)_jj that can outrun every
        // elastic frequency when a light link sits behind a stiff gain, and RK4 must resolve it.
        let omega = match &self.actuation {
            Actuation::Pd { kp, kd } => omega.max(pd_rate(chain, x0, kp, kd)),
            _ => omega,
        };
        let dt = match self.integrator {
            Integrator::Rk4(StepSize::Fixed(dt)) => dt,
            Integrator::Rk4(StepSize::Auto { safety }) if omega > 0.0 => safety / omega,
            _ => self.sample_dt,
        };
        (dt.min(self.sample_dt), omega)
    }

    /// Step boundaries: the reference's kinks, every sample time, `t_f` and `t_end`. Kink
    /// times are kept bit-exact (a sample time within 1e-12 of a kink yields to it), so that a
    /// step never straddles a kink; which piece a step sees is chosen from the step's interval.
    pub fn stops(&self) -> Vec<f64> {
        let tol = |t: f64| 1e-12 * (1.0 + t.abs());
        let mut stops = self.trajectory.kinks();
        stops.push(self.trajectory.t_f());
        stops.retain(|t| *t >= 0.0 && *t <= self.t_end);
        let k_max = (self.t_end / self.sample_dt + 1e-9).floor() as usize;
        let extra: Vec<f64> = (0..=k_max)
            .map(|k| k as f64 * self.sample_dt)
            .chain(std::iter::once(self.t_end))
            .filter(|t| *t <= self.t_end && !stops.iter().any(|k| (k - t).abs() <= tol(*t)))
            .collect();
        stops.extend(extra);
        stops.sort_by(f64::total_cmp);
        stops.dedup_by(|a, b| (*a - *b).abs() <= tol(*b));
        stops
    }

    fn is_sample_time(&self, t: f64) -> bool {
        let k = (t / self.sample_dt).round();
        (t - k * self.sample_dt).abs() <= 1e-9 * self.sample_dt
            || (t - self.trajectory.t_f()).abs() <= 1e-12 * (1.0 + t)
            || (t - self.t_end).abs() <= 1e-12 * (1.0 + t)
    }

    /// [`simulate`](Self::simulate) with a chosen evaluation of the mass matrix and bias.
    pub fn simulate_form(
        &self,
        model: &str,
        record_series: bool,
        form: RhsForm,
    ) -> Result<ModelRun, SimError> {
        let flexible = parse_model(model, self.arm.links.len())?;
        let chain = Chain::new(&self.arm, &flexible);
        let rigid = Chain::new(&self.arm, &vec![false; flexible.len()]);
        self.simulate_chain_form(model, flexible, &chain, &rigid, record_series, form)
    }

    /// Simulate with prebuilt chains (a sweep builds them once per point and model).
    pub fn simulate_chain(
        &self,
        model: &str,
        flexible: Vec<bool>,
        chain: &Chain,
        rigid: &Chain,
        record_series: bool,
    ) -> Result<ModelRun, SimError> {
        self.simulate_chain_form(
            model,
            flexible,
            chain,
            rigid,
            record_series,
            RhsForm::default(),
        )
    }

    /// [`simulate_chain`](Self::simulate_chain) with a chosen evaluation of `M` and the bias.
    pub fn simulate_chain_form(
        &self,
        model: &str,
        flexible: Vec<bool>,
        chain: &Chain,
        rigid: &Chain,
        record_series: bool,
        form: RhsForm,
    ) -> Result<ModelRun, SimError> {
        let x0 = self.initial_coordinates(chain)?;
        let (dt, omega_max) = self.step_for(chain, &x0);
        // The compiled form has floating-frame links only: a chain with an exact link runs in
        // the point form (docs/physics.md, "Link kinematics: floating or exact").
        let form = if chain.has_exact() {
            RhsForm::Points
        } else {
            form
        };
        let compiled = match form {
            RhsForm::Compiled => Some((CompiledChain::new(chain), CompiledChain::new(rigid))),
            RhsForm::Points => None,
        };
        let mut ode = ArmOde::new(
            chain,
            rigid,
            compiled.as_ref().map(|(c, r)| (c, r)),
            &self.trajectory,
            &self.actuation,
        );
        let mut probe = ode.clone();
        let (n, nq) = (chain.ndof, chain.n_joints);
        let mut y = vec![0.0; ode.dim()];
        if ode.prescribed() {
            y[..n - nq].copy_from_slice(&x0[nq..]);
        } else {
            y[..n].copy_from_slice(&x0);
        }
        let method = match self.integrator {
            Integrator::Rk4(_) => Method::Rk4 { dt },
            Integrator::Dopri5 { rtol, atol } => Method::DormandPrince {
                rtol,
                atol,
                h_max: None,
            },
        };
        let yields: Vec<Option<f64>> = chain.links.iter().map(|l| l.yield_strength).collect();
        // Where the tip comes to rest after the move: the static equilibrium at q_end.
        let x_rest = static_state(chain, self.trajectory.q_end())?;
        let rest = chain.tip_and_deflections(&x_rest, &mut vec![0.0; nq]);
        let mut acc = MetricsAccumulator::new(
            self.trajectory.q_start(),
            self.trajectory.q_end(),
            self.trajectory.t_f().min(self.t_end),
            self.t_end,
            self.settle_band,
            LinkLimits {
                yield_strength: yields,
                lengths: chain.links.iter().map(|l| l.length).collect(),
                validity_ratio: self.validity_ratio,
            },
            [rest.x, rest.y],
        );
        let mut sample = Sample::new(nq);
        let mut series = record_series.then(Series::default);
        let lengths: Vec<f64> = chain.links.iter().map(|l| l.length).collect();
        let stops = self.stops();
        let pieces = SamplePieces::new(self, &stops);
        let mut left = Sample::new(nq);
        let result = integrate(
            &method,
            &mut ode,
            0.0,
            self.t_end,
            &mut y,
            &stops,
            self.max_steps,
            |t, y, at_stop| {
                if let Err(e) = probe.sample(t, pieces.for_sample(t, at_stop), y, &mut sample) {
                    return Control::Stop(e.0);
                }
                if at_stop && t > 0.0 && pieces.on_kink(t) {
                    if let Err(e) = probe.sample(t, pieces.before(t), y, &mut left) {
                        return Control::Stop(e.0);
                    }
                    sample.tau_left.copy_from_slice(&left.tau);
                } else {
                    sample.tau_left.copy_from_slice(&sample.tau);
                }
                for j in 0..nq {
                    if (sample.q[j] - sample.q_ref[j]).abs() > RUNAWAY_JOINT_ERROR {
                        return Control::Stop(format!(
                            "runaway: joint {} is {:.3} rad off its reference",
                            j + 1,
                            sample.q[j] - sample.q_ref[j]
                        ));
                    }
                    if sample.defl[j].abs() > lengths[j] {
                        return Control::Stop(format!(
                            "runaway: link {} deflects {:.3} m, more than its length",
                            j + 1,
                            sample.defl[j]
                        ));
                    }
                }
                acc.observe(&sample);
                if let Some(series) = series.as_mut() {
                    if at_stop && self.is_sample_time(t) {
                        series.rows.push(sample.clone());
                    }
                }
                Control::Continue
            },
        );
        let mut stats = RunStats {
            omega_max,
            dt: matches!(self.integrator, Integrator::Rk4(_)).then_some(dt),
            ..Default::default()
        };
        let (outcome, metrics) = match result {
            Ok(s) => {
                stats.steps = s.steps;
                stats.rejected = s.rejected;
                stats.rhs_evals = s.rhs_evals;
                (Outcome::Completed, Some(acc.finish()))
            }
            Err(e) => (
                Outcome::Diverged {
                    t: e.t().unwrap_or(f64::NAN),
                    reason: e.to_string(),
                },
                None,
            ),
        };
        Ok(ModelRun {
            model: model.to_string(),
            flexible,
            outcome,
            metrics,
            stats,
            series,
        })
    }
}

/// The static equilibrium of `chain` under gravity with the joints held at `q`. A sag past a
/// link's length is no equilibrium of this model, only of its algebra: it is refused (an invalid
/// point) rather than left to diverge at the first step.
pub fn static_state(chain: &Chain, q: &[f64]) -> Result<Vec<f64>, SimError> {
    let x = modes::static_equilibrium(chain, q)?;
    let mut defl = vec![0.0; chain.n_joints];
    chain.tip_and_deflections(&x, &mut defl);
    let absurd = chain
        .links
        .iter()
        .zip(&defl)
        .position(|(link, d)| d.is_nan() || d.abs() > link.length);
    if let Some(j) = absurd {
        return Err(SimError::AbsurdStatic {
            link: j + 1,
            deflection: defl[j],
            length: chain.links[j].length,
        });
    }
    Ok(x)
}

/// `dt = 0.2 / omega_max`: RK4 on this arm is accurate near 0.2/omega_max while it is stable up
/// to 2.83/omega_max; `auto` aims at accuracy, not stability (docs/physics.md, "Time
/// integration").
pub const DEFAULT_DT_SAFETY: f64 = 0.2;

/// The model strings the speed-domain rule needs for an `n`-link arm: all rigid, rigid but
/// the last link, all flexible (`RR`, `RF`, `FF` for two links; `RRF` and `RRRF` are the
/// intermediate models of three and four links). A one-link arm has no intermediate model: its
/// second entry repeats the flexible `F` and the rule compares `R` with `F` only.
pub fn domain_models(n: usize) -> [String; 3] {
    let rigid = "R".repeat(n);
    let semi = format!("{}F", "R".repeat(n.saturating_sub(1)));
    [rigid, semi, "F".repeat(n)]
}

/// The speed-domain decision when the three models it needs are among `runs` and completed.
pub fn domain_of(
    runs: &[ModelRun],
    n_links: usize,
    metric: crate::metrics::DomainMetric,
    eps: f64,
) -> Option<crate::metrics::DomainDecision> {
    let [r, s, f] = domain_models(n_links);
    let find = |name: &str| {
        runs.iter()
            .find(|run| run.model.eq_ignore_ascii_case(name))
            .and_then(|run| run.metrics.as_ref())
    };
    let semi = if n_links > 1 { Some(find(&s)?) } else { None };
    Some(crate::metrics::classify(
        find(&r)?,
        semi,
        find(&f)?,
        metric,
        eps,
    ))
}

// ---------------------------------------------------------------------------------------------
// Batched lanes: several simulations of one structure advanced in lockstep

/// Simulations per batch of [`simulate_lanes`]: one [`F64x4`](crate::arm::lanes::F64x4).
pub const LANES: usize = 4;

/// What lanes in lockstep must share beyond the model's structure (which
/// [`CompiledChain::from_lanes`] checks): the step grid and the kind of actuation. Points with
/// equal keys can usually run as lanes of one batch; [`simulate_lanes`] checks the rest.
pub fn lane_key(scenario: &Scenario, model: &str) -> Option<String> {
    let dt = match scenario.integrator {
        Integrator::Rk4(StepSize::Fixed(dt)) => dt,
        // the step depends on each point's highest frequency
        Integrator::Rk4(StepSize::Auto { .. }) | Integrator::Dopri5 { .. } => return None,
    };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    // A tip mass or inertia adds a mass point or a term: part of the structure.
    let shape: Vec<(usize, Option<usize>, bool, bool)> = (0..scenario.arm.links.len())
        .map(|i| {
            let (l, (m, j)) = (&scenario.arm.links[i], scenario.arm.tip_load(i));
            (l.elements, l.modes, m > 0.0, j > 0.0)
        })
        .collect();
    Some(format!(
        "{model}|{:?}|{}|{:?}|{:?}|{:?}|{}|{:?}|{:?}",
        shape,
        scenario.arm.foreshortening,
        dt.min(scenario.sample_dt).to_bits(),
        bits(&scenario.stops()),
        bits(&scenario.trajectory.kinks()),
        scenario.t_end.to_bits(),
        scenario.max_steps,
        std::mem::discriminant(&scenario.actuation),
    ))
}

/// Which trajectory piece a sample at time `t` evaluates, for the scalar and the lanes runner
/// alike: a sample at a stop reports the right limit (the pieces the next interval's steps use,
/// the same choice as `ArmOde::enter_interval`; past the last stop those after it), and at a
/// kink of the reference, where the torque jumps, also the left limit that closes the integrals
/// over the step ending there. Other stops (sample times) reuse the right limit.
struct SamplePieces<'a> {
    grid: Vec<f64>,
    kinks: Vec<f64>,
    trajectory: &'a crate::trajectory::Trajectory,
}

impl<'a> SamplePieces<'a> {
    fn new(s: &'a Scenario, stops: &[f64]) -> Self {
        SamplePieces {
            grid: crate::integrate::stop_grid(0.0, s.t_end, stops),
            kinks: s.trajectory.kinks(),
            trajectory: &s.trajectory,
        }
    }

    fn for_sample(&self, t: f64, at_stop: bool) -> f64 {
        if !at_stop {
            return t;
        }
        let next = self.grid.partition_point(|&g| g <= t);
        match self.grid.get(next) {
            Some(&b) => 0.5 * (t + b),
            None => self.trajectory.piece_after(t),
        }
    }

    /// The pieces of the interval that ends at the stop `t` (its left limit).
    fn before(&self, t: f64) -> f64 {
        let at = self.grid.partition_point(|&g| g < t);
        0.5 * (self.grid[at.saturating_sub(1)] + t)
    }

    fn on_kink(&self, t: f64) -> bool {
        let tol = 1e-12 * (1.0 + t.abs());
        let i = self.kinks.partition_point(|&k| k < t - tol);
        self.kinks.get(i).is_some_and(|&k| k <= t + tol)
    }
}

/// `model` of every scenario of `points`, metrics only: each result is what
/// [`Scenario::simulate`]`(model, false)` gives for its point (tests/batched.rs holds them
/// equal). Points that share a structure and step grid run [`LANES`] at a time in lockstep
/// (one lane per point, padded by repeating a point); the others, and any lane that fails
/// (diverges, or its mass matrix is not positive definite), run the scalar path on their own.
pub fn simulate_lanes(points: &[&Scenario], model: &str) -> Vec<LaneRun> {
    let mut out: Vec<Option<Result<ModelRun, SimError>>> =
        (0..points.len()).map(|_| None).collect();
    let preps: Vec<Option<LanePrep>> = points.iter().map(|s| LanePrep::new(s, model)).collect();
    // Lanes of one batch: same key, same step and grid (checked on the prepared values).
    let mut groups: Vec<Vec<usize>> = vec![];
    for (i, p) in preps.iter().enumerate() {
        let Some(p) = p else { continue };
        match groups.iter_mut().find(|g| {
            let q = preps[g[0]].as_ref().expect("grouped points are prepared");
            g.len() < LANES
                && q.key == p.key
                && q.dt.to_bits() == p.dt.to_bits()
                && p.compiled.same_structure(&q.compiled)
                && p.compiled_rigid.same_structure(&q.compiled_rigid)
        }) {
            Some(g) => g.push(i),
            None => groups.push(vec![i]),
        }
    }
    for g in groups.into_iter().filter(|g| g.len() > 1) {
        let mut lanes: Vec<usize> = g.clone();
        while lanes.len() < LANES {
            lanes.push(*g.last().expect("non-empty"));
        }
        let prep: Vec<&LanePrep> = lanes
            .iter()
            .map(|&i| preps[i].as_ref().expect("prepared"))
            .collect();
        let runs = run_lanes::<F64x4>(&prep, points[lanes[0]], model);
        if let Some(runs) = runs {
            for (k, run) in runs.into_iter().enumerate().take(g.len()) {
                // a lane that failed reruns alone: its outcome is the scalar path's
                if let Some(run) = run {
                    out[g[k]] = Some(Ok(run));
                }
            }
        }
    }
    out.into_iter()
        .zip(points)
        .map(|(r, s)| match r {
            Some(run) => LaneRun {
                run,
                in_lanes: true,
            },
            None => LaneRun {
                run: s.simulate(model, false),
                in_lanes: false,
            },
        })
        .collect()
}

/// One result of [`simulate_lanes`].
#[derive(Debug)]
pub struct LaneRun {
    pub run: Result<ModelRun, SimError>,
    /// whether it ran as a lane of a batch (else alone, on the scalar path)
    pub in_lanes: bool,
}

/// One point of a batch before its run: the same set-up as
/// [`Scenario::simulate_chain_form`].
struct LanePrep {
    key: String,
    flexible: Vec<bool>,
    chain: Chain,
    rigid: Chain,
    compiled: CompiledChain,
    compiled_rigid: CompiledChain,
    x0: Vec<f64>,
    dt: f64,
    omega_max: f64,
    rest: [f64; 2],
    scenario: Scenario,
}

impl LanePrep {
    /// None where the point takes the scalar path (its own error or outcome included).
    fn new(s: &Scenario, model: &str) -> Option<LanePrep> {
        let key = lane_key(s, model)?;
        let flexible = parse_model(model, s.arm.links.len()).ok()?;
        let chain = Chain::new(&s.arm, &flexible);
        if chain.has_exact() {
            // the lanes run the compiled form, which exact links do not have
            return None;
        }
        let rigid = Chain::new(&s.arm, &vec![false; flexible.len()]);
        let x0 = s.initial_coordinates(&chain).ok()?;
        let (dt, omega_max) = s.step_for(&chain, &x0);
        let x_rest = static_state(&chain, s.trajectory.q_end()).ok()?;
        let rest = chain.tip_and_deflections(&x_rest, &mut vec![0.0; chain.n_joints]);
        let grid = crate::integrate::stop_grid(0.0, s.t_end, &s.stops());
        let sane = dt.is_finite() && dt > 0.0 && s.t_end.is_finite() && grid.len() >= 2;
        if !sane || x0.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(LanePrep {
            key,
            flexible,
            compiled: CompiledChain::new(&chain),
            compiled_rigid: CompiledChain::new(&rigid),
            chain,
            rigid,
            x0,
            dt,
            omega_max,
            rest: [rest.x, rest.y],
            scenario: s.clone(),
        })
    }

    fn accumulator(&self) -> MetricsAccumulator {
        let s = &self.scenario;
        MetricsAccumulator::new(
            s.trajectory.q_start(),
            s.trajectory.q_end(),
            s.trajectory.t_f().min(s.t_end),
            s.t_end,
            s.settle_band,
            LinkLimits {
                yield_strength: self.chain.links.iter().map(|l| l.yield_strength).collect(),
                lengths: self.chain.links.iter().map(|l| l.length).collect(),
                validity_ratio: s.validity_ratio,
            },
            self.rest,
        )
    }
}

/// Joint springs, friction and elastic forces of lanes: [`Chain::applied_forces`] over `L`.
struct LaneForces<L> {
    kf: Vec<L>,
    friction: Vec<L>,
    /// per link: offset, dimension, stiffness (row-major), stiffness-proportional damping
    links: Vec<(usize, usize, Vec<L>, L)>,
}

impl<L: Lane> LaneForces<L> {
    fn new(chains: &[&Chain]) -> Self {
        let c0 = chains[0];
        let s = |f: &dyn Fn(&Chain) -> f64| L::from_fn(|i| f(chains[i]));
        LaneForces {
            kf: (0..c0.n_joints).map(|j| s(&|c| c.kf[j])).collect(),
            friction: (0..c0.n_joints).map(|j| s(&|c| c.friction[j])).collect(),
            links: (0..c0.links.len())
                .map(|i| {
                    let l0 = &c0.links[i];
                    let d = l0.dim;
                    let k = (0..d * d)
                        .map(|ab| s(&|c| c.links[i].stiffness[(ab / d, ab % d)]))
                        .collect();
                    (l0.e_off, d, k, s(&|c| c.links[i].damping_beta))
                })
                .collect(),
        }
    }

    #[inline(always)]
    fn applied(&self, x: &[L], xd: &[L], tau: &[L], out: &mut [L]) {
        for j in 0..self.kf.len() {
            out[j] = tau[j] - self.kf[j] * x[j] - self.friction[j] * xd[j];
        }
        for (o, d, k, beta) in &self.links {
            let (o, d) = (*o, *d);
            for a in 0..d {
                let mut f = L::zero();
                for b in 0..d {
                    f += k[a * d + b] * (x[o + b] + *beta * xd[o + b]);
                }
                out[o + a] = -f;
            }
        }
    }
}

/// The Cholesky factorisation and solve of [`cholesky_solve`] over lanes (`f64` is one lane):
/// the same operations lane by lane. A pivot `j` not positive (or not finite) in lane `i`
/// calls `bad(j, i)`; that lane goes on with meaningless numbers.
#[inline(always)]
fn cholesky_lanes<L: Lane>(a: &mut [L], n: usize, b: &mut [L], mut bad: impl FnMut(usize, usize)) {
    let (a, b) = (&mut a[..n * n], &mut b[..n]);
    for j in 0..n {
        let mut d = a[j + j * n];
        for k in 0..j {
            d -= a[j + k * n] * a[j + k * n];
        }
        for i in 0..L::N {
            let di = d.lane(i);
            if di <= 0.0 || !di.is_finite() {
                bad(j, i);
            }
        }
        let d = d.sqrt();
        a[j + j * n] = d;
        for i in (j + 1)..n {
            let mut s = a[i + j * n];
            for k in 0..j {
                s -= a[i + k * n] * a[j + k * n];
            }
            a[i + j * n] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i + k * n] * b[k];
        }
        b[i] = s / a[i + i * n];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= a[k + i * n] * b[k];
        }
        b[i] = s / a[i + i * n];
    }
}

/// The arm's right-hand side over lanes: [`ArmOde`] with the compiled form, line for line.
struct LaneOde<'a, L: Lane> {
    chain: CompiledChain<L>,
    rigid: CompiledChain<L>,
    cws: CompiledWorkspace<L>,
    rws: CompiledWorkspace<L>,
    forces_of: LaneForces<L>,
    trajs: Vec<&'a Trajectory>,
    prescribed: bool,
    pd: Option<(Vec<L>, Vec<L>)>,
    n: usize,
    nq: usize,
    m: Vec<L>,
    mee: Vec<L>,
    bias: Vec<L>,
    forces: Vec<L>,
    x: Vec<L>,
    xd: Vec<L>,
    xdd: Vec<L>,
    q_ref: Vec<L>,
    qd_ref: Vec<L>,
    qdd_ref: Vec<L>,
    tau: Vec<L>,
    /// one lane's reference, lane-major (`L::N x nq` each)
    rq: Vec<f64>,
    rqd: Vec<f64>,
    rqdd: Vec<f64>,
    piece_at: f64,
    /// lanes whose mass matrix was not positive definite
    failed: Vec<bool>,
}

impl<L: Lane> LaneOde<'_, L> {
    fn dim(&self) -> usize {
        if self.prescribed {
            2 * (self.n - self.nq)
        } else {
            2 * self.n
        }
    }

    #[inline(always)]
    fn reference(&mut self, t: f64) {
        let nq = self.nq;
        for (i, traj) in self.trajs.iter().enumerate() {
            let r = i * nq..(i + 1) * nq;
            traj.eval_on_piece(
                t,
                self.piece_at,
                &mut self.rq[r.clone()],
                &mut self.rqd[r.clone()],
                &mut self.rqdd[r],
            );
        }
        for j in 0..nq {
            self.q_ref[j] = L::from_fn(|i| self.rq[i * nq + j]);
            self.qd_ref[j] = L::from_fn(|i| self.rqd[i * nq + j]);
            self.qdd_ref[j] = L::from_fn(|i| self.rqdd[i * nq + j]);
        }
        self.rigid.inverse_dynamics(
            &self.q_ref,
            &self.qd_ref,
            &self.qdd_ref,
            &mut self.tau,
            &mut self.rws,
        );
    }

    #[inline(always)]
    fn state_and_torque(&mut self, t: f64, y: &[L]) {
        self.reference(t);
        let (n, nq) = (self.n, self.nq);
        if self.prescribed {
            let ne = n - nq;
            self.x[..nq].copy_from_slice(&self.q_ref);
            self.xd[..nq].copy_from_slice(&self.qd_ref);
            self.x[nq..].copy_from_slice(&y[..ne]);
            self.xd[nq..].copy_from_slice(&y[ne..]);
        } else {
            self.x.copy_from_slice(&y[..n]);
            self.xd.copy_from_slice(&y[n..]);
            if let Some((kp, kd)) = &self.pd {
                for j in 0..nq {
                    self.tau[j] +=
                        kp[j] * (self.q_ref[j] - self.x[j]) + kd[j] * (self.qd_ref[j] - self.xd[j]);
                }
            }
        }
    }

    #[inline(always)]
    fn evaluate(&mut self, t: f64, y: &[L]) {
        self.state_and_torque(t, y);
        let (n, nq) = (self.n, self.nq);
        self.chain.mass_and_bias(
            &self.x,
            &self.xd,
            &mut self.m,
            &mut self.bias,
            &mut self.cws,
        );
        let zero = [L::zero(); 4];
        let tau_applied: &[L] = if self.prescribed {
            &zero[..nq]
        } else {
            &self.tau
        };
        self.forces_of
            .applied(&self.x, &self.xd, tau_applied, &mut self.forces);
        for a in 0..n {
            self.forces[a] -= self.bias[a];
        }
        if self.prescribed {
            let ne = n - nq;
            for b in 0..ne {
                for a in 0..ne {
                    self.mee[a + b * ne] = self.m[(nq + a) + (nq + b) * n];
                }
            }
            for a in 0..ne {
                let mut r = self.forces[nq + a];
                for j in 0..nq {
                    r -= self.m[(nq + a) + j * n] * self.qdd_ref[j];
                }
                self.xdd[nq + a] = r;
            }
            let failed = &mut self.failed;
            cholesky_lanes(&mut self.mee, ne, &mut self.xdd[nq..], |_, i| {
                failed[i] = true
            });
            self.xdd[..nq].copy_from_slice(&self.qdd_ref);
            for j in 0..nq {
                let mut t = -self.forces[j];
                for b in 0..n {
                    t += self.m[j + b * n] * self.xdd[b];
                }
                self.tau[j] = t;
            }
        } else {
            self.xdd.copy_from_slice(&self.forces);
            let failed = &mut self.failed;
            cholesky_lanes(&mut self.m, n, &mut self.xdd, |_, i| failed[i] = true);
        }
    }

    #[inline(always)]
    fn rhs(&mut self, t: f64, y: &[L], dydt: &mut [L]) {
        self.evaluate(t, y);
        let (n, nq) = (self.n, self.nq);
        if self.prescribed {
            let ne = n - nq;
            dydt[..ne].copy_from_slice(&y[ne..]);
            dydt[ne..].copy_from_slice(&self.xdd[nq..]);
        } else {
            dydt[..n].copy_from_slice(&y[n..]);
            dydt[n..].copy_from_slice(&self.xdd);
        }
    }

    /// [`ArmOde::sample`] for every lane: the state and torque at `(t, y)` on the pieces of
    /// `piece_at`, then each lane's sample from its own chains. Leaves `piece_at` as it was.
    fn sample(
        &mut self,
        t: f64,
        piece_at: f64,
        y: &[L],
        preps: &[&LanePrep],
        samples: &mut [Sample],
        scratch: &mut [f64],
    ) {
        let keep = self.piece_at;
        self.piece_at = piece_at;
        if self.prescribed {
            self.evaluate(t, y);
        } else {
            self.state_and_torque(t, y);
        }
        self.piece_at = keep;
        let (n, nq) = (self.n, self.nq);
        for (i, (s, p)) in samples.iter_mut().zip(preps).enumerate() {
            s.t = t;
            for j in 0..nq {
                s.q_ref[j] = self.q_ref[j].lane(i);
                s.q[j] = self.x[j].lane(i);
                s.qd[j] = self.xd[j].lane(i);
                s.tau[j] = self.tau[j].lane(i);
            }
            for a in 0..n {
                scratch[a] = self.x[a].lane(i);
            }
            let tip = p.chain.tip_and_deflections(&scratch[..n], &mut s.defl);
            s.tip = [tip.x, tip.y];
            let mut defl = [0.0; 4];
            let r = p.rigid.tip_and_deflections(&s.q_ref, &mut defl[..nq]);
            s.tip_ref = [r.x, r.y];
            p.chain.stresses(&scratch[..n], &mut s.stress);
        }
    }
}

/// Mark the lanes of `v` that hold a non-finite number.
#[inline(always)]
fn mark_non_finite<L: Lane>(v: &[L], failed: &mut [bool]) {
    for x in v {
        for (i, f) in failed.iter_mut().enumerate() {
            if !x.lane(i).is_finite() {
                *f = true;
            }
        }
    }
}

/// Run the `L::N` prepared points `preps` (of `base`'s structure and step grid) in lockstep:
/// [`Scenario::simulate_chain_form`] with the compiled form and RK4, every lane at once. A lane
/// that fails anywhere the scalar path would stop gives None (the caller reruns it alone);
/// None for the whole batch when the lanes do not share a structure.
#[inline(always)]
fn run_lanes<L: Lane>(
    preps: &[&LanePrep],
    base: &Scenario,
    model: &str,
) -> Option<Vec<Option<ModelRun>>> {
    let nl = L::N;
    debug_assert_eq!(preps.len(), nl);
    let chains: Vec<&CompiledChain> = preps.iter().map(|p| &p.compiled).collect();
    let rigids: Vec<&CompiledChain> = preps.iter().map(|p| &p.compiled_rigid).collect();
    let chain = CompiledChain::from_lanes::<L>(&chains)?;
    let rigid = CompiledChain::from_lanes::<L>(&rigids)?;
    let scalar_chains: Vec<&Chain> = preps.iter().map(|p| &p.chain).collect();
    let (n, nq) = (chain.ndof, chain.n_joints);
    let prescribed = matches!(base.actuation, Actuation::Prescribed);
    let pd = match &base.actuation {
        Actuation::Pd { .. } => {
            let gains = |pick: &dyn Fn(&Scenario) -> Option<&Vec<f64>>| -> Option<Vec<L>> {
                let g: Vec<&Vec<f64>> = preps
                    .iter()
                    .map(|p| pick(&p.scenario))
                    .collect::<Option<_>>()?;
                Some((0..nq).map(|j| L::from_fn(|i| g[i][j])).collect())
            };
            let kp = gains(&|s| match &s.actuation {
                Actuation::Pd { kp, .. } => Some(kp),
                _ => None,
            })?;
            let kd = gains(&|s| match &s.actuation {
                Actuation::Pd { kd, .. } => Some(kd),
                _ => None,
            })?;
            Some((kp, kd))
        }
        _ => None,
    };
    let z = |k: usize| vec![L::zero(); k];
    let mut ode = LaneOde {
        cws: chain.workspace(),
        rws: rigid.workspace(),
        chain,
        rigid,
        forces_of: LaneForces::new(&scalar_chains),
        trajs: preps.iter().map(|p| &p.scenario.trajectory).collect(),
        prescribed,
        pd,
        n,
        nq,
        m: z(n * n),
        mee: z(n * n),
        bias: z(n),
        forces: z(n),
        x: z(n),
        xd: z(n),
        xdd: z(n),
        q_ref: z(nq),
        qd_ref: z(nq),
        qdd_ref: z(nq),
        tau: z(nq),
        rq: vec![0.0; nl * nq],
        rqd: vec![0.0; nl * nq],
        rqdd: vec![0.0; nl * nq],
        piece_at: base.trajectory.piece_after(0.0),
        failed: vec![false; nl],
    };
    let dim = ode.dim();
    let mut y = z(dim);
    for a in 0..dim {
        let off = if prescribed { nq } else { 0 };
        if a < n - off {
            y[a] = L::from_fn(|i| preps[i].x0[off + a]);
        }
    }
    let dt = preps[0].dt;
    let mut accs: Vec<MetricsAccumulator> = preps.iter().map(|p| p.accumulator()).collect();
    let mut samples: Vec<Sample> = (0..nl).map(|_| Sample::new(nq)).collect();
    let mut lefts: Vec<Sample> = (0..nl).map(|_| Sample::new(nq)).collect();
    let mut scratch = vec![0.0; n];
    let stops = base.stops();
    let pieces = SamplePieces::new(base, &stops);
    let grid = &pieces.grid;
    // The observer of `simulate_chain_form`, lane by lane; a lane it would stop is marked.
    let mut observe = |ode: &mut LaneOde<L>, t: f64, y: &[L], at_stop: bool| {
        ode.sample(
            t,
            pieces.for_sample(t, at_stop),
            y,
            preps,
            &mut samples,
            &mut scratch,
        );
        let left = at_stop && t > 0.0 && pieces.on_kink(t);
        if left {
            ode.sample(t, pieces.before(t), y, preps, &mut lefts, &mut scratch);
        }
        for i in 0..nl {
            let s = &mut samples[i];
            if left {
                s.tau_left.copy_from_slice(&lefts[i].tau);
            } else {
                s.tau_left.copy_from_slice(&s.tau);
            }
            if ode.failed[i] {
                continue;
            }
            let lengths = &preps[i].chain.links;
            let runaway = (0..nq).any(|j| {
                (s.q[j] - s.q_ref[j]).abs() > RUNAWAY_JOINT_ERROR
                    || s.defl[j].abs() > lengths[j].length
            });
            if runaway {
                ode.failed[i] = true;
                continue;
            }
            accs[i].observe(s);
        }
    };
    observe(&mut ode, 0.0, &y, true);

    // `rk4_run` and `rk4_step` of integrate.rs over lanes, operation for operation.
    let (mut k1, mut k2, mut k3, mut k4) = (z(dim), z(dim), z(dim), z(dim));
    let (mut ytmp, mut ynew) = (z(dim), z(dim));
    let mut steps = 0usize;
    let k = L::splat;
    for seg in grid.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        let ns = crate::integrate::rk4_substeps(b - a, dt);
        let h_seg = (b - a) / ns as f64;
        ode.piece_at = 0.5 * (a + b);
        for i in 0..ns {
            let t = a + i as f64 * h_seg;
            if steps >= base.max_steps {
                return Some(vec![None; nl]);
            }
            let last = i + 1 == ns;
            let t_next = if last { b } else { a + (i + 1) as f64 * h_seg };
            let h = t_next - t;
            let t_half = t + 0.5 * h;
            let t_c1 = crate::integrate::end_stage_time(t_next, last);
            ode.rhs(t, &y, &mut k1);
            for i in 0..dim {
                ytmp[i] = y[i] + k(0.5 * h) * k1[i];
            }
            mark_non_finite(&ytmp, &mut ode.failed);
            ode.rhs(t_half, &ytmp, &mut k2);
            for i in 0..dim {
                ytmp[i] = y[i] + k(0.5 * h) * k2[i];
            }
            mark_non_finite(&ytmp, &mut ode.failed);
            ode.rhs(t_half, &ytmp, &mut k3);
            for i in 0..dim {
                ytmp[i] = y[i] + k(h) * k3[i];
            }
            mark_non_finite(&ytmp, &mut ode.failed);
            ode.rhs(t_c1, &ytmp, &mut k4);
            for i in 0..dim {
                ynew[i] = y[i] + k(h / 6.0) * (k1[i] + k(2.0) * k2[i] + k(2.0) * k3[i] + k4[i]);
            }
            mark_non_finite(&ynew, &mut ode.failed);
            y.copy_from_slice(&ynew);
            steps += 1;
            observe(&mut ode, t_next, &y, last);
            if ode.failed.iter().all(|f| *f) {
                return Some(vec![None; nl]);
            }
        }
    }
    let failed = ode.failed.clone();
    Some(
        accs.into_iter()
            .zip(preps)
            .zip(failed)
            .map(|((acc, p), failed)| {
                (!failed).then(|| ModelRun {
                    model: model.to_string(),
                    flexible: p.flexible.clone(),
                    outcome: Outcome::Completed,
                    metrics: Some(acc.finish()),
                    stats: RunStats {
                        omega_max: p.omega_max,
                        dt: Some(p.dt),
                        steps,
                        rejected: 0,
                        rhs_evals: 4 * steps,
                    },
                    series: None,
                })
            })
            .collect(),
    )
}
