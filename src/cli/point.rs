//! `sweep simulate` and `sweep modes`: one point of a study, its metrics tables, series,
//! figures, natural frequencies and Campbell diagram, printed.

use super::{gpu_context, load, warn_about, Backend, Failure};
use flexsweep::arm::{modes, Chain};
use flexsweep::config::Kinematics;
use flexsweep::metrics::DomainMetric;
use flexsweep::output;
use flexsweep::simulate::{domain_of, parse_model, Scenario};
use flexsweep::trajectory::sig;
use std::path::PathBuf;

pub fn run_simulate(
    file: &std::path::Path,
    models: &[String],
    sets: &[String],
    series: Option<PathBuf>,
    plot: Option<PathBuf>,
    backend: Backend,
) -> Result<(), Failure> {
    let cfg = load(file, sets)?;
    warn_about(&cfg);
    if cfg.grid.is_some() {
        eprintln!("note: the [grid] table is ignored by `simulate` (use `sweep run`)");
    }
    let scenario = Scenario::from_config(&cfg).map_err(Failure::input)?;
    let n = cfg.arm.links.len();
    let models = if models.is_empty() {
        cfg.simulation.models.clone()
    } else {
        models.to_vec()
    };
    for m in &models {
        parse_model(m, n).map_err(Failure::input)?;
    }
    let record = series.is_some() || plot.is_some();
    let gpu = if record {
        if backend == Backend::Gpu {
            eprintln!("note: time series come from the CPU path; simulating on the CPU");
        }
        None
    } else {
        gpu_context(backend)?
    };
    let mut runs = Vec::with_capacity(models.len());
    for m in &models {
        let packed = gpu.as_ref().and_then(|ctx| {
            flexsweep::backend::packed::pack(&scenario, m)
                .ok()
                .map(|p| (ctx, p))
        });
        let run = match packed {
            Some((ctx, job)) => {
                let mut results = ctx
                    .run(std::slice::from_ref(&job))
                    .map_err(Failure::runtime)?;
                let run = match results.pop() {
                    Some(r) => r.to_model_run(&job),
                    None => return Err(Failure::runtime("the GPU returned no result")),
                };
                if let Some(what) = f32_untrusted(&run) {
                    eprintln!("{}", f32_note(m, what));
                }
                run
            }
            None => scenario.simulate(m, record).map_err(Failure::runtime)?,
        };
        runs.push(run);
    }
    print!("{}", output::metrics_table(&runs));
    let metric = DomainMetric::parse(&cfg.metrics.domain_metric).ok_or_else(|| {
        Failure::input(format!(
            "metrics.domain_metric `{}` is unknown",
            cfg.metrics.domain_metric
        ))
    })?;
    if let Some(d) = domain_of(&runs, n, metric, cfg.metrics.eps) {
        println!(
            "{}",
            output::domain_line(&d, &cfg.metrics.domain_metric, cfg.metrics.eps)
        );
    }
    // A point with exact links is shown beside the same point with floating ones, for the
    // models that bend an exact link (the floating runs are the fast compiled form, on the CPU).
    let exact_models: Vec<usize> = (0..models.len())
        .filter(|&i| {
            let flexible = parse_model(&models[i], n).unwrap_or_default();
            (0..n).any(|l| flexible[l] && cfg.arm.links[l].kinematics == Kinematics::Exact)
        })
        .collect();
    if !exact_models.is_empty() {
        let mut floating_cfg = cfg.clone();
        for l in &mut floating_cfg.arm.links {
            l.kinematics = Kinematics::Floating;
        }
        let floating = Scenario::from_config(&floating_cfg).map_err(Failure::input)?;
        let mut pairs_exact = vec![];
        let mut pairs_floating = vec![];
        for &i in &exact_models {
            pairs_floating.push(
                floating
                    .simulate(&models[i], false)
                    .map_err(Failure::runtime)?,
            );
            pairs_exact.push(runs[i].clone());
        }
        print!(
            "{}",
            output::kinematics_table(&pairs_exact, &pairs_floating)
        );
    }
    if let Some(path) = series {
        let f = std::fs::File::create(&path).map_err(|e| {
            Failure::runtime(format!("cannot write series {}: {e}", path.display()))
        })?;
        output::write_series(std::io::BufWriter::new(f), n, &runs)
            .map_err(|e| Failure::runtime(format!("writing series {}: {e}", path.display())))?;
        eprintln!("series written to {}", path.display());
    }
    if let Some(path) = plot {
        output::pictures::draw_point_figures(&runs, n, &path).map_err(Failure::runtime)?;
        eprintln!("figures written to {}", path.display());
    }
    Ok(())
}

/// Why a GPU (f32) run is not to be taken as the f64 result: it diverged or went beyond the
/// model's validity, where the arm is chaotic and f32 and f64 differ (the rule by which
/// `sweep run` redoes such runs on the CPU).
pub fn f32_untrusted(run: &flexsweep::simulate::ModelRun) -> Option<&'static str> {
    match (&run.outcome, &run.metrics) {
        (flexsweep::simulate::Outcome::Diverged { .. }, _) => Some("diverged"),
        (_, Some(m)) if m.beyond_validity => Some("went beyond validity"),
        _ => None,
    }
}

/// The one-line note `simulate` prints for such a run.
pub fn f32_note(model: &str, what: &str) -> String {
    format!(
        "note: model {model} ran on the GPU in f32 and {what}: there f32 and f64 differ \
         (`sweep run` redoes such runs on the CPU); for the f64 result use --backend cpu"
    )
}

pub fn run_modes(file: &std::path::Path, sets: &[String]) -> Result<(), Failure> {
    let cfg = load(file, sets)?;
    let scenario = Scenario::from_config(&cfg).map_err(Failure::input)?;
    let arm = &scenario.arm;
    let n = arm.links.len();
    let hz = |w: f64| w / (2.0 * std::f64::consts::PI);
    println!("clamped-free links with their tip loads (full FE):");
    for i in 0..n {
        let (m, j) = arm.tip_load(i);
        let w = modes::link_frequencies(arm, i);
        let shown: Vec<String> = w
            .iter()
            .take(4)
            .map(|w| format!("{w:.3} rad/s ({:.3} Hz)", hz(*w)))
            .collect();
        println!(
            "  link {} (tip mass {} kg, tip inertia {} kg m^2): {}",
            i + 1,
            sig(m),
            sig(j),
            shown.join(", ")
        );
    }
    let ff = Chain::new(arm, &vec![true; n]);
    let x0 = scenario
        .initial_coordinates(&ff)
        .map_err(Failure::runtime)?;
    for (label, locked) in [("joints locked", true), ("joints free", false)] {
        let w = modes::linearised_frequencies(&ff, &x0, locked);
        let shown: Vec<String> = w
            .iter()
            .take(6)
            .map(|w| format!("{w:.3} ({:.3} Hz)", hz(*w)))
            .collect();
        println!(
            "arm at q_start, all links flexible, {label}: {} ... highest {:.1} rad/s",
            shown.join(", "),
            w.last().copied().unwrap_or(0.0)
        );
    }
    if ff.g != 0.0 {
        // The lines above leave gravity's geometric stiffness out (the elastic K about the sag).
        if let Some((w, _)) = flexsweep::arm::spin::at_rest_with_gravity(&ff, &x0) {
            let shown: Vec<String> = w
                .iter()
                .take(6)
                .map(|m| match m.oscillatory {
                    true => format!("{:.3} ({:.3} Hz)", m.omega, hz(m.omega)),
                    false => "non-oscillatory".to_string(),
                })
                .collect();
            println!(
                "arm at q_start, all links flexible, joints locked, with gravity's geometric \
                 stiffness: {}",
                shown.join(", ")
            );
        }
    }
    Ok(())
}

pub fn run_spin_modes(
    file: &std::path::Path,
    sets: &[String],
    spin: &str,
    free: bool,
    out: Option<PathBuf>,
    plot: Option<PathBuf>,
) -> Result<(), Failure> {
    use flexsweep::arm::spin;
    use flexsweep::output::campbell::{self, CampbellRow, Excitation};
    let spins = spin::parse_spin_list(spin).map_err(Failure::input)?;
    if let Some(p) = &plot {
        output::plot::Format::from_path(p).map_err(Failure::input)?;
    }
    let cfg = load(file, sets)?;
    let scenario = Scenario::from_config(&cfg).map_err(Failure::input)?;
    let n = scenario.arm.links.len();
    let (chain, dropped) = spin::spin_chain(&scenario.arm, &vec![true; n]);
    if dropped {
        println!(
            "note: g = {} m/s^2 taken as 0: steady rotation under gravity has no relative equilibrium",
            scenario.arm.g
        );
    }
    let mut x_start = vec![0.0; chain.ndof];
    x_start[..n].copy_from_slice(scenario.trajectory.q_start());
    let joints = if free {
        "joints 2.. free"
    } else {
        "joints 2.. locked"
    };
    println!(
        "arm spinning about joint 1, all links flexible, {joints} at q_start (rad/s, Hz in brackets):"
    );
    let hz = |w: f64| w / std::f64::consts::TAU;
    let mut rows = Vec::with_capacity(spins.len());
    for (w, point) in spins
        .iter()
        .zip(spin::campbell(&chain, &x_start, &spins, free))
    {
        match &point {
            Ok(p) => {
                let shown: Vec<String> = p
                    .modes
                    .iter()
                    .take(6)
                    .map(|m| {
                        if m.oscillatory {
                            format!("{:.3} ({:.3})", m.omega, hz(m.omega))
                        } else {
                            "non-oscillatory".to_string()
                        }
                    })
                    .collect();
                let defl: Vec<String> = p
                    .tip_deflection
                    .iter()
                    .map(|d| format!("{:.2}", d * 1e3))
                    .collect();
                let unstable = if p.max_growth > 1e-6 * p.modes.last().map_or(1.0, |m| m.omega) {
                    format!("; unstable, growth {:.3} 1/s", p.max_growth)
                } else {
                    String::new()
                };
                let beyond = p
                    .tip_deflection
                    .iter()
                    .zip(&chain.links)
                    .any(|(d, l)| d.abs() > scenario.validity_ratio * l.length);
                let beyond = if beyond {
                    "; beyond the model's validity"
                } else {
                    ""
                };
                println!(
                    "  W = {w:.3}: {}  [tip deflections {} mm{unstable}{beyond}]",
                    shown.join(", "),
                    defl.join(", ")
                );
            }
            Err(e) => println!("  W = {w:.3}: {e}"),
        }
        rows.push(CampbellRow {
            spin: *w,
            modes: point.map(|p| p.modes).map_err(|e| e.to_string()),
        });
    }
    if let Some(path) = &out {
        campbell::write_campbell_csv(&rows, path).map_err(Failure::runtime)?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &plot {
        // The trapezoid's acceleration phase excites near 2 pi / t_acc.
        let mut t_accs: Vec<f64> = scenario
            .trajectory
            .trapezoid()
            .map(|t| t.iter().filter(|j| j.vm > 0.0).map(|j| j.t_acc).collect())
            .unwrap_or_default();
        t_accs.sort_by(f64::total_cmp);
        t_accs.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs());
        let excitations: Vec<Excitation> = t_accs
            .iter()
            .map(|t| Excitation {
                label: format!(
                    "2\u{3c0}/t_acc = {:.1} rad/s (t_acc {t:.3} s)",
                    std::f64::consts::TAU / t
                ),
                omega: std::f64::consts::TAU / t,
            })
            .collect();
        let name = file
            .file_name()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned());
        let title = format!("Campbell diagram: {name}, all links flexible, {joints}, g = 0");
        campbell::draw_campbell(&rows, &excitations, &title, path).map_err(Failure::runtime)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
