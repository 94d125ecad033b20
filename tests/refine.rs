//! Adaptive refinement (src/sweep/refine.rs) on synthetic fields g1, g2 whose dense answer is
//! known: every dense label, and the boundary curves of the project's marching squares, equal
//! the dense lattice's. No simulation; each test prints how many nodes it evaluated.

use flexsweep::output::boundary::{trace, BoundaryCurve, LabelField};
use flexsweep::sweep::plan::Plan;
use flexsweep::sweep::refine::{
    Label, Lattice, Outcome, RefineError, Refined, Refinement, Settings, Source, DEFAULT_MARGIN,
};
use std::path::Path;

/// The rule of docs/physics.md on `g1 = d_RR - eps`, `g2 = d_RF - eps`: rigid where g1 <= 0,
/// else semi-elastic where g2 <= 0, else flexible; a NaN (a model that diverged): no verdict.
fn classified(g1: f64, g2: f64) -> Outcome {
    let label = if g1.is_nan() || g2.is_nan() {
        Label::Diverged
    } else if g1 <= 0.0 {
        Label::Rigid
    } else if g2 <= 0.0 {
        Label::SemiElastic
    } else {
        Label::Flexible
    };
    Outcome { label, g1, g2 }
}

/// The dense answer: the field at every node, in the lattice's index order.
fn dense(sizes: &[usize], field: impl Fn(&[f64]) -> (f64, f64)) -> Vec<Outcome> {
    let lattice = Lattice::new(sizes).unwrap();
    (0..lattice.len())
        .map(|i| {
            let c: Vec<f64> = lattice.coords(i).iter().map(|&c| c as f64).collect();
            let (g1, g2) = field(&c);
            classified(g1, g2)
        })
        .collect()
}

/// Drive a refinement with the dense answer as its simulator, each batch in the order given
/// by `order` (a permutation of the batch's positions).
fn refine_in_order(
    sizes: &[usize],
    settings: Settings,
    truth: &[Outcome],
    impossible: &[bool],
    order: impl Fn(usize) -> Vec<usize>,
) -> (Refined, Vec<Vec<usize>>) {
    let mut r = Refinement::with_impossible(sizes, settings, impossible).unwrap();
    let mut batches = vec![];
    loop {
        let batch = r.batch().to_vec();
        for k in order(batch.len()) {
            r.report(batch[k], truth[batch[k]]).unwrap();
        }
        batches.push(batch);
        if !r.advance().unwrap() {
            break;
        }
    }
    (r.finish().unwrap(), batches)
}

fn refine(sizes: &[usize], settings: Settings, truth: &[Outcome]) -> Refined {
    refine_in_order(sizes, settings, truth, &[], |n| (0..n).collect()).0
}

fn settings(stride: usize) -> Settings {
    Settings {
        stride,
        margin: DEFAULT_MARGIN,
    }
}

fn code(l: Label) -> Option<u8> {
    match l {
        Label::Rigid => Some(0),
        Label::SemiElastic => Some(1),
        Label::Flexible => Some(2),
        _ => None,
    }
}

/// The boundary curves of every plane of the first two axes (marching squares of
/// src/output/boundary.rs), from labels and the distances where `known`.
fn curves(sizes: &[usize], labels: &[Label], g: &[Outcome], known: &[bool]) -> Vec<BoundaryCurve> {
    let (nx, ny) = (sizes[0], sizes[1]);
    let rest: usize = sizes[2..].iter().product();
    let mut out = vec![];
    for r in 0..rest {
        let mut lab = vec![None; nx * ny];
        let mut d_rr = vec![f64::NAN; nx * ny];
        let mut d_rf = vec![f64::NAN; nx * ny];
        for iy in 0..ny {
            for ix in 0..nx {
                let p = (ix * ny + iy) * rest + r;
                let k = iy * nx + ix;
                lab[k] = code(labels[p]);
                if known[p] {
                    (d_rr[k], d_rf[k]) = (g[p].g1, g[p].g2);
                }
            }
        }
        out.extend(trace(&LabelField {
            nx,
            ny,
            labels: &lab,
            d_rr: &d_rr,
            d_rf: &d_rf,
            eps: 0.0,
        }));
    }
    out
}

/// Labels that differ from the dense answer.
fn wrong_labels(truth: &[Outcome], refined: &Refined) -> usize {
    truth
        .iter()
        .zip(&refined.labels)
        .filter(|(t, l)| t.label != **l)
        .count()
}

/// The refined answer is the dense one: every label; both nodes of every pair of neighbours
/// whose labels differ were simulated (the boundary vertices are interpolated from their g);
/// and, over two or more axes, the curves themselves. Returns the nodes simulated.
fn assert_dense_answer(name: &str, sizes: &[usize], truth: &[Outcome], refined: &Refined) -> usize {
    let lattice = Lattice::new(sizes).unwrap();
    let simulated: Vec<bool> = refined
        .source
        .iter()
        .map(|s| *s == Source::Simulated)
        .collect();
    let n = truth.len();
    let evaluated = simulated.iter().filter(|s| **s).count();
    let share = 100.0 * evaluated as f64 / n as f64;
    println!(
        "{name}: {evaluated} of {n} nodes simulated ({share:.1} %), rounds {:?}, certificate {:?}",
        refined.rounds.iter().map(|r| r.nodes).collect::<Vec<_>>(),
        refined.certificate
    );
    assert_eq!(wrong_labels(truth, refined), 0, "{name}: labels differ");
    for i in 0..n {
        let c = lattice.coords(i);
        for k in 0..c.len() {
            if c[k] + 1 == sizes[k] {
                continue;
            }
            let mut d = c.clone();
            d[k] += 1;
            let j = lattice.index(&d);
            let decided = code(truth[i].label).is_some() && code(truth[j].label).is_some();
            if decided && truth[i].label != truth[j].label {
                assert!(
                    simulated[i] && simulated[j],
                    "{name}: nodes {c:?} and {d:?} differ, not both simulated"
                );
            }
        }
    }
    if sizes.len() >= 2 {
        let all = vec![true; n];
        let want = curves(
            sizes,
            &truth.iter().map(|o| o.label).collect::<Vec<_>>(),
            truth,
            &all,
        );
        let got = curves(sizes, &refined.labels, truth, &simulated);
        assert_eq!(got, want, "{name}: boundary curves differ");
    }
    evaluated
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// A flexible disc in a rigid plane.
fn disc(centre: [f64; 2], radius: f64) -> impl Fn(&[f64]) -> (f64, f64) {
    move |x| {
        let g = radius - dist(x, &centre);
        (g, g)
    }
}

#[test]
fn a_disc_smaller_than_the_stride_within_the_margin_of_a_coarse_node_is_found() {
    // radius 2.5 < stride 8; the coarse node (40, 40) is 0.6 outside it
    let sizes = [65, 65];
    let d = 2.5 + 0.6;
    let truth = dense(&sizes, disc([40.0 + d * 0.8, 40.0 + d * 0.6], 2.5));
    assert!(truth.iter().filter(|o| o.label == Label::Flexible).count() > 12);
    let refined = refine(&sizes, settings(8), &truth);
    let n = assert_dense_answer("disc", &sizes, &truth, &refined);
    assert!(n < truth.len() / 5);
    // rule b found it: on labels alone (margin 0) every coarse node is rigid, the disc is lost
    let blind = refine(
        &sizes,
        Settings {
            stride: 8,
            margin: 0.0,
        },
        &truth,
    );
    assert_eq!(
        wrong_labels(&truth, &blind),
        truth.iter().filter(|o| o.label == Label::Flexible).count()
    );
}

#[test]
fn a_disc_in_the_middle_of_a_coarse_cell_is_found_only_with_a_wider_margin() {
    // radius 1.5 at the centre of the coarse cell (40..48)^2, 4.2 from its corners: the trend
    // of g through a corner reaches zero at 0.6 of the cell's side, beyond the default margin
    let sizes = [65, 65];
    let truth = dense(&sizes, disc([44.0, 44.0], 1.5));
    let inside = truth.iter().filter(|o| o.label == Label::Flexible).count();
    assert_eq!(inside, 9);
    let refined = refine(&sizes, settings(8), &truth);
    assert_eq!(
        wrong_labels(&truth, &refined),
        inside,
        "missed at the default"
    );
    // the certificate says how near a missed boundary may be: 0.6 cells, below a margin of 1
    let cert = refined.certificate.unwrap();
    println!("disc mid-cell: missed at the default margin, certificate {cert:.3}");
    assert!((DEFAULT_MARGIN..1.0).contains(&cert), "{cert}");
    let wide = Settings {
        stride: 8,
        margin: 1.0,
    };
    assert_dense_answer(
        "disc mid-cell, margin 1",
        &sizes,
        &truth,
        &refine(&sizes, wide, &truth),
    );
}

#[test]
fn an_island_that_no_trend_points_to_is_missed_at_any_margin() {
    // the limit of docs/refinement.md: g is flat (-1) except on a bump of radius 2 around
    // (44, 44), in the middle of a coarse cell; no simulated node sees it coming
    let sizes = [65, 65];
    let truth = dense(&sizes, |x| {
        let r = dist(x, &[44.0, 44.0]) / 2.0;
        let g = -1.0 + 2.0 * (1.0 - r * r).max(0.0);
        (g, g)
    });
    let inside = truth.iter().filter(|o| o.label == Label::Flexible).count();
    assert!(inside >= 5, "{inside}");
    for margin in [DEFAULT_MARGIN, 4.0] {
        let refined = refine(&sizes, Settings { stride: 8, margin }, &truth);
        assert_eq!(wrong_labels(&truth, &refined), inside);
        // and the certificate has nothing to say: no trend anywhere heads for zero
        assert_eq!(refined.certificate, None);
    }
    // a stride that puts a node on it finds it
    let refined = refine(&sizes, settings(4), &truth);
    assert_dense_answer("flat island, stride 4", &sizes, &truth, &refined);
}

#[test]
fn a_thin_sliver_is_followed_along_its_length() {
    // a flexible strip 1.2 wide at 11 degrees to the x axis crossing the rigid plane, and
    // a lattice that is not 2^k + 1 (the last index is a coarse node all the same)
    let sizes = [70, 61];
    let (s, c) = (11f64.to_radians().sin(), 11f64.to_radians().cos());
    let truth = dense(&sizes, |x| {
        let across = -s * x[0] + c * x[1] - 21.3;
        let g = 0.6 - across.abs();
        (g, g)
    });
    let refined = refine(&sizes, settings(8), &truth);
    assert_dense_answer("sliver", &sizes, &truth, &refined);
}

#[test]
fn a_semi_elastic_sliver_thinner_than_a_step_between_rigid_and_flexible() {
    let sizes = [65, 65];
    let truth = dense(&sizes, |x| {
        let t = 0.8 * x[0] + 0.6 * x[1] - 38.2;
        (t, t - 0.7)
    });
    let semi = truth
        .iter()
        .filter(|o| o.label == Label::SemiElastic)
        .count();
    assert!(semi > 20 && semi < 65, "{semi}");
    let refined = refine(&sizes, settings(8), &truth);
    assert_dense_answer("semi-elastic sliver", &sizes, &truth, &refined);
}

#[test]
fn a_boundary_tangent_to_a_lattice_line_crossing_a_coarse_edge_twice() {
    // a flexible disc of radius 20 dips 0.3 below the coarse line y = 16, between coarse nodes
    let sizes = [65, 65];
    let truth = dense(&sizes, disc([36.0, 16.0 + 20.0 - 0.3], 20.0));
    let on_line: Vec<usize> = (0..65)
        .filter(|&x| truth[x * 65 + 16].label == Label::Flexible)
        .collect();
    assert_eq!(on_line, (33..=39).collect::<Vec<_>>());
    let refined = refine(&sizes, settings(8), &truth);
    assert_dense_answer("tangent", &sizes, &truth, &refined);
    // exactly tangent at a coarse node: g = 0 there (rigid), flexible just above
    let truth = dense(&sizes, disc([32.0, 36.0], 20.0));
    assert_eq!(truth[32 * 65 + 16].g1, 0.0);
    let refined = refine(&sizes, settings(8), &truth);
    assert_dense_answer("tangent at a node", &sizes, &truth, &refined);
}

/// Three domains meeting at one point between coarse nodes, with a wedge of impossible points.
fn triple(x: &[f64]) -> (f64, f64) {
    let g1 = (x[0] - 30.3) + 0.2 * (x[1] - 32.0);
    let g2 = (x[1] - 27.6) - 0.1 * x[0];
    (g1, g2)
}

#[test]
fn a_triple_point_where_all_three_domains_meet() {
    let sizes = [65, 65];
    let truth = dense(&sizes, triple);
    for l in [Label::Rigid, Label::SemiElastic, Label::Flexible] {
        assert!(truth.iter().any(|o| o.label == l));
    }
    let refined = refine(&sizes, settings(8), &truth);
    assert_dense_answer("triple point", &sizes, &truth, &refined);
}

#[test]
fn impossible_points_known_in_advance_cost_nothing_and_bind_no_neighbour() {
    // the same triple point with a corner of the plane impossible (x + 2 y < 40): as reported
    // invalid points, and as given impossible up front, both give the dense answer
    let sizes = [65, 65];
    let lattice = Lattice::new(&sizes).unwrap();
    let cut = |i: usize| {
        let c = lattice.coords(i);
        c[0] + 2 * c[1] < 40
    };
    let mut truth = dense(&sizes, triple);
    for (i, o) in truth.iter_mut().enumerate() {
        if cut(i) {
            *o = Outcome::without_verdict(Label::Invalid);
        }
    }
    let reported = refine(&sizes, settings(8), &truth);
    let n_reported = assert_dense_answer("triple, invalid reported", &sizes, &truth, &reported);
    let impossible: Vec<bool> = (0..lattice.len()).map(cut).collect();
    let (given, batches) = refine_in_order(&sizes, settings(8), &truth, &impossible, |n| {
        (0..n).collect()
    });
    let n_given = assert_dense_answer("triple, invalid given", &sizes, &truth, &given);
    assert!(batches.iter().flatten().all(|&n| !impossible[n]));
    for (i, s) in given.source.iter().enumerate() {
        assert_eq!(*s == Source::Impossible, impossible[i]);
    }
    assert!(n_given < n_reported, "{n_given} >= {n_reported}");
}

#[test]
fn a_spherical_shell_in_three_axes() {
    // rigid inside radius 9, semi-elastic to radius 13, flexible outside
    let sizes = [41, 41, 41];
    let centre = [20.3, 19.6, 21.1];
    let truth = dense(&sizes, |x| {
        let r = dist(x, &centre);
        (r - 9.0, r - 13.0)
    });
    let refined = refine(&sizes, settings(8), &truth);
    let n = assert_dense_answer("shell", &sizes, &truth, &refined);
    assert!(n < truth.len() / 3);
}

#[test]
fn diverged_holes_each_holding_a_coarse_node() {
    // a rigid | flexible boundary with four discs of NaN (diverged runs), one across it
    let sizes = [65, 65];
    let holes = [[16.5, 15.0], [47.0, 40.8], [25.2, 48.9], [30.0, 33.5]];
    let truth = dense(&sizes, |x| {
        if holes.iter().any(|h| dist(x, h) < 2.2) {
            return (f64::NAN, f64::NAN);
        }
        let g = 0.7 * x[0] - 0.5 * x[1] - 4.0;
        (g, g)
    });
    assert!(truth.iter().filter(|o| o.label == Label::Diverged).count() > 40);
    let refined = refine(&sizes, settings(8), &truth);
    assert_dense_answer("NaN holes", &sizes, &truth, &refined);
}

#[test]
fn one_axis_with_a_narrow_bump() {
    // flexible on (37.4, 121.7), and a flexible bump 2.4 wide around 145.8 that the coarse
    // node 144 misses by 0.6; 200 nodes, so the last coarse cell is short (192..199)
    let sizes = [200];
    let truth = dense(&sizes, |x| {
        let t = x[0];
        let g = (t - 37.4).min(121.7 - t).max(1.2 - (t - 145.8).abs());
        (g, g)
    });
    assert_eq!(truth[145].label, Label::Flexible);
    assert_eq!(truth[144].label, Label::Rigid);
    let refined = refine(&sizes, settings(16), &truth);
    let n = assert_dense_answer("one axis", &sizes, &truth, &refined);
    assert!(n < 60, "{n}");
}

#[test]
fn four_axes_smoke() {
    let sizes = [9, 9, 9, 9];
    let truth = dense(&sizes, |x| {
        let g1 = x[0] + 0.5 * x[1] - 0.3 * x[2] + 0.2 * x[3] - 5.3;
        let g2 = dist(x, &[5.0, 4.0, 3.5, 4.5]) - 3.1;
        (g1, g2)
    });
    let refined = refine(&sizes, settings(4), &truth);
    let n = assert_dense_answer("four axes", &sizes, &truth, &refined);
    assert!(n < truth.len());
}

#[test]
fn the_order_of_reports_and_an_interruption_change_no_batch() {
    let sizes = [65, 65];
    let truth = dense(&sizes, triple);
    let (a, batches_a) = refine_in_order(&sizes, settings(8), &truth, &[], |n| (0..n).collect());
    let (b, batches_b) =
        refine_in_order(&sizes, settings(8), &truth, &[], |n| (0..n).rev().collect());
    // shuffled by a multiplicative hash
    let (c, batches_c) = refine_in_order(&sizes, settings(8), &truth, &[], |n| {
        let mut v: Vec<usize> = (0..n).collect();
        v.sort_by_key(|&k| (k as u64).wrapping_mul(2654435761) % (1 << 32));
        v
    });
    assert_eq!(batches_a, batches_b);
    assert_eq!(batches_a, batches_c);
    assert_eq!(a, b);
    assert_eq!(a, c);
    assert!(batches_a.len() >= 4);
    // interrupted in the middle of round 2: what was reported is a study's results on disk
    let mut done = std::collections::BTreeMap::new();
    for round in &batches_a[..2] {
        for &n in round {
            done.insert(n, truth[n]);
        }
    }
    let mut reported = 0;
    for &n in batches_a[2].iter().step_by(3) {
        done.insert(n, truth[n]);
        reported += 1;
    }
    let mut r = Refinement::replay(&sizes, settings(8), &[], |n| done.get(&n).copied()).unwrap();
    assert_eq!(r.round(), 2);
    assert_eq!(r.batch(), &batches_a[2][..]);
    let missing = r.missing();
    assert_eq!(missing.len(), batches_a[2].len() - reported);
    for n in missing {
        r.report(n, truth[n]).unwrap();
    }
    let mut rest = vec![];
    while r.advance().unwrap() {
        rest.push(r.batch().to_vec());
        for n in r.batch().to_vec() {
            r.report(n, truth[n]).unwrap();
        }
    }
    assert_eq!(rest, batches_a[3..]);
    assert_eq!(r.finish().unwrap(), a);
    // interrupted between rounds: every node of rounds 0..3 known, none of round 3
    let known: std::collections::BTreeMap<usize, Outcome> = batches_a[..3]
        .iter()
        .flatten()
        .map(|&n| (n, truth[n]))
        .collect();
    let r = Refinement::replay(&sizes, settings(8), &[], |n| known.get(&n).copied()).unwrap();
    assert_eq!(r.round(), 3);
    assert_eq!(r.missing(), batches_a[3]);
    // and with everything known it finishes without asking
    let all = Refinement::replay(&sizes, settings(8), &[], |n| Some(truth[n])).unwrap();
    assert!(all.is_finished());
    assert_eq!(all.finish().unwrap(), a);
    // with impossible points given, a replay asks for the same as the first run
    let impossible: Vec<bool> = (0..truth.len()).map(|i| i % 65 + i / 65 < 20).collect();
    let (first, batches) = refine_in_order(&sizes, settings(8), &truth, &impossible, |n| {
        (0..n).collect()
    });
    let known: std::collections::BTreeMap<usize, Outcome> = batches[..2]
        .iter()
        .flatten()
        .map(|&n| (n, truth[n]))
        .collect();
    let mut r =
        Refinement::replay(&sizes, settings(8), &impossible, |n| known.get(&n).copied()).unwrap();
    assert_eq!(r.batch(), &batches[2][..]);
    let mut k = 2;
    loop {
        for n in r.batch().to_vec() {
            r.report(n, truth[n]).unwrap();
        }
        if !r.advance().unwrap() {
            break;
        }
        k += 1;
        assert_eq!(r.batch(), &batches[k][..]);
    }
    assert_eq!(r.finish().unwrap(), first);
}

#[test]
fn the_lattice_numbers_nodes_as_the_grid_numbers_points() {
    // a three-axis product grid of the paper arm: point p's axis indices are node p's coordinates
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    let body = &paper[..paper.find("\n[grid]").unwrap()];
    let text = format!(
        "{body}\n[grid]\n\"trajectory.vm\" = [3.0, 3.5, 4.0, 4.5]\n\
         \"arm.links.*.E\" = [2.0e11, 2.0e12, 2.0e13]\n\"arm.payload_ratio\" = [0.0, 0.5]\n"
    );
    let plan = Plan::from_toml_str(&text, "three.toml", Path::new("sweeps"), &[]).unwrap();
    let sizes: Vec<usize> = plan.grid.axes.iter().map(|a| a.values.len()).collect();
    assert_eq!(sizes, [4, 3, 2]);
    let lattice = Lattice::new(&sizes).unwrap();
    assert_eq!(lattice.len(), plan.n_points());
    for p in 0..plan.n_points() {
        assert_eq!(lattice.coords(p), plan.coords(p));
        assert_eq!(lattice.index(&plan.coords(p)), p);
    }
}

#[test]
fn the_coarse_lattice_takes_every_stride_th_index_and_the_last() {
    let r = Refinement::new(&[11, 3], settings(4)).unwrap();
    // x in {0, 4, 8, 10}, y in {0, 2}: index 3 x + y
    let want: Vec<usize> = [0, 4, 8, 10]
        .iter()
        .flat_map(|x| [0, 2].map(|y| x * 3 + y))
        .collect();
    assert_eq!(r.batch(), &want[..]);
    // stride 1 is the dense run: one round, nothing inferred
    let truth = dense(&[7, 5], triple);
    let (dense_run, batches) =
        refine_in_order(&[7, 5], settings(1), &truth, &[], |n| (0..n).collect());
    assert_eq!(batches, vec![(0..35).collect::<Vec<_>>()]);
    assert!(dense_run.source.iter().all(|s| *s == Source::Simulated));
}

#[test]
fn a_driver_that_breaks_the_contract_is_told_what() {
    let bad =
        |sizes: &[usize], stride, margin| Refinement::new(sizes, Settings { stride, margin }).err();
    assert_eq!(bad(&[9, 9], 3, 0.25), Some(RefineError::Stride(3)));
    assert_eq!(bad(&[9, 9], 0, 0.25), Some(RefineError::Stride(0)));
    assert_eq!(bad(&[9, 9], 4, -1.0), Some(RefineError::Margin(-1.0)));
    assert!(matches!(
        bad(&[9, 9], 4, f64::NAN),
        Some(RefineError::Margin(_))
    ));
    assert_eq!(bad(&[2; 5], 4, 0.25), Some(RefineError::Axes(5)));
    assert_eq!(bad(&[], 4, 0.25), Some(RefineError::Axes(0)));
    assert_eq!(bad(&[9, 0], 4, 0.25), Some(RefineError::EmptyAxis(1)));
    let mut r = Refinement::new(&[9, 9], settings(4)).unwrap();
    let o = classified(1.0, 1.0);
    assert_eq!(
        r.report(1, o),
        Err(RefineError::NotRequested { node: 1, round: 0 })
    );
    r.report(0, o).unwrap();
    assert_eq!(r.report(0, o), Err(RefineError::Twice(0)));
    assert_eq!(
        r.advance(),
        Err(RefineError::Missing {
            round: 0,
            missing: 8
        })
    );
    assert_eq!(r.finish().err(), Some(RefineError::NotFinished(0)));
    let e = RefineError::Stride(3).to_string();
    assert!(e.contains("power of two") && e.contains('3'), "{e}");
}
