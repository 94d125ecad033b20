//! The repository stands on its own: no file points outside it, the README's links resolve,
//! and docs/physics.md covers every metric column the sweep writes.

use std::path::{Path, PathBuf};

/// Text files of the repository that a reader or a build sees (no target/, no .git).
fn repo_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if name.starts_with('.') && name != ".ci" || name == "target" {
            continue;
        }
        if path.is_dir() {
            repo_files(&path, out);
        } else if std::fs::read_to_string(&path).is_ok() {
            out.push(path);
        }
    }
}

#[test]
fn no_file_points_outside_the_repository() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = vec![];
    repo_files(root, &mut files);
    assert!(files.len() > 30, "{} files found", files.len());
    // Spelt in pieces so that this file does not match itself.
    let outside = [
        concat!("../", "shared"),
        concat!("shared/", "docs"),
        concat!("MODEL", ".md"),
        concat!("seed-paper", "-DMRS"),
    ];
    let mut found = vec![];
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in text.lines().enumerate() {
            if let Some(p) = outside.iter().find(|p| line.contains(*p)) {
                found.push(format!("{}:{}: {p}", f.display(), n + 1));
            }
        }
    }
    assert!(
        found.is_empty(),
        "references outside the repository:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_readme_links_resolve_and_physics_md_covers_every_metric() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let mut links = 0;
    for piece in readme.split("](").skip(1) {
        let target = &piece[..piece.find(')').unwrap()];
        if target.starts_with("http") || target.starts_with('#') {
            continue;
        }
        assert!(
            root.join(target).exists(),
            "README links to {target}, which is not there"
        );
        links += 1;
    }
    assert!(links >= 3, "{links} local links");
    let physics = std::fs::read_to_string(root.join("docs/physics.md")).unwrap();
    for column in flexsweep::sweep::plan::metric_columns(2) {
        let base = column.trim_end_matches(|c: char| c.is_ascii_digit() || c == '_');
        let base = if base == "steps" || base == "dt" {
            continue;
        } else if base == "settled" {
            "settle_time"
        } else {
            base
        };
        assert!(
            physics.contains(&format!("`{base}")),
            "docs/physics.md does not define `{base}`"
        );
    }
    for words in [
        "Dynamic Modeling of Robotics for Various Regions of Speed",
        "**rigid**",
        "**semi-elastic**",
        "**flexible**",
        "Validity",
        // the marks of verdicts beyond validity on the pictures
        "hatching",
    ] {
        assert!(physics.contains(words), "docs/physics.md lacks {words:?}");
    }
}
