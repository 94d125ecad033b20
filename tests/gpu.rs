//! The GPU backend against the trusted CPU path: the packed twin in f64 (to rounding), the
//! twin in f32 (the GPU's precision), and the WGSL kernel on whatever adapter exists.

use flexsweep::backend::packed::{pack, Packed, Unsupported};
use flexsweep::backend::twin;
use flexsweep::config::Config;
use flexsweep::metrics::Metrics;
use flexsweep::simulate::{Outcome, Scenario};
use std::path::Path;

mod common;
use common::{cpu, flat, gpu, gpu_tolerance, key, measure, paper_with, twin_f32_and_f64, within};

/// Largest relative difference over the metrics of two runs, `|a - b| / (abs + rel |b|)`
/// style: returns the worst `|a - b| - (abs + rel |b|)` violation as (name, a, b) if any.
fn compare(a: &Metrics, b: &Metrics, abs: f64, rel: f64) -> Result<f64, String> {
    let (fa, fb) = (flat(a), flat(b));
    let mut worst: f64 = 0.0;
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        if x.is_nan() && y.is_nan() || x == y {
            continue;
        }
        let d = (x - y).abs();
        if d.is_nan() || d > abs + rel * y.abs() {
            return Err(format!("{name}: {x:e} vs {y:e} (diff {d:e})"));
        }
        if y.abs() > 0.0 {
            worst = worst.max(d / y.abs());
        }
    }
    if a.yielded != b.yielded {
        return Err(format!("yielded {:?} vs {:?}", a.yielded, b.yielded));
    }
    Ok(worst)
}

fn short_modal(extra: &[(&str, &str)]) -> Scenario {
    let mut sets = vec![
        ("arm.links.0.modes", "2"),
        ("arm.links.1.modes", "2"),
        ("simulation.t_end", "0.6"),
    ];
    sets.extend_from_slice(extra);
    paper_with(&sets)
}

fn scenario_text(text: &str, sets: &[(&str, &str)]) -> Scenario {
    let sets: Vec<(String, String)> = sets
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
    let cfg =
        Config::from_toml_str(text, "paper.toml", Path::new("sweeps"), &sets).expect("config");
    Scenario::from_config(&cfg).expect("scenario")
}

/// The paper arm with joints that travel different distances on a shared `t_acc`, `t_f`
/// (so the kinks of the two joints differ only through the shared values) and `q_end`.
fn paper_tacc(q_end: &str, sets: &[(&str, &str)]) -> Scenario {
    let text = std::fs::read_to_string("sweeps/paper.toml").expect("sweeps/paper.toml");
    let text = text.replace("vm = 4.7124", "t_acc = [0.2, 0.15]").replace(
        "q_end = [1.5707963267948966, 1.5707963267948966]",
        &format!("q_end = {q_end}"),
    );
    scenario_text(&text, sets)
}

/// Three identical 0.5 m links of the paper's section (kf 0.1, no motors) moving from
/// q_start = (0, 0.4, 0) to (1.2, 1.6, 1.2) at a shared vm = 1.6 in t_f = 0.8: joint 2's
/// travel is 1.2000000000000002, so its kinks fall a rounding error before the others'
/// (issue 11). `modes` per link when a link is flexible.
fn three_link(sets: &[(&str, &str)]) -> Scenario {
    let link = "[[arm.links]]\nlength = 0.5\nE = 2.0e11\nI = 9.0e-11\nrho = 7800.0\n\
                area = 1.2e-4\nelements = 4\nmodes = 2\nzeta = 0.0\n";
    let joint = "[[arm.joints]]\nkf = 0.1\n";
    let text = format!(
        "[arm]\ng = 9.81\n{link}{link}{link}{joint}{joint}{joint}\
         [trajectory]\nprofile = \"trapezoidal\"\nq_start = [0.0, 0.4, 0.0]\n\
         q_end = [1.2, 1.6, 1.2]\nvm = 1.6\nt_f = 0.8\n\
         [simulation]\nmodels = [\"RRR\"]\nt_end = 0.8\n"
    );
    scenario_text(&text, sets)
}

/// A named (scenario, model) case.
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

const FE2: [(&str, &str); 2] = [("arm.links.0.elements", "2"), ("arm.links.1.elements", "2")];

/// The agreement grid: RR, RF, FF; open loop, pd, prescribed; modal and full FE links;
/// trapezoid and quintic; damping, yield, payload, hub inertia, no foreshortening; a post-move
/// window for residual vibration and settling. Horizons are short so the grid runs in seconds.
fn grid() -> Vec<Case> {
    let pd = [
        ("actuation.mode", "pd"),
        ("actuation.kp", "[50.0, 20.0]"),
        ("actuation.kd", "[2.0, 1.0]"),
    ];
    let pd3 = [
        ("actuation.mode", "pd"),
        ("actuation.kp", "[50.0, 20.0, 10.0]"),
        ("actuation.kd", "[2.0, 1.0, 0.5]"),
    ];
    let with = |base: &[(&'static str, &'static str)], more: &[(&'static str, &'static str)]| {
        let mut v = base.to_vec();
        v.extend_from_slice(more);
        v
    };
    vec![
        case("open RR modal", short_modal(&[]), "RR"),
        case("open RF modal", short_modal(&[]), "RF"),
        case("open FF modal", short_modal(&[]), "FF"),
        case(
            "open FF FE4 short",
            paper_with(&[("simulation.t_end", "0.03")]),
            "FF",
        ),
        case(
            "open RF FE2",
            paper_with(&with(&FE2, &[("simulation.t_end", "0.25")])),
            "RF",
        ),
        case(
            "pd FF modal window",
            short_modal(&with(
                &pd,
                &[
                    ("simulation.t_end", "0.75"),
                    ("arm.links.0.zeta", "0.05"),
                    ("arm.links.1.zeta", "0.05"),
                ],
            )),
            "FF",
        ),
        case(
            "pd RF FE2 window",
            paper_with(&with(&with(&FE2, &pd), &[("simulation.t_end", "0.7")])),
            "RF",
        ),
        case(
            "prescribed RF modal settles (g = 0)",
            short_modal(&[
                ("actuation.mode", "prescribed"),
                ("simulation.t_end", "1.5"),
                ("arm.links.0.zeta", "0.2"),
                ("arm.links.1.zeta", "0.2"),
                ("arm.g", "0"),
                ("metrics.settle_band", "0.003"),
            ]),
            "RF",
        ),
        case(
            "pd RR window",
            paper_with(&with(&pd, &[("simulation.t_end", "0.9")])),
            "RR",
        ),
        case(
            "prescribed FF modal window",
            short_modal(&[
                ("actuation.mode", "prescribed"),
                ("simulation.t_end", "0.9"),
                ("arm.links.0.zeta", "0.02"),
                ("arm.links.1.zeta", "0.02"),
            ]),
            "FF",
        ),
        case(
            "prescribed RF FE2 window",
            paper_with(&with(
                &FE2,
                &[
                    ("actuation.mode", "prescribed"),
                    ("simulation.t_end", "0.4"),
                    ("trajectory.t_f", "0.3"),
                    ("trajectory.vm", "9.0"),
                ],
            )),
            "RF",
        ),
        case(
            "prescribed RR",
            paper_with(&[("actuation.mode", "prescribed")]),
            "RR",
        ),
        case(
            "quintic FF modal yield",
            short_modal(&[
                ("trajectory.profile", "quintic"),
                ("arm.links.0.yield_strength", "2.5e8"),
                ("arm.links.1.yield_strength", "2.5e8"),
            ]),
            "FF",
        ),
        case(
            "open FF modal payload hub no-foreshortening",
            short_modal(&[
                ("arm.payload_ratio", "0.3"),
                ("arm.joints.0.hub_inertia", "0.002"),
                ("arm.joints.1.hub_inertia", "0.001"),
                ("arm.joints.1.motor_inertia", "0.0005"),
                ("arm.foreshortening", "false"),
                ("arm.joints.0.friction", "0.05"),
            ]),
            "FF",
        ),
        case(
            "open RRR kinks a rounding error apart",
            three_link(&[]),
            "RRR",
        ),
        case(
            "pd RRR kinks a rounding error apart",
            three_link(&pd3),
            "RRR",
        ),
        case(
            "open RRF modal kinks a rounding error apart",
            three_link(&[]),
            "RRF",
        ),
        case(
            "pd RRF modal kinks apart, window",
            three_link(&with(&pd3, &[("simulation.t_end", "0.9")])),
            "RRF",
        ),
        case(
            "open FR modal undeformed, per-joint kinks",
            paper_tacc(
                "[1.2, -0.7]",
                &[
                    ("arm.links.0.modes", "2"),
                    ("arm.links.1.modes", "2"),
                    ("simulation.initial", "undeformed"),
                ],
            ),
            "FR",
        ),
    ]
}

#[test]
fn twin_f64_reproduces_cpu_on_the_grid() {
    for c in grid() {
        let job = pack(&c.scenario, c.model).unwrap_or_else(|e| panic!("{}: {e}", c.name));
        let want = cpu(&c.scenario, c.model);
        assert_eq!(want.outcome, Outcome::Completed, "{} (cpu)", c.name);
        let got = twin::simulate::<f64>(&job, 997);
        assert_eq!(got.outcome, Outcome::Completed, "{}", c.name);
        assert_eq!(got.stats.steps, want.stats.steps, "{} steps", c.name);
        let worst = compare(
            got.metrics.as_ref().unwrap(),
            want.metrics.as_ref().unwrap(),
            1e-12,
            1e-9,
        )
        .unwrap_or_else(|e| panic!("{}: {e}", c.name));
        eprintln!(
            "{:48} {:6} steps, worst relative difference {worst:.1e}",
            c.name, got.stats.steps
        );
    }
}

/// A step far beyond RK4's stability limit diverges on both paths, at the same time and for
/// the same reason.
#[test]
fn twin_and_cpu_diverge_alike() {
    let s = short_modal(&[
        ("simulation.dt", "0.004"),
        ("simulation.sample_dt", "0.004"),
    ]);
    let want = cpu(&s, "FF");
    let got = twin::simulate::<f64>(&pack(&s, "FF").expect("pack"), 997);
    eprintln!("cpu:  {:?}\ntwin: {:?}", want.outcome, got.outcome);
    match (&want.outcome, &got.outcome) {
        (Outcome::Diverged { t: ta, reason: ra }, Outcome::Diverged { t: tb, reason: rb }) => {
            assert!((ta - tb).abs() < 1e-12, "{ta} vs {tb}");
            assert_eq!(reason_kind(ra), reason_kind(rb));
        }
        other => panic!("both should diverge: {other:?}"),
    }
}

/// The kind of a divergence message, without its numbers: "stopped by observer / runaway: link".
fn reason_kind(reason: &str) -> String {
    let words: Vec<&str> = reason
        .split_whitespace()
        .filter(|w| !w.chars().any(|c| c.is_ascii_digit()))
        .collect();
    words.join(" ")
}

/// What the GPU cannot take is refused with a reason, and runs on the CPU instead.
#[test]
fn pack_refuses_what_the_kernel_cannot_run() {
    let big = paper_with(&[("arm.links.0.elements", "6")]);
    assert!(matches!(
        pack(&big, "FF"),
        Err(Unsupported::TooManyDof { ndof: 22 })
    ));
    assert!(pack(&big, "RF").is_ok());
    let dopri = paper_with(&[("simulation.integrator", "dopri5")]);
    assert_eq!(pack(&dopri, "RR").unwrap_err(), Unsupported::Dopri5);
    assert!(matches!(
        pack(&short_modal(&[]), "RX"),
        Err(Unsupported::Setup(_))
    ));
}

/// The twin in f32 (the GPU's arithmetic) against itself in f64: prints the measured
/// differences per metric and checks them against the tolerances the GPU is held to.
#[test]
fn twin_f32_within_tolerances_of_f64() {
    let mut acc = Vec::new();
    for c in grid() {
        let (a, b) = &twin_f32_and_f64(c.name, &c.scenario, c.model, &mut acc);
        within_tolerances(a, b).unwrap_or_else(|e| panic!("{}: {e}", c.name));
    }
    for (k, d, r) in &acc {
        eprintln!("{k:14} abs {d:.2e}  rel {r:.2e}");
    }
}

/// Every metric of `a` (GPU) within the stated tolerances of `b` (CPU, f64).
fn within_tolerances(a: &Metrics, b: &Metrics) -> Result<(), String> {
    within(a, b, &gpu_tolerance).map(|_| ())
}

/// The diverging point: a step far beyond RK4's stability limit.
fn diverging() -> Case {
    case(
        "diverging FF modal, dt 4 ms",
        short_modal(&[
            ("simulation.dt", "0.004"),
            ("simulation.sample_dt", "0.004"),
        ]),
        "FF",
    )
}

#[test]
fn gpu_matches_cpu_on_the_grid() {
    let Some(ctx) = gpu() else { return };
    let mut cases = grid();
    cases.push(diverging());
    // The invalid point: a chain too large for the kernel stays on the CPU.
    let big = paper_with(&[("arm.links.0.elements", "6")]);
    assert!(pack(&big, "FF").is_err());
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
    let mut measured = Vec::new();
    let mut failures = Vec::new();
    for ((c, job), r) in cases.iter().zip(&jobs).zip(&results) {
        let got = r.to_model_run(job);
        let want = cpu(&c.scenario, c.model);
        match (&got.outcome, &want.outcome) {
            (Outcome::Completed, Outcome::Completed) => {
                assert_eq!(got.stats.steps, want.stats.steps, "{} steps", c.name);
                let (a, b) = (
                    got.metrics.as_ref().unwrap(),
                    want.metrics.as_ref().unwrap(),
                );
                measure(&mut measured, a, b);
                let tau_diff = a
                    .tau_peak
                    .iter()
                    .zip(&b.tau_peak)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                eprintln!("{:48} tau_peak worst abs diff {tau_diff:.2e}", c.name);
                if let Err(e) = within_tolerances(a, b) {
                    failures.push(format!("{}: {e}", c.name));
                }
            }
            (Outcome::Diverged { t: ta, reason: ra }, Outcome::Diverged { t: tb, reason: rb }) => {
                eprintln!("{}: gpu {ra} / cpu {rb}", c.name);
                assert!(
                    (ta - tb).abs() <= 1e-6 * (1.0 + tb),
                    "{}: {ta} vs {tb}",
                    c.name
                );
                assert_eq!(ra.split(':').next(), rb.split(':').next(), "{}", c.name);
            }
            (a, b) => failures.push(format!("{}: gpu {a:?} vs cpu {b:?}", c.name)),
        }
    }
    for (k, d, r) in &measured {
        eprintln!("gpu vs cpu {k:14} abs {d:.2e}  rel {r:.2e}");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// `(metric, abs, rel)`: how far the kernel may be from its f32 twin, which performs the same
/// operations in the same order; they differ where the device contracts `a * b + c` into an
/// FMA or reassociates, and undamped flexible links amplify that over thousands of steps.
/// Set from the differences measured on lavapipe (printed by the test) with a margin of
/// about 4: 5x tighter than the CPU table for joint errors, 10x and more for the rest.
const GPU_TWIN_TOLERANCES: &[(&str, f64, f64)] = &[
    // Measured worst (abs, rel) with the compiled form for the modal links (the kernel's
    // products of invariants against the twin's): 7.6e-6, 9.5e-5
    ("err_max", 1e-6, 4e-4),
    ("err_pct", 1e-4, 4e-4),
    // 8.5e-4, 1.3e-4
    ("paper_err", 1e-4, 5e-4),
    // 4.0e-6, 1.2e-4
    ("tip_err_max", 1e-6, 5e-4),
    ("tip_err_tf", 1e-6, 5e-4),
    // 8.0e-6, 7.2e-5
    ("defl_max", 1e-7, 3e-4),
    // 1.2e-7, 5.5e-7
    ("residual_amp", 5e-7, 2e-6),
    // equal
    ("settle_time", 1e-6, 0.0),
    ("settled", 0.0, 0.0),
    // equal (the torques are the rigid chain's, whose compiled terms have no loop)
    ("tau_peak", 1e-6, 1e-7),
    // equal
    ("tau_rms", 1e-7, 1e-7),
    // 1.5e-4, 2.4e-5: a difference of the positive and negative work, so relatively wider
    ("work_net", 1e-4, 1e-4),
    // 1.3e-2, 2.1e-4
    ("work_pos", 1e-4, 8e-4),
    // 1.2e-7, 5.1e-7
    ("residual_rigid_amp", 5e-7, 2e-6),
    // 1.6e-5, 7.2e-5
    ("defl_ratio_max", 1e-7, 3e-4),
    // 1.5e4, 4.6e-5
    ("stress_max", 1e3, 2e-4),
];

/// The kernel against its f32 twin on the modal structures of the grid (one per actuation
/// mode and the 3-link arm): prints the measured differences per metric and holds them to
/// [`GPU_TWIN_TOLERANCES`].
#[test]
fn gpu_matches_its_f32_twin() {
    let Some(ctx) = gpu() else { return };
    let wanted = [
        "open FF modal",
        "pd FF modal window",
        "prescribed FF modal window",
        "quintic FF modal yield",
        "open RRF modal kinks a rounding error apart",
    ];
    let cases: Vec<Case> = grid()
        .into_iter()
        .filter(|c| wanted.contains(&c.name))
        .collect();
    assert_eq!(cases.len(), wanted.len());
    let jobs: Vec<Packed> = cases
        .iter()
        .map(|c| pack(&c.scenario, c.model).expect("pack"))
        .collect();
    let results = ctx.run(&jobs).expect("gpu run");
    let mut measured = Vec::new();
    let mut failures = Vec::new();
    for ((c, job), r) in cases.iter().zip(&jobs).zip(&results) {
        let got = r.to_model_run(job);
        let want = twin::simulate::<f32>(job, 997);
        assert_eq!(got.outcome, want.outcome, "{}", c.name);
        assert_eq!(got.stats.steps, want.stats.steps, "{} steps", c.name);
        let (a, b) = (
            got.metrics.as_ref().unwrap(),
            want.metrics.as_ref().unwrap(),
        );
        let mut one = Vec::new();
        measure(&mut one, a, b);
        eprintln!(
            "{}: {:?}",
            c.name,
            one.iter()
                .filter(|e| e.1 > 0.0)
                .map(|e| format!("{} {:.1e}/{:.1e}", e.0, e.1, e.2))
                .collect::<Vec<_>>()
        );
        measure(&mut measured, a, b);
        for ((name, x), (_, y)) in flat(a).iter().zip(&flat(b)) {
            let key = key(name);
            let (abs, rel) = GPU_TWIN_TOLERANCES
                .iter()
                .find(|t| t.0 == key)
                .map(|t| (t.1, t.2))
                .unwrap_or_else(|| panic!("no tolerance for {key}"));
            if x == y || (x.is_nan() && y.is_nan()) {
                continue;
            }
            let d = (x - y).abs();
            if d.is_nan() || d > abs + rel * y.abs() {
                failures.push(format!("{}: {name}: gpu {x:e} vs twin {y:e}", c.name));
            }
        }
        assert_eq!(a.yielded, b.yielded, "{}", c.name);
    }
    for (k, d, r) in &measured {
        eprintln!("gpu vs f32 twin {k:14} abs {d:.2e}  rel {r:.2e}");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Several batches, the second dispatch dimension and many short time chunks give the very
/// same numbers as one batch.
#[test]
fn gpu_batching_does_not_change_results() {
    let Some(mut ctx) = gpu() else { return };
    let cases = grid();
    let jobs: Vec<Packed> = cases
        .iter()
        .take(5)
        .map(|c| pack(&c.scenario, c.model).expect("pack"))
        .collect();
    let one = ctx.run(&jobs).expect("gpu run");
    ctx.options.max_groups_x = Some(1);
    ctx.options.max_batch_jobs = Some(2);
    ctx.options.evals_per_dispatch = Some(7);
    let many = ctx.run(&jobs).expect("gpu run, small batches");
    for (k, (a, b)) in one.iter().zip(&many).enumerate() {
        assert_eq!(a.state, b.state, "job {k}");
    }
}

/// lavapipe's loop limiter: a dispatch far longer than its 65535 loop iterations is cut
/// short; the kernel's canary sees it, the batch is rerun with shorter dispatches, and the
/// result is that of safely sized dispatches. (Other adapters have no limiter: no rerun.)
#[test]
fn gpu_canary_reruns_dispatches_cut_short() {
    let Some(mut ctx) = gpu() else { return };
    let lavapipe = ctx.adapter_summary().name.contains("llvmpipe");
    // Full FE with foreshortening: the point form's mass-point loops and the loop Cholesky
    // of 18 coordinates (a modal arm's compiled kernel unrolls nearly every loop).
    let fe = paper_with(&[
        ("simulation.t_end", "0.05"),
        ("simulation.dt", "1.50882e-4"),
        ("simulation.sample_dt", "0.01"),
    ]);
    let jobs = vec![pack(&fe, "FF").expect("pack")];
    let safe = ctx.run(&jobs).expect("gpu run");
    let before = ctx.canary_reruns();
    assert_eq!(before, 0, "the default dispatch size tripped the canary");
    // 8000 evaluations in one dispatch (the whole run): over 1000 loop iterations each.
    ctx.options.evals_per_dispatch = Some(8000);
    let long = ctx.run(&jobs).expect("gpu run, long dispatches");
    let reruns = ctx.canary_reruns() - before;
    eprintln!("canary reruns: {reruns}");
    if lavapipe {
        assert!(
            reruns > 0,
            "lavapipe should have cut an 8000-evaluation dispatch"
        );
    } else {
        assert_eq!(reruns, 0);
    }
    assert_eq!(safe[0].state, long[0].state);
}

#[test]
fn backend_choice_parses() {
    use flexsweep::backend::BackendChoice;
    assert_eq!("auto".parse::<BackendChoice>(), Ok(BackendChoice::Auto));
    assert_eq!("gpu".parse::<BackendChoice>(), Ok(BackendChoice::Gpu));
    assert_eq!("cpu".parse::<BackendChoice>(), Ok(BackendChoice::Cpu));
    assert!("cuda".parse::<BackendChoice>().is_err());
}

/// Jobs the kernel cannot take run on the CPU; the rest on the GPU; results in job order.
#[test]
fn backend_routes_unsupported_jobs_to_the_cpu() {
    let Some(ctx) = gpu() else { return };
    let modal = short_modal(&[("simulation.t_end", "0.1")]);
    let dopri = paper_with(&[
        ("simulation.integrator", "dopri5"),
        ("simulation.t_end", "0.1"),
    ]);
    let jobs = [(&modal, "RF"), (&dopri, "RR"), (&modal, "RX")];
    let (runs, report) = flexsweep::backend::run_jobs_on(Some(&ctx), &jobs);
    eprintln!("{report:?}");
    assert_eq!((report.gpu_jobs, report.cpu_jobs), (1, 2));
    let rf = runs[0].as_ref().expect("RF on the GPU");
    assert_eq!(rf.model, "RF");
    let want = cpu(&modal, "RF");
    within_tolerances(rf.metrics.as_ref().unwrap(), want.metrics.as_ref().unwrap())
        .expect("RF within tolerances");
    assert!(
        runs[1].as_ref().is_ok_and(|r| r.stats.dt.is_none()),
        "dopri5 ran on the CPU"
    );
    assert!(runs[2].is_err(), "a bad model is the CPU path's error");
}

/// `sweep bench` in miniature, for measuring by hand (not run by default):
/// `WGPU_BACKEND=vulkan BENCH_POINTS=64 cargo test --release --test gpu bench -- --ignored --nocapture`
#[test]
#[ignore]
fn bench_table() {
    use flexsweep::backend::{bench_cases, bench_cpu, bench_gpu, bench_grid};
    let points: usize = std::env::var("BENCH_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    let t_end = std::env::var("BENCH_T_END").unwrap_or_else(|_| "0.6".into());
    let ctx = gpu();
    let threads = rayon::current_num_threads();
    for (label, sets) in bench_cases() {
        let mut sets: Vec<(&str, &str)> =
            sets.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
        sets.push(("simulation.t_end", &t_end));
        let base = paper_with(&sets);
        let grid = bench_grid(&base, points).expect("bench grid");
        let mut rows = vec![bench_cpu(&grid, "FF", 1).expect("cpu 1")];
        if threads > 1 {
            rows.push(bench_cpu(&grid, "FF", threads).expect("cpu all"));
        }
        if let Some(ctx) = &ctx {
            rows.push(bench_gpu(ctx, &grid, "FF").expect("gpu"));
        }
        for r in rows {
            eprintln!(
                "{label:14} {:40} {:>7} pts {:>8.2} s {:>10.1} sims/s {:>12.3e} steps*sims/s  failed {}",
                r.backend, r.points, r.seconds, r.sims_per_s, r.steps_per_s, r.failed
            );
        }
    }
}

/// Warm GPU throughput on the bench's modal grid, for measuring by hand (not run by default):
/// `WGPU_BACKEND=vulkan BENCH_POINTS=256 cargo test --release --test gpu warm_throughput -- --ignored --nocapture`
#[test]
#[ignore]
fn warm_throughput() {
    use flexsweep::backend::{bench_cases, bench_grid};
    let Some(ctx) = gpu() else { return };
    let points: usize = std::env::var("BENCH_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256);
    let (_, sets) = bench_cases()
        .into_iter()
        .find(|(n, _)| n.contains("modes"))
        .expect("modes case");
    let sets: Vec<(&str, &str)> = sets.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
    let grid = bench_grid(&paper_with(&sets), points).expect("grid");
    let jobs: Vec<Packed> = grid.iter().map(|s| pack(s, "FF").expect("pack")).collect();
    let t0 = std::time::Instant::now();
    ctx.run(&jobs[..1]).expect("warm-up");
    eprintln!("compile + 1 job: {:.2} s", t0.elapsed().as_secs_f64());
    let t0 = std::time::Instant::now();
    let out = ctx.run(&jobs).expect("gpu run");
    let secs = t0.elapsed().as_secs_f64();
    let steps: usize = out
        .iter()
        .zip(&jobs)
        .map(|(r, j)| r.to_model_run(j).stats.steps)
        .sum();
    eprintln!(
        "{} jobs, {:.2} s, {:.3e} steps x sims/s, canary reruns {}",
        jobs.len(),
        secs,
        steps as f64 / secs,
        ctx.canary_reruns()
    );
}
