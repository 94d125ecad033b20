//! `sweep run` end to end on a tiny grid: files, invalid points, thread-count independence,
//! results equal to a direct simulation, pivots equal to rows, domains following docs/physics.md.

use flexsweep::config::Config;
use flexsweep::metrics::{classify, Domain, DomainMetric, Metrics};
use flexsweep::simulate::Scenario;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The paper arm, 1 mode per link, a 3 x 2 grid of vm (one value impossible: vm < |dq|/t_f)
/// and the stiffness of both links, with one heatmap.
fn tiny_study() -> String {
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let body = &paper[..paper.find("\n[grid]").unwrap()];
    let body = body.replace("elements = 4", "elements = 4\nmodes = 1");
    format!(
        "{body}
[grid]
\"trajectory.vm\" = [2.0, 3.4558, 4.7124]
\"arm.links.*.E\" = [2.0e11, 2.0e12]

[[output.heatmap]]
x = \"vm\"
y = \"E\"
metric = \"err_pct_2\"
model = \"FF\"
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

/// Run the tiny study once per thread count (cached across tests by folder).
fn run_tiny(dir: &Path, threads: &str) -> PathBuf {
    let study = dir.join("tiny.toml");
    std::fs::write(&study, tiny_study()).unwrap();
    let out = dir.join(format!("out{threads}"));
    let o = sweep(&[
        "run",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--threads",
        threads,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn read_rows(path: &Path) -> Vec<HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            h.iter()
                .cloned()
                .zip(rec.iter().map(String::from))
                .collect()
        })
        .collect()
}

#[test]
fn a_tiny_sweep_end_to_end() {
    let dir = scratch("sweep_e2e");
    let one = run_tiny(&dir, "1");
    let two = run_tiny(&dir, "2");

    // Thread-count independence, byte for byte.
    for f in [
        "results.csv",
        "domains.csv",
        "boundaries.csv",
        "heatmap_err_pct_2_FF.csv",
    ] {
        let (a, b) = (
            std::fs::read(one.join(f)).unwrap(),
            std::fs::read(two.join(f)).unwrap(),
        );
        assert!(
            !a.is_empty() && a == b,
            "{f} differs between 1 and 2 threads"
        );
    }

    // Rows: 6 points x 3 models; vm = 2 is impossible and costs nothing.
    let rows = read_rows(&one.join("results.csv"));
    assert_eq!(rows.len(), 18);
    let invalid: Vec<_> = rows.iter().filter(|r| r["valid"] == "false").collect();
    assert_eq!(invalid.len(), 6);
    for r in &invalid {
        assert_eq!(r["vm"], "2");
        assert!(r["reason"].contains("vm"), "{}", r["reason"]);
        assert_eq!(r["err_max_1"], "");
    }
    // The derived column t_acc_j = t_f - |dq| / vm.
    let r = rows.iter().find(|r| r["vm"] == "3.4558").unwrap();
    let t_acc: f64 = r["t_acc_1"].parse().unwrap();
    assert!((t_acc - (0.6 - std::f64::consts::FRAC_PI_2 / 3.4558)).abs() < 1e-12);

    // A row equals a direct simulation of the same point, to the last bit.
    let text = tiny_study();
    let sets = [
        ("trajectory.vm".to_string(), "4.7124".to_string()),
        ("arm.links.0.E".to_string(), "2.0e12".to_string()),
        ("arm.links.1.E".to_string(), "2.0e12".to_string()),
    ];
    let cfg = Config::from_toml_str(&text, "tiny", Path::new("sweeps"), &sets).unwrap();
    let direct = Scenario::from_config(&cfg)
        .unwrap()
        .simulate("FF", false)
        .unwrap();
    let m = direct.metrics.unwrap();
    let row = rows
        .iter()
        .find(|r| r["model"] == "FF" && r["vm"] == "4.7124" && r["E"] == "2000000000000")
        .expect("row of the point");
    for j in 0..2 {
        assert_eq!(
            row[&format!("err_max_{}", j + 1)].parse::<f64>().unwrap(),
            m.err_max[j]
        );
        assert_eq!(
            row[&format!("tau_rms_{}", j + 1)].parse::<f64>().unwrap(),
            m.tau_rms[j]
        );
    }
    assert_eq!(row["tip_err_max"].parse::<f64>().unwrap(), m.tip_err_max);

    // Domains follow the rule of docs/physics.md, recomputed here from the rows' err_pct.
    let domains = read_rows(&one.join("domains.csv"));
    assert_eq!(domains.len(), 6);
    for d in &domains {
        let of = |model: &str| {
            rows.iter()
                .find(|r| r["model"] == model && r["vm"] == d["vm"] && r["E"] == d["E"])
                .unwrap()
        };
        if d["vm"] == "2" {
            assert_eq!(d["domain"], "");
            assert!(d["reason"].starts_with("invalid"), "{}", d["reason"]);
            continue;
        }
        let pct = |r: &HashMap<String, String>, j: usize| {
            r[&format!("err_pct_{j}")].parse::<f64>().unwrap()
        };
        let dist = |a: &str| {
            (1..=2)
                .map(|j| (pct(of(a), j) - pct(of("FF"), j)).abs())
                .fold(0.0, f64::max)
        };
        let (d_rr, d_rf) = (dist("RR"), dist("RF"));
        let want = if d_rr <= 1.0 {
            "rigid"
        } else if d_rf <= 1.0 {
            "semi-elastic"
        } else {
            "flexible"
        };
        assert_eq!(d["domain"], want, "{d:?}");
        assert_eq!(d["d_RR"].parse::<f64>().unwrap(), d_rr);
    }
    // Stiffer links are more rigid: at vm 4.7124, E x10 lowers FF's error.
    let ff = |e: &str| {
        rows.iter()
            .find(|r| r["model"] == "FF" && r["vm"] == "4.7124" && r["E"] == e)
            .unwrap()["err_pct_2"]
            .parse::<f64>()
            .unwrap()
    };
    assert!(ff("2000000000000") < ff("200000000000"));

    // The pivot: first column E, header vm, cells equal to the FF rows' err_pct_2.
    let mut p = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_path(one.join("heatmap_err_pct_2_FF.csv"))
        .unwrap();
    let cells: Vec<Vec<String>> = p
        .records()
        .map(|r| r.unwrap().iter().map(String::from).collect())
        .collect();
    assert_eq!(cells[0][1..], ["2", "3.4558", "4.7124"]);
    for line in &cells[1..] {
        for (k, vm) in cells[0][1..].iter().enumerate() {
            let e: f64 = line[0].parse().unwrap();
            let row = rows
                .iter()
                .find(|r| {
                    r["model"] == "FF" && r["vm"] == *vm && r["E"].parse::<f64>().unwrap() == e
                })
                .unwrap();
            assert_eq!(line[k + 1], row["err_pct_2"], "cell vm {vm}, E {e}");
        }
    }

    // Pictures are real files; the manifest counts what happened.
    for f in ["heatmap_err_pct_2_FF.png", "domain_map.png"] {
        let bytes = std::fs::read(one.join(f)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f}");
        assert!(bytes.len() > 5_000, "{f}: {} bytes", bytes.len());
    }
    for f in ["heatmap_err_pct_2_FF.svg", "domain_map.svg"] {
        let svg = std::fs::read_to_string(one.join(f)).unwrap();
        assert!(svg.contains("<svg") && svg.contains("vm"), "{f}");
    }
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["simulations"], 18);
    assert_eq!(manifest["invalid"], 6);
    assert_eq!(manifest["threads"], 1);
    assert_eq!(manifest["config"]["trajectory"]["t_f"], 0.6);

    // A second run into the same folder is refused without --force.
    let study = dir.join("tiny.toml");
    let o = sweep(&[
        "run",
        study.to_str().unwrap(),
        "--out",
        one.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
}

#[test]
fn validate_counts_points_simulations_and_invalid_points() {
    let dir = scratch("sweep_validate");
    let study = dir.join("tiny.toml");
    std::fs::write(&study, tiny_study()).unwrap();
    let o = sweep(&["validate", study.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(
        out.contains("6 points x 3 models = 18 simulations; 2 invalid points"),
        "{out}"
    );
    // The estimate is t_end / dt per valid simulation: RR alone takes 0.6 s / 1 ms = 600 steps.
    let steps: u64 = out
        .split("estimated ")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(steps > 4 * 3 * 600, "{steps}");
}

fn metrics_with(err_pct: [f64; 2]) -> Metrics {
    Metrics {
        err_max: err_pct.to_vec(),
        err_pct: err_pct.to_vec(),
        paper_err: vec![0.0; 2],
        tip_err_max: 0.0,
        tip_err_tf: 0.0,
        defl_max: vec![0.0; 2],
        residual_amp: None,
        residual_rigid_amp: None,
        settle_time: None,
        settled: None,
        tau_peak: vec![0.0; 2],
        tau_rms: vec![0.0; 2],
        work_net: 0.0,
        work_pos: 0.0,
        stress_max: vec![0.0; 2],
        yielded: vec![false; 2],
        defl_ratio_max: 0.0,
        beyond_validity: false,
    }
}

#[test]
fn the_domain_rule_on_constructed_cases() {
    let ff = metrics_with([10.0, 20.0]);
    let m = DomainMetric::ErrPct;
    // RR within eps of FF on the worst joint: rigid.
    let d = classify(
        &metrics_with([9.5, 19.2]),
        Some(&metrics_with([0.0, 0.0])),
        &ff,
        m,
        1.0,
    );
    assert_eq!(d.domain, Domain::Rigid);
    assert!((d.d_rr - 0.8).abs() < 1e-12, "{}", d.d_rr);
    // RR off by 5 on joint 2, RF within: semi-elastic.
    let d = classify(
        &metrics_with([10.0, 15.0]),
        Some(&metrics_with([10.2, 19.5])),
        &ff,
        m,
        1.0,
    );
    assert_eq!(d.domain, Domain::SemiElastic);
    assert!((d.d_rf - 0.5).abs() < 1e-12);
    // Neither: flexible; a NaN distance (a diverged model) never counts as within.
    let d = classify(
        &metrics_with([1.0, 1.0]),
        Some(&metrics_with([f64::NAN, 19.9])),
        &ff,
        m,
        1.0,
    );
    assert_eq!(d.domain, Domain::Flexible);
    assert_eq!((d.e_rr, d.e_rf, d.e_ff), (1.0, 19.9, 20.0));
}

/// Whether a GPU adapter exists; without one the GPU test is skipped, unless CI demands it.
fn gpu_or_skip() -> bool {
    if flexsweep::backend::gpu::GpuContext::new(true).is_ok() {
        return true;
    }
    if std::env::var("SWEEP_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        panic!("SWEEP_REQUIRE_GPU=1 but there is no GPU adapter (install mesa-vulkan-drivers, set WGPU_BACKEND=vulkan)");
    }
    println!("skipped: no GPU adapter");
    false
}

/// `sweep run study --backend backend` into `dir/backend`, which it returns.
fn run_on(study: &Path, dir: &Path, backend: &str) -> PathBuf {
    let out = dir.join(backend);
    let o = sweep(&[
        "run",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        backend,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

#[test]
fn sweep_run_on_the_gpu_agrees_with_the_cpu_within_the_stated_tolerances() {
    if !gpu_or_skip() {
        return;
    }
    let dir = scratch("sweep_gpu");
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let body =
        paper[..paper.find("\n[grid]").unwrap()].replace("elements = 4", "elements = 4\nmodes = 1");
    let study = dir.join("g.toml");
    std::fs::write(&study, format!("{body}\n[grid]\n\"trajectory.vm\" = [2.0, 4.0841]\n\"arm.links.*.E\" = [2.0e11, 2.0e12]\n")).unwrap();
    let (cpu, gpu) = (run_on(&study, &dir, "cpu"), run_on(&study, &dir, "gpu"));
    let manifest = std::fs::read_to_string(gpu.join("manifest.json")).unwrap();
    assert!(manifest.contains("\"backend\": \"gpu: "), "{manifest}");
    let (a, b) = (
        read_rows(&cpu.join("results.csv")),
        read_rows(&gpu.join("results.csv")),
    );
    assert_eq!(a.len(), b.len());
    let mut compared = 0;
    for (c, g) in a.iter().zip(&b) {
        for key in ["point", "model", "valid", "diverged", "steps"] {
            assert_eq!(c[key], g[key], "{key}");
        }
        for (metric, abs, rel) in flexsweep::backend::gpu::TOLERANCES {
            for (col, cv) in c
                .iter()
                .filter(|(k, _)| k.as_str() == *metric || k.starts_with(&format!("{metric}_")))
            {
                let (Ok(x), Ok(y)) = (cv.parse::<f64>(), g[col].parse::<f64>()) else {
                    assert_eq!(*cv, g[col], "{col}");
                    continue;
                };
                assert!(
                    (x - y).abs() <= abs + rel * x.abs(),
                    "{} {col}: cpu {x} gpu {y}",
                    c["model"]
                );
                compared += 1;
            }
        }
    }
    assert!(compared > 100, "{compared} values compared");
}

/// The paper arm with 1 mode per link and `grid` instead of the paper's grid.
fn paper_with_grid(grid: &str) -> String {
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let body =
        paper[..paper.find("\n[grid]").unwrap()].replace("elements = 4", "elements = 4\nmodes = 1");
    format!("{body}\n[grid]\n{grid}\n")
}

fn run_study(dir: &Path, text: &str) -> PathBuf {
    let study = dir.join("study.toml");
    std::fs::write(&study, text).unwrap();
    let out = dir.join("out");
    let o = sweep(&[
        "run",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn has_svg_text(svg: &str, want: &str) -> bool {
    svg.split("<text").skip(1).any(|t| {
        t.find('>')
            .and_then(|a| {
                t[a + 1..]
                    .find("</text>")
                    .map(|b| t[a + 1..a + 1 + b].trim() == want)
            })
            .unwrap_or(false)
    })
}

#[test]
fn a_one_axis_study_draws_its_domain_profile_and_plot_redraws_from_its_files() {
    let dir = scratch("sweep_profile");
    // vm = 2 is an impossible trapezoid (vm < |dq| / t_f): it must show as such.
    let out = run_study(
        &dir,
        &paper_with_grid("\"trajectory.vm\" = [2.0, 3.4558, 4.7124]"),
    );
    let png = std::fs::read(out.join("domain_profile.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let svg = std::fs::read_to_string(out.join("domain_profile.svg")).unwrap();
    for want in [
        "FF ± eps (1)",
        "vm [rad/s]",
        "joint 2 error, % of travel",
        "impossible point (not simulated)",
    ] {
        assert!(has_svg_text(&svg, want), "profile lacks {want:?}");
    }
    // The README's `sweep plot` line, on a one-axis result: `t_acc` is written per joint
    // (`t_acc_1`, `t_acc_2`) and equal for both, so the shared name works.
    let results = out.join("results.csv");
    let fig = dir.join("fig.png");
    let o = sweep(&[
        "plot",
        results.to_str().unwrap(),
        "--x",
        "vm",
        "--y",
        "t_acc",
        "--metric",
        "err_pct_2",
        "--model",
        "FF",
        "-o",
        fig.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(&std::fs::read(&fig).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    // The domain profile again, from the folder.
    let redrawn = dir.join("profile.svg");
    let o = sweep(&[
        "plot",
        out.to_str().unwrap(),
        "--x",
        "vm",
        "--domains",
        "-o",
        redrawn.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(&redrawn).unwrap();
    assert!(has_svg_text(&svg, "FF ± eps (1)"));
    // A column that is not there is bad input naming it and the columns there are.
    let o = sweep(&[
        "plot",
        results.to_str().unwrap(),
        "--x",
        "vm",
        "--y",
        "stiffness",
        "--metric",
        "err_pct_2",
        "--model",
        "FF",
        "-o",
        fig.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no column `stiffness`") && err.contains("t_acc_1"),
        "{err}"
    );
}

#[test]
fn boundaries_are_curves_in_the_plane_with_the_domains_on_each_side() {
    let dir = scratch("sweep_boundaries");
    // The move-time study, 1 mode per link and 3 x 3 points: all three domains appear.
    let text = std::fs::read_to_string("sweeps/move_time.toml").unwrap();
    let body = text[..text.find("\n[grid]").unwrap()].replace("modes = 2", "modes = 1");
    let out = run_study(
        &dir,
        &format!(
            "{body}\n[grid]\n\"trajectory.t_f\" = [0.6, 2.5, 8.0]\n\"arm.links.1.E\" = {{ from = 1.0e9, to = 1.0e11, steps = 3, log = true }}\n"
        ),
    );
    let domains = read_rows(&out.join("domains.csv"));
    let node = |t_f: f64, e: f64| {
        domains
            .iter()
            .find(|d| {
                d["t_f"].parse::<f64>().unwrap() == t_f && d["E"].parse::<f64>().unwrap() == e
            })
            .unwrap()
    };
    let mut r = csv::Reader::from_path(out.join("boundaries.csv")).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        header,
        ["curve", "left", "right", "closed", "vertex", "t_f", "E"]
    );
    let rows = read_rows(&out.join("boundaries.csv"));
    assert!(
        !rows.is_empty(),
        "no boundary in a study with several domains"
    );
    let rank = |d: &str| {
        ["rigid", "semi-elastic", "flexible"]
            .iter()
            .position(|x| *x == d)
    };
    let grid = |key: &str| {
        let mut v: Vec<f64> = domains.iter().map(|d| d[key].parse().unwrap()).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let (ts, es) = (grid("t_f"), grid("E"));
    assert_eq!((ts.len(), es.len()), (3, 3));
    let mut on_edges = 0;
    for row in &rows {
        let (left, right) = (rank(&row["left"]).unwrap(), rank(&row["right"]).unwrap());
        assert!(
            left < right,
            "the more rigid domain is on the left: {row:?}"
        );
        let (t, e): (f64, f64) = (row["t_f"].parse().unwrap(), row["E"].parse().unwrap());
        assert!(
            (ts[0]..=ts[2]).contains(&t) && (es[0]..=es[2]).contains(&e),
            "{row:?}"
        );
        // A vertex on a grid edge lies where the deciding distance, linear in the drawn
        // coordinate between the two nodes (log10 E, t_f), equals eps; the nodes carry exactly
        // its two labels.
        let pct = |d: &HashMap<String, String>, key: &str| d[key].parse::<f64>().unwrap();
        let check = |a: &HashMap<String, String>, b: &HashMap<String, String>, s: f64| {
            let mut labels = [rank(&a["domain"]), rank(&b["domain"])];
            labels.sort();
            assert_eq!(labels, [Some(left), Some(right)], "{row:?}");
            let key = if left == 0 { "d_RR" } else { "d_RF" };
            let want = ((1.0 - pct(a, key)) / (pct(b, key) - pct(a, key))).clamp(1e-6, 1.0 - 1e-6);
            assert!(
                (s - want).abs() < 1e-9,
                "{row:?}: at {s}, eps crossed at {want}"
            );
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
        if let Some(i) = ts.iter().position(|g| close(t, *g)) {
            let k = (0..2).find(|k| e >= es[*k] && e <= es[k + 1]).unwrap();
            let s = (e.log10() - es[k].log10()) / (es[k + 1].log10() - es[k].log10());
            check(node(ts[i], es[k]), node(ts[i], es[k + 1]), s);
            on_edges += 1;
        } else if let Some(j) = es.iter().position(|g| close(e, *g)) {
            let k = (0..2).find(|k| t >= ts[*k] && t <= ts[k + 1]).unwrap();
            let s = (t - ts[k]) / (ts[k + 1] - ts[k]);
            check(node(ts[k], es[j]), node(ts[k + 1], es[j]), s);
            on_edges += 1;
        }
    }
    assert!(on_edges >= 2, "{on_edges} vertices on grid edges");
    // The picture draws exactly these curves: one legend entry per pair, redrawn alike.
    let pairs: std::collections::BTreeSet<String> = rows
        .iter()
        .map(|r| format!("{} | {}", r["left"], r["right"]))
        .collect();
    let map = std::fs::read_to_string(out.join("domain_map.svg")).unwrap();
    let redrawn = dir.join("map.svg");
    let o = sweep(&[
        "plot",
        out.to_str().unwrap(),
        "--x",
        "t_f",
        "--y",
        "E",
        "--domains",
        "-o",
        redrawn.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let again = std::fs::read_to_string(&redrawn).unwrap();
    for svg in [&map, &again] {
        for p in &pairs {
            assert!(has_svg_text(svg, p), "legend lacks {p:?}");
        }
        assert!(has_svg_text(svg, "E [Pa], log"));
    }
}

/// Where the open-loop arm is chaotic (a heavy payload: it runs away or bends past the
/// validity threshold), f32 and f64 disagree by more than any tolerance; the GPU path hands
/// those runs to the CPU, so every label is the CPU's. The points are those of
/// sweeps/payload.toml whose labels differed before (vm 2.7 and 2.83 at payload 0.4-0.6).
#[test]
fn gpu_sweep_labels_equal_the_cpu_where_the_arm_is_chaotic() {
    if !gpu_or_skip() {
        return;
    }
    let dir = scratch("sweep_gpu_chaotic");
    let file = std::fs::read_to_string("sweeps/payload.toml").unwrap();
    let head = &file[..file.find("\n[grid]").unwrap()];
    let study = dir.join("p.toml");
    std::fs::write(
        &study,
        format!("{head}\n[grid]\n\"trajectory.vm\" = [2.7, 2.8315789473684214]\n\"arm.payload_ratio\" = [0.1, 0.4, 0.5, 0.6]\n"),
    )
    .unwrap();
    let (cpu, gpu) = (run_on(&study, &dir, "cpu"), run_on(&study, &dir, "gpu"));
    let (a, b) = (
        read_rows(&cpu.join("domains.csv")),
        read_rows(&gpu.join("domains.csv")),
    );
    assert_eq!(a.len(), 8);
    for (c, g) in a.iter().zip(&b) {
        for key in ["domain", "beyond_validity", "reason"] {
            assert_eq!(c[key], g[key], "point {} {key}", c["point"]);
        }
    }
    // The runs that went back to the CPU are the CPU's own rows, to the last digit; the
    // others came from the GPU (some of each, or the test shows nothing).
    let (a, b) = (
        read_rows(&cpu.join("results.csv")),
        read_rows(&gpu.join("results.csv")),
    );
    let sensitive = |r: &HashMap<String, String>| {
        r["diverged"] == "true" || r.get("beyond_validity").is_some_and(|v| v == "true")
    };
    let mut redone = 0;
    for (c, g) in a.iter().zip(&b) {
        if sensitive(g) {
            assert_eq!(c, g, "point {} {}", c["point"], c["model"]);
            redone += 1;
        }
    }
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(gpu.join("manifest.json")).unwrap()).unwrap();
    let on_gpu = manifest["rate_by_backend"]["gpu"]["simulations"]
        .as_u64()
        .unwrap_or(0);
    assert!(
        redone > 0 && on_gpu > 0,
        "redone {redone}, on the GPU {on_gpu}"
    );
    assert_eq!(
        on_gpu as usize + redone,
        a.len(),
        "every other run is the GPU's"
    );
}
