//! Simulations in SIMD lanes against the scalar path: every lane of a batch gives its point's
//! scalar result bit for bit (outcome, statistics, every metric), on whole runs of modal and
//! full FE models, open loop, pd and prescribed; a lane that diverges does not touch its
//! siblings; and a sweep's results.csv is the same with lanes on or off and on 1 or 2 threads.

use flexsweep::config::Config;
use flexsweep::simulate::{simulate_lanes, Actuation, ModelRun, Outcome, Scenario};
use std::path::Path;
use std::process::Command;

/// The paper's scenario at a fixed step, 0.25 s, metrics only; `k` moves the payload and the
/// links' stiffness (points of one structure and one step grid).
fn scenario(modes: Option<usize>, act: &Actuation, k: usize) -> Scenario {
    let text = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let dt = if modes.is_some() { "1e-3" } else { "2e-4" };
    let mut sets = vec![
        ("trajectory.vm".to_string(), "4.0841".to_string()),
        ("simulation.sample_dt".to_string(), "0.05".to_string()),
        ("simulation.t_end".to_string(), "0.25".to_string()),
        ("simulation.dt".to_string(), dt.to_string()),
        (
            "arm.payload_ratio".to_string(),
            format!("{}", 0.1 + 0.15 * k as f64),
        ),
    ];
    for i in 0..2 {
        sets.push((format!("arm.links.{i}.elements"), "3".to_string()));
        sets.push((
            format!("arm.links.{i}.E"),
            format!("{}", 2e11 * (1.0 + 0.1 * k as f64)),
        ));
        if let Some(m) = modes {
            sets.push((format!("arm.links.{i}.modes"), m.to_string()));
        }
    }
    let cfg = Config::from_toml_str(&text, "paper.toml", Path::new("sweeps"), &sets).unwrap();
    let mut s = Scenario::from_config(&cfg).unwrap();
    s.actuation = act.clone();
    s
}

/// Everything a run reports, with every number at full precision (`{:?}` of an `f64` is its
/// shortest round-trip form: two equal strings are equal bits).
fn fingerprint(r: &ModelRun) -> String {
    format!("{:?} {:?} {:?}", r.outcome, r.stats, r.metrics)
}

fn acts() -> Vec<Actuation> {
    vec![
        Actuation::OpenLoop,
        Actuation::Pd {
            // gentle gains: the fixed step must resolve the damping rate they add
            kp: vec![5.0, 4.0],
            kd: vec![0.05, 0.04],
        },
        Actuation::Prescribed,
    ]
}

#[test]
fn lanes_equal_the_scalar_path_bit_for_bit() {
    for act in &acts() {
        for modes in [Some(2), None] {
            for model in ["FF", "RF"] {
                // 6 points: one full batch of 4 and one of 2 padded to 4
                let points: Vec<Scenario> = (0..6).map(|k| scenario(modes, act, k)).collect();
                let refs: Vec<&Scenario> = points.iter().collect();
                let lanes = simulate_lanes(&refs, model);
                let label = format!("{model} {act:?} modes {modes:?}");
                assert_eq!(lanes.len(), 6, "{label}");
                for (k, (s, l)) in points.iter().zip(&lanes).enumerate() {
                    let lane = l.run.as_ref().unwrap();
                    let alone = s.simulate(model, false).unwrap();
                    assert_eq!(alone.outcome, Outcome::Completed, "{label}: point {k}");
                    assert!(l.in_lanes, "{label}: point {k} did not run in lanes");
                    assert_eq!(fingerprint(lane), fingerprint(&alone), "{label}: point {k}");
                }
                // the points differ, so equal results are no accident of identical lanes
                let m0 = lanes[0].run.as_ref().unwrap().metrics.as_ref().unwrap();
                let m5 = lanes[5].run.as_ref().unwrap().metrics.as_ref().unwrap();
                assert!(m0.defl_max[1] != m5.defl_max[1], "{label}");
            }
        }
    }
}

#[test]
fn a_diverging_lane_leaves_its_siblings_alone() {
    // Link stiffness x 400 raises the highest frequency 20-fold: the fixed step is then far
    // past RK4's stability limit for that point only.
    let mut points: Vec<Scenario> = (0..4)
        .map(|k| scenario(Some(2), &Actuation::OpenLoop, k))
        .collect();
    for l in &mut points[2].arm.links {
        l.e_modulus *= 400.0;
    }
    let refs: Vec<&Scenario> = points.iter().collect();
    let lanes = simulate_lanes(&refs, "FF");
    for (k, (s, l)) in points.iter().zip(&lanes).enumerate() {
        let alone = s.simulate("FF", false).unwrap();
        let lane = l.run.as_ref().unwrap();
        assert_eq!(fingerprint(lane), fingerprint(&alone), "point {k}");
        if k == 2 {
            assert!(
                matches!(alone.outcome, Outcome::Diverged { .. }),
                "{:?}",
                alone.outcome
            );
            assert!(!l.in_lanes, "the diverged point reran alone");
        } else {
            assert_eq!(alone.outcome, Outcome::Completed, "point {k}");
            assert!(l.in_lanes, "point {k} stayed in its lanes");
        }
    }
}

#[test]
fn points_of_different_step_grids_run_alone() {
    // Another vm moves the trapezoid's kinks: no common step grid, so no lanes.
    let a = scenario(Some(2), &Actuation::OpenLoop, 0);
    let mut b = scenario(Some(2), &Actuation::OpenLoop, 1);
    let text = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let sets = vec![
        ("trajectory.vm".to_string(), "3.9".to_string()),
        ("simulation.sample_dt".to_string(), "0.05".to_string()),
        ("simulation.t_end".to_string(), "0.25".to_string()),
    ];
    let cfg = Config::from_toml_str(&text, "paper.toml", Path::new("sweeps"), &sets).unwrap();
    b.trajectory = Scenario::from_config(&cfg).unwrap().trajectory;
    let lanes = simulate_lanes(&[&a, &b], "FF");
    for (s, l) in [&a, &b].into_iter().zip(&lanes) {
        assert!(!l.in_lanes);
        let alone = s.simulate("FF", false).unwrap();
        assert_eq!(fingerprint(l.run.as_ref().unwrap()), fingerprint(&alone));
    }
}

fn sweep(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "sweep {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn results_csv_is_the_same_with_lanes_on_and_off_and_any_thread_count() {
    let dir = std::env::temp_dir().join(format!("flexsweep-batched-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // 3 vm x 6 payloads, the three domain models: groups of 4 and 2 of one vm each
    let cfg = dir.join("grid.toml");
    let base = std::fs::read_to_string("sweeps/bench_modal.toml").unwrap();
    let base = base
        .replace("models = [\"FF\"]", "models = [\"RR\", \"RF\", \"FF\"]")
        .replace("t_end = 0.6 ", "t_end = 0.3 ")
        .replace("sample_dt = 0.6 ", "sample_dt = 0.1 ")
        .replace("steps = 32 }   # 1.0 pi", "steps = 3 }   # 1.0 pi")
        .replace("to = 1.0, steps = 32 }", "to = 1.0, steps = 6 }");
    assert!(base.contains("steps = 3 }") && base.contains("steps = 6 }"));
    std::fs::write(&cfg, base).unwrap();
    let cfg = cfg.to_str().unwrap();
    let run = |name: &str, extra: &[&str]| -> String {
        let out = dir.join(name);
        let mut args = vec!["run", cfg, "--backend", "cpu", "--force", "--out"];
        args.push(out.to_str().unwrap());
        args.extend_from_slice(extra);
        sweep(&args);
        std::fs::read_to_string(out.join("results.csv")).unwrap()
    };
    let scalar = run("scalar", &["--threads", "1", "--no-batch"]);
    let lanes1 = run("lanes1", &["--threads", "1"]);
    let lanes2 = run("lanes2", &["--threads", "2"]);
    assert_eq!(scalar.lines().count(), 1 + 18 * 3);
    // every row valid and completed (`valid` and `diverged` columns)
    for row in scalar.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        assert_eq!((f[2], f[4]), ("true", "false"), "{row}");
    }
    assert_eq!(lanes1, scalar, "lanes on, 1 thread");
    assert_eq!(lanes2, scalar, "lanes on, 2 threads");
    std::fs::remove_dir_all(&dir).ok();
}
