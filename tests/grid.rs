//! Grid expansion: ranges, lists, product and zip order, `*` paths, sampling, and the messages of
//! a bad `[grid]` table.

use std::path::Path;

use flexsweep::config::{from_table, ActuationMode, ConfigError, OneOrMany};
use flexsweep::output::table::value_label;
use flexsweep::sweep::grid::{apply_point, value_as_f64, Combine, Grid, GridError, SampleMethod};
use toml::{Table, Value};

/// The paper's case study: two links, two joints (and its own `[grid]`).
const PAPER: &str = include_str!("../sweeps/paper.toml");

/// The scenario of `sweeps/paper.toml` without its `[grid]`.
fn scenario() -> Table {
    let mut doc: Table = PAPER.parse().expect("paper.toml parses");
    doc.remove("grid");
    doc
}

/// The scenario with `grid` (TOML text holding a `[grid]` table) as its `[grid]`.
fn paper_with(grid: &str) -> Table {
    let mut doc = scenario();
    let extra: Table = grid
        .parse()
        .unwrap_or_else(|e| panic!("test TOML parses: {e}\n{grid}"));
    doc.extend(extra);
    doc
}

fn try_grid(grid: &str) -> Result<Grid, GridError> {
    let doc = paper_with(grid);
    let table = match doc.get("grid") {
        Some(Value::Table(t)) => t.clone(),
        _ => Table::new(),
    };
    Grid::from_table(&table, &doc)
}

fn grid(grid: &str) -> Grid {
    try_grid(grid).unwrap_or_else(|e| panic!("grid should read: {e}\n{grid}"))
}

fn error(grid: &str) -> String {
    match try_grid(grid) {
        Ok(g) => panic!("grid should be refused, got {g:?}"),
        Err(e) => e.to_string(),
    }
}

fn floats(values: &[Value]) -> Vec<f64> {
    values
        .iter()
        .map(|v| match v {
            Value::Float(f) => *f,
            other => panic!("expected a float, found {other:?}"),
        })
        .collect()
}

fn assert_contains(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(
            message.contains(part),
            "message should contain {part:?}:\n{message}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Ranges and lists
// ---------------------------------------------------------------------------------------------

#[test]
fn linear_range_has_exact_ends_and_even_spacing() {
    // Dyadic spacing: every value is exact.
    let g = grid("[grid]\ntrajectory.vm = { from = 1.0, to = 3.0, steps = 5 }");
    assert_eq!(g.axes.len(), 1);
    assert_eq!(floats(&g.axes[0].values), vec![1.0, 1.5, 2.0, 2.5, 3.0]);

    // Non-dyadic: the ends are exactly what was written, the spacing (0.7 - 0.1) / 6 = 0.1.
    let g = grid("[grid]\ntrajectory.vm = { from = 0.1, to = 0.7, steps = 7 }");
    let v = floats(&g.axes[0].values);
    assert_eq!(v.len(), 7);
    assert_eq!(v[0], 0.1);
    assert_eq!(v[6], 0.7);
    for (i, pair) in v.windows(2).enumerate() {
        assert!(
            (pair[1] - pair[0] - 0.1).abs() < 1e-15,
            "step {i}: {} -> {}",
            pair[0],
            pair[1]
        );
    }
    for (i, x) in v.iter().enumerate() {
        assert!((x - 0.1 * (i as f64 + 1.0)).abs() < 1e-15, "value {i}: {x}");
    }

    // A descending range, integer ends: floats all the same.
    let g = grid("[grid]\ntrajectory.vm = { from = 4, to = 2, steps = 3 }");
    assert_eq!(
        g.axes[0].values,
        vec![Value::Float(4.0), Value::Float(3.0), Value::Float(2.0)]
    );
}

#[test]
fn one_step_gives_from() {
    let g = grid("[grid]\ntrajectory.vm = { from = 2, to = 9.0, steps = 1 }");
    assert_eq!(g.axes[0].values, vec![Value::Float(2.0)]);
    let g = grid("[grid]\ntrajectory.vm = { from = 2.5, to = 9.0, steps = 1, log = true }");
    assert_eq!(g.axes[0].values, vec![Value::Float(2.5)]);
}

#[test]
fn log_range_has_a_constant_ratio() {
    let g = grid("[grid]\n\"arm.links.1.E\" = { from = 1e9, to = 1e12, steps = 7, log = true }");
    let v = floats(&g.axes[0].values);
    assert_eq!(v.len(), 7);
    assert_eq!(v[0], 1e9);
    assert_eq!(v[6], 1e12);
    // (1e12 / 1e9)^(1/6) = sqrt(10).
    let ratio = 10f64.sqrt();
    for (i, pair) in v.windows(2).enumerate() {
        let r = pair[1] / pair[0];
        assert!(
            ((r - ratio) / ratio).abs() < 1e-12,
            "ratio {i}: {r} vs {ratio}"
        );
    }
    let range = g.axes[0].range.expect("a range axis keeps its range");
    assert!(range.log);
    assert_eq!((range.from, range.to, range.steps), (1e9, 1e12, Some(7)));
}

#[test]
fn list_values_keep_their_type() {
    let g = grid(
        "[grid]\narm.links.0.elements = [1, 2, 4]\nactuation.mode = [\"open_loop\", \"prescribed\"]\narm.foreshortening = [true, false]",
    );
    let by_name = |name: &str| {
        g.axes
            .iter()
            .find(|a| a.name == name)
            .unwrap_or_else(|| panic!("axis {name}"))
    };
    assert_eq!(
        by_name("elements").values,
        vec![Value::Integer(1), Value::Integer(2), Value::Integer(4)]
    );
    assert_eq!(
        by_name("mode").values,
        vec![
            Value::String("open_loop".into()),
            Value::String("prescribed".into())
        ]
    );
    assert_eq!(
        by_name("foreshortening").values,
        vec![Value::Boolean(true), Value::Boolean(false)]
    );
    assert!(by_name("mode").range.is_none());
    // A table with `values` and a name reads like the bare list.
    let g = grid("[grid]\ntrajectory.vm = { values = [3, 4.5], name = \"speed\" }");
    assert_eq!(g.names(), vec!["speed"]);
    assert_eq!(g.axes[0].values, vec![Value::Integer(3), Value::Float(4.5)]);
}

#[test]
fn the_paper_study_grid_reads() {
    // Whatever `sweeps/paper.toml` sweeps, its own grid must read against its own scenario.
    let doc: Table = PAPER.parse().expect("paper.toml parses");
    let table = doc["grid"].as_table().expect("paper.toml has a [grid]");
    let g = Grid::from_table(table, &doc).unwrap_or_else(|e| panic!("{e}"));
    assert!(!g.is_empty());
    for i in 0..g.len() {
        let overrides = g.overrides(i, &doc);
        let point = apply_point(&doc, &overrides).expect("overrides apply");
        from_table(point, Path::new("sweeps")).unwrap_or_else(|e| panic!("point {i}: {e}"));
    }
}

// ---------------------------------------------------------------------------------------------
// Combining
// ---------------------------------------------------------------------------------------------

#[test]
fn product_is_row_major_with_the_last_axis_fastest() {
    // Axes keep the file's order (a, b, c), so `c`, written last, varies fastest.
    let g = grid(
        "[grid]\na.x = [1, 2]\nb.y = { from = 10, to = 30, steps = 3 }\nc.z = [100, 200, 300, 400]",
    );
    assert_eq!(g.paths(), vec!["a.x", "b.y", "c.z"]);
    assert_eq!(g.names(), vec!["x", "y", "z"]);
    assert_eq!(g.combine, Combine::Product);
    assert_eq!(g.len(), 2 * 3 * 4);
    assert!(!g.is_empty());
    let mut index = 0;
    for x in [1i64, 2] {
        for y in [10.0, 20.0, 30.0] {
            for z in [100i64, 200, 300, 400] {
                assert_eq!(
                    g.point(index),
                    vec![Value::Integer(x), Value::Float(y), Value::Integer(z)],
                    "point {index}"
                );
                index += 1;
            }
        }
    }
    assert_eq!(g.points().count(), 24);
}

#[test]
#[should_panic(expected = "out of range")]
fn a_point_past_the_end_panics() {
    let g = grid("[grid]\ntrajectory.vm = [1, 2]");
    let _ = g.point(2);
}

#[test]
fn zip_pairs_the_ith_values() {
    let g = grid(
        "[grid]\ncombine = \"zip\"\ntrajectory.vm = [3.0, 4.0, 5.0]\ntrajectory.t_f = { from = 0.5, to = 0.7, steps = 3 }",
    );
    assert_eq!(g.combine, Combine::Zip);
    assert_eq!(g.len(), 3);
    // File order: trajectory.vm, then trajectory.t_f.
    assert_eq!(g.names(), vec!["vm", "t_f"]);
    let t_f = [0.5, 0.6, 0.7];
    for (i, vm) in [3.0, 4.0, 5.0].iter().enumerate() {
        let p = g.point(i);
        assert!((value_as_f64(&p[1]).unwrap() - t_f[i]).abs() < 1e-15);
        assert_eq!(p[0], Value::Float(*vm));
    }
}

#[test]
fn zip_of_unequal_lengths_names_both_axes() {
    let message = error(
        "[grid]\ncombine = \"zip\"\ntrajectory.vm = [3.0, 4.0, 5.0]\n\"arm.links.*.E\" = [1e10, 2e11]",
    );
    assert_contains(
        &message,
        &[
            "zip",
            "`trajectory.vm` has 3 values",
            "`arm.links.*.E` has 2 values",
        ],
    );
}

// ---------------------------------------------------------------------------------------------
// Paths
// ---------------------------------------------------------------------------------------------

#[test]
fn star_expands_to_every_link() {
    let g = grid("[grid]\n\"arm.links.*.E\" = [1e10, 2e11]");
    assert_eq!(g.names(), vec!["E"]);
    assert_eq!(g.len(), 2);
    let doc = scenario();
    assert_eq!(
        g.overrides(1, &doc),
        vec![
            ("arm.links.0.E".to_string(), Value::Float(2e11)),
            ("arm.links.1.E".to_string(), Value::Float(2e11)),
        ]
    );
    // A doc with one link gives one override: `*` follows the document it is given.
    let mut one_link = doc.clone();
    let links = one_link["arm"]["links"].as_array().unwrap()[..1].to_vec();
    one_link["arm"]
        .as_table_mut()
        .unwrap()
        .insert("links".into(), Value::Array(links));
    assert_eq!(
        g.overrides(0, &one_link),
        vec![("arm.links.0.E".to_string(), Value::Float(1e10))]
    );
}

#[test]
fn nested_tables_and_quoted_keys_give_the_same_grid() {
    let quoted = grid(
        "[grid]\n\"trajectory.vm\" = [1, 2]\n\"arm.joints.*.kf\" = { from = 0.0, to = 1.0, steps = 3, name = \"kf\" }",
    );
    let dotted = grid(
        "[grid]\ntrajectory.vm = [1, 2]\narm.joints.\"*\".kf = { from = 0.0, to = 1.0, steps = 3, name = \"kf\" }",
    );
    let tables = grid(
        "[grid.trajectory]\nvm = [1, 2]\n[grid.arm.joints.\"*\"]\nkf = { from = 0.0, to = 1.0, steps = 3, name = \"kf\" }",
    );
    assert_eq!(quoted, dotted);
    assert_eq!(quoted, tables);
    assert_eq!(quoted.paths(), vec!["trajectory.vm", "arm.joints.*.kf"]);
    assert_eq!(quoted.len(), 6);
}

#[test]
fn axis_names_are_the_last_key() {
    let g = grid("[grid]\n\"trajectory.q_end.1\" = [1.0, 1.5]\n\"arm.links.1.E\" = [1e10]");
    assert_eq!(g.names(), vec!["q_end.1", "E"]);
}

// ---------------------------------------------------------------------------------------------
// Sampling
// ---------------------------------------------------------------------------------------------

/// The stratum of each draw, `floor(fraction * n)`, with the fraction taken in log space for a
/// log axis.
fn strata(values: &[f64], from: f64, to: f64, log: bool, n: usize) -> Vec<usize> {
    let mut s: Vec<usize> = values
        .iter()
        .map(|&v| {
            let fraction = if log {
                (v / from).ln() / (to / from).ln()
            } else {
                (v - from) / (to - from)
            };
            (fraction * n as f64).floor() as usize
        })
        .collect();
    s.sort_unstable();
    s
}

const LHS: &str = "\"arm.links.1.E\" = { from = 1e9, to = 1e12, log = true, steps = 4 }\ntrajectory.vm = { from = 3.0, to = 5.0 }";

#[test]
fn latin_hypercube_puts_one_draw_in_each_stratum() {
    let n = 50;
    let g = grid(&format!(
        "[grid]\nsample = {{ n = {n}, seed = 7, method = \"lhs\" }}\n{LHS}"
    ));
    assert_eq!(
        g.combine,
        Combine::Sample {
            n,
            seed: 7,
            method: SampleMethod::Lhs
        }
    );
    assert_eq!(g.len(), n);
    assert_eq!(g.names(), vec!["E", "vm"]);
    let all: Vec<usize> = (0..n).collect();
    let e = floats(&g.axes[0].values);
    let vm = floats(&g.axes[1].values);
    assert_eq!(strata(&e, 1e9, 1e12, true, n), all);
    assert_eq!(strata(&vm, 3.0, 5.0, false, n), all);
    // Point i takes the i-th draw of each axis.
    assert_eq!(g.point(3), vec![Value::Float(e[3]), Value::Float(vm[3])]);
    // The pairing is random, not sorted: the axes' orders differ.
    let rank = |v: &[f64]| {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        idx
    };
    assert_ne!(rank(&e), rank(&vm));
}

#[test]
fn sampling_is_reproducible_for_a_seed() {
    let with_seed = |seed: u64, method: &str| {
        grid(&format!(
            "[grid]\nsample = {{ n = 20, seed = {seed}, method = \"{method}\" }}\n{LHS}"
        ))
    };
    for method in ["lhs", "uniform"] {
        assert_eq!(with_seed(3, method), with_seed(3, method), "{method}");
        assert_ne!(
            with_seed(3, method).axes[1].values,
            with_seed(4, method).axes[1].values,
            "{method}"
        );
    }
    // Defaults: seed 0, method lhs.
    let default = grid(&format!("[grid]\nsample = {{ n = 20 }}\n{LHS}"));
    assert_eq!(default, with_seed(0, "lhs"));
}

#[test]
fn uniform_draws_fall_in_range() {
    let n = 4000;
    let g = grid(&format!(
        "[grid]\nsample = {{ n = {n}, seed = 11, method = \"uniform\" }}\n{LHS}"
    ));
    let e = floats(&g.axes[0].values);
    let vm = floats(&g.axes[1].values);
    assert!(vm.iter().all(|v| (3.0..=5.0).contains(v)));
    assert!(e.iter().all(|v| (1e9..=1e12).contains(v)));
    // Mean of U(3, 5) is 4 with standard error 2 / sqrt(12 n); allow 5 of them.
    let mean = vm.iter().sum::<f64>() / n as f64;
    let se = 2.0 / (12.0 * n as f64).sqrt();
    assert!((mean - 4.0).abs() < 5.0 * se, "mean {mean}");
    // Log-uniform: log10(E) is U(9, 12), mean 10.5, standard error 3 / sqrt(12 n).
    let log_mean = e.iter().map(|v| v.log10()).sum::<f64>() / n as f64;
    let se = 3.0 / (12.0 * n as f64).sqrt();
    assert!((log_mean - 10.5).abs() < 5.0 * se, "log mean {log_mean}");
    // Uniform points are drawn point by point: a larger n extends a smaller one.
    let small = grid(&format!(
        "[grid]\nsample = {{ n = 10, seed = 11, method = \"uniform\" }}\n{LHS}"
    ));
    for i in 0..10 {
        assert_eq!(small.point(i), g.point(i), "point {i}");
    }
}

// ---------------------------------------------------------------------------------------------
// Applying a point
// ---------------------------------------------------------------------------------------------

#[test]
fn applying_a_point_changes_the_config() {
    let text = "[grid]\ntrajectory.vm = [3.4558, 4.0841]\n\"arm.links.*.E\" = [1e11]\nactuation.mode = [\"open_loop\", \"prescribed\"]";
    let g = grid(text);
    let doc = paper_with(text);
    let base = from_table(doc.clone(), Path::new("sweeps")).expect("paper.toml is valid");
    assert_eq!(base.trajectory.vm, Some(OneOrMany::One(4.7124)));

    // Axes in file order: trajectory.vm, arm.links.*.E, actuation.mode.
    assert_eq!(g.names(), vec!["vm", "E", "mode"]);
    // Last point: 4.0841, 1e11, prescribed.
    let last = g.len() - 1;
    let overrides = g.overrides(last, &doc);
    let config = from_table(apply_point(&doc, &overrides).unwrap(), Path::new("sweeps"))
        .expect("the point is a valid scenario");
    assert_eq!(config.trajectory.vm, Some(OneOrMany::One(4.0841)));
    assert_eq!(config.actuation.mode, ActuationMode::Prescribed);
    assert_eq!(config.arm.links.len(), 2);
    for link in &config.arm.links {
        assert_eq!(link.e_modulus, 1e11);
    }
    // Everything else is untouched.
    assert_eq!(config.arm.joints, base.arm.joints);
    assert_eq!(config.trajectory.t_f, base.trajectory.t_f);
    // The document itself is not changed.
    assert_eq!(doc["trajectory"]["vm"], Value::Float(4.7124));
}

#[test]
fn a_star_the_document_cannot_expand_fails_when_applied() {
    let g = grid("[grid]\n\"arm.links.*.E\" = [1e10]");
    let mut no_links = scenario();
    no_links["arm"].as_table_mut().unwrap().remove("links");
    let overrides = g.overrides(0, &no_links);
    assert_eq!(
        overrides,
        vec![("arm.links.*.E".to_string(), Value::Float(1e10))]
    );
    // Without `links`, set_value creates a table and the config refuses it.
    let err = apply_point(&no_links, &overrides)
        .map_err(|e| e.to_string())
        .and_then(|doc| from_table(doc, Path::new(".")).map_err(|e| e.to_string()))
        .unwrap_err();
    assert!(err.contains("links"), "{err}");
    // An index past the end is set_value's error.
    let err = apply_point(
        &scenario(),
        &[("arm.links.5.E".to_string(), Value::Float(1.0))],
    )
    .unwrap_err();
    assert!(matches!(err, ConfigError::Set { .. }), "{err}");
    assert!(err.to_string().contains("past the end"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Labels
// ---------------------------------------------------------------------------------------------

#[test]
fn labels_round_trip_and_strings_are_bare() {
    for x in [3.4558, 2e11, 1e-5, 0.1 + 0.2, -0.0, 1.0] {
        let label = value_label(&Value::Float(x));
        assert_eq!(
            label.parse::<f64>().unwrap().to_bits(),
            x.to_bits(),
            "{label}"
        );
    }
    assert_eq!(value_label(&Value::Float(3.4558)), "3.4558");
    assert_eq!(value_label(&Value::Float(0.1 + 0.2)), "0.30000000000000004");
    assert_eq!(value_label(&Value::Integer(4)), "4");
    assert_eq!(value_label(&Value::String("open_loop".into())), "open_loop");
    assert_eq!(value_label(&Value::Boolean(true)), "true");
    assert_eq!(value_as_f64(&Value::Integer(3)), Some(3.0));
    assert_eq!(value_as_f64(&Value::Float(2.5)), Some(2.5));
    assert_eq!(value_as_f64(&Value::String("3".into())), None);
    assert_eq!(value_as_f64(&Value::Boolean(true)), None);
}

// ---------------------------------------------------------------------------------------------
// Messages
// ---------------------------------------------------------------------------------------------

#[test]
fn an_unknown_range_key_suggests_the_nearest() {
    let message = error("[grid]\ntrajectory.vm = { form = 1.0, to = 2.0, steps = 3 }");
    assert_contains(
        &message,
        &[
            "grid.trajectory.vm",
            "unknown key `form`",
            "did you mean `from`?",
        ],
    );
    // Even with every key misspelt, the table is read as an axis.
    let message = error("[grid]\ntrajectory.vm = { fron = 1.0, too = 2.0, stepz = 3 }");
    assert_contains(
        &message,
        &["grid.trajectory.vm", "unknown key `fron`", "`from`"],
    );
    let message = error("[grid]\ncombin = \"zip\"\ntrajectory.vm = [1]");
    assert_contains(
        &message,
        &["unknown key `combin`", "did you mean `combine`?"],
    );
    let message = error("[grid]\ncombine = \"zpi\"\ntrajectory.vm = [1]");
    assert_contains(&message, &["grid.combine", "`zpi`", "did you mean `zip`?"]);
    let message =
        error("[grid]\nsample = { n = 4, sead = 1 }\ntrajectory.vm = { from = 1, to = 2 }");
    assert_contains(
        &message,
        &["grid.sample", "unknown key `sead`", "did you mean `seed`?"],
    );
}

#[test]
fn steps_must_be_a_positive_integer() {
    let message = error("[grid]\ntrajectory.vm = { from = 1.0, to = 2.0, steps = 0 }");
    assert_contains(
        &message,
        &["grid.trajectory.vm: `steps` must be a positive integer, found 0"],
    );
    let message = error("[grid]\ntrajectory.vm = { from = 1.0, to = 2.0, steps = -3 }");
    assert_contains(
        &message,
        &["grid.trajectory.vm: `steps` must be a positive integer, found -3"],
    );
    let message = error("[grid]\ntrajectory.vm = { from = 1.0, to = 2.0, steps = 2.5 }");
    assert_contains(&message, &["`steps` must be a positive integer, found 2.5"]);
    let message = error("[grid]\ntrajectory.vm = { from = 1.0, to = 2.0 }");
    assert_contains(&message, &["grid.trajectory.vm", "`steps` is missing"]);
    let message = error("[grid]\ntrajectory.vm = { from = 1.0, to = 2.0, steps = 2000000 }");
    assert_contains(&message, &["`steps` may be at most 1000000"]);
}

#[test]
fn log_needs_positive_ends() {
    let message =
        error("[grid]\n\"arm.links.1.E\" = { from = 0.0, to = 1e12, steps = 4, log = true }");
    assert_contains(
        &message,
        &[
            "grid.arm.links.1.E",
            "`log = true`",
            "must be > 0",
            "from = 0",
        ],
    );
    let message =
        error("[grid]\n\"arm.links.1.E\" = { from = 1e9, to = -1, steps = 4, log = true }");
    assert_contains(&message, &["must be > 0", "to = -1"]);
}

#[test]
fn empty_grids_and_axes_are_refused() {
    assert_eq!(
        error("[grid]\ntrajectory.vm = []"),
        "grid axis `trajectory.vm` has no values; give at least one"
    );
    assert_contains(
        &error("[grid]\ntrajectory.vm = { values = [], name = \"v\" }"),
        &["grid axis `trajectory.vm` has no values"],
    );
    assert_contains(&error("[grid]"), &["the [grid] table has no axes"]);
    assert_contains(
        &error("[grid]\ncombine = \"zip\""),
        &["the [grid] table has no axes"],
    );
}

#[test]
fn duplicate_names_ask_for_a_name() {
    let message = error("[grid]\n\"arm.links.0.E\" = [1e10]\n\"arm.links.1.E\" = [2e11]");
    assert_contains(
        &message,
        &[
            "`arm.links.0.E`",
            "`arm.links.1.E`",
            "both named `E`",
            "name = ",
        ],
    );
    // Naming one of them resolves it.
    let g = grid("[grid]\n\"arm.links.0.E\" = [1e10]\n\"arm.links.1.E\" = { values = [2e11], name = \"E2\" }");
    assert_eq!(g.names(), vec!["E", "E2"]);
}

#[test]
fn other_bad_tables_say_what_is_allowed() {
    // Two axes that set the same parameter.
    let message = error("[grid]\n\"arm.links.*.E\" = [1e10]\n\"arm.links.1.E\" = { values = [2e11], name = \"E1\" }");
    assert_contains(
        &message,
        &[
            "`arm.links.*.E`",
            "`arm.links.1.E`",
            "both set `arm.links.1.E`",
        ],
    );
    // The same path spelt twice.
    let message = error("[grid]\n\"trajectory.vm\" = [1]\ntrajectory.vm = [2]");
    assert_contains(&message, &["`trajectory.vm` is given twice"]);
    // `*` over something that is not an array.
    let message = error("[grid]\n\"trajectory.*.vm\" = [1]");
    assert_contains(
        &message,
        &[
            "grid.trajectory.*.vm",
            "`trajectory` is a table",
            "not an array",
        ],
    );
    let message = error("[grid]\n\"arm.links*.E\" = [1]");
    assert_contains(&message, &["`links*`", "whole key"]);
    // A scalar where an axis belongs.
    let message = error("[grid]\ntrajectory.vm = 3.0");
    assert_contains(
        &message,
        &["grid.trajectory.vm", "found 3.0", "a list `[..]`"],
    );
    // Lists of mixed kinds.
    let message = error("[grid]\nactuation.mode = [\"pd\", 1]");
    assert_contains(
        &message,
        &["grid.actuation.mode", "mix a string and a number"],
    );
    // Sampling needs ranges, and does not go with combine.
    let message = error("[grid]\nsample = { n = 4 }\ntrajectory.vm = [1, 2]");
    assert_contains(&message, &["grid.trajectory.vm", "with `sample`", "range"]);
    let message = error(
        "[grid]\ncombine = \"zip\"\nsample = { n = 4 }\ntrajectory.vm = { from = 1, to = 2 }",
    );
    assert_contains(&message, &["grid.combine", "not both"]);
    let message = error("[grid]\nsample = { n = 0 }\ntrajectory.vm = { from = 1, to = 2 }");
    assert_contains(
        &message,
        &["grid.sample: `n` must be a positive integer, found 0"],
    );
    let message =
        error("[grid]\nsample = { n = 4, method = \"lhc\" }\ntrajectory.vm = { from = 1, to = 2 }");
    assert_contains(&message, &["grid.sample.method", "did you mean `lhs`?"]);
    // `values` with range keys.
    let message = error("[grid]\ntrajectory.vm = { values = [1], steps = 3 }");
    assert_contains(&message, &["grid.trajectory.vm", "`values`", "`steps`"]);
}

#[test]
fn a_product_too_large_to_count_is_refused() {
    // 100_000^4 = 1e20 > usize::MAX on 64-bit targets.
    let axes: String = ["a.w", "a.x", "a.y", "a.z"]
        .iter()
        .map(|p| format!("\"{p}\" = {{ from = 0, to = 1, steps = 100000 }}\n"))
        .collect();
    let message = error(&format!("[grid]\n{axes}"));
    assert_contains(&message, &["overflows", "`a.w` has 100000 values"]);
}

/// `paper.toml` with its `[grid]` replaced by `grid` (TOML lines under a `[grid]` header), planned
/// as `study.toml`: the error, and the 1-based line of `needle` in the text.
fn plan_error(grid: &str, needle: &str) -> (String, usize) {
    use flexsweep::sweep::plan::Plan;
    let head = &PAPER[..PAPER.find("\n[grid]").expect("paper.toml has a [grid]")];
    let text = format!("{head}\n[grid]\n{grid}\n");
    let line = text
        .lines()
        .position(|l| l.contains(needle))
        .expect("needle in the text")
        + 1;
    match Plan::from_toml_str(&text, "study.toml", Path::new("."), &[]) {
        Ok(plan) => panic!(
            "grid should be refused, planned {} points\n{grid}",
            plan.n_points()
        ),
        Err(e) => (e.to_string(), line),
    }
}

#[test]
fn an_axis_that_names_no_parameter_is_refused_with_its_line_and_a_suggestion() {
    // Before, these planned, ran and wrote a folder of invalid rows with exit 0.
    let (message, line) = plan_error(
        "\"trajectory.vm\" = [3.4558]\n\"trajectory.vmax\" = [3.4, 4.0]",
        "vmax",
    );
    assert_contains(
        &message,
        &[
            &format!("study.toml, line {line}: grid.trajectory.vmax"),
            "no key `vmax` in `trajectory`",
            "did you mean `trajectory.vm`?",
        ],
    );
    assert!(!message.contains("--set"), "{message}");

    let (message, line) = plan_error("\"arm.links.5.E\" = [1e11, 2e11]", "links.5");
    assert_contains(
        &message,
        &[
            &format!("study.toml, line {line}: grid.arm.links.5.E"),
            "index 5 is past the end of `arm.links` (2 entries",
            "did you mean `arm.links.1.E`",
            "`arm.links.*.E`",
        ],
    );
    assert!(!message.contains("--set"), "{message}");

    // Through `*` and written as nested keys: the line of the key, the suggestion with `*`.
    let (message, line) = plan_error("arm.links.\"*\".Ee = [1e11]", "Ee");
    assert_contains(
        &message,
        &[
            &format!("study.toml, line {line}: grid.arm.links.*.Ee"),
            "did you mean `arm.links.*.E`?",
        ],
    );

    // A key below a scalar.
    let (message, _) = plan_error("\"trajectory.vm.0\" = [3.0]", "vm.0");
    assert_contains(&message, &["`trajectory.vm` is a number", "no `0`"]);
}

#[test]
fn grid_errors_carry_the_line_of_their_key() {
    let (message, line) = plan_error(
        "\"arm.g\" = [9.81]\ntrajectory.vm = { from = 3.0, to = 4.0 }",
        "from = 3.0",
    );
    assert_contains(
        &message,
        &[&format!(
            "study.toml, line {line}: grid.trajectory.vm: `steps` is missing"
        )],
    );
    let (message, line) = plan_error("\"trajectory.vm\" = [3.0]\ncombine = \"zpi\"", "zpi");
    assert_contains(
        &message,
        &[&format!("study.toml, line {line}: grid.combine"), "`zip`"],
    );
    // Inside an inline table.
    let (message, line) = plan_error(
        "\"trajectory.vm\" = { from = 3.0, to = 4.0 }\nsample = { n = 4, method = \"lhx\" }",
        "lhx",
    );
    assert_contains(
        &message,
        &[&format!("study.toml, line {line}: grid.sample.method")],
    );
}

#[test]
fn paths_the_file_leaves_to_their_default_are_parameters() {
    use flexsweep::sweep::plan::Plan;
    // Neither `modes` nor `yield_strength` is written in paper.toml; both are keys of the schema.
    let head = &PAPER[..PAPER.find("\n[grid]").unwrap()];
    let text = format!(
        "{head}\n[grid]\n\"arm.links.*.modes\" = [1, 2]\n\"arm.links.0.yield_strength\" = [2e8, 3e8]\n"
    );
    let plan = Plan::from_toml_str(&text, "study.toml", Path::new("."), &[]).unwrap();
    assert_eq!(plan.n_points(), 4);
    let cfg = plan.point_config(3).unwrap();
    assert_eq!(cfg.arm.links[1].modes, Some(2));
    assert_eq!(cfg.arm.links[0].yield_strength, Some(3e8));
}

// ---------------------------------------------------------------------------------------------
// Zip groups inside a product
// ---------------------------------------------------------------------------------------------

#[test]
fn a_zip_group_moves_its_axes_together_across_the_other_axes() {
    // t_f (3 values) x (width, thickness) zipped (2 pairs): 6 points, t_f slowest, the pair's
    // i-th values together; named by path and by name alike.
    for zip in [
        "zip = [[\"arm.links.0.section.width\", \"arm.links.0.section.thickness\"]]",
        "zip = [[\"width\", \"thickness\"]]",
        "combine = \"product\"\nzip = [[\"thickness\", \"arm.links.0.section.width\"]]",
    ] {
        let g = grid(&format!(
            "[grid]\n{zip}\n\"trajectory.t_f\" = [0.5, 0.6, 0.7]\n\
             \"arm.links.0.section.width\" = [0.04, 0.05]\n\
             \"arm.links.0.section.thickness\" = [0.003, 0.004]"
        ));
        assert_eq!(g.combine, Combine::Grouped, "{zip}");
        assert_eq!(g.names(), vec!["t_f", "width", "thickness"]);
        assert_eq!(g.dimensions(), &[vec![0], vec![1, 2]]);
        assert_eq!(g.len(), 6);
        let mut want = vec![];
        for t_f in [0.5, 0.6, 0.7] {
            for (w, h) in [(0.04, 0.003), (0.05, 0.004)] {
                want.push(vec![Value::Float(t_f), Value::Float(w), Value::Float(h)]);
            }
        }
        assert_eq!(g.points().collect::<Vec<_>>(), want, "{zip}");
    }
}

#[test]
fn a_zip_group_sits_where_its_first_axis_is() {
    // Axes a, b, c with a and c zipped: the group (a, c) is the first dimension, b the second
    // and fastest; the axis columns stay a, b, c.
    let g = grid(
        "[grid]\nzip = [[\"c.z\", \"a.x\"]]\na.x = [1, 2]\nb.y = [10, 20, 30]\nc.z = [100, 200]",
    );
    assert_eq!(g.dimensions(), &[vec![0, 2], vec![1]]);
    let points: Vec<Vec<i64>> = g
        .points()
        .map(|p| p.iter().map(|v| v.as_integer().unwrap()).collect())
        .collect();
    assert_eq!(
        points,
        vec![
            vec![1, 10, 100],
            vec![1, 20, 100],
            vec![1, 30, 100],
            vec![2, 10, 200],
            vec![2, 20, 200],
            vec![2, 30, 200],
        ]
    );
    // Two groups and a lone axis: 2 x 3 x 2 points, the lone axis in its place.
    let g = grid(
        "[grid]\nzip = [[\"a.x\", \"b.y\"], [\"c.z\", \"d.w\"]]\na.x = [1, 2]\nb.y = [3, 4]\n\
         e.v = [5, 6, 7]\nc.z = [8, 9]\nd.w = [10, 11]",
    );
    assert_eq!(g.dimensions(), &[vec![0, 1], vec![2], vec![3, 4]]);
    assert_eq!(g.len(), 12);
    let p = g.point(9); // (1, 1, 1) in (2, 3, 2): a = 2, e = 6, c = 9
    let ints: Vec<i64> = p.iter().map(|v| v.as_integer().unwrap()).collect();
    assert_eq!(ints, vec![2, 4, 6, 9, 11]);
    // `zip = []` is a plain product, and the old meanings stay.
    let g = grid("[grid]\nzip = []\na.x = [1, 2]\nb.y = [3, 4]");
    assert_eq!((g.combine, g.len()), (Combine::Product, 4));
    let g = grid("[grid]\na.x = [1, 2]\nb.y = [3, 4]");
    assert_eq!(g.dimensions(), &[vec![0], vec![1]]);
    let g = grid("[grid]\ncombine = \"zip\"\na.x = [1, 2]\nb.y = [3, 4]");
    assert_eq!(g.dimensions(), &[vec![0, 1]]);
}

#[test]
fn bad_zip_groups_say_what_is_wrong() {
    let axes = "a.x = [1, 2]\nb.y = [3, 4, 5]\nc.z = [6, 7]";
    let cases = [
        (
            "zip = [[\"a.x\", \"b.y\"]]",
            "grid.zip: group 1 zips axes of equal length, but `a.x` has 2 values, `b.y` has 3 \
             values; give them equal lengths",
        ),
        (
            "zip = [[\"a.x\", \"zz\"]]",
            "grid.zip: group 1: `zz` is not an axis of the grid; did you mean `z`? axes (path \
             and name): `a.x` (x), `b.y` (y), `c.z` (z)",
        ),
        (
            "zip = [[\"a.x\", \"qq\"]]",
            "grid.zip: group 1: `qq` is not an axis of the grid; axes (path and name): `a.x` \
             (x), `b.y` (y), `c.z` (z)",
        ),
        ("zip = [[\"a.x\", \"c.zz\"]]", "did you mean `c.z`?"),
        (
            "zip = [[\"a.x\", \"c.z\"], [\"z\", \"b.y\"]]",
            "grid.zip: `z` is in groups 1 and 2; an axis is zipped in one group",
        ),
        (
            "zip = [[\"a.x\", \"x\"]]",
            "grid.zip: group 1: `x` is listed twice",
        ),
        (
            "zip = [[\"a.x\"]]",
            "grid.zip: group 1 lists 1 axis; a group zips two or more axes",
        ),
        (
            "zip = [\"a.x\", \"c.z\"]",
            "group 1 must be a list of axis names or paths",
        ),
        ("zip = \"a.x\"", "grid.zip: must be a list of groups"),
        (
            "combine = \"zip\"\nzip = [[\"a.x\", \"c.z\"]]",
            "grid.zip: give `combine = \"zip\"` (every axis together) or `zip` groups, not both",
        ),
        (
            "sample = { n = 4 }\nzip = [[\"a.x\", \"c.z\"]]",
            "grid.zip: give `sample` or `zip`, not both",
        ),
        (
            "zpi = [[\"a.x\", \"c.z\"]]",
            "grid: unknown key `zpi`; did you mean `zip`?",
        ),
    ];
    for (zip, want) in cases {
        let message = error(&format!("[grid]\n{zip}\n{axes}"));
        assert_contains(&message, &[want]);
    }
}

#[test]
fn zip_group_errors_carry_the_line_of_zip() {
    let (message, line) = plan_error(
        "\"trajectory.vm\" = [3.4558, 4.0]\n\"arm.g\" = [9.81]\nzip = [[\"vm\", \"g\"]]",
        "[[\"vm\", \"g\"]]",
    );
    assert_contains(
        &message,
        &[&format!(
            "study.toml, line {line}: grid.zip: group 1 zips axes of equal length"
        )],
    );
}

// ---------------------------------------------------------------------------------------------
// Section dimensions and the payload mass as axes; `--set` on the grid
// ---------------------------------------------------------------------------------------------

/// `paper.toml` with both links given by a rectangle section (its 40 mm x 3 mm strip) instead
/// of `I` and `area`, and `grid` (lines under `[grid]`) as its grid.
fn section_study(grid: &str) -> String {
    let head = &PAPER[..PAPER.find("\n[grid]").unwrap()];
    let mut text = String::new();
    for line in head.lines() {
        let line = if line.starts_with("I = ") {
            "section = { shape = \"rectangle\", width = 0.04, thickness = 0.003 }"
        } else if line.starts_with("area = ") {
            continue;
        } else {
            line
        };
        text += line;
        text += "\n";
    }
    format!("{text}\n[grid]\n{grid}\n")
}

fn plan(text: &str, sets: &[(&str, &str)]) -> Result<flexsweep::sweep::plan::Plan, String> {
    let sets: Vec<(String, String)> = sets
        .iter()
        .map(|(p, v)| (p.to_string(), v.to_string()))
        .collect();
    flexsweep::sweep::plan::Plan::from_toml_str(text, "study.toml", Path::new("."), &sets)
        .map_err(|e| e.to_string())
}

#[test]
fn a_section_dimension_is_an_ordinary_axis() {
    // Link 1's thickness, crossed with t_f: each point's I and area are the strip's.
    let text = section_study(
        "\"trajectory.t_f\" = [0.6, 0.8]\n\"arm.links.0.section.thickness\" = [0.002, 0.003, 0.004]",
    );
    let p = plan(&text, &[]).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(p.axis_names(), vec!["t_f", "thickness"]);
    assert_eq!(p.n_points(), 6);
    for point in 0..6 {
        let cfg = p.point_config(point).unwrap();
        let h = [0.002, 0.003, 0.004][point % 3];
        let l0 = &cfg.arm.links[0];
        assert!((l0.resolved_i() - 0.04 * h * h * h / 12.0).abs() <= 1e-15 * l0.resolved_i());
        assert!((l0.resolved_area() - 0.04 * h).abs() <= 1e-15 * l0.resolved_area());
        assert_eq!(l0.resolved_outer_fibre(), Some(h / 2.0));
        // Link 2 keeps the file's strip.
        assert_eq!(
            cfg.arm.links[1].section.as_ref().unwrap().thickness,
            Some(0.003)
        );
    }
    // `*`: both links' thickness together; zipped with their width, crossed with t_f.
    let text = section_study(
        "zip = [[\"width\", \"thickness\"]]\n\"trajectory.t_f\" = [0.6, 0.8]\n\
         \"arm.links.*.section.width\" = [0.03, 0.05]\n\
         \"arm.links.*.section.thickness\" = [0.002, 0.004]",
    );
    let p = plan(&text, &[]).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(p.n_points(), 4);
    let cfg = p.point_config(3).unwrap(); // t_f = 0.8, (0.05, 0.004)
    for link in &cfg.arm.links {
        assert_eq!(
            (link.resolved_i(), link.resolved_area()),
            (0.05 * 0.004f64.powi(3) / 12.0, 0.05 * 0.004)
        );
    }
    // A file whose link has `I` and an axis for a section dimension: the schema says why.
    let head = &PAPER[..PAPER.find("\n[grid]").unwrap()];
    let text = format!("{head}\n[grid]\n\"arm.links.0.section.thickness\" = [0.002, 0.003]\n");
    assert!(plan(&text, &[])
        .unwrap_err()
        .contains("missing field `shape`"));
    // An axis of `I` beside a link with a section: refused before anything runs, both named.
    let text = section_study("\"arm.links.0.I\" = [1e-10, 2e-10]");
    let message = plan(&text, &[]).unwrap_err();
    assert_contains(
        &message,
        &[
            "grid.arm.links.0.I",
            "arm.links[0].section and arm.links[0].I",
            "are both given",
        ],
    );
}

#[test]
fn the_payload_mass_is_an_axis() {
    let head = &PAPER[..PAPER.find("\n[grid]").unwrap()];
    let no_ratio = head.replace("payload_ratio = 0.0", "");
    let p = plan(
        &format!("{no_ratio}\n[grid]\n\"arm.payload_mass\" = [0.0, 0.25, 0.5]\n"),
        &[],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    for (point, kg) in [0.0, 0.25, 0.5].into_iter().enumerate() {
        let scenario =
            flexsweep::simulate::Scenario::from_config(&p.point_config(point).unwrap()).unwrap();
        assert_eq!(scenario.arm.payload_mass, kg);
    }
    // Beside `payload_ratio` in the file: refused at planning, naming both.
    let message = plan(
        &format!("{head}\n[grid]\n\"arm.payload_mass\" = [0.25, 0.5]\n"),
        &[],
    )
    .unwrap_err();
    assert_contains(
        &message,
        &[
            "grid.arm.payload_mass",
            "arm.payload_mass and arm.payload_ratio",
        ],
    );
}

#[test]
fn a_grid_error_from_the_command_line_names_the_set_not_a_line() {
    let move_time = include_str!("../sweeps/move_time.toml");
    let message = plan(move_time, &[("grid.trajectory.t_f.from", "0")]).unwrap_err();
    assert_eq!(
        message,
        "--set `grid.trajectory.t_f.from=0`: grid.trajectory.t_f: with `log = true`, `from` \
         and `to` must be > 0, found from = 0, to = 10"
    );
    // The same set with a good value changes the axis the file wrote (one axis, not two).
    let p = plan(move_time, &[("grid.trajectory.t_f.from", "0.5")]).unwrap();
    assert_eq!(p.axis_names(), vec!["t_f", "E"]);
    assert_eq!(p.grid.axes[0].values[0], Value::Float(0.5));
    assert_eq!(p.grid.axes[0].values.len(), 20);
    // A whole-grid error after a `--set` under grid is the set's; one the file alone makes
    // keeps its line.
    let message = plan(move_time, &[("grid.zip", "[[\"t_f\", \"E\"]]")]).unwrap_err();
    assert!(
        message.starts_with("--set `grid.zip=[[\"t_f\", \"E\"]]`: grid.zip: group 1"),
        "{message}"
    );
    let (message, line) = plan_error("\"trajectory.vm\" = { from = 3.0, to = 4.0 }", "from = 3.0");
    assert!(
        message.starts_with(&format!("study.toml, line {line}:")),
        "{message}"
    );
    // A set elsewhere does not take the blame.
    let message = plan(
        move_time,
        &[("arm.g", "0"), ("grid.arm.links.1.E.log", "1")],
    )
    .unwrap_err();
    assert!(
        message.starts_with("--set `grid.arm.links.1.E.log=1`:"),
        "{message}"
    );
}
