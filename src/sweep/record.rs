//! What a sweep hands out: the typed result of each (point, model) item, the speed-domain
//! verdict of each point, the counts of a run and the chunk they travel in. Plain data and the
//! rule that turns a point's items into its verdict; no text, no files.

use super::plan::{Plan, PointSetup};
use crate::metrics::{classify, Domain, DomainDecision, DomainMetric, Metrics};
use crate::simulate::{domain_models, ModelRun, Outcome, RunStats, SimError};

/// What became of one (point, model) item.
#[derive(Debug, Clone)]
pub enum Status {
    /// the point cannot exist (a trapezoid out of range, a non-positive value): nothing ran
    Invalid(String),
    /// the simulation ran away or produced non-finite numbers
    Diverged {
        t: f64,
        reason: String,
    },
    Completed,
}

/// The result of one (point, model) item: one row of `results.csv`.
#[derive(Debug, Clone)]
pub struct ItemResult {
    pub point: usize,
    pub model: usize,
    pub status: Status,
    pub metrics: Option<Metrics>,
    pub stats: RunStats,
    /// wall seconds spent inside the simulation (for the engine's overhead figure)
    pub sim_s: f64,
    /// simulated on the GPU (its share of the batch's time in `sim_s`), else on the CPU
    pub on_gpu: bool,
}

impl ItemResult {
    /// An item whose point cannot exist: nothing ran.
    pub fn invalid(point: usize, model: usize, reason: String) -> ItemResult {
        ItemResult {
            point,
            model,
            status: Status::Invalid(reason),
            metrics: None,
            stats: RunStats::default(),
            sim_s: 0.0,
            on_gpu: false,
        }
    }

    /// The item of a finished simulation, from whichever backend ran it.
    pub fn from_run(
        point: usize,
        model: usize,
        run: Result<ModelRun, SimError>,
        sim_s: f64,
    ) -> ItemResult {
        let mut r = ItemResult::invalid(point, model, String::new());
        r.status = Status::Completed;
        r.sim_s = sim_s;
        match run {
            Ok(run) => {
                r.stats = run.stats;
                match run.outcome {
                    Outcome::Completed => r.metrics = run.metrics,
                    Outcome::Diverged { t, reason } => r.status = Status::Diverged { t, reason },
                }
            }
            Err(e) => r.status = Status::Invalid(e.to_string()),
        }
        r
    }
}

/// The speed-domain verdict of one point (or why there is none).
#[derive(Debug, Clone)]
pub struct PointDomain {
    pub decision: Option<DomainDecision>,
    pub reason: String,
    /// with a decision: whether a model the rule consulted for it ran beyond the beam model's
    /// validity (`beyond_validity` of its row): the all-flexible truth and the all-rigid model
    /// always, the intermediate model when the point is not rigid
    pub beyond_validity: bool,
}

/// The domain decision of a point from its items (`results` holds every model of the point).
/// The verdict rests on a run beyond validity when a model whose distance decided it is beyond:
/// rigid is decided by RR against FF; semi-elastic and flexible by RR, then RF, against FF.
pub fn point_domain(plan: &Plan, results: &[ItemResult]) -> PointDomain {
    let wanted = domain_models(plan.n_links());
    let none = |reason: String| PointDomain {
        decision: None,
        reason,
        beyond_validity: false,
    };
    let mut found: Vec<&ItemResult> = vec![];
    for w in &wanted {
        match results.iter().find(|r| plan.models[r.model] == *w) {
            Some(r) => found.push(r),
            None => return none(format!("needs models {}", wanted.join(", "))),
        }
    }
    let mut metrics = vec![];
    for (k, f) in found.iter().enumerate() {
        match (&f.status, &f.metrics) {
            (Status::Completed, Some(m)) => metrics.push(m),
            (Status::Invalid(reason), _) => return none(format!("invalid: {reason}")),
            _ => return none(format!("{} diverged", wanted[k])),
        }
    }
    let metric =
        DomainMetric::parse(&plan.base.metrics.domain_metric).unwrap_or(DomainMetric::ErrPct);
    let one_link = plan.n_links() == 1;
    let decision = classify(
        metrics[0],
        (!one_link).then_some(metrics[1]),
        metrics[2],
        metric,
        plan.base.metrics.eps,
    );
    let consulted: &[usize] = if decision.domain == Domain::Rigid || one_link {
        &[0, 2]
    } else {
        &[0, 1, 2]
    };
    PointDomain {
        beyond_validity: consulted.iter().any(|k| metrics[*k].beyond_validity),
        decision: Some(decision),
        reason: String::new(),
    }
}

/// Counts for the summary line and the manifest.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Counts {
    pub items: usize,
    pub completed: usize,
    pub invalid: usize,
    pub diverged: usize,
    pub steps: u64,
    /// wall seconds spent inside simulations, summed over threads
    pub sim_s: f64,
    /// the part of `items`, `steps` and `sim_s` that ran on the GPU
    pub gpu_items: usize,
    pub gpu_steps: u64,
    pub gpu_sim_s: f64,
}

impl Counts {
    /// Count one item.
    pub fn add(&mut self, r: &ItemResult) {
        self.items += 1;
        self.steps += r.stats.steps as u64;
        self.sim_s += r.sim_s;
        if r.on_gpu {
            self.gpu_items += 1;
            self.gpu_steps += r.stats.steps as u64;
            self.gpu_sim_s += r.sim_s;
        }
        match r.status {
            Status::Invalid(_) => self.invalid += 1,
            Status::Diverged { .. } => self.diverged += 1,
            Status::Completed => self.completed += 1,
        }
    }

    /// Add the counts of other items (another chunk, another shard).
    pub fn absorb(&mut self, o: &Counts) {
        self.items += o.items;
        self.completed += o.completed;
        self.invalid += o.invalid;
        self.diverged += o.diverged;
        self.steps += o.steps;
        self.sim_s += o.sim_s;
        self.gpu_items += o.gpu_items;
        self.gpu_steps += o.gpu_steps;
        self.gpu_sim_s += o.gpu_sim_s;
    }

    /// What a results table holds of these counts: the items and their fates, without the
    /// time this process spent on them.
    pub fn durable(&self) -> Counts {
        Counts {
            items: self.items,
            completed: self.completed,
            invalid: self.invalid,
            diverged: self.diverged,
            steps: self.steps,
            ..Counts::default()
        }
    }
}

/// One finished chunk: consecutive entries of the point list, every model of each.
#[derive(Debug, Clone)]
pub struct Chunk {
    /// index of the chunk in its run (chunk `c` holds `points[c * size ..]`)
    pub index: usize,
    pub points: Vec<usize>,
    pub setups: Vec<PointSetup>,
    /// `points.len() * models` results, point-major
    pub results: Vec<ItemResult>,
    /// one verdict per point
    pub domains: Vec<PointDomain>,
    /// the counts of `results`
    pub counts: Counts,
}

impl Chunk {
    /// Chunk `index` of `points`, with their setups, items (point-major) and verdicts.
    pub fn new(
        index: usize,
        points: Vec<usize>,
        setups: Vec<PointSetup>,
        results: Vec<ItemResult>,
        domains: Vec<PointDomain>,
    ) -> Chunk {
        let mut counts = Counts::default();
        for r in &results {
            counts.add(r);
        }
        Chunk {
            index,
            points,
            setups,
            results,
            domains,
            counts,
        }
    }
}
