//! The row files of a store: a table assembled from chunk files in point order (copied where
//! they follow one another, merged where they interleave), finished tables joined, a file
//! written whole or not at all, and the checks of a file's columns.

use super::super::{csv_io, io, FileError};
use super::StoreError;
use std::collections::BinaryHeap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub(super) fn parse_error(path: &Path, message: &dyn std::fmt::Display) -> FileError {
    FileError::Parse {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

/// How the columns `found` in a file differ from the columns `want` this binary writes, in
/// words (`None` when they are the same): those missing, those it does not write, or the same
/// set in another order. What `sweep run --resume` and `sweep merge` say before they refuse to
/// mix rows of two layouts.
pub fn columns_differ(found: &[String], want: &[String]) -> Option<String> {
    if found == want {
        return None;
    }
    let list = |v: Vec<&String>| {
        v.iter()
            .map(|c| format!("`{c}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let missing: Vec<&String> = want.iter().filter(|c| !found.contains(c)).collect();
    let extra: Vec<&String> = found.iter().filter(|c| !want.contains(c)).collect();
    let mut parts = vec![];
    if !missing.is_empty() {
        parts.push(format!("it lacks {}", list(missing)));
    }
    if !extra.is_empty() {
        parts.push(format!(
            "it has {} that this binary does not write",
            list(extra)
        ));
    }
    if parts.is_empty() {
        parts.push(format!(
            "its columns are in another order (this binary writes {})",
            list(want.iter().collect())
        ));
    }
    Some(parts.join("; "))
}

/// The header row of a CSV file.
pub fn read_header(path: &Path) -> Result<Vec<String>, StoreError> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(path)
        .map_err(csv_io(path))?;
    let h = r.headers().map_err(csv_io(path))?;
    Ok(h.iter().map(str::to_string).collect())
}

/// The number of fields of each row of a headerless row file (a chunk's), checked against
/// `want`: `Some(n)` for the first row of another length.
pub(super) fn row_length_differs(path: &Path, want: usize) -> Result<Option<usize>, StoreError> {
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_path(path)
        .map_err(csv_io(path))?;
    for rec in r.records() {
        let n = rec.map_err(csv_io(path))?.len();
        if n != want {
            return Ok(Some(n));
        }
    }
    Ok(None)
}

/// The records of headerless CSV rows.
pub(super) fn csv_rows(bytes: &[u8]) -> csv::ByteRecordsIntoIter<&[u8]> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(bytes)
        .into_byte_records()
}

/// The point index a row starts with.
pub(super) fn row_key(rec: &csv::ByteRecord) -> Option<usize> {
    std::str::from_utf8(rec.get(0)?).ok()?.parse().ok()
}

/// A new table file: its header, written as every row is.
pub(super) fn create_table(tmp: &Path, header: &[String]) -> Result<BufWriter<File>, FileError> {
    let f = File::create(tmp).map_err(io(tmp))?;
    let mut w = super::super::table::csv_writer(BufWriter::new(f));
    w.write_record(header).map_err(csv_io(tmp))?;
    w.flush().map_err(io(tmp))?;
    w.into_inner().map_err(|e| FileError::Io {
        path: tmp.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })
}

/// Write `path` through `path.csv.tmp`: `header`, then the rows of `parts` (headerless row
/// files, each with its first and last point, sorted by first point) in point order: copied
/// one after the other where their ranges follow one another, merged where they overlap.
pub(super) fn write_table(
    path: &Path,
    header: &[String],
    parts: &[(PathBuf, (usize, usize))],
) -> Result<(), StoreError> {
    let tmp = path.with_extension("csv.tmp");
    let mut out = create_table(&tmp, header)?;
    let in_order = parts.windows(2).all(|w| w[0].1 .1 < w[1].1 .0);
    if in_order {
        for (part, _) in parts {
            let mut f = File::open(part).map_err(io(part))?;
            std::io::copy(&mut f, &mut out).map_err(io(part))?;
        }
    } else {
        merge_rows(parts, &mut out, &tmp)?;
    }
    out.flush().map_err(io(&tmp))?;
    out.get_ref().sync_all().map_err(io(&tmp))?;
    drop(out);
    Ok(std::fs::rename(&tmp, path).map_err(io(path))?)
}

/// The rows of overlapping parts in point order (rows of one point in part order, then row
/// order): a k-way merge that opens a part only when the merge reaches its first point, so
/// only the parts that overlap there are open at once.
pub(super) fn merge_rows(
    parts: &[(PathBuf, (usize, usize))],
    out: &mut BufWriter<File>,
    tmp: &Path,
) -> Result<(), StoreError> {
    type Reader = csv::Reader<std::io::BufReader<File>>;
    let mut readers: Vec<Option<Reader>> = (0..parts.len()).map(|_| None).collect();
    let mut heads: Vec<csv::ByteRecord> = vec![csv::ByteRecord::new(); parts.len()];
    // min-heap of (point, part) of each open part's next row
    let mut heap = BinaryHeap::new();
    let mut w = super::super::table::csv_writer(out);
    let mut next = 0;
    let advance = |k: usize,
                   readers: &mut Vec<Option<Reader>>,
                   heads: &mut Vec<csv::ByteRecord>,
                   heap: &mut BinaryHeap<std::cmp::Reverse<(usize, usize)>>|
     -> Result<(), StoreError> {
        let path = &parts[k].0;
        let reader = match &mut readers[k] {
            Some(r) => r,
            None => readers[k].insert(
                csv::ReaderBuilder::new()
                    .has_headers(false)
                    .flexible(true)
                    .from_reader(std::io::BufReader::new(File::open(path).map_err(io(path))?)),
            ),
        };
        if reader
            .read_byte_record(&mut heads[k])
            .map_err(csv_io(path))?
        {
            let key =
                row_key(&heads[k]).ok_or_else(|| parse_error(path, &"a row without its point"))?;
            heap.push(std::cmp::Reverse((key, k)));
        } else {
            readers[k] = None;
        }
        Ok(())
    };
    loop {
        let lowest = heap
            .peek()
            .map(|r: &std::cmp::Reverse<(usize, usize)>| r.0 .0);
        if next < parts.len() && lowest.is_none_or(|p| parts[next].1 .0 <= p) {
            advance(next, &mut readers, &mut heads, &mut heap)?;
            next += 1;
            continue;
        }
        let Some(std::cmp::Reverse((_, k))) = heap.pop() else {
            break;
        };
        w.write_byte_record(&heads[k]).map_err(csv_io(tmp))?;
        advance(k, &mut readers, &mut heads, &mut heap)?;
    }
    Ok(w.flush().map_err(io(tmp))?)
}

/// Join finished tables (each with a header, which must be `header`) into `path` under
/// `header`, through a temporary file and a rename: `sweep merge` of shard folders.
pub fn join_tables(path: &Path, header: &[String], parts: &[PathBuf]) -> Result<(), StoreError> {
    let tmp = path.with_extension("csv.tmp");
    {
        let mut out = create_table(&tmp, header)?;
        for part in parts {
            let f = File::open(part).map_err(io(part))?;
            let mut reader = std::io::BufReader::new(f);
            let mut first = String::new();
            std::io::BufRead::read_line(&mut reader, &mut first).map_err(io(part))?;
            let want = format!("{}\n", header.join(","));
            if first != want {
                let found: Vec<String> = first
                    .trim_end_matches(['\n', '\r'])
                    .split(',')
                    .map(str::to_string)
                    .collect();
                let how = columns_differ(&found, header)
                    .unwrap_or_else(|| "the same names, quoted differently".into());
                let message = format!("its header differs from this sweep's columns: {how}");
                return Err(parse_error(part, &message).into());
            }
            std::io::copy(&mut reader, &mut out).map_err(io(part))?;
        }
        out.flush().map_err(io(&tmp))?;
        out.get_ref().sync_all().map_err(io(&tmp))?;
    }
    Ok(std::fs::rename(&tmp, path).map_err(io(path))?)
}

/// Write `bytes` to `path` through a synced temporary file and a rename, so a reader never
/// sees half.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let tmp = path.with_extension("tmp");
    let mut f = File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    Ok(std::fs::rename(&tmp, path).map_err(io(path))?)
}
