//! `sweep run --resume` of a folder written by another version of flexsweep, whose rows have
//! other columns than this binary writes (domains.csv before `beyond_validity`, a renamed
//! metric): a clear refusal naming the file and the columns, never rows of two layouts mixed.
//! Each refusal is checked beside the same folder untouched, which resumes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn sweep_bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sweep"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Two points of the paper arm (one mode per link: quick), chunks of one point.
fn study_file(dir: &Path) -> PathBuf {
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let body =
        paper[..paper.find("\n[grid]").unwrap()].replace("elements = 4", "elements = 4\nmodes = 1");
    let file = dir.join("s.toml");
    let text = format!(
        "{body}\n[grid]\n\"trajectory.vm\" = [3.4558, 4.7124]\n\"arm.links.*.E\" = [2.0e11]\n"
    );
    std::fs::write(&file, text).unwrap();
    file
}

fn run(file: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
        "--chunk-points",
        "1",
    ];
    args.extend_from_slice(extra);
    sweep_bin().args(&args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn copy_dir(from: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// The CSV rows `text` without the field at column `name` of `header` (the header row too,
/// when `text` starts with it), as a binary without that column wrote them.
fn drop_column(text: &str, name: &str, header: &[&str]) -> String {
    let col = header.iter().position(|h| *h == name).unwrap();
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(text.as_bytes());
    let mut w = csv::Writer::from_writer(vec![]);
    for rec in r.records() {
        let rec = rec.unwrap();
        assert_eq!(rec.len(), header.len(), "{rec:?}");
        let kept: Vec<&str> = rec
            .iter()
            .enumerate()
            .filter(|(c, _)| *c != col)
            .map(|(_, f)| f)
            .collect();
        w.write_record(&kept).unwrap();
    }
    String::from_utf8(w.into_inner().unwrap()).unwrap()
}

fn header_of(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect()
}

/// The refusal: exit 2 (bad input), and the message names the folder, the file, the column
/// and the way out.
fn assert_refused(o: &Output, out: &Path, file: &str, column: &str) {
    let err = stderr(o);
    println!("{err}");
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for want in [
        out.display().to_string(),
        file.to_string(),
        format!("`{column}`"),
        "--force".to_string(),
    ] {
        assert!(err.contains(&want), "`{want}` not in: {err}");
    }
}

#[test]
fn a_finished_folder_with_other_columns_is_refused_on_resume() {
    let dir = scratch("resume_finished");
    let file = study_file(&dir);
    let reference = dir.join("ref");
    let o = run(&file, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let domains_header = header_of(&reference.join("domains.csv"));
    assert!(domains_header.iter().any(|h| h == "beyond_validity"));

    // Untouched, the finished folder resumes (nothing to do) to the same files.
    let same = dir.join("same");
    copy_dir(&reference, &same);
    let o = run(&file, &same, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for name in ["results.csv", "domains.csv"] {
        assert_eq!(
            std::fs::read(reference.join(name)).unwrap(),
            std::fs::read(same.join(name)).unwrap()
        );
    }

    // domains.csv as a binary before `beyond_validity` wrote it.
    let old = dir.join("old_domains");
    copy_dir(&reference, &old);
    let h: Vec<&str> = domains_header.iter().map(String::as_str).collect();
    let text = std::fs::read_to_string(old.join("domains.csv")).unwrap();
    let edited = drop_column(&text, "beyond_validity", &h);
    std::fs::write(old.join("domains.csv"), &edited).unwrap();
    let o = run(&file, &old, &["--resume"]);
    assert_refused(&o, &old, "domains.csv", "beyond_validity");
    // Nothing was rewritten.
    assert_eq!(
        std::fs::read_to_string(old.join("domains.csv")).unwrap(),
        edited
    );
    // --force replaces the folder with this binary's files.
    let o = run(&file, &old, &["--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(header_of(&old.join("domains.csv")), domains_header);

    // results.csv with a metric column renamed: both names are given.
    let renamed = dir.join("renamed");
    copy_dir(&reference, &renamed);
    let text = std::fs::read_to_string(renamed.join("results.csv")).unwrap();
    assert!(text.lines().next().unwrap().contains(",err_max_1,"));
    let edited = text.replacen(",err_max_1,", ",err_max1,", 1);
    std::fs::write(renamed.join("results.csv"), edited).unwrap();
    let o = run(&file, &renamed, &["--resume"]);
    assert_refused(&o, &renamed, "results.csv", "err_max_1");
    assert!(stderr(&o).contains("`err_max1`"), "{}", stderr(&o));
}

/// An interrupted run in `out`: the journal as `sweep run` writes it at its start, without the
/// `columns` lines when `old` (a binary before them), and chunk 0 done from the reference's
/// rows of point 0 (`edit` applied to the domains chunk).
fn interrupted(
    reference: &Path,
    out: &Path,
    columns: Option<(&str, &str)>,
    edit: impl Fn(&str) -> String,
) {
    let _ = std::fs::remove_dir_all(out);
    let partial = out.join(".partial");
    std::fs::create_dir_all(&partial).unwrap();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(reference.join("manifest.json")).unwrap())
            .unwrap();
    let hash = manifest["config_hash"].as_str().unwrap();
    let mut journal =
        format!("flexsweep journal v1 config {hash} points 0..2 chunk_points 1 backend cpu\n");
    if let Some((results, domains)) = columns {
        journal.push_str(&format!("columns results.csv {results}\n"));
        journal.push_str(&format!("columns domains.csv {domains}\n"));
    }
    journal.push_str("done 0\n");
    std::fs::write(partial.join("journal"), journal).unwrap();
    let rows = |name: &str| -> String {
        let text = std::fs::read_to_string(reference.join(name)).unwrap();
        text.lines()
            .skip(1)
            .filter(|l| l.starts_with("0,"))
            .map(|l| format!("{l}\n"))
            .collect()
    };
    let results = rows("results.csv");
    let models = manifest["models"].as_array().unwrap().len();
    assert_eq!(
        results.lines().count(),
        models,
        "one row per model of point 0"
    );
    std::fs::write(partial.join("chunk-0000000.results.csv"), results).unwrap();
    std::fs::write(
        partial.join("chunk-0000000.domains.csv"),
        edit(&rows("domains.csv")),
    )
    .unwrap();
}

#[test]
fn an_interrupted_run_with_other_columns_is_refused_on_resume() {
    let dir = scratch("resume_interrupted");
    let file = study_file(&dir);
    let reference = dir.join("ref");
    let o = run(&file, &reference, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rh = header_of(&reference.join("results.csv")).join(",");
    let dh_cols = header_of(&reference.join("domains.csv"));
    let dh = dh_cols.join(",");
    let h: Vec<&str> = dh_cols.iter().map(String::as_str).collect();

    // The interrupted folder with this binary's rows resumes to the reference's files, with an
    // old journal (no columns) and with a new one: the folder this test builds is a real one.
    for (name, columns) in [
        ("old_same", None),
        ("new_same", Some((rh.as_str(), dh.as_str()))),
    ] {
        let out = dir.join(name);
        interrupted(&reference, &out, columns, str::to_string);
        let o = run(&file, &out, &["--resume"]);
        let err = stderr(&o);
        assert!(o.status.success(), "{name}: {err}");
        assert!(err.contains("chunks were already done"), "{name}: {err}");
        for f in ["results.csv", "domains.csv", "boundaries.csv"] {
            assert_eq!(
                std::fs::read(reference.join(f)).unwrap(),
                std::fs::read(out.join(f)).unwrap(),
                "{name}: {f}"
            );
        }
    }

    // An older binary's chunk, domains rows without `beyond_validity`, under its journal
    // (which records no columns): refused by the rows' length.
    let out = dir.join("old_rows");
    interrupted(&reference, &out, None, |t| {
        drop_column(t, "beyond_validity", &h)
    });
    let o = run(&file, &out, &["--resume"]);
    assert_refused(&o, &out, "domains.csv", "beyond_validity");
    let err = stderr(&o);
    assert!(
        err.contains(&format!("have {} fields", h.len() - 1)),
        "{err}"
    );
    assert!(out.join(".partial").exists() && !out.join("domains.csv").exists());

    // A journal recording other columns (a later binary's, say): named column by column.
    let out = dir.join("other_journal");
    let other = dh.replace(",beyond_validity,", ",beyond,");
    interrupted(&reference, &out, Some((&rh, &other)), str::to_string);
    let o = run(&file, &out, &["--resume"]);
    assert_refused(&o, &out, "domains.csv", "beyond_validity");
    assert!(stderr(&o).contains("`beyond`"), "{}", stderr(&o));
    // and --force starts over.
    let o = run(&file, &out, &["--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(reference.join("domains.csv")).unwrap(),
        std::fs::read(out.join("domains.csv")).unwrap()
    );
}
