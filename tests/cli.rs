//! The `sweep` binary end to end: what a user types, what they get back (exit codes, tables,
//! files), checked against the library computing the same thing.

use std::path::PathBuf;
use std::process::{Command, Output};

fn sweep(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the sweep binary runs")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const FAST: [&str; 4] = [
    "--set",
    "arm.links.0.modes=2",
    "--set",
    "arm.links.1.modes=2",
];

#[test]
fn simulate_paper_prints_every_model_the_domain_and_writes_the_series() {
    let dir = scratch("cli_simulate");
    let series = dir.join("series.csv");
    let figure = dir.join("figure.png");
    let mut args = vec![
        "simulate",
        "sweeps/paper.toml",
        "--series",
        series.to_str().unwrap(),
        "--plot",
        figure.to_str().unwrap(),
    ];
    args.extend(FAST);
    let out = sweep(&args);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    for m in ["model RR", "model RF", "model FF", "domain"] {
        assert!(stdout.contains(m), "missing `{m}` in\n{stdout}");
    }
    assert!(stderr.contains("[grid] table is ignored"), "{stderr}");
    let png = std::fs::read(&figure).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        png.len() > 20_000,
        "the figure has content: {} bytes",
        png.len()
    );
    // The series: exactly the columns, 601 samples (every 1 ms over 0.6 s) per model.
    let mut r = csv::Reader::from_path(&series).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let want = "model,t,q_ref_1,q_1,qd_1,tau_1,q_ref_2,q_2,qd_2,tau_2,tip_x,tip_y,tip_ref_x,tip_ref_y,defl_1,defl_2";
    assert_eq!(header.join(","), want);
    let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    assert_eq!(rows.len(), 3 * 601);
    // The last sample of each model is at t_f and its reference is the goal, pi/2.
    let last_rr = rows.iter().rfind(|x| &x[0] == "RR").unwrap();
    assert_eq!(&last_rr[1], "0.6");
    let q_ref: f64 = last_rr[2].parse().unwrap();
    assert!((q_ref - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    // RR follows its own inverse dynamics: the joint stays on the reference.
    let q: f64 = last_rr[3].parse().unwrap();
    assert!((q - q_ref).abs() < 1e-9, "{q} vs {q_ref}");
}

#[test]
fn modes_prints_the_clamped_free_frequencies() {
    let out = sweep(&["modes", "sweeps/paper.toml"]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    // Link 2 carries nothing at its tip: (1.8751)^2 sqrt(EI / (rho A L^4)).
    let analytic =
        1.8751041f64.powi(2) * (2.0e11 * 9.0e-11 / (7800.0 * 1.2e-4 * 0.5f64.powi(4))).sqrt();
    let line = stdout
        .lines()
        .find(|l| l.contains("link 2"))
        .expect("link 2 line");
    let first: f64 = line
        .split(':')
        .nth(1)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (first - analytic).abs() / analytic < 1e-3,
        "{first} vs {analytic}"
    );
}

#[test]
fn bad_input_is_exit_2_with_a_message_that_says_where() {
    let dir = scratch("cli_bad");
    let text_ok = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let bad = dir.join("typo.toml");
    std::fs::write(
        &bad,
        text_ok.replace("payload_ratio = 0.0", "payload_ratoi = 0.0"),
    )
    .unwrap();
    let out = sweep(&["simulate", bad.to_str().unwrap()]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("payload_ratoi") && stderr.contains("payload_ratio"),
        "{stderr}"
    );
    assert!(
        stderr.contains("typo.toml, line 14"),
        "names the file and line: {stderr}"
    );

    let out = sweep(&[
        "simulate",
        "sweeps/paper.toml",
        "--set",
        "trajectory.vm=9.0",
    ]);
    let (_, stderr) = text(&out);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("vm"), "{stderr}");

    let out = sweep(&["simulate", "no/such/file.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).1.contains("no/such/file.toml"));

    let out = sweep(&["simulate", "sweeps/paper.toml", "--model", "RFF"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).1.contains("RFF"));
}

#[test]
fn probing_adapters_without_a_runtime_dir_prints_no_error() {
    // Mesa's Vulkan drivers (lavapipe here) made libwayland print
    // `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` twice while the
    // adapters were probed, on runs that then succeeded on the CPU.
    for runtime in [None, Some("relative/dir")] {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_sweep"));
        cmd.args(["simulate", "sweeps/paper.toml", "--model", "RR"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("WGPU_BACKEND", "vulkan")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        match runtime {
            None => cmd.env_remove("XDG_RUNTIME_DIR"),
            Some(dir) => cmd.env("XDG_RUNTIME_DIR", dir),
        };
        let child = cmd.spawn().unwrap();
        let pid = child.id();
        let out = child.wait_with_output().unwrap();
        let (stdout, stderr) = text(&out);
        assert!(out.status.success(), "{stderr}");
        assert!(stdout.contains("model RR"), "{stdout}");
        assert!(!stderr.contains("XDG_RUNTIME_DIR"), "{runtime:?}: {stderr}");
        assert!(!stderr.contains("error"), "{runtime:?}: {stderr}");
        // The private runtime folder goes with the process.
        let private = std::env::temp_dir().join(format!("flexsweep-runtime-{pid}"));
        assert!(!private.exists(), "{} was left behind", private.display());
    }
}

/// `progress: P% (k/n simulations, S of T estimated RK4 steps), ...` -> (P, k, n, S, T).
fn progress_line(line: &str) -> Option<(u64, usize, usize, u64, u64)> {
    let rest = line.strip_prefix("progress: ")?;
    let (p, rest) = rest.split_once("% (")?;
    let (k, rest) = rest.split_once('/')?;
    let (n, rest) = rest.split_once(" simulations, ")?;
    let (s, rest) = rest.split_once(" of ")?;
    let (t, _) = rest.split_once(" estimated RK4 steps")?;
    Some((
        p.parse().ok()?,
        k.parse().ok()?,
        n.parse().ok()?,
        s.parse().ok()?,
        t.parse().ok()?,
    ))
}

/// Whether `text` is a number written with exactly 3 significant digits.
fn three_significant(text: &str) -> bool {
    let mantissa = text.split('e').next().unwrap_or("");
    let digits: String = mantissa.chars().filter(|c| c.is_ascii_digit()).collect();
    let significant = digits.trim_start_matches('0');
    // trailing zeros of a whole number (1100) are significant only up to the third digit
    let whole = !mantissa.contains('.');
    let n = if whole {
        significant
            .len()
            .min(3)
            .max(significant.trim_end_matches('0').len())
    } else {
        significant.len()
    };
    n == 3 && text.parse::<f64>().is_ok()
}

#[test]
fn progress_in_a_log_counts_estimated_steps_and_rates_have_3_digits() {
    use flexsweep::sweep::plan::Plan;
    let dir = scratch("cli_progress");
    let out = dir.join("out");
    let mut args = vec![
        "run",
        "sweeps/paper.toml",
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
        "--threads",
        "1",
        "--chunk-points",
        "1",
    ];
    args.extend(FAST);
    // stderr is a pipe here, as in a Slurm log: lines, not a bar.
    let o = sweep(&args);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stderr}");

    // The library's estimate of every item, in the order one thread runs them.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let sets: Vec<(String, String)> = FAST
        .chunks(2)
        .map(|p| {
            let (k, v) = p[1].split_once('=').unwrap();
            (k.to_string(), v.to_string())
        })
        .collect();
    let plan = Plan::load(&root.join("sweeps/paper.toml"), &sets).unwrap();
    let mut estimates = vec![];
    for p in 0..plan.n_points() {
        let s = plan.setup(p).scenario.unwrap();
        for m in &plan.models {
            estimates.push(plan.estimate_steps(&s, m).unwrap());
        }
    }
    let total: u64 = estimates.iter().sum();
    // ... which is what `sweep validate` prints.
    let mut vargs = vec!["validate", "sweeps/paper.toml"];
    vargs.extend(FAST);
    let (vout, _) = text(&sweep(&vargs));
    assert!(
        vout.contains(&format!("estimated {total} RK4 steps")),
        "{total} not in {vout}"
    );

    let lines: Vec<_> = stderr.lines().filter_map(progress_line).collect();
    assert!(!lines.is_empty(), "no progress lines in:\n{stderr}");
    for &(p, k, n, s, t) in &lines {
        assert_eq!((n, t), (estimates.len(), total), "{stderr}");
        // weighted by steps: after k simulations, the steps of those k
        assert_eq!(s, estimates[..k].iter().sum::<u64>(), "{stderr}");
        assert_eq!(p, s * 100 / t, "{stderr}");
    }
    assert_eq!(lines.last().unwrap().0, 100, "{stderr}");
    // A rigid model is a few % of the steps: counting simulations would have reported 1/9.
    let rr_share = estimates[0] as f64 / total as f64;
    assert!(rr_share < 0.05, "RR is {rr_share} of the steps");
    assert!(
        lines[0].1 > 1,
        "a line after the first, cheap simulation:\n{stderr}"
    );

    let summary = stdout
        .lines()
        .find(|l| l.contains("simulations/s on"))
        .unwrap_or_else(|| panic!("no summary in {stdout}"));
    let rate = summary
        .split(" simulations/s")
        .next()
        .unwrap()
        .rsplit(' ')
        .next()
        .unwrap();
    assert!(three_significant(rate), "`{rate}` in {summary}");
}

#[test]
fn bench_names_each_measurement_and_prints_rates_with_3_digits() {
    let o = sweep(&[
        "bench",
        "--backend",
        "cpu",
        "--points",
        "2,3",
        "--t-end",
        "0.02",
        "--case",
        "modes",
    ]);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stderr}");
    // The header, one row per measurement, then the note on the GPU/CPU ratio column.
    let rows: Vec<&str> = stdout
        .lines()
        .skip(1)
        .filter(|l| !l.starts_with("vs cpu:"))
        .collect();
    let announced: Vec<&str> = stderr.lines().filter(|l| l.starts_with("bench ")).collect();
    assert_eq!(announced.len(), rows.len(), "{stderr}\n{stdout}");
    for (k, line) in announced.iter().enumerate() {
        assert!(
            line.starts_with(&format!("bench {}/{}: cpu ", k + 1, rows.len())),
            "{line}"
        );
    }
    for row in rows {
        let cells: Vec<&str> = row.split_whitespace().collect();
        let n = cells.len();
        // ... sims/s, steps x sims/s, failed
        for rate in [cells[n - 3], cells[n - 2]] {
            assert!(three_significant(rate), "`{rate}` in {row}");
        }
    }
}

#[test]
fn rates_are_written_with_3_significant_digits() {
    use flexsweep::output::text::sig3;
    for (x, want) in [
        (0.3, "0.300"),
        (12.345, "12.3"),
        (1096.86, "1100"),
        (999.6, "1000"),
        (2.7345e8, "2.73e8"),
        (0.0001234, "1.23e-4"),
        (999_999.9, "1.00e6"),
        (-45.67, "-45.7"),
        (0.0, "0"),
    ] {
        assert_eq!(sig3(x), want, "sig3({x})");
        if x != 0.0 {
            // the value read back is within half a unit of the third digit
            let back: f64 = sig3(x).parse().unwrap();
            assert!((back - x).abs() <= 0.005 * x.abs(), "sig3({x}) = {back}");
        }
    }
}

#[test]
fn a_closed_pipe_ends_the_output_quietly_with_exit_0() {
    // `sweep simulate ... | head -1`: the reader goes away before the table is printed. Like
    // ripgrep, the binary then stops quietly with success instead of panicking (exit 101).
    let mut args = vec!["simulate", "sweeps/paper.toml", "--backend", "cpu"];
    args.extend(FAST);
    for args in [args, vec!["validate", "sweeps/paper.toml"]] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sweep"))
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Close the read end before the first line is written: every write then fails.
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        let (_, err) = text(&o);
        println!("{}: {:?}, stderr {err:?}", args[0], o.status);
        assert_eq!(o.status.code(), Some(0), "{err}");
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{err}"
        );
    }
}

/// Whether a GPU adapter (lavapipe included) is there; without one the GPU tests print a skip
/// line, and with SWEEP_REQUIRE_GPU=1 its absence is a failure (as in tests/gpu.rs).
fn gpu_or_skip() -> bool {
    match flexsweep::backend::gpu::GpuContext::new(true) {
        Ok(_) => true,
        Err(e) => {
            if std::env::var("SWEEP_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("SWEEP_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            eprintln!("skipped: no GPU adapter ({e})");
            false
        }
    }
}

/// The models of a metrics table whose run diverged or went beyond validity.
fn untrusted_models(table: &str) -> Vec<String> {
    let mut out = vec![];
    let mut model = None;
    for line in table.lines() {
        if let Some(rest) = line.strip_prefix("model ") {
            model = rest.split_whitespace().next().map(str::to_string);
        } else if line.contains("DIVERGED") || line.contains("BEYOND VALIDITY") {
            if let Some(m) = model.take() {
                out.push(m);
            }
        }
    }
    out
}

#[test]
fn simulate_on_the_gpu_notes_runs_that_f32_does_not_decide() {
    // A heavy payload at vm 2.7 (sweeps/payload.toml): the flexible runs bend past validity or
    // run away, where `sweep run` takes the CPU's f64 run instead of the f32 kernel's.
    // `simulate --backend gpu` has one run per model and nothing to redo: it says so.
    if !gpu_or_skip() {
        return;
    }
    let point = [
        "--set",
        "trajectory.vm=2.7",
        "--set",
        "arm.payload_ratio=0.5",
    ];
    let args = |backend| {
        let mut a = vec!["simulate", "sweeps/payload.toml", "--backend", backend];
        a.extend(point);
        a
    };
    let o = sweep(&args("gpu"));
    let (stdout, stderr) = text(&o);
    println!("{stdout}{stderr}");
    assert!(o.status.success(), "{stderr}");
    let flagged = untrusted_models(&stdout);
    assert!(!flagged.is_empty(), "no run beyond validity: {stdout}");
    let notes: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("ran on the GPU in f32"))
        .collect();
    // One note per such model, one line each, naming it and the way to the f64 result.
    assert_eq!(notes.len(), flagged.len(), "{stderr}");
    for m in &flagged {
        let note = notes
            .iter()
            .find(|l| l.starts_with(&format!("note: model {m} ")))
            .unwrap_or_else(|| panic!("no note for {m}: {stderr}"));
        assert!(
            note.contains("--backend cpu") && note.contains("f64"),
            "{note}"
        );
    }
    // The rigid model is within validity on the GPU too: no note for it.
    assert!(!flagged.contains(&"RR".to_string()));
    // The CPU path is the f64 result: no note.
    let o = sweep(&args("cpu"));
    let (stdout_cpu, stderr_cpu) = text(&o);
    assert!(o.status.success(), "{stderr_cpu}");
    assert!(!stderr_cpu.contains("ran on the GPU"), "{stderr_cpu}");
    println!(
        "flagged on the GPU {flagged:?}, on the CPU {:?}",
        untrusted_models(&stdout_cpu)
    );
    // A point within validity on the GPU (the paper's, 2 modes, links 10 x stiffer): no note.
    let mut a = vec!["simulate", "sweeps/paper.toml", "--backend", "gpu"];
    a.extend(FAST);
    a.extend(["--set", "arm.links.0.E=2e12", "--set", "arm.links.1.E=2e12"]);
    let o = sweep(&a);
    let (stdout, stderr) = text(&o);
    assert!(o.status.success(), "{stderr}");
    assert!(stdout.matches("defl_ratio_max").count() == 3, "{stdout}");
    assert!(untrusted_models(&stdout).is_empty(), "{stdout}");
    assert!(!stderr.contains("ran on the GPU"), "{stderr}");
}

/// `err_max` of joint `j` (1-based) in the metrics table of `model`, as `simulate` prints it.
fn table_err_max(out: &str, model: &str, j: usize) -> f64 {
    let start = out
        .find(&format!("model {model} "))
        .unwrap_or_else(|| panic!("no table of {model}: {out}"));
    out[start..]
        .lines()
        .find_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.len() > 2 && f[0] == j.to_string()).then(|| f[1].parse().unwrap())
        })
        .unwrap()
}

#[test]
fn simulate_puts_exact_links_beside_floating_ones() {
    // Link 2 exact (2 modes, fast): RF bends it and gets the comparison, RR does not; the
    // floating column is what `simulate` prints for the floating point itself, the exact
    // column what it printed above.
    let exact = [
        &FAST[..],
        &[
            "--set",
            "arm.links.1.kinematics=exact",
            "--model",
            "RR",
            "--model",
            "RF",
        ],
    ]
    .concat();
    let o = sweep(&[&["simulate", "sweeps/paper.toml"], &exact[..]].concat());
    assert!(o.status.success(), "{o:?}");
    let (out, _) = text(&o);
    let plain = sweep(
        &[
            &["simulate", "sweeps/paper.toml", "--model", "RF"],
            &FAST[..],
        ]
        .concat(),
    );
    let (plain, _) = text(&plain);
    assert!(!plain.contains("beside floating"), "{plain}");
    let rows: Vec<Vec<&str>> = out
        .lines()
        .skip_while(|l| !l.starts_with("exact links beside floating ones"))
        .skip(2)
        .map(|l| l.split_whitespace().collect())
        .collect();
    println!("{out}");
    assert_eq!(rows.len(), 6, "RF only, 6 rows: {rows:?}");
    assert!(rows.iter().all(|r| r[0] == "RF"));
    for j in 1..=2 {
        let r = &rows[j - 1];
        assert_eq!(r[1], format!("err_max_{j}"));
        let (e, f): (f64, f64) = (r[3].parse().unwrap(), r[4].parse().unwrap());
        assert_eq!(e, table_err_max(&out, "RF", j));
        assert_eq!(f, table_err_max(&plain, "RF", j));
        assert!(e != f, "the two kinematics give different numbers");
        let change: f64 = r[5].parse().unwrap();
        assert!((change - 100.0 * (e - f) / f).abs() < 0.051, "{r:?}");
    }
}

#[test]
fn modes_prints_masses_rounded_and_simulate_warns_of_a_table_that_starts_moving() {
    // A payload of 0.5 kg as a ratio of link 2's 0.468 kg: the product carries rounding noise
    // (0.49999999999999994), which the line must not.
    let out = sweep(&[
        "modes",
        "sweeps/paper.toml",
        "--set",
        "arm.payload_ratio=1.0683760683760684",
    ]);
    let (stdout, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("link 2 (tip mass 0.5 kg, tip inertia 0 kg m^2)"),
        "{stdout}"
    );
    // A table of positions on a straight line starts at 1 rad/s: `simulate` says how to give qd.
    let dir = scratch("cli_table_warning");
    let rows: String = (0..=6)
        .map(|k| format!("{t},{t},{t}\n", t = 0.1 * k as f64))
        .collect();
    std::fs::write(dir.join("ref.csv"), format!("t,q_1,q_2\n{rows}")).unwrap();
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let study = paper
        .replace(
            "profile = \"trapezoidal\"  #",
            "profile = \"table\"\nfile = \"ref.csv\"  #",
        )
        .replace("t_f = 0.6\n", "")
        .replace("vm = 4.7124 ", "# vm ");
    std::fs::write(dir.join("table.toml"), study).unwrap();
    let study = dir.join("table.toml");
    let out = sweep(&[
        "simulate",
        study.to_str().unwrap(),
        "--model",
        "RR",
        "--set",
        "arm.links.0.modes=2",
    ]);
    let (_, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    let warning = stderr
        .lines()
        .find(|l| l.starts_with("warning: trajectory.file `ref.csv`"))
        .unwrap_or_else(|| panic!("no warning in\n{stderr}"));
    assert!(
        warning.contains("1 rad/s at joint 1, 1 rad/s at joint 2")
            && warning.contains("add columns qd_1..qd_2"),
        "{warning}"
    );
}
