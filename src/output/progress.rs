//! How a run shows its progress on stderr: a bar redrawn in place on a terminal, a line now and
//! then in a log, and the engine's notes. It counts what the engine reports; it runs nothing.

use crate::sweep::engine::{Note, Observer, Weight};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// How progress is shown. It is counted in estimated RK4 steps
/// ([`crate::sweep::plan::Plan::estimate_steps`], what `sweep validate` sums), not in
/// simulations: a flexible model costs a hundred rigid ones, and an ETA by simulations starts
/// low and climbs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// nothing but the engine's notes (the library's default; tests)
    #[default]
    Off,
    /// a bar redrawn in place, for a terminal
    Bar,
    /// a line every 10 s or every 5 % of the steps, whichever comes first, for a log file
    /// (Slurm, nohup)
    Lines,
}

/// Counts done work (estimated steps and simulations) from any worker thread and shows it as
/// [`Mode`] says. The percentage counts steps; the ETA weighs them by what a step of each
/// structure has cost so far (a flexible step costs many rigid ones), measured as the run goes.
pub struct Reporter {
    shared: Arc<Shared>,
    /// in a log, a line at least every 10 s even while one long simulation runs
    beat: Option<std::thread::JoinHandle<()>>,
}

struct Shared {
    mode: Mode,
    bar: indicatif::ProgressBar,
    total_steps: u64,
    total_items: usize,
    start: std::time::Instant,
    stop: AtomicBool,
    /// steps and items done, the time of the last line and the 5 % mark it was at
    state: Mutex<State>,
}

struct State {
    steps: u64,
    items: usize,
    last_line: std::time::Instant,
    last_mark: u64,
    /// per structure: estimated steps still to do, steps done, seconds inside them
    left: Vec<u64>,
    done_steps: Vec<u64>,
    done_s: Vec<f64>,
}

const EVERY_S: f64 = 10.0;
const MARKS: u64 = 20;

impl Reporter {
    /// A reporter of `total_items` simulations weighing `weights` (one per item still to do,
    /// of `structures` model structures).
    pub fn new(mode: Mode, weights: &[Weight], structures: usize, total_items: usize) -> Reporter {
        let total_steps: u64 = weights.iter().map(|w| w.steps).sum();
        let mut left = vec![0u64; structures];
        for w in weights {
            if let Some(l) = left.get_mut(w.structure as usize) {
                *l += w.steps;
            }
        }
        let bar = if mode == Mode::Bar {
            indicatif::ProgressBar::new(total_steps.max(1))
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {percent:>3}%  {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let now = std::time::Instant::now();
        let shared = Arc::new(Shared {
            mode,
            bar,
            total_steps,
            total_items,
            start: now,
            stop: AtomicBool::new(false),
            state: Mutex::new(State {
                steps: 0,
                items: 0,
                last_line: now,
                last_mark: 0,
                done_steps: vec![0; left.len()],
                done_s: vec![0.0; left.len()],
                left,
            }),
        });
        let beat = (mode == Mode::Lines).then(|| {
            let shared = Arc::clone(&shared);
            std::thread::spawn(move || {
                while !shared.stop.load(Ordering::Relaxed) {
                    std::thread::park_timeout(std::time::Duration::from_secs(1));
                    shared.heartbeat();
                }
            })
        });
        Reporter { shared, beat }
    }

    /// The run is over: stop the lines, clear the bar (as dropping it does).
    pub fn finish(self) {}
}

impl Drop for Reporter {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(b) = self.beat.take() {
            b.thread().unpark();
            let _ = b.join();
        }
        self.shared.bar.finish_and_clear();
    }
}

impl Observer for Reporter {
    fn advance(&self, w: Weight, sim_s: f64) {
        self.shared.advance(w, sim_s);
    }

    fn note(&self, note: Note) {
        match note {
            Note::RerunOnCpu => eprintln!("note: GPU runs that diverged or bent beyond the model's validity are rerun on the CPU in f64 (f32 rounding would decide them)"),
            Note::GpuLost(e) => {
                eprintln!("warning: the GPU failed ({e}); the rest of the sweep runs on the CPU")
            }
        }
    }
}

impl Shared {
    /// One simulation is done, after `sim_s` seconds inside it.
    fn advance(&self, w: Weight, sim_s: f64) {
        if self.mode == Mode::Off {
            return;
        }
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        let steps = w.steps;
        st.steps += steps;
        st.items += 1;
        let k = w.structure as usize;
        if k < st.left.len() {
            st.left[k] = st.left[k].saturating_sub(steps);
            st.done_steps[k] += steps;
            st.done_s[k] += sim_s;
        }
        let elapsed = self.start.elapsed().as_secs_f64();
        match self.mode {
            Mode::Bar => {
                self.bar.set_position(st.steps);
                self.bar.set_message(format!(
                    "{}/{} simulations, {}/s  eta {}",
                    st.items,
                    self.total_items,
                    super::text::sig3(st.items as f64 / elapsed.max(1e-9)),
                    self.eta(&st, elapsed)
                ));
            }
            Mode::Lines => {
                let mark = st.steps * MARKS / self.total_steps.max(1);
                let due = st.last_line.elapsed().as_secs_f64() >= EVERY_S;
                if mark > st.last_mark || due || st.items == self.total_items {
                    st.last_mark = mark;
                    st.last_line = std::time::Instant::now();
                    eprintln!("{}", self.line(&st, elapsed));
                }
            }
            Mode::Off => {}
        }
    }

    /// A line when none was printed for 10 s (called every second by a timer thread).
    fn heartbeat(&self) {
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        if st.items < self.total_items && st.last_line.elapsed().as_secs_f64() >= EVERY_S {
            st.last_line = std::time::Instant::now();
            eprintln!("{}", self.line(&st, self.start.elapsed().as_secs_f64()));
        }
    }

    /// `progress: 45% (123/270 simulations, 1.23e8 of 2.73e8 estimated RK4 steps), 12 s, eta
    /// 15 s, 10.2 simulations/s`
    fn line(&self, st: &State, elapsed: f64) -> String {
        let eta = self.eta(st, elapsed);
        format!(
            "progress: {}% ({}/{} simulations, {} of {} estimated RK4 steps), {}, eta {eta}, {} simulations/s",
            st.steps * 100 / self.total_steps.max(1),
            st.items,
            self.total_items,
            st.steps,
            self.total_steps,
            clock(elapsed),
            super::text::sig3(st.items as f64 / elapsed.max(1e-9))
        )
    }

    /// The time left: the elapsed time scaled by the work left over the work done, where work
    /// is the seconds inside simulations, those left costing per step what the steps of their
    /// structure have cost so far (a structure not met yet: the mean of all steps so far).
    fn eta(&self, st: &State, elapsed: f64) -> String {
        let done_s: f64 = st.done_s.iter().sum();
        let done_steps: u64 = st.done_steps.iter().sum();
        if done_steps == 0 || done_s <= 0.0 {
            return if st.steps > 0 && st.steps >= self.total_steps {
                clock(0.0)
            } else {
                "?".into()
            };
        }
        let mean = done_s / done_steps as f64;
        let left_s: f64 = (0..st.left.len())
            .map(|k| {
                let per_step = if st.done_steps[k] > 0 && st.done_s[k] > 0.0 {
                    st.done_s[k] / st.done_steps[k] as f64
                } else {
                    mean
                };
                st.left[k] as f64 * per_step
            })
            .sum();
        clock(elapsed * left_s / done_s)
    }
}

/// Seconds as `42 s`, `3 min 20 s`, `2 h 05 min`.
fn clock(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}
