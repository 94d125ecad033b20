//! The journal's lines: how a round and a durable chunk are written, and read back. A line
//! that does not parse is torn: it was never done.

use crate::sweep::record::Counts;

/// A round as the journal records it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct RoundLine {
    pub(super) first_chunk: usize,
    pub(super) chunks: usize,
    pub(super) points: usize,
    pub(super) digest: String,
    pub(super) chunk_points: usize,
}

/// A durable chunk as its `done` line records it.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ChunkRecord {
    pub(super) keys: Option<(usize, usize)>,
    pub(super) rows: Vec<usize>,
    pub(super) counts: Counts,
}

/// `keys 0..7 rows 24,8 items 24 completed 21 invalid 3 diverged 0 steps 183204`.
pub(super) fn encode_record(r: &ChunkRecord) -> String {
    let keys = r.keys.map_or("-".to_string(), |(a, b)| format!("{a}..{b}"));
    let rows: Vec<String> = r.rows.iter().map(|n| n.to_string()).collect();
    let c = &r.counts;
    format!(
        "keys {keys} rows {} items {} completed {} invalid {} diverged {} steps {}",
        rows.join(","),
        c.items,
        c.completed,
        c.invalid,
        c.diverged,
        c.steps
    )
}

/// A `done` line after its word: the chunk and its record, None for the record of an older
/// journal (`done 3`), None for the whole of a line that does not parse (a torn one).
pub(super) fn parse_done(rest: &str, tables: usize) -> Option<(usize, Option<ChunkRecord>)> {
    let mut words = rest.split(' ');
    let id: usize = words.next()?.parse().ok()?;
    let fields: Vec<&str> = words.collect();
    if fields.is_empty() {
        return Some((id, None));
    }
    let get = |name: &str| {
        fields
            .chunks(2)
            .find(|kv| kv[0] == name)
            .and_then(|kv| kv.get(1).copied())
    };
    let num = |name: &str| get(name)?.parse::<u64>().ok();
    let keys = match get("keys")? {
        "-" => None,
        k => {
            let (a, b) = k.split_once("..")?;
            Some((a.parse().ok()?, b.parse().ok()?))
        }
    };
    let rows: Vec<usize> = get("rows")?
        .split(',')
        .map(|n| n.parse().ok())
        .collect::<Option<_>>()?;
    if rows.len() != tables {
        return None;
    }
    let counts = Counts {
        items: num("items")? as usize,
        completed: num("completed")? as usize,
        invalid: num("invalid")? as usize,
        diverged: num("diverged")? as usize,
        steps: num("steps")?,
        ..Counts::default()
    };
    Some((id, Some(ChunkRecord { keys, rows, counts })))
}

/// A `round` line after its word.
pub(super) fn parse_round(rest: &str) -> Option<RoundLine> {
    let w: Vec<&str> = rest.split(' ').collect();
    let [_, "first_chunk", first, "chunks", chunks, "points", points, "digest", digest, "chunk_points", size] =
        w[..]
    else {
        return None;
    };
    Some(RoundLine {
        first_chunk: first.parse().ok()?,
        chunks: chunks.parse().ok()?,
        points: points.parse().ok()?,
        digest: digest.to_string(),
        chunk_points: size.parse().ok()?,
    })
}

/// `round 0 first_chunk 0 chunks 30 points 240 digest 9c1e... chunk_points 8`.
pub(super) fn encode_round(index: usize, r: &RoundLine) -> String {
    format!(
        "round {index} first_chunk {} chunks {} points {} digest {} chunk_points {}",
        r.first_chunk, r.chunks, r.points, r.digest, r.chunk_points
    )
}
