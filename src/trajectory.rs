//! Joint reference motion `q_ref(t)`, `qd_ref(t)`, `qdd_ref(t)`: trapezoidal (paper eq. 1), quintic and tabulated profiles.
//! Knows nothing about arms, integrators or configs: it maps time (s) to joint angles (rad) and says where that map is not smooth.
//!
//! # Profiles
//!
//! * [`Trajectory::trapezoidal`]: per joint, constant acceleration for `t_acc`, cruise at `vm`,
//!   constant deceleration for `t_acc`, ending at `t_f`. Any two of `(vm, t_acc, t_f)` define a joint;
//!   the third follows from `t_acc = t_f - |dq| / vm`, valid only for `|dq|/t_f < vm <= 2|dq|/t_f`
//!   (the upper end is the triangle `t_acc = t_f / 2`; the lower end would need infinite acceleration).
//!   A joint with `dq = 0` stays at rest whatever `vm` is.
//! * [`Trajectory::quintic`]: `q_start + dq (10 s^3 - 15 s^4 + 6 s^5)`, `s = t / t_f`, so that
//!   velocity and acceleration are zero at both ends (peak velocity `15/8 |dq| / t_f` at `t_f / 2`).
//! * [`Trajectory::from_table`] / [`Trajectory::from_table_csv`]: samples at strictly increasing
//!   times `0 <= t_0 < t_1 < ... < t_last`. The interpolant is chosen so that the returned `q`, `qd`
//!   and `qdd` are exact derivatives of one another, whatever columns are given:
//!   - only `q`: a natural cubic spline through `q` (`qdd` continuous and piecewise linear, zero at
//!     the first and last sample);
//!   - `q` and `qd`: a cubic Hermite polynomial per interval (`q`, `qd` match the samples; `qdd`
//!     jumps at the samples);
//!   - `q`, `qd` and `qdd`: a quintic Hermite polynomial per interval (all three match the samples).
//!
//!   Times are used as given, not shifted: before `t_0` the reference holds `q(t_0)` at rest, after
//!   `t_last` it holds `q(t_last)` at rest, and [`Trajectory::t_f`] is `t_last`. A `t_0 < 0` is an error.
//!   A spline through `q` alone generally does not start or end at rest, so the held reference
//!   jumps in velocity at `t_0` and `t_last`; for a rest-to-rest table give `qd` (zero at the ends).
//!
//! Outside `[0, t_f]` every profile holds its end point at rest. [`Trajectory::kinks`] lists the
//! times where the acceleration jumps (or the profile is otherwise non-smooth); a fixed-step
//! integrator that strides across one of them is first order, so integrators put step boundaries on
//! them. A step then evaluates every stage with [`Trajectory::eval_on_piece`], each joint's piece
//! chosen by a time inside the step rather than by comparing the stage time with each joint's own
//! kink: two joints' kinks a rounding error apart (equal travels computed as `1.6 - 0.4` and `1.2`)
//! are one step boundary, and a stage on that boundary must see both joints on the step's side.
//!
//! # Table CSV format
//!
//! A header row naming the columns `t`, `q_1..q_n` (1-based, no gaps), optionally `qd_1..qd_n`
//! and `qdd_1..qdd_n` (all joints or none of each kind; `qdd` needs `qd`), in any order. Whitespace
//! around fields is ignored, lines starting with `#` are comments. Unknown columns are errors, so
//! that a misspelt `qd1` is not silently dropped.

use std::fmt;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

/// Everything that can be wrong with a trajectory description. Joints are numbered from 1.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    #[error("a trajectory needs at least one joint, but q_start and q_end are empty")]
    NoJoints,
    #[error(
        "q_start has {q_start} values but q_end has {q_end}; give one value per joint in both"
    )]
    JointCountMismatch { q_start: usize, q_end: usize },
    #[error(
        "{name} has {len} values; give 1 (shared by all joints) or {n_joints} (one per joint)"
    )]
    SpecLength {
        name: &'static str,
        len: usize,
        n_joints: usize,
    },
    #[error(
        "exactly two of vm, t_acc, t_f must be given (the third is derived), but {count} given: {given}"
    )]
    SpecCount { count: usize, given: String },
    #[error("joint {joint}: {name} = {value} is not a finite number")]
    NonFinite {
        joint: usize,
        name: &'static str,
        value: f64,
    },
    #[error("joint {joint}: vm = {} rad/s must be > 0", sig(*.vm))]
    NonPositiveVm { joint: usize, vm: f64 },
    #[error("joint {joint}: t_f = {} s must be > 0", sig(*.t_f))]
    NonPositiveTf { joint: usize, t_f: f64 },
    #[error("t_f = {} s must be a finite number > 0", sig(*.t_f))]
    NonPositiveSharedTf { t_f: f64 },
    #[error("joint {joint}: t_acc = {} s must be >= 0", sig(*.t_acc))]
    NegativeTacc { joint: usize, t_acc: f64 },
    #[error(
        "joint {joint}: t_acc = 0 s would need an infinite acceleration for a joint that moves (dq = {} rad); give t_acc > 0",
        sig(*.dq)
    )]
    ZeroTacc { joint: usize, dq: f64 },
    #[error(
        "joint {joint}: t_acc = {} s exceeds t_f/2 = {} s (t_f = {} s): the acceleration and deceleration ramps would overlap",
        sig(*.t_acc), sig(*.t_f / 2.0), sig(*.t_f)
    )]
    TaccAboveHalfTf { joint: usize, t_acc: f64, t_f: f64 },
    #[error(
        "joint {joint}: vm = {} rad/s is outside the valid range |dq|/t_f < vm <= 2|dq|/t_f = ({}, {}] rad/s (dq = {} rad, t_f = {} s)",
        sig(*.vm), sig(*.lower), sig(*.upper), sig(*.dq), sig(*.t_f)
    )]
    VmOutOfRange {
        joint: usize,
        vm: f64,
        lower: f64,
        upper: f64,
        dq: f64,
        t_f: f64,
    },
    #[error(
        "joint {joint}: t_acc = {} s is outside the valid range 0 < t_acc <= |dq|/vm = {} s (vm = {} rad/s, dq = {} rad): the ramps would overlap before reaching vm",
        sig(*.t_acc), sig(*.t_acc_max), sig(*.vm), sig(*.dq)
    )]
    TaccTooLongForVm {
        joint: usize,
        t_acc: f64,
        t_acc_max: f64,
        vm: f64,
        dq: f64,
    },
    #[error("cannot open trajectory table {}: {source}", .path.display())]
    TableOpen {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{} line {line}: {reason}", .path.display())]
    TableRead {
        path: PathBuf,
        line: u64,
        reason: String,
    },
    #[error(
        "{}: bad header: {problem}; expected columns t, q_1..q_n and optionally qd_1..qd_n, qdd_1..qdd_n",
        .path.display()
    )]
    TableHeader { path: PathBuf, problem: String },
    #[error(
        "{} line {line} (data row {row}), column {column}: `{field}` is not a number",
        .path.display()
    )]
    TableParse {
        path: PathBuf,
        line: u64,
        row: usize,
        column: String,
        field: String,
    },
    #[error("{at}, column {column}: {value} is not a finite number")]
    TableNonFinite {
        at: String,
        column: String,
        value: f64,
    },
    #[error("{origin}: a table needs at least 2 samples, got {count}")]
    TableTooShort { origin: String, count: usize },
    #[error(
        "{at}: t = {} s does not exceed the previous time {} s; table times must be strictly increasing",
        sig(*.t), sig(*.t_prev)
    )]
    TableTimeNotIncreasing { at: String, t_prev: f64, t: f64 },
    #[error(
        "{at}: the first time t = {} s is negative; table times must start at t >= 0",
        sig(*.t)
    )]
    TableNegativeStart { at: String, t: f64 },
    #[error("table shape: {what}")]
    TableShape { what: String },
}

/// A number shown with 5 significant digits and trailing zeros dropped, so that error messages
/// carry enough digits to see why a bound failed without 17-digit noise (and a mass computed as
/// a ratio shows as `0.5`, not `0.4999968000000001`).
pub struct Sig(pub f64);

/// `value` as [`Sig`] shows it.
pub fn sig(value: f64) -> Sig {
    Sig(value)
}

impl fmt::Display for Sig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const DIGITS: i32 = 5;
        let v = self.0;
        if v == 0.0 || !v.is_finite() {
            return write!(f, "{v}");
        }
        let exponent = v.abs().log10().floor() as i32;
        let text = if (-4..=5).contains(&exponent) {
            let decimals = (DIGITS - 1 - exponent).max(0) as usize;
            trim_zeros(&format!("{v:.decimals$}"))
        } else {
            let formatted = format!("{:.*e}", (DIGITS - 1) as usize, v);
            match formatted.split_once('e') {
                Some((mantissa, exp)) => format!("{}e{exp}", trim_zeros(mantissa)),
                None => formatted,
            }
        };
        f.write_str(&text)
    }
}

fn trim_zeros(text: &str) -> String {
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text.to_string()
    }
}

/// Given per-joint trapezoid parameters: each Option is None (not given), or a Vec of length 1
/// (shared by all joints) or n (per joint). Units: vm rad/s, t_acc s, t_f s.
#[derive(Debug, Clone, Default)]
pub struct TrapezoidSpec {
    pub vm: Option<Vec<f64>>,
    pub t_acc: Option<Vec<f64>>,
    pub t_f: Option<Vec<f64>>,
}

/// Resolved per-joint trapezoid: all three quantities known (vm rad/s, t_acc s, t_f s).
/// A joint that does not move reports `vm = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTrapezoid {
    pub vm: f64,
    pub t_acc: f64,
    pub t_f: f64,
}

/// Which one-sided limit [`Trajectory::eval_side`] returns when `t` falls exactly on a kink.
/// Everywhere else both give the same value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The limit from earlier times: what a step that ends at `t` sees.
    Before,
    /// The limit from later times: what a step that starts at `t` sees. [`Trajectory::eval`] uses this.
    After,
}

impl Side {
    /// Whether `t` lies in the piece that ends at `knot`, with a `t` on the knot itself counted
    /// to the piece on this side.
    #[inline]
    fn ends_by(self, t: f64, knot: f64) -> bool {
        match self {
            Side::Before => t <= knot,
            Side::After => t < knot,
        }
    }
}

/// A reference joint motion for `n_joints` joints.
#[derive(Debug, Clone)]
pub struct Trajectory {
    q_start: Vec<f64>,
    q_end: Vec<f64>,
    t_f: f64,
    profile: Profile,
}

#[derive(Debug, Clone)]
enum Profile {
    Trapezoid {
        ramps: Vec<JointRamp>,
        resolved: Vec<JointTrapezoid>,
    },
    Quintic,
    Table(PiecewisePolynomial),
}

/// One joint of a trapezoid, in the form `eval` needs.
#[derive(Debug, Clone, Copy)]
struct JointRamp {
    /// +1 or -1 for a moving joint, 0 for one at rest.
    direction: f64,
    vm: f64,
    t_acc: f64,
    t_f: f64,
    /// Magnitude of the acceleration, vm / t_acc (rad/s^2).
    accel: f64,
}

/// Per-interval polynomials `sum_i c[i] s^i`, `s = t - knots[k]`, degree <= 5.
#[derive(Debug, Clone)]
struct PiecewisePolynomial {
    knots: Vec<f64>,
    n_joints: usize,
    /// `coeffs[k * n_joints + j]`: joint `j` on interval `[knots[k], knots[k + 1]]`, so that one
    /// interval search serves all joints and their coefficients are adjacent in memory.
    coeffs: Vec<[f64; 6]>,
    /// Whether the samples gave `qd` (else the velocities are the spline's).
    qd_given: bool,
}

/// How a table starts: see [`Trajectory::table_start`].
#[derive(Debug, Clone, PartialEq)]
pub struct TableStart {
    /// s, the first sample's time.
    pub t_0: f64,
    /// rad/s, each joint's reference velocity just after `t_0`.
    pub qd: Vec<f64>,
    /// Whether the table gave `qd` columns (else `qd` is the natural spline's).
    pub qd_given: bool,
    /// rad/s, each joint's largest distance from its first sample over the table's duration: a
    /// scale against which `qd` is large or small.
    pub mean_speed: Vec<f64>,
}

/// Which of the three trapezoid quantities were given, with their values for one joint.
#[derive(Debug, Clone, Copy)]
enum GivenPair {
    VmTf { vm: f64, t_f: f64 },
    TaccTf { t_acc: f64, t_f: f64 },
    VmTacc { vm: f64, t_acc: f64 },
}

/// Relative slack on the triangle bound `vm <= 2|dq|/t_f`: the triangle reached through
/// different formulas (given `t_acc = t_f/2`, or given `vm = 2|dq|/t_f`) differs by a few ulps,
/// and the triangle is a valid profile.
const TRIANGLE_SLACK: f64 = 4.0 * f64::EPSILON;

/// Kinks closer than `KINK_MERGE_REL * (1 + |t|)` to `t` count as at `t` when
/// [`Trajectory::piece_after`] looks for the pieces that follow it: the same relative distance
/// below which step boundaries are merged into one, so that a boundary and the kinks it stands for
/// are on one side.
pub const KINK_MERGE_REL: f64 = 1e-12;

impl Trajectory {
    /// Trapezoidal velocity profile per joint (paper eq. 1) from `q_start` to `q_end` (rad).
    /// Exactly two of `spec.vm`, `spec.t_acc`, `spec.t_f` must be given; the third is derived per joint.
    pub fn trapezoidal(
        q_start: &[f64],
        q_end: &[f64],
        spec: &TrapezoidSpec,
    ) -> Result<Self, TrajectoryError> {
        let n = joint_count(q_start, q_end)?;
        let vm = spec_values("vm", spec.vm.as_deref(), n)?;
        let t_acc = spec_values("t_acc", spec.t_acc.as_deref(), n)?;
        let t_f = spec_values("t_f", spec.t_f.as_deref(), n)?;

        let given: Vec<&str> = [
            ("vm", vm.is_some()),
            ("t_acc", t_acc.is_some()),
            ("t_f", t_f.is_some()),
        ]
        .iter()
        .filter(|(_, is_given)| *is_given)
        .map(|(name, _)| *name)
        .collect();
        if given.len() != 2 {
            return Err(TrajectoryError::SpecCount {
                count: given.len(),
                given: if given.is_empty() {
                    "none".to_string()
                } else {
                    given.join(", ")
                },
            });
        }

        let pairs: Vec<GivenPair> = (0..n)
            .map(|j| {
                let joint = j + 1;
                let value_of =
                    |values: Option<&[f64]>, name: &'static str| -> Result<f64, TrajectoryError> {
                        let values = values.expect("checked above: this quantity is given");
                        let value = if values.len() == 1 {
                            values[0]
                        } else {
                            values[j]
                        };
                        finite(joint, name, value)
                    };
                let pair = match (vm, t_acc, t_f) {
                    (Some(_), None, Some(_)) => GivenPair::VmTf {
                        vm: value_of(vm, "vm")?,
                        t_f: value_of(t_f, "t_f")?,
                    },
                    (None, Some(_), Some(_)) => GivenPair::TaccTf {
                        t_acc: value_of(t_acc, "t_acc")?,
                        t_f: value_of(t_f, "t_f")?,
                    },
                    _ => GivenPair::VmTacc {
                        vm: value_of(vm, "vm")?,
                        t_acc: value_of(t_acc, "t_acc")?,
                    },
                };
                check_signs(joint, pair)?;
                Ok(pair)
            })
            .collect::<Result<_, TrajectoryError>>()?;

        let mut resolved: Vec<Option<JointTrapezoid>> = vec![None; n];
        for j in 0..n {
            let joint = j + 1;
            finite(joint, "q_start", q_start[j])?;
            finite(joint, "q_end", q_end[j])?;
            let dq = q_end[j] - q_start[j];
            if dq != 0.0 {
                resolved[j] = Some(resolve_moving_joint(joint, dq, pairs[j])?);
            }
        }

        // A joint at rest has no profile of its own; it borrows what was not given from the
        // longest moving joint, so that a sweep reports numbers that belong to this motion.
        let longest_moving =
            resolved
                .iter()
                .flatten()
                .copied()
                .fold(None, |best: Option<JointTrapezoid>, joint| match best {
                    Some(b) if b.t_f >= joint.t_f => Some(b),
                    _ => Some(joint),
                });
        let resolved: Vec<JointTrapezoid> = resolved
            .iter()
            .zip(&pairs)
            .map(|(moving, pair)| match moving {
                Some(joint) => *joint,
                None => resolve_resting_joint(*pair, longest_moving),
            })
            .collect();

        let ramps = resolved
            .iter()
            .enumerate()
            .map(|(j, joint)| {
                let dq = q_end[j] - q_start[j];
                if dq == 0.0 {
                    JointRamp {
                        direction: 0.0,
                        vm: 0.0,
                        t_acc: joint.t_acc,
                        t_f: joint.t_f,
                        accel: 0.0,
                    }
                } else {
                    JointRamp {
                        direction: dq.signum(),
                        vm: joint.vm,
                        t_acc: joint.t_acc,
                        t_f: joint.t_f,
                        accel: joint.vm / joint.t_acc,
                    }
                }
            })
            .collect();
        let t_f = resolved.iter().map(|joint| joint.t_f).fold(0.0, f64::max);
        Ok(Trajectory {
            q_start: q_start.to_vec(),
            q_end: q_end.to_vec(),
            t_f,
            profile: Profile::Trapezoid { ramps, resolved },
        })
    }

    /// Quintic rest-to-rest motion from `q_start` to `q_end` (rad) in `t_f` (s): zero velocity and
    /// acceleration at both ends.
    pub fn quintic(q_start: &[f64], q_end: &[f64], t_f: f64) -> Result<Self, TrajectoryError> {
        let n = joint_count(q_start, q_end)?;
        for j in 0..n {
            finite(j + 1, "q_start", q_start[j])?;
            finite(j + 1, "q_end", q_end[j])?;
        }
        // `!(t_f > 0)` also rejects NaN.
        if !(t_f > 0.0 && t_f.is_finite()) {
            return Err(TrajectoryError::NonPositiveSharedTf { t_f });
        }
        Ok(Trajectory {
            q_start: q_start.to_vec(),
            q_end: q_end.to_vec(),
            t_f,
            profile: Profile::Quintic,
        })
    }

    /// The number of joints a table CSV describes (its `q_1..q_n` columns), from the header
    /// alone: a config can be checked against its arm without reading every sample.
    pub fn table_joint_count(path: &Path) -> Result<usize, TrajectoryError> {
        let (_, _, columns) = open_table(path)?;
        Ok(columns.q.len())
    }

    /// Tabulated motion read from a CSV file (format in the module docs).
    pub fn from_table_csv(path: &Path) -> Result<Self, TrajectoryError> {
        let (mut reader, header, columns) = open_table(path)?;
        let n = columns.q.len();
        let mut t = Vec::new();
        let mut q = vec![Vec::new(); n];
        let mut qd = columns.qd.as_ref().map(|_| vec![Vec::new(); n]);
        let mut qdd = columns.qdd.as_ref().map(|_| vec![Vec::new(); n]);
        let mut lines = Vec::new();
        for (row_index, record) in reader.records().enumerate() {
            let record = record.map_err(|err| csv_error(path, &err))?;
            let line = record.position().map_or(0, |pos| pos.line());
            let row = row_index + 1;
            let value = |column: usize| -> Result<f64, TrajectoryError> {
                let field = record.get(column).unwrap_or("");
                let value: f64 = field.parse().map_err(|_| TrajectoryError::TableParse {
                    path: path.to_path_buf(),
                    line,
                    row,
                    column: header[column].to_string(),
                    field: field.to_string(),
                })?;
                if value.is_finite() {
                    Ok(value)
                } else {
                    Err(TrajectoryError::TableNonFinite {
                        at: csv_location(path, line, row),
                        column: header[column].to_string(),
                        value,
                    })
                }
            };
            t.push(value(columns.t)?);
            for (samples, &column) in q.iter_mut().zip(&columns.q) {
                samples.push(value(column)?);
            }
            if let (Some(qd), Some(qd_columns)) = (qd.as_mut(), columns.qd.as_ref()) {
                for (samples, &column) in qd.iter_mut().zip(qd_columns) {
                    samples.push(value(column)?);
                }
            }
            if let (Some(qdd), Some(qdd_columns)) = (qdd.as_mut(), columns.qdd.as_ref()) {
                for (samples, &column) in qdd.iter_mut().zip(qdd_columns) {
                    samples.push(value(column)?);
                }
            }
            lines.push(line);
        }
        let origin = path.display().to_string();
        build_table(t, q, qd, qdd, &origin, &|k| {
            csv_location(path, lines[k], k + 1)
        })
    }

    /// Tabulated motion from samples: `t[k]` (s), `q[j][k]` joint `j` at sample `k` (rad), and
    /// optionally `qd[j][k]` (rad/s) and `qdd[j][k]` (rad/s^2). `qdd` needs `qd`.
    pub fn from_table(
        t: Vec<f64>,
        q: Vec<Vec<f64>>,
        qd: Option<Vec<Vec<f64>>>,
        qdd: Option<Vec<Vec<f64>>>,
    ) -> Result<Self, TrajectoryError> {
        check_table_shape(&t, &q, "q")?;
        if let Some(qd) = &qd {
            check_table_shape(&t, qd, "qd")?;
            if qd.len() != q.len() {
                return Err(TrajectoryError::TableShape {
                    what: format!("qd has {} joints but q has {}", qd.len(), q.len()),
                });
            }
        }
        if let Some(qdd) = &qdd {
            check_table_shape(&t, qdd, "qdd")?;
            if qdd.len() != q.len() {
                return Err(TrajectoryError::TableShape {
                    what: format!("qdd has {} joints but q has {}", qdd.len(), q.len()),
                });
            }
            if qd.is_none() {
                return Err(TrajectoryError::TableShape {
                    what: "qdd is given without qd; give both or only qd".to_string(),
                });
            }
        }
        let sample = |k: usize| format!("table sample {k}");
        for (k, &time) in t.iter().enumerate() {
            if !time.is_finite() {
                return Err(TrajectoryError::TableNonFinite {
                    at: sample(k),
                    column: "t".to_string(),
                    value: time,
                });
            }
        }
        for (kind, values) in [("q", Some(&q)), ("qd", qd.as_ref()), ("qdd", qdd.as_ref())] {
            for (j, samples) in values.into_iter().flatten().enumerate() {
                if let Some(k) = samples.iter().position(|v| !v.is_finite()) {
                    return Err(TrajectoryError::TableNonFinite {
                        at: sample(k),
                        column: format!("{kind}_{}", j + 1),
                        value: samples[k],
                    });
                }
            }
        }
        build_table(t, q, qd, qdd, "table", &sample)
    }

    pub fn n_joints(&self) -> usize {
        self.q_start.len()
    }

    /// End of motion (s): the largest joint `t_f` for a trapezoid, the last time of a table.
    pub fn t_f(&self) -> f64 {
        self.t_f
    }

    pub fn q_start(&self) -> &[f64] {
        &self.q_start
    }

    pub fn q_end(&self) -> &[f64] {
        &self.q_end
    }

    /// Reference position, velocity and acceleration at time `t` (any `t`: before 0 holds
    /// `q_start` at rest, after `t_f` holds `q_end` at rest). Slices have length `n_joints`.
    /// Cheap and allocation-free. On a kink it returns the limit from later times
    /// ([`Side::After`]); a step that ends on a kink must use [`Trajectory::eval_side`] with
    /// [`Side::Before`] for its last stage, or it sees the next piece's acceleration.
    #[inline]
    pub fn eval(&self, t: f64, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]) {
        self.eval_side(t, Side::After, q, qd, qdd);
    }

    /// As [`Trajectory::eval`], with the one-sided limit at a kink chosen by `side`. For the choice
    /// to matter `t` must be the kink time exactly as [`Trajectory::kinks`] returned it.
    pub fn eval_side(&self, t: f64, side: Side, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]) {
        let n = self.n_joints();
        debug_assert!(
            q.len() == n && qd.len() == n && qdd.len() == n,
            "eval needs slices of length n_joints = {n}"
        );
        match &self.profile {
            Profile::Trapezoid { ramps, .. } => {
                for (j, ramp) in ramps.iter().enumerate() {
                    let (qj, qdj, qddj) = ramp.eval(t, side, self.q_start[j], self.q_end[j]);
                    q[j] = qj;
                    qd[j] = qdj;
                    qdd[j] = qddj;
                }
            }
            Profile::Quintic => self.eval_quintic(t, q, qd, qdd),
            Profile::Table(table) => table.eval(t, side, &self.q_start, &self.q_end, q, qd, qdd),
        }
    }

    /// Reference at `t` on the piece of every joint that contains `piece_at`: each joint's piece
    /// (rest, accelerate, cruise, decelerate, hold, or a table interval) is chosen by `piece_at`
    /// and its polynomial is evaluated at `t`. A step over `[a, b]` passes a time inside it (its
    /// midpoint), so that all its stages, those at `a` and `b` included, see the piece of the step
    /// for every joint even where a joint's own kink lies a rounding error away from `a` or `b`;
    /// `t` may then lie outside the piece by that rounding error, where its polynomial continues
    /// smoothly. `piece_at` must not be a kink itself (then [`Side::After`] decides).
    pub fn eval_on_piece(
        &self,
        t: f64,
        piece_at: f64,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) {
        match &self.profile {
            Profile::Trapezoid { ramps, .. } => {
                for (j, ramp) in ramps.iter().enumerate() {
                    let (qj, qdj, qddj) =
                        ramp.eval_on_piece(t, piece_at, self.q_start[j], self.q_end[j]);
                    q[j] = qj;
                    qd[j] = qdj;
                    qdd[j] = qddj;
                }
            }
            // Smooth on [0, t_f] and continuous in q, qd, qdd at both ends: no piece to choose.
            Profile::Quintic => self.eval_quintic(t, q, qd, qdd),
            Profile::Table(table) => {
                table.eval_on_piece(t, piece_at, &self.q_start, &self.q_end, q, qd, qdd)
            }
        }
    }

    /// A time inside the pieces that follow `t` for every joint, for [`Trajectory::eval_on_piece`]:
    /// the right limit at `t`, with kinks within [`KINK_MERGE_REL`] of `t` counted as passed. It is
    /// the midpoint between `t` and the next kink beyond that, or `t + 1 + |t|` past the last.
    pub fn piece_after(&self, t: f64) -> f64 {
        let beyond = t + KINK_MERGE_REL * (1.0 + t.abs());
        let next = match &self.profile {
            Profile::Trapezoid { ramps, .. } => ramps
                .iter()
                .filter(|ramp| ramp.direction != 0.0)
                .flat_map(|ramp| [0.0, ramp.t_acc, ramp.t_f - ramp.t_acc, ramp.t_f])
                .chain([0.0, self.t_f])
                .filter(|&k| k > beyond)
                .min_by(f64::total_cmp),
            Profile::Quintic => [0.0, self.t_f].into_iter().find(|&k| k > beyond),
            Profile::Table(table) => {
                let i = table.knots.partition_point(|&k| k <= beyond);
                table.knots.get(i).copied()
            }
        };
        match next {
            Some(k) => 0.5 * (t + k),
            None => t + 1.0 + t.abs(),
        }
    }

    fn eval_quintic(&self, t: f64, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]) {
        // Velocity and acceleration vanish at both ends, so holding outside [0, t_f] is continuous
        // in q, qd and qdd and no one-sided choice is needed.
        let s = (t / self.t_f).clamp(0.0, 1.0);
        let shape = s * s * s * (10.0 + s * (-15.0 + 6.0 * s));
        let shape_d = s * s * (30.0 + s * (-60.0 + 30.0 * s)) / self.t_f;
        let shape_dd = s * (60.0 + s * (-180.0 + 120.0 * s)) / (self.t_f * self.t_f);
        for j in 0..self.n_joints() {
            let dq = self.q_end[j] - self.q_start[j];
            q[j] = if s >= 1.0 {
                self.q_end[j]
            } else {
                self.q_start[j] + dq * shape
            };
            qd[j] = dq * shape_d;
            qdd[j] = dq * shape_dd;
        }
    }

    /// Sorted, de-duplicated times in `[0, t_f]` where the reference acceleration is discontinuous
    /// (or the profile otherwise non-smooth): for a trapezoid `0, t_acc, t_f - t_acc, t_f` of every
    /// For a table, its first time and the velocity the reference starts with there (`None` for
    /// the trapezoid and the quintic, which start at rest). The reference holds still before
    /// `t_0`, so a velocity that is not zero is a jump that an arm starting at rest lags behind;
    /// a spline through positions alone generally starts with one.
    pub fn table_start(&self) -> Option<TableStart> {
        let Profile::Table(table) = &self.profile else {
            return None;
        };
        let n = self.n_joints();
        let t_0 = table.knots[0];
        let duration = table.knots[table.knots.len() - 1] - t_0;
        let qd = table.coeffs[..n].iter().map(|c| c[1]).collect();
        let mean_speed = (0..n)
            .map(|j| {
                let q0 = self.q_start[j];
                let far = table
                    .coeffs
                    .chunks(n)
                    .map(|interval| (interval[j][0] - q0).abs())
                    .fold((self.q_end[j] - q0).abs(), f64::max);
                far / duration
            })
            .collect();
        Some(TableStart {
            t_0,
            qd,
            qd_given: table.qd_given,
            mean_speed,
        })
    }

    /// moving joint (and `0`, `t_f` always); for quintic `0` and `t_f`; for a table every sample time.
    /// Duplicates are removed only when exactly equal: merging near-equal times would put a
    /// boundary on the wrong side of a real jump.
    pub fn kinks(&self) -> Vec<f64> {
        let mut kinks = match &self.profile {
            Profile::Trapezoid { ramps, .. } => {
                let mut kinks = vec![0.0, self.t_f];
                for ramp in ramps.iter().filter(|ramp| ramp.direction != 0.0) {
                    kinks.extend([0.0, ramp.t_acc, ramp.t_f - ramp.t_acc, ramp.t_f]);
                }
                kinks
            }
            Profile::Quintic => vec![0.0, self.t_f],
            Profile::Table(table) => table.knots.clone(),
        };
        kinks.sort_by(f64::total_cmp);
        kinks.dedup();
        kinks
    }

    /// For trapezoids: the resolved per-joint quantities (so a sweep can output the derived one);
    /// None for other profiles.
    pub fn trapezoid(&self) -> Option<&[JointTrapezoid]> {
        match &self.profile {
            Profile::Trapezoid { resolved, .. } => Some(resolved),
            _ => None,
        }
    }
}

/// The pieces of one joint's trapezoid, in time order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RampPiece {
    Rest,
    Accelerate,
    Cruise,
    Decelerate,
    Hold,
}

impl JointRamp {
    /// The piece `t` falls in, a `t` on a kink counted to the piece on `side`.
    #[inline]
    fn piece(&self, t: f64, side: Side) -> RampPiece {
        if self.direction == 0.0 || side.ends_by(t, 0.0) {
            RampPiece::Rest
        } else if side.ends_by(t, self.t_acc) {
            RampPiece::Accelerate
        } else if side.ends_by(t, self.t_f - self.t_acc) {
            RampPiece::Cruise
        } else if side.ends_by(t, self.t_f) {
            RampPiece::Decelerate
        } else {
            RampPiece::Hold
        }
    }

    /// The polynomial of `piece` at `t`, which may lie a rounding error outside the piece.
    #[inline]
    fn eval_piece(&self, piece: RampPiece, t: f64, q_start: f64, q_end: f64) -> (f64, f64, f64) {
        let accel = self.direction * self.accel;
        let vm = self.direction * self.vm;
        match piece {
            RampPiece::Rest => (q_start, 0.0, 0.0),
            RampPiece::Accelerate => (q_start + 0.5 * accel * t * t, accel * t, accel),
            RampPiece::Cruise => (q_start + vm * (t - 0.5 * self.t_acc), vm, 0.0),
            RampPiece::Decelerate => {
                // Written from the end so that q(t_f) is q_end exactly, not up to rounding.
                let remaining = self.t_f - t;
                (
                    q_end - 0.5 * accel * remaining * remaining,
                    accel * remaining,
                    -accel,
                )
            }
            RampPiece::Hold => (q_end, 0.0, 0.0),
        }
    }

    #[inline]
    fn eval(&self, t: f64, side: Side, q_start: f64, q_end: f64) -> (f64, f64, f64) {
        self.eval_piece(self.piece(t, side), t, q_start, q_end)
    }

    /// The piece containing `piece_at`, evaluated at `t` (see [`Trajectory::eval_on_piece`]).
    #[inline]
    fn eval_on_piece(&self, t: f64, piece_at: f64, q_start: f64, q_end: f64) -> (f64, f64, f64) {
        self.eval_piece(self.piece(piece_at, Side::After), t, q_start, q_end)
    }
}

impl PiecewisePolynomial {
    /// The interval containing `piece_at` (or the hold before or after), evaluated at `t`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn eval_on_piece(
        &self,
        t: f64,
        piece_at: f64,
        q_start: &[f64],
        q_end: &[f64],
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) {
        let first = self.knots[0];
        let last = self.knots[self.knots.len() - 1];
        if piece_at < first || piece_at >= last {
            q.copy_from_slice(if piece_at < first { q_start } else { q_end });
            qd.fill(0.0);
            qdd.fill(0.0);
            return;
        }
        let k = self
            .knots
            .partition_point(|&knot| knot <= piece_at)
            .saturating_sub(1)
            .min(self.knots.len() - 2);
        self.eval_interval(k, t, q, qd, qdd);
    }

    #[inline]
    fn eval_interval(&self, k: usize, t: f64, q: &mut [f64], qd: &mut [f64], qdd: &mut [f64]) {
        let s = t - self.knots[k];
        let interval = &self.coeffs[k * self.n_joints..(k + 1) * self.n_joints];
        for (j, c) in interval.iter().enumerate() {
            q[j] = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))));
            qd[j] = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])));
            qdd[j] = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]));
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn eval(
        &self,
        t: f64,
        side: Side,
        q_start: &[f64],
        q_end: &[f64],
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) {
        let first = self.knots[0];
        let last = self.knots[self.knots.len() - 1];
        let hold = if side.ends_by(t, first) {
            Some(q_start)
        } else if !side.ends_by(t, last) {
            Some(q_end)
        } else {
            None
        };
        if let Some(held) = hold {
            q.copy_from_slice(held);
            qd.fill(0.0);
            qdd.fill(0.0);
            return;
        }
        let n_intervals = self.knots.len() - 1;
        let after_knot = match side {
            Side::Before => self.knots.partition_point(|&knot| knot < t),
            Side::After => self.knots.partition_point(|&knot| knot <= t),
        };
        let k = after_knot.saturating_sub(1).min(n_intervals - 1);
        self.eval_interval(k, t, q, qd, qdd);
    }
}

fn joint_count(q_start: &[f64], q_end: &[f64]) -> Result<usize, TrajectoryError> {
    if q_start.len() != q_end.len() {
        return Err(TrajectoryError::JointCountMismatch {
            q_start: q_start.len(),
            q_end: q_end.len(),
        });
    }
    if q_start.is_empty() {
        return Err(TrajectoryError::NoJoints);
    }
    Ok(q_start.len())
}

fn spec_values<'a>(
    name: &'static str,
    values: Option<&'a [f64]>,
    n_joints: usize,
) -> Result<Option<&'a [f64]>, TrajectoryError> {
    match values {
        Some(v) if v.len() != 1 && v.len() != n_joints => Err(TrajectoryError::SpecLength {
            name,
            len: v.len(),
            n_joints,
        }),
        _ => Ok(values),
    }
}

fn finite(joint: usize, name: &'static str, value: f64) -> Result<f64, TrajectoryError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(TrajectoryError::NonFinite { joint, name, value })
    }
}

/// Checks that hold whether or not the joint moves.
fn check_signs(joint: usize, pair: GivenPair) -> Result<(), TrajectoryError> {
    let (vm, t_acc, t_f) = match pair {
        GivenPair::VmTf { vm, t_f } => (Some(vm), None, Some(t_f)),
        GivenPair::TaccTf { t_acc, t_f } => (None, Some(t_acc), Some(t_f)),
        GivenPair::VmTacc { vm, t_acc } => (Some(vm), Some(t_acc), None),
    };
    if let Some(vm) = vm.filter(|&vm| vm <= 0.0) {
        return Err(TrajectoryError::NonPositiveVm { joint, vm });
    }
    if let Some(t_f) = t_f.filter(|&t_f| t_f <= 0.0) {
        return Err(TrajectoryError::NonPositiveTf { joint, t_f });
    }
    if let Some(t_acc) = t_acc.filter(|&t_acc| t_acc < 0.0) {
        return Err(TrajectoryError::NegativeTacc { joint, t_acc });
    }
    if let (Some(t_acc), Some(t_f)) = (t_acc, t_f) {
        if t_acc > t_f / 2.0 {
            return Err(TrajectoryError::TaccAboveHalfTf { joint, t_acc, t_f });
        }
    }
    Ok(())
}

/// Paper eq. 1 for a joint with `dq != 0`: derive the quantity that was not given and check
/// `|dq|/t_f < vm <= 2|dq|/t_f`. Signs were checked by `check_signs`.
fn resolve_moving_joint(
    joint: usize,
    dq: f64,
    pair: GivenPair,
) -> Result<JointTrapezoid, TrajectoryError> {
    let distance = dq.abs();
    let out_of_range = |vm: f64, t_f: f64| TrajectoryError::VmOutOfRange {
        joint,
        vm,
        lower: distance / t_f,
        upper: 2.0 * distance / t_f,
        dq,
        t_f,
    };
    let (vm, t_acc, t_f) = match pair {
        GivenPair::VmTf { vm, t_f } => {
            let valid = vm > distance / t_f && vm <= 2.0 * distance / t_f * (1.0 + TRIANGLE_SLACK);
            let t_acc = t_f - distance / vm;
            // `t_acc > 0` also catches a vm just above the bound whose cruise time rounds to t_f.
            if !valid || t_acc <= 0.0 {
                return Err(out_of_range(vm, t_f));
            }
            (vm, t_acc, t_f)
        }
        GivenPair::TaccTf { t_acc, t_f } => {
            if t_acc == 0.0 {
                return Err(TrajectoryError::ZeroTacc { joint, dq });
            }
            (distance / (t_f - t_acc), t_acc, t_f)
        }
        GivenPair::VmTacc { vm, t_acc } => {
            if t_acc == 0.0 {
                return Err(TrajectoryError::ZeroTacc { joint, dq });
            }
            let t_acc_max = distance / vm;
            if t_acc > t_acc_max * (1.0 + TRIANGLE_SLACK) {
                return Err(TrajectoryError::TaccTooLongForVm {
                    joint,
                    t_acc,
                    t_acc_max,
                    vm,
                    dq,
                });
            }
            (vm, t_acc, t_acc_max + t_acc)
        }
    };
    // Within the slack above, a triangle may come out a few ulps past t_f/2; pin it so the
    // cruise segment is empty rather than negative.
    Ok(JointTrapezoid {
        vm,
        t_acc: t_acc.min(t_f / 2.0),
        t_f,
    })
}

/// A joint with `dq = 0`: vm = 0; what was not given is taken from the longest moving joint,
/// or, when nothing moves, from the triangle `t_acc = t_f / 2`.
fn resolve_resting_joint(
    pair: GivenPair,
    longest_moving: Option<JointTrapezoid>,
) -> JointTrapezoid {
    let (t_acc, t_f) = match pair {
        GivenPair::VmTf { t_f, .. } => (
            longest_moving.map_or(t_f / 2.0, |other| other.t_acc.min(t_f / 2.0)),
            t_f,
        ),
        GivenPair::TaccTf { t_acc, t_f } => (t_acc, t_f),
        GivenPair::VmTacc { t_acc, .. } => (
            t_acc,
            longest_moving.map_or(2.0 * t_acc, |other| other.t_f.max(2.0 * t_acc)),
        ),
    };
    JointTrapezoid {
        vm: 0.0,
        t_acc,
        t_f,
    }
}

/// A table CSV opened and its header read into columns.
fn open_table(
    path: &Path,
) -> Result<
    (
        csv::Reader<BufReader<File>>,
        csv::StringRecord,
        TableColumns,
    ),
    TrajectoryError,
> {
    let file = File::open(path).map_err(|source| TrajectoryError::TableOpen {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(BufReader::new(file));
    let header = reader
        .headers()
        .map_err(|err| csv_error(path, &err))?
        .clone();
    let columns = TableColumns::parse(&header).map_err(|problem| TrajectoryError::TableHeader {
        path: path.to_path_buf(),
        problem,
    })?;
    Ok((reader, header, columns))
}

fn csv_location(path: &Path, line: u64, row: usize) -> String {
    format!("{} line {line} (data row {row})", path.display())
}

fn csv_error(path: &Path, err: &csv::Error) -> TrajectoryError {
    TrajectoryError::TableRead {
        path: path.to_path_buf(),
        line: err.position().map_or(0, |pos| pos.line()),
        reason: err.to_string(),
    }
}

/// Column indices of a table CSV, one per joint for each kind that is present.
struct TableColumns {
    t: usize,
    q: Vec<usize>,
    qd: Option<Vec<usize>>,
    qdd: Option<Vec<usize>>,
}

impl TableColumns {
    fn parse(header: &csv::StringRecord) -> Result<Self, String> {
        let mut t = None;
        // Indexed by kind (q, qd, qdd), then by joint number (1-based) -> column.
        let mut by_kind: [std::collections::BTreeMap<usize, usize>; 3] = Default::default();
        for (column, name) in header.iter().enumerate() {
            if name == "t" {
                if t.replace(column).is_some() {
                    return Err("column `t` appears twice".to_string());
                }
                continue;
            }
            let Some((kind, joint)) = parse_joint_column(name) else {
                return Err(unknown_column(name, header.len()));
            };
            if by_kind[kind].insert(joint, column).is_some() {
                return Err(format!("column `{name}` appears twice"));
            }
        }
        let t = t.ok_or_else(|| "no column `t`".to_string())?;
        let [q, qd, qdd] = by_kind;
        let n = q.keys().next_back().copied().unwrap_or(0);
        if n == 0 {
            return Err("no joint columns q_1..q_n".to_string());
        }
        if let Some(missing) = (1..=n).find(|j| !q.contains_key(j)) {
            return Err(format!(
                "q_{missing} is missing; joint columns must be q_1..q_{n} without gaps"
            ));
        }
        let all_or_none = |columns: std::collections::BTreeMap<usize, usize>,
                           kind: &str|
         -> Result<Option<Vec<usize>>, String> {
            if columns.is_empty() {
                return Ok(None);
            }
            if let Some(extra) = columns.keys().find(|&&j| j > n) {
                return Err(format!("{kind}_{extra} has no matching q_{extra}"));
            }
            if let Some(missing) = (1..=n).find(|j| !columns.contains_key(j)) {
                return Err(format!(
                    "{kind}_{missing} is missing; give {kind}_1..{kind}_{n} for all joints or none"
                ));
            }
            Ok(Some(columns.into_values().collect()))
        };
        let qd = all_or_none(qd, "qd")?;
        let qdd = all_or_none(qdd, "qdd")?;
        if qdd.is_some() && qd.is_none() {
            return Err("qdd columns need qd columns too".to_string());
        }
        Ok(TableColumns {
            t,
            q: q.into_values().collect(),
            qd,
            qdd,
        })
    }
}

/// `q_3` -> (0, 3), `qd_3` -> (1, 3), `qdd_3` -> (2, 3); joint numbers start at 1.
fn parse_joint_column(name: &str) -> Option<(usize, usize)> {
    [("qdd_", 2), ("qd_", 1), ("q_", 0)]
        .iter()
        .find_map(|(prefix, kind)| {
            let digits = name.strip_prefix(prefix)?;
            let well_formed = !digits.is_empty()
                && !digits.starts_with('0')
                && digits.bytes().all(|b| b.is_ascii_digit());
            well_formed
                .then(|| digits.parse().ok())
                .flatten()
                .map(|joint| (*kind, joint))
        })
}

fn unknown_column(name: &str, n_columns: usize) -> String {
    // Compare without underscores and case so that `qd1` suggests `qd_1`, not the equally
    // distant `q_1`.
    let normalise = |s: &str| s.replace('_', "").to_lowercase();
    let wanted = normalise(name);
    // The likeliest name for the time column is too far from `t` for an edit distance.
    if wanted == "time" {
        return format!("unknown column `{name}` (did you mean `t`?)");
    }
    let candidates = std::iter::once("t".to_string()).chain(
        (1..=n_columns.max(1))
            .flat_map(|j| [format!("q_{j}"), format!("qd_{j}"), format!("qdd_{j}")]),
    );
    let closest = candidates
        .map(|candidate| {
            (
                strsim::levenshtein(&wanted, &normalise(&candidate)),
                candidate,
            )
        })
        .min_by_key(|(distance, _)| *distance);
    match closest {
        Some((distance, candidate)) if distance <= 2 => {
            format!("unknown column `{name}` (did you mean `{candidate}`?)")
        }
        _ => format!("unknown column `{name}`"),
    }
}

fn check_table_shape(t: &[f64], values: &[Vec<f64>], kind: &str) -> Result<(), TrajectoryError> {
    if values.is_empty() {
        return Err(TrajectoryError::TableShape {
            what: format!("{kind} has no joints"),
        });
    }
    for (j, samples) in values.iter().enumerate() {
        if samples.len() != t.len() {
            return Err(TrajectoryError::TableShape {
                what: format!(
                    "{kind}[{j}] (joint {}) has {} samples but t has {}",
                    j + 1,
                    samples.len(),
                    t.len()
                ),
            });
        }
    }
    Ok(())
}

/// Checks the times and fits the interpolant; shapes and finiteness were checked by the caller.
/// `locate(k)` names sample `k` in error messages.
fn build_table(
    t: Vec<f64>,
    q: Vec<Vec<f64>>,
    qd: Option<Vec<Vec<f64>>>,
    qdd: Option<Vec<Vec<f64>>>,
    origin: &str,
    locate: &dyn Fn(usize) -> String,
) -> Result<Trajectory, TrajectoryError> {
    if t.len() < 2 {
        return Err(TrajectoryError::TableTooShort {
            origin: origin.to_string(),
            count: t.len(),
        });
    }
    if t[0] < 0.0 {
        return Err(TrajectoryError::TableNegativeStart {
            at: locate(0),
            t: t[0],
        });
    }
    if let Some(k) = (1..t.len()).find(|&k| t[k] <= t[k - 1]) {
        return Err(TrajectoryError::TableTimeNotIncreasing {
            at: locate(k),
            t_prev: t[k - 1],
            t: t[k],
        });
    }

    let n_joints = q.len();
    let n_intervals = t.len() - 1;
    let mut coeffs = vec![[0.0; 6]; n_intervals * n_joints];
    for j in 0..n_joints {
        let per_interval: Vec<[f64; 6]> = match (&qd, &qdd) {
            (Some(qd), Some(qdd)) => quintic_hermite(&t, &q[j], &qd[j], &qdd[j]),
            (Some(qd), None) => cubic_hermite(&t, &q[j], &qd[j]),
            _ => natural_cubic_spline(&t, &q[j]),
        };
        for (k, c) in per_interval.into_iter().enumerate() {
            coeffs[k * n_joints + j] = c;
        }
    }
    let qd_given = qd.is_some();
    let q_start = q.iter().map(|samples| samples[0]).collect();
    let q_end = q.iter().map(|samples| samples[n_intervals]).collect();
    Ok(Trajectory {
        q_start,
        q_end,
        t_f: t[n_intervals],
        profile: Profile::Table(PiecewisePolynomial {
            knots: t,
            n_joints,
            coeffs,
            qd_given,
        }),
    })
}

/// Natural cubic spline (zero second derivative at both ends) through `(t[k], q[k])`.
fn natural_cubic_spline(t: &[f64], q: &[f64]) -> Vec<[f64; 6]> {
    let n = t.len() - 1;
    let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let slope: Vec<f64> = (0..n).map(|k| (q[k + 1] - q[k]) / h[k]).collect();
    // Second derivatives m[k] at the knots: the tridiagonal system
    // h[k-1] m[k-1] + 2 (h[k-1] + h[k]) m[k] + h[k] m[k+1] = 6 (slope[k] - slope[k-1]),
    // m[0] = m[n] = 0. It is strictly diagonally dominant, so the Thomas algorithm is stable.
    let mut m = vec![0.0; n + 1];
    if n >= 2 {
        let mut diag = vec![0.0; n + 1];
        let mut rhs = vec![0.0; n + 1];
        for k in 1..n {
            diag[k] = 2.0 * (h[k - 1] + h[k]);
            rhs[k] = 6.0 * (slope[k] - slope[k - 1]);
        }
        for k in 2..n {
            let factor = h[k - 1] / diag[k - 1];
            diag[k] -= factor * h[k - 1];
            rhs[k] -= factor * rhs[k - 1];
        }
        m[n - 1] = rhs[n - 1] / diag[n - 1];
        for k in (1..n - 1).rev() {
            m[k] = (rhs[k] - h[k] * m[k + 1]) / diag[k];
        }
    }
    (0..n)
        .map(|k| {
            [
                q[k],
                slope[k] - h[k] * (2.0 * m[k] + m[k + 1]) / 6.0,
                m[k] / 2.0,
                (m[k + 1] - m[k]) / (6.0 * h[k]),
                0.0,
                0.0,
            ]
        })
        .collect()
}

/// Cubic per interval matching q and qd at both ends.
fn cubic_hermite(t: &[f64], q: &[f64], qd: &[f64]) -> Vec<[f64; 6]> {
    (0..t.len() - 1)
        .map(|k| {
            let h = t[k + 1] - t[k];
            // Residuals left at the interval end by the constant and linear terms.
            let dq = q[k + 1] - q[k] - qd[k] * h;
            let dv = qd[k + 1] - qd[k];
            [
                q[k],
                qd[k],
                (3.0 * dq - dv * h) / (h * h),
                (dv * h - 2.0 * dq) / (h * h * h),
                0.0,
                0.0,
            ]
        })
        .collect()
}

/// Quintic per interval matching q, qd and qdd at both ends.
fn quintic_hermite(t: &[f64], q: &[f64], qd: &[f64], qdd: &[f64]) -> Vec<[f64; 6]> {
    (0..t.len() - 1)
        .map(|k| {
            let h = t[k + 1] - t[k];
            let c2 = qdd[k] / 2.0;
            // Residuals left at the interval end by the terms fixed at its start.
            let dq = q[k + 1] - (q[k] + qd[k] * h + c2 * h * h);
            let dv = qd[k + 1] - (qd[k] + 2.0 * c2 * h);
            let da = qdd[k + 1] - qdd[k];
            let h2 = h * h;
            [
                q[k],
                qd[k],
                c2,
                (10.0 * dq - 4.0 * dv * h + 0.5 * da * h2) / (h2 * h),
                (-15.0 * dq + 7.0 * dv * h - da * h2) / (h2 * h2),
                (6.0 * dq - 3.0 * dv * h + 0.5 * da * h2) / (h2 * h2 * h),
            ]
        })
        .collect()
}
