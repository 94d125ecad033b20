//! `sweep merge`: the folders of `sweep run --shard K/N` joined into exactly the files of one
//! unsharded run (the CSVs byte for byte), in phases: read and check the shards' manifests,
//! rebuild the plan, join the tables, draw, write the manifest.

use super::{draw, manifest_text, report, StudyReport, StudyRunError};
use crate::output::manifest::{read_shard, ShardManifest};
use crate::output::store::{join_tables, write_atomic, StoreError};
use crate::output::table;
use crate::sweep::plan::Plan;
use crate::sweep::record::Counts;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Combine shard folders into what one unsharded run writes (the CSVs byte for byte). Refuses
/// shards of different configs, and missing or repeated shards, by name.
pub fn merge(
    shards: &[PathBuf],
    out_dir: &Path,
    force: bool,
) -> Result<StudyReport, StudyRunError> {
    let clock = Instant::now();
    let found = read_shards(shards)?;
    let plan = rebuild_plan(&found)?;
    check_ranges(&found, &plan)?;
    if out_dir.join("results.csv").exists() && !force {
        return Err(StoreError::Exists(out_dir.to_path_buf()).into());
    }
    std::fs::create_dir_all(out_dir).map_err(|source| StoreError::CreateDir {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let parts = |name: &str| found.iter().map(|f| f.1.join(name)).collect::<Vec<_>>();
    let results = out_dir.join("results.csv");
    let domains = out_dir.join("domains.csv");
    join_tables(
        &results,
        &table::results_header(&plan),
        &parts("results.csv"),
    )?;
    join_tables(
        &domains,
        &table::domains_header(&plan),
        &parts("domains.csv"),
    )?;
    let mut counts = Counts::default();
    for (m, _) in &found {
        counts.absorb(&m.counts);
    }
    let shard_wall: f64 = found.iter().filter_map(|f| f.0.wall_s).sum();
    let mut report = report(plan.n_points(), counts, Counts::default(), 0, clock);
    // the shards' throughput, over the time they took
    report.simulations_per_s = report.counts.items as f64 / shard_wall.max(1e-9);
    report.rk4_steps_per_s = report.counts.steps as f64 / shard_wall.max(1e-9);
    report.files = vec![results, domains];
    draw(&plan, out_dir, &mut report)?;
    let text = manifest_text(&plan, &report, "cpu (merged shards)", None);
    write_atomic(&out_dir.join("manifest.json"), text.as_bytes())?;
    Ok(report)
}

fn fail(message: String) -> StudyRunError {
    StudyRunError::Merge(message)
}

/// Phase: every shard's manifest, of one config and one shard count, each shard once, sorted.
fn read_shards(shards: &[PathBuf]) -> Result<Vec<(ShardManifest, PathBuf)>, StudyRunError> {
    if shards.is_empty() {
        return Err(fail("give the shard folders to merge".into()));
    }
    let mut found = vec![];
    for d in shards {
        found.push((read_shard(d).map_err(fail)?, d.clone()));
    }
    let (first, first_dir) = (&found[0].0, &found[0].1);
    for (m, d) in &found[1..] {
        if m.config_hash != first.config_hash {
            return Err(fail(format!(
                "{} was run with another config (hash {}) than {} (hash {})",
                d.display(),
                m.config_hash,
                first_dir.display(),
                first.config_hash
            )));
        }
    }
    let n = first.count;
    if let Some((m, d)) = found.iter().find(|f| f.0.count != n) {
        return Err(fail(format!(
            "{} is shard {} of {}, the others of {n}",
            d.display(),
            m.index,
            m.count
        )));
    }
    found.sort_by_key(|f| f.0.index);
    for w in found.windows(2) {
        if w[0].0.index == w[1].0.index {
            return Err(fail(format!(
                "shard {} appears twice: {} and {}",
                w[0].0.index,
                w[0].1.display(),
                w[1].1.display()
            )));
        }
    }
    let missing: Vec<String> = (0..n)
        .filter(|k| !found.iter().any(|f| f.0.index == *k))
        .map(|k| k.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(fail(format!(
            "shards {} of {n} are missing",
            missing.join(", ")
        )));
    }
    Ok(found)
}

/// Phase: the study, from the text and `--set`s the first shard recorded.
fn rebuild_plan(found: &[(ShardManifest, PathBuf)]) -> Result<Plan, StudyRunError> {
    let m = &found[0].0;
    Plan::from_toml_str(
        &m.study_text,
        &m.config_file,
        Path::new(&m.study_base_dir),
        &m.study_sets,
    )
    .map_err(|e| {
        fail(format!(
            "rebuilding the study from {}: {e}",
            found[0].1.display()
        ))
    })
}

/// The shards' ranges follow one another from point 0 to the last.
fn check_ranges(found: &[(ShardManifest, PathBuf)], plan: &Plan) -> Result<(), StudyRunError> {
    let mut expect = 0;
    for (m, d) in found {
        if m.points.start != expect {
            return Err(fail(format!(
                "{} starts at point {} but the previous shard ended at {expect}",
                d.display(),
                m.points.start
            )));
        }
        expect = m.points.end;
    }
    if expect != plan.n_points() {
        return Err(fail(format!(
            "the shards end at point {expect} of {}",
            plan.n_points()
        )));
    }
    Ok(())
}
