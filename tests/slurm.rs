//! Slurm scripts: the array and merge scripts `sweep slurm` renders, their quoting (checked by
//! running them through bash), validation, and submission against a stand-in `sbatch`.

use flexsweep::study::slurm::{render, write_and_submit, SlurmError, SlurmOptions};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// Tests that spawn processes or change PATH take this, so that no child starts while PATH
/// points at a stand-in.
static PROCESSES: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    PROCESSES.lock().unwrap_or_else(|e| e.into_inner())
}

fn options(tasks: usize) -> SlurmOptions {
    SlurmOptions {
        study: PathBuf::from("/data/studies/grid.toml"),
        tasks,
        partition: None,
        time: None,
        out_dir: PathBuf::from("/scratch/run1"),
        sweep_bin: PathBuf::from("/opt/flexsweep/bin/sweep"),
        cpus_per_task: None,
        job_name: "flexsweep".into(),
        force: false,
    }
}

/// A fresh, empty folder under cargo's scratch space for integration tests.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("slurm-tests")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn bash() -> &'static str {
    if Path::new("/bin/bash").exists() {
        "/bin/bash"
    } else {
        "/usr/bin/bash"
    }
}

fn write_executable(path: &Path, text: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(path, text).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// A stand-in sweep binary that writes its arguments, NUL-separated, to `args_file`.
fn recording_sweep(dir: &Path, args_file: &Path) -> PathBuf {
    let bin = dir.join("fake sweep");
    let quoted = format!(
        "'{}'",
        args_file.display().to_string().replace('\'', r"'\''")
    );
    write_executable(
        &bin,
        &format!("#!/bin/bash\nprintf '%s\\0' \"$@\" > {quoted}\n"),
    );
    bin
}

/// Run a rendered script with bash as Slurm would (its `#SBATCH` lines are comments to bash).
fn run_script(script: &str, env: &[(&str, &str)]) -> std::process::Output {
    let _guard = lock();
    let mut cmd = Command::new(bash());
    cmd.arg("-c")
        .arg(script)
        .env_clear()
        .env("PATH", "/usr/bin:/bin");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().unwrap()
}

fn recorded_args(args_file: &Path) -> Vec<String> {
    let bytes = std::fs::read(args_file).unwrap();
    let text = String::from_utf8(bytes).unwrap();
    let mut args: Vec<String> = text.split('\0').map(str::to_string).collect();
    assert_eq!(args.pop().as_deref(), Some(""), "arguments end with a NUL");
    args
}

fn sbatch_lines(script: &str) -> Vec<&str> {
    script
        .lines()
        .filter(|l| l.starts_with("#SBATCH"))
        .collect()
}

#[test]
fn array_script_has_the_array_range_and_no_dependency() {
    let s = render(&options(4)).unwrap();
    assert!(s.array.starts_with("#!/bin/bash\n"));
    assert!(s.array.lines().any(|l| l == "#SBATCH --array=0-3"));
    assert!(s.array.lines().any(|l| l == "#SBATCH --job-name=flexsweep"));
    assert!(s.array.contains("set -euo pipefail"));
    // Only its comments may mention the dependency, which sbatch takes for the merge job.
    assert!(sbatch_lines(&s.array)
        .iter()
        .all(|l| !l.to_lowercase().contains("dependency")));
    assert!(s
        .array
        .lines()
        .filter(|l| !l.starts_with('#'))
        .all(|l| !l.contains("afterok") && !l.contains("dependency")));
    assert!(!s.merge.contains("--array"));
    assert!(s
        .merge
        .lines()
        .any(|l| l == "#SBATCH --job-name=flexsweep-merge"));

    let one = render(&options(1)).unwrap();
    assert!(one.array.lines().any(|l| l == "#SBATCH --array=0-0"));
}

#[test]
fn logs_go_under_the_output_folder() {
    let s = render(&options(4)).unwrap();
    assert!(s
        .array
        .lines()
        .any(|l| l == r#"#SBATCH --output="/scratch/run1/logs/%x-%A_%a.out""#));
    assert!(s
        .merge
        .lines()
        .any(|l| l == r#"#SBATCH --output="/scratch/run1/logs/%x-%j.out""#));

    // `%` is Slurm's pattern character: a literal one is doubled; `"` is escaped for sbatch.
    let mut odd = options(2);
    odd.out_dir = PathBuf::from("/scratch/100% \"done\"");
    let s = render(&odd).unwrap();
    assert!(s
        .array
        .lines()
        .any(|l| l == r#"#SBATCH --output="/scratch/100%% \"done\"/logs/%x-%A_%a.out""#));
}

#[test]
fn array_task_runs_its_shard_with_the_documented_command() {
    let dir = scratch("array-task");
    let args_file = dir.join("args");
    let mut opts = options(4);
    opts.sweep_bin = recording_sweep(&dir, &args_file);
    let s = render(&opts).unwrap();
    let out = run_script(
        &s.array,
        &[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        recorded_args(&args_file),
        [
            "run",
            "/data/studies/grid.toml",
            "--shard",
            "2/4",
            "--out",
            "/scratch/run1/shards/2",
            "--force"
        ]
    );
}

#[test]
fn a_failed_task_run_alone_still_runs_its_shard_of_n() {
    // `sbatch --array=3 array.sbatch` gives SLURM_ARRAY_TASK_COUNT=1; the shard is still 3/4.
    let dir = scratch("rerun");
    let args_file = dir.join("args");
    let mut opts = options(4);
    opts.sweep_bin = recording_sweep(&dir, &args_file);
    let s = render(&opts).unwrap();
    let out = run_script(
        &s.array,
        &[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_COUNT", "1"),
        ],
    );
    assert!(out.status.success());
    assert_eq!(recorded_args(&args_file)[3], "3/4");
}

#[test]
fn array_script_outside_slurm_fails_without_running() {
    let dir = scratch("outside");
    let args_file = dir.join("args");
    let mut opts = options(2);
    opts.sweep_bin = recording_sweep(&dir, &args_file);
    let out = run_script(&render(&opts).unwrap().array, &[]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("SLURM_ARRAY_TASK_ID"));
    assert!(!args_file.exists());
}

#[test]
fn merge_script_lists_exactly_the_shards_in_order() {
    let dir = scratch("merge");
    let args_file = dir.join("args");
    let mut opts = options(4);
    opts.sweep_bin = recording_sweep(&dir, &args_file);
    let s = render(&opts).unwrap();
    assert!(!s.merge.contains('*'), "no glob:\n{}", s.merge);
    assert_eq!(s.merge.matches("shards/").count(), 4);
    let out = run_script(&s.merge, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        recorded_args(&args_file),
        [
            "merge",
            "/scratch/run1/shards/0",
            "/scratch/run1/shards/1",
            "/scratch/run1/shards/2",
            "/scratch/run1/shards/3",
            "--out",
            "/scratch/run1",
            "--force"
        ]
    );
}

#[test]
fn partition_and_time_lines_appear_iff_given() {
    let plain = render(&options(4)).unwrap();
    for script in [&plain.array, &plain.merge] {
        assert!(!script.contains("--partition"));
        assert!(!script.contains("--time"));
        assert!(!script.contains("--cpus-per-task"));
    }
    assert!(!plain.array.contains("--threads"));

    let mut opts = options(4);
    opts.partition = Some("debug".into());
    opts.time = Some("01:30:00".into());
    let s = render(&opts).unwrap();
    for script in [&s.array, &s.merge] {
        let lines = sbatch_lines(script);
        assert_eq!(
            lines
                .iter()
                .filter(|l| **l == "#SBATCH --partition=debug")
                .count(),
            1
        );
        assert_eq!(
            lines
                .iter()
                .filter(|l| **l == "#SBATCH --time=01:30:00")
                .count(),
            1
        );
    }

    let mut only_time = options(4);
    only_time.time = Some("90".into());
    let s = render(&only_time).unwrap();
    assert!(s.array.lines().any(|l| l == "#SBATCH --time=90"));
    assert!(!s.array.contains("--partition"));
}

#[test]
fn cpus_per_task_sets_the_array_and_its_threads() {
    let dir = scratch("cpus");
    let args_file = dir.join("args");
    let mut opts = options(2);
    opts.cpus_per_task = Some(3);
    opts.sweep_bin = recording_sweep(&dir, &args_file);
    let s = render(&opts).unwrap();
    assert!(s.array.lines().any(|l| l == "#SBATCH --cpus-per-task=3"));
    assert!(!s.merge.contains("--cpus-per-task"));
    let out = run_script(&s.array, &[("SLURM_ARRAY_TASK_ID", "0")]);
    assert!(out.status.success());
    assert_eq!(
        recorded_args(&args_file)[6..],
        ["--force", "--threads", "3"]
    );
}

#[test]
fn good_time_limits_are_accepted() {
    for t in [
        "90",
        "0",
        "01:30:00",
        "1:00:00",
        "100:00:00",
        "1-12:00:00",
        "7-00:00:00",
    ] {
        let mut opts = options(2);
        opts.time = Some(t.into());
        assert!(render(&opts).is_ok(), "{t} should be accepted");
    }
}

#[test]
fn bad_time_limits_are_errors_that_name_them() {
    for t in [
        "",
        "2h",
        "two hours",
        "01:60:00",
        "01:00:60",
        "01:00:5",
        "1:2:3:4",
        "1-24:00:00",
        "-01:00:00",
    ] {
        let mut opts = options(2);
        opts.time = Some(t.into());
        let err = render(&opts).unwrap_err();
        assert!(
            matches!(&err, SlurmError::BadTime(v) if v == t),
            "{t}: {err:?}"
        );
        assert!(err.to_string().contains(&format!("`{t}`")), "{err}");
        assert!(err.is_bad_input());
    }
}

#[test]
fn zero_tasks_and_other_bad_options_are_errors() {
    let err = render(&options(0)).unwrap_err();
    assert!(matches!(err, SlurmError::ZeroTasks));
    assert!(err.to_string().contains("--tasks"), "{err}");
    assert!(err.to_string().contains('0'), "{err}");
    assert!(err.is_bad_input());

    let mut opts = options(2);
    opts.partition = Some("gpu long".into());
    let err = render(&opts).unwrap_err();
    assert!(err.to_string().contains("`gpu long`"), "{err}");
    assert!(err.is_bad_input());

    for name in ["my sweep", "a/b", "x#1", ""] {
        let mut opts = options(2);
        opts.job_name = name.into();
        let err = render(&opts).unwrap_err();
        assert!(
            matches!(&err, SlurmError::BadJobName(v) if v == name),
            "{err:?}"
        );
        assert!(err.to_string().contains(&format!("`{name}`")), "{err}");
    }

    let mut opts = options(2);
    opts.cpus_per_task = Some(0);
    assert!(render(&opts).unwrap_err().is_bad_input());

    let mut opts = options(2);
    opts.out_dir = PathBuf::from("/scratch/two\nlines");
    let err = render(&opts).unwrap_err();
    assert!(matches!(err, SlurmError::BadPath { .. }), "{err:?}");
    assert!(err.is_bad_input());
}

#[test]
fn paths_with_spaces_and_quotes_round_trip_through_bash() {
    let study = "/home/ann/my studies/it's \"here\" $HOME `x`.toml";
    let out = "/scratch/ann's run/a b";
    let bin = "/opt/fl ex/sweep's";
    let mut opts = options(2);
    opts.study = PathBuf::from(study);
    opts.out_dir = PathBuf::from(out);
    opts.sweep_bin = PathBuf::from(bin);
    let s = render(&opts).unwrap();
    for (var, expected, script) in [
        ("STUDY", study, &s.array),
        ("OUT", out, &s.array),
        ("SWEEP", bin, &s.array),
        ("OUT", out, &s.merge),
        ("SWEEP", bin, &s.merge),
    ] {
        let assignment = script
            .lines()
            .find(|l| l.starts_with(&format!("{var}=")))
            .unwrap_or_else(|| panic!("no {var}= line in\n{script}"));
        let probe = format!("{assignment}\nprintf %s \"${var}\"");
        let output = run_script(&probe, &[]);
        assert!(output.status.success());
        assert_eq!(String::from_utf8(output.stdout).unwrap(), expected, "{var}");
    }
}

#[test]
fn whole_script_round_trips_an_awkward_study_path() {
    let dir = scratch("awkward");
    let args_file = dir.join("args");
    let study = "/data/it's a \"study\"; rm -rf x.toml";
    let mut opts = options(3);
    opts.study = PathBuf::from(study);
    opts.out_dir = PathBuf::from("/scratch/o'k");
    opts.sweep_bin = recording_sweep(&dir, &args_file);
    let out = run_script(
        &render(&opts).unwrap().array,
        &[("SLURM_ARRAY_TASK_ID", "1")],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let args = recorded_args(&args_file);
    assert_eq!(args[1], study);
    assert_eq!(args[5], "/scratch/o'k/shards/1");
}

#[test]
fn relative_paths_are_made_absolute() {
    let mut opts = options(2);
    opts.study = PathBuf::from("sweeps/x.toml");
    opts.out_dir = PathBuf::from("results/x");
    opts.sweep_bin = PathBuf::from("sweep");
    let s = render(&opts).unwrap();
    let cwd = std::env::current_dir().unwrap();
    let study = format!("STUDY='{}'", cwd.join("sweeps/x.toml").display());
    let out = format!("OUT='{}'", cwd.join("results/x").display());
    assert!(s.array.lines().any(|l| l == study), "{}", s.array);
    assert!(s.array.lines().any(|l| l == out), "{}", s.array);
    // A bare command name is left to the node's PATH.
    assert!(s.array.lines().any(|l| l == "SWEEP='sweep'"), "{}", s.array);
}

#[test]
fn write_without_submit_writes_both_scripts_and_the_log_folder() {
    let dir = scratch("write");
    let mut opts = options(4);
    opts.out_dir = dir.join("out");
    let sub = write_and_submit(&opts, false).unwrap();
    let expected = render(&opts).unwrap();
    assert_eq!(sub.array_script, dir.join("out/array.sbatch"));
    assert_eq!(sub.merge_script, dir.join("out/merge.sbatch"));
    assert_eq!(
        std::fs::read_to_string(&sub.array_script).unwrap(),
        expected.array
    );
    assert_eq!(
        std::fs::read_to_string(&sub.merge_script).unwrap(),
        expected.merge
    );
    assert!(dir.join("out/logs").is_dir());
    assert_eq!(sub.array_job, None);
    assert_eq!(sub.merge_job, None);
}

#[test]
fn a_folder_that_holds_results_is_refused_before_any_script_is_written() {
    // Before, only --submit checked, and only for results.csv: scripts written into a folder
    // of results (`sweep run`'s default folder is the same) had a merge that failed after the
    // whole array had run.
    for (held, what) in [
        ("results.csv", "results.csv"),
        ("manifest.json", "manifest.json"),
        (".partial/journal", ".partial"),
    ] {
        let dir = scratch(&format!("held-{}", held.replace(['/', '.'], "_")));
        let out = dir.join("out");
        std::fs::create_dir_all(out.join(".partial")).unwrap();
        std::fs::write(out.join(held), "point\n").unwrap();
        let mut opts = options(2);
        opts.out_dir = out.clone();
        let err = write_and_submit(&opts, false).unwrap_err();
        assert!(matches!(err, SlurmError::Exists(..)), "{err:?}");
        assert!(err.is_bad_input());
        let message = err.to_string();
        for needle in [out.display().to_string().as_str(), what, "--force"] {
            assert!(message.contains(needle), "`{needle}` not in: {message}");
        }
        assert!(!out.join("array.sbatch").exists());
        assert!(!out.join("merge.sbatch").exists());
        // --force: the jobs own the folder.
        opts.force = true;
        write_and_submit(&opts, false).unwrap();
        assert!(out.join("array.sbatch").exists());
    }
}

#[test]
fn sweep_slurm_refuses_a_folder_of_results_with_exit_2() {
    let dir = scratch("cli-held");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("results.csv"), "point\n").unwrap();
    let study = concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/paper.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args(["slurm", study, "--tasks", "2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("already holds results (results.csv)"), "{err}");
    assert!(!out.join("merge.sbatch").exists());
}

/// The generated scripts run for real, without Slurm: each array task as Slurm would start it
/// (SLURM_ARRAY_TASK_ID set), then the merge, twice (a resubmission); the merged CSVs are those
/// of one unsharded run. Three tasks for two points: an empty shard merges too.
#[test]
fn generated_scripts_run_and_merge_into_the_unsharded_files() {
    let dir = scratch("real");
    let paper =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps/paper.toml")).unwrap();
    let body = &paper[..paper.find("\n[grid]").unwrap()];
    let study = dir.join("study.toml");
    std::fs::write(
        &study,
        format!(
            "{}\n[grid]\n\"trajectory.vm\" = [3.4558, 4.7124]\n",
            body.replace("elements = 4", "elements = 2\nmodes = 1")
        ),
    )
    .unwrap();
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_sweep"));
    let sweep = |args: &[&str]| {
        let o = Command::new(&bin).args(args).output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    let reference = dir.join("ref");
    sweep(&[
        "run",
        study.to_str().unwrap(),
        "--out",
        reference.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    let mut opts = options(3);
    opts.study = study.clone();
    opts.out_dir = dir.join("out");
    opts.sweep_bin = bin.clone();
    let sub = write_and_submit(&opts, false).unwrap();
    let array = std::fs::read_to_string(&sub.array_script).unwrap();
    let merge = std::fs::read_to_string(&sub.merge_script).unwrap();
    for k in 0..3 {
        let o = run_script(&array, &[("SLURM_ARRAY_TASK_ID", &k.to_string())]);
        assert!(
            o.status.success(),
            "task {k}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    for attempt in 0..2 {
        let o = run_script(&merge, &[]);
        assert!(
            o.status.success(),
            "merge {attempt}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        for name in ["results.csv", "domains.csv", "boundaries.csv"] {
            let a = std::fs::read(reference.join(name)).unwrap();
            let b = std::fs::read(opts.out_dir.join(name)).unwrap();
            assert!(!a.is_empty() && a == b, "{name} of merge {attempt} differs");
        }
    }
}

#[test]
fn unwritable_output_folder_is_bad_input() {
    let dir = scratch("unwritable");
    std::fs::write(dir.join("file"), "not a folder").unwrap();
    let mut opts = options(2);
    opts.out_dir = dir.join("file/out");
    let err = write_and_submit(&opts, false).unwrap_err();
    assert!(matches!(err, SlurmError::CreateDir { .. }), "{err:?}");
    assert!(err.is_bad_input());
    assert!(err.to_string().contains("file/out"), "{err}");
}

/// Every case that needs a stand-in `sbatch` on PATH, in one test holding the lock throughout.
#[test]
fn submission_against_a_stand_in_sbatch() {
    let _guard = lock();
    let dir = scratch("submit");
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let calls = dir.join("calls");
    let original_path = std::env::var_os("PATH").unwrap_or_default();
    let with_bin = {
        let mut paths = vec![bin.clone()];
        paths.extend(std::env::split_paths(&original_path));
        std::env::join_paths(paths).unwrap()
    };
    std::env::set_var("PATH", &with_bin);

    // It answers like `sbatch --parsable`: `id;cluster` for the first call, `id` after.
    write_executable(
        &bin.join("sbatch"),
        &format!(
            "#!/bin/bash\necho \"$*\" >> '{calls}'\n\
             if [ \"$(wc -l < '{calls}')\" -eq 1 ]; then echo '4242;ci'; else echo 4243; fi\n",
            calls = calls.display()
        ),
    );
    let mut opts = options(4);
    opts.out_dir = dir.join("out");
    let result = write_and_submit(&opts, true);

    // A failing sbatch: its stderr reaches the message.
    write_executable(
        &bin.join("sbatch"),
        "#!/bin/bash\necho 'sbatch: error: invalid partition specified: nope' >&2\nexit 1\n",
    );
    let mut failing = options(4);
    failing.out_dir = dir.join("failing");
    let failed = write_and_submit(&failing, true);

    // An output folder that already holds results is refused before anything is submitted.
    std::fs::write(dir.join("out/results.csv"), "point\n").unwrap();
    let exists = write_and_submit(&opts, true);

    // No sbatch at all.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::env::set_var("PATH", &empty);
    let mut missing = options(4);
    missing.out_dir = dir.join("missing");
    let absent = write_and_submit(&missing, true);
    std::env::set_var("PATH", &original_path);

    let sub = result.unwrap();
    assert_eq!(sub.array_job.as_deref(), Some("4242"));
    assert_eq!(sub.merge_job.as_deref(), Some("4243"));
    let log = std::fs::read_to_string(&calls).unwrap();
    let expected = format!(
        "--parsable {}\n--parsable --dependency=afterok:4242 {}\n",
        dir.join("out/array.sbatch").display(),
        dir.join("out/merge.sbatch").display()
    );
    assert_eq!(log, expected);

    let err = failed.unwrap_err();
    assert!(matches!(err, SlurmError::SbatchFailed { .. }), "{err:?}");
    assert!(
        err.to_string()
            .contains("invalid partition specified: nope"),
        "{err}"
    );
    assert!(!err.is_bad_input());
    assert!(dir.join("failing/array.sbatch").exists());

    let err = exists.unwrap_err();
    assert!(matches!(err, SlurmError::Exists(..)), "{err:?}");
    assert!(err.is_bad_input());
    assert_eq!(std::fs::read_to_string(&calls).unwrap(), expected);

    let err = absent.unwrap_err();
    assert!(matches!(err, SlurmError::SbatchMissing(_)), "{err:?}");
    assert!(err.to_string().contains("sbatch"), "{err}");
    assert!(
        err.to_string()
            .contains(&dir.join("missing/array.sbatch").display().to_string()),
        "{err}"
    );
}

/// The worked example in sweeps/slurm/ is what `render` writes for its placeholder paths.
/// `SLURM_EXAMPLE_BLESS=1 cargo test --release --test slurm` rewrites it after a change.
#[test]
fn committed_example_is_current() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let opts = SlurmOptions {
        study: PathBuf::from("/path/to/flexsweep/sweeps/slurm/example.toml"),
        tasks: 4,
        partition: Some("compute".into()),
        time: Some("00:10:00".into()),
        out_dir: PathBuf::from("/scratch/you/flexsweep-example"),
        sweep_bin: PathBuf::from("/path/to/flexsweep/target/release/sweep"),
        cpus_per_task: Some(2),
        job_name: "flexsweep-example".into(),
        force: false,
    };
    let s = render(&opts).unwrap();
    let folder = root.join("sweeps/slurm");
    if std::env::var_os("SLURM_EXAMPLE_BLESS").is_some() {
        std::fs::write(folder.join("array.sbatch"), &s.array).unwrap();
        std::fs::write(folder.join("merge.sbatch"), &s.merge).unwrap();
    }
    let read = |name: &str| std::fs::read_to_string(folder.join(name)).unwrap();
    assert_eq!(read("array.sbatch"), s.array);
    assert_eq!(read("merge.sbatch"), s.merge);
}
