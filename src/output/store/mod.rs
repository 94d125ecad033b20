//! The results folder of a study while it is written: the journal, the durable chunk files,
//! resume and its checks, the final tables and the atomic manifest. It keeps rows it is given
//! (formatted by [`super::table`]); it never simulates and never decides which points run.
//!
//! # How a folder is kept
//!
//! Rows arrive in *chunks*, each one or more tables' rows for some points, inside *rounds*: a
//! round is a list of point indices cut into chunks of `chunk_points` (a whole dense study is
//! one round; an adaptive study runs several). Each chunk's files (`.partial/chunk-NNNNNNN.<table>`,
//! chunk numbers running on across rounds) are synced before the journal line that records
//! them, so a line never points at rows a crash could lose, and a torn last line is simply not
//! done. The journal (`.partial/journal`) starts with the study's identity and the tables'
//! columns; a `round` line records each round's points (count and digest) and chunk size, a
//! `done` line each durable chunk with its point range, rows per table and [`Counts`]:
//!
//! ```text
//! flexsweep journal v1 config 3f2a... points 0..240 chunk_points 8 backend cpu
//! columns results.csv point,model,valid,...
//! columns domains.csv point,vm,...
//! round 0 first_chunk 0 chunks 30 points 240 digest 9c1e... chunk_points 8
//! done 0 keys 0..7 rows 24,8 items 24 completed 21 invalid 3 diverged 0 steps 183204
//! ```
//!
//! `finish_tables` writes each table as its header and every durable row sorted by point (the
//! first field of every row; rows of one point keep their order), through a temporary file and
//! a rename. Chunks whose point ranges follow one another are copied as they are; rounds that
//! interleave are merged. So the final files depend on which rows were put, never on the
//! order of rounds or chunks, the chunk size, the thread count or where a run was killed.

mod files;
mod journal;

pub use files::{columns_differ, join_tables, read_header, write_atomic};

use super::{io, FileError};
use crate::sweep::record::Counts;
use files::{csv_rows, parse_error, row_key, row_length_differs, write_table};
use journal::{encode_record, encode_round, parse_done, parse_round, ChunkRecord, RoundLine};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The folder of an interrupted run's journal and chunks, inside the results folder.
pub const PARTIAL: &str = ".partial";
const JOURNAL: &str = "journal";
const MAGIC: &str = "flexsweep journal v1";
const MANIFEST: &str = "manifest.json";

/// One table the store keeps: its file name in the folder and its columns.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TableSpec {
    pub name: String,
    pub header: Vec<String>,
}

/// What a folder is for: the identity a resume must match and the files it holds.
#[derive(Debug, Clone)]
pub struct Layout {
    /// the journal's first line after its magic (config hash, shard, chunking, backend):
    /// an interrupted run continues only under the same identity
    pub identity: String,
    /// the config hash a finished folder's manifest must hold to be continued
    pub config_hash: String,
    /// the stored tables; the first holds one row per item, with `valid`, `diverged` and
    /// `steps` cells (the counts of an older journal's chunks are read from them)
    pub tables: Vec<TableSpec>,
    /// files written from the tables afterwards (`boundaries.csv`): removed with them
    pub derived: Vec<String>,
}

/// How to treat a folder that already holds results.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// refuse it
    New,
    /// replace it
    Force,
    /// continue it: an interrupted run does only its missing chunks, a finished one nothing
    Resume,
}

/// The rows one chunk adds to one table: CSV records, each ending in a line break and led by
/// its point index, in point order; `keys` the first and last point (None without rows).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TableRows {
    pub bytes: Vec<u8>,
    pub rows: usize,
    pub keys: Option<(usize, usize)>,
}

/// A final table: where it is and how many rows it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct TableFile {
    pub path: PathBuf,
    pub rows: usize,
}

/// Why a folder cannot be opened, continued or written.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("output folder {0} already holds results; pass --resume to continue it or --force to replace it")]
    Exists(PathBuf),
    #[error("cannot resume in {dir}: {reason}")]
    Resume { dir: PathBuf, reason: String },
    #[error("cannot create output folder {path}: {source}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    File(#[from] FileError),
    #[error("writing results: {0}")]
    Journal(#[from] std::io::Error),
}

impl StoreError {
    /// The user's input or folder (exit 2) rather than a failure while writing (exit 1).
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            StoreError::Exists(_) | StoreError::Resume { .. } | StoreError::CreateDir { .. }
        )
    }
}

/// What [`Store::open`] found.
pub enum Opened {
    /// a fresh folder, or an interrupted run to continue
    Writing(Store),
    /// `--resume` of a finished folder: nothing is missing
    Finished(Finished),
}

/// A finished folder that was asked to continue: its counts, as its manifest records them.
#[derive(Debug, Clone)]
pub struct Finished {
    pub counts: Counts,
    pub tables: Vec<TableFile>,
}

/// A round of points the store takes chunks of; which of them are durable already.
#[derive(Debug, Clone)]
pub struct Round {
    pub index: usize,
    /// its chunks, of `chunk_points` points (the last may have fewer)
    pub chunks: usize,
    first_chunk: usize,
    done: Vec<bool>,
}

impl Round {
    /// Whether chunk `c` of this round is durable (a resumed run skips it).
    pub fn is_done(&self, c: usize) -> bool {
        self.done.get(c).copied().unwrap_or(false)
    }
}

/// An open results folder: see the module docs.
pub struct Store {
    dir: PathBuf,
    partial: PathBuf,
    layout: Layout,
    journal: File,
    rounds: Vec<RoundLine>,
    begun: usize,
    chunks: BTreeMap<usize, ChunkRecord>,
    resumed: usize,
}

/// A stable 64-bit FNV-1a hash, as hex: an identity across runs, machines and Rust versions
/// (std's hasher promises none of these).
pub fn stable_hash(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    format!("{h:016x}")
}

/// The digest of a round's points.
fn digest(points: &[usize]) -> String {
    let bytes: Vec<u8> = points
        .iter()
        .flat_map(|p| (*p as u64).to_le_bytes())
        .collect();
    stable_hash(&bytes)
}

impl Store {
    /// Open `dir` for `layout`'s study as `mode` says: refuse a folder that holds results
    /// (`New`), clear it (`Force`), or continue it (`Resume`: an interrupted run's journal
    /// must have the same identity and its chunks this binary's columns; a finished folder's
    /// manifest the same config hash and its tables this binary's columns).
    pub fn open(dir: &Path, layout: Layout, mode: Mode) -> Result<Opened, StoreError> {
        let partial = dir.join(PARTIAL);
        let journal = partial.join(JOURNAL);
        let first = dir.join(&layout.tables[0].name);
        if (first.exists() || journal.exists()) && mode == Mode::New {
            return Err(StoreError::Exists(dir.to_path_buf()));
        }
        if mode == Mode::Resume && !journal.exists() && first.exists() {
            return finished(dir, &layout).map(Opened::Finished);
        }
        let store = if mode == Mode::Resume && journal.exists() {
            Store::resume(dir, layout)?
        } else {
            Store::fresh(dir, layout, mode != Mode::New)?
        };
        Ok(Opened::Writing(store))
    }

    /// A new journal, after removing what a replaced run left.
    fn fresh(dir: &Path, layout: Layout, clear: bool) -> Result<Store, StoreError> {
        let partial = dir.join(PARTIAL);
        if clear {
            let _ = std::fs::remove_dir_all(&partial);
            let names = layout.tables.iter().map(|t| t.name.as_str());
            let derived = layout.derived.iter().map(String::as_str);
            for f in names.chain(derived).chain([MANIFEST]) {
                let _ = std::fs::remove_file(dir.join(f));
            }
        }
        std::fs::create_dir_all(&partial).map_err(|source| StoreError::CreateDir {
            path: partial.clone(),
            source,
        })?;
        // The header and the columns, the row layout a resume by another version checks,
        // written whole or not at all: through a synced temporary file and a rename.
        let mut head = format!("{MAGIC} {}\n", layout.identity);
        for t in &layout.tables {
            head.push_str(&format!("columns {} {}\n", t.name, t.header.join(",")));
        }
        let path = partial.join(JOURNAL);
        write_atomic(&path, head.as_bytes())?;
        let journal = append(&path)?;
        Ok(Store {
            dir: dir.to_path_buf(),
            partial,
            layout,
            journal,
            rounds: vec![],
            begun: 0,
            chunks: BTreeMap::new(),
            resumed: 0,
        })
    }

    /// An interrupted run's journal, checked, with its durable chunks.
    fn resume(dir: &Path, layout: Layout) -> Result<Store, StoreError> {
        let partial = dir.join(PARTIAL);
        let path = partial.join(JOURNAL);
        let refuse = |reason: String| StoreError::Resume {
            dir: dir.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(&path)?;
        // A line is whole only with its line break: a crash while appending leaves a torn
        // last line without one, which may even parse (a count cut short).
        let whole = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
        let mut lines = whole.lines();
        if lines.next() != Some(format!("{MAGIC} {}", layout.identity).as_str()) {
            return Err(refuse(
                "the journal belongs to another config, shard or chunk size".into(),
            ));
        }
        let (mut rounds, mut recorded, mut chunks) = (vec![], vec![], BTreeMap::new());
        let mut legacy = vec![];
        for line in lines {
            // a torn last line (a crash while appending) is simply not done
            if let Some(rest) = line.strip_prefix("done ") {
                match parse_done(rest, layout.tables.len()) {
                    Some((id, Some(record))) => {
                        chunks.insert(id, record);
                    }
                    Some((id, None)) => legacy.push(id),
                    None => {}
                }
            } else if let Some(rest) = line.strip_prefix("round ") {
                if let Some(r) = parse_round(rest) {
                    rounds.push(r);
                }
            } else if let Some(rest) = line.strip_prefix("columns ") {
                if let Some((name, cols)) = rest.split_once(' ') {
                    recorded.push((name.to_string(), cols.to_string()));
                }
            }
        }
        let mut store = Store {
            dir: dir.to_path_buf(),
            partial: partial.clone(),
            journal: append(&path)?,
            layout,
            rounds,
            begun: 0,
            chunks: BTreeMap::new(),
            resumed: 0,
        };
        // A chunk is durable only with all its files.
        let complete =
            |id: usize| (0..store.layout.tables.len()).all(|t| store.chunk_path(id, t).exists());
        chunks.retain(|id, _| complete(*id));
        legacy.retain(|id| complete(*id));
        store.check_columns(&recorded, chunks.keys().chain(&legacy))?;
        for id in legacy {
            let record = store.legacy_record(id)?;
            chunks.insert(id, record);
        }
        store.resumed = chunks.len();
        store.chunks = chunks;
        Ok(store)
    }

    fn chunk_path(&self, id: usize, table: usize) -> PathBuf {
        self.partial
            .join(format!("chunk-{id:07}.{}", self.layout.tables[table].name))
    }

    /// Before a resume adds to the chunks of an interrupted run: their columns must be this
    /// binary's. A journal that records them (`recorded`) is compared table by table; one
    /// that does not (an older binary's) by the number of fields of every row of the chunks.
    fn check_columns<'a>(
        &self,
        recorded: &[(String, String)],
        ids: impl Iterator<Item = &'a usize> + Clone,
    ) -> Result<(), StoreError> {
        let split = |s: &str| s.split(',').map(str::to_string).collect::<Vec<_>>();
        for (t, table) in self.layout.tables.iter().enumerate() {
            let want = &table.header;
            if let Some((_, found)) = recorded.iter().find(|(n, _)| *n == table.name) {
                if let Some(how) = columns_differ(&split(found), want) {
                    return Err(other_columns(&self.dir, &table.name, &how));
                }
                continue;
            }
            for &id in ids.clone() {
                let path = self.chunk_path(id, t);
                if let Some(n) = row_length_differs(&path, want.len())? {
                    let how = format!(
                        "its rows in {} have {n} fields, this binary writes {}: {}",
                        path.display(),
                        want.len(),
                        want.iter()
                            .map(|c| format!("`{c}`"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                    return Err(other_columns(&self.dir, &table.name, &how));
                }
            }
        }
        Ok(())
    }

    /// A chunk of a journal written before `done` lines recorded what they hold: its rows
    /// counted, its counts and point range read back from its first table.
    fn legacy_record(&self, id: usize) -> Result<ChunkRecord, StoreError> {
        let mut rows = vec![];
        let mut keys = None;
        for t in 0..self.layout.tables.len() {
            let path = self.chunk_path(id, t);
            let bytes = std::fs::read(&path).map_err(io(&path))?;
            let mut first = None;
            let mut last = None;
            let mut n = 0;
            for rec in csv_rows(&bytes) {
                let rec = rec.map_err(|e| parse_error(&path, &e))?;
                let key =
                    row_key(&rec).ok_or_else(|| parse_error(&path, &"a row without its point"))?;
                first.get_or_insert(key);
                last = Some(key);
                n += 1;
            }
            rows.push(n);
            if t == 0 {
                keys = first.zip(last);
            }
        }
        let path = self.chunk_path(id, 0);
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        let counts = super::table::count_result_rows(&self.layout.tables[0].header, &bytes)
            .map_err(|m| parse_error(&path, &m))?;
        Ok(ChunkRecord { keys, rows, counts })
    }

    /// Begin the next round: `points` (sorted and distinct: the rows of each chunk follow its
    /// points) cut into chunks of `chunk_points`. On a resumed journal the round must be the
    /// one recorded there (same points, same chunk size); its durable chunks are marked done.
    pub fn round(&mut self, points: &[usize], chunk_points: usize) -> Result<Round, StoreError> {
        let index = self.begun;
        if points.windows(2).any(|w| w[0] >= w[1]) {
            let message = format!("the points of round {index} are not sorted and distinct");
            return Err(parse_error(&self.partial.join(JOURNAL), &message).into());
        }
        let chunk_points = chunk_points.max(1);
        let first_chunk = self.rounds[..index.min(self.rounds.len())]
            .iter()
            .map(|r| r.chunks)
            .sum();
        let line = RoundLine {
            first_chunk,
            chunks: points.len().div_ceil(chunk_points),
            points: points.len(),
            digest: digest(points),
            chunk_points,
        };
        match self.rounds.get(index) {
            Some(recorded) if *recorded == line => {}
            Some(_) => {
                return Err(StoreError::Resume {
                    dir: self.dir.clone(),
                    reason: format!(
                        "the journal's round {index} holds other points or another chunk size"
                    ),
                })
            }
            // A round not recorded yet (or a journal from before rounds: its one round is
            // the identity's points and chunk size).
            None => {
                writeln!(self.journal, "{}", encode_round(index, &line))?;
                self.journal.sync_all()?;
                self.rounds.push(line.clone());
            }
        }
        self.begun += 1;
        let done = (0..line.chunks)
            .map(|c| self.chunks.contains_key(&(first_chunk + c)))
            .collect();
        Ok(Round {
            index,
            chunks: line.chunks,
            first_chunk,
            done,
        })
    }

    /// Keep chunk `c` of `round`: its rows for each table (in the layout's order), synced to
    /// disk before the journal records it with `counts`.
    pub fn put(
        &mut self,
        round: &Round,
        c: usize,
        rows: &[TableRows],
        counts: &Counts,
    ) -> Result<(), StoreError> {
        let id = round.first_chunk + c;
        for (t, r) in rows.iter().enumerate() {
            let path = self.chunk_path(id, t);
            let mut f = File::create(&path).map_err(io(&path))?;
            f.write_all(&r.bytes).map_err(io(&path))?;
            f.sync_all().map_err(io(&path))?;
        }
        let keys = rows
            .iter()
            .filter_map(|r| r.keys)
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)));
        let record = ChunkRecord {
            keys,
            rows: rows.iter().map(|r| r.rows).collect(),
            counts: counts.durable(),
        };
        writeln!(self.journal, "done {id} {}", encode_record(&record))?;
        self.journal.sync_all()?;
        self.chunks.insert(id, record);
        Ok(())
    }

    /// Chunks found durable when the folder was opened.
    pub fn resumed_chunks(&self) -> usize {
        self.resumed
    }

    /// The counts of every durable chunk of the rounds begun, this process's and earlier ones'.
    pub fn counts(&self) -> Counts {
        let mut total = Counts::default();
        for r in self.begun_chunks() {
            total.absorb(&r.1.counts);
        }
        total
    }

    fn begun_chunks(&self) -> impl Iterator<Item = (&usize, &ChunkRecord)> {
        let end: usize = self.rounds[..self.begun].iter().map(|r| r.chunks).sum();
        self.chunks.range(0..end)
    }

    /// Write every table from the durable chunks of the rounds begun (all of which must be
    /// durable): header, then rows in point order, through a temporary file and a rename.
    /// The journal stays until [`Store::close`], so a crash here resumes to the same files.
    pub fn finish_tables(&self) -> Result<Vec<TableFile>, StoreError> {
        let end: usize = self.rounds[..self.begun].iter().map(|r| r.chunks).sum();
        if let Some(c) = (0..end).find(|c| !self.chunks.contains_key(c)) {
            let message = format!("chunk {c} is not durable yet; the tables are not complete");
            return Err(parse_error(&self.partial.join(JOURNAL), &message).into());
        }
        let mut out = vec![];
        for (t, table) in self.layout.tables.iter().enumerate() {
            let mut parts: Vec<(usize, usize, (usize, usize))> = self
                .begun_chunks()
                .filter(|(_, r)| r.rows[t] > 0)
                .filter_map(|(id, r)| r.keys.map(|k| (k.0, *id, k)))
                .collect();
            parts.sort();
            let rows = self.begun_chunks().map(|(_, r)| r.rows[t]).sum();
            let path = self.dir.join(&table.name);
            let paths: Vec<(PathBuf, (usize, usize))> = parts
                .iter()
                .map(|(_, id, k)| (self.chunk_path(*id, t), *k))
                .collect();
            write_table(&path, &table.header, &paths)?;
            out.push(TableFile { path, rows });
        }
        Ok(out)
    }

    /// The run is complete: write `manifest` (through a temporary file and a rename), then
    /// remove the journal and chunks.
    pub fn close(self, manifest: &[u8]) -> Result<(), StoreError> {
        write_atomic(&self.dir.join(MANIFEST), manifest)?;
        let _ = std::fs::remove_dir_all(&self.partial);
        Ok(())
    }
}

fn append(path: &Path) -> Result<File, StoreError> {
    Ok(std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(io(path))?)
}

/// `--resume` of a finished folder: its manifest must name the same config, its tables exist
/// with this binary's columns; the counts are the manifest's.
fn finished(dir: &Path, layout: &Layout) -> Result<Finished, StoreError> {
    let refuse = |reason: String| StoreError::Resume {
        dir: dir.to_path_buf(),
        reason,
    };
    let manifest = super::manifest::read(dir);
    let same = manifest
        .as_ref()
        .is_some_and(|m| m["config_hash"].as_str() == Some(layout.config_hash.as_str()));
    if !same {
        return Err(refuse(
            "its results belong to another config; use --force to replace them".into(),
        ));
    }
    // Written by another version of flexsweep (e.g. before domains.csv had `beyond_validity`):
    // its rows are not this binary's and nothing here rewrites them.
    let mut tables = vec![];
    for table in &layout.tables {
        let path = dir.join(&table.name);
        if !path.exists() {
            return Err(refuse(format!(
                "{} is missing; rerun with --force to replace the folder",
                table.name
            )));
        }
        if let Some(how) = columns_differ(&read_header(&path)?, &table.header) {
            return Err(other_columns(dir, &table.name, &how));
        }
        tables.push(TableFile { path, rows: 0 });
    }
    let counts = super::manifest::counts(manifest.as_ref().unwrap_or(&serde_json::Value::Null));
    tables[0].rows = counts.items;
    Ok(Finished { counts, tables })
}

/// The refusal to continue a folder whose file `name` has other columns than this binary's.
fn other_columns(dir: &Path, name: &str, how: &str) -> StoreError {
    StoreError::Resume {
        dir: dir.to_path_buf(),
        reason: format!(
            "{name} was written by another version of flexsweep with other columns ({how}); \
             its rows cannot be continued or mixed with this binary's: rerun with --force to \
             replace the folder"
        ),
    }
}
