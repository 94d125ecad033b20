//! Every bad input gets its own clear message and exit code 2, never a panic: syntax errors,
//! unknown keys, wrong types, impossible values, missing files, unwritable folders, empty or
//! oversized grids, model strings that do not fit the arm.

use std::path::PathBuf;
use std::process::Command;

fn scratch() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("errors");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Write a variant of paper.toml, run `sweep <cmd> file [extra]`, return (exit code, stderr).
fn run_variant(
    name: &str,
    cmd: &str,
    edit: &dyn Fn(&str) -> String,
    extra: &[&str],
) -> (i32, String) {
    let paper =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/paper.toml")).unwrap();
    let path = scratch().join(format!("{name}.toml"));
    std::fs::write(&path, edit(&paper)).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .arg(cmd)
        .arg(&path)
        .args(extra)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!err.contains("panicked"), "{name}: {err}");
    (o.status.code().unwrap_or(-1), err)
}

fn expect(name: &str, cmd: &str, edit: &dyn Fn(&str) -> String, extra: &[&str], needles: &[&str]) {
    let (code, err) = run_variant(name, cmd, edit, extra);
    assert_eq!(code, 2, "{name}: exit {code}: {err}");
    for n in needles {
        assert!(err.contains(n), "{name}: `{n}` not in: {err}");
    }
}

fn without_grid(p: &str) -> String {
    p[..p.find("\n[grid]").unwrap()].to_string()
}

#[test]
fn syntax_error_names_file_line_and_column() {
    let paper =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/paper.toml")).unwrap();
    let line = paper
        .lines()
        .position(|l| l.starts_with("t_f = 0.6"))
        .unwrap()
        + 1;
    expect(
        "syntax",
        "simulate",
        &|p| p.replace("t_f = 0.6", "t_f = = 0.6"),
        &[],
        &[&format!("syntax.toml, line {line}, column 7"), "syntax"],
    );
}

#[test]
fn unknown_key_names_it_and_suggests_the_nearest() {
    expect(
        "unknown",
        "simulate",
        &|p| p.replace("foreshortening = true", "foreshortenning = true"),
        &[],
        &[
            "unknown.toml, line",
            "`foreshortenning`",
            "did you mean `foreshortening`",
        ],
    );
}

#[test]
fn wrong_type_names_the_path_the_value_and_what_is_allowed() {
    expect(
        "type",
        "simulate",
        &|p| p.replacen("elements = 4", "elements = \"four\"", 1),
        &[],
        &["arm.links[0].elements", "\"four\"", "whole number"],
    );
}

#[test]
fn impossible_values_name_the_path_the_value_and_the_bound() {
    expect(
        "neg",
        "simulate",
        &|p| p.replacen("length = 0.5", "length = -0.5", 1),
        &[],
        &["arm.links[0].length = -0.5", "must be > 0"],
    );
    // A trapezoid outside its range names the bound.
    expect(
        "vm",
        "simulate",
        &|p| p.replace("vm = 4.7124 ", "vm = 9.0 "),
        &[],
        &["vm", "9"],
    );
}

#[test]
fn a_missing_trajectory_table_names_the_file() {
    expect(
        "table",
        "simulate",
        &|p| {
            p.replace(
                "profile = \"trapezoidal\"",
                "profile = \"table\"\nfile = \"missing.csv\"",
            )
        },
        &[],
        &["missing.csv", "No such file"],
    );
}

#[test]
fn a_trajectory_table_for_another_arm_names_the_file_and_both_counts() {
    // Three joints' columns for the two-link paper arm: before, the run panicked (exit 101)
    // deep in the model; the count is a property of the input and is refused up front.
    std::fs::write(
        scratch().join("three_joints.csv"),
        "t,q_1,q_2,q_3\n0,0,0,0\n0.3,0.5,0.5,0.5\n0.6,1,1,1\n",
    )
    .unwrap();
    let table = |p: &str| {
        p.replace(
            "profile = \"trapezoidal\"",
            "profile = \"table\"\nfile = \"three_joints.csv\"",
        )
    };
    for cmd in ["simulate", "run", "validate"] {
        let line = sweep_line(&table(include_str!("../sweeps/paper.toml")), "file = ");
        expect(
            &format!("table_count_{cmd}"),
            cmd,
            &table,
            &["--out", scratch().join("table_count_out").to_str().unwrap()]
                [..if cmd == "run" { 2 } else { 0 }],
            &[
                &format!("table_count_{cmd}.toml, line {line}: trajectory.file"),
                "three_joints.csv` has 3 joint columns (q_1..q_3) but the arm has 2 links",
            ],
        );
    }
}

#[test]
fn a_grid_axis_that_sets_nothing_stops_the_run_before_it_starts() {
    let out = scratch().join("vmax_out");
    let _ = std::fs::remove_dir_all(&out);
    let edit = |p: &str| p.replace("\"trajectory.vm\" = [", "\"trajectory.vmax\" = [");
    let line = sweep_line(
        &edit(include_str!("../sweeps/paper.toml")),
        "\"trajectory.vmax\"",
    );
    expect(
        "vmax",
        "run",
        &edit,
        &["--out", out.to_str().unwrap(), "--backend", "cpu"],
        &[
            &format!("vmax.toml, line {line}: grid.trajectory.vmax"),
            "did you mean `trajectory.vm`?",
        ],
    );
    assert!(!out.exists(), "a refused study wrote {}", out.display());
}

/// The 1-based line of the first line of `text` that starts with `start`.
fn sweep_line(text: &str, start: &str) -> usize {
    text.lines().position(|l| l.starts_with(start)).unwrap() + 1
}

#[test]
fn a_model_with_more_links_than_the_arm_is_refused() {
    expect(
        "models",
        "simulate",
        &|p| {
            p.replace(
                "models = [\"RR\", \"RF\", \"FF\"]",
                "models = [\"RR\", \"RFF\"]",
            )
        },
        &[],
        &["simulation.models[1]", "RFF", "3 links but the arm has 2"],
    );
}

#[test]
fn grids_empty_or_too_large_and_folders_unwritable() {
    expect(
        "empty",
        "run",
        &|p| format!("{}\n[grid]\n", without_grid(p)),
        &[],
        &["[grid] table has no axes"],
    );
    let big = |p: &str| {
        format!(
            "{}\n[grid]\n\"trajectory.vm\" = {{ from = 3.0, to = 4.0, steps = 1000 }}\n\"arm.links.*.E\" = {{ from = 1e11, to = 1e12, steps = 200 }}\n",
            without_grid(p)
        )
    };
    expect(
        "big",
        "run",
        &big,
        &[],
        &["200000 points", "--max-points 100000", "--yes"],
    );
    // The limit is the user's: a smaller one refuses a small grid too.
    expect(
        "limit",
        "run",
        &|p| p.to_string(),
        &["--max-points", "2"],
        &["3 points, more than --max-points 2"],
    );
    let file = scratch().join("blocker");
    std::fs::write(&file, "a file, not a folder").unwrap();
    let out = file.join("out");
    expect(
        "unwritable",
        "run",
        &|p| p.to_string(),
        &["--out", out.to_str().unwrap()],
        &["cannot create output folder", "blocker"],
    );
    expect(
        "noshard",
        "run",
        &|p| p.to_string(),
        &["--shard", "x/2"],
        &["--shard `x/2`"],
    );
}

#[test]
fn sweep_plot_names_missing_columns_and_models() {
    let dir = scratch();
    let csv = dir.join("r.csv");
    std::fs::write(&csv, "point,model,vm,t_acc,err_pct_2\n0,FF,3,0.1,1.5\n").unwrap();
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
            .arg("plot")
            .arg(&csv)
            .args(args)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let png = dir.join("f.png");
    let p = png.to_str().unwrap();
    let (code, err) = run(&[
        "--x",
        "vm",
        "--y",
        "t_acc",
        "--metric",
        "err_pct_3",
        "--model",
        "FF",
        "-o",
        p,
    ]);
    assert_eq!(code, Some(2));
    assert!(err.contains("no column `err_pct_3`"), "{err}");
    let (code, err) = run(&[
        "--x",
        "vm",
        "--y",
        "t_acc",
        "--metric",
        "err_pct_2",
        "--model",
        "RF",
        "-o",
        p,
    ]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("no rows of model `RF`") && err.contains("FF"),
        "{err}"
    );
    let (code, err) = run(&[
        "--x",
        "vm",
        "--y",
        "t_acc",
        "--metric",
        "err_pct_2",
        "--model",
        "FF",
        "-o",
        p,
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
}

#[test]
fn validate_of_a_huge_grid_reports_its_size_without_resolving_it() {
    let huge = |p: &str| {
        format!(
            "{}\n[grid]\n\"trajectory.vm\" = {{ from = 2.7, to = 5.2, steps = 1000000 }}\n\"arm.links.*.E\" = {{ from = 1e10, to = 1e12, steps = 1000000, log = true }}\n",
            without_grid(p)
        )
    };
    let paper =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/paper.toml")).unwrap();
    let path = scratch().join("huge.toml");
    std::fs::write(&path, huge(&paper)).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .arg("validate")
        .arg(&path)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        out.contains("1000000000000 points x 3 models = 3000000000000 simulations"),
        "{out}"
    );
    assert!(out.contains("points not resolved"), "{out}");
}

#[test]
fn backend_gpu_without_an_adapter_is_a_clear_error_not_a_panic() {
    // DX12 does not exist on Linux: wgpu finds no adapter at all.
    if !cfg!(target_os = "linux") {
        return;
    }
    let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args([
            "simulate",
            "sweeps/paper.toml",
            "--model",
            "RR",
            "--backend",
            "gpu",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("WGPU_BACKEND", "dx12")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--backend gpu: no GPU adapter found") && err.contains("--backend cpu"),
        "{err}"
    );
    // auto falls back to the CPU and says so.
    let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args([
            "simulate",
            "sweeps/paper.toml",
            "--model",
            "RR",
            "--backend",
            "auto",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("WGPU_BACKEND", "dx12")
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("using the CPU path"));
}
