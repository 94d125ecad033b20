//! Geometrically exact links (`kinematics = "exact"`) on the GPU path: the packed twin in f64
//! against the CPU path (to rounding), the twin in f32 against f64, and the WGSL kernel
//! against its f32 twin and the CPU on whatever adapter exists (skipped with a notice when
//! there is none; a failure when SWEEP_REQUIRE_GPU=1).

use flexsweep::backend::packed::{pack, Packed, FORM_COMPILED, FORM_EXACT, FORM_POINTS};
use flexsweep::backend::twin;
use flexsweep::simulate::{Outcome, Scenario};

mod common;
use common::{cpu, gpu, gpu_tolerance, measure, paper_with, twin_f32_and_f64, within};

/// The paper arm with both links exact and `sets` on top.
fn exact(sets: &[(&'static str, &'static str)]) -> Scenario {
    let mut v = vec![
        ("arm.links.0.kinematics", "exact"),
        ("arm.links.1.kinematics", "exact"),
    ];
    v.extend_from_slice(sets);
    paper_with(&v)
}

/// Ten times stiffer links (E x 10): the paper's motion within the moderate-deflection range.
const STIFF: [(&str, &str); 2] = [("arm.links.0.E", "2.0e12"), ("arm.links.1.E", "2.0e12")];
const FE2: [(&str, &str); 2] = [("arm.links.0.elements", "2"), ("arm.links.1.elements", "2")];
const MODAL: [(&str, &str); 2] = [("arm.links.0.modes", "2"), ("arm.links.1.modes", "2")];

fn cat(parts: &[&[(&'static str, &'static str)]]) -> Vec<(&'static str, &'static str)> {
    parts.iter().flat_map(|p| p.iter().copied()).collect()
}

struct Case {
    name: &'static str,
    scenario: Scenario,
    model: &'static str,
}

fn case(name: &'static str, scenario: Scenario, model: &'static str) -> Case {
    Case {
        name,
        scenario,
        model,
    }
}

/// Exact FF within validity (E x 10): 2 and 4 elements, 2 modes; pd and prescribed modal;
/// one exact link beside a floating one (which then runs in the point form, as on the CPU).
fn grid() -> Vec<Case> {
    let pd = [
        ("actuation.mode", "pd"),
        ("actuation.kp", "[50.0, 20.0]"),
        ("actuation.kd", "[2.0, 1.0]"),
    ];
    vec![
        case("exact FF FE2 E x10", exact(&cat(&[&STIFF, &FE2])), "FF"),
        case(
            "exact FF FE4 E x10",
            exact(&cat(&[&STIFF, &[("simulation.t_end", "0.3")]])),
            "FF",
        ),
        case("exact FF modal E x10", exact(&cat(&[&STIFF, &MODAL])), "FF"),
        case(
            "exact RF modal pd window",
            exact(&cat(&[
                &STIFF,
                &MODAL,
                &pd,
                &[("simulation.t_end", "0.75"), ("arm.links.1.zeta", "0.05")],
            ])),
            "RF",
        ),
        case(
            "exact FF modal prescribed",
            exact(&cat(&[
                &STIFF,
                &MODAL,
                &[
                    ("actuation.mode", "prescribed"),
                    ("simulation.t_end", "0.7"),
                ],
            ])),
            "FF",
        ),
        case(
            "exact link 1, floating link 2, FF FE2 E x10",
            paper_with(&cat(&[
                &STIFF,
                &FE2,
                &[("arm.links.0.kinematics", "exact")],
            ])),
            "FF",
        ),
    ]
}

/// An exact link packs in its own form, with no floating-frame point records; the other
/// links of its chain and the rigid reference chain in the point form (the CPU's choice for
/// a chain with an exact link); a chain without one keeps the compiled form.
#[test]
fn exact_links_pack_in_their_own_form() {
    let both = pack(&exact(&FE2), "FF").expect("pack exact FF");
    let h = &both.header;
    assert_eq!(&h.link_form[..2], &[FORM_EXACT, FORM_EXACT]);
    assert_eq!(&h.link_points[..2], &[0, 0]);
    assert_eq!(
        &h.link_curv[..2],
        &[4, 4],
        "2 elements: curvature rows at both ends"
    );
    assert_eq!(&h.link_form[4..6], &[FORM_POINTS, FORM_POINTS]);
    let one = pack(
        &paper_with(&cat(&[&FE2, &[("arm.links.1.kinematics", "exact")]])),
        "FF",
    )
    .expect("pack");
    assert_eq!(&one.header.link_form[..2], &[FORM_POINTS, FORM_EXACT]);
    assert_eq!(one.header.link_points[0], 12, "2 elements x 6 Gauss points");
    let rf = pack(&exact(&MODAL), "RF").expect("pack");
    assert_eq!(&rf.header.link_form[..2], &[FORM_POINTS, FORM_EXACT]);
    // RR has no flexible link, so no exact one: it packs as the floating arm's RR.
    let rr = pack(&exact(&MODAL), "RR").expect("pack");
    let rr_floating = pack(&paper_with(&MODAL), "RR").expect("pack");
    assert_eq!(rr.header, rr_floating.header);
    assert_eq!(rr.tables, rr_floating.tables);
    let ff_floating = pack(&paper_with(&MODAL), "FF").expect("pack");
    assert_eq!(
        &ff_floating.header.link_form[..2],
        &[FORM_COMPILED, FORM_COMPILED]
    );
}

/// The twin in f64 reproduces the CPU path on exact links: the packing and the algorithm.
#[test]
fn twin_f64_reproduces_cpu_on_exact_links() {
    for c in grid() {
        let job = pack(&c.scenario, c.model).unwrap_or_else(|e| panic!("{}: {e}", c.name));
        let want = cpu(&c.scenario, c.model);
        assert_eq!(want.outcome, Outcome::Completed, "{} (cpu)", c.name);
        let got = twin::simulate::<f64>(&job, 997);
        assert_eq!(got.outcome, Outcome::Completed, "{}", c.name);
        assert_eq!(got.stats.steps, want.stats.steps, "{} steps", c.name);
        let worst = within(
            got.metrics.as_ref().unwrap(),
            want.metrics.as_ref().unwrap(),
            &|_| (1e-12, 1e-9),
        )
        .unwrap_or_else(|e| panic!("{}: {e}", c.name));
        assert!(
            !want.metrics.as_ref().unwrap().beyond_validity,
            "{}: meant to be within validity",
            c.name
        );
        eprintln!(
            "{:44} {:6} steps, worst relative difference {worst:.1e}",
            c.name, got.stats.steps
        );
    }
}

/// The twin in f32 (the GPU's arithmetic) against itself in f64 on exact links, within
/// [`EXACT_TOLERANCES`]; the modal and 2-element cases also within the tolerances the GPU is
/// held to on floating links (`gpu::TOLERANCES`).
#[test]
fn twin_f32_within_gpu_tolerances_on_exact_links() {
    let mut acc = Vec::new();
    let mut failures = Vec::new();
    for c in grid() {
        let (a, b) = &twin_f32_and_f64(c.name, &c.scenario, c.model, &mut acc);
        if let Err(e) = within(a, b, &exact_tolerance) {
            failures.push(format!("{}: {e}", c.name));
        }
        if !c.name.contains("FE4") {
            if let Err(e) = within(a, b, &gpu_tolerance) {
                failures.push(format!("{} (gpu::TOLERANCES): {e}", c.name));
            }
        }
    }
    for (k, d, r) in &acc {
        eprintln!("f32 vs f64 twin {k:14} abs {d:.2e}  rel {r:.2e}");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The kernel's cases: the grid's structures on short horizons (lavapipe runs the full-FE
/// point form a few RK4 stages per dispatch).
fn gpu_cases() -> Vec<Case> {
    vec![
        case(
            "exact FF FE2 E x10",
            exact(&cat(&[&STIFF, &FE2, &[("simulation.t_end", "0.3")]])),
            "FF",
        ),
        case(
            "exact FF FE4 E x10 short",
            exact(&cat(&[&STIFF, &[("simulation.t_end", "0.02")]])),
            "FF",
        ),
        case("exact FF modal E x10", exact(&cat(&[&STIFF, &MODAL])), "FF"),
        case(
            "exact FF modal prescribed",
            exact(&cat(&[
                &STIFF,
                &MODAL,
                &[
                    ("actuation.mode", "prescribed"),
                    ("simulation.t_end", "0.7"),
                ],
            ])),
            "FF",
        ),
        case(
            "exact link 1, floating link 2, FF FE2 E x10",
            paper_with(&cat(&[
                &STIFF,
                &FE2,
                &[
                    ("arm.links.0.kinematics", "exact"),
                    ("simulation.t_end", "0.3"),
                ],
            ])),
            "FF",
        ),
    ]
}

/// `(metric, abs, rel)`: how far f32 (the twin in f32, the kernel) may be from f64 (the twin
/// in f64, the CPU), and the kernel from its f32 twin, on exact links within validity: about
/// 4 times the worst of the three differences measured on lavapipe (printed by the tests).
/// The worst case is full FE with E x 10 (80 101 RK4 steps in 0.3 s), where the floating
/// link's f32 differences are of the same order (err_max 1.7e-3 relative against 2.8e-3);
/// the modal and 2-element cases stay below 5e-4 on err_max.
const EXACT_TOLERANCES: &[(&str, f64, f64)] = &[
    // measured worst (abs, rel): 4.0e-5, 2.8e-3
    ("err_max", 1e-6, 1.2e-2),
    ("err_pct", 1e-4, 1.2e-2),
    // 1.1e-2, 6.4e-2: a signed error at t_f, small where it crosses zero
    ("paper_err", 1e-3, 2.5e-1),
    // 1.8e-5, 1.7e-3
    ("defl_max", 1e-6, 7e-3),
    // 2.3e-6, 1.2e-7
    ("tau_peak", 1e-5, 1e-6),
    // 6.8e-7, 1.0e-7
    ("tau_rms", 3e-6, 5e-7),
    // 5.6e5, 3.3e-3
    ("stress_max", 1e3, 1.3e-2),
    // 8.7e-6, 1.1e-3
    ("tip_err_max", 1e-6, 5e-3),
    // 1.6e-5, 2.2e-3
    ("tip_err_tf", 1e-6, 9e-3),
    // 4.3e-3, 5.4e-3
    ("work_net", 2e-3, 2.2e-2),
    // 6.6e-1, 2.8e-2
    ("work_pos", 1e-2, 1.2e-1),
    // 4.1e-8, 3.6e-5
    ("residual_rigid_amp", 2e-7, 1.5e-4),
    // 3.5e-5, 1.7e-3
    ("defl_ratio_max", 1e-6, 7e-3),
    // 6.9e-8, 9.2e-5
    ("residual_amp", 3e-7, 4e-4),
    // equal
    ("settle_time", 2e-3, 0.0),
    ("settled", 0.0, 0.0),
];

fn exact_tolerance(k: &str) -> (f64, f64) {
    EXACT_TOLERANCES
        .iter()
        .find(|t| t.0 == k)
        .map(|t| (t.1, t.2))
        .unwrap_or_else(|| panic!("no tolerance for {k}"))
}

/// The kernel against its f32 twin and against the CPU (f64) on exact links within
/// validity; lavapipe's loop limiter never cut a dispatch short.
#[test]
fn gpu_matches_twin_and_cpu_on_exact_links() {
    let Some(ctx) = gpu() else { return };
    let cases = gpu_cases();
    let jobs: Vec<Packed> = cases
        .iter()
        .map(|c| pack(&c.scenario, c.model).expect("pack"))
        .collect();
    let t0 = std::time::Instant::now();
    let results = ctx.run(&jobs).expect("gpu run");
    eprintln!(
        "gpu: {} jobs in {:.2} s",
        jobs.len(),
        t0.elapsed().as_secs_f64()
    );
    assert_eq!(ctx.canary_reruns(), 0, "a dispatch was cut short");
    let (mut vs_twin, mut vs_cpu) = (Vec::new(), Vec::new());
    let mut failures = Vec::new();
    for ((c, job), r) in cases.iter().zip(&jobs).zip(&results) {
        let got = r.to_model_run(job);
        let twin = twin::simulate::<f32>(job, 997);
        let want = cpu(&c.scenario, c.model);
        assert_eq!(got.outcome, Outcome::Completed, "{}", c.name);
        assert_eq!(twin.outcome, Outcome::Completed, "{} (twin)", c.name);
        assert_eq!(got.stats.steps, want.stats.steps, "{} steps", c.name);
        let a = got.metrics.as_ref().unwrap();
        let (t, w) = (
            twin.metrics.as_ref().unwrap(),
            want.metrics.as_ref().unwrap(),
        );
        measure(&mut vs_twin, a, t);
        measure(&mut vs_cpu, a, w);
        for (label, b) in [("twin", t), ("cpu", w)] {
            let mut one = Vec::new();
            measure(&mut one, a, b);
            eprintln!(
                "{} vs {label}: {:?}",
                c.name,
                one.iter()
                    .filter(|e| e.1 > 0.0)
                    .map(|e| format!("{} {:.1e}/{:.1e}", e.0, e.1, e.2))
                    .collect::<Vec<_>>()
            );
        }
        if let Err(e) = within(a, t, &exact_tolerance) {
            failures.push(format!("{} vs twin: {e}", c.name));
        }
        if let Err(e) = within(a, w, &exact_tolerance) {
            failures.push(format!("{} vs cpu: {e}", c.name));
        }
    }
    for (k, d, r) in &vs_twin {
        eprintln!("gpu vs f32 twin {k:14} abs {d:.2e}  rel {r:.2e}");
    }
    for (k, d, r) in &vs_cpu {
        eprintln!("gpu vs cpu      {k:14} abs {d:.2e}  rel {r:.2e}");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The paper's FF with exact links (E as in the paper, 4 elements): beyond validity, where
/// f32 and f64 part ways (the sweep reruns such GPU points on the CPU, `needs_f64`). The
/// kernel and the CPU agree on the label (the outcome and `beyond_validity`) and, loosely,
/// on err_pct (measured on lavapipe: 19.408 / 11.516 against 19.399 / 11.520 points).
#[test]
fn gpu_paper_exact_ff_agrees_with_cpu_by_label() {
    let Some(ctx) = gpu() else { return };
    let s = exact(&[]);
    let job = pack(&s, "FF").expect("pack");
    let t0 = std::time::Instant::now();
    let got = ctx.run(std::slice::from_ref(&job)).expect("gpu run")[0].to_model_run(&job);
    eprintln!(
        "gpu: {:.2} s, {} steps",
        t0.elapsed().as_secs_f64(),
        got.stats.steps
    );
    let want = cpu(&s, "FF");
    assert_eq!(ctx.canary_reruns(), 0, "a dispatch was cut short");
    match (&got.outcome, &want.outcome) {
        (Outcome::Completed, Outcome::Completed) => {
            let (a, b) = (
                got.metrics.as_ref().unwrap(),
                want.metrics.as_ref().unwrap(),
            );
            eprintln!(
                "err_pct gpu {:?} cpu {:?}; defl_ratio_max gpu {} cpu {}",
                a.err_pct, b.err_pct, a.defl_ratio_max, b.defl_ratio_max
            );
            assert!(
                b.beyond_validity,
                "the paper case is beyond validity on the CPU"
            );
            assert_eq!(a.beyond_validity, b.beyond_validity);
            for (x, y) in a.err_pct.iter().zip(&b.err_pct) {
                assert!((x - y).abs() <= 0.1 * y.abs() + 0.1, "err_pct {x} vs {y}");
            }
        }
        (Outcome::Diverged { reason: ra, .. }, Outcome::Diverged { reason: rb, .. }) => {
            eprintln!("both diverged: gpu {ra} / cpu {rb}");
        }
        (a, b) => panic!("gpu {a:?} vs cpu {b:?}"),
    }
}
