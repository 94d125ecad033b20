//! Bad input never panics: thousands of deterministic mutations of the studies in `sweeps/`, and
//! garbage `--set` overrides, fed to the config loader and the sweep planner.
//!
//! Every mutation must give a config (or plan) or an error whose message is not empty and that
//! counts as bad input; none may panic, and planning must not allocate in proportion to the
//! points a grid asks for (planning keeps the axes, it simulates nothing). That promise is checked
//! by counting the bytes this thread allocates ([`PeakBytes`]), never by a clock: a loaded machine
//! slows a test down but does not change what it allocates. The fuzz target `fuzz/` does the same
//! with libFuzzer's mutations; this test is its deterministic, always-on twin.

use std::fmt::Write as _;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use flexsweep::config::{parse_set, Config, ConfigError, Profile};
use flexsweep::sweep::grid::MAX_TOTAL_VALUES;
use flexsweep::sweep::plan::{Plan, PlanError};

/// Mutated configs per study file; `CONFIG_FUZZ_CASES` overrides it (e.g. for a longer soak).
const CASES_PER_FILE: usize = 4_000;
/// The most a single load-and-plan may allocate at once beyond what the input text and the axes'
/// values need: a few MB of config.
const CASE_PEAK_BYTES: usize = 4 << 20;
/// Generous bytes per axis value held by a plan (a TOML value and its share of a label).
const BYTES_PER_AXIS_VALUE: usize = 128;

// ---------------------------------------------------------------------------------------------
// Counting what a thread allocates
// ---------------------------------------------------------------------------------------------

/// The system allocator, counting per thread the bytes live and their peak. Tests run on
/// threads of their own, so one test's count is not disturbed by another's.
struct CountingAlloc;

thread_local! {
    static LIVE_BYTES: Cell<isize> = const { Cell::new(0) };
    static PEAK_LIVE_BYTES: Cell<isize> = const { Cell::new(0) };
}

fn count(delta: isize) {
    // `try_with`: an allocation during thread teardown is not counted rather than a panic.
    let _ = LIVE_BYTES.try_with(|live| {
        let now = live.get() + delta;
        live.set(now);
        let _ = PEAK_LIVE_BYTES.try_with(|peak| peak.set(peak.get().max(now)));
    });
}

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            count(layout.size() as isize);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) };
        count(-(layout.size() as isize));
    }
    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, layout, new_size) };
        if !q.is_null() {
            count(new_size as isize - layout.size() as isize);
        }
        q
    }
}

#[global_allocator]
static ALLOCATOR: CountingAlloc = CountingAlloc;

/// The most this thread had allocated at once, beyond what it held when this was made.
struct PeakBytes {
    base: isize,
}

impl PeakBytes {
    fn start() -> Self {
        let base = LIVE_BYTES.with(Cell::get);
        PEAK_LIVE_BYTES.with(|peak| peak.set(base));
        PeakBytes { base }
    }

    fn bytes(&self) -> usize {
        (PEAK_LIVE_BYTES.with(Cell::get) - self.base).max(0) as usize
    }
}

// ---------------------------------------------------------------------------------------------
// A small deterministic generator
// ---------------------------------------------------------------------------------------------

/// splitmix64: one `u64` of state, a good spread from consecutive seeds, no crate needed.
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform enough in `0..n` for a mutator (n > 0).
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// True with probability `1 / n`.
    fn one_in(&mut self, n: usize) -> bool {
        self.below(n) == 0
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

// ---------------------------------------------------------------------------------------------
// Material for the mutations
// ---------------------------------------------------------------------------------------------

/// Numbers a config should refuse or survive: huge, negative, zero, not-a-number, and some
/// that are not numbers at all.
const ODD_NUMBERS: &[&str] = &[
    "nan",
    "+nan",
    "-nan",
    "inf",
    "+inf",
    "-inf",
    "-0",
    "-0.0",
    "0",
    "0.0",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "5e-324",
    "1e-320",
    "-1",
    "-1.5",
    "1",
    "2",
    "3",
    "4",
    "5",
    "33",
    "65",
    "1000001",
    "1e12",
    "1000000000000",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551616",
    "0x7fffffffffffffff",
    "0o777",
    "0b101",
    "1_000",
    "1__0",
    "01",
    "1.",
    ".5",
    "1e",
    "--1",
    "\"3.0\"",
    "\"nan\"",
    "\"\"",
    "'x'",
    "true",
    "false",
    "[]",
    "[1]",
    "[1, 2, 3, 4, 5]",
    "[nan, inf]",
    "[\"a\", 1]",
    "{}",
    "{ a = 1 }",
    "1979-05-27",
    "1979-05-27T07:32:00Z",
    "07:32:00",
];

/// Strings and words for the keys that take names (`profile`, `mode`, `models`, `dt`, ...).
const ODD_WORDS: &[&str] = &[
    "\"auto\"",
    "\"fast\"",
    "\"rk4\"",
    "\"rk5\"",
    "\"dopri5\"",
    "\"dormand_prince\"",
    "\"table\"",
    "\"quintic\"",
    "\"trapezoidal\"",
    "\"trapezoid\"",
    "\"pd\"",
    "\"prescribed\"",
    "\"open_loop\"",
    "\"static\"",
    "\"undeformed\"",
    "\"err_pct\"",
    "\"err_pc\"",
    "\"tip_err_max\"",
    "[\"RR\"]",
    "[\"RR\", \"RR\"]",
    "[\"RRRRR\"]",
    "[\"FFFF\"]",
    "[\"R\", \"F\"]",
    "[\"\"]",
    "[\"RX\"]",
    "[\"rf\"]",
    "\"RF\"",
    "\"\u{e9}\u{1f600}\"",
    "\"\\u0000\"",
];

/// Keys that no table takes, and near misses of keys that some table takes.
const ODD_KEYS: &[&str] = &[
    "bogus",
    "lenght",
    "E_",
    "e",
    "vmm",
    "t_accc",
    "model",
    "integrater",
    "dt_saftey",
    "grid",
    "output",
    "links",
    "\"\"",
    "\"a.b\"",
    "'*'",
    "arm.g",
    "x.y.z",
    "combin",
    "sampel",
    "zpi",
    "sectoin",
    "payload_mas",
    "thicknes",
    "from",
    "steps",
    "\u{e9}t\u{e9}",
];

/// Characters worth inserting: TOML's syntax, and text that is awkward in other ways.
const ODD_CHARS: &[&str] = &[
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "\"",
    "'",
    "\"\"\"",
    "=",
    ".",
    ",",
    "#",
    "\n",
    "\r",
    "\r\n",
    "\t",
    " ",
    "\\",
    "*",
    "-",
    "+",
    "e",
    "0",
    "\u{0}",
    "\u{7f}",
    "\u{feff}",
    "\u{2028}",
    "\u{e9}",
    "\u{1f600}",
    "\u{fffd}",
];

/// Table headers to put in place of an existing one.
const ODD_HEADERS: &[&str] = &[
    "[arm]",
    "[arm.links]",
    "[[arm.links]]",
    "[[arm.joints]]",
    "[[arm]]",
    "[arm.links.0]",
    "[[arm.links.x]]",
    "[trajectory]",
    "[[trajectory]]",
    "[trajectory.vm]",
    "[simulation]",
    "[simulation.models]",
    "[grid]",
    "[[grid]]",
    "[grid.trajectory]",
    "[grid.\"*\"]",
    "[output]",
    "[[output.heatmap]]",
    "[output.heatmap]",
    "[metrics]",
    "[bogus]",
    "[]",
    "[ ]",
    "[.]",
    "[a..b]",
];

/// Grid axis paths: good ones, `*` paths, and paths that lead nowhere.
const GRID_PATHS: &[&str] = &[
    "trajectory.vm",
    "trajectory.t_acc",
    "trajectory.t_f",
    "trajectory.q_end.1",
    "trajectory.q_end.*",
    "trajectory.q_end.7",
    "trajectory.q_start.*",
    "trajectory.vm.*",
    "trajectory.profile",
    "trajectory",
    "arm.links.*.E",
    "arm.links.0.E",
    "arm.links.1.I",
    "arm.links.9.E",
    "arm.links.-1.E",
    "arm.links.18446744073709551616.E",
    "arm.links.*.elements",
    "arm.links.*.modes",
    "arm.links.*.*",
    "arm.links.*",
    "arm.links.**.E",
    "arm.links.*.E.x",
    "arm.links.1.E.x",
    "arm.joints.*.kf",
    "arm.*.E",
    "arm.g",
    "arm.payload_ratio",
    "arm.payload_mass",
    "arm.links.0.section.thickness",
    "arm.links.*.section.width",
    "arm.links.1.section.wall",
    "arm.links.0.section.shape",
    "arm.links.0.section",
    "arm.links.0.section.*",
    "arm..E",
    ".vm",
    "vm.",
    "*.vm",
    "*",
    "a*b",
    "simulation.models",
    "simulation.models.*",
    "simulation.models.0",
    "simulation.dt",
    "simulation.integrator",
    "simulation.max_steps",
    "actuation.mode",
    "actuation.kp",
    "actuation.kp.*",
    "metrics.eps",
    "metrics.domain_metric",
    "grid.x",
    "grid.*",
    "output.heatmap.*.x",
    "output",
    "nonexistent.key",
    "",
    "combine",
    "sample",
    "zip",
    "combin",
    "sampel",
    "zpi",
    "grid.trajectory.vm.from",
    "grid.zip",
    "grid.arm.links.*.E.steps",
];

/// Values of a grid range's `steps`: zero, negative, huge, fractional, not numbers.
const GRID_STEPS: &[&str] = &[
    "0",
    "-1",
    "-5",
    "1",
    "2",
    "3",
    "7",
    "40",
    "1e12",
    "1000000000000",
    "9223372036854775807",
    "1000001",
    "2.5",
    "\"5\"",
    "nan",
    "inf",
    "[3]",
    "true",
];

/// Ends of a grid range, realistic and not.
const GRID_ENDS: &[&str] = &[
    "0.02", "0.5", "2.0", "8.0", "3", "1e9", "2e11", "1e12", "0", "-0", "-1", "-2e11", "nan",
    "inf", "-inf", "1e308", "-1e308", "5e-324", "\"3\"", "true", "[1]",
];

/// Keys of `[[output.heatmap]]`, right and wrong.
const HEATMAP_AXES: &[&str] = &[
    "\"vm\"",
    "\"t_acc\"",
    "\"E\"",
    "\"payload_ratio\"",
    "\"q_end.1\"",
    "\"nope\"",
    "\"\"",
    "3",
];
const HEATMAP_METRICS: &[&str] = &[
    "\"err_pct_1\"",
    "\"err_pct_2\"",
    "\"err_pct_3\"",
    "\"tip_err_max\"",
    "\"stress_max_1\"",
    "\"err_pct\"",
    "\"\"",
    "1",
];
const HEATMAP_MODELS: &[&str] = &["\"FF\"", "\"RF\"", "\"RR\"", "\"FR\"", "\"F\"", "[\"FF\"]"];

// ---------------------------------------------------------------------------------------------
// The mutator
// ---------------------------------------------------------------------------------------------

/// The text's lines, each with its line break.
fn lines(text: &str) -> Vec<String> {
    text.split_inclusive('\n').map(str::to_string).collect()
}

/// A byte offset of `text` on a char boundary, `0..=len`.
fn boundary(rng: &mut SplitMix, text: &str) -> usize {
    let mut at = rng.below(text.len() + 1);
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    at
}

/// Byte ranges of the number literals in `text` (also in comments: harmless).
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let bytes = text.as_bytes();
    let is_num = |b: u8| b.is_ascii_digit() || b"+-._eE".contains(&b);
    let mut spans = vec![];
    let mut i = 0;
    while i < bytes.len() {
        let starts = (bytes[i].is_ascii_digit() || bytes[i] == b'-')
            && (i == 0 || b" \t=[,{".contains(&bytes[i - 1]));
        if starts {
            let mut j = i;
            while j < bytes.len() && is_num(bytes[j]) {
                j += 1;
            }
            if bytes[i..j].iter().any(u8::is_ascii_digit) {
                spans.push((i, j));
            }
            i = j.max(i + 1);
        } else {
            i += 1;
        }
    }
    spans
}

/// For each `key = value` line, the byte range of the value (up to a comment).
fn value_spans(text: &str) -> Vec<(usize, usize)> {
    let mut spans = vec![];
    let mut start = 0;
    for line in text.split_inclusive('\n') {
        let trimmed = line.trim_start();
        if !trimmed.starts_with(['#', '[']) {
            if let Some(eq) = line.find('=') {
                let end = line
                    .find(" #")
                    .filter(|c| *c > eq)
                    .unwrap_or(line.trim_end().len());
                if end > eq + 1 {
                    spans.push((start + eq + 1, start + end));
                }
            }
        }
        start += line.len();
    }
    spans
}

/// Byte ranges of the `[ ... ]` arrays that are values (opening and closing on one line).
fn array_spans(text: &str) -> Vec<(usize, usize)> {
    value_spans(text)
        .into_iter()
        .filter_map(|(a, b)| {
            let value = &text[a..b];
            let open = value.find('[')?;
            let close = value.rfind(']')?;
            (close > open).then_some((a + open, a + close + 1))
        })
        .collect()
}

fn replace(text: &str, (a, b): (usize, usize), with: &str) -> String {
    format!("{}{}{}", &text[..a], with, &text[b..])
}

/// The byte offset just after the `[grid]` header, or `None` when the text has none.
fn after_grid_header(text: &str) -> Option<usize> {
    let at = text.find("\n[grid]")? + "\n[grid]".len();
    Some(text[at..].find('\n').map_or(text.len(), |nl| at + nl + 1))
}

/// One random grid axis line, `path = spec`.
fn grid_axis(rng: &mut SplitMix) -> String {
    if rng.one_in(3) {
        return sane_grid_axis(rng);
    }
    let path = rng.pick(GRID_PATHS);
    // Quoted (one key), or as TOML dotted keys with `*` quoted: both spellings are accepted.
    let key = if rng.one_in(3) && !path.is_empty() {
        path.split('.')
            .map(|seg| {
                if seg.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') && !seg.is_empty() {
                    seg.to_string()
                } else {
                    format!("\"{seg}\"")
                }
            })
            .collect::<Vec<_>>()
            .join(".")
    } else {
        format!("\"{path}\"")
    };
    let end = |rng: &mut SplitMix| rng.pick(GRID_ENDS).to_string();
    let spec = match rng.below(7) {
        // A list of values, of one kind or mixed.
        0 | 1 => {
            let n = rng.below(5);
            let items: Vec<String> = (0..n)
                .map(|_| match rng.below(4) {
                    0 => rng.pick(ODD_WORDS).to_string(),
                    1 => rng.pick(ODD_NUMBERS).to_string(),
                    _ => end(rng),
                })
                .collect();
            format!("[{}]", items.join(", "))
        }
        // A range; rarely a large one (a million values per axis is the limit).
        2..=4 => {
            let steps = if rng.one_in(60) {
                "1000000".to_string()
            } else {
                rng.pick(GRID_STEPS).to_string()
            };
            let mut parts = vec![];
            if !rng.one_in(10) {
                parts.push(format!("from = {}", end(rng)));
            }
            if !rng.one_in(10) {
                parts.push(format!("to = {}", end(rng)));
            }
            if !rng.one_in(8) {
                parts.push(format!("steps = {steps}"));
            }
            if rng.one_in(3) {
                parts.push(format!(
                    "log = {}",
                    rng.pick(&["true", "false", "1", "\"yes\""])
                ));
            }
            if rng.one_in(5) {
                parts.push(format!(
                    "name = {}",
                    rng.pick(&["\"vm\"", "\"E\"", "\"\"", "\" \"", "3"])
                ));
            }
            if rng.one_in(8) {
                parts.push(format!(
                    "{} = 3",
                    rng.pick(&["stpes", "form", "values", "bogus"])
                ));
            }
            format!("{{ {} }}", parts.join(", "))
        }
        // A named list.
        5 => format!(
            "{{ values = {}, name = {} }}",
            rng.pick(&[
                "[1, 2]",
                "[]",
                "3",
                "[\"a\", 1]",
                "[2e11, 1e12]",
                "[[1], [2]]"
            ]),
            rng.pick(&["\"E_all\"", "\"vm\"", "\"\"", "1"])
        ),
        // Not an axis at all.
        _ => rng.pick(ODD_NUMBERS).to_string(),
    };
    format!("{key} = {spec}\n")
}

/// One grid axis that a study could well have, so that mutated grids are planned too.
fn sane_grid_axis(rng: &mut SplitMix) -> String {
    let (path, values) = *rng.pick(&[
        ("trajectory.vm", "[3.0, 4.0, 4.7]"),
        ("trajectory.t_acc", "[0.1, 0.2]"),
        ("trajectory.t_f", "[0.6, 0.8]"),
        ("trajectory.q_end.1", "[1.0, 1.5]"),
        ("arm.payload_ratio", "[0.0, 0.5, 1.0]"),
        ("arm.g", "[0.0, 9.81]"),
        ("arm.links.*.E", "[1e11, 2e11]"),
        ("arm.links.1.I", "[9e-11, 2e-10]"),
        ("arm.links.0.section.thickness", "[0.002, 0.003]"),
        ("arm.links.*.section.width", "[0.03, 0.04]"),
        ("arm.payload_mass", "[0.0, 0.5]"),
        ("arm.joints.*.kf", "[0.0, 0.1]"),
        ("simulation.dt_safety", "[0.1, 0.2]"),
        ("simulation.integrator", "[\"rk4\", \"dopri5\"]"),
        ("actuation.mode", "[\"open_loop\", \"prescribed\"]"),
        ("metrics.eps", "[0.5, 1.0]"),
    ]);
    let spec = match rng.below(3) {
        0 => values.to_string(),
        1 => format!("{{ from = 0.1, to = 1.0, steps = {} }}", 1 + rng.below(5)),
        _ => format!(
            "{{ from = 0.1, to = 1.0, steps = {}, log = true }}",
            1 + rng.below(5)
        ),
    };
    format!("\"{path}\" = {spec}\n")
}

/// One of the reserved keys of `[grid]`, with good or bad values.
fn grid_reserved(rng: &mut SplitMix) -> String {
    if rng.one_in(3) {
        let zip = rng.pick(&[
            "[[\"vm\", \"t_acc\"]]",
            "[[\"trajectory.vm\", \"E\"]]",
            "[[\"width\", \"thickness\"], [\"vm\", \"t_f\"]]",
            "[[\"vm\"]]",
            "[[\"vm\", \"vm\"]]",
            "[[\"vm\", \"E\"], [\"E\", \"t_acc\"]]",
            "[[\"nope\", \"vm\"]]",
            "[[]]",
            "[]",
            "[\"vm\", \"E\"]",
            "[[1, 2]]",
            "\"vm\"",
            "{ a = 1 }",
        ]);
        return format!("zip = {zip}\n");
    }
    if rng.one_in(2) {
        let combine = rng.pick(&["\"zip\"", "\"product\"", "\"prodcut\"", "\"\"", "1", "[]"]);
        return format!("combine = {combine}\n");
    }
    let n = if rng.one_in(40) {
        "1000000"
    } else {
        rng.pick(&[
            "0",
            "-1",
            "1",
            "5",
            "64",
            "1e12",
            "1000000000000",
            "\"5\"",
            "nan",
        ])
    };
    let mut parts = vec![format!("n = {n}")];
    if rng.one_in(2) {
        parts.push(format!(
            "seed = {}",
            rng.pick(&["0", "1", "-1", "9223372036854775807", "1.5", "\"s\""])
        ));
    }
    if rng.one_in(2) {
        parts.push(format!(
            "method = {}",
            rng.pick(&["\"lhs\"", "\"uniform\"", "\"lsh\"", "\"\"", "3"])
        ));
    }
    if rng.one_in(6) {
        parts.push("bogus = 1".to_string());
    }
    if rng.one_in(8) {
        parts.clear();
    }
    format!("sample = {{ {} }}\n", parts.join(", "))
}

/// One `[[output.heatmap]]` block, appended at the end of the file.
fn heatmap(rng: &mut SplitMix) -> String {
    let mut block = String::from("\n[[output.heatmap]]\n");
    if rng.one_in(2) {
        // One that the two-axis studies can draw (vm_tacc, stiffness, payload).
        let y = rng.pick(&["t_acc", "E", "payload_ratio"]);
        let metric = rng.pick(&["err_pct_2", "tip_err_max", "work_net", "settle_time"]);
        let model = rng.pick(&["FF", "RF", "RR"]);
        let _ = writeln!(
            block,
            "x = \"vm\"\ny = \"{y}\"\nmetric = \"{metric}\"\nmodel = \"{model}\""
        );
        return block;
    }
    if !rng.one_in(10) {
        let _ = writeln!(block, "x = {}", rng.pick(HEATMAP_AXES));
    }
    if !rng.one_in(10) {
        let _ = writeln!(block, "y = {}", rng.pick(HEATMAP_AXES));
    }
    if !rng.one_in(10) {
        let _ = writeln!(block, "metric = {}", rng.pick(HEATMAP_METRICS));
    }
    if !rng.one_in(10) {
        let _ = writeln!(block, "model = {}", rng.pick(HEATMAP_MODELS));
    }
    match rng.below(5) {
        0 => {
            let _ = writeln!(
                block,
                "at = {}",
                rng.pick(&["{ vm = 4.0 }", "{ E = 2e11 }", "{ nope = 1 }", "{}", "3"])
            );
        }
        1 => {
            let _ = writeln!(
                block,
                "reduce = {}",
                rng.pick(&["\"max\"", "\"min\"", "\"mean\"", "\"median\"", "1"])
            );
        }
        2 => {
            let _ = writeln!(
                block,
                "name = {}",
                rng.pick(&["\"map\"", "\"\"", "\"../x\""])
            );
        }
        3 => block.push_str("bogus = 1\n"),
        _ => {}
    }
    block
}

/// Apply one mutation to `text`; returns the new text and a short description of what was done.
fn mutate(rng: &mut SplitMix, text: &str) -> (String, &'static str) {
    let mut lines = lines(text);
    let kind = rng.below(18);
    let out = match kind {
        0 => {
            // Flip one bit of one byte; invalid UTF-8 is replaced, as a loader of text would see it.
            let mut bytes = text.as_bytes().to_vec();
            if !bytes.is_empty() {
                let at = rng.below(bytes.len());
                bytes[at] ^= 1 << rng.below(8);
            }
            return (String::from_utf8_lossy(&bytes).into_owned(), "bit flip");
        }
        1 => {
            let at = boundary(rng, text);
            return (
                format!("{}{}{}", &text[..at], rng.pick(ODD_CHARS), &text[at..]),
                "insert char",
            );
        }
        2 if !lines.is_empty() => {
            lines.remove(rng.below(lines.len()));
            return (lines.concat(), "delete line");
        }
        3 => {
            let a = boundary(rng, text);
            let mut b = (a + 1 + rng.below(40)).min(text.len());
            while !text.is_char_boundary(b) {
                b += 1;
            }
            return (replace(text, (a, b), ""), "delete range");
        }
        4 if !lines.is_empty() => {
            let line = lines[rng.below(lines.len())].clone();
            let at = rng.below(lines.len() + 1);
            lines.insert(at, line);
            return (lines.concat(), "duplicate line");
        }
        5 => {
            let spans = number_spans(text);
            if spans.is_empty() {
                return (text.to_string(), "no number");
            }
            let span = *rng.pick(&spans);
            let with = *rng.pick(ODD_NUMBERS);
            return (replace(text, span, with), "odd number");
        }
        6 => {
            let spans = value_spans(text);
            if spans.is_empty() {
                return (text.to_string(), "no value");
            }
            let with = if rng.one_in(2) {
                rng.pick(ODD_WORDS)
            } else {
                rng.pick(ODD_NUMBERS)
            };
            return (
                replace(text, *rng.pick(&spans), &format!(" {with}")),
                "odd value",
            );
        }
        7 => {
            let key = rng.pick(ODD_KEYS);
            let value = rng.pick(ODD_NUMBERS);
            let at = rng.below(lines.len() + 1);
            lines.insert(at, format!("{key} = {value}\n"));
            return (lines.concat(), "unknown key");
        }
        8 => {
            let spans = array_spans(text);
            if spans.is_empty() {
                return (text.to_string(), "no array");
            }
            let (a, b) = *rng.pick(&spans);
            let inner = &text[a + 1..b - 1];
            let mut items: Vec<String> = if inner.trim().is_empty() {
                vec![]
            } else {
                inner.split(',').map(|s| s.trim().to_string()).collect()
            };
            match rng.below(4) {
                0 => items.clear(),
                1 if !items.is_empty() => {
                    items.remove(rng.below(items.len()));
                }
                2 => {
                    let extra = items.first().cloned().unwrap_or_else(|| "1.0".into());
                    for _ in 0..1 + rng.below(4) {
                        items.push(extra.clone());
                    }
                }
                _ => items.push(rng.pick(ODD_NUMBERS).to_string()),
            }
            return (
                replace(text, (a, b), &format!("[{}]", items.join(", "))),
                "array length",
            );
        }
        9 => {
            let brackets: Vec<usize> = text
                .char_indices()
                .filter(|(_, c)| "[]{}\"'=".contains(*c))
                .map(|(i, _)| i)
                .collect();
            if brackets.is_empty() {
                return (text.to_string(), "no bracket");
            }
            let at = *rng.pick(&brackets);
            return (replace(text, (at, at + 1), ""), "remove bracket");
        }
        10 => {
            let at = boundary(rng, text);
            return (text[..at].to_string(), "truncate");
        }
        11 | 12 => {
            let axis = grid_axis(rng);
            let mut out = match after_grid_header(text) {
                Some(at) => format!("{}{}{}", &text[..at], axis, &text[at..]),
                None => format!("{text}\n[grid]\n{axis}"),
            };
            // A third axis needs the heatmaps to say what to do with it.
            if rng.one_in(2) {
                out = out.replace(
                    "\n[[output.heatmap]]\n",
                    "\n[[output.heatmap]]\nreduce = \"max\"\n",
                );
            }
            return (out, "grid axis");
        }
        13 => {
            let reserved = grid_reserved(rng);
            let out = match after_grid_header(text) {
                Some(at) => format!("{}{}{}", &text[..at], reserved, &text[at..]),
                None => format!("{text}\n[grid]\n{reserved}"),
            };
            return (out, "grid combine/sample");
        }
        14 => {
            // Replace the whole [grid] table with one to three new axes.
            let Some(at) = after_grid_header(text) else {
                return (text.to_string(), "no grid");
            };
            let end = text[at..].find("\n[").map_or(text.len(), |e| at + e + 1);
            let axes: String = (0..1 + rng.below(3)).map(|_| grid_axis(rng)).collect();
            return (replace(text, (at, end), &axes), "new grid");
        }
        15 if lines.len() > 1 => {
            let (i, j) = (rng.below(lines.len()), rng.below(lines.len()));
            lines.swap(i, j);
            return (lines.concat(), "swap lines");
        }
        16 => {
            let headers: Vec<usize> = (0..lines.len())
                .filter(|i| lines[*i].trim_start().starts_with('['))
                .collect();
            if headers.is_empty() {
                return (text.to_string(), "no header");
            }
            let i = *rng.pick(&headers);
            lines[i] = format!("{}\n", rng.pick(ODD_HEADERS));
            return (lines.concat(), "header");
        }
        _ => format!("{text}{}", heatmap(rng)),
    };
    (out, "heatmap")
}

// ---------------------------------------------------------------------------------------------
// Running a case
// ---------------------------------------------------------------------------------------------

/// The studies of `sweeps/`, with their names.
fn studies() -> Vec<(String, String)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let studies: Vec<(String, String)> = files
        .iter()
        .map(|p| {
            let name = p
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            let text = std::fs::read_to_string(p)
                .unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()));
            (name, text)
        })
        .collect();
    assert!(!studies.is_empty(), "no sweeps/*.toml to mutate");
    let mut studies = studies;
    studies.push(("paper_sections.toml".to_string(), SECTIONS.to_string()));
    studies
}

/// The paper's study in a designer's terms: links by their sections, the payload in kg, a zip
/// group crossed with another axis (no shipped study has these yet).
const SECTIONS: &str = r#"[arm]
g = 9.81
payload_mass = 0.25
[[arm.links]]
length = 0.5
E = 2.0e11
rho = 7800.0
section = { shape = "rectangle", width = 0.04, thickness = 0.003 }
modes = 2
[[arm.links]]
length = 0.5
E = 7.0e10
rho = 2700.0
section = { shape = "tube", outer_diameter = 0.02, wall = 0.002 }
modes = 2
[[arm.joints]]
kf = 0.1
[[arm.joints]]
kf = 0.1
motor_mass = 0.12
[trajectory]
profile = "quintic"
q_start = [0.0, 0.0]
q_end = [1.5707963267948966, 1.5707963267948966]
t_f = 0.6
[grid]
zip = [["width", "thickness"]]
"trajectory.t_f" = [0.6, 1.0]
"arm.links.0.section.width" = [0.03, 0.04, 0.05]
"arm.links.0.section.thickness" = [0.002, 0.003, 0.004]
"#;

/// What came of the loader and of the planner on one input.
#[derive(Debug, Default)]
struct Outcome {
    config_ok: bool,
    plan_ok: bool,
    /// Broken promises: a panic, an empty message, an error that is not bad input.
    problems: Vec<String>,
}

fn check_config_error(what: &str, e: &ConfigError, problems: &mut Vec<String>) {
    if e.to_string().trim().is_empty() {
        problems.push(format!("{what}: empty error message ({e:?})"));
    }
    if !e.is_bad_input() {
        problems.push(format!("{what}: error is not bad input: {e}"));
    }
}

fn check_plan_error(e: &PlanError, problems: &mut Vec<String>) {
    if e.to_string().trim().is_empty() {
        problems.push(format!("plan: empty error message ({e:?})"));
    }
    match e {
        PlanError::Config(inner) | PlanError::Model { source: inner, .. } => {
            check_config_error("plan", inner, problems)
        }
        _ => {}
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(non-string panic payload)".to_string())
}

/// What a plan offers without simulating: its points, their overrides and scenarios. An
/// impossible point is a point with a reason, never a panic.
fn exercise_plan(plan: &Plan, problems: &mut Vec<String>) {
    let n = plan.n_points();
    if n == 0 {
        problems.push("plan: accepted a grid of no points".to_string());
        return;
    }
    let _ = (plan.n_items(), plan.axis_names(), plan.is_product());
    for point in [0, n / 2, n - 1] {
        let _ = plan.grid.point(point);
        let _ = plan.coords(point);
        let _ = plan.axis_values(point);
        // A table profile reads a file when its point is set up: not the loader's business.
        if plan.base.trajectory.profile != Profile::Table {
            let setup = plan.setup(point);
            if let Err(reason) = &setup.scenario {
                if reason.trim().is_empty() {
                    problems.push(format!("plan: point {point} is invalid with no reason"));
                }
            }
        }
    }
}

/// Load and plan `text` with `sets`, catching panics.
fn run_case(text: &str, sets: &[(String, String)]) -> Outcome {
    let base_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps");
    let mut out = Outcome::default();
    match catch_unwind(|| Config::from_toml_str(text, "mutant.toml", &base_dir, sets)) {
        Ok(Ok(_)) => out.config_ok = true,
        Ok(Err(e)) => check_config_error("config", &e, &mut out.problems),
        Err(payload) => out.problems.push(format!(
            "Config::from_toml_str panicked: {}",
            panic_message(&*payload)
        )),
    }
    let planned = catch_unwind(AssertUnwindSafe(|| {
        let mut problems = vec![];
        let result = Plan::from_toml_str(text, "mutant.toml", &base_dir, sets);
        match &result {
            Ok(plan) => exercise_plan(plan, &mut problems),
            Err(e) => check_plan_error(e, &mut problems),
        }
        (result.is_ok(), problems)
    }));
    match planned {
        Ok((ok, problems)) => {
            out.plan_ok = ok;
            out.problems.extend(problems);
        }
        Err(payload) => out.problems.push(format!(
            "Plan::from_toml_str (or a point of the plan) panicked: {}",
            panic_message(&*payload)
        )),
    }
    if out.plan_ok && !out.config_ok {
        out.problems
            .push("the plan was accepted but its config was refused".to_string());
    }
    out
}

fn cases_per_file() -> usize {
    std::env::var("CONFIG_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(CASES_PER_FILE)
}

/// A few `--set` arguments, some sane and some garbage, for a case that wants them.
fn random_sets(rng: &mut SplitMix) -> Vec<(String, String)> {
    (0..1 + rng.below(2))
        .filter_map(|_| {
            let path = rng.pick(GRID_PATHS);
            let value = if rng.one_in(2) {
                rng.pick(ODD_NUMBERS)
            } else {
                rng.pick(ODD_WORDS)
            };
            parse_set(&format!("{path}={value}")).ok()
        })
        .collect()
}

#[test]
fn mutated_studies_never_panic() {
    let start = Instant::now();
    let cases = cases_per_file();
    let (mut config_ok, mut config_err, mut plan_ok, mut plan_err) = (0, 0, 0, 0);
    let mut slowest = (Duration::ZERO, String::new());
    let mut most = (0usize, String::new());
    // Per kind of mutation: cases that used it, and how many of those still planned.
    let mut by_kind: std::collections::BTreeMap<&str, (usize, usize)> = Default::default();
    let mut failures = vec![];
    for (file_index, (name, original)) in studies().iter().enumerate() {
        for case in 0..cases {
            // One seed per case: a failure is reproduced from (file, case) alone.
            let seed = ((file_index as u64) << 32) | case as u64;
            let mut rng = SplitMix(seed);
            let mut text = original.clone();
            let mut steps = vec![];
            for _ in 0..1 + rng.below(3) {
                let (next, what) = mutate(&mut rng, &text);
                text = next;
                steps.push(what);
            }
            let sets = if rng.one_in(8) {
                random_sets(&mut rng)
            } else {
                vec![]
            };
            let began = Instant::now();
            let peak = PeakBytes::start();
            let outcome = run_case(&text, &sets);
            let took = began.elapsed();
            let bytes = peak.bytes();
            if took > slowest.0 {
                slowest = (took, format!("{name} case {case} ({steps:?})"));
            }
            if bytes > most.0 {
                most = (bytes, format!("{name} case {case} ({steps:?})"));
            }
            // Axes may hold up to MAX_TOTAL_VALUES values; never anything in proportion to points.
            if bytes > CASE_PEAK_BYTES + 64 * text.len() + BYTES_PER_AXIS_VALUE * MAX_TOTAL_VALUES {
                failures.push(format!(
                    "{name} case {case} ({steps:?}) allocated {bytes} bytes at once\n--- input ---\n{text}"
                ));
            }
            if outcome.config_ok {
                config_ok += 1;
            } else {
                config_err += 1;
            }
            if outcome.plan_ok {
                plan_ok += 1;
            } else {
                plan_err += 1;
            }
            for what in &steps {
                let tally = by_kind.entry(what).or_default();
                tally.0 += 1;
                tally.1 += usize::from(outcome.plan_ok);
            }
            if !outcome.problems.is_empty() {
                failures.push(format!(
                    "{name} case {case} (seed {seed:#x}, {steps:?}, sets {sets:?}):\n  {}\n--- input ---\n{text}",
                    outcome.problems.join("\n  ")
                ));
            }
        }
    }
    let total = config_ok + config_err;
    println!(
        "{total} mutations in {:?}: config accepted {config_ok}, rejected {config_err}; \
         plan accepted {plan_ok}, rejected {plan_err}; slowest {:?} ({}); largest peak {} bytes ({})",
        start.elapsed(),
        slowest.0,
        slowest.1,
        most.0,
        most.1
    );
    for (what, (used, planned)) in &by_kind {
        println!("  {what:>20}: in {used} cases, {planned} of them planned");
    }
    assert!(
        failures.is_empty(),
        "{} of {total} mutations broke a promise; the first:\n{}",
        failures.len(),
        failures[0]
    );
    assert!(
        config_ok > 0 && config_err > 0,
        "the mutator must reach both paths of the loader"
    );
    assert!(
        plan_ok > 0 && plan_err > 0,
        "the mutator must reach both paths of the planner"
    );
}

// ---------------------------------------------------------------------------------------------
// Grids too large to expand
// ---------------------------------------------------------------------------------------------

/// The paper's study with its `[grid]` replaced by `grid` (TOML lines).
fn paper_with_grid(grid: &str) -> String {
    let paper = include_str!("../sweeps/paper.toml");
    let at = paper.find("\n[grid]").expect("paper.toml has a [grid]");
    format!("{}\n[grid]\n{grid}", &paper[..at])
}

/// The plan of `text` and the most bytes planning held at once beyond the text itself.
fn plan_of(text: &str) -> (Result<Plan, PlanError>, usize) {
    let peak = PeakBytes::start();
    let plan = Plan::from_toml_str(text, "huge.toml", Path::new("."), &[]);
    (plan, peak.bytes())
}

#[test]
fn huge_grids_are_refused_or_planned_quickly() {
    // A trillion points: planning keeps the axes, not the points.
    let text = paper_with_grid(
        "\"trajectory.vm\" = { from = 2.0, to = 8.0, steps = 1000000 }\n\
         \"arm.links.*.E\" = { from = 1e10, to = 1e12, steps = 1000000, log = true }\n",
    );
    let (plan, bytes) = plan_of(&text);
    let plan = plan.unwrap_or_else(|e| panic!("a 10^12-point grid is a valid plan: {e}"));
    assert_eq!(plan.n_points(), 1_000_000_000_000);
    // Two axes of 10^6 values are kept; no product of them.
    assert!(
        bytes < 2 * 1_000_000 * BYTES_PER_AXIS_VALUE + CASE_PEAK_BYTES,
        "planning 10^12 points held {bytes} bytes"
    );
    let last = plan.n_points() - 1;
    assert_eq!(plan.coords(last), vec![999_999, 999_999]);
    if let Err(e) = plan.point_config(last) {
        panic!("the last point resolves to a config: {e}");
    }

    // Steps past the limit of one axis, as integers or floats, are refused before allocating.
    for steps in [
        "1000000000000",
        "1e12",
        "9223372036854775807",
        "1000001",
        "0",
        "-1",
        "2.5",
    ] {
        let text = paper_with_grid(&format!(
            "\"trajectory.vm\" = {{ from = 2.0, to = 8.0, steps = {steps} }}\n"
        ));
        let (plan, bytes) = plan_of(&text);
        let err = plan
            .err()
            .unwrap_or_else(|| panic!("steps = {steps} must be refused"));
        assert!(!err.to_string().is_empty());
        assert!(
            bytes < CASE_PEAK_BYTES,
            "refusing steps = {steps} held {bytes} bytes"
        );
    }

    // A product that overflows usize is refused with the axes' lengths, not wrapped.
    let axes: String = [
        "trajectory.vm",
        "trajectory.t_acc",
        "arm.g",
        "arm.payload_ratio",
    ]
    .iter()
    .map(|p| format!("\"{p}\" = {{ from = 1.0, to = 2.0, steps = 1000000 }}\n"))
    .collect();
    let (plan, bytes) = plan_of(&paper_with_grid(&axes));
    let err = plan.expect_err("10^24 points overflow and must be refused");
    assert!(
        err.to_string().contains("overflows") || err.to_string().contains("values in all"),
        "{err}"
    );
    assert!(
        bytes < CASE_PEAK_BYTES,
        "refusing 10^24 points held {bytes} bytes"
    );

    // A sample of a trillion points is refused too: `n` has the same limit as `steps`.
    let (plan, _) = plan_of(&paper_with_grid(
        "sample = { n = 1000000000000 }\n\"trajectory.vm\" = { from = 2.0, to = 8.0 }\n",
    ));
    assert!(plan.is_err(), "sample.n = 10^12 must be refused");
}

// ---------------------------------------------------------------------------------------------
// `--set` garbage
// ---------------------------------------------------------------------------------------------

#[test]
fn garbage_set_arguments_are_errors_not_panics() {
    // Refused by `parse_set` itself.
    for arg in ["", "=", "=3", " = 3", "a=", "a = ", "trajectory.vm", "   "] {
        match catch_unwind(|| parse_set(arg)) {
            Ok(Ok(pair)) => panic!("parse_set({arg:?}) accepted {pair:?}"),
            Ok(Err(e)) => {
                assert!(e.is_bad_input(), "{e}");
                assert!(e.to_string().contains("--set"), "{e}");
            }
            Err(payload) => panic!("parse_set({arg:?}) panicked: {}", panic_message(&*payload)),
        }
    }

    // Well-formed `path=value`, but a path or value the paper's config cannot take.
    let paper = include_str!("../sweeps/paper.toml");
    let base_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("sweeps");
    let refused = [
        "arm.links.99.E=1",
        "arm.links.4.E=1",
        "arm.links.-1.E=1",
        "arm.links.18446744073709551616.E=1",
        "arm.links.*.E=1",
        "arm.links.x.E=1",
        "a..b=1",
        ".=1",
        "arm.=1",
        ".arm=1",
        "trajectory.vm=[1,2",
        "trajectory.vm={",
        "trajectory.vm=\"unterminated",
        "trajectory.vm='x",
        "trajectory.vm=nan",
        "trajectory.vm=-inf",
        "trajectory.vm=-1",
        "trajectory.vm=0",
        "trajectory.vm=[1, 2, 3]",
        "trajectory.vm=fast",
        "trajectory.q_end.5=1",
        "trajectory.q_end.0.x=1",
        "trajectory.q_end=[]",
        "arm.g.x=1",
        "arm=1",
        "arm.links=[]",
        "arm.links=[1, 2]",
        "arm.links.0=3",
        "arm.links.0.elements=0",
        "arm.links.0.elements=1e3",
        "arm.links.0.elements=-1",
        "arm.links.0.modes=99",
        "arm.links.0.E=1979-05-27",
        "arm.bogus=1",
        "bogus=1",
        "simulation.integrator=rk5",
        "simulation.dt=fast",
        "simulation.dt=0",
        "simulation.models=[]",
        "simulation.models=RRR",
        "simulation.models=[\"RRRRR\"]",
        "simulation.models.0=RX",
        "simulation.max_steps=0",
        "simulation.max_steps=-1",
        "metrics.domain_metric=err_pc",
        "actuation.mode=pd",
        "trajectory.profile=table",
    ];
    // The config takes these; the planner must refuse them.
    let plan_refused = [
        "grid=1",
        "grid={}",
        "grid.x=[]",
        "grid.\"trajectory.vm\"=[]",
        "grid.trajectory.vm={ from = 1, to = 2, steps = 0 }",
        "grid.trajectory.vm={ from = 1, to = 2, steps = 1000000000000 }",
        "grid.trajectory.vm={ from = nan, to = 2, steps = 3 }",
        "grid.combine=prodcut",
        "grid.sample={ n = 0 }",
        "output.heatmap=[{ x = \"vm\" }]",
        "output.heatmap.0.x=1",
    ];
    let check = |arg: &str, config_must_fail: bool| {
        let sets = [parse_set(arg).unwrap_or_else(|e| panic!("{arg}: {e}"))];
        let config = catch_unwind(|| Config::from_toml_str(paper, "paper.toml", &base_dir, &sets))
            .unwrap_or_else(|p| panic!("--set {arg} panicked the loader: {}", panic_message(&*p)));
        match config {
            Ok(_) if config_must_fail => panic!("--set {arg} was accepted by the loader"),
            Ok(_) => {}
            Err(e) => {
                assert!(e.is_bad_input(), "--set {arg}: {e}");
                assert!(
                    !e.to_string().trim().is_empty(),
                    "--set {arg}: empty message"
                );
            }
        }
        let plan = catch_unwind(|| Plan::from_toml_str(paper, "paper.toml", &base_dir, &sets))
            .unwrap_or_else(|p| panic!("--set {arg} panicked the planner: {}", panic_message(&*p)));
        match plan {
            Ok(_) => panic!("--set {arg} was accepted by the planner"),
            Err(e) => {
                let mut problems = vec![];
                check_plan_error(&e, &mut problems);
                assert!(problems.is_empty(), "--set {arg}: {problems:?}");
            }
        }
    };
    for arg in refused {
        check(arg, true);
    }
    for arg in plan_refused {
        check(arg, false);
    }

    // And random garbage: any outcome but a panic.
    let pieces = [
        "arm",
        "links",
        "joints",
        "trajectory",
        "vm",
        "q_end",
        "grid",
        "*",
        "0",
        "1",
        "99",
        "",
        " ",
        "E",
        "-1",
        "\u{e9}",
        "\"",
        "[",
        "=",
    ];
    let values = [
        "1",
        "[1,2",
        "{",
        "nan",
        "\"",
        "x",
        "[]",
        "{a=1}",
        "1e999",
        "=",
        "[[[[[[1]]]]]]",
    ];
    let mut rng = SplitMix(0x5e7);
    let mut refused_count = 0;
    for _ in 0..500 {
        let path: Vec<&str> = (0..1 + rng.below(4)).map(|_| *rng.pick(&pieces)).collect();
        let arg = format!("{}={}", path.join("."), rng.pick(&values));
        let sets = match parse_set(&arg) {
            Ok(pair) => vec![pair],
            Err(_) => {
                refused_count += 1;
                continue;
            }
        };
        let outcome = run_case(paper, &sets);
        assert!(
            outcome.problems.is_empty(),
            "--set {arg}: {:?}",
            outcome.problems
        );
        if !outcome.plan_ok {
            refused_count += 1;
        }
    }
    assert!(refused_count > 0);
}

// ---------------------------------------------------------------------------------------------
// Nesting, and inputs that are costly in other ways
// ---------------------------------------------------------------------------------------------

#[test]
fn deeply_nested_input_is_an_error() {
    // toml's parser limits nesting, so a file cannot nest tables deep enough to overflow the
    // stack of the code that walks them (deserialization, `path_at`, the grid's `collect_axes`).
    let paper = include_str!("../sweeps/paper.toml");
    let depth = 100_000;
    let keys = vec!["a"; depth].join(".");
    let inputs = [
        format!("{paper}\nx = {}1{}\n", "[".repeat(depth), "]".repeat(depth)),
        format!(
            "{paper}\nx = {}1{}\n",
            "{a=".repeat(depth),
            "}".repeat(depth)
        ),
        paper.replace("[grid]\n", &format!("[grid]\n{keys} = [1]\n")),
        format!("{paper}\n[grid.{keys}]\nx = [1]\n"),
        format!("{paper}\n[output.{keys}]\nx = 1\n"),
    ];
    for text in &inputs {
        let peak = PeakBytes::start();
        let outcome = run_case(text, &[]);
        assert!(outcome.problems.is_empty(), "{:?}", outcome.problems);
        assert!(
            !outcome.config_ok && !outcome.plan_ok,
            "nesting {depth} deep was accepted"
        );
        // A parser that built the nesting before refusing it would hold far more than this.
        let bytes = peak.bytes();
        assert!(
            bytes < CASE_PEAK_BYTES + 64 * text.len(),
            "refusing {depth}-deep nesting held {bytes} bytes"
        );
    }
}

/// Set in the child process of [`passes_in_child`].
const CHILD: &str = "CONFIG_FUZZ_CHILD";

/// Run one (ignored) test of this binary in a child process and say whether it passed: a stack
/// overflow aborts the process, which `catch_unwind` cannot catch, so the parent reports it
/// as a failure instead of dying with it.
fn passes_in_child(test: &str) -> bool {
    let exe = std::env::current_exe().expect("the test binary");
    std::process::Command::new(exe)
        .args([test, "--exact", "--ignored", "--nocapture"])
        .env(CHILD, "1")
        .status()
        .expect("start the test binary again")
        .success()
}

#[test]
fn deep_set_path_is_an_error_not_an_abort() {
    const NAME: &str = "deep_set_path_is_an_error_not_an_abort";
    if std::env::var_os(CHILD).is_none() {
        assert!(
            passes_in_child(NAME),
            "the child failed or aborted (stack overflow?)"
        );
        return;
    }
    let paper = include_str!("../sweeps/paper.toml");
    let keys = vec!["a"; 20_000].join(".");
    for prefix in ["grid", "output", "arm.bogus", "bogus"] {
        let sets = vec![(format!("{prefix}.{keys}"), "1".to_string())];
        let outcome = run_case(paper, &sets);
        assert!(
            outcome.problems.is_empty(),
            "{prefix}: {:?}",
            outcome.problems
        );
        assert!(
            !outcome.plan_ok,
            "{prefix}: a 20000-key --set path was planned"
        );
    }
}

#[test]
fn a_star_over_a_long_array_plans_without_comparing_all_pairs() {
    // Two axes that set one parameter are refused, naming it.
    let text = paper_with_grid(
        "\"trajectory.vm\" = [3.4558]\n\"arm.links.*.E\" = [2e11]\n\"arm.links.1.E\" = [1e11]\n",
    );
    let err = plan_of(&text)
        .0
        .expect_err("links.*.E and links.1.E set one parameter");
    assert!(err.to_string().contains("arm.links.1.E"), "{err}");

    // A `*` over an array of a million values would give a million targets, and the overlap
    // is with the last of them: comparing all pairs would be 5e11 comparisons (hours on any
    // machine), sorting them a second. No clock is read: a quadratic path hangs the test. (The
    // loader refuses the million-value `vm` first, as it refuses any array longer than the arm
    // has joints; either way planning must come back with an error naming the key.)
    let n = 1_000_000;
    let values = vec!["4.0"; n].join(", ");
    let text = paper_with_grid(&format!(
        "\"trajectory.vm.*\" = [3.0]\n\"trajectory.vm.{}\" = [2.0]\n",
        n - 1
    ))
    .replace("vm = 4.7124", &format!("vm = [{values}]"));
    let (plan, bytes) = plan_of(&text);
    let err = plan.expect_err("a million values of vm for two joints");
    let message = err.to_string();
    assert!(message.contains("trajectory.vm"), "{}", &message[..200]);
    println!("{n} `*` targets refused, {bytes} bytes at most");
    assert!(bytes < 1000 * n, "{bytes} bytes for {n} targets");
}

#[test]
fn many_huge_axes_are_refused_before_allocating() {
    let paths: Vec<String> = ["arm.g", "arm.payload_ratio", "arm.payload_inertia"]
        .iter()
        .map(|p| p.to_string())
        .chain((0..2).flat_map(|l| {
            ["length", "E", "I", "rho", "area", "zeta"]
                .iter()
                .map(move |k| format!("arm.links.{l}.{k}"))
        }))
        .chain((0..2).flat_map(|j| {
            [
                "kf",
                "friction",
                "motor_mass",
                "motor_inertia",
                "hub_inertia",
            ]
            .iter()
            .map(move |k| format!("arm.joints.{j}.{k}"))
        }))
        .collect();
    let axes: String = paths
        .iter()
        .enumerate()
        .map(|(i, p)| {
            format!("\"{p}\" = {{ from = 0.1, to = 0.2, steps = 1000000, name = \"a{i}\" }}\n")
        })
        .collect();
    let (plan, bytes) = plan_of(&paper_with_grid(&axes));
    let err = plan.expect_err("10^150 points overflow");
    assert!(err.to_string().contains("values in all"), "{err}");
    // Materialising even one of the 25 axes would take 8 MB or more.
    assert!(
        bytes < CASE_PEAK_BYTES,
        "refusing {} axes of 10^6 values held {bytes} bytes",
        paths.len()
    );
}
