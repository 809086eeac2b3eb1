//! Progress of a campaign on stderr: one indicatif bar per stage (runs done/total, ETA and
//! the simulated time of the runs in flight) on a terminal, plain lines otherwise, nothing
//! with `--quiet`.

use crate::dem::Clock;
use crate::run::execute::Event;
use indexmap::IndexMap;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};
use std::io::IsTerminal;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The simulated clocks of the runs in flight, by run hash.
type Clocks = Arc<Mutex<IndexMap<String, Clock>>>;

pub struct Progress {
    mode: Mode,
    bar: Mutex<Option<ProgressBar>>,
    clocks: Clocks,
    /// Runs of the current stage reported finished, for plain lines: runs finish in
    /// any order, the count printed only grows.
    finished: Mutex<usize>,
}

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Quiet,
    Lines,
    Bars,
}

impl Progress {
    /// Bars when stderr is a terminal, lines otherwise, nothing when `quiet`.
    pub fn new(quiet: bool) -> Progress {
        let mode = match (quiet, std::io::stderr().is_terminal()) {
            (true, _) => Mode::Quiet,
            (false, true) => Mode::Bars,
            (false, false) => Mode::Lines,
        };
        Progress {
            mode,
            bar: Mutex::new(None),
            clocks: Arc::default(),
            finished: Mutex::new(0),
        }
    }

    /// A line above the bars (or on its own).
    pub fn println(&self, line: &str) {
        match (self.mode, self.bar.lock().ok().and_then(|b| b.clone())) {
            (Mode::Quiet, _) => {}
            (Mode::Bars, Some(bar)) => bar.println(line),
            _ => eprintln!("{line}"),
        }
    }

    pub fn event(&self, e: Event) {
        match self.mode {
            Mode::Quiet => {}
            Mode::Lines => self.lines(e),
            Mode::Bars => self.bars(e),
        }
    }

    fn bars(&self, e: Event) {
        let Ok(mut slot) = self.bar.lock() else {
            return;
        };
        match e {
            Event::StageStarted {
                stage,
                runs,
                cached,
            } => {
                if let Some(old) = slot.take() {
                    finish(&old);
                }
                if let Ok(mut c) = self.clocks.lock() {
                    c.clear();
                }
                let bar =
                    ProgressBar::with_draw_target(Some(runs as u64), ProgressDrawTarget::stderr())
                        .with_style(style(Arc::clone(&self.clocks)))
                        .with_prefix(stage);
                bar.set_position(cached as u64);
                bar.reset_eta();
                if cached > 0 {
                    bar.println(format!("{} runs, {cached} from the store", runs));
                }
                bar.enable_steady_tick(Duration::from_millis(250));
                *slot = Some(bar);
            }
            Event::RunStarted { hash, clock, .. } => {
                if let (Some(c), Ok(mut clocks)) = (clock, self.clocks.lock()) {
                    clocks.insert(hash, c);
                }
            }
            Event::RunFinished {
                stage,
                hash,
                done,
                total,
                failed,
                note,
                ..
            } => {
                if let Ok(mut clocks) = self.clocks.lock() {
                    clocks.shift_remove(&hash);
                }
                if let Some(bar) = slot.as_ref() {
                    bar.set_length(total as u64);
                    bar.set_position(done as u64);
                    let run = &hash[..hash.len().min(12)];
                    match (failed, note) {
                        (true, Some(why)) => {
                            bar.println(format!("{stage}: run {run} failed: {why}"))
                        }
                        (true, None) => bar.println(format!("{stage}: run {run} failed")),
                        (false, Some(note)) => bar.println(format!("{stage}: run {run} {note}")),
                        (false, None) => {}
                    }
                }
            }
            Event::Note { stage, message } => match slot.as_ref() {
                Some(bar) => bar.println(format!("{stage}: {message}")),
                None => eprintln!("{stage}: {message}"),
            },
            Event::StageFinished { .. } => {
                if let Some(bar) = slot.take() {
                    finish(&bar);
                }
            }
        }
    }
}

/// Leave a finished bar on its line: indicatif leaves the cursor at its end, where the
/// next bar would overwrite it.
fn finish(bar: &ProgressBar) {
    bar.finish();
    eprintln!();
}

/// The bar: stage, runs done/total, ETA, and the simulated time of each run in flight.
fn style(clocks: Clocks) -> ProgressStyle {
    ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} runs  ETA {eta}{sim}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
        .with_key(
            "sim",
            move |_: &ProgressState, w: &mut dyn std::fmt::Write| {
                let Ok(c) = clocks.lock() else { return };
                if c.is_empty() {
                    return;
                }
                let times: Vec<String> = c.values().map(|k| format!("{:.2} s", k.get())).collect();
                let _ = write!(w, " simulated {}", times.join(", "));
            },
        )
}

impl Progress {
    fn lines(&self, e: Event) {
        match e {
            Event::StageStarted {
                stage,
                runs,
                cached,
            } => {
                if let Ok(mut n) = self.finished.lock() {
                    *n = cached;
                }
                eprintln!("{stage}: {runs} runs ({cached} from the store)")
            }
            Event::RunFinished {
                stage,
                hash,
                total,
                wall_s,
                failed,
                note,
                ..
            } => {
                // Under the lock: the count and its line go out together.
                let Ok(mut n) = self.finished.lock() else {
                    return;
                };
                *n += 1;
                eprintln!(
                    "  {stage} {}/{total} run {}{} ({wall_s:.1} s){}",
                    *n,
                    &hash[..hash.len().min(12)],
                    if failed { " failed" } else { "" },
                    note.map(|why| format!(": {why}")).unwrap_or_default()
                )
            }
            Event::Note { stage, message } => eprintln!("  {stage}: {message}"),
            Event::RunStarted { .. } | Event::StageFinished { .. } => {}
        }
    }
}
