//! The config schema, `--set` overrides and the messages of bad input.

use std::path::{Path, PathBuf};

use flexsweep::config::{
    apply_set, default_models, from_table, parse_model, parse_set, ActuationMode, Config,
    ConfigError, InitialState, IntegratorKind, OneOrMany, Profile, StepSize, DOMAIN_METRICS,
};

/// The paper's case study, as a user would write it.
const CASE: &str = r#"[arm]
g = 9.81
payload_ratio = 0.0
[[arm.links]]            # link 1 (base)
length = 0.5
E = 2.0e11
I = 9.0e-11
rho = 7800.0
area = 1.2e-4
elements = 4
zeta = 0.0
[[arm.links]]            # link 2
length = 0.5
E = 2.0e11
I = 9.0e-11
rho = 7800.0
area = 1.2e-4
elements = 4
[[arm.joints]]
kf = 0.1
[[arm.joints]]
kf = 0.1
motor_mass = 0.12        # carried at the tip of the link before this joint
[trajectory]
profile = "trapezoidal"
q_start = [0.0, 0.0]
q_end = [1.5707963267948966, 1.5707963267948966]
t_f = 0.6
vm = 4.7124
[actuation]
mode = "open_loop"
[simulation]
models = ["RR", "RF", "FF"]
t_end = 0.6
integrator = "rk4"
dt = "auto"
initial = "static"
"#;

const ORIGIN: &str = "case.toml";

fn sets(pairs: &[&str]) -> Vec<(String, String)> {
    pairs.iter().map(|s| parse_set(s).unwrap()).collect()
}

fn load(text: &str, overrides: &[&str]) -> Result<Config, ConfigError> {
    Config::from_toml_str(text, ORIGIN, Path::new("/studies"), &sets(overrides))
}

fn load_case(overrides: &[&str]) -> Config {
    load(CASE, overrides).unwrap_or_else(|e| panic!("{e}"))
}

/// The message of a document that must fail.
fn message(text: &str, overrides: &[&str]) -> String {
    match load(text, overrides) {
        Ok(_) => panic!("expected an error for overrides {overrides:?}"),
        Err(e) => {
            assert!(e.is_bad_input());
            let msg = e.to_string();
            println!("{msg}");
            msg
        }
    }
}

/// 1-based line of the only line of `text` that contains `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    let hits: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.contains(needle))
        .map(|(i, _)| i + 1)
        .collect();
    assert_eq!(hits.len(), 1, "`{needle}` must occur once: {hits:?}");
    hits[0]
}

/// `text` with the `nth` (from 0) occurrence of `from` replaced by `to`.
fn replace_nth(text: &str, from: &str, to: &str, nth: usize) -> String {
    let (at, _) = text
        .match_indices(from)
        .nth(nth)
        .unwrap_or_else(|| panic!("no occurrence {nth} of `{from}`"));
    format!("{}{}{}", &text[..at], to, &text[at + from.len()..])
}

fn assert_contains(msg: &str, parts: &[&str]) {
    for part in parts {
        assert!(msg.contains(part), "`{part}` missing from: {msg}");
    }
}

#[test]
fn case_study_parses_with_its_values() {
    let c = load_case(&[]);
    assert_eq!(c.n_links(), 2);
    assert_eq!(c.arm.g, 9.81);
    assert_eq!(c.arm.payload_ratio, Some(0.0));
    assert_eq!(c.arm.payload_mass, None);
    for link in &c.arm.links {
        assert_eq!(link.length, 0.5);
        assert_eq!(link.e_modulus, 2.0e11);
        assert_eq!(link.i_area, Some(9.0e-11));
        assert_eq!(link.resolved_i(), 9.0e-11);
        assert_eq!(link.rho, 7800.0);
        assert_eq!(link.area, Some(1.2e-4));
        assert_eq!(link.resolved_area(), 1.2e-4);
        assert_eq!(link.section, None);
        assert_eq!(link.elements, 4);
        assert_eq!(link.zeta, 0.0);
    }
    assert_eq!(c.arm.joints[0].kf, 0.1);
    assert_eq!(c.arm.joints[0].motor_mass, 0.0);
    assert_eq!(c.arm.joints[1].kf, 0.1);
    assert_eq!(c.arm.joints[1].motor_mass, 0.12);
    assert_eq!(c.trajectory.profile, Profile::Trapezoidal);
    assert_eq!(c.trajectory.q_start, vec![0.0, 0.0]);
    assert_eq!(
        c.trajectory.q_end,
        vec![std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2]
    );
    assert_eq!(c.trajectory.t_f, Some(OneOrMany::One(0.6)));
    assert_eq!(c.trajectory.vm, Some(OneOrMany::One(4.7124)));
    assert_eq!(c.trajectory.t_acc, None);
    assert_eq!(c.actuation.mode, ActuationMode::OpenLoop);
    assert_eq!(c.simulation.models, vec!["RR", "RF", "FF"]);
    assert_eq!(c.simulation.t_end, Some(0.6));
    assert_eq!(c.simulation.integrator, IntegratorKind::Rk4);
    assert_eq!(c.simulation.dt, StepSize::default());
    assert_eq!(c.simulation.initial, InitialState::Static);
    assert_eq!(c.base_dir, PathBuf::from("/studies"));
    assert_eq!(c.grid, None);
    assert_eq!(c.output, None);
}

#[test]
fn defaults_are_applied() {
    let c = load_case(&[]);
    let link = &c.arm.links[1];
    assert_eq!(link.zeta, 0.0);
    assert_eq!(link.modes, None);
    assert_eq!(link.outer_fibre, None);
    assert_eq!(link.yield_strength, None);
    assert_eq!(c.arm.payload_inertia, 0.0);
    assert!(c.arm.foreshortening);
    let j = &c.arm.joints[1];
    assert_eq!(
        (j.friction, j.motor_inertia, j.hub_inertia),
        (0.0, 0.0, 0.0)
    );
    assert_eq!(c.actuation.kp, None);
    assert_eq!(c.actuation.kd, None);
    let sim = &c.simulation;
    assert_eq!(sim.dt_safety, 0.2);
    assert_eq!(sim.rtol, 1e-8);
    assert_eq!(sim.atol, 1e-10);
    assert_eq!(sim.sample_dt, 1e-3);
    assert_eq!(sim.max_steps, 50_000_000);
    assert_eq!(c.metrics.settle_band, 1e-3);
    assert_eq!(c.metrics.domain_metric, "err_pct");
    assert_eq!(c.metrics.eps, 1.0);
    assert!(DOMAIN_METRICS.contains(&"err_pct"));
}

#[test]
fn sections_left_out_take_their_defaults() {
    let minimal = r#"
[arm]
links = [{ length = 1, E = 1, I = 1, rho = 1, area = 1 }]
joints = [{}]
[trajectory]
q_start = [0]
q_end = [1]
t_f = 1
t_acc = 0.25
"#;
    let c = load(minimal, &[]).unwrap();
    assert_eq!(c.arm.g, 9.81);
    assert_eq!(c.arm.links[0].elements, 4);
    assert_eq!(c.arm.links[0].e_modulus, 1.0);
    assert_eq!(c.trajectory.t_acc, Some(OneOrMany::One(0.25)));
    assert_eq!(c.actuation, Default::default());
    assert_eq!(c.metrics, Default::default());
    // The model set follows the link count when the file does not give it.
    assert_eq!(c.simulation.models, vec!["R", "F"]);
    let mut sim = c.simulation.clone();
    sim.models = vec!["RR".into(), "RF".into(), "FF".into()];
    assert_eq!(sim, Default::default());
}

#[test]
fn default_models_generalise_the_paper() {
    assert_eq!(default_models(1), vec!["R", "F"]);
    assert_eq!(default_models(2), vec!["RR", "RF", "FF"]);
    assert_eq!(default_models(3), vec!["RRR", "RRF", "FFF"]);
}

#[test]
fn set_overrides_reach_their_keys() {
    let c = load_case(&[
        "trajectory.vm=3.4558",
        "arm.links.1.E=1e12",
        "simulation.dt=1e-5",
        "arm.joints.0.kf=0",
        "trajectory.q_end.1=1.0",
    ]);
    assert_eq!(c.trajectory.vm, Some(OneOrMany::One(3.4558)));
    assert_eq!(c.arm.links[1].e_modulus, 1e12);
    assert_eq!(c.arm.links[0].e_modulus, 2e11);
    assert_eq!(c.simulation.dt, StepSize::Fixed(1e-5));
    assert_eq!(c.arm.joints[0].kf, 0.0);
    assert_eq!(c.arm.joints[1].kf, 0.1);
    assert_eq!(c.trajectory.q_end, vec![std::f64::consts::FRAC_PI_2, 1.0]);
}

#[test]
fn set_reads_bare_words_integers_and_arrays() {
    let c = load_case(&[
        "simulation.dt=1e-5",
        "simulation.dt=auto",
        "simulation.integrator=dopri5",
        "arm.links.0.E=200000000000",
        "arm.links.0.elements=8",
        "arm.links.0.modes=3",
        "trajectory.vm=[4, 4.5]",
        "actuation.mode=pd",
        "actuation.kp=[100, 50]",
        "actuation.kd=2",
        "metrics.eps=2",
    ]);
    assert_eq!(c.simulation.dt, StepSize::default());
    assert_eq!(c.simulation.integrator, IntegratorKind::Dopri5);
    assert_eq!(c.arm.links[0].e_modulus, 2e11);
    assert_eq!(c.arm.links[0].elements, 8);
    assert_eq!(c.arm.links[0].modes, Some(3));
    assert_eq!(c.trajectory.vm, Some(OneOrMany::Many(vec![4.0, 4.5])));
    assert_eq!(c.actuation.mode, ActuationMode::Pd);
    assert_eq!(
        c.actuation.kp.as_ref().unwrap().per_joint(2),
        Some(vec![100.0, 50.0])
    );
    assert_eq!(
        c.actuation.kd.as_ref().unwrap().per_joint(2),
        Some(vec![2.0, 2.0])
    );
    assert_eq!(c.metrics.eps, 2.0);
}

#[test]
fn integers_in_the_file_are_numbers() {
    let text = CASE
        .replace("E = 2.0e11", "E = 200000000000")
        .replace("kf = 0.1", "kf = 0")
        .replace("q_start = [0.0, 0.0]", "q_start = [0, 0]");
    let c = load(&text, &[]).unwrap();
    assert_eq!(c.arm.links[1].e_modulus, 2e11);
    assert_eq!(c.arm.joints[1].kf, 0.0);
    assert_eq!(c.trajectory.q_start, vec![0.0, 0.0]);
}

#[test]
fn dormand_prince_is_an_alias_of_dopri5() {
    let c = load_case(&["simulation.integrator=dormand_prince"]);
    assert_eq!(c.simulation.integrator, IntegratorKind::Dopri5);
}

#[test]
fn grid_and_output_tables_are_kept_as_written() {
    let text = format!(
        "{CASE}[grid]\n\"trajectory.vm\" = [3.4558, 4.0841, 4.7124]\nnested = {{ anything = \"goes\", n = 3 }}\n[output]\ndir = \"out\"\n"
    );
    let c = load(&text, &[]).unwrap();
    let grid = c.grid.as_ref().unwrap();
    assert_eq!(grid["trajectory.vm"].as_array().unwrap().len(), 3);
    assert_eq!(grid["nested"]["anything"].as_str(), Some("goes"));
    assert_eq!(grid["nested"]["n"].as_integer(), Some(3));
    assert_eq!(c.output.as_ref().unwrap()["dir"].as_str(), Some("out"));
}

#[test]
fn a_config_survives_a_round_trip_through_toml() {
    let c = load_case(&[
        "arm.links.0.modes=2",
        "actuation.mode=pd",
        "actuation.kp=1",
        "actuation.kd=[1, 2]",
    ]);
    let text = toml::to_string(&c).unwrap();
    let again = load(&text, &[]).unwrap();
    assert_eq!(again, c);
}

#[test]
fn load_reads_a_file_and_anchors_relative_paths() {
    let dir = std::env::temp_dir().join(format!("flexsweep-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("table.toml");
    let text = CASE.replace(
        "profile = \"trapezoidal\"",
        "profile = \"table\"\nfile = \"ref.csv\"",
    );
    std::fs::write(&path, text).unwrap();
    let c = Config::load(&path, &[]).unwrap();
    assert_eq!(c.trajectory.profile, Profile::Table);
    assert_eq!(c.base_dir, dir);
    assert_eq!(c.trajectory_file(), Some(dir.join("ref.csv")));
    std::fs::remove_dir_all(&dir).unwrap();

    let err = Config::load(&dir.join("missing.toml"), &[]).unwrap_err();
    assert!(err.is_bad_input());
    assert_contains(
        &err.to_string(),
        &["cannot read config file", "missing.toml"],
    );
}

#[test]
fn apply_set_on_a_table_and_from_table() {
    let mut doc: toml::Table = CASE.parse().unwrap();
    apply_set(&mut doc, "arm.links.1.E", "1e12").unwrap();
    apply_set(&mut doc, "arm.payload_ratio", "0.5").unwrap();
    let c = from_table(doc.clone(), Path::new(".")).unwrap();
    assert_eq!(c.arm.links[1].e_modulus, 1e12);
    assert_eq!(c.arm.payload_ratio, Some(0.5));

    // Without the file text, errors still name the key path (but no line).
    apply_set(&mut doc, "arm.links.0.rho", "-3").unwrap();
    let msg = from_table(doc, Path::new(".")).unwrap_err().to_string();
    assert_eq!(msg, "arm.links[0].rho = -3: must be > 0 (density, kg/m^3)");
}

#[test]
fn parse_set_splits_at_the_first_equals() {
    assert_eq!(
        parse_set("simulation.integrator = rk4").unwrap(),
        ("simulation.integrator".to_string(), "rk4".to_string())
    );
    assert_eq!(
        parse_set("a.b=\"x=y\"").unwrap(),
        ("a.b".to_string(), "\"x=y\"".to_string())
    );
    for bad in ["trajectory.vm", "=3", "trajectory.vm="] {
        let err = parse_set(bad).unwrap_err();
        assert!(err.is_bad_input());
        assert_contains(&err.to_string(), &["--set", bad]);
    }
}

#[test]
fn parse_model_cases() {
    assert_eq!(parse_model("RR", 2).unwrap(), vec![false, false]);
    assert_eq!(parse_model("RF", 2).unwrap(), vec![false, true]);
    assert_eq!(parse_model("FR", 2).unwrap(), vec![true, false]);
    assert_eq!(parse_model("F", 1).unwrap(), vec![true]);
    assert_eq!(
        parse_model("RRFF", 4).unwrap(),
        vec![false, false, true, true]
    );
    let msg = |m: &str, n: usize| parse_model(m, n).unwrap_err().to_string();
    assert_eq!(msg("RFF", 2), "model `RFF` names 3 links but the arm has 2");
    assert_eq!(
        msg("RFX", 3),
        "model `RFX`: letter `X` at position 3 is not R (rigid) or F (flexible)"
    );
    assert_contains(&msg("rf", 2), &["letter `r` at position 1"]);
    assert_contains(&msg("", 2), &["empty"]);
    assert_contains(&msg("RFRFR", 5), &["names 5 links; at most 4"]);
}

// ---------------------------------------------------------------------------------------------
// Bad input: each message names what and where.
// ---------------------------------------------------------------------------------------------

#[test]
fn syntax_error_names_file_line_and_column() {
    let text = CASE.replace("vm = 4.7124", "vm = 4.7124 rad/s");
    let msg = message(&text, &[]);
    let line = line_of(CASE, "vm = 4.7124");
    assert_contains(
        &msg,
        &[&format!(
            "case.toml, line {line}, column 6: TOML syntax error: string values must be quoted"
        )],
    );
    let msg = message("[arm\n", &[]);
    assert_contains(&msg, &["case.toml, line 1, column 5"]);
}

#[test]
fn unknown_key_names_key_table_line_and_suggestion() {
    let text = replace_nth(CASE, "length = 0.5", "lenght = 0.5", 1);
    let msg = message(&text, &[]);
    let line = line_of(CASE, "# link 2") + 1;
    assert_eq!(
        msg,
        format!("case.toml, line {line}: unknown key `lenght` in `arm.links[1]`; did you mean `length`?")
    );
    assert_eq!(line, 13);

    let msg = message(&CASE.replace("[simulation]", "[simulaton]"), &[]);
    assert_contains(
        &msg,
        &[
            &format!("line {}", line_of(CASE, "[simulation]")),
            "unknown key `simulaton` at the top level",
            "did you mean `simulation`?",
        ],
    );

    let msg = message(CASE, &["simulation.dt_saftey=0.1"]);
    assert_eq!(
        msg,
        "--set `simulation.dt_saftey=0.1`: unknown key `dt_saftey` in `simulation`; did you mean `dt_safety`?"
    );

    // Far from any allowed key: the allowed ones are listed.
    let msg = message(CASE, &["actuation.zzz=1"]);
    assert_contains(
        &msg,
        &[
            "unknown key `zzz` in `actuation`",
            "allowed: `mode`, `kp`, `kd`",
        ],
    );
}

#[test]
fn wrong_type_names_path_and_expected_type() {
    let text = replace_nth(CASE, "E = 2.0e11", "E = \"steel\"", 0);
    let msg = message(&text, &[]);
    assert_eq!(
        msg,
        format!(
            "case.toml, line {}: arm.links[0].E: invalid type: string \"steel\", expected a number",
            line_of(CASE, "# link 1") + 2
        )
    );
    let msg = message(CASE, &["arm.links.1.elements=4.0"]);
    assert_contains(
        &msg,
        &[
            "--set `arm.links.1.elements=4.0`",
            "arm.links[1].elements",
            "expected a whole number",
        ],
    );
    let msg = message(CASE, &["arm.foreshortening=1"]);
    assert_contains(&msg, &["arm.foreshortening", "expected a boolean"]);
}

#[test]
fn missing_key_names_its_table_and_line() {
    let text = replace_nth(CASE, "length = 0.5\n", "", 1);
    let msg = message(&text, &[]);
    assert_eq!(
        msg,
        format!(
            "case.toml, line {}: arm.links[1]: missing field `length`",
            line_of(CASE, "# link 2")
        )
    );
}

#[test]
fn missing_section_is_reported_at_the_top_level() {
    let msg = message("[trajectory]\nq_start = [0]\n", &[]);
    assert_eq!(msg, "case.toml: top level: missing field `arm`");
}

#[test]
fn unknown_variant_suggests_the_allowed_one() {
    let msg = message(&CASE.replace("\"trapezoidal\"", "\"trapezoid\""), &[]);
    assert_contains(
        &msg,
        &[
            &format!("line {}", line_of(CASE, "profile =")),
            "trajectory.profile",
            "unknown variant `trapezoid`",
            "did you mean `trapezoidal`?",
        ],
    );
    let msg = message(CASE, &["simulation.integrator=rk45"]);
    assert_contains(
        &msg,
        &[
            "--set `simulation.integrator=rk45`",
            "unknown variant `rk45`",
            "`rk4`",
        ],
    );
}

#[test]
fn negative_modulus_names_path_value_rule_and_line() {
    let msg = message(&replace_nth(CASE, "E = 2.0e11", "E = -1", 0), &[]);
    assert_eq!(
        msg,
        "case.toml, line 6: arm.links[0].E = -1: must be > 0 (Young's modulus, N/m^2)"
    );
    let msg = message(CASE, &["arm.links.1.E=-1"]);
    assert_eq!(
        msg,
        "--set `arm.links.1.E=-1`: arm.links[1].E = -1: must be > 0 (Young's modulus, N/m^2)"
    );
}

#[test]
fn element_and_mode_counts_are_checked() {
    let msg = message(&replace_nth(CASE, "elements = 4", "elements = 0", 0), &[]);
    assert_eq!(
        msg,
        "case.toml, line 10: arm.links[0].elements = 0: must be between 1 and 32 (beam elements per link)"
    );
    let msg = message(CASE, &["arm.links.1.modes=9"]);
    assert_eq!(
        msg,
        "--set `arm.links.1.modes=9`: arm.links[1].modes = 9: must be between 1 and 2 * elements = 8 (the link's elastic DOFs)"
    );
    let msg = message(CASE, &["arm.links.0.zeta=1"]);
    assert_contains(&msg, &["arm.links[0].zeta = 1: must be >= 0 and < 1"]);
}

#[test]
fn joint_count_must_match_link_count() {
    let text = CASE.replace("[[arm.joints]]\nkf = 0.1\n[[arm.joints]]", "[[arm.joints]]");
    let msg = message(&text, &[]);
    assert_eq!(
        msg,
        format!(
            "case.toml, line {}: arm.joints: 1 [[arm.joints]] for 2 [[arm.links]]; give one joint per link",
            line_of(&text, "[[arm.joints]]")
        )
    );
}

#[test]
fn at_most_four_links() {
    let link =
        "[[arm.links]]\nlength = 0.5\nE = 2.0e11\nI = 9.0e-11\nrho = 7800.0\narea = 1.2e-4\n";
    let text = CASE.replacen(
        "[[arm.joints]]",
        &format!("{link}{link}{link}[[arm.joints]]"),
        1,
    );
    let msg = message(&text, &[]);
    assert_contains(
        &msg,
        &["case.toml, line 4: arm.links: the arm has 5 links; at most 4 are supported"],
    );
}

#[test]
fn models_must_fit_the_arm() {
    let line = line_of(CASE, "models =");
    let msg = message(&CASE.replace("\"RF\", \"FF\"", "\"RFX\", \"FF\""), &[]);
    assert_eq!(
        msg,
        format!("case.toml, line {line}: simulation.models[1]: model `RFX`: letter `X` at position 3 is not R (rigid) or F (flexible)")
    );
    let msg = message(&CASE.replace("\"FF\"]", "\"RFF\"]"), &[]);
    assert_eq!(
        msg,
        format!("case.toml, line {line}: simulation.models[2]: model `RFF` names 3 links but the arm has 2")
    );
    let msg = message(CASE, &["simulation.models=[\"RR\", \"RR\"]"]);
    assert_contains(&msg, &["simulation.models[1] = \"RR\": is listed twice"]);
}

#[test]
fn step_size_must_be_auto_or_positive() {
    let line = line_of(CASE, "dt = \"auto\"");
    let msg = message(&CASE.replace("dt = \"auto\"", "dt = \"fast\""), &[]);
    assert_eq!(
        msg,
        format!("case.toml, line {line}: simulation.dt: invalid value: string \"fast\", expected a step in seconds (a number > 0) or \"auto\"")
    );
    let msg = message(&CASE.replace("dt = \"auto\"", "dt = 0"), &[]);
    assert_eq!(
        msg,
        format!(
            "case.toml, line {line}: simulation.dt = 0: must be > 0 (time step, s; or \"auto\")"
        )
    );
    let msg = message(CASE, &["simulation.dt=-1e-5"]);
    assert_contains(
        &msg,
        &[
            "--set `simulation.dt=-1e-5`",
            "simulation.dt = -0.00001: must be > 0",
        ],
    );
    let msg = message(CASE, &["simulation.dt_safety=3"]);
    assert_contains(&msg, &["simulation.dt_safety = 3: must be > 0 and < 2.8"]);
}

#[test]
fn table_profile_needs_a_file() {
    let msg = message(&CASE.replace("\"trapezoidal\"", "\"table\""), &[]);
    assert_eq!(
        msg,
        format!(
            "case.toml, line {}: trajectory.file: profile = \"table\" needs `file`, a CSV of the reference (relative to the config file)",
            line_of(CASE, "[trajectory]")
        )
    );
}

#[test]
fn trapezoid_needs_one_angle_per_joint_and_two_timings() {
    let msg = message(
        &CASE.replace("q_start = [0.0, 0.0]", "q_start = [0.0, 0.0, 0.0]"),
        &[],
    );
    assert_eq!(
        msg,
        format!(
            "case.toml, line {}: trajectory.q_start = [0, 0, 0]: must have 2 entries, one per joint (rad)",
            line_of(CASE, "q_start")
        )
    );
    let msg = message(
        &CASE.replace("q_end = [1.5707963267948966, 1.5707963267948966]\n", ""),
        &[],
    );
    assert_contains(
        &msg,
        &[
            &format!("line {}", line_of(CASE, "[trajectory]")),
            "trajectory.q_end = []: must have 2 entries",
        ],
    );
    let msg = message(&CASE.replace("vm = 4.7124\n", ""), &[]);
    assert_contains(
        &msg,
        &["trajectory: the trapezoidal profile needs two of `t_f`, `vm`, `t_acc` (given: t_f)"],
    );
    let msg = message(CASE, &["trajectory.vm=[4, 0]"]);
    assert_contains(
        &msg,
        &["trajectory.vm[1] = 0: must be > 0 (cruise velocity, rad/s)"],
    );
    let msg = message(CASE, &["trajectory.t_f=[0.6, 0.6, 0.6]"]);
    assert_contains(
        &msg,
        &["trajectory.t_f = [0.6, 0.6, 0.6]: must be one value or 2, one per joint"],
    );
}

#[test]
fn pd_needs_gains() {
    let text = CASE.replace("mode = \"open_loop\"", "mode = \"pd\"\nkd = 1.0");
    let msg = message(&text, &[]);
    assert_eq!(
        msg,
        format!(
            "case.toml, line {}: actuation.kp: mode = \"pd\" needs `kp` (proportional gain, N m/rad), one value or one per joint",
            line_of(CASE, "[actuation]")
        )
    );
    let msg = message(&text, &["actuation.kp=[1, 2, 3]"]);
    assert_contains(
        &msg,
        &["--set `actuation.kp=[1, 2, 3]`: actuation.kp = [1, 2, 3]: must be one value or 2, one per joint"],
    );
    let msg = message(&text, &["actuation.kp=10", "actuation.kd=[1, -1]"]);
    assert_contains(
        &msg,
        &["actuation.kd[1] = -1: must be >= 0 (derivative gain, N m s/rad)"],
    );
}

#[test]
fn metrics_rule_is_checked() {
    let msg = message(CASE, &["metrics.eps=0"]);
    assert_eq!(
        msg,
        "--set `metrics.eps=0`: metrics.eps = 0: must be > 0 (tolerance of the domain rule, in the unit of domain_metric)"
    );
    let msg = message(
        &format!("{CASE}[metrics]\ndomain_metric = \"err_pc\"\n"),
        &[],
    );
    assert_eq!(
        msg,
        format!(
            "case.toml, line {}: metrics.domain_metric = \"err_pc\": must be one of `err_pct`, `err_max`, `tip_err_max`; did you mean `err_pct`?",
            CASE.lines().count() + 2
        )
    );
}

#[test]
fn bad_set_paths_name_the_argument() {
    let msg = message(CASE, &["arm.links.2.E=1"]);
    assert_eq!(
        msg,
        "--set `arm.links.2.E=1`: index 2 is past the end of `arm.links` (2 entries)"
    );
    let msg = message(CASE, &["trajectory.vm.0=1"]);
    assert_eq!(
        msg,
        "--set `trajectory.vm.0=1`: `trajectory.vm` is a float, it has no `0`"
    );
    let msg = message(CASE, &["arm.links.first.E=1"]);
    assert_contains(
        &msg,
        &["`arm.links` is an array; expected an index from 0 to 1, found `first`"],
    );
    let msg = message(CASE, &["arm..E=1"]);
    assert_contains(&msg, &["--set `arm..E=1`: path `arm..E` has an empty key"]);
    let msg = message(CASE, &["trajectory.q_end=[1, 2"]);
    assert_contains(
        &msg,
        &["--set `trajectory.q_end=[1, 2`", "is not a TOML value"],
    );
}

// ---------------------------------------------------------------------------------------------
// Cross-sections, the payload in kg, `--set` into quoted grid keys, warnings
// ---------------------------------------------------------------------------------------------

/// CASE with link 1's `I` and `area` replaced by `section = { <section> }`.
fn with_section(section: &str) -> String {
    CASE.replacen("I = 9.0e-11\n", &format!("section = {{ {section} }}\n"), 1)
        .replacen("area = 1.2e-4\n", "", 1)
}

/// `int y^2 dA` and `int dA` of a section symmetric about its neutral axis, whose width at the
/// distance `y` from it is `width(y)`, for `-c < y < c`: the midpoint rule on `n` strips, a
/// second method beside the closed forms.
fn strips(c: f64, n: usize, width: impl Fn(f64) -> f64) -> (f64, f64) {
    let dy = 2.0 * c / n as f64;
    (0..n).fold((0.0, 0.0), |(i, a), k| {
        let y = -c + (k as f64 + 0.5) * dy;
        let w = width(y);
        (i + y * y * w * dy, a + w * dy)
    })
}

fn assert_rel(actual: f64, expected: f64, tol: f64, what: &str) {
    let rel = (actual - expected).abs() / expected.abs();
    assert!(
        rel <= tol,
        "{what}: {actual:e} vs {expected:e} (relative {rel:.2e} > {tol:e})"
    );
}

#[test]
fn a_rectangle_section_gives_the_strips_i_area_and_outer_fibre() {
    let c = load(
        &with_section("shape = \"rectangle\", width = 0.04, thickness = 0.003"),
        &[],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let link = &c.arm.links[0];
    let (b, h): (f64, f64) = (0.04, 0.003);
    // The closed forms b h^3 / 12, b h and h / 2 ...
    assert_rel(link.resolved_i(), b * h.powi(3) / 12.0, 1e-15, "I");
    assert_rel(link.resolved_area(), b * h, 1e-15, "area");
    assert_eq!(link.resolved_outer_fibre(), Some(h / 2.0));
    // ... are the paper's Table 1 values for its 40 mm x 3 mm strip ...
    assert_rel(link.resolved_i(), 9.0e-11, 1e-12, "I against Table 1");
    assert_rel(link.resolved_area(), 1.2e-4, 1e-12, "area against Table 1");
    // ... and what strips across the thickness add up to.
    let (i, a) = strips(h / 2.0, 20_000, |_| b);
    assert_rel(link.resolved_i(), i, 1e-8, "I against strips");
    assert_rel(link.resolved_area(), a, 1e-12, "area against strips");
    // The physics' default outer fibre is a rectangle's: the section gives the same.
    assert_rel(
        (3.0 * link.resolved_i() / link.resolved_area()).sqrt(),
        h / 2.0,
        1e-12,
        "sqrt(3 I / A)",
    );
    // Link 2 keeps its I and area as written, and no outer fibre of its own.
    let link2 = &c.arm.links[1];
    assert_eq!(
        (link2.resolved_i(), link2.resolved_area()),
        (9.0e-11, 1.2e-4)
    );
    assert_eq!(link2.resolved_outer_fibre(), None);
}

#[test]
fn a_tube_section_gives_the_rings_i_area_and_outer_fibre() {
    use std::f64::consts::PI;
    for (d, wall) in [(0.02f64, 0.002), (0.02, 0.01), (0.05, 0.0005)] {
        let c = load(
            &with_section(&format!(
                "shape = \"tube\", outer_diameter = {d}, wall = {wall}"
            )),
            &[],
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let link = &c.arm.links[0];
        let di = d - 2.0 * wall;
        let what = format!("tube {d} x {wall}");
        assert_rel(
            link.resolved_i(),
            PI * (d.powi(4) - di.powi(4)) / 64.0,
            1e-14,
            &what,
        );
        assert_rel(
            link.resolved_area(),
            PI * (d * d - di * di) / 4.0,
            1e-14,
            &what,
        );
        assert_eq!(link.resolved_outer_fibre(), Some(d / 2.0));
        // Strips of the ring: width 2 (sqrt(R^2 - y^2) - sqrt(r^2 - y^2)) at height y.
        let (r_out, r_in) = (d / 2.0, di / 2.0);
        let chord = |r: f64, y: f64| 2.0 * (r * r - y * y).max(0.0).sqrt();
        let (i, a) = strips(r_out, 400_000, |y| chord(r_out, y) - chord(r_in, y));
        assert_rel(
            link.resolved_i(),
            i,
            1e-6,
            &format!("{what}: I against strips"),
        );
        assert_rel(
            link.resolved_area(),
            a,
            1e-6,
            &format!("{what}: area against strips"),
        );
    }
    // wall = D / 2 is the solid rod: pi D^4 / 64.
    let c = load(
        &with_section("shape = \"tube\", outer_diameter = 0.02, wall = 0.01"),
        &[],
    )
    .unwrap();
    assert_rel(
        c.arm.links[0].resolved_i(),
        PI * 0.02f64.powi(4) / 64.0,
        1e-15,
        "solid rod",
    );
}

#[test]
fn the_arm_of_a_section_is_the_arm_of_its_i_and_area() {
    use flexsweep::arm::ArmParams;
    let section = load(
        &with_section("shape = \"tube\", outer_diameter = 0.02, wall = 0.002"),
        &[],
    )
    .unwrap();
    let link = &section.arm.links[0];
    let (i, a, c) = (
        link.resolved_i(),
        link.resolved_area(),
        link.resolved_outer_fibre().unwrap(),
    );
    let written = load(
        &CASE
            .replacen(
                "I = 9.0e-11\n",
                &format!("I = {i:e}\nouter_fibre = {c:e}\n"),
                1,
            )
            .replacen("area = 1.2e-4\n", &format!("area = {a:e}\n"), 1),
        &[],
    )
    .unwrap();
    let from_section = ArmParams::from_config(&section.arm);
    assert_eq!(from_section, ArmParams::from_config(&written.arm));
    assert_eq!(from_section.links[0].mass(), 7800.0 * a * 0.5);
    assert_eq!(from_section.links[0].outer_fibre(), 0.01);
}

#[test]
fn a_section_beside_i_area_or_outer_fibre_names_both_with_their_lines() {
    let base = with_section("shape = \"rectangle\", width = 0.04, thickness = 0.003");
    let at_section = line_of(&base, "section =");
    for (extra, key) in [
        ("I = 9.0e-11  # again", "I"),
        ("area = 1.2e-4  # again", "area"),
        ("outer_fibre = 0.0015  # again", "outer_fibre"),
    ] {
        let text = base.replacen("rho = 7800.0\n", &format!("rho = 7800.0\n{extra}\n"), 1);
        assert_eq!(
            message(&text, &[]),
            format!(
                "case.toml, line {at_section}: arm.links[0].section and arm.links[0].{key} \
                 (line {}) are both given: a section gives `I`, `area` and `outer_fibre`; \
                 remove `{key}` or the section",
                line_of(&text, "# again")
            )
        );
    }
    // From the command line, the other key is the `--set`.
    assert_eq!(
        message(&base, &["arm.links.0.I=1e-10"]),
        format!(
            "case.toml, line {at_section}: arm.links[0].section and arm.links[0].I \
             (--set `arm.links.0.I=1e-10`) are both given: a section gives `I`, `area` and \
             `outer_fibre`; remove `I` or the section"
        )
    );
    // Neither a section nor I and area.
    let text = replace_nth(CASE, "I = 9.0e-11\n", "", 1);
    assert_eq!(
        message(&text, &[]),
        format!(
            "case.toml, line {}: arm.links[1]: `I` is missing: give `I` (m^4) and `area` \
             (m^2), or `section = {{ shape = \"rectangle\", width = .., thickness = .. }}` (m)",
            line_of(CASE, "# link 2")
        )
    );
}

#[test]
fn a_bad_section_says_what_its_shape_takes() {
    let at = |text: &str| line_of(text, "section =");
    let cases = [
        (
            "shape = \"rectangle\", width = 0.04",
            "arm.links[0].section: shape = \"rectangle\" needs `width` and `thickness` (m); \
             `thickness` is missing",
        ),
        (
            "shape = \"rectangle\", width = 0.04, thickness = 0.003, wall = 0.001",
            "arm.links[0].section.wall: shape = \"rectangle\" takes `width` and `thickness`; \
             `wall` belongs to shape = \"tube\"",
        ),
        (
            "shape = \"tube\", outer_diameter = 0.02, thickness = 0.003",
            "arm.links[0].section.thickness: shape = \"tube\" takes `outer_diameter` and \
             `wall`; `thickness` belongs to shape = \"rectangle\"",
        ),
        (
            "shape = \"tube\", outer_diameter = 0.02, wall = 0.011",
            "arm.links[0].section.wall = 0.011: must be at most outer_diameter / 2 = 0.01 (a \
             solid rod)",
        ),
        (
            "shape = \"rectangle\", width = -0.04, thickness = 0.003",
            "arm.links[0].section.width = -0.04: must be > 0 (across the plane of motion, m)",
        ),
        (
            "shape = \"rectangle\", width = 1e-200, thickness = 1e-200",
            "arm.links[0].section = 0: must be > 0 (the area moment of inertia the section \
             gives, m^4)",
        ),
    ];
    for (section, want) in cases {
        let text = with_section(section);
        assert_eq!(
            message(&text, &[]),
            format!("case.toml, line {}: {want}", at(&text))
        );
    }
    let text = with_section("shape = \"rectangle\", width = 0.04, thicknes = 0.003");
    assert_contains(
        &message(&text, &[]),
        &[
            &format!("case.toml, line {}", at(&text)),
            "unknown key `thicknes` in `arm.links[0].section`; did you mean `thickness`?",
        ],
    );
    let text = with_section("shape = \"square\", width = 0.04, thickness = 0.003");
    assert_contains(
        &message(&text, &[]),
        &[
            "arm.links[0].section",
            "unknown variant `square`",
            "`rectangle`",
            "`tube`",
        ],
    );
    let text = with_section("width = 0.04, thickness = 0.003");
    assert_contains(
        &message(&text, &[]),
        &["arm.links[0].section", "missing field `shape`"],
    );
}

#[test]
fn a_section_survives_a_round_trip_through_toml() {
    let c = load(
        &with_section("shape = \"tube\", outer_diameter = 0.02, wall = 0.002"),
        &[],
    )
    .unwrap();
    let again = load(&toml::to_string(&c).unwrap(), &[]).unwrap();
    assert_eq!(again, c);
}

#[test]
fn the_payload_is_a_mass_in_kg_or_a_ratio_not_both() {
    use flexsweep::arm::ArmParams;
    // A mass in kg is carried as given.
    let text = CASE.replace("payload_ratio = 0.0", "payload_mass = 0.5");
    let c = load(&text, &[]).unwrap();
    assert_eq!((c.arm.payload_mass, c.arm.payload_ratio), (Some(0.5), None));
    assert_eq!(ArmParams::from_config(&c.arm).payload_mass, 0.5);
    // A ratio is a multiple of the last link's mass, rho A L.
    let c = load_case(&["arm.payload_ratio=2"]);
    assert_eq!(
        ArmParams::from_config(&c.arm).payload_mass,
        2.0 * (7800.0 * 1.2e-4 * 0.5)
    );
    // Neither: no payload.
    let c = load(&CASE.replace("payload_ratio = 0.0\n", ""), &[]).unwrap();
    assert_eq!((c.arm.payload_mass, c.arm.payload_ratio), (None, None));
    assert_eq!(ArmParams::from_config(&c.arm).payload_mass, 0.0);
    // Both: each named where it was written.
    let text = CASE.replace(
        "payload_ratio = 0.0",
        "payload_ratio = 0.0\npayload_mass = 0.5",
    );
    assert_eq!(
        message(&text, &[]),
        format!(
            "case.toml, line {}: arm.payload_mass and arm.payload_ratio (line {}) are both \
             given: give the payload as `payload_mass` (kg) or as `payload_ratio` (a multiple \
             of the last link's mass), not both",
            line_of(&text, "payload_mass"),
            line_of(&text, "payload_ratio")
        )
    );
    assert_eq!(
        message(CASE, &["arm.payload_mass=0.5"]),
        format!(
            "--set `arm.payload_mass=0.5`: arm.payload_mass and arm.payload_ratio (case.toml, \
             line {}) are both given: give the payload as `payload_mass` (kg) or as \
             `payload_ratio` (a multiple of the last link's mass), not both",
            line_of(CASE, "payload_ratio")
        )
    );
    assert_eq!(
        message(
            &CASE.replace("payload_ratio = 0.0", "payload_mass = -1"),
            &[]
        ),
        format!(
            "case.toml, line {}: arm.payload_mass = -1: must be >= 0 (payload mass, kg)",
            line_of(CASE, "payload_ratio")
        )
    );
}

#[test]
fn set_goes_into_a_grid_key_written_with_dots() {
    // `"trajectory.vm" = {..}` is one key of [grid]: `--set grid.trajectory.vm.from=..` changes
    // it rather than adding a second, nested `trajectory.vm` beside it.
    let text = format!("{CASE}[grid]\n\"trajectory.vm\" = {{ from = 3.0, to = 4.7, steps = 3 }}\n");
    let c = load(
        &text,
        &["grid.trajectory.vm.from=3.5", "grid.trajectory.vm.steps=4"],
    )
    .unwrap();
    let grid = c.grid.unwrap();
    assert_eq!(grid.keys().collect::<Vec<_>>(), vec!["trajectory.vm"]);
    let axis = &grid["trajectory.vm"];
    assert_eq!(axis["from"].as_float(), Some(3.5));
    assert_eq!(axis["to"].as_float(), Some(4.7));
    assert_eq!(axis["steps"].as_integer(), Some(4));
    // The whole axis, too.
    let c = load(&text, &["grid.trajectory.vm=[4.0]"]).unwrap();
    assert_eq!(
        c.grid.unwrap()["trajectory.vm"].as_array().map(Vec::len),
        Some(1)
    );
    // Written as nested keys, the same path still reaches it.
    let nested = format!("{CASE}[grid]\ntrajectory.vm = {{ from = 3.0, to = 4.7, steps = 3 }}\n");
    let c = load(&nested, &["grid.trajectory.vm.from=3.5"]).unwrap();
    assert_eq!(
        c.grid.unwrap()["trajectory"]["vm"]["from"].as_float(),
        Some(3.5)
    );
    // A key the grid does not have is added, as before.
    let c = load(&text, &["grid.trajectory.t_acc=[0.1]"]).unwrap();
    assert_eq!(
        c.grid.unwrap()["trajectory"]["t_acc"]
            .as_array()
            .map(Vec::len),
        Some(1)
    );
}

/// The warnings of `case.toml` (CASE with a table trajectory from `ref.csv`) beside `ref.csv`.
fn table_warnings(name: &str, csv: &str) -> Vec<String> {
    let dir = std::env::temp_dir().join(format!("flexsweep-config-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("ref.csv"), csv).unwrap();
    let text = CASE.replace(
        "profile = \"trapezoidal\"",
        "profile = \"table\"\nfile = \"ref.csv\"",
    );
    std::fs::write(dir.join("case.toml"), text).unwrap();
    let c = Config::load(&dir.join("case.toml"), &[]).unwrap_or_else(|e| panic!("{e}"));
    let warnings = c.warnings();
    std::fs::remove_dir_all(&dir).unwrap();
    warnings
}

/// Rows `t, q_1, q_2[, qd_1, qd_2]` of q = (a t, -a t) on 0..0.5 s, velocities `qd0` at t = 0
/// and `a` elsewhere when `qd0` is given.
fn ramp_csv(a: f64, qd0: Option<f64>) -> String {
    let mut out = String::from(if qd0.is_some() {
        "t,q_1,q_2,qd_1,qd_2\n"
    } else {
        "t,q_1,q_2\n"
    });
    for k in 0..=5 {
        let t = 0.1 * k as f64;
        out += &match qd0 {
            None => format!("{t},{},{}\n", a * t, -a * t),
            Some(v) => {
                let qd = if k == 0 { v } else { a };
                format!("{t},{},{},{qd},{}\n", a * t, -a * t, -qd)
            }
        };
    }
    out
}

#[test]
fn a_table_that_starts_moving_while_the_arm_is_at_rest_is_warned_about() {
    // Positions only on a straight line: the natural spline is that line, so it starts at the
    // line's slope, 2 rad/s, at both joints.
    let warnings = table_warnings("ramp", &ramp_csv(2.0, None));
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert_eq!(
        warnings[0],
        "trajectory.file `ref.csv` gives positions only: its spline starts at t = 0 s with 2 \
         rad/s at joint 1, -2 rad/s at joint 2 while the arm starts at rest, so every model \
         starts behind the reference; for a move from rest, add columns qd_1..qd_2 (rad/s) \
         with 0 in the first row (the table is then a cubic Hermite through q and qd)"
    );
    // qd given, and not zero at the start: the same jump, a shorter cure.
    assert_eq!(
        table_warnings("ramp_qd", &ramp_csv(2.0, Some(0.5))),
        vec![
            "trajectory.file `ref.csv` starts at t = 0 s with 0.5 rad/s at joint 1, -0.5 rad/s \
             at joint 2 while the arm starts at rest, so every model starts behind the \
             reference; for a move from rest, give qd_j = 0 in its first row"
                .to_string()
        ]
    );
    // qd = 0 in the first row: nothing to say; nor for the trapezoid.
    assert!(table_warnings("rest", &ramp_csv(2.0, Some(0.0))).is_empty());
    assert!(load_case(&[]).warnings().is_empty());
    // Samples of a quintic rest-to-rest move (zero velocity and acceleration at the start, as
    // the natural spline assumes): its start speed is far below a thousandth of the mean speed
    // (open loop, an error in the start velocity v0 stays and grows as v0 t: err_pct is off by
    // 100 v0 / mean speed points, here far below 0.1), so no warning.
    let csv = |shape: &dyn Fn(f64) -> f64| {
        let mut out = String::from("t,q_1,q_2\n");
        for k in 0..=100 {
            let s = 0.01 * k as f64;
            out += &format!("{s},{},{}\n", shape(s), -shape(s));
        }
        out
    };
    let quintic = |s: f64| s.powi(3) * (10.0 - 15.0 * s + 6.0 * s * s);
    assert!(table_warnings("quintic", &csv(&quintic)).is_empty());
    // 1 - cos starts at rest but accelerating, which a natural spline (zero acceleration at its
    // ends) cannot follow: it starts at 0.028 rad/s (about 0.29 h q''(0)), 1.4 % of the mean
    // speed, enough to shift err_pct by a point: warned.
    let cosine = |s: f64| 1.0 - (std::f64::consts::PI * s).cos();
    let warnings = table_warnings("cosine", &csv(&cosine));
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert_contains(&warnings[0], &["positions only", "qd_1..qd_2"]);
}
