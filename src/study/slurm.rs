//! Slurm job arrays: the `sbatch` scripts that run a study as N shards plus a merge job, and
//! their submission. Knows nothing of arms or plans: only paths, shard counts and `sbatch`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// What `sweep slurm` was asked for.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    /// the study TOML every task runs
    pub study: PathBuf,
    /// array tasks = shards, at least 1
    pub tasks: usize,
    /// `--partition`; the cluster's default when `None`
    pub partition: Option<String>,
    /// `--time` of each task and of the merge job: `[D-]HH:MM:SS` or minutes
    pub time: Option<String>,
    /// the final merged output; shards go to `out_dir/shards/K`, logs to `out_dir/logs`
    pub out_dir: PathBuf,
    /// the sweep binary the jobs call (a bare name is looked up on the node's PATH)
    pub sweep_bin: PathBuf,
    /// `--cpus-per-task`, also passed to `sweep run --threads`
    pub cpus_per_task: Option<usize>,
    /// `--job-name` of the array; the merge job is `<job_name>-merge`
    pub job_name: String,
    /// write the scripts even when `out_dir` already holds results (the jobs replace them)
    pub force: bool,
}

/// The two rendered scripts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SlurmScripts {
    /// `sbatch --array=0-(N-1)`: task K runs shard K/N into `out_dir/shards/K`
    pub array: String,
    /// merges the N shard folders into `out_dir`; submitted with `--dependency=afterok:<array>`
    pub merge: String,
}

/// Where the scripts were written and, when submitted, the job ids.
#[derive(Debug, Clone)]
pub struct SlurmSubmission {
    pub array_script: PathBuf,
    pub merge_script: PathBuf,
    pub array_job: Option<String>,
    pub merge_job: Option<String>,
}

/// Why the scripts could not be written or submitted.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    #[error("--tasks must be at least 1 (got 0)")]
    ZeroTasks,
    #[error(
        "--time `{0}` is not a Slurm time limit; use [D-]HH:MM:SS (e.g. 02:00:00, 1-12:00:00) \
         or minutes (e.g. 90)"
    )]
    BadTime(String),
    #[error("--partition `{0}` is not a partition name: it must be non-empty, without spaces")]
    BadPartition(String),
    #[error(
        "job name `{0}` cannot be used: it must be non-empty, without spaces, quotes, `#` or `/`"
    )]
    BadJobName(String),
    #[error("--cpus-per-task must be at least 1 (got 0)")]
    ZeroCpus,
    #[error("{what} {path:?} cannot go into a job script: {why}")]
    BadPath {
        what: &'static str,
        path: PathBuf,
        why: &'static str,
    },
    #[error(
        "output folder {} already holds results ({}); the merge job would replace them after \
         the whole array has run: choose another --out, or pass --force to let the jobs replace \
         them",
        .0.display(), .1
    )]
    Exists(PathBuf, &'static str),
    #[error("cannot create folder {path}: {source}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "`sbatch` was not found on PATH; run this on a Slurm login node, or drop --submit and \
         submit {0} yourself"
    )]
    SbatchMissing(PathBuf),
    #[error("cannot run `sbatch` for {script}: {source}")]
    SbatchSpawn {
        script: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("`sbatch {script}` failed ({status}): {stderr}")]
    SbatchFailed {
        script: PathBuf,
        status: String,
        stderr: String,
    },
    #[error("`sbatch --parsable {script}` printed no job id: `{stdout}`")]
    NoJobId { script: PathBuf, stdout: String },
}

impl SlurmError {
    /// The user's input (exit 2) rather than a failure while running (exit 1).
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            SlurmError::ZeroTasks
                | SlurmError::BadTime(_)
                | SlurmError::BadPartition(_)
                | SlurmError::BadJobName(_)
                | SlurmError::ZeroCpus
                | SlurmError::BadPath { .. }
                | SlurmError::Exists(..)
                | SlurmError::CreateDir { .. }
        )
    }
}

/// Render the array and merge scripts of `opts`. Relative study and output paths are made
/// absolute against the current directory: a job starts wherever `sbatch` was run.
pub fn render(opts: &SlurmOptions) -> Result<SlurmScripts, SlurmError> {
    if opts.tasks == 0 {
        return Err(SlurmError::ZeroTasks);
    }
    if let Some(t) = &opts.time {
        if !is_slurm_time(t) {
            return Err(SlurmError::BadTime(t.clone()));
        }
    }
    if let Some(p) = &opts.partition {
        if p.is_empty() || p.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(SlurmError::BadPartition(p.clone()));
        }
    }
    let name = &opts.job_name;
    // The name goes unquoted into `#SBATCH` lines, where sbatch reads quotes and `#` itself,
    // and into the log file names (`%x`), where a `/` would be a folder.
    if name.is_empty()
        || name.chars().any(|c| {
            c.is_whitespace() || c.is_control() || matches!(c, '"' | '\'' | '\\' | '#' | '/')
        })
    {
        return Err(SlurmError::BadJobName(name.clone()));
    }
    if opts.cpus_per_task == Some(0) {
        return Err(SlurmError::ZeroCpus);
    }
    let study = script_path("study", &opts.study, true)?;
    let out = script_path("output folder", &opts.out_dir, true)?;
    let bin = script_path(
        "sweep binary",
        &opts.sweep_bin,
        !is_bare_name(&opts.sweep_bin),
    )?;
    if out.contains('\\') {
        // sbatch's `--output` pattern reads `\` as "no replacements": %A and %a would stay.
        return Err(SlurmError::BadPath {
            what: "output folder",
            path: opts.out_dir.clone(),
            why: "it contains a backslash, which Slurm's log file patterns do not allow",
        });
    }
    let n = opts.tasks;
    let log = |file: &str| sbatch_quote(&format!("{}/logs/{file}", out.replace('%', "%%")));

    let mut array = String::from("#!/bin/bash\n");
    let _ = writeln!(array, "#SBATCH --job-name={name}");
    let _ = writeln!(array, "#SBATCH --array=0-{}", n - 1);
    let _ = writeln!(array, "#SBATCH --output={}", log("%x-%A_%a.out"));
    resource_lines(&mut array, opts, opts.cpus_per_task);
    let threads = match opts.cpus_per_task {
        Some(c) => format!(" --threads {c}"),
        None => String::new(),
    };
    let _ = write!(
        array,
        "#\n\
         # Written by `sweep slurm`. Task K of this array runs shard K/{n} of the study into\n\
         # $OUT/shards/K; merge.sbatch, submitted with --dependency=afterok:<this job's id>,\n\
         # merges the shards into $OUT. A failed task can be run again on its own with\n\
         # `sbatch --array=K array.sbatch`: the shard count is fixed here, not taken from\n\
         # SLURM_ARRAY_TASK_COUNT, so that it still runs shard K of {n}.\n\
         set -euo pipefail\n\
         \n\
         SWEEP={}\n\
         STUDY={}\n\
         OUT={}\n\
         TASKS={n}\n\
         \n\
         : \"${{SLURM_ARRAY_TASK_ID:?submit this script with sbatch, it is a job array}}\"\n\
         echo \"shard $SLURM_ARRAY_TASK_ID/$TASKS of $STUDY on $(hostname)\"\n\
         \"$SWEEP\" run \"$STUDY\" --shard \"$SLURM_ARRAY_TASK_ID/$TASKS\" \
         --out \"$OUT/shards/$SLURM_ARRAY_TASK_ID\" --force{threads}\n",
        bash_quote(&bin),
        bash_quote(&study),
        bash_quote(&out),
    );

    let mut merge = String::from("#!/bin/bash\n");
    let _ = writeln!(merge, "#SBATCH --job-name={name}-merge");
    let _ = writeln!(merge, "#SBATCH --output={}", log("%x-%j.out"));
    resource_lines(&mut merge, opts, None);
    let _ = write!(
        merge,
        "#\n\
         # Written by `sweep slurm`: merges the {n} shards of array.sbatch into $OUT. Submit it\n\
         # with `sbatch --dependency=afterok:<array job id> merge.sbatch`. `sweep slurm` checked\n\
         # that $OUT held no results (or was given --force), so the folder is this job's: the\n\
         # merge replaces what an earlier submission of these scripts merged there.\n\
         set -euo pipefail\n\
         \n\
         SWEEP={}\n\
         OUT={}\n\
         \n\
         \"$SWEEP\" merge",
        bash_quote(&bin),
        bash_quote(&out),
    );
    // Listed, not globbed: a missing shard must be an error of merge, not a silent gap.
    for k in 0..n {
        let _ = write!(merge, " \\\n    \"$OUT/shards/{k}\"");
    }
    merge.push_str(" \\\n    --out \"$OUT\" --force\n");
    Ok(SlurmScripts { array, merge })
}

/// Write `array.sbatch` and `merge.sbatch` into `opts.out_dir` (with its `logs/` folder) and,
/// if `submit`, submit the array and then the merge job depending on it.
pub fn write_and_submit(opts: &SlurmOptions, submit: bool) -> Result<SlurmSubmission, SlurmError> {
    let scripts = render(opts)?;
    let dir = &opts.out_dir;
    // Checked here, submitted or not: the merge job writes into this folder only after every
    // shard has run, and results already there (`sweep run`'s default folder is the same) were
    // not made by these jobs.
    if !opts.force {
        let held = [
            ("results.csv", "results.csv"),
            ("manifest.json", "manifest.json"),
            (".partial", "an interrupted run, .partial"),
        ]
        .into_iter()
        .find(|(name, _)| dir.join(name).exists());
        if let Some((_, what)) = held {
            return Err(SlurmError::Exists(dir.clone(), what));
        }
    }
    // Slurm opens each job's log itself and fails the job, quietly, when its folder is missing.
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|source| SlurmError::CreateDir {
        path: logs.clone(),
        source,
    })?;
    let array_script = dir.join("array.sbatch");
    let merge_script = dir.join("merge.sbatch");
    for (path, text) in [
        (&array_script, &scripts.array),
        (&merge_script, &scripts.merge),
    ] {
        std::fs::write(path, text).map_err(|source| SlurmError::Write {
            path: path.clone(),
            source,
        })?;
    }
    let mut submission = SlurmSubmission {
        array_script,
        merge_script,
        array_job: None,
        merge_job: None,
    };
    if submit {
        let array_job = sbatch(&submission.array_script, None)?;
        let merge_job = sbatch(&submission.merge_script, Some(&array_job))?;
        submission.array_job = Some(array_job);
        submission.merge_job = Some(merge_job);
    }
    Ok(submission)
}

/// `sbatch --parsable [--dependency=afterok:ID] SCRIPT`, returning the job id.
fn sbatch(script: &Path, after: Option<&str>) -> Result<String, SlurmError> {
    let mut cmd = Command::new("sbatch");
    cmd.arg("--parsable");
    if let Some(id) = after {
        cmd.arg(format!("--dependency=afterok:{id}"));
    }
    cmd.arg(script);
    let output = cmd.output().map_err(|source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            SlurmError::SbatchMissing(script.to_path_buf())
        } else {
            SlurmError::SbatchSpawn {
                script: script.to_path_buf(),
                source,
            }
        }
    })?;
    let stdout = String::from_utf8_lossy(&output.stdout).trim().to_string();
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr).trim().to_string();
        return Err(SlurmError::SbatchFailed {
            script: script.to_path_buf(),
            status: output.status.to_string(),
            stderr: if stderr.is_empty() { stdout } else { stderr },
        });
    }
    // --parsable prints `id` or `id;cluster`, after any warnings of its own lines.
    let id = stdout
        .lines()
        .last()
        .and_then(|l| l.split(';').next())
        .map(str::trim)
        .unwrap_or("");
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        return Err(SlurmError::NoJobId {
            script: script.to_path_buf(),
            stdout,
        });
    }
    Ok(id.to_string())
}

/// `#SBATCH` lines for partition, time and CPUs, where given.
fn resource_lines(script: &mut String, opts: &SlurmOptions, cpus: Option<usize>) {
    if let Some(p) = &opts.partition {
        let _ = writeln!(script, "#SBATCH --partition={p}");
    }
    if let Some(t) = &opts.time {
        let _ = writeln!(script, "#SBATCH --time={t}");
    }
    if let Some(c) = cpus {
        let _ = writeln!(script, "#SBATCH --cpus-per-task={c}");
    }
}

/// A path as the UTF-8 text a script holds, made absolute against the current directory
/// when `absolute` and relative.
fn script_path(what: &'static str, path: &Path, absolute: bool) -> Result<String, SlurmError> {
    let bad = |why| SlurmError::BadPath {
        what,
        path: path.to_path_buf(),
        why,
    };
    if path.as_os_str().is_empty() {
        return Err(bad("it is empty"));
    }
    let resolved = if absolute && !path.is_absolute() {
        std::path::absolute(path).map_err(|_| bad("the current directory cannot be read"))?
    } else {
        path.to_path_buf()
    };
    let text = resolved.to_str().ok_or_else(|| bad("it is not UTF-8"))?;
    if text.chars().any(char::is_control) {
        return Err(bad("it contains a newline or another control character"));
    }
    Ok(text.to_string())
}

/// A bare command name (`sweep`), which the node finds on its PATH: left as it is.
fn is_bare_name(bin: &Path) -> bool {
    let mut parts = bin.components();
    matches!(parts.next(), Some(std::path::Component::Normal(_))) && parts.next().is_none()
}

/// `text` as one bash word: single quotes, each `'` written as `'\''`.
fn bash_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// `text` as one argument of an `#SBATCH` line, which sbatch parses itself: double quotes,
/// with `"` and `\` escaped by a backslash.
fn sbatch_quote(text: &str) -> String {
    format!("\"{}\"", text.replace('\\', r"\\").replace('"', "\\\""))
}

/// A Slurm time limit in the forms `sweep slurm` accepts: minutes (`90`) or
/// `[D-]HH:MM:SS` (`02:00:00`, `1-12:00:00`; hours of one or more digits, below 24 after a day).
fn is_slurm_time(t: &str) -> bool {
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let sixty = |s: &str| s.len() == 2 && digits(s) && s < "60";
    if digits(t) {
        return true;
    }
    let (days, clock) = match t.split_once('-') {
        Some((d, rest)) => (Some(d), rest),
        None => (None, t),
    };
    let fields: Vec<&str> = clock.split(':').collect();
    let [h, m, s] = fields[..] else {
        return false;
    };
    let hours_ok = match days {
        Some(d) => digits(d) && digits(h) && h.len() <= 2 && h.parse::<u32>().is_ok_and(|h| h < 24),
        None => digits(h),
    };
    hours_ok && sixty(m) && sixty(s)
}
