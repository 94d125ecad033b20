//! The result store on its own, with synthetic typed results (no simulation): whatever the
//! chunk size, the order and grouping of rounds, or the chunk boundary a run was killed at, the
//! final tables are the rows sorted by point, written once by an independent loop here; a torn
//! journal line or a missing chunk file is redone, never trusted; the counts come from the
//! journal, never from the rows.

use flexsweep::metrics::{Domain, DomainDecision, Metrics};
use flexsweep::output::store::{Layout, Mode, Opened, Store, StoreError, TableRows, TableSpec};
use flexsweep::output::table::{chunk_rows, csv_writer, domains_header, domains_row};
use flexsweep::output::table::{results_header, results_row};
use flexsweep::simulate::RunStats;
use flexsweep::sweep::plan::{Plan, PointSetup};
use flexsweep::sweep::record::{Chunk, Counts, ItemResult, PointDomain, Status};
use std::path::{Path, PathBuf};

/// A 5 x 4 grid of the paper arm: 20 points, 3 models. Only planned, never simulated.
fn plan() -> Plan {
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let body = &paper[..paper.find("\n[grid]").unwrap()];
    let text = format!(
        "{body}\n[grid]\n\"trajectory.vm\" = [3.0, 3.4558, 4.0841, 4.5, 4.7124]\n\
         \"arm.links.*.E\" = [1e10, 2e11, 1e12, 5e12]\n"
    );
    Plan::from_toml_str(&text, "store.toml", Path::new("sweeps"), &[]).unwrap()
}

/// A made-up point: its grid values, no scenario (the rows need none), derived columns of it.
fn setup(plan: &Plan, p: usize) -> PointSetup {
    PointSetup {
        values: plan.grid.point(p),
        scenario: Err("synthetic".into()),
        derived: (0..plan.derived_names.len())
            .map(|k| p as f64 + 0.25 * k as f64)
            .collect(),
    }
}

/// A made-up item: every 7th invalid, every 5th diverged, the rest completed with metrics that
/// name the point and the model; steps that differ per item.
fn item(plan: &Plan, p: usize, m: usize) -> ItemResult {
    let n = plan.n_links();
    let x = p as f64 + 0.01 * m as f64;
    let status = match (p + m) % 35 {
        k if k % 7 == 0 => Status::Invalid(format!("point {p}, model {m}: made up")),
        k if k % 5 == 0 => Status::Diverged {
            t: 0.125 * x,
            reason: "a link deflected more than its length".into(),
        },
        _ => Status::Completed,
    };
    let metrics = matches!(status, Status::Completed).then(|| Metrics {
        err_max: vec![x * 1e-3; n],
        err_pct: vec![x; n],
        paper_err: vec![x / 3.0; n],
        tip_err_max: x * 1e-4,
        tip_err_tf: x * 1e-5,
        defl_max: vec![x * 1e-6; n],
        residual_amp: None,
        residual_rigid_amp: Some(x),
        settle_time: None,
        settled: None,
        tau_peak: vec![x * 2.0; n],
        tau_rms: vec![x; n],
        work_net: -x,
        work_pos: x,
        stress_max: vec![x * 1e6; n],
        yielded: vec![p % 2 == 0; n],
        defl_ratio_max: x / 100.0,
        beyond_validity: p % 3 == 0,
    });
    ItemResult {
        point: p,
        model: m,
        status,
        metrics,
        stats: RunStats {
            steps: 1000 + 17 * p + m,
            dt: Some(1e-4),
            ..RunStats::default()
        },
        sim_s: 0.5,
        on_gpu: false,
    }
}

fn domain(p: usize) -> PointDomain {
    if p % 6 == 1 {
        return PointDomain {
            decision: None,
            reason: "FF diverged".into(),
            beyond_validity: false,
        };
    }
    let domain = [Domain::Rigid, Domain::SemiElastic, Domain::Flexible][p % 3];
    PointDomain {
        decision: Some(DomainDecision {
            domain,
            d_rr: p as f64 * 0.5,
            d_rf: p as f64 * 0.25,
            e_rr: 1.0,
            e_rf: 2.0,
            e_ff: 3.0 + p as f64,
        }),
        reason: String::new(),
        beyond_validity: p % 4 == 0,
    }
}

/// The typed chunk of `points` (in that order), as the engine would hand it out.
fn chunk(plan: &Plan, index: usize, points: &[usize]) -> Chunk {
    let models = plan.models.len();
    let results: Vec<ItemResult> = points
        .iter()
        .flat_map(|p| (0..models).map(move |m| (*p, m)))
        .map(|(p, m)| item(plan, p, m))
        .collect();
    Chunk::new(
        index,
        points.to_vec(),
        points.iter().map(|p| setup(plan, *p)).collect(),
        results,
        points.iter().map(|p| domain(*p)).collect(),
    )
}

fn layout(plan: &Plan) -> Layout {
    Layout {
        identity: "config synthetic points 0..20 backend none".into(),
        config_hash: "synthetic".into(),
        tables: vec![
            TableSpec {
                name: "results.csv".into(),
                header: results_header(plan),
            },
            TableSpec {
                name: "domains.csv".into(),
                header: domains_header(plan),
            },
        ],
        derived: vec!["boundaries.csv".into()],
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("store")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn open(plan: &Plan, dir: &Path, mode: Mode) -> Store {
    match Store::open(dir, layout(plan), mode).unwrap() {
        Opened::Writing(s) => s,
        Opened::Finished(_) => panic!("{} is finished", dir.display()),
    }
}

/// The tables as they must be: header, then the rows of the `simulated` points (every model)
/// and of the `decided` points, each in point order, written here row by row.
fn expected(plan: &Plan, simulated: &[usize], decided: &[usize]) -> (Vec<u8>, Vec<u8>) {
    let mut simulated = simulated.to_vec();
    simulated.sort();
    let mut decided = decided.to_vec();
    decided.sort();
    let mut r = csv_writer(vec![]);
    r.write_record(results_header(plan)).unwrap();
    for &p in &simulated {
        for m in 0..plan.models.len() {
            r.write_record(results_row(plan, &setup(plan, p), &item(plan, p, m)))
                .unwrap();
        }
    }
    let mut d = csv_writer(vec![]);
    d.write_record(domains_header(plan)).unwrap();
    for &p in &decided {
        d.write_record(domains_row(p, &setup(plan, p), &domain(p)))
            .unwrap();
    }
    (r.into_inner().unwrap(), d.into_inner().unwrap())
}

fn tables(dir: &Path) -> (Vec<u8>, Vec<u8>) {
    (
        std::fs::read(dir.join("results.csv")).unwrap(),
        std::fs::read(dir.join("domains.csv")).unwrap(),
    )
}

/// Finish `store`: its counts must be `counts` (from the journal), its tables `want`.
fn finish_as(store: Store, dir: &Path, counts: Counts, want: &(Vec<u8>, Vec<u8>), what: &str) {
    assert_eq!(store.counts(), counts, "{what}");
    store.finish_tables().unwrap();
    store.close(b"{}").unwrap();
    assert_eq!(tables(dir), *want, "{what}");
    assert!(!dir.join(".partial").exists(), "{what}");
}

/// The counts of `points`, item by item.
fn counts_of(plan: &Plan, points: &[usize]) -> Counts {
    chunk(plan, 0, points).counts.durable()
}

/// Put the chunks of one round of `points` that are not done, in the order `order` gives
/// (a permutation of the chunk indices), stopping after `stop` puts (a kill).
fn put_round(
    plan: &Plan,
    store: &mut Store,
    points: &[usize],
    size: usize,
    order: &[usize],
    stop: usize,
) -> usize {
    let round = store.round(points, size).unwrap();
    assert_eq!(round.chunks, points.len().div_ceil(size));
    let mut put = 0;
    for &c in order {
        if round.is_done(c) {
            continue;
        }
        if put == stop {
            break;
        }
        let ps = &points[c * size..((c + 1) * size).min(points.len())];
        let ch = chunk(plan, c, ps);
        store
            .put(&round, c, &chunk_rows(plan, &ch), &ch.counts)
            .unwrap();
        put += 1;
    }
    put
}

/// A folder `name` of a run of every point in chunks of `size` killed after the chunks `order`.
fn interrupted(plan: &Plan, name: &str, size: usize, order: &[usize]) -> (Vec<usize>, PathBuf) {
    let all: Vec<usize> = (0..plan.n_points()).collect();
    let dir = scratch(name);
    let mut store = open(plan, &dir, Mode::New);
    put_round(plan, &mut store, &all, size, order, usize::MAX);
    (all, dir)
}

#[test]
fn one_round_gives_the_same_tables_whatever_the_chunk_size() {
    let plan = plan();
    let all: Vec<usize> = (0..plan.n_points()).collect();
    let want = expected(&plan, &all, &all);
    for size in [1, 3, 4, 7, 20, 64] {
        let dir = scratch(&format!("size_{size}"));
        let mut store = open(&plan, &dir, Mode::New);
        let chunks = all.len().div_ceil(size);
        put_round(
            &plan,
            &mut store,
            &all,
            size,
            &(0..chunks).collect::<Vec<_>>(),
            usize::MAX,
        );
        assert_eq!(store.counts(), counts_of(&plan, &all), "size {size}");
        let files = store.finish_tables().unwrap();
        assert_eq!(files[0].rows, all.len() * plan.models.len());
        assert_eq!(files[1].rows, all.len());
        store.close(b"{}").unwrap();
        assert_eq!(tables(&dir), want, "chunk size {size}");
        assert!(!dir.join(".partial").exists());
    }
}

#[test]
fn a_run_killed_at_every_chunk_boundary_resumes_to_the_same_tables() {
    let plan = plan();
    let all: Vec<usize> = (0..plan.n_points()).collect();
    let want = expected(&plan, &all, &all);
    let size = 3;
    let chunks = all.len().div_ceil(size);
    let order: Vec<usize> = (0..chunks).collect();
    for kill in 0..=chunks {
        let dir = scratch(&format!("kill_{kill}"));
        let mut first = open(&plan, &dir, Mode::New);
        assert_eq!(put_round(&plan, &mut first, &all, size, &order, kill), kill);
        drop(first); // killed: no tables, no manifest
        assert!(!dir.join("results.csv").exists());
        // without --resume the folder is refused, and left as it is
        assert!(matches!(
            Store::open(&dir, layout(&plan), Mode::New),
            Err(StoreError::Exists(_))
        ));
        let mut second = open(&plan, &dir, Mode::Resume);
        assert_eq!(second.resumed_chunks(), kill);
        let put = put_round(&plan, &mut second, &all, size, &order, usize::MAX);
        assert_eq!(
            put,
            chunks - kill,
            "kill {kill}: only the missing chunks run"
        );
        // the counts of the chunks done before the kill come from the journal
        finish_as(
            second,
            &dir,
            counts_of(&plan, &all),
            &want,
            &format!("killed after {kill} chunks"),
        );
    }
}

#[test]
fn a_torn_journal_line_or_a_lost_chunk_file_is_done_again() {
    let plan = plan();
    let all: Vec<usize> = (0..plan.n_points()).collect();
    let want = expected(&plan, &all, &all);
    let size = 4;
    let order: Vec<usize> = (0..5).collect();
    for (case, damage) in [
        ("torn_line", 0),
        ("torn_counts", 1),
        ("lost_file", 2),
        ("unparsable_tail", 3),
    ] {
        let dir = scratch(case);
        let mut store = open(&plan, &dir, Mode::New);
        put_round(&plan, &mut store, &all, size, &order, 3);
        drop(store);
        let journal = dir.join(".partial/journal");
        let text = std::fs::read_to_string(&journal).unwrap();
        let last = text.trim_end().lines().last().unwrap().to_string();
        assert!(last.starts_with("done 2 "), "{last}");
        let cut = text.trim_end().len() - last.len();
        let damaged = match damage {
            // the crash came while the last line was written: only its start is there
            0 => format!("{}{}", &text[..cut], &last[..9]),
            // cut inside its counts
            1 => format!("{}{}", &text[..cut], &last[..last.len() - 4]),
            2 => {
                std::fs::remove_file(dir.join(".partial/chunk-0000002.domains.csv")).unwrap();
                text.clone()
            }
            _ => format!("{text}done 3 keys 12..15 rows 12,4 items"),
        };
        std::fs::write(&journal, damaged).unwrap();
        // a torn line after the last whole one costs nothing; any damage to chunk 2 redoes it
        let trusted = if damage == 3 { 3 } else { 2 };
        let mut store = open(&plan, &dir, Mode::Resume);
        assert_eq!(store.resumed_chunks(), trusted, "{case}");
        let put = put_round(&plan, &mut store, &all, size, &order, usize::MAX);
        assert_eq!(put, 5 - trusted, "{case}");
        finish_as(store, &dir, counts_of(&plan, &all), &want, case);
    }
}

#[test]
fn rounds_given_out_of_order_and_interleaved_give_the_tables_sorted_by_point() {
    let plan = plan();
    let all: Vec<usize> = (0..plan.n_points()).collect();
    let want = expected(&plan, &all, &all);
    // A coarse round, then what lies between: rounds whose point ranges interleave, each
    // later round's first points before the earlier ones', chunks put in reverse order.
    let rounds: Vec<Vec<usize>> = vec![
        all.iter().copied().filter(|p| p % 4 == 3).collect(),
        all.iter().copied().filter(|p| p % 4 == 1).collect(),
        all.iter().copied().filter(|p| p % 2 == 0).collect(),
    ];
    for size in [1, 2, 3] {
        // and killed between and inside rounds
        for kill in [0, 1, 3, 6, 100] {
            let dir = scratch(&format!("rounds_{size}_{kill}"));
            let mut store = open(&plan, &dir, Mode::New);
            let mut budget = kill;
            for points in &rounds {
                let chunks = points.len().div_ceil(size);
                let order: Vec<usize> = (0..chunks).rev().collect();
                budget -= put_round(&plan, &mut store, points, size, &order, budget);
            }
            if kill < 100 {
                drop(store);
                store = open(&plan, &dir, Mode::Resume);
                for points in &rounds {
                    let chunks = points.len().div_ceil(size);
                    let order: Vec<usize> = (0..chunks).collect();
                    put_round(&plan, &mut store, points, size, &order, usize::MAX);
                }
            }
            let what = format!("chunk size {size}, killed after {kill}");
            finish_as(store, &dir, counts_of(&plan, &all), &want, &what);
        }
    }
}

#[test]
fn results_of_some_points_and_a_verdict_for_every_point_as_an_adaptive_study_writes_them() {
    let plan = plan();
    let all: Vec<usize> = (0..plan.n_points()).collect();
    // rounds simulate some points (rows in results.csv only); a last round gives every point
    // its verdict (rows in domains.csv only), as issue 21's refinement will
    let simulated: Vec<Vec<usize>> = vec![vec![0, 4, 8, 12, 16, 19], vec![2, 10, 11]];
    let dir = scratch("adaptive");
    let mut store = open(&plan, &dir, Mode::New);
    for points in &simulated {
        let round = store.round(points, 2).unwrap();
        for c in 0..round.chunks {
            let ps = &points[c * 2..((c + 1) * 2).min(points.len())];
            let ch = chunk(&plan, c, ps);
            let [results, _] = chunk_rows(&plan, &ch);
            store
                .put(&round, c, &[results, TableRows::default()], &ch.counts)
                .unwrap();
        }
    }
    let round = store.round(&all, 8).unwrap();
    for c in 0..round.chunks {
        let ps = &all[c * 8..((c + 1) * 8).min(all.len())];
        let ch = chunk(&plan, c, ps);
        let [_, domains] = chunk_rows(&plan, &ch);
        store
            .put(
                &round,
                c,
                &[TableRows::default(), domains],
                &Counts::default(),
            )
            .unwrap();
    }
    let flat: Vec<usize> = simulated.concat();
    let want = expected(&plan, &flat, &all);
    finish_as(store, &dir, counts_of(&plan, &flat), &want, "adaptive");
}

#[test]
fn a_resume_with_other_rounds_or_another_identity_is_refused() {
    let plan = plan();
    let (all, dir) = interrupted(&plan, "refused", 4, &[0, 1]);
    // the same round with another chunk size, or other points
    for (points, size) in [(all.clone(), 5), (all[1..].to_vec(), 4)] {
        let mut store = open(&plan, &dir, Mode::Resume);
        let e = store.round(&points, size).unwrap_err();
        assert!(
            e.to_string()
                .contains("round 0 holds other points or another chunk size"),
            "{e}"
        );
        assert!(e.is_bad_input());
    }
    let mut other = layout(&plan);
    other.identity.push_str(" (another)");
    let e = Store::open(&dir, other, Mode::Resume).err().unwrap();
    assert!(e.to_string().contains("belongs to another config"), "{e}");
    // a round's points must be sorted and distinct (the merge of rounds rests on it)
    let mut store = open(&plan, &dir, Mode::Resume);
    assert!(store.round(&[3, 1, 2], 4).is_err());
    assert!(store.round(&[1, 1, 2], 4).is_err());
    // --force starts over
    let mut store = open(&plan, &dir, Mode::Force);
    assert_eq!(store.resumed_chunks(), 0);
    let round = store.round(&all, 4).unwrap();
    assert!(!round.is_done(0));
}

#[test]
fn an_older_journal_without_counts_is_counted_from_its_rows() {
    let plan = plan();
    let (all, dir) = interrupted(&plan, "older", 8, &[0, 1]);
    // as a binary before rounds and counts wrote it: `done N` lines only
    let journal = dir.join(".partial/journal");
    let text = std::fs::read_to_string(&journal).unwrap();
    let older: String = text
        .lines()
        .filter(|l| !l.starts_with("round "))
        .map(|l| match l.strip_prefix("done ") {
            Some(rest) => format!("done {}\n", rest.split(' ').next().unwrap()),
            None => format!("{l}\n"),
        })
        .collect();
    std::fs::write(&journal, older).unwrap();
    let mut store = open(&plan, &dir, Mode::Resume);
    assert_eq!(store.resumed_chunks(), 2);
    assert_eq!(
        put_round(&plan, &mut store, &all, 8, &[0, 1, 2], usize::MAX),
        1
    );
    // the rows hold the steps of the runs that completed only (a diverged run's are not in
    // its row): those of the first 16 points, then the journal's own count of the last 4
    let completed_steps = |points: &[usize]| -> u64 {
        points
            .iter()
            .flat_map(|p| (0..plan.models.len()).map(move |m| (*p, m)))
            .map(|(p, m)| item(&plan, p, m))
            .filter(|r| matches!(r.status, Status::Completed))
            .map(|r| r.stats.steps as u64)
            .sum()
    };
    let mut want = counts_of(&plan, &all);
    want.steps = completed_steps(&all[..16]) + counts_of(&plan, &all[16..]).steps;
    finish_as(store, &dir, want, &expected(&plan, &all, &all), "older");
}
