//! The terminal progress bar of long commands, a log writer that keeps log lines
//! from tearing through it, and where JSON event lines go.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::Write;
use std::sync::OnceLock;
use std::time::Duration;

static BAR: OnceLock<ProgressBar> = OnceLock::new();
static DROPPED: OnceLock<tracing_appender::non_blocking::ErrorCounter> = OnceLock::new();
static EVENTS: std::sync::Mutex<Option<std::fs::File>> = std::sync::Mutex::new(None);

/// Log lines that may wait for stderr before the newest are dropped.
const LOG_QUEUE: usize = 16_384;

/// Event lines also go to `path` (appended), e.g. the run directory's `events.jsonl`.
pub fn events_to(path: &std::path::Path) -> std::io::Result<()> {
    let f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
    *EVENTS.lock().unwrap_or_else(|e| e.into_inner()) = Some(f);
    Ok(())
}

/// One JSON event line: to the events file when there is one, and to stdout for
/// scripts, unless stdout is a terminal with an events file (a person reads the bar
/// and the log, not JSON).
pub fn event(v: &serde_json::Value) {
    use std::io::IsTerminal;
    let line = format!("{v}\n");
    let mut file = EVENTS.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(f) = file.as_mut() {
        if let Err(e) = f.write_all(line.as_bytes()) {
            tracing::warn!("writing an event line: {e}; events go to stdout only from now on");
            *file = None;
        }
    }
    if file.is_none() || !std::io::stdout().is_terminal() {
        let _ = std::io::stdout().write_all(line.as_bytes());
    }
}

pub fn bar(quiet: bool, minutes: f64) -> ProgressBar {
    let total = if minutes > 0.0 { (minutes * 60.0) as u64 } else { 0 };
    let b = if quiet { ProgressBar::hidden() } else if total > 0 { ProgressBar::new(total) } else { ProgressBar::new_spinner() };
    b.set_draw_target(if quiet { ProgressDrawTarget::hidden() } else { ProgressDrawTarget::stderr_with_hz(4) });
    let style = if total > 0 { "{elapsed_precise} [{bar:24.cyan/blue}] {msg}" } else { "{elapsed_precise} {spinner} {msg}" };
    b.set_style(ProgressStyle::with_template(style).unwrap().progress_chars("=> "));
    b.enable_steady_tick(Duration::from_millis(250));
    let _ = BAR.set(b.clone());
    b
}

#[allow(clippy::too_many_arguments)]
pub fn update(b: &ProgressBar, elapsed: Duration, updates: u64, env_steps: u64, train_success: f32, eval: Option<f32>, lag: f64, replay_size: u64) {
    let s = elapsed.as_secs_f64().max(1e-3);
    b.set_position(elapsed.as_secs());
    let eval = eval.map(|e| format!("{:.1}%", 100.0 * e)).unwrap_or_else(|| "-".into());
    b.set_message(format!(
        "{:.0} upd/s | {:.0} env steps/s | train success {:.0}% | test success {} | lag {:.1} | replay {}k",
        updates as f64 / s,
        env_steps as f64 / s,
        100.0 * train_success,
        eval,
        lag,
        replay_size / 1000
    ));
}

/// The log's writer. Lines go to a thread that writes them out; when that thread is
/// [`LOG_QUEUE`] lines behind, new ones are dropped and counted. The thread that logs
/// never waits for stderr: a full pipe, a paused terminal or a slow journal held the
/// robot's stop commands 100-200 ms while a stop's log line waited (tests/robot.rs
/// reproduces it with a stalled reader). The guard flushes at exit.
pub fn log_writer() -> (tracing_appender::non_blocking::NonBlocking, tracing_appender::non_blocking::WorkerGuard) {
    let (w, guard) = tracing_appender::non_blocking::NonBlockingBuilder::default().lossy(true).buffered_lines_limit(LOG_QUEUE).thread_name("log").finish(LogWriter);
    let _ = DROPPED.set(w.error_counter());
    (w, guard)
}

/// Log lines dropped so far because stderr could not keep up.
pub fn log_lines_dropped() -> u64 {
    DROPPED.get().map_or(0, |c| c.dropped_lines() as u64)
}

/// stderr, but printed above the progress bar while one is shown.
pub struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match BAR.get() {
            Some(b) if !b.is_finished() && !b.is_hidden() => {
                b.suspend(|| std::io::stderr().write_all(buf))?;
            }
            _ => std::io::stderr().write_all(buf)?,
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}
