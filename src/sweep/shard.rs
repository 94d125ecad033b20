//! Shards: which contiguous range of points each of N machines runs, balanced by estimated
//! cost, so that their folders merge into one run's. Numbers only; no files.

use super::plan::Plan;
use rayon::prelude::*;

/// Shard `k` of `n`: a contiguous range of points whose estimated cost (RK4 steps over all
/// models; at least 1 per point) is about `1/n` of the total. Every shard computes the same
/// partition, so the `n` ranges cover every point exactly once, in order: shard `k` starts
/// where shard `k - 1` ends, an empty shard (more shards than points) included, so that merge
/// can check that the ranges follow one another.
pub fn shard_range(costs: &[u64], k: usize, n: usize) -> std::ops::Range<usize> {
    let total: u128 = costs.iter().map(|c| (*c).max(1) as u128).sum();
    let mut before: u128 = 0;
    let mut start = None;
    let mut end = costs.len();
    for (p, c) in costs.iter().enumerate() {
        let c = (*c).max(1) as u128;
        // the shard of a point: where its cost's midpoint falls
        let mid2 = 2 * before + c;
        let shard = ((mid2 * n as u128) / (2 * total.max(1))).min(n as u128 - 1) as usize;
        if shard == k && start.is_none() {
            start = Some(p);
        }
        if shard > k {
            end = p;
            break;
        }
        before += c;
    }
    match start {
        Some(s) => s..end.max(s),
        // no point falls in shard k: it is empty where shard k + 1 starts
        None => end..end,
    }
}

/// Estimated cost of every point (0 for an invalid one), in parallel.
pub fn point_costs(plan: &Plan) -> Vec<u64> {
    (0..plan.n_points())
        .into_par_iter()
        .map(|p| match plan.setup(p).scenario {
            Ok(s) => plan
                .models
                .iter()
                .map(|m| plan.estimate_steps(&s, m).unwrap_or(0))
                .sum(),
            Err(_) => 0,
        })
        .collect()
}
