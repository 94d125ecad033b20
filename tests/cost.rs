//! The cost model of `sweep validate` checked against runs: the estimated RK4 steps are the
//! steps the run takes, model structure by structure, and validate prints one calibrated rate
//! per structure whose steps and simulations add up to the totals. Nothing here asserts a
//! time or a speed: the estimated against measured wall times are in docs/performance.md.

use flexsweep::sweep::plan::Plan;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The paper arm on a 3 x 2 grid of vm (one value impossible: vm < |dq|/t_f) and modes per
/// link (1 or 2): five structures (RR; RF and FF with 1 and 2 modes), dt auto, samples every
/// millisecond (each a step boundary, so a kink adds a step).
fn study() -> String {
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let body = &paper[..paper.find("\n[grid]").unwrap()];
    let body = body.replace("elements = 4", "elements = 4\nmodes = 1");
    format!(
        "{body}
[grid]
\"trajectory.vm\" = [2.0, 3.4558, 4.7124]
\"arm.links.*.modes\" = [1, 2]
"
    )
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn sweep(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn run(study: &Path, out: &Path, threads: &str) -> serde_json::Value {
    let o = sweep(&[
        "run",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
        "--threads",
        threads,
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    let m = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    serde_json::from_str(&m).unwrap()
}

/// `steps` of results.csv summed per model.
fn steps_by_model(results: &Path) -> HashMap<String, u64> {
    let mut r = csv::Reader::from_path(results).unwrap();
    let h = r.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    let (cm, cs) = (col("model"), col("steps"));
    let mut by = HashMap::new();
    for rec in r.records() {
        let rec = rec.unwrap();
        let steps: u64 = rec[cs].parse().unwrap_or(0);
        *by.entry(rec[cm].to_string()).or_insert(0) += steps;
    }
    by
}

#[test]
fn estimated_steps_are_the_steps_the_run_takes_structure_by_structure() {
    let dir = scratch("cost_steps");
    let path = dir.join("s.toml");
    std::fs::write(&path, study()).unwrap();
    let plan = Plan::load(&path, &[]).unwrap();
    let v = flexsweep::sweep::validate(&plan);
    assert_eq!(
        v.invalid_points, 2,
        "vm = 2.0 is impossible at both mode counts"
    );
    assert_eq!(v.structures.len(), 5, "{:?}", v.structures);

    let m = run(&path, &dir.join("out"), "2");
    assert_eq!(
        m["diverged"], 0,
        "a diverged run stops early: no exact count"
    );
    // the estimate against the count of the steps the integrator took
    assert_eq!(m["rk4_steps"].as_u64().unwrap(), v.steps);
    let measured = steps_by_model(&dir.join("out/results.csv"));
    let mut estimated: HashMap<String, u64> = HashMap::new();
    for t in &v.structures {
        *estimated.entry(t.structure.model.clone()).or_insert(0) += t.steps;
    }
    assert_eq!(measured, estimated);
    // ... and the manifest's rate over the same steps: the CPU's own share of the run
    let cpu = &m["rate_by_backend"]["cpu"];
    assert_eq!(cpu["rk4_steps"].as_u64().unwrap(), v.steps);
    assert_eq!(cpu["simulations"], m["simulations"]);
    assert!(m["rate_by_backend"].get("gpu").is_none());
    let overall = m["rk4_steps_per_s"].as_f64().unwrap();
    let wall = m["wall_time_s"].as_f64().unwrap();
    assert!((overall * wall / v.steps as f64 - 1.0).abs() < 1e-9, "{m}");
    // busy time (seconds inside simulations over the threads) is part of the wall time
    assert!(cpu["rk4_steps_per_s"].as_f64().unwrap() >= overall, "{m}");
    let rss = m["peak_rss_mb"].as_f64().unwrap();
    assert!(rss > 1.0 && rss < 1e5, "{rss}");
}

/// The number before ` s` (or `min`) in `estimated wall time: 1.23 s (...)`, in seconds.
fn seconds_after(line: &str, tag: &str) -> f64 {
    let rest = line.split(tag).nth(1).unwrap().trim();
    let words: Vec<&str> = rest.split_whitespace().collect();
    match words.as_slice() {
        [x, "s", ..] => x.parse().unwrap(),
        [m, "min", s, "s", ..] => m.parse::<f64>().unwrap() * 60.0 + s.parse::<f64>().unwrap(),
        _ => panic!("no duration in {line}"),
    }
}

#[test]
fn validate_prints_the_calibrated_estimate_structure_by_structure() {
    let dir = scratch("cost_time");
    let path = dir.join("s.toml");
    std::fs::write(&path, study()).unwrap();
    let p = path.to_str().unwrap();
    let o = sweep(&["validate", p, "--backend", "cpu", "--threads", "1"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let lines: Vec<&str> = out.lines().collect();
    let calibrated = lines
        .iter()
        .find(|l| l.starts_with("calibrated on "))
        .unwrap_or_else(|| panic!("no calibration line in {out}"));
    assert!(calibrated.contains(" runs, cpu, 1 thread "), "{calibrated}");
    // one line per structure, with its measured rate; their steps add up to the total
    let per: Vec<&&str> = lines
        .iter()
        .filter(|l| l.contains(" RK4 steps x sims/s + "))
        .collect();
    assert_eq!(per.len(), 5, "{out}");
    let total: u64 = out
        .split("estimated ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap()
        .parse()
        .unwrap();
    let steps: Vec<u64> = per
        .iter()
        .map(|l| {
            let before = l.split(" RK4 steps; measured").next().unwrap();
            before.rsplit(' ').next().unwrap().parse().unwrap()
        })
        .collect();
    assert_eq!(steps.iter().sum::<u64>(), total, "{out}");
    // 4 valid points x 3 models
    let sims: usize = per
        .iter()
        .map(|l| {
            let s = l.split(" simulations, ").next().unwrap();
            s.rsplit(' ').next().unwrap().parse::<usize>().unwrap()
        })
        .sum();
    assert_eq!(sims, 12, "{out}");
    let wall_line = lines
        .iter()
        .find(|l| l.starts_with("estimated wall time: "))
        .unwrap_or_else(|| panic!("no estimate in {out}"));
    assert!(wall_line.contains("(cpu, 1 thread"), "{wall_line}");
    // The estimate itself is a wall time, so it is not held against the run's here (no
    // timed assertions in tests): docs/performance.md gives estimated against measured pairs.
    assert!(
        seconds_after(wall_line, "estimated wall time:") > 0.0,
        "{wall_line}"
    );
}

#[test]
fn validate_says_when_there_is_nothing_to_estimate() {
    let dir = scratch("cost_none");
    let path = dir.join("s.toml");
    // every point impossible: vm below |dq| / t_f
    let s = study().replace(
        "\"trajectory.vm\" = [2.0, 3.4558, 4.7124]",
        "\"trajectory.vm\" = [1.0, 2.0]",
    );
    std::fs::write(&path, s).unwrap();
    let o = sweep(&["validate", path.to_str().unwrap(), "--backend", "cpu"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("4 invalid points"), "{out}");
    assert!(
        out.contains("estimated wall time: none (no valid simulation to run)"),
        "{out}"
    );
}
