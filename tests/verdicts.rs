//! The speed-domain label must never be wrong for a reason the user cannot see: a joint that does
//! not move, and an arm of one link. Each case is checked against what the models' own numbers
//! say (all models agree: rigid; R far from F: flexible), never against a stored label.

use flexsweep::config::Config;
use flexsweep::metrics::{travel_reference, Domain, DomainMetric};
use flexsweep::simulate::{domain_of, Outcome, Scenario};
use std::path::{Path, PathBuf};
use std::process::Command;

fn scenario(text: &str, sets: &[(&str, &str)]) -> Scenario {
    let sets: Vec<(String, String)> = sets
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
    let cfg =
        Config::from_toml_str(text, "verdicts.toml", Path::new("sweeps"), &sets).expect("config");
    Scenario::from_config(&cfg).expect("scenario")
}

fn paper_body() -> String {
    let paper = std::fs::read_to_string("sweeps/paper.toml").unwrap();
    paper[..paper.find("\n[grid]").unwrap()].to_string()
}

/// `sweep run` of `text` on the CPU into a fresh scratch folder named `name`; the output folder.
fn run_study(name: &str, text: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let study = dir.join("study.toml");
    std::fs::write(&study, text).unwrap();
    let out = dir.join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args([
            "run",
            study.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--backend", "cpu"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

#[test]
fn a_joint_without_travel_has_finite_percentages_and_a_right_label() {
    // Joint 2 holds 0 while joint 1 turns a quarter; links 10^4 times stiffer than steel, so
    // the three models agree to ~1e-5 rad and the arm is rigid by any reading.
    let s = scenario(
        &paper_body(),
        &[
            ("trajectory.q_end", "[1.5707963267948966, 0.0]"),
            ("arm.links.0.E", "2e15"),
            ("arm.links.1.E", "2e15"),
            ("arm.links.0.modes", "1"),
            ("arm.links.1.modes", "1"),
        ],
    );
    let runs: Vec<_> = ["RR", "RF", "FF"]
        .iter()
        .map(|m| {
            let run = s.simulate(m, false).expect("simulate");
            assert_eq!(run.outcome, Outcome::Completed, "{m}");
            run
        })
        .collect();
    let quarter = std::f64::consts::FRAC_PI_2;
    for run in &runs {
        let m = run.metrics.as_ref().unwrap();
        println!(
            "{}: err_max {:?} rad, err_pct {:?} %, paper_err {:?} %",
            run.model, m.err_max, m.err_pct, m.paper_err
        );
        assert!(m.err_pct.iter().chain(&m.paper_err).all(|v| v.is_finite()));
        // Joint 2's percentage is of the largest travel of the move, joint 1's quarter turn.
        assert!((m.err_pct[1] - 100.0 * m.err_max[1] / quarter).abs() <= 1e-12 * m.err_pct[1]);
        // Its paper error has q_end = 0 and no travel: the same denominator.
        assert!((m.paper_err[1] / m.err_pct[1]) <= 1.0 + 1e-12);
    }
    let d = domain_of(&runs, 2, DomainMetric::ErrPct, 1.0).expect("a verdict");
    println!(
        "domain {} (d_RR {:.3e}, d_RF {:.3e})",
        d.domain, d.d_rr, d.d_rf
    );
    assert!(d.d_rr < 1e-2, "{}", d.d_rr);
    assert_eq!(d.domain, Domain::Rigid);
}

#[test]
fn travel_reference_falls_back_to_the_largest_travel_then_one_radian() {
    assert_eq!(travel_reference(&[0.0, 0.3], &[1.0, 0.3]), vec![1.0, 1.0]);
    assert_eq!(travel_reference(&[0.0, 0.3], &[-0.5, 0.3]), vec![0.5, 0.5]);
    // Nothing moves: percentages of one radian.
    assert_eq!(travel_reference(&[0.2, 0.3], &[0.2, 0.3]), vec![1.0, 1.0]);
}

/// One flexible link of the paper's section, from 0 to a quarter turn in 0.6 s.
fn one_link() -> String {
    "[arm]\ng = 9.81\n[[arm.links]]\nlength = 0.5\nE = 2.0e11\nI = 9.0e-11\nrho = 7800.0\n\
     area = 1.2e-4\nmodes = 2\n[[arm.joints]]\nkf = 0.1\n[trajectory]\nprofile = \"trapezoidal\"\n\
     q_start = [0.0]\nq_end = [1.5707963267948966]\nt_f = 0.6\nvm = 4.7124\n[simulation]\n\
     models = [\"R\", \"F\"]\n"
        .to_string()
}

#[test]
fn one_link_is_rigid_or_flexible_never_semi_elastic() {
    let verdict = |sets: &[(&str, &str)]| {
        let s = scenario(&one_link(), sets);
        let runs: Vec<_> = ["R", "F"]
            .iter()
            .map(|m| s.simulate(m, false).expect("simulate"))
            .collect();
        domain_of(&runs, 1, DomainMetric::ErrPct, 1.0).expect("a verdict")
    };
    // The real strip lags its rigid twin by several percent of the move: flexible, although the
    // only other model, F, is the truth itself (the old rule called that semi-elastic).
    let soft = verdict(&[]);
    println!("E 2e11: {} (d_R {:.3} %)", soft.domain, soft.d_rr);
    assert!(soft.d_rr > 1.0, "{}", soft.d_rr);
    assert_eq!(soft.domain, Domain::Flexible);
    assert!(soft.d_rf.is_nan() && soft.e_rf.is_nan());
    // 10^4 times stiffer: R is within eps of F.
    let stiff = verdict(&[("arm.links.0.E", "2e15")]);
    println!("E 2e15: {} (d_R {:.3e} %)", stiff.domain, stiff.d_rr);
    assert!(stiff.d_rr <= 1.0);
    assert_eq!(stiff.domain, Domain::Rigid);
}

#[test]
fn a_one_link_sweep_labels_its_points_rigid_or_flexible() {
    let out = run_study(
        "verdicts_one_link",
        &format!(
            "{}\n[grid]\n\"arm.links.0.E\" = [2.0e11, 2.0e15]\n",
            one_link()
        ),
    );
    let mut r = csv::Reader::from_path(out.join("domains.csv")).unwrap();
    let headers = r.headers().unwrap().clone();
    let col = headers.iter().position(|h| h == "domain").expect("domain");
    let labels: Vec<String> = r
        .records()
        .map(|rec| rec.unwrap()[col].to_string())
        .collect();
    println!("{labels:?}");
    assert_eq!(labels, ["flexible", "rigid"]);
}

#[test]
fn deflections_past_the_validity_threshold_are_flagged() {
    // The paper's fast move: FF's link 1 bends 22 % of its length, RF's link 2 about 6 %.
    let s = scenario(
        &paper_body(),
        &[("arm.links.0.modes", "2"), ("arm.links.1.modes", "2")],
    );
    let lengths = [0.5, 0.5];
    for (model, beyond) in [("RF", false), ("FF", true)] {
        let run = s.simulate(model, true).expect("simulate");
        let m = run.metrics.as_ref().unwrap();
        // The ratio from the series, sampled every 1 ms, can only miss a peak between samples.
        let sampled = run
            .series
            .as_ref()
            .unwrap()
            .rows
            .iter()
            .flat_map(|r| r.defl.iter().zip(&lengths).map(|(d, l)| d.abs() / l))
            .fold(0.0_f64, f64::max);
        println!(
            "{model}: defl_ratio_max {:.4} (series {sampled:.4}), beyond_validity {}",
            m.defl_ratio_max, m.beyond_validity
        );
        assert!(m.defl_ratio_max >= sampled && m.defl_ratio_max <= 1.02 * sampled);
        assert_eq!(m.beyond_validity, beyond, "{model}");
    }
    // The threshold is the user's: at 30 % the same FF run is within it.
    let lenient = scenario(
        &paper_body(),
        &[
            ("arm.links.0.modes", "2"),
            ("arm.links.1.modes", "2"),
            ("metrics.validity_ratio", "0.3"),
        ],
    );
    let m = lenient.simulate("FF", false).unwrap().metrics.unwrap();
    assert!(m.defl_ratio_max > 0.1 && m.defl_ratio_max < 0.3);
    assert!(!m.beyond_validity);
}

#[test]
fn a_static_sag_longer_than_the_link_is_an_invalid_point_not_a_divergence() {
    // Links 100 times softer than steel: the linear static solve would hang link 1 2.2 m below
    // its 0.5 m length.
    let soft = [
        ("arm.links.0.modes", "2"),
        ("arm.links.1.modes", "2"),
        ("arm.links.0.E", "2e9"),
        ("arm.links.1.E", "2e9"),
    ];
    let s = scenario(&paper_body(), &soft);
    let err = s.simulate("FF", false).expect_err("no static state");
    let message = err.to_string();
    println!("{message}");
    assert!(message.contains("link 1") && message.contains("more than its length"));
    // In a sweep the point is marked invalid with that reason; its neighbour runs.
    let body = paper_body()
        .replace("elements = 4", "elements = 4\nmodes = 2")
        .replace("t_end = 0.6", "t_end = 0.05")
        .replace("models = [\"RR\", \"RF\", \"FF\"]", "models = [\"FF\"]");
    let out = run_study(
        "verdicts_absurd_static",
        &format!("{body}\n[grid]\n\"arm.links.*.E\" = [2.0e11, 2.0e9]\n"),
    );
    let mut r = csv::Reader::from_path(out.join("results.csv")).unwrap();
    let h = r.headers().unwrap().clone();
    let col = |name: &str| h.iter().position(|c| c == name).expect(name);
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 2);
    assert_eq!(&rows[0][col("valid")], "true");
    assert_eq!(&rows[0][col("diverged")], "false");
    assert_eq!(&rows[1][col("valid")], "false");
    assert!(
        rows[1][col("reason")].contains("static state"),
        "{:?}",
        rows[1]
    );
}

#[test]
fn net_work_of_a_rigid_arm_is_its_gain_of_potential_energy() {
    // Rest to rest: the torques' net work is what gravity and the joint springs store. The
    // paper arm from (0, 0) to (pi/2, pi/2): link 1 upright (centre 0.25 m up), the elbow motor
    // 0.5 m up, link 2 level at the top (centre 0.5 m up).
    let (g, m_link, m_motor, kf) = (9.81, 7800.0 * 1.2e-4 * 0.5, 0.12, 0.1);
    let quarter = std::f64::consts::FRAC_PI_2;
    let stored =
        g * (m_link * 0.25 + m_motor * 0.5 + m_link * 0.5) + 2.0 * 0.5 * kf * quarter * quarter;
    // The integral is the trapezoidal rule on the steps: second order in dt, and exact across
    // the torque jumps at the kinks (each step closed with its own side's torque).
    let mut gaps = vec![];
    for dt in ["1e-3", "2.5e-4"] {
        let s = scenario(&paper_body(), &[("simulation.dt", dt)]);
        let m = s.simulate("RR", false).unwrap().metrics.unwrap();
        let gap = (m.work_net - stored).abs() / stored;
        println!(
            "RR dt {dt}: work_net {:.9} J, stored {stored:.9} J (rel {gap:.2e}); work_pos {:.4} J",
            m.work_net, m.work_pos
        );
        assert!(m.work_pos >= m.work_net);
        gaps.push(gap);
    }
    assert!(gaps[0] <= 2e-5, "{gaps:?}");
    // Four times smaller steps, sixteen times smaller error (within rounding of the ratio).
    assert!(gaps[1] <= gaps[0] / 10.0, "{gaps:?}");
}

#[test]
fn net_work_converges_with_the_mesh_where_positive_work_does_not() {
    // Zero hub inertia: the joint angle carries the links' highest element modes, so
    // |tau qd| rings ever faster as the mesh refines. The net work is an energy balance and
    // converges with err_max; the positive work is reported, with this caveat in the docs.
    let runs: Vec<_> = [2, 4, 6]
        .iter()
        .map(|e| {
            let e = e.to_string();
            let s = scenario(
                &paper_body(),
                &[("arm.links.0.elements", &e), ("arm.links.1.elements", &e)],
            );
            let m = s.simulate("FF", false).unwrap().metrics.unwrap();
            println!(
                "FF elements {e}: work_net {:.4} J, work_pos {:.3} J, err_max {:?}",
                m.work_net, m.work_pos, m.err_max
            );
            m
        })
        .collect();
    let (w2, w4, w6) = (runs[0].work_net, runs[1].work_net, runs[2].work_net);
    assert!((w6 - w4).abs() <= 0.25 * (w4 - w2).abs(), "{w2} {w4} {w6}");
    assert!((w6 - w4).abs() <= 0.02 * w6.abs(), "{w4} {w6}");
    let e = |m: &flexsweep::metrics::Metrics| m.err_max[0];
    assert!((e(&runs[2]) - e(&runs[1])).abs() <= 0.05 * e(&runs[2]));
    // The positive work still grows by more than a tenth from 4 to 6 elements.
    assert!(runs[2].work_pos > 1.1 * runs[1].work_pos);
}

// ---------------------------------------------------------------------------------------
// Verdicts beyond the model's validity: domains.csv says so, the pictures hatch them.

use flexsweep::output::plot::{
    hatch_colour, map_plot_area, profile_hatch_colour, profile_plot_area, HATCH_SPACING,
};

/// The rows of a CSV file as maps from column name to cell.
fn rows(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let h = r.headers().unwrap().clone();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            h.iter()
                .zip(rec.iter())
                .map(|(a, b)| (a.to_string(), b.to_string()))
                .collect()
        })
        .collect()
}

/// An RGB PNG as (width, pixels).
fn read_png(path: &Path) -> (u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    buf.truncate(info.buffer_size());
    (info.width, buf)
}

/// The pixels of a square of `half` px either side of (px, py).
fn square(rgb: &[u8], width: u32, (px, py): (i32, i32), half: i32) -> Vec<[u8; 3]> {
    let mut out = vec![];
    for y in py - half..py + half {
        for x in px - half..px + half {
            let i = (y as usize * width as usize + x as usize) * 3;
            out.push([rgb[i], rgb[i + 1], rgb[i + 2]]);
        }
    }
    out
}

/// The share of `pixels` in exactly `colour`.
fn share(pixels: &[[u8; 3]], colour: (u8, u8, u8)) -> f64 {
    let c = [colour.0, colour.1, colour.2];
    pixels.iter().filter(|p| **p == c).count() as f64 / pixels.len() as f64
}

/// The hatching's share around (px, py) of a map cell, whose fill is its commonest colour.
fn hatch_share(rgb: &[u8], width: u32, centre: (i32, i32)) -> f64 {
    let pixels = square(rgb, width, centre, 2 * HATCH_SPACING);
    let mut count: std::collections::BTreeMap<[u8; 3], usize> = Default::default();
    for p in &pixels {
        *count.entry(*p).or_default() += 1;
    }
    let fill = *count.iter().max_by_key(|(_, n)| **n).unwrap().0;
    share(&pixels, hatch_colour((fill[0], fill[1], fill[2])))
}

/// Where the centre of grid value `i` of `n` evenly drawn values lands along `pixels`.
fn centre(pixels: std::ops::Range<i32>, i: usize, n: usize) -> f64 {
    pixels.start as f64 + (i as f64 + 0.5) / n as f64 * (pixels.end - pixels.start) as f64
}

/// The consulted models' own flags: rigid rests on RR and FF, the other labels on RR, RF, FF.
fn expected_beyond(
    results: &[std::collections::HashMap<String, String>],
    point: &str,
    domain: &str,
) -> bool {
    let consulted: &[&str] = if domain == "rigid" {
        &["RR", "FF"]
    } else {
        &["RR", "RF", "FF"]
    };
    let flags: Vec<bool> = results
        .iter()
        .filter(|r| r["point"] == point && consulted.contains(&r["model"].as_str()))
        .map(|r| {
            assert!(!r["beyond_validity"].is_empty(), "{r:?}");
            r["beyond_validity"] == "true"
        })
        .collect();
    assert_eq!(flags.len(), consulted.len(), "point {point}");
    flags.contains(&true)
}

fn sweep_plot(out: &Path, args: &[&str], picture: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .arg("plot")
        .arg(out)
        .args(args)
        .arg("-o")
        .arg(picture)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn verdicts_beyond_validity_are_in_domains_csv_and_hatched_on_the_maps() {
    // The paper's arm (2 modes a link) at two speeds and three stiffnesses: at 2e11 Pa FF bends
    // link 1 by about a fifth of its length, at 2e12 Pa by a few percent; at 2e13 Pa the arm is
    // rigid.
    let body = paper_body().replace("elements = 4", "elements = 4\nmodes = 2");
    let out = run_study(
        "verdicts_validity_marks",
        &format!(
            "{body}\n[grid]\n\"trajectory.vm\" = [3.4558, 4.7124]\n\
             \"arm.links.*.E\" = {{ from = 2.0e11, to = 2.0e13, steps = 3, log = true }}\n\
             [[output.heatmap]]\nx = \"vm\"\ny = \"E\"\nmetric = \"err_pct_2\"\nmodel = \"FF\"\n"
        ),
    );
    let results = rows(&out.join("results.csv"));
    let domains = rows(&out.join("domains.csv"));
    assert_eq!(domains.len(), 6);
    for d in &domains {
        let want = expected_beyond(&results, &d["point"], &d["domain"]);
        println!(
            "point {} (vm {}, E {}): {} beyond_validity {} (from results.csv: {want})",
            d["point"], d["vm"], d["E"], d["domain"], d["beyond_validity"]
        );
        assert_eq!(d["beyond_validity"], want.to_string());
    }
    let flags: Vec<&str> = domains
        .iter()
        .map(|d| d["beyond_validity"].as_str())
        .collect();
    assert!(
        flags.contains(&"true") && flags.contains(&"false"),
        "{flags:?}"
    );
    assert!(domains.iter().any(|d| d["domain"] == "rigid"));

    // The cell of grid value (ix, iy): vm linear, E log-spaced, both drawn evenly.
    let (vms, es) = (
        ["3.4558", "4.7124"],
        ["200000000000", "2000000000000", "20000000000000"],
    );
    let (cols, rows_px) = map_plot_area(900, 700);
    let cell = |ix: usize, iy: usize| {
        let px = centre(cols.clone(), ix, 2) as i32;
        let py = rows_px.end - (centre(0..rows_px.end - rows_px.start, iy, 3) as i32);
        (px, py)
    };
    let at = |table: &[std::collections::HashMap<String, String>], ix: usize, iy: usize| {
        table
            .iter()
            .find(|r| {
                r["vm"] == vms[ix] && r["E"] == es[iy] && r.get("model").is_none_or(|m| m == "FF")
            })
            .unwrap_or_else(|| panic!("no row at ({ix}, {iy})"))["beyond_validity"]
            == "true"
    };
    // The study's domain map and `sweep plot --domains` from the finished folder.
    let redrawn = out.join("redrawn_map.png");
    sweep_plot(&out, &["--x", "vm", "--y", "E", "--domains"], &redrawn);
    let redrawn_heatmap = out.join("redrawn_heatmap.png");
    sweep_plot(
        &out,
        &[
            "--x",
            "vm",
            "--y",
            "E",
            "--metric",
            "err_pct_2",
            "--model",
            "FF",
        ],
        &redrawn_heatmap,
    );
    for (picture, table) in [
        (out.join("domain_map.png"), &domains),
        (redrawn, &domains),
        (out.join("heatmap_err_pct_2_FF.png"), &results),
        (redrawn_heatmap, &results),
    ] {
        let (w, rgb) = read_png(&picture);
        for ix in 0..2 {
            for iy in 0..3 {
                let beyond = at(table, ix, iy);
                let s = hatch_share(&rgb, w, cell(ix, iy));
                println!(
                    "{}: cell ({ix}, {iy}) beyond {beyond}: hatch share {s:.3}",
                    picture.file_name().unwrap().to_string_lossy()
                );
                if beyond {
                    // two diagonals in every HATCH_SPACING: a fifth, less where a curve passes
                    assert!(s > 0.12 && s < 0.25, "{s}");
                } else {
                    assert_eq!(s, 0.0);
                }
            }
        }
    }
}

#[test]
fn a_domain_profile_hatches_the_points_whose_verdict_is_beyond_validity() {
    let body = paper_body().replace("elements = 4", "elements = 4\nmodes = 2");
    let out = run_study(
        "verdicts_validity_profile",
        &format!(
            "{body}\n[grid]\n\"arm.links.*.E\" = {{ from = 2.0e11, to = 2.0e13, steps = 3, log = true }}\n"
        ),
    );
    let results = rows(&out.join("results.csv"));
    let domains = rows(&out.join("domains.csv"));
    let redrawn = out.join("redrawn_profile.png");
    sweep_plot(&out, &["--x", "E", "--domains"], &redrawn);
    let (cols, rows_px) = profile_plot_area(2, 0);
    for picture in [out.join("domain_profile.png"), redrawn] {
        let (w, rgb) = read_png(&picture);
        for (i, d) in domains.iter().enumerate() {
            let beyond = d["beyond_validity"] == "true";
            assert_eq!(beyond, expected_beyond(&results, &d["point"], &d["domain"]));
            // mid-height of the first panel, at the point's x: clear of the lines there
            let c = (
                centre(cols.clone(), i, 3) as i32,
                (rows_px.start + rows_px.end) / 2,
            );
            let s = share(
                &square(&rgb, w, c, 2 * HATCH_SPACING),
                profile_hatch_colour(),
            );
            println!(
                "{}: E {} {} beyond {beyond}: hatch share {s:.3}",
                picture.file_name().unwrap().to_string_lossy(),
                d["E"],
                d["domain"]
            );
            if beyond {
                assert!(s > 0.06 && s < 0.13, "{s}");
            } else {
                assert_eq!(s, 0.0);
            }
        }
        let flags: Vec<&str> = domains
            .iter()
            .map(|d| d["beyond_validity"].as_str())
            .collect();
        assert!(
            flags.contains(&"true") && flags.contains(&"false"),
            "{flags:?}"
        );
    }
}
